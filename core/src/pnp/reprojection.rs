//! The reprojection residual of the pose (the paper's Eqs. 5-10) and the pose problem of
//! [`crate::lsq`]: `camera_from_target` from corners seen at known target points.
//!
//! Parameters: a perturbation `(w, v)` applied on the left, `camera_from_target <- exp(w, v) *
//! camera_from_target`, so a target point `p` seen at `q = R p + t` moves to `q + w x q + v` to first order,
//! and `d q / d (w, v) = [-[q]x | I]`. Residuals are `project(q) - observed` in pixels, in the order of the
//! correspondences: two per corner, or one for a junction corner counted across its side edge
//! ([`Counted`]).

use nalgebra::{
    Isometry3, Matrix3, Point2, Point3, SMatrix, Translation3, UnitQuaternion, Vector2, Vector3, Vector6,
};

use crate::camera::Camera;
use crate::lsq::{self, LmConfig, NormalEquations, Problem, Quadratic};
use crate::target::Counted;

/// A 3D point of the target and where it was seen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Correspondence {
    /// Point in the target frame, metres.
    pub point_in_target: Point3<f64>,
    /// Observed pixel.
    pub observed_px: Point2<f64>,
    /// The part of the residual that counts.
    pub counted: Counted,
}

impl Correspondence {
    /// A correspondence whose whole residual counts.
    pub fn point(point_in_target: Point3<f64>, observed_px: Point2<f64>) -> Self {
        Self { point_in_target, observed_px, counted: Counted::Whole }
    }
}

/// A solve of the pose problem.
pub type PoseSolution = lsq::Solution<Isometry3<f64>, 6>;

/// The residual (pixels) of one correspondence under a pose, the part that counts; `None` behind the
/// camera.
pub fn residual(camera: &Camera, pose: &Isometry3<f64>, c: &Correspondence) -> Option<Vector2<f64>> {
    camera.project(&(pose * c.point_in_target)).map(|p| c.counted.residual(p - c.observed_px))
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
    Some(match c.counted {
        Counted::Across(n) => (n * n.dot(&(uv - c.observed_px)), n * (n.transpose() * j)),
        Counted::Whole => (uv - c.observed_px, j),
    })
}

/// Applies the perturbation `delta = (w, v)` on the left.
pub fn perturb(pose: &Isometry3<f64>, delta: &Vector6<f64>) -> Isometry3<f64> {
    let w = Vector3::new(delta[0], delta[1], delta[2]);
    let v = Vector3::new(delta[3], delta[4], delta[5]);
    Isometry3::from_parts(Translation3::from(v), UnitQuaternion::from_scaled_axis(w)) * pose
}

/// The pose of a target from the `active` ones of its `correspondences`, seen by `camera`.
#[derive(Clone, Copy, Debug)]
pub struct PoseProblem<'a> {
    /// The camera.
    pub camera: &'a Camera,
    /// Target points and where they were seen.
    pub correspondences: &'a [Correspondence],
    /// Which correspondences count (as many flags as correspondences).
    pub active: &'a [bool],
}

impl Problem<6> for PoseProblem<'_> {
    type State = Isometry3<f64>;

    /// One pass over the active correspondences (undefined if a point is behind the camera). Per row `a` of
    /// `d pixel / d q`, the Jacobian row is `[q x a, a]` (`d q / d w = -[q]x`, and `a . (w x q) = w . (q x
    /// a)`).
    fn linearise(&self, pose: &Isometry3<f64>) -> NormalEquations<6> {
        let (r, t): (Matrix3<f64>, Vector3<f64>) =
            (*pose.rotation.to_rotation_matrix().matrix(), pose.translation.vector);
        let mut equations = NormalEquations::new();
        for (c, &on) in self.correspondences.iter().zip(self.active) {
            if !on {
                continue;
            }
            let p = c.point_in_target.coords;
            let q = Point3::new(
                r[(0, 0)] * p.x + r[(0, 1)] * p.y + r[(0, 2)] * p.z + t.x,
                r[(1, 0)] * p.x + r[(1, 1)] * p.y + r[(1, 2)] * p.z + t.y,
                r[(2, 0)] * p.x + r[(2, 1)] * p.y + r[(2, 2)] * p.z + t.z,
            );
            let Some((uv, a)) = self.camera.project_with_jacobian(&q) else {
                return NormalEquations::undefined();
            };
            let residual = Vector2::new(uv.x - c.observed_px.x, uv.y - c.observed_px.y);
            let (rows, count) = c.counted.rows(&residual, &a);
            let rows = rows.map(|([ax, ay, az], e)| {
                ([q.y * az - q.z * ay, q.z * ax - q.x * az, q.x * ay - q.y * ax, ax, ay, az], e)
            });
            equations.add(&rows[..count], 1.0, &Quadratic);
        }
        equations
    }

    fn retract(&self, pose: &Isometry3<f64>, step: &Vector6<f64>) -> Isometry3<f64> {
        perturb(pose, step)
    }
}

/// Minimises the reprojection error of the `active` correspondences from `initial`.
pub fn solve(
    camera: &Camera,
    correspondences: &[Correspondence],
    active: &[bool],
    initial: &Isometry3<f64>,
    config: &LmConfig,
) -> PoseSolution {
    lsq::solve(&PoseProblem { camera, correspondences, active }, initial, config)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests fail loudly")]
    use super::*;
    use crate::camera::Distortion;
    use nalgebra::Matrix6;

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
        let across = Correspondence { counted: Counted::Across(Vector2::new(0.6, -0.8)), ..point };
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
        // The problem's normal equations are those of the same residuals and Jacobians.
        let set = [point, across, Correspondence { observed_px: Point2::new(280.0, 230.0), ..across }];
        let problem = PoseProblem { camera: &cam, correspondences: &set, active: &[true; 3] };
        let equations = problem.linearise(&pose);
        let (mut cost, mut jtj, mut jtr) = (0.0, Matrix6::zeros(), Vector6::zeros());
        for c in &set {
            let (r, j) = residual_with_jacobian(&cam, &pose, c).unwrap();
            cost += r.norm_squared();
            jtj += j.transpose() * j;
            jtr += j.transpose() * r;
        }
        assert!((equations.cost() - cost).abs() < 1e-9 * cost, "{} vs {cost}", equations.cost());
        assert!((equations.hessian() - jtj).norm() < 1e-9 * jtj.norm());
        assert!((equations.gradient() - jtr).norm() < 1e-9 * jtr.norm());
        assert_eq!(equations.residuals(), 4, "two for the point, one for each corner across");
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
        assert!((s.state.translation.vector - truth.translation.vector).norm() < 1e-9);
        assert!(s.state.rotation.angle_to(&truth.rotation) < 1e-9);
    }
}
