//! Refinement of a marker target's corner positions from images whose `camera_from_target` is known from
//! the laser tracker (the paper's Section 2.5, Eqs. 28-30): the printed target never matches its CAD model,
//! and the reprojection error of the tracker-posed corners says where each corner really is.
//!
//! Two optimisers of the same cost (the squared reprojection error of every detected corner, each sample
//! masked to the corners it saw, Eq. 28):
//! - [`RefineMethod::Adam`], the paper's: Adam steps on all corners, one sample at a time, over several
//!   passes through the samples;
//! - [`RefineMethod::Lm`]: with the poses fixed by the tracker the corners decouple, so each corner is a small
//!   3-parameter least-squares problem over every sample that saw it, solved by Levenberg-Marquardt with
//!   Huber weights (corners wrongly detected in a few images do not pull it). The tracker fixes the gauge;
//!   no planarity is imposed, so a bent or tilted print is recovered as it is. Converges in a few
//!   iterations to the least-squares optimum.
//!
//! Corners seen in fewer than [`RefineConfig::min_views`] samples keep their CAD position.

use nalgebra::{Isometry3, Matrix3, Point3, Vector2, Vector3};
use serde::Serialize;

use crate::aruco::Detection;
use crate::camera::Camera;
use crate::target::Target;
use crate::{Error, Result};

/// One image's evidence: the tracker-derived pose and the detected markers.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// `camera_from_target` from the tracker chain (Eq. 30).
    pub camera_from_target: Isometry3<f64>,
    /// The markers detected in the image.
    pub detections: Vec<Detection>,
}

/// Which optimiser.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum RefineMethod {
    /// The paper's: Adam, progressively over the samples.
    Adam,
    /// Per-corner Levenberg-Marquardt over all samples at once.
    Lm,
}

/// Settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineConfig {
    /// The optimiser.
    pub method: RefineMethod,
    /// Samples with fewer target corners than this are skipped.
    pub min_corners: usize,
    /// Corners seen in fewer samples keep their CAD position.
    pub min_views: usize,
    /// Adam: passes through the samples.
    pub adam_epochs: usize,
    /// Adam: step size, metres.
    pub adam_learning_rate_m: f64,
    /// LM: iterations per corner.
    pub lm_iterations: usize,
    /// LM: Huber threshold of the reprojection error, pixels.
    pub huber_px: f64,
    /// LM: how far a corner is expected to lie from its CAD position (standard deviation per axis, mm): a
    /// prior that keeps corners seen from a narrow range of directions, whose depth the images hardly fix,
    /// near the design instead of letting noise move them.
    pub prior_mm: f64,
    /// LM: the corners' detection noise (pixels), weighing the prior against the images.
    pub corner_noise_px: f64,
    /// A detected marker whose corners lie further than this (RMS, pixels) from the CAD corners posed by the
    /// tracker is wrong (partly hidden, misread) and left out: construction errors move corners by a
    /// fraction of that.
    pub outlier_px: f64,
    /// After a first solve, markers further than this (RMS, pixels) from the refined corners are left out
    /// too and the corners solved again.
    pub final_outlier_px: f64,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            method: RefineMethod::Lm,
            min_corners: 8,
            min_views: 3,
            adam_epochs: 30,
            adam_learning_rate_m: 2e-5,
            lm_iterations: 15,
            huber_px: 2.0,
            prior_mm: 0.5,
            corner_noise_px: 0.2,
            outlier_px: 1.5,
            final_outlier_px: 0.5,
        }
    }
}

/// Mean, largest and smallest of the per-sample reprojection MSE (pixels^2), the paper's Fig. 10.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct MseStats {
    /// Mean over the samples.
    pub mean: f64,
    /// Largest.
    pub max: f64,
    /// Smallest.
    pub min: f64,
}

/// What a refinement did.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RefineReport {
    /// Samples used.
    pub samples_used: usize,
    /// Samples skipped for having fewer than `min_corners` target corners.
    pub samples_skipped_few_corners: usize,
    /// Detections of ids the target does not have (ignored).
    pub unknown_detections: usize,
    /// Detections left out as wrong (further than `outlier_px` from the posed CAD corners, or than
    /// `final_outlier_px` from the first solve's).
    pub outlier_detections: usize,
    /// Corners moved (seen often enough).
    pub corners_refined: usize,
    /// Per-sample reprojection MSE with the CAD corners.
    pub before: MseStats,
    /// The same with the refined corners.
    pub after: MseStats,
}

/// One corner's sightings: (sample, observed pixel).
type Sightings = Vec<(usize, Vector2<f64>)>;

/// Refines `target`'s corners from `observations`; returns the refined target and the report.
pub fn refine_target(
    camera: &Camera,
    target: &Target,
    observations: &[Observation],
    config: &RefineConfig,
) -> Result<(Target, RefineReport)> {
    if config.min_views == 0
        || config.min_corners == 0
        || !(config.huber_px > 0.0 && config.prior_mm > 0.0 && config.corner_noise_px > 0.0)
    {
        return Err(Error::config(
            "refine",
            "min_views, min_corners, huber_px, prior_mm and corner_noise_px must be positive",
        ));
    }
    let corners = target.markers.len() * 4;
    let mut sightings: Vec<Sightings> = vec![Vec::new(); corners];
    let mut poses = Vec::new();
    let (mut skipped, mut unknown, mut outliers) = (0, 0, 0);
    for o in observations {
        let known: Vec<(usize, &Detection)> = o
            .detections
            .iter()
            .filter_map(|d| target.markers.iter().position(|m| m.id == d.id).map(|i| (i, d)))
            .collect();
        unknown += o.detections.len() - known.len();
        let before = known.len();
        let known: Vec<(usize, &Detection)> = known
            .into_iter()
            .filter(|(i, d)| {
                let m = &target.markers[*i];
                let sq: f64 = (m.corners_m.iter().zip(&d.corners_px))
                    .map(|(p, uv)| {
                        camera
                            .project(&(o.camera_from_target * p))
                            .map_or(f64::INFINITY, |q| (q - uv).norm_squared())
                    })
                    .sum();
                (sq / 4.0).sqrt() <= config.outlier_px
            })
            .collect();
        outliers += before - known.len();
        let mut ids: Vec<u32> = known.iter().map(|(_, d)| d.id).collect();
        ids.sort_unstable();
        ids.dedup();
        if known.len() * 4 < config.min_corners || ids.len() != known.len() {
            skipped += 1;
            continue;
        }
        let sample = poses.len();
        poses.push(o.camera_from_target);
        for (i, d) in known {
            for (k, uv) in d.corners_px.iter().enumerate() {
                sightings[4 * i + k].push((sample, uv.coords));
            }
        }
    }
    if poses.is_empty() {
        return Err(Error::config(
            "refine-target recording",
            format!(
                "no usable sample: {} skipped with fewer than {} target corners (of {})",
                skipped,
                config.min_corners,
                observations.len()
            ),
        ));
    }
    let cad: Vec<Point3<f64>> = target.markers.iter().flat_map(|m| m.corners_m).collect();
    let optimise = |sightings: &[Sightings]| -> (Vec<Point3<f64>>, Vec<bool>) {
        let mut refined = cad.clone();
        let movable: Vec<bool> = sightings.iter().map(|s| s.len() >= config.min_views).collect();
        match config.method {
            RefineMethod::Lm => {
                for c in 0..corners {
                    if movable[c] {
                        refined[c] = refine_corner(camera, &poses, &sightings[c], cad[c], config);
                    }
                }
            }
            RefineMethod::Adam => adam(camera, &poses, sightings, &movable, &mut refined, config),
        }
        (refined, movable)
    };
    // Round one against the CAD corners' loose bound; round two drops the markers the refined corners
    // still miss by more than the tight bound (a marker cut by the face in front of it keeps corners off
    // by a pixel that round one's bound lets through) and solves again from the design.
    let (first, _) = optimise(&sightings);
    outliers += drop_disagreeing_markers(camera, &poses, &mut sightings, &first, config.final_outlier_px);
    let (refined, movable) = optimise(&sightings);
    let before = mse_stats(camera, &poses, &sightings, &cad);
    let after = mse_stats(camera, &poses, &sightings, &refined);
    let mut out = target.clone();
    for (i, m) in out.markers.iter_mut().enumerate() {
        for k in 0..4 {
            m.corners_m[k] = refined[4 * i + k];
        }
    }
    let report = RefineReport {
        samples_used: poses.len(),
        samples_skipped_few_corners: skipped,
        unknown_detections: unknown,
        outlier_detections: outliers,
        corners_refined: movable.iter().filter(|m| **m).count(),
        before,
        after,
    };
    Ok((out, report))
}

/// Removes the sightings of every (sample, marker) whose corners reproject further than `bound_px` (RMS)
/// from `corners`; returns how many markers' sightings went.
fn drop_disagreeing_markers(
    camera: &Camera,
    poses: &[Isometry3<f64>],
    sightings: &mut [Sightings],
    corners: &[Point3<f64>],
    bound_px: f64,
) -> usize {
    let mut sums = std::collections::HashMap::<(usize, usize), (f64, usize)>::new();
    for (c, list) in sightings.iter().enumerate() {
        for (s, uv) in list {
            let e = camera
                .project(&(poses[*s] * corners[c]))
                .map_or(f64::INFINITY, |q| (q.coords - uv).norm_squared());
            let entry = sums.entry((*s, c / 4)).or_insert((0.0, 0));
            entry.0 += e;
            entry.1 += 1;
        }
    }
    let bad: std::collections::HashSet<(usize, usize)> = sums
        .iter()
        .filter(|(_, (sum, n))| (sum / *n as f64).sqrt() > bound_px)
        .map(|(key, _)| *key)
        .collect();
    for (c, list) in sightings.iter_mut().enumerate() {
        list.retain(|(s, _)| !bad.contains(&(*s, c / 4)));
    }
    bad.len()
}

/// The residual (projected minus observed, pixels) and its Jacobian with respect to the corner (pixels per
/// metre, by central differences through the full camera model).
fn residual_and_jacobian(
    camera: &Camera,
    pose: &Isometry3<f64>,
    point: &Point3<f64>,
    observed: &Vector2<f64>,
) -> Option<(Vector2<f64>, nalgebra::Matrix2x3<f64>)> {
    let project = |p: &Point3<f64>| camera.project(&(pose * p)).map(|q| q.coords);
    let r = project(point)? - observed;
    let h = 1e-6;
    let mut j = nalgebra::Matrix2x3::zeros();
    for a in 0..3 {
        let mut e = Vector3::zeros();
        e[a] = h;
        let plus = project(&(point + e))?;
        let minus = project(&(point - e))?;
        j.set_column(a, &((plus - minus) / (2.0 * h)));
    }
    Some((r, j))
}

/// Levenberg-Marquardt with Huber weights on one corner.
fn refine_corner(
    camera: &Camera,
    poses: &[Isometry3<f64>],
    sightings: &Sightings,
    start: Point3<f64>,
    config: &RefineConfig,
) -> Point3<f64> {
    let prior = (config.corner_noise_px / (config.prior_mm / 1000.0)).powi(2);
    let cost = |p: &Point3<f64>| -> f64 {
        let images: f64 = sightings
            .iter()
            .map(|(s, uv)| match camera.project(&(poses[*s] * p)) {
                Some(q) => huber((q.coords - uv).norm(), config.huber_px),
                None => f64::INFINITY,
            })
            .sum();
        images + 0.5 * prior * (p - start).norm_squared()
    };
    let mut x = start;
    let mut current = cost(&x);
    let mut lambda = 1e-3;
    for _ in 0..config.lm_iterations {
        let mut h = Matrix3::identity() * prior;
        let mut g = (x - start) * prior;
        for (s, uv) in sightings {
            let Some((r, j)) = residual_and_jacobian(camera, &poses[*s], &x, uv) else { continue };
            let n = r.norm();
            let w = if n <= config.huber_px { 1.0 } else { config.huber_px / n };
            h += w * j.transpose() * j;
            g += w * j.transpose() * r;
        }
        let mut improved = false;
        for _ in 0..8 {
            let mut damped = h;
            for a in 0..3 {
                damped[(a, a)] += lambda * h[(a, a)].max(1e-9);
            }
            let Some(step) = damped.lu().solve(&(-g)) else { break };
            let candidate = x + step;
            let c = cost(&candidate);
            if c < current {
                x = candidate;
                current = c;
                lambda = (lambda / 3.0).max(1e-9);
                improved = true;
                if step.norm() < 1e-9 {
                    return x;
                }
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
    }
    x
}

/// The Huber cost of a residual of length `r`.
fn huber(r: f64, k: f64) -> f64 {
    if r <= k { 0.5 * r * r } else { k * (r - 0.5 * k) }
}

/// The paper's optimiser: Adam on the corners, one sample's masked mean squared error at a time.
fn adam(
    camera: &Camera,
    poses: &[Isometry3<f64>],
    sightings: &[Sightings],
    movable: &[bool],
    corners: &mut [Point3<f64>],
    config: &RefineConfig,
) {
    // Per sample, the corners it saw.
    let mut by_sample: Vec<Vec<(usize, Vector2<f64>)>> = vec![Vec::new(); poses.len()];
    for (c, list) in sightings.iter().enumerate() {
        if movable[c] {
            for (s, uv) in list {
                by_sample[*s].push((c, *uv));
            }
        }
    }
    let (b1, b2, eps) = (0.9, 0.999, 1e-12);
    let mut m = vec![Vector3::zeros(); corners.len()];
    let mut v = vec![Vector3::zeros(); corners.len()];
    let mut t = vec![0i32; corners.len()];
    for _ in 0..config.adam_epochs {
        for (s, seen) in by_sample.iter().enumerate() {
            let n = seen.len().max(1) as f64;
            for (c, uv) in seen {
                let Some((r, j)) = residual_and_jacobian(camera, &poses[s], &corners[*c], uv) else {
                    continue;
                };
                let grad = 2.0 / n * j.transpose() * r;
                t[*c] += 1;
                m[*c] = b1 * m[*c] + (1.0 - b1) * grad;
                v[*c] = b2 * v[*c] + (1.0 - b2) * grad.component_mul(&grad);
                let mh = m[*c] / (1.0 - b1.powi(t[*c]));
                let vh = v[*c] / (1.0 - b2.powi(t[*c]));
                let step = mh.zip_map(&vh, |a, b| a / (b.sqrt() + eps));
                corners[*c] -= config.adam_learning_rate_m * step;
            }
        }
    }
}

/// Per-sample MSE statistics of `corners` under the sightings.
fn mse_stats(
    camera: &Camera,
    poses: &[Isometry3<f64>],
    sightings: &[Sightings],
    corners: &[Point3<f64>],
) -> MseStats {
    let mut sum = vec![0.0; poses.len()];
    let mut count = vec![0usize; poses.len()];
    for (c, list) in sightings.iter().enumerate() {
        for (s, uv) in list {
            if let Some(q) = camera.project(&(poses[*s] * corners[c])) {
                sum[*s] += (q.coords - uv).norm_squared();
                count[*s] += 1;
            }
        }
    }
    let mse: Vec<f64> = sum.iter().zip(&count).filter(|(_, n)| **n > 0).map(|(s, n)| s / *n as f64).collect();
    if mse.is_empty() {
        return MseStats::default();
    }
    MseStats {
        mean: mse.iter().sum::<f64>() / mse.len() as f64,
        max: mse.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        min: mse.iter().copied().fold(f64::INFINITY, f64::min),
    }
}

/// RMS distance between corresponding corners of two targets with the same markers, metres.
pub fn corner_rms_m(a: &Target, b: &Target) -> Result<f64> {
    let mut sum = 0.0;
    let mut n = 0usize;
    for m in &a.markers {
        let other =
            b.marker(m.id).ok_or_else(|| Error::config("truth target", format!("has no marker {}", m.id)))?;
        for (p, q) in m.corners_m.iter().zip(&other.corners_m) {
            sum += (p - q).norm_squared();
            n += 1;
        }
    }
    Ok((sum / n.max(1) as f64).sqrt())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests fail loudly")]
    use super::*;
    use crate::target::five_face::FiveFaceConfig;
    use nalgebra::{Point2, Translation3, UnitQuaternion};

    /// A deterministic pseudo-random value in [-1, 1).
    fn noise(k: usize) -> f64 {
        let mut z = (k as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ 0x5851_f42d;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    /// The CAD target, a built one with corner errors of about 0.3 mm, a camera and views of the built one
    /// turned about three axes, with corner noise of `pixel_noise` px.
    fn setup(pixel_noise: f64) -> (Camera, Target, Target, Vec<Observation>) {
        let cad = FiveFaceConfig::default().build();
        let mut built = cad.clone();
        let mut k = 0;
        for m in &mut built.markers {
            for c in &mut m.corners_m {
                *c += Vector3::new(noise(k), noise(k + 1), noise(k + 2)) * 0.3e-3 * 3f64.sqrt();
                k += 3;
            }
        }
        let camera = Camera::pinhole(640, 480, 1250.0, 1250.0, 319.5, 239.5);
        let mut observations = Vec::new();
        for i in 0..90 {
            let axis = [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()][i / 30];
            let angle = 0.5 * (std::f64::consts::TAU * (i % 30) as f64 / 30.0).sin();
            let pose = Isometry3::from_parts(
                Translation3::new(0.0, 0.0, 1.2),
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 2.5)
                    * UnitQuaternion::from_axis_angle(&axis, angle),
            );
            let camera_in_target = pose.inverse() * Point3::origin();
            let mut detections = Vec::new();
            for m in &built.markers {
                if m.normal().dot(&(camera_in_target - m.centre()))
                    <= 0.2 * (camera_in_target - m.centre()).norm()
                {
                    continue;
                }
                let mut corners_px = [Point2::origin(); 4];
                for (j, c) in m.corners_m.iter().enumerate() {
                    let p = camera.project(&(pose * c)).unwrap();
                    corners_px[j] = p + Vector2::new(noise(k), noise(k + 1)) * pixel_noise;
                    k += 2;
                }
                detections.push(Detection { id: m.id, corners_px, bit_errors: 0, edge_rms_px: None });
            }
            observations.push(Observation { camera_from_target: pose, detections });
        }
        (camera, cad, built, observations)
    }

    /// `target` with only the markers seen in at least a third of the observations (the others' depth is
    /// hardly fixed by the images, and the prior keeps them near the design).
    fn seen(target: &Target, observations: &[Observation]) -> Target {
        let mut t = target.clone();
        t.markers.retain(|m| {
            3 * observations.iter().filter(|o| o.detections.iter().any(|d| d.id == m.id)).count()
                >= observations.len()
        });
        t
    }

    #[test]
    fn lm_recovers_the_built_corners_and_adam_improves() {
        let (camera, cad, built, observations) = setup(0.1);
        let before = corner_rms_m(&seen(&cad, &observations), &built).unwrap();
        let (refined, report) =
            refine_target(&camera, &cad, &observations, &RefineConfig::default()).unwrap();
        let after = corner_rms_m(&seen(&refined, &observations), &built).unwrap();
        assert!(before > 0.25e-3, "{before}");
        assert!(after < 0.03e-3, "LM: {before} -> {after} m, {} corners refined", report.corners_refined);
        assert!(report.after.mean < 0.5 * report.before.mean, "{report:?}");
        assert_eq!(report.samples_used, 90);

        let config = RefineConfig { method: RefineMethod::Adam, ..RefineConfig::default() };
        let (adam, adam_report) = refine_target(&camera, &cad, &observations, &config).unwrap();
        let adam_after = corner_rms_m(&seen(&adam, &observations), &built).unwrap();
        assert!(adam_after < 0.8 * before, "Adam: {before} -> {adam_after} m");
        assert!(adam_report.after.mean < adam_report.before.mean);
        assert!(after < adam_after, "LM {after} should beat Adam {adam_after}");
    }

    #[test]
    fn unusable_recordings_are_errors_and_thin_samples_are_counted() {
        let (camera, cad, _, mut observations) = setup(0.1);
        for o in observations.iter_mut().skip(1) {
            o.detections.truncate(1);
        }
        let (_, report) = refine_target(&camera, &cad, &observations, &RefineConfig::default()).unwrap();
        assert_eq!(report.samples_skipped_few_corners, 89);
        observations[0].detections.truncate(1);
        let error = refine_target(&camera, &cad, &observations, &RefineConfig::default()).unwrap_err();
        assert!(error.to_string().contains("no usable sample"), "{error}");
    }
}
