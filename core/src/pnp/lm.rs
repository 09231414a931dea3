//! Levenberg-Marquardt on the reprojection error (the paper's Eqs. 5-10) with an analytic Jacobian.
//!
//! Parameters: a perturbation `(w, v)` applied on the left, `camera_from_target <- exp(w, v) *
//! camera_from_target`, so a target point `p` seen at `q = R p + t` moves to `q + w x q + v` to first order,
//! and `d q / d (w, v) = [-[q]x | I]`. Residuals are `project(q) - observed` in pixels, two per corner, in
//! the order of the correspondences; a correspondence with an `across` direction counts only the residual's
//! component along it (a junction corner, whose position along the marker's side edge the image does not
//! fix: see [`Target::junction_corners`](crate::target::Target::junction_corners)). The normal equations
//! (6 x 6) are accumulated directly.

use nalgebra::{
    Isometry3, Matrix6, Point2, Point3, SMatrix, Translation3, UnitQuaternion, Vector2, Vector3, Vector6,
};

use crate::camera::Camera;

/// A 3D point of the target and where it was seen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Correspondence {
    /// Point in the target frame, metres.
    pub point_in_target: Point3<f64>,
    /// Observed pixel.
    pub observed_px: Point2<f64>,
    /// Count only the residual's component along this unit vector (`None`: all of it).
    pub across: Option<Vector2<f64>>,
}

impl Correspondence {
    /// A correspondence whose whole residual counts.
    pub fn point(point_in_target: Point3<f64>, observed_px: Point2<f64>) -> Self {
        Self { point_in_target, observed_px, across: None }
    }

    /// The part of a residual that counts.
    fn counted(&self, r: Vector2<f64>) -> Vector2<f64> {
        self.across.map_or(r, |n| n * n.dot(&r))
    }
}

/// Settings of the solver.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LmConfig {
    /// Iterations at most.
    pub max_iterations: usize,
    /// Converged when a step changes the residual vector by less than this, pixels (its norm, from the
    /// linearisation: `|J step|`); 1e-3 px is two orders below the noise of the best corners.
    pub step_tolerance: f64,
    /// Initial damping relative to the normal equations' diagonal.
    pub initial_damping: f64,
}

impl Default for LmConfig {
    fn default() -> Self {
        Self { max_iterations: 50, step_tolerance: 1e-3, initial_damping: 1e-8 }
    }
}

/// The outcome of a solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LmSolution {
    /// The refined pose.
    pub camera_from_target: Isometry3<f64>,
    /// Sum of squared residuals, px^2.
    pub cost: f64,
    /// Iterations done.
    pub iterations: usize,
    /// Whether the step tolerance was reached.
    pub converged: bool,
    /// `J^T J` at the solution (for the covariance).
    pub information: Matrix6<f64>,
}

/// The residual (pixels) of one correspondence under a pose, the part that counts; `None` behind the
/// camera.
pub fn residual(camera: &Camera, pose: &Isometry3<f64>, c: &Correspondence) -> Option<Vector2<f64>> {
    camera.project(&(pose * c.point_in_target)).map(|p| c.counted(p - c.observed_px))
}

/// Residual (the part that counts) and its 2 x 6 Jacobian with respect to the left perturbation `(w, v)`.
pub fn residual_with_jacobian(
    camera: &Camera,
    pose: &Isometry3<f64>,
    c: &Correspondence,
) -> Option<(Vector2<f64>, SMatrix<f64, 2, 6>)> {
    let q = pose * c.point_in_target;
    let (uv, d_uv_d_q) = camera.project_with_jacobian(&q)?;
    let mut d_q = SMatrix::<f64, 3, 6>::zeros();
    // -[q]x
    d_q[(0, 1)] = q.z;
    d_q[(0, 2)] = -q.y;
    d_q[(1, 0)] = -q.z;
    d_q[(1, 2)] = q.x;
    d_q[(2, 0)] = q.y;
    d_q[(2, 1)] = -q.x;
    d_q[(0, 3)] = 1.0;
    d_q[(1, 4)] = 1.0;
    d_q[(2, 5)] = 1.0;
    let j = d_uv_d_q * d_q;
    Some(match c.across {
        Some(n) => (n * n.dot(&(uv - c.observed_px)), n * (n.transpose() * j)),
        None => (uv - c.observed_px, j),
    })
}

/// Applies the perturbation `delta = (w, v)` on the left.
pub fn perturb(pose: &Isometry3<f64>, delta: &Vector6<f64>) -> Isometry3<f64> {
    let w = Vector3::new(delta[0], delta[1], delta[2]);
    let v = Vector3::new(delta[3], delta[4], delta[5]);
    Isometry3::from_parts(Translation3::from(v), UnitQuaternion::from_scaled_axis(w)) * pose
}

/// The pose as a rotation matrix and translation (cheaper to apply to many points than a quaternion).
fn matrix_form(pose: &Isometry3<f64>) -> (nalgebra::Matrix3<f64>, Vector3<f64>) {
    (*pose.rotation.to_rotation_matrix().matrix(), pose.translation.vector)
}

/// Cost, `J^T J` and `J^T r` of the active correspondences in one pass (infinite cost if a point is
/// behind the camera). Per row `a` of `d pixel / d q`, the Jacobian row is `[q x a, a]`
/// (`d q / d w = -[q]x`, and `a . (w x q) = w . (q x a)`); `J^T J` is accumulated on its upper triangle.
fn linearise(
    camera: &Camera,
    pose: &Isometry3<f64>,
    correspondences: &[Correspondence],
    active: &[bool],
) -> (f64, Matrix6<f64>, Vector6<f64>) {
    let (r, t) = matrix_form(pose);
    let mut cost = 0.0;
    let mut upper = [0.0f64; 21];
    let mut jtr = [0.0f64; 6];
    for (c, &on) in correspondences.iter().zip(active) {
        if !on {
            continue;
        }
        let p = c.point_in_target.coords;
        let q = Point3::new(
            r[(0, 0)] * p.x + r[(0, 1)] * p.y + r[(0, 2)] * p.z + t.x,
            r[(1, 0)] * p.x + r[(1, 1)] * p.y + r[(1, 2)] * p.z + t.y,
            r[(2, 0)] * p.x + r[(2, 1)] * p.y + r[(2, 2)] * p.z + t.z,
        );
        let Some((uv, a)) = camera.project_with_jacobian(&q) else {
            return (f64::INFINITY, Matrix6::zeros(), Vector6::zeros());
        };
        let (dx, dy) = (uv.x - c.observed_px.x, uv.y - c.observed_px.y);
        // One row per counted component: both pixel axes, or the one direction across.
        let (rows, residual, a) = match c.across {
            Some(n) => (1, [n.x * dx + n.y * dy, 0.0], [n.transpose() * a, nalgebra::RowVector3::zeros()]),
            None => (2, [dx, dy], [a.row(0).into_owned(), a.row(1).into_owned()]),
        };
        cost += residual[0] * residual[0] + residual[1] * residual[1];
        for row in 0..rows {
            let (ax, ay, az) = (a[row][0], a[row][1], a[row][2]);
            let j = [q.y * az - q.z * ay, q.z * ax - q.x * az, q.x * ay - q.y * ax, ax, ay, az];
            let e = residual[row];
            let mut k = 0;
            for m in 0..6 {
                jtr[m] += j[m] * e;
                for n in m..6 {
                    upper[k] += j[m] * j[n];
                    k += 1;
                }
            }
        }
    }
    let mut jtj = Matrix6::zeros();
    let mut k = 0;
    for m in 0..6 {
        for n in m..6 {
            jtj[(m, n)] = upper[k];
            jtj[(n, m)] = upper[k];
            k += 1;
        }
    }
    (cost, jtj, Vector6::from(jtr))
}

/// Minimises the reprojection error of the `active` correspondences from `initial`.
///
/// Each trial pose is linearised in the same pass that computes its cost, so an accepted step's
/// linearisation is reused; a step whose predicted effect `|J step|` is below the tolerance is applied
/// without another pass and ends the solve.
pub fn solve(
    camera: &Camera,
    correspondences: &[Correspondence],
    active: &[bool],
    initial: &Isometry3<f64>,
    config: &LmConfig,
) -> LmSolution {
    let mut pose = *initial;
    let (mut cost, mut jtj, mut jtr) = linearise(camera, &pose, correspondences, active);
    let mut damping = config.initial_damping;
    let mut converged = false;
    let mut iterations = 0;
    while iterations < config.max_iterations && cost.is_finite() {
        iterations += 1;
        let mut improved = false;
        // Raise the damping until a step lowers the cost (a handful of tries at most).
        for _ in 0..10 {
            let mut a = jtj;
            for k in 0..6 {
                a[(k, k)] += damping * jtj[(k, k)].max(1e-12);
            }
            let Some(step) = a.cholesky().map(|ch| -ch.solve(&jtr)) else {
                damping *= 10.0;
                continue;
            };
            let predicted = (step.transpose() * jtj * step)[(0, 0)].max(0.0).sqrt();
            if predicted < config.step_tolerance {
                pose = perturb(&pose, &step);
                converged = true;
                improved = true;
                break;
            }
            let candidate = perturb(&pose, &step);
            let (candidate_cost, candidate_jtj, candidate_jtr) =
                linearise(camera, &candidate, correspondences, active);
            if candidate_cost <= cost {
                let relative_drop = (cost - candidate_cost) / cost.max(f64::MIN_POSITIVE);
                (pose, cost, jtj, jtr) = (candidate, candidate_cost, candidate_jtj, candidate_jtr);
                damping = (damping * 0.1).max(1e-12);
                improved = true;
                converged = relative_drop < 1e-15;
                break;
            }
            damping *= 10.0;
        }
        if !improved {
            // No step lowers the cost: a minimum to rounding.
            converged = true;
        }
        if converged {
            break;
        }
    }
    LmSolution { camera_from_target: pose, cost, iterations, converged, information: jtj }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Distortion;

    fn camera() -> Camera {
        Camera {
            width: 640,
            height: 480,
            fx: 900.0,
            fy: 905.0,
            cx: 320.0,
            cy: 240.0,
            skew: 0.0,
            distortion: Distortion { k1: -0.1, k2: 0.02, p1: 0.001, p2: 0.0, k3: 0.0 },
        }
    }

    #[test]
    fn jacobian_matches_central_differences() {
        let cam = camera();
        let pose = Isometry3::new(Vector3::new(0.02, -0.01, 0.9), Vector3::new(0.3, -0.2, 0.1));
        let point = Correspondence::point(Point3::new(0.05, 0.03, -0.02), Point2::new(300.0, 250.0));
        let across = Correspondence { across: Some(Vector2::new(0.6, -0.8)), ..point };
        for c in [point, across] {
            let (_, j) = residual_with_jacobian(&cam, &pose, &c).unwrap();
            let h = 1e-7;
            for k in 0..6 {
                let mut d = Vector6::zeros();
                d[k] = h;
                let plus = residual(&cam, &perturb(&pose, &d), &c).unwrap();
                let minus = residual(&cam, &perturb(&pose, &(-d)), &c).unwrap();
                let numeric = (plus - minus) / (2.0 * h);
                for r in 0..2 {
                    // The exponential map agrees with the linear model to O(h^2): ~1e-6 px here.
                    assert!(
                        (numeric[r] - j[(r, k)]).abs() < 1e-4 * j[(r, k)].abs().max(1.0),
                        "param {k} row {r}"
                    );
                }
            }
        }
        // The solver's normal equations are those of the same residuals and Jacobians.
        let set = [point, across, Correspondence { observed_px: Point2::new(280.0, 230.0), ..across }];
        let (cost, jtj, jtr) = linearise(&cam, &pose, &set, &[true; 3]);
        let (mut cost2, mut jtj2, mut jtr2) = (0.0, Matrix6::zeros(), Vector6::zeros());
        for c in &set {
            let (r, j) = residual_with_jacobian(&cam, &pose, c).unwrap();
            cost2 += r.norm_squared();
            jtj2 += j.transpose() * j;
            jtr2 += j.transpose() * r;
        }
        assert!((cost - cost2).abs() < 1e-9 * cost2, "{cost} vs {cost2}");
        assert!((jtj - jtj2).norm() < 1e-9 * jtj2.norm() && (jtr - jtr2).norm() < 1e-9 * jtr2.norm());
        // Across counts only the residual's component along the direction.
        let full = residual(&cam, &pose, &point).unwrap();
        let part = residual(&cam, &pose, &across).unwrap();
        assert!((part.norm() - (0.6 * full.x - 0.8 * full.y).abs()).abs() < 1e-9);
    }

    #[test]
    fn recovers_a_pose_from_noisy_start() {
        let cam = camera();
        let truth = Isometry3::new(Vector3::new(0.03, 0.02, 1.1), Vector3::new(0.5, 0.3, -0.2));
        let points: Vec<Point3<f64>> = (0..40)
            .map(|i| {
                Point3::new(
                    ((i * 7) % 11) as f64 * 0.01 - 0.05,
                    ((i * 5) % 9) as f64 * 0.012 - 0.05,
                    ((i * 3) % 7) as f64 * 0.01,
                )
            })
            .collect();
        let correspondences: Vec<Correspondence> =
            points.iter().map(|p| Correspondence::point(*p, cam.project(&(truth * p)).unwrap())).collect();
        let start = perturb(&truth, &Vector6::new(0.05, -0.04, 0.03, 0.01, -0.02, 0.03));
        let active = vec![true; correspondences.len()];
        let s = solve(&cam, &correspondences, &active, &start, &LmConfig::default());
        assert!(s.converged);
        assert!((s.camera_from_target.translation.vector - truth.translation.vector).norm() < 1e-9);
        assert!(s.camera_from_target.rotation.angle_to(&truth.rotation) < 1e-9);
    }
}
