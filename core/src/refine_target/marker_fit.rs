//! One marker's refinement as a problem of [`crate::lsq`]: a printed square placed with some error. Its 18
//! parameters are a rigid motion of the marker's CAD square about its centre (a rotation vector, then a
//! translation) and an offset of each corner (12), with a Gaussian prior on each: the placement within
//! [`RefineConfig::prior_mm`], the corners within [`RefineConfig::shape_prior_mm`] of the moved square.
//! A marker seen in many images moves every corner where the images put it (a bent or stretched print is
//! recovered as it is); one seen in a few, from a narrow range of directions, keeps its square shape, whose
//! size in the image fixes the depth a single corner's rays hardly do. The tracker's poses fix the gauge.
//! Residuals are the corners' reprojection errors under those poses, Huber-weighted (corners wrongly
//! detected in a few images do not pull it), each sighting weighed by its view and counted as its junction
//! says ([`Counted`]).

use nalgebra::{Isometry3, Matrix2x3, Matrix3, Point3, SMatrix, SVector, UnitQuaternion, Vector2, Vector3};

use super::RefineConfig;
use super::sightings::Sightings;
use crate::camera::Camera;
use crate::lsq::{self, Huber, LmConfig, NormalEquations, Problem};
use crate::target::Counted;

/// The marker's parameters.
type Params = SVector<f64, 18>;

/// The initial damping of a marker's solve: its normal equations are dominated by the priors' diagonal,
/// so the first step can be nearly Gauss-Newton's.
const INITIAL_DAMPING: f64 = 1e-3;

/// The residual (projected minus observed, pixels) of a corner at `point` seen at `observed` under `pose`,
/// and its Jacobian with respect to the corner (pixels per metre, the camera model's analytic one carried
/// through the pose's rotation); `None` behind the camera.
pub fn corner_residual(
    camera: &Camera,
    pose: &Isometry3<f64>,
    point: &Point3<f64>,
    observed: &Vector2<f64>,
) -> Option<(Vector2<f64>, Matrix2x3<f64>)> {
    let (q, j_camera) = camera.project_with_jacobian(&(pose * point))?;
    Some((q.coords - observed, j_camera * pose.rotation.to_rotation_matrix().matrix()))
}

/// The corners of a marker for parameters `x`: its CAD square `cad` turned by `x[0..3]` (rotation vector)
/// about its centre and moved by `x[3..6]`, then each corner `k` by `x[6 + 3 k..9 + 3 k]` (metres).
fn marker_corners(cad: &[Point3<f64>], x: &Params) -> [Point3<f64>; 4] {
    let centre = Point3::from(cad.iter().map(|p| p.coords).sum::<Vector3<f64>>() / 4.0);
    let turn = UnitQuaternion::from_scaled_axis(Vector3::new(x[0], x[1], x[2]));
    let shift = Vector3::new(x[3], x[4], x[5]);
    std::array::from_fn(|k| {
        let offset = Vector3::new(x[6 + 3 * k], x[7 + 3 * k], x[8 + 3 * k]);
        centre + turn * (cad[k] - centre) + shift + offset
    })
}

/// `d corner / d rotation vector` of each corner at `x`, by central differences of the turn (the motion
/// is small, so the difference step is far below its curvature).
fn turn_jacobian(cad: &[Point3<f64>], x: &Params) -> [Matrix3<f64>; 4] {
    let h = 1e-7;
    let mut jacobian = [Matrix3::zeros(); 4];
    for a in 0..3 {
        let (mut plus, mut minus) = (*x, *x);
        plus[a] += h;
        minus[a] -= h;
        let (p, m) = (marker_corners(cad, &plus), marker_corners(cad, &minus));
        for k in 0..4 {
            jacobian[k].set_column(a, &((p[k] - m[k]) / (2.0 * h)));
        }
    }
    jacobian
}

/// `d corner k / d parameters`: `[turn | I | I at the corner's offset]`.
fn corner_jacobian(turn: &Matrix3<f64>, k: usize) -> SMatrix<f64, 3, 18> {
    let mut a = SMatrix::<f64, 3, 18>::zeros();
    a.fixed_view_mut::<3, 3>(0, 0).copy_from(turn);
    a.fixed_view_mut::<3, 3>(0, 3).copy_from(&Matrix3::identity());
    a.fixed_view_mut::<3, 3>(0, 6 + 3 * k).copy_from(&Matrix3::identity());
    a
}

/// The sightings of one marker's four corners (the same samples in the same order), how each counts and
/// its view weight.
#[derive(Clone, Copy, Debug)]
pub struct MarkerEvidence<'a> {
    /// The camera.
    pub camera: &'a Camera,
    /// Every sample's `camera_from_target`.
    pub poses: &'a [Isometry3<f64>],
    /// Per corner, its sightings.
    pub sightings: &'a [Sightings],
    /// Per corner and sighting, how its residual counts.
    pub counted: &'a [Vec<Counted>],
    /// Per corner and sighting, its weight.
    pub weights: &'a [Vec<f64>],
    /// The marker's four CAD corners.
    pub cad: &'a [Point3<f64>],
}

/// The marker's problem: its evidence, the priors' weights and the robust kernel.
struct MarkerProblem<'a> {
    evidence: MarkerEvidence<'a>,
    prior: Params,
    huber: Huber,
}

impl MarkerEvidence<'_> {
    /// `visit` on each sighting of `corners`: the corner `k`, its residual and Jacobian with respect to the
    /// corner, how it counts and its weight. A sighting behind the camera ends the visit (`false`) when
    /// `strict`, and is passed over otherwise.
    fn each(
        &self,
        corners: &[Point3<f64>; 4],
        strict: bool,
        mut visit: impl FnMut(usize, Vector2<f64>, &Matrix2x3<f64>, &Counted, f64),
    ) -> bool {
        for (k, list) in self.sightings.iter().enumerate() {
            for (((s, uv), counted), weight) in list.iter().zip(&self.counted[k]).zip(&self.weights[k]) {
                match corner_residual(self.camera, &self.poses[*s], &corners[k], uv) {
                    Some((r, j_point)) => visit(k, r, &j_point, counted, *weight),
                    None if strict => return false,
                    None => {}
                }
            }
        }
        true
    }
}

impl Problem<18> for MarkerProblem<'_> {
    type State = Params;

    fn linearise(&self, x: &Params) -> NormalEquations<18> {
        let corners = marker_corners(self.evidence.cad, x);
        let turn = turn_jacobian(self.evidence.cad, x);
        let mut equations = NormalEquations::new();
        let defined = self.evidence.each(&corners, true, |k, r, j_point, counted, weight| {
            let j = j_point * corner_jacobian(&turn[k], k);
            let (rows, n) = counted.rows(&r, &j);
            equations.add(&rows[..n], weight, &self.huber);
        });
        if !defined {
            return NormalEquations::undefined();
        }
        equations.add_prior(&self.prior, x);
        equations
    }

    fn retract(&self, x: &Params, step: &Params) -> Params {
        x + step
    }
}

/// One refined marker: its corners, their RMS reprojection error (pixels, per counted component) and the
/// largest corner uncertainty (mm, see [`MarkerFit::sigma_mm`](super::MarkerFit::sigma_mm)).
#[derive(Clone, Copy, Debug)]
pub struct RefinedMarker {
    /// The corners.
    pub corners: [Point3<f64>; 4],
    /// RMS reprojection error over the sightings, pixels.
    pub residual_px: f64,
    /// The largest corner's 1-sigma position uncertainty, mm.
    pub sigma_mm: f64,
}

/// Solves one marker from its evidence.
pub fn refine_marker(evidence: MarkerEvidence<'_>, config: &RefineConfig) -> RefinedMarker {
    let cad = evidence.cad;
    let centre = Point3::from(cad.iter().map(|p| p.coords).sum::<Vector3<f64>>() / 4.0);
    let radius = cad.iter().map(|p| (p - centre).norm()).fold(0.0, f64::max).max(1e-6);
    // Prior weights (pixels^2 per parameter^2): the placement within prior_mm (a turn that moves the
    // corners as far), each corner within shape_prior_mm of the moved square.
    let weight = |sigma_m: f64| (config.corner_noise_px / sigma_m).powi(2);
    let mut prior = Params::zeros();
    for a in 0..3 {
        prior[a] = weight(config.prior_mm / 1000.0 / radius);
        prior[3 + a] = weight(config.prior_mm / 1000.0);
    }
    for a in 6..18 {
        prior[a] = weight(config.shape_prior_mm / 1000.0);
    }
    let problem = MarkerProblem { evidence, prior, huber: Huber { threshold: config.huber_px } };
    let lm = LmConfig {
        max_iterations: config.lm_iterations,
        initial_damping: INITIAL_DAMPING,
        ..LmConfig::default()
    };
    let solution = lsq::solve(&problem, &Params::zeros(), &lm);
    let corners = marker_corners(cad, &solution.state);
    // The corners' covariance: the measured residual's variance (weighted: that of a face-on view, which
    // the weights scale) times the inverse normal matrix, carried to each corner.
    let (mut sum, mut weighted, mut n) = (0.0, 0.0, 0usize);
    evidence.each(&corners, false, |_, r, _, counted, weight| {
        let squared = counted.residual(r).norm_squared();
        sum += squared;
        weighted += weight * squared;
        n += counted.residuals();
    });
    let residual_px = (sum / n.max(1) as f64).sqrt();
    let variance = (weighted / n.max(1) as f64).max(1e-6);
    let turn = turn_jacobian(cad, &solution.state);
    let sigma_mm = solution.covariance(variance).map_or(f64::INFINITY, |covariance| {
        (0..4)
            .map(|k| {
                let a = corner_jacobian(&turn[k], k);
                (a * covariance * a.transpose()).trace().sqrt() * 1000.0
            })
            .fold(0.0, f64::max)
    });
    RefinedMarker { corners, residual_px, sigma_mm }
}
