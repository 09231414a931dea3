//! Refinement of a marker target's corner positions from images whose `camera_from_target` is known from
//! the laser tracker (the paper's Section 2.5, Eqs. 28-30): the printed target never matches its CAD model,
//! and the reprojection error of the tracker-posed corners says where each corner really is.
//!
//! Two optimisers of the cost of Eq. 28 (the squared reprojection error of every detected corner, each
//! sample masked to the corners it saw):
//! - [`RefineMethod::Adam`], the paper's: Adam steps on all corners, one sample at a time, over several
//!   passes through the samples;
//! - [`RefineMethod::Lm`]: with the poses fixed by the tracker the markers decouple, so each marker is a small
//!   least-squares problem over every sample that saw it, solved by Levenberg-Marquardt with Huber weights
//!   (corners wrongly detected in a few images do not pull it). A marker is a printed square placed with
//!   some error: its parameters are a rigid motion of its CAD square (6) plus an offset of each corner (12)
//!   with a prior of [`RefineConfig::shape_prior_mm`]. A marker seen in many images moves every corner
//!   where the images put it (a bent or stretched print is recovered as it is); one seen in a few, from a
//!   narrow range of directions, keeps its square shape, whose size in the image fixes the depth a single
//!   corner's rays hardly do. The tracker fixes the gauge. Converges in a few iterations. At a junction
//!   corner (one that stands on another face, [`Target::junction_corners`]: the low edge of a wedge) only
//!   the residual across the marker's side edge counts ([`RefineConfig::junctions`]): where the print
//!   meets the other surface the detected edge is where the two meet (a face in front cuts it, a gap or the
//!   other face's shading moves it), so the corner slides along the side edges by the same amount in every
//!   view, and a fit of the whole residual moves the corner there. Across the side edge the image still
//!   fixes it; along it the printed square does. Each sighting weighs by how squarely its marker faces
//!   the camera ([`RefineConfig::view_weight_power`]): grazing views place corners worse.
//!
//! Optionally, detections that the target's own geometry makes unreliable are left out before either
//! optimiser sees them (with the CAD target posed by the tracker): a marker seen at more than
//! [`RefineConfig::max_view_angle_deg`] from its normal, or with another marker's print nearer its outline
//! in the image than [`RefineConfig::min_gap_cells`] of its cells (the quiet zone a detector needs to place
//! the border: on the five-face target the wedges' markers meet their neighbours' across a corner with a
//! fraction of a cell between, and such detections are off by a tenth of a pixel and more, always the
//! same way). That recovers the printed geometry more closely for the markers seen well, but refines fewer
//! of them; with [`RefineConfig::min_clean_views`] a marker seen cleanly too seldom keeps all its
//! detections instead. Keeping every detection (the default) lets the refined corners absorb the detector's
//! consistent errors too, which is what the pose solved from such images needs (on the twin the validation
//! pose is better with a target refined from every detection than from the clean ones alone).
//!
//! Markers seen in fewer than [`RefineConfig::min_views`] samples keep their CAD corners.

use nalgebra::{Isometry3, Point3, Vector2, Vector3};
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

/// How the detected position of a junction corner (see [`Target::junction_corners`]) counts in the LM cost.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum JunctionResiduals {
    /// Only the residual across the marker's side edge through the corner (the edge that runs from it to a
    /// corner clear of the junction): the image says which line the corner lies on, the printed square says
    /// where along it.
    Across,
    /// The whole residual, as at any other corner.
    Point,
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
    /// LM: iterations per marker.
    pub lm_iterations: usize,
    /// LM: Huber threshold of the reprojection error, pixels.
    pub huber_px: f64,
    /// LM: how far a corner is expected to lie from its CAD position (standard deviation per axis, mm): a
    /// prior that keeps corners seen from a narrow range of directions, whose depth the images hardly fix,
    /// near the design instead of letting noise move them.
    pub prior_mm: f64,
    /// LM: how far a corner is expected to lie from its marker's square moved rigidly (standard deviation
    /// per axis, mm): the print's own distortion. 0.05 is a print true to about 0.1 % of its size; it also
    /// says where along its side edges a junction corner lies (see [`JunctionResiduals::Across`]).
    pub shape_prior_mm: f64,
    /// LM: the corners' detection noise (pixels), weighing the priors against the images.
    pub corner_noise_px: f64,
    /// Detections of a marker seen further than this from its normal (degrees) are left out (90: none;
    /// 60 recovers the printed corners more closely, see the module's doc).
    pub max_view_angle_deg: f64,
    /// Detections of a marker with another marker's print nearer its outline in the image than this many
    /// of its cells (the side over 6) are left out (0: none; 1 with a 60 degree view bound).
    pub min_gap_cells: f64,
    /// With a view mask: a marker with fewer detections than this that pass it keeps all its detections
    /// (0: the mask applies to every marker, which then refines only those seen cleanly in `min_views`).
    pub min_clean_views: usize,
    /// A detected marker whose corners lie further than this (RMS, pixels) from the CAD corners posed by the
    /// tracker is wrong (partly hidden, misread) and left out: construction errors move corners by a
    /// fraction of that.
    pub outlier_px: f64,
    /// After a first solve, markers further than this (RMS, pixels) from the refined corners are left out
    /// too and the corners solved again.
    pub final_outlier_px: f64,
    /// LM: each sighting weighs `cos^p` of its marker's view angle (the angle between the marker's normal
    /// and the line of sight, from the CAD target posed by the tracker), `p` this power (0: all alike): the
    /// inverse variance of a detection error that grows as `1 / cos^(p/2)` from
    /// [`corner_noise_px`](Self::corner_noise_px) face-on, so a marker seen only at grazing angles leans on
    /// the priors more. The detected corners do get worse towards grazing views: on the twin their robust
    /// spread grows as 1 / cos (0.04 px face-on, 0.085 px at 63 deg, 0.14 px at 75 deg) and their
    /// consistent errors faster; 3-4 were the best of 0-8 on three twin calibration recordings (corner RMS
    /// 0.097 -> 0.044 mm on `scenarios/target-calibration.toml`, where equal weights with any shape prior
    /// give 0.076 at best).
    pub view_weight_power: f64,
    /// LM: how junction corners' detections count. With [`JunctionResiduals::Across`] the refined target
    /// names its junctions ([`Target::names_junctions`]), so that the pose counts them the same way.
    pub junctions: JunctionResiduals,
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
            shape_prior_mm: 0.05,
            corner_noise_px: 0.2,
            max_view_angle_deg: 90.0,
            min_gap_cells: 0.0,
            min_clean_views: 0,
            outlier_px: 1.5,
            final_outlier_px: 0.5,
            junctions: JunctionResiduals::Across,
            view_weight_power: 4.0,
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
    /// Detections left out for the view (further than `max_view_angle_deg` from the marker's normal, or
    /// another marker within `min_gap_cells` in the image).
    pub masked_detections: usize,
    /// Corners moved (seen often enough).
    pub corners_refined: usize,
    /// Ids of the markers whose corners moved, in the target's order.
    pub refined_markers: Vec<u32>,
    /// LM: how well the images fix each refined marker.
    pub markers: Vec<MarkerFit>,
    /// Per-sample reprojection MSE with the CAD corners.
    pub before: MseStats,
    /// The same with the refined corners.
    pub after: MseStats,
}

/// How well the images fix one refined marker (LM).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MarkerFit {
    /// Dictionary id.
    pub id: u32,
    /// Samples whose detection of it was used.
    pub views: usize,
    /// RMS reprojection error of its refined corners over those samples, pixels.
    pub residual_px: f64,
    /// The largest of its corners' position uncertainty (1 sigma, RMS over the three axes) given that
    /// residual, mm: large where the views span too narrow a range of directions to fix the depth.
    pub sigma_mm: f64,
}

/// The indices of marker `i`'s corners in the flat corner lists.
fn corners_of(i: usize) -> std::ops::Range<usize> {
    4 * i..4 * i + 4
}

/// The smallest view cosine a sighting's weight is computed from (a marker seen edge-on still counts a
/// little; the detector finds none beyond about 80 degrees).
const MIN_VIEW_COS: f64 = 0.05;

/// One corner's sightings: (sample, observed pixel).
type Sightings = Vec<(usize, Vector2<f64>)>;

/// Per corner, the corner whose side edge a junction corner's residual is measured across (`None`: the
/// whole residual counts): its one neighbour clear of the junction.
fn junction_partners(target: &Target, mode: JunctionResiduals) -> Vec<Option<usize>> {
    let junctions = target.junction_corners();
    (0..4 * target.markers.len())
        .map(|c| {
            let (i, k) = (c / 4, c % 4);
            let partner =
                Target::junction_partner(&junctions[i], k).filter(|_| mode == JunctionResiduals::Across);
            partner.map(|p| 4 * i + p)
        })
        .collect()
}

/// The unit normal, in the image, of the side edge from `corner` to `partner` (CAD positions) posed by
/// `pose`: the direction across which a junction corner's residual counts.
fn across_side(
    camera: &Camera,
    pose: &Isometry3<f64>,
    corner: &Point3<f64>,
    partner: &Point3<f64>,
) -> Option<Vector2<f64>> {
    let a = camera.project(&(pose * corner))?;
    let b = camera.project(&(pose * partner))?;
    let d = (b - a).try_normalize(1e-12)?;
    Some(Vector2::new(-d.y, d.x))
}

/// The squared length of a residual as the cost counts it: across `normal` only, or all of it.
fn counted_squared(r: &Vector2<f64>, normal: Option<&Vector2<f64>>) -> f64 {
    normal.map_or_else(|| r.norm_squared(), |n| n.dot(r).powi(2))
}

/// Refines `target`'s corners from `observations`; returns the refined target and the report.
pub fn refine_target(
    camera: &Camera,
    target: &Target,
    observations: &[Observation],
    config: &RefineConfig,
) -> Result<(Target, RefineReport)> {
    if config.min_views == 0
        || config.min_corners == 0
        || !(config.huber_px > 0.0
            && config.prior_mm > 0.0
            && config.shape_prior_mm > 0.0
            && config.corner_noise_px > 0.0)
    {
        return Err(Error::config(
            "refine",
            "min_views, min_corners, huber_px, prior_mm, shape_prior_mm and corner_noise_px must be positive",
        ));
    }
    if !(config.max_view_angle_deg > 0.0 && config.max_view_angle_deg <= 90.0 && config.min_gap_cells >= 0.0)
    {
        return Err(Error::config(
            "refine",
            format!(
                "max_view_angle_deg must be in (0, 90] and min_gap_cells at least 0 (got {} and {})",
                config.max_view_angle_deg, config.min_gap_cells
            ),
        ));
    }
    if !(config.view_weight_power >= 0.0 && config.view_weight_power <= 16.0) {
        return Err(Error::config(
            "refine",
            format!("view_weight_power must be in [0, 16] (got {})", config.view_weight_power),
        ));
    }
    let corners = target.markers.len() * 4;
    let mut sightings: Vec<Sightings> = vec![Vec::new(); corners];
    // The sightings that the view mask leaves out, per corner, for markers seen cleanly too seldom.
    let mut crowded: Vec<Sightings> = vec![Vec::new(); corners];
    let mut poses = Vec::new();
    let (mut skipped, mut unknown, mut outliers, mut masked) = (0, 0, 0, 0);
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
        let views = MarkerViews::new(camera, target, &o.camera_from_target);
        for (i, d) in known {
            let list = if views.usable(i, config) { &mut sightings } else { &mut crowded };
            for (k, uv) in d.corners_px.iter().enumerate() {
                list[4 * i + k].push((sample, uv.coords));
            }
        }
    }
    for i in 0..target.markers.len() {
        let span = corners_of(i);
        let clean = sightings[span.clone()].iter().map(Vec::len).max().unwrap_or(0);
        if clean < config.min_clean_views {
            for c in span {
                let mut all = std::mem::take(&mut crowded[c]);
                all.append(&mut sightings[c]);
                all.sort_unstable_by_key(|(s, _)| *s);
                sightings[c] = all;
            }
        } else {
            masked += crowded[4 * i].len();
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
    if sightings.iter().all(Vec::is_empty) {
        return Err(Error::config(
            "refine-target recording",
            format!(
                "no usable detection in {} samples: {} left out for the view, {} too far from the CAD corners, \
                 {} samples with fewer than {} target corners",
                observations.len(),
                masked,
                outliers,
                skipped,
                config.min_corners
            ),
        ));
    }
    let cad: Vec<Point3<f64>> = target.markers.iter().flat_map(|m| m.corners_m).collect();
    // Adam, the paper's, fits every corner's whole residual (and so does the outlier bound it is given).
    let mode = if config.method == RefineMethod::Adam { JunctionResiduals::Point } else { config.junctions };
    let partners = junction_partners(target, mode);
    // Per sighting of a junction corner, the image direction across its side edge.
    let across = |sightings: &[Sightings]| -> Vec<Vec<Option<Vector2<f64>>>> {
        (sightings.iter().enumerate())
            .map(|(c, list)| {
                list.iter()
                    .map(|(s, _)| partners[c].and_then(|p| across_side(camera, &poses[*s], &cad[c], &cad[p])))
                    .collect()
            })
            .collect()
    };
    // Per sighting, its weight for the view angle of its marker.
    let weights = |sightings: &[Sightings]| -> Vec<Vec<f64>> {
        (sightings.iter().enumerate())
            .map(|(c, list)| {
                let m = &target.markers[c / 4];
                list.iter()
                    .map(|(s, _)| {
                        let eye = poses[*s].inverse() * Point3::origin();
                        let d = eye - m.centre();
                        (m.normal().dot(&d) / d.norm()).max(MIN_VIEW_COS).powf(config.view_weight_power)
                    })
                    .collect()
            })
            .collect()
    };
    let optimise = |sightings: &[Sightings]| -> (Vec<Point3<f64>>, Vec<bool>, Vec<MarkerFit>) {
        let mut refined = cad.clone();
        // A marker moves as a whole, when its best-seen corner was seen often enough.
        let movable: Vec<bool> = (0..corners)
            .map(|c| sightings[corners_of(c / 4)].iter().any(|s| s.len() >= config.min_views))
            .collect();
        let mut fits = Vec::new();
        match config.method {
            RefineMethod::Lm => {
                let across = across(sightings);
                let weights = weights(sightings);
                for (i, m) in target.markers.iter().enumerate() {
                    if movable[4 * i] {
                        let span = corners_of(i);
                        let (found, residual_px, sigma_mm) = refine_marker(
                            camera,
                            &poses,
                            &sightings[span.clone()],
                            &across[span.clone()],
                            &weights[span.clone()],
                            &cad[span.clone()],
                            config,
                        );
                        refined[span.clone()].copy_from_slice(&found);
                        let views = sightings[span.clone()].iter().map(Vec::len).max().unwrap_or(0);
                        fits.push(MarkerFit { id: m.id, views, residual_px, sigma_mm });
                    }
                }
            }
            RefineMethod::Adam => adam(camera, &poses, sightings, &movable, &mut refined, config),
        }
        (refined, movable, fits)
    };
    // Round one against the CAD corners' loose bound; round two drops the markers the refined corners
    // still miss by more than the tight bound (a marker cut by the face in front of it keeps corners off
    // by a pixel that round one's bound lets through) and solves again from the design.
    let (first, _, _) = optimise(&sightings);
    let bound = config.final_outlier_px;
    let first_across = across(&sightings);
    outliers += drop_disagreeing_markers(camera, &poses, &mut sightings, &first_across, &first, bound);
    let (refined, movable, fits) = optimise(&sightings);
    let before = mse_stats(camera, &poses, &sightings, &cad);
    let after = mse_stats(camera, &poses, &sightings, &refined);
    let mut out = target.clone();
    // Refined across their side edges, the junction corners are the prints' own, which no longer meet the
    // face below exactly: the design's junctions go with them, and a pose counts them across too. Fitted
    // whole (Adam, or `Point`), they are where the images show the junction, and stay plain corners.
    let across = config.method == RefineMethod::Lm && config.junctions == JunctionResiduals::Across;
    out.name_junctions(across.then(|| target.junction_corners()).as_deref());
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
        masked_detections: masked,
        corners_refined: movable.iter().filter(|m| **m).count(),
        refined_markers: (target.markers.iter().enumerate())
            .filter(|(i, _)| movable[4 * i])
            .map(|(_, m)| m.id)
            .collect(),
        markers: fits,
        before,
        after,
    };
    Ok((out, report))
}

/// Removes the sightings of every (sample, marker) whose corners reproject further than `bound_px` (RMS)
/// from `corners`, a junction corner's residual counted across its side edge (`across`, per sighting);
/// returns how many markers' sightings went.
fn drop_disagreeing_markers(
    camera: &Camera,
    poses: &[Isometry3<f64>],
    sightings: &mut [Sightings],
    across: &[Vec<Option<Vector2<f64>>>],
    corners: &[Point3<f64>],
    bound_px: f64,
) -> usize {
    let mut sums = std::collections::HashMap::<(usize, usize), (f64, usize)>::new();
    for (c, list) in sightings.iter().enumerate() {
        for ((s, uv), normal) in list.iter().zip(&across[c]) {
            let e = camera
                .project(&(poses[*s] * corners[c]))
                .map_or(f64::INFINITY, |q| counted_squared(&(q.coords - uv), normal.as_ref()));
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
/// metre, the camera model's analytic one carried through the pose's rotation).
fn residual_and_jacobian(
    camera: &Camera,
    pose: &Isometry3<f64>,
    point: &Point3<f64>,
    observed: &Vector2<f64>,
) -> Option<(Vector2<f64>, nalgebra::Matrix2x3<f64>)> {
    let (q, j_camera) = camera.project_with_jacobian(&(pose * point))?;
    Some((q.coords - observed, j_camera * pose.rotation.to_rotation_matrix().matrix()))
}

/// The markers of a target as one view sees them: each marker's outline in the image and its view angle,
/// with the CAD corners posed by the tracker.
struct MarkerViews {
    /// Per marker: the projected corners (if all are in front of the camera) and the cosine of the angle
    /// between its normal and the direction to the camera.
    markers: Vec<(Option<[Vector2<f64>; 4]>, f64)>,
}

impl MarkerViews {
    fn new(camera: &Camera, target: &Target, camera_from_target: &Isometry3<f64>) -> Self {
        let eye = camera_from_target.inverse() * Point3::origin();
        let markers = target
            .markers
            .iter()
            .map(|m| {
                let to_eye = eye - m.centre();
                let cos = m.normal().dot(&to_eye) / to_eye.norm().max(f64::MIN_POSITIVE);
                let mut outline = [Vector2::zeros(); 4];
                let mut whole = cos > 0.0;
                for (q, c) in outline.iter_mut().zip(&m.corners_m) {
                    match camera.project(&(camera_from_target * c)) {
                        Some(p) => *q = p.coords,
                        None => whole = false,
                    }
                }
                (whole.then_some(outline), cos)
            })
            .collect();
        Self { markers }
    }

    /// Whether marker `i`'s detection can be trusted in this view: seen within the view-angle bound, and no
    /// other marker that faces the camera within `min_gap_cells` of its outline in the image.
    fn usable(&self, i: usize, config: &RefineConfig) -> bool {
        let (Some(outline), cos) = self.markers[i] else { return false };
        if cos < config.max_view_angle_deg.to_radians().cos() {
            return false;
        }
        if config.min_gap_cells <= 0.0 {
            return true;
        }
        let side = (0..4).map(|k| (outline[(k + 1) % 4] - outline[k]).norm()).sum::<f64>() / 4.0;
        let gap = config.min_gap_cells * side / 6.0;
        self.markers.iter().enumerate().all(|(j, (other, _))| {
            j == i || other.as_ref().is_none_or(|other| quad_gap(&outline, other) >= gap)
        })
    }
}

/// The distance between two convex quadrilaterals in the plane (0 where they overlap).
fn quad_gap(a: &[Vector2<f64>; 4], b: &[Vector2<f64>; 4]) -> f64 {
    let inside = |p: &Vector2<f64>, q: &[Vector2<f64>; 4]| {
        let sides: Vec<f64> = (0..4).map(|k| (q[(k + 1) % 4] - q[k]).perp(&(p - q[k]))).collect();
        sides.iter().all(|&s| s >= 0.0) || sides.iter().all(|&s| s <= 0.0)
    };
    if a.iter().any(|p| inside(p, b)) || b.iter().any(|p| inside(p, a)) {
        return 0.0;
    }
    let to_segment = |p: &Vector2<f64>, s: &Vector2<f64>, e: &Vector2<f64>| {
        let d = e - s;
        let t = ((p - s).dot(&d) / d.norm_squared().max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
        (p - (s + t * d)).norm()
    };
    let mut gap = f64::INFINITY;
    for (x, y) in [(a, b), (b, a)] {
        for p in x {
            for k in 0..4 {
                gap = gap.min(to_segment(p, &y[k], &y[(k + 1) % 4]));
            }
        }
    }
    gap
}

/// The corners of a marker for parameters `x`: its CAD square `cad` turned by `x[0..3]` (rotation vector)
/// about its centre and moved by `x[3..6]`, then each corner `k` by `x[6 + 3 k..9 + 3 k]` (metres).
fn marker_corners(cad: &[Point3<f64>], x: &nalgebra::SVector<f64, 18>) -> [Point3<f64>; 4] {
    let centre = Point3::from(cad.iter().map(|p| p.coords).sum::<Vector3<f64>>() / 4.0);
    let turn = nalgebra::UnitQuaternion::from_scaled_axis(Vector3::new(x[0], x[1], x[2]));
    let shift = Vector3::new(x[3], x[4], x[5]);
    std::array::from_fn(|k| {
        let offset = Vector3::new(x[6 + 3 * k], x[7 + 3 * k], x[8 + 3 * k]);
        centre + turn * (cad[k] - centre) + shift + offset
    })
}

/// Levenberg-Marquardt with Huber weights on one marker: a rigid motion of its CAD square and an offset
/// per corner (see the module's doc), from `sightings` (one list per corner, the same samples in the same
/// order); a sighting with a direction in `across` counts only across it (a junction corner, see
/// [`JunctionResiduals`]), each with its weight in `weights`. Returns the corners, their RMS reprojection error (pixels, per counted component)
/// and the largest corner uncertainty (mm, see [`MarkerFit::sigma_mm`]).
fn refine_marker(
    camera: &Camera,
    poses: &[Isometry3<f64>],
    sightings: &[Sightings],
    across: &[Vec<Option<Vector2<f64>>>],
    weights: &[Vec<f64>],
    cad: &[Point3<f64>],
    config: &RefineConfig,
) -> ([Point3<f64>; 4], f64, f64) {
    type Vec18 = nalgebra::SVector<f64, 18>;
    type Mat18 = nalgebra::SMatrix<f64, 18, 18>;
    let centre = Point3::from(cad.iter().map(|p| p.coords).sum::<Vector3<f64>>() / 4.0);
    let radius = cad.iter().map(|p| (p - centre).norm()).fold(0.0, f64::max).max(1e-6);
    // Prior weights (pixels^2 per parameter^2): the placement within prior_mm (a turn that moves the
    // corners as far), each corner within shape_prior_mm of the moved square.
    let weight = |sigma_m: f64| (config.corner_noise_px / sigma_m).powi(2);
    let mut prior = Vec18::zeros();
    for a in 0..3 {
        prior[a] = weight(config.prior_mm / 1000.0 / radius);
        prior[3 + a] = weight(config.prior_mm / 1000.0);
    }
    for a in 6..18 {
        prior[a] = weight(config.shape_prior_mm / 1000.0);
    }
    let cost = |x: &Vec18| -> f64 {
        let corners = marker_corners(cad, x);
        let mut images = 0.0;
        for (k, list) in sightings.iter().enumerate() {
            for (((s, uv), normal), weight) in list.iter().zip(&across[k]).zip(&weights[k]) {
                images += match camera.project(&(poses[*s] * corners[k])) {
                    Some(q) => {
                        weight
                            * huber(
                                counted_squared(&(q.coords - uv), normal.as_ref()).sqrt(),
                                config.huber_px,
                            )
                    }
                    None => f64::INFINITY,
                };
            }
        }
        images + 0.5 * x.component_mul(x).dot(&prior)
    };
    // The Gauss-Newton normal equations at `x` (Huber-weighted), with the turn's Jacobian of each corner.
    let normal_equations = |x: &Vec18| -> (Mat18, Vec18, [nalgebra::Matrix3<f64>; 4]) {
        let corners = marker_corners(cad, x);
        // d corner / d rotation vector, by central differences of the turn (the motion is small).
        let h = 1e-7;
        let mut turn_jacobian = [nalgebra::Matrix3::zeros(); 4];
        for a in 0..3 {
            let (mut plus, mut minus) = (*x, *x);
            plus[a] += h;
            minus[a] -= h;
            let (p, m) = (marker_corners(cad, &plus), marker_corners(cad, &minus));
            for k in 0..4 {
                turn_jacobian[k].set_column(a, &((p[k] - m[k]) / (2.0 * h)));
            }
        }
        let mut hessian = Mat18::from_diagonal(&prior);
        let mut gradient = prior.component_mul(x);
        for (k, list) in sightings.iter().enumerate() {
            for (((s, uv), normal), weight) in list.iter().zip(&across[k]).zip(&weights[k]) {
                let Some((r, j_point)) = residual_and_jacobian(camera, &poses[*s], &corners[k], uv) else {
                    continue;
                };
                let mut j = nalgebra::SMatrix::<f64, 2, 18>::zeros();
                j.fixed_view_mut::<2, 3>(0, 0).copy_from(&(j_point * turn_jacobian[k]));
                j.fixed_view_mut::<2, 3>(0, 3).copy_from(&j_point);
                j.fixed_view_mut::<2, 3>(0, 6 + 3 * k).copy_from(&j_point);
                let n = counted_squared(&r, normal.as_ref()).sqrt();
                let w = weight * if n <= config.huber_px { 1.0 } else { config.huber_px / n };
                match normal {
                    Some(normal) => {
                        let row = normal.transpose() * j;
                        hessian += w * row.transpose() * row;
                        gradient += w * row.transpose() * normal.dot(&r);
                    }
                    None => {
                        hessian += w * j.transpose() * j;
                        gradient += w * j.transpose() * r;
                    }
                }
            }
        }
        (hessian, gradient, turn_jacobian)
    };
    let mut x = Vec18::zeros();
    let mut current = cost(&x);
    let mut lambda = 1e-3;
    for _ in 0..config.lm_iterations {
        let (hessian, gradient, _) = normal_equations(&x);
        let mut improved = false;
        for _ in 0..8 {
            let mut damped = hessian;
            for a in 0..18 {
                damped[(a, a)] += lambda * hessian[(a, a)].max(1e-9);
            }
            let Some(step) = damped.cholesky().map(|c| c.solve(&(-gradient))) else { break };
            let candidate = x + step;
            let c = cost(&candidate);
            if c < current {
                x = candidate;
                current = c;
                lambda = (lambda / 3.0).max(1e-9);
                improved = true;
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
    }
    let corners = marker_corners(cad, &x);
    // The corners' covariance: the measured residual's variance (weighted: that of a face-on view, which
    // the weights scale) times the inverse normal matrix, carried to each corner (d corner / d parameters =
    // [turn | I | I at the corner's offset]).
    let (mut sum, mut weighted, mut n) = (0.0, 0.0, 0usize);
    for (k, list) in sightings.iter().enumerate() {
        for (((s, uv), normal), weight) in list.iter().zip(&across[k]).zip(&weights[k]) {
            if let Some(q) = camera.project(&(poses[*s] * corners[k])) {
                let squared = counted_squared(&(q.coords - uv), normal.as_ref());
                sum += squared;
                weighted += weight * squared;
                n += if normal.is_some() { 1 } else { 2 };
            }
        }
    }
    let residual_px = (sum / n.max(1) as f64).sqrt();
    let (hessian, _, turn_jacobian) = normal_equations(&x);
    let sigma_mm = hessian.try_inverse().map_or(f64::INFINITY, |inverse| {
        let variance = (weighted / n.max(1) as f64).max(1e-6);
        (0..4)
            .map(|k| {
                let mut a = nalgebra::SMatrix::<f64, 3, 18>::zeros();
                a.fixed_view_mut::<3, 3>(0, 0).copy_from(&turn_jacobian[k]);
                a.fixed_view_mut::<3, 3>(0, 3).copy_from(&nalgebra::Matrix3::identity());
                a.fixed_view_mut::<3, 3>(0, 6 + 3 * k).copy_from(&nalgebra::Matrix3::identity());
                (variance * (a * inverse * a.transpose()).trace()).sqrt() * 1000.0
            })
            .fold(0.0, f64::max)
    });
    (corners, residual_px, sigma_mm)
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

    /// Settings for [`setup`]'s target, whose prints are distorted (each corner moved on its own, by 0.3
    /// mm) and seen where they are, junction corners too, as well at every view angle: only the whole
    /// residual with a loose shape prior recovers them, and every view is as good as any.
    fn distorted() -> RefineConfig {
        RefineConfig {
            junctions: JunctionResiduals::Point,
            shape_prior_mm: 0.3,
            view_weight_power: 0.0,
            ..RefineConfig::default()
        }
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
        let (camera, observations) = views(&cad, &built, pixel_noise, 0.0, 0.0);
        (camera, cad, built, observations)
    }

    /// A camera and views of `built` turned about three axes, with corner noise of `pixel_noise` px; each
    /// junction corner of `cad` is seen `slide_px` along its side edge towards the marker's other end (as a
    /// face in front that cuts the marker moves it), and every corner `grazing_px * (1 / cos - 1)` px
    /// outwards, `cos` that of the marker's view angle (a detector's consistent error that grows towards
    /// grazing views).
    fn views(
        cad: &Target,
        built: &Target,
        pixel_noise: f64,
        slide_px: f64,
        grazing_px: f64,
    ) -> (Camera, Vec<Observation>) {
        let junctions = cad.junction_corners();
        let mut k = 1 << 20;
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
            for (i, m) in built.markers.iter().enumerate() {
                if m.normal().dot(&(camera_in_target - m.centre()))
                    <= 0.2 * (camera_in_target - m.centre()).norm()
                {
                    continue;
                }
                let projected = m.corners_m.map(|c| camera.project(&(pose * c)).unwrap());
                let middle = projected.iter().map(|p| p.coords).sum::<Vector2<f64>>() / 4.0;
                let to_eye = camera_in_target - m.centre();
                let outwards = grazing_px * (to_eye.norm() / m.normal().dot(&to_eye) - 1.0);
                let mut corners_px = [Point2::origin(); 4];
                for (j, p) in projected.iter().enumerate() {
                    let partner = [(j + 3) % 4, (j + 1) % 4].into_iter().find(|&n| !junctions[i][n]);
                    let slide = match partner {
                        Some(n) if junctions[i][j] => (projected[n] - p).normalize() * slide_px,
                        _ => Vector2::zeros(),
                    };
                    let grazing = (p.coords - middle).normalize() * outwards;
                    corners_px[j] = p + slide + grazing + Vector2::new(noise(k), noise(k + 1)) * pixel_noise;
                    k += 2;
                }
                detections.push(Detection { id: m.id, corners_px, bit_errors: 0, edge_rms_px: None });
            }
            observations.push(Observation { camera_from_target: pose, detections });
        }
        (camera, observations)
    }

    #[test]
    fn the_wedges_low_edges_are_the_junction_corners() {
        let cad = FiveFaceConfig::default().build();
        let junctions = cad.junction_corners();
        for (m, on) in cad.markers.iter().zip(&junctions) {
            // Ids 8 f + 4 .. 8 f + 7 are face f's wedges; their low edge runs from corner 2 to corner 3.
            let wedge = m.id % 8 >= 4;
            assert_eq!(*on, [false, false, wedge, wedge], "marker {}", m.id);
        }
        let partners = junction_partners(&cad, JunctionResiduals::Across);
        assert_eq!(partners.iter().flatten().count(), 40);
        assert_eq!((partners[4 * 4 + 2], partners[4 * 4 + 3]), (Some(4 * 4 + 1), Some(4 * 4)));
        assert!(junction_partners(&cad, JunctionResiduals::Point).iter().all(Option::is_none));
    }

    #[test]
    fn junction_corners_seen_cut_are_recovered_from_across_their_side_edges() {
        // Built as the twin builds it: each face moved rigidly (0.3 mm, 0.3 deg), the wedges with it.
        let cad = FiveFaceConfig::default().build();
        let mut built = cad.clone();
        for (g, members) in cad.plane_groups().iter().enumerate() {
            let centre = members.iter().map(|&i| cad.markers[i].centre().coords).sum::<Vector3<f64>>()
                / members.len() as f64;
            let n = |a: usize| noise(7 * g + a);
            let turn = UnitQuaternion::from_scaled_axis(Vector3::new(n(0), n(1), n(2)) * 0.3f64.to_radians());
            let shift = Vector3::new(n(3), n(4), n(5)) * 0.3e-3;
            for &i in members {
                for c in &mut built.markers[i].corners_m {
                    *c = Point3::from(centre + turn * (c.coords - centre) + shift);
                }
            }
        }
        // The detector puts every junction corner 0.4 px along its side edge, the same way in every view.
        let (camera, observations) = views(&cad, &built, 0.05, 0.4, 0.0);
        let error = |junctions: JunctionResiduals| {
            let config = RefineConfig {
                junctions,
                shape_prior_mm: 0.02,
                view_weight_power: 0.0,
                ..RefineConfig::default()
            };
            let (refined, _) = refine_target(&camera, &cad, &observations, &config).unwrap();
            corner_rms_m(&seen(&refined, &observations), &built).unwrap()
        };
        let before = corner_rms_m(&seen(&cad, &observations), &built).unwrap();
        let (across, point) = (error(JunctionResiduals::Across), error(JunctionResiduals::Point));
        assert!(before > 0.2e-3, "{before}");
        assert!(across < 0.03e-3, "across: {before} -> {across} m");
        assert!(point > 2.0 * across, "point: {before} -> {point} m, across {across} m");
    }

    #[test]
    fn views_nearer_face_on_fix_the_corners_when_grazing_ones_are_worse() {
        // Square prints placed with 0.3 mm errors, every corner seen 0.1 px outwards at 60 deg and 0.19 px at
        // 70 deg (none face-on), the same in every view.
        let (_, cad, built, _) = setup(0.0);
        let mut built_square = cad.clone();
        for (m, b) in built_square.markers.iter_mut().zip(&built.markers) {
            let shift = b.centre() - m.centre();
            for c in &mut m.corners_m {
                *c += shift;
            }
        }
        let (camera, observations) = views(&cad, &built_square, 0.02, 0.0, 0.1);
        // The priors barely count (a tight shape, a loose placement) for either: the weights do not win by
        // leaning on them.
        let error = |view_weight_power: f64| {
            let config = RefineConfig {
                view_weight_power,
                shape_prior_mm: 1e-3,
                prior_mm: 5.0,
                ..RefineConfig::default()
            };
            let (refined, _) = refine_target(&camera, &cad, &observations, &config).unwrap();
            corner_rms_m(&seen(&refined, &observations), &built_square).unwrap()
        };
        let (alike, weighted) = (error(0.0), error(RefineConfig::default().view_weight_power));
        assert!(weighted < 0.7 * alike, "weighted {weighted} m, alike {alike} m");
        let bad = RefineConfig { view_weight_power: -1.0, ..RefineConfig::default() };
        assert!(refine_target(&camera, &cad, &observations, &bad).is_err());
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
        let point = distorted();
        let (refined, report) = refine_target(&camera, &cad, &observations, &point).unwrap();
        let after = corner_rms_m(&seen(&refined, &observations), &built).unwrap();
        assert!(before > 0.25e-3, "{before}");
        assert!(after < 0.03e-3, "LM: {before} -> {after} m, {} corners refined", report.corners_refined);
        assert!(report.after.mean < 0.5 * report.before.mean, "{report:?}");
        assert_eq!(report.samples_used, 90);

        let config = RefineConfig { method: RefineMethod::Adam, ..point };
        let (adam, adam_report) = refine_target(&camera, &cad, &observations, &config).unwrap();
        let adam_after = corner_rms_m(&seen(&adam, &observations), &built).unwrap();
        assert!(adam_after < 0.8 * before, "Adam: {before} -> {adam_after} m");
        assert!(adam_report.after.mean < adam_report.before.mean);
        assert!(after < adam_after, "LM {after} should beat Adam {adam_after}");
    }

    #[test]
    fn view_masks_leave_out_grazing_and_crowded_detections() {
        let square = |x: f64, y: f64, s: f64| {
            [Vector2::new(x, y), Vector2::new(x + s, y), Vector2::new(x + s, y + s), Vector2::new(x, y + s)]
        };
        assert_eq!(quad_gap(&square(0.0, 0.0, 10.0), &square(5.0, 5.0, 10.0)), 0.0);
        assert!((quad_gap(&square(0.0, 0.0, 10.0), &square(13.0, 0.0, 10.0)) - 3.0).abs() < 1e-12);
        assert!((quad_gap(&square(0.0, 0.0, 10.0), &square(13.0, 14.0, 10.0)) - 5.0).abs() < 1e-12);

        let (camera, cad, built, observations) = setup(0.1);
        let plain = refine_target(&camera, &cad, &observations, &distorted()).unwrap().1;
        assert_eq!(plain.masked_detections, 0);
        let config = RefineConfig { max_view_angle_deg: 60.0, min_gap_cells: 1.0, ..distorted() };
        let (refined, masked) = refine_target(&camera, &cad, &observations, &config).unwrap();
        assert!(masked.masked_detections > 0, "{masked:?}");
        assert!(masked.corners_refined < plain.corners_refined);
        // The markers still refined come nearer the truth (those seen in few views only partly).
        let only = |t: &Target| {
            let mut t = t.clone();
            t.markers.retain(|m| masked.refined_markers.contains(&m.id));
            t
        };
        let before = corner_rms_m(&only(&cad), &only(&built)).unwrap();
        let after = corner_rms_m(&only(&refined), &only(&built)).unwrap();
        assert!(after < 0.5 * before, "{before} -> {after} m");
        // Each refined marker says how well it is fixed.
        assert_eq!(masked.markers.len() * 4, masked.corners_refined);
        assert!(
            masked.markers.iter().all(|f| f.views >= 3 && f.sigma_mm > 0.0 && f.sigma_mm < 1.0),
            "{masked:?}"
        );
        let fewest = masked.markers.iter().min_by_key(|f| f.views).unwrap();
        let most = masked.markers.iter().max_by_key(|f| f.views).unwrap();
        assert!(fewest.sigma_mm > 2.0 * most.sigma_mm, "{fewest:?} vs {most:?}");
        // Markers seen cleanly too seldom keep all their detections with min_clean_views: every marker of
        // the plain run is refined again, and only the well-seen ones' crowded views are left out.
        let fallback = RefineConfig { min_clean_views: 20, ..config };
        let (_, mixed) = refine_target(&camera, &cad, &observations, &fallback).unwrap();
        assert_eq!(mixed.corners_refined, plain.corners_refined, "{mixed:?}");
        assert!(
            mixed.masked_detections > 0 && mixed.masked_detections < masked.masked_detections,
            "{mixed:?}"
        );
        let everyone = RefineConfig { min_clean_views: usize::MAX, ..config };
        let (_, all) = refine_target(&camera, &cad, &observations, &everyone).unwrap();
        assert_eq!((all.masked_detections, all.corners_refined), (0, plain.corners_refined));
        // A mask that leaves nothing is an error that says why.
        let config = RefineConfig { min_gap_cells: 1e6, ..RefineConfig::default() };
        let error = refine_target(&camera, &cad, &observations, &config).unwrap_err().to_string();
        assert!(error.contains("left out for the view"), "{error}");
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
