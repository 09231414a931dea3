//! The pose of a marker target from its detected corners: `camera_from_target`.
//!
//! Start: the previous pose when tracking (kept if it fits the corners), otherwise both IPPE solutions of
//! the marker that covers the most pixels ([`ippe`]); each start is refined by Levenberg-Marquardt over
//! every detected corner of the target ([`lm`]) and the lowest cost wins, which resolves the planar
//! ambiguity whenever markers of two planes are seen. Corners whose residual exceeds a robust bound are
//! rejected and the pose refined again. When only one plane is seen the two solutions can be close in
//! cost: the ratio is reported, and when tracking the one nearer the previous pose is kept.
//!
//! A junction corner of the target (one that stands on another face, see [`Target::junction_corners`]) can
//! count only across the marker's side edge through it ([`PoseConfig::junctions`]): where the print meets
//! the other surface, a face in front cuts the marker or a gap moves its edge, so the detected corner slides
//! along the side edge (on the twin's five-face target by up to 2 px, where it is cut). That is right for a
//! target whose corners are the prints' own (refined with the tracker, or as built), which name their
//! junctions; a design's corner at a junction is also where its surfaces meet, which the image shows, so
//! there the whole residual counts (on the twin's validation recording, camera position error: refined
//! target 0.86 -> 0.19 mm across, design 1.54 -> 2.16 mm).

pub mod ippe;
pub mod lm;

use nalgebra::{Isometry3, Matrix6, Point2, Rotation3, Translation3, UnitQuaternion, Vector2};

use crate::aruco::Detection;
use crate::camera::Camera;
use crate::target::{Target, TargetMarker};
use lm::{Correspondence, LmConfig, LmSolution};

/// Settings of the pose estimator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseConfig {
    /// The solver.
    pub lm: LmConfig,
    /// Start from the previous pose when there is one.
    pub tracking: bool,
    /// A tracked pose is kept if its reprojection RMS is below this, pixels (else the closed form runs).
    pub tracking_accept_rms_px: f64,
    /// Corners with a residual above `max(outlier_min_px, outlier_sigmas * robust sigma)` are rejected.
    pub outlier_sigmas: f64,
    /// See `outlier_sigmas`, pixels.
    pub outlier_min_px: f64,
    /// Rounds of outlier rejection.
    pub outlier_rounds: usize,
    /// Two single-plane solutions whose costs are within this ratio count as ambiguous.
    pub ambiguity_ratio: f64,
    /// A pose whose reprojection RMS stays above this (pixels) after outlier rejection is searched again
    /// from every marker's closed-form solutions, keeping the start that most markers agree with (a marker
    /// with wrong corners, seen at a grazing angle or partly hidden, can pull the first solve into a false
    /// minimum that the corner-wise rejection cannot leave).
    pub retry_rms_px: f64,
    /// A marker agrees with a start when its corners reproject within this RMS, pixels.
    pub marker_inlier_px: f64,
    /// How junction corners' residuals count.
    pub junctions: JunctionMode,
}

/// How the pose counts a junction corner's residual.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JunctionMode {
    /// [`Across`](Self::Across) for a target that [names its junctions](Target::names_junctions) (refined
    /// or as built), [`Point`](Self::Point) for one whose junctions are found from its corners (a design).
    Auto,
    /// Only across the side edge from the corner to its marker's corner clear of the junction (the
    /// direction between the two detected corners).
    Across,
    /// All of it, as any corner's.
    Point,
}

impl Default for PoseConfig {
    fn default() -> Self {
        Self {
            lm: LmConfig::default(),
            tracking: true,
            tracking_accept_rms_px: 1.0,
            outlier_sigmas: 4.0,
            outlier_min_px: 1.5,
            outlier_rounds: 2,
            ambiguity_ratio: 2.0,
            retry_rms_px: 3.0,
            marker_inlier_px: 4.0,
            junctions: JunctionMode::Auto,
        }
    }
}

/// A pose with its diagnostics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseResult {
    /// The pose: maps target coordinates (m) into the camera frame.
    pub camera_from_target: Isometry3<f64>,
    /// RMS reprojection error of the corners used, pixels (a junction corner counted across adds its
    /// component across only).
    pub reprojection_rms_px: f64,
    /// Markers that contributed corners.
    pub markers_used: usize,
    /// Corners used.
    pub corners_used: usize,
    /// Corners rejected as outliers.
    pub corners_rejected: usize,
    /// LM iterations of the final solve.
    pub iterations: usize,
    /// Whether the final solve converged.
    pub converged: bool,
    /// Covariance of the left perturbation `(rotation vector rad, translation m)`: `s^2 (J^T J)^-1`.
    pub covariance: Matrix6<f64>,
    /// Whether all markers used lie in one plane.
    pub single_plane: bool,
    /// Cost of the other single-plane solution over this one's (`None` when two planes were seen).
    pub ambiguity_ratio: Option<f64>,
}

/// Estimates poses, remembering the last one for tracking.
#[derive(Debug)]
pub struct PoseEstimator {
    config: PoseConfig,
    previous: Option<Isometry3<f64>>,
    correspondences: Vec<Correspondence>,
    marker_of: Vec<usize>,
    active: Vec<bool>,
    /// The last target's junction corners (the target rarely changes between calls).
    junctions: Option<Junctions>,
}

/// A target's junction corners, with the markers they were found from.
#[derive(Debug)]
struct Junctions {
    markers: Vec<TargetMarker>,
    corners: Vec<[bool; 4]>,
}

impl PoseEstimator {
    /// An estimator with no previous pose.
    pub fn new(config: PoseConfig) -> Self {
        Self {
            config,
            previous: None,
            correspondences: Vec::new(),
            marker_of: Vec::new(),
            active: Vec::new(),
            junctions: None,
        }
    }

    /// Forgets the previous pose.
    pub fn reset(&mut self) {
        self.previous = None;
    }

    /// The pose of `target` from `detections` (markers not in the target are ignored); `None` when no
    /// marker of the target was detected or no start converges to a pose in front of the camera.
    pub fn estimate(
        &mut self,
        camera: &Camera,
        target: &Target,
        detections: &[Detection],
    ) -> Option<PoseResult> {
        self.correspondences.clear();
        self.marker_of.clear();
        let stale = |j: &Junctions| j.markers != target.markers;
        let across = match self.config.junctions {
            JunctionMode::Auto => target.names_junctions(),
            JunctionMode::Across => true,
            JunctionMode::Point => false,
        };
        if across && self.junctions.as_ref().is_none_or(stale) {
            self.junctions =
                Some(Junctions { markers: target.markers.clone(), corners: target.junction_corners() });
        }
        let junctions = match &self.junctions {
            Some(j) if across => j.corners.as_slice(),
            _ => &[],
        };
        let mut used = Vec::new();
        for (k, d) in detections.iter().enumerate() {
            let Some(index) = target.markers.iter().position(|m| m.id == d.id) else { continue };
            let marker = &target.markers[index];
            if used.iter().any(|(id, _)| *id == d.id) {
                continue; // a target's ids are unique: a second detection of an id is wrong
            }
            used.push((d.id, k));
            let on = junctions.get(index);
            for (j, (p, uv)) in marker.corners_m.iter().zip(&d.corners_px).enumerate() {
                let across = on.and_then(|on| across_side_edge(on, j, &d.corners_px));
                self.correspondences.push(Correspondence { point_in_target: *p, observed_px: *uv, across });
                self.marker_of.push(used.len() - 1);
            }
        }
        if used.is_empty() {
            return None;
        }
        self.active.clear();
        self.active.resize(self.correspondences.len(), true);
        let normals: Vec<_> =
            used.iter().filter_map(|(id, _)| target.marker(*id)).map(|m| m.normal()).collect();
        let single_plane = normals.iter().all(|n| n.dot(&normals[0]) > 1.0 - 1e-9);

        // The tracked start is enough when two planes are seen and it fits; with one plane the pose is
        // ambiguous, so both closed-form solutions are always tried beside it.
        let tracked = (self.config.tracking)
            .then_some(self.previous)
            .flatten()
            .map(|previous| {
                lm::solve(camera, &self.correspondences, &self.active, &previous, &self.config.lm)
            })
            .filter(|s| s.cost.is_finite());
        let tracked_fits = tracked
            .as_ref()
            .is_some_and(|s| rms(s, self.correspondences.len()) < self.config.tracking_accept_rms_px);
        let mut ambiguity_ratio = None;
        let best = if tracked_fits && !single_plane {
            tracked
        } else {
            let (largest_id, detection_index) = *used.iter().max_by(|a, b| {
                area(&detections[a.1].corners_px).total_cmp(&area(&detections[b.1].corners_px))
            })?;
            let marker = target.marker(largest_id)?;
            let mut solutions: Vec<LmSolution> =
                closed_form_starts(camera, marker, &detections[detection_index])
                    .into_iter()
                    .flatten()
                    .map(|start| {
                        lm::solve(camera, &self.correspondences, &self.active, &start, &self.config.lm)
                    })
                    .filter(|s| s.cost.is_finite())
                    .collect();
            solutions.sort_by(|a, b| a.cost.total_cmp(&b.cost));
            if single_plane && solutions.len() == 2 {
                let ratio = solutions[1].cost / solutions[0].cost.max(f64::MIN_POSITIVE);
                ambiguity_ratio = Some(ratio);
                if ratio < self.config.ambiguity_ratio
                    && let Some(previous) = self.previous.filter(|_| self.config.tracking)
                {
                    // Ambiguous: keep the solution that continues the motion.
                    let distance =
                        |s: &LmSolution| s.camera_from_target.rotation.angle_to(&previous.rotation);
                    solutions.sort_by(|a, b| distance(a).total_cmp(&distance(b)));
                }
            }
            // A tracked solution that fits better than every closed-form one wins (it is one of them,
            // refined from nearer).
            match (solutions.into_iter().next(), tracked) {
                (Some(c), Some(t))
                    if t.cost < c.cost
                        && ambiguity_ratio.is_none_or(|r| r >= self.config.ambiguity_ratio) =>
                {
                    Some(t)
                }
                (Some(c), _) => Some(c),
                (None, t) => t,
            }
        };
        let mut solution = best?;
        let mut rejected = self.refine_with_rejection(camera, &mut solution);
        let active_count = |active: &[bool]| active.iter().filter(|a| **a).count();
        if rms(&solution, active_count(&self.active)) > self.config.retry_rms_px
            && let Some(start) = self.consensus_start(camera, target, detections, &used)
        {
            let kept = (solution, self.active.clone(), rejected);
            self.active.clear();
            self.active.resize(self.correspondences.len(), true);
            self.deactivate_disagreeing_markers(camera, &start, used.len());
            let pre_rejected = self.active.iter().filter(|a| !**a).count();
            let mut retried = lm::solve(camera, &self.correspondences, &self.active, &start, &self.config.lm);
            let retried_rejected = pre_rejected + self.refine_with_rejection(camera, &mut retried);
            let better = retried.cost.is_finite()
                && active_count(&self.active) >= 4
                && rms(&retried, active_count(&self.active)) < rms(&kept.0, active_count(&kept.1));
            if better {
                solution = retried;
                rejected = retried_rejected;
            } else {
                (solution, self.active, rejected) = kept;
            }
        }
        let corners_used = self.active.iter().filter(|a| **a).count();
        if corners_used < 4 || !solution.cost.is_finite() {
            return None;
        }
        let markers_used = (0..used.len())
            .filter(|&m| self.active.iter().zip(&self.marker_of).any(|(a, k)| *a && *k == m))
            .count();
        // Two residuals per corner, one per junction corner counted across.
        let residuals: usize = (self.correspondences.iter().zip(&self.active))
            .filter(|(_, a)| **a)
            .map(|(c, _)| if c.across.is_some() { 1 } else { 2 })
            .sum();
        let dof = residuals.saturating_sub(6).max(1) as f64;
        let sigma2 = solution.cost / dof;
        let covariance = solution
            .information
            .try_inverse()
            .map_or(Matrix6::from_element(f64::INFINITY), |inv| inv * sigma2);
        self.previous = Some(solution.camera_from_target);
        Some(PoseResult {
            camera_from_target: solution.camera_from_target,
            reprojection_rms_px: (solution.cost / corners_used as f64).sqrt(),
            markers_used,
            corners_used,
            corners_rejected: rejected,
            iterations: solution.iterations,
            converged: solution.converged,
            covariance,
            single_plane,
            ambiguity_ratio,
        })
    }

    /// Rounds of outlier rejection and re-solving; returns the corners rejected.
    fn refine_with_rejection(&mut self, camera: &Camera, solution: &mut LmSolution) -> usize {
        let mut rejected = 0;
        for _ in 0..self.config.outlier_rounds {
            let newly = self.reject_outliers(camera, &solution.camera_from_target);
            if newly == 0 {
                break;
            }
            rejected += newly;
            *solution = lm::solve(
                camera,
                &self.correspondences,
                &self.active,
                &solution.camera_from_target,
                &self.config.lm,
            );
        }
        rejected
    }

    /// Per used marker, the RMS reprojection error of its corners under `pose` (infinite if behind).
    fn marker_rms(&self, camera: &Camera, pose: &Isometry3<f64>, markers: usize) -> Vec<f64> {
        let mut sum = vec![0.0; markers];
        let mut count = vec![0usize; markers];
        for (c, &m) in self.correspondences.iter().zip(&self.marker_of) {
            sum[m] += lm::residual(camera, pose, c).map_or(f64::INFINITY, |r| r.norm_squared());
            count[m] += 1;
        }
        sum.iter().zip(&count).map(|(s, n)| (s / (*n).max(1) as f64).sqrt()).collect()
    }

    /// The closed-form start (two per marker) that the most markers agree with, ties to the lower summed
    /// error of the agreeing markers.
    fn consensus_start(
        &self,
        camera: &Camera,
        target: &Target,
        detections: &[Detection],
        used: &[(u32, usize)],
    ) -> Option<Isometry3<f64>> {
        let mut best: Option<(usize, f64, Isometry3<f64>)> = None;
        for &(id, k) in used {
            let Some(marker) = target.marker(id) else { continue };
            for start in closed_form_starts(camera, marker, &detections[k]).into_iter().flatten() {
                let per_marker = self.marker_rms(camera, &start, used.len());
                let agreeing = per_marker.iter().filter(|r| **r < self.config.marker_inlier_px).count();
                let error: f64 = per_marker.iter().filter(|r| **r < self.config.marker_inlier_px).sum();
                let wins =
                    best.as_ref().is_none_or(|(n, e, _)| agreeing > *n || (agreeing == *n && error < *e));
                if wins {
                    best = Some((agreeing, error, start));
                }
            }
        }
        best.filter(|(n, _, _)| *n >= 2).map(|(_, _, pose)| pose)
    }

    /// Deactivates the corners of markers that disagree with `pose`.
    fn deactivate_disagreeing_markers(&mut self, camera: &Camera, pose: &Isometry3<f64>, markers: usize) {
        let per_marker = self.marker_rms(camera, pose, markers);
        for (a, &m) in self.active.iter_mut().zip(&self.marker_of) {
            if per_marker[m] >= self.config.marker_inlier_px {
                *a = false;
            }
        }
    }

    /// Deactivates corners far off the pose; returns how many.
    fn reject_outliers(&mut self, camera: &Camera, pose: &Isometry3<f64>) -> usize {
        let mut residuals: Vec<f64> = self
            .correspondences
            .iter()
            .zip(&self.active)
            .filter(|(_, a)| **a)
            .map(|(c, _)| lm::residual(camera, pose, c).map_or(f64::INFINITY, |r| r.norm()))
            .collect();
        if residuals.len() <= 4 {
            return 0;
        }
        residuals.sort_by(f64::total_cmp);
        let sigma = 1.4826 * residuals[residuals.len() / 2];
        let limit = (self.config.outlier_sigmas * sigma).max(self.config.outlier_min_px);
        let mut count = 0;
        for (c, a) in self.correspondences.iter().zip(self.active.iter_mut()) {
            if *a && lm::residual(camera, pose, c).is_none_or(|r| r.norm() > limit) {
                *a = false;
                count += 1;
            }
        }
        count
    }
}

/// For corner `j` of a detected marker whose junction corners are `on`: the unit normal of the side edge
/// from it to its one neighbour clear of the junction, in the image; `None` unless `j` is such a corner.
fn across_side_edge(on: &[bool; 4], j: usize, corners: &[Point2<f64>; 4]) -> Option<Vector2<f64>> {
    let partner = Target::junction_partner(on, j)?;
    let d = (corners[partner] - corners[j]).try_normalize(1e-9)?;
    Some(Vector2::new(-d.y, d.x))
}

fn rms(s: &LmSolution, n: usize) -> f64 {
    (s.cost / n.max(1) as f64).sqrt()
}

/// Shoelace area of a quad, pixels^2.
fn area(q: &[Point2<f64>; 4]) -> f64 {
    0.5 * (0..4).map(|k| q[k].x * q[(k + 1) % 4].y - q[(k + 1) % 4].x * q[k].y).sum::<f64>().abs()
}

/// The two IPPE poses of one detected marker, as `camera_from_target`.
fn closed_form_starts(
    camera: &Camera,
    marker: &TargetMarker,
    detection: &Detection,
) -> Option<[Isometry3<f64>; 2]> {
    let [tl, tr, _, _] = marker.corners_m;
    let centre = marker.centre();
    let e1 = (tr - tl).normalize();
    let normal = marker.normal();
    let e2 = normal.cross(&e1);
    // target_from_plane maps (a, b, 0) in the marker's plane frame into the target frame.
    let basis = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[e1, e2, normal]));
    let target_from_plane = Isometry3::from_parts(
        Translation3::from(centre.coords),
        UnitQuaternion::from_rotation_matrix(&basis),
    );
    let plane_points: Vec<Point2<f64>> = marker
        .corners_m
        .iter()
        .map(|p| {
            let q = target_from_plane.inverse() * p;
            Point2::new(q.x, q.y)
        })
        .collect();
    let image: Vec<Vector2<f64>> = detection
        .corners_px
        .iter()
        .map(|uv| camera.unproject(uv).map(|r| Vector2::new(r.x, r.y)))
        .collect::<Option<_>>()?;
    let solutions = ippe::ippe(&plane_points, &image)?;
    Some(solutions.map(|(r, t)| {
        let camera_from_plane =
            Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&r));
        camera_from_plane * target_from_plane.inverse()
    }))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests fail loudly")]
    use super::*;
    use crate::target::five_face::FiveFaceConfig;
    use nalgebra::{Point3, Vector3};

    /// The five-face target's markers that face a camera at `pose`, their corners projected exactly
    /// except the junction corners, which slide `slide_px` along their side edge (as where the face in
    /// front cuts a wedge's marker).
    fn detections(camera: &Camera, target: &Target, pose: &Isometry3<f64>, slide_px: f64) -> Vec<Detection> {
        let eye = pose.inverse() * Point3::origin();
        let junctions = target.junction_corners();
        (target.markers.iter().zip(&junctions))
            .filter(|(m, _)| m.normal().dot(&(eye - m.centre())) > 0.3 * (eye - m.centre()).norm())
            .map(|(m, on)| {
                let exact = m.corners_m.map(|c| camera.project(&(pose * c)).unwrap());
                let corners_px = std::array::from_fn(|k| {
                    let partner = [(k + 3) % 4, (k + 1) % 4].into_iter().find(|&n| !on[n]);
                    match partner {
                        Some(n) if on[k] => exact[k] + (exact[n] - exact[k]).normalize() * slide_px,
                        _ => exact[k],
                    }
                });
                Detection { id: m.id, corners_px, bit_errors: 0, edge_rms_px: None }
            })
            .collect()
    }

    #[test]
    fn cut_junction_corners_do_not_pull_the_pose() {
        let camera = Camera::pinhole(640, 480, 1250.0, 1250.0, 319.5, 239.5);
        let target = FiveFaceConfig::default().build();
        let pose = Isometry3::from_parts(
            Translation3::new(0.01, -0.02, 1.3),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 2.4)
                * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.5),
        );
        let seen = detections(&camera, &target, &pose, 1.5);
        let wedges = seen.iter().filter(|d| d.id % 8 >= 4).count();
        assert!(wedges >= 2 && seen.len() >= 6, "{} markers, {wedges} wedges", seen.len());
        let error = |junctions: JunctionMode| {
            let config = PoseConfig { tracking: false, junctions, ..PoseConfig::default() };
            let found = PoseEstimator::new(config).estimate(&camera, &target, &seen).unwrap();
            (found.camera_from_target.translation.vector - pose.translation.vector).norm()
        };
        let (across, point) = (error(JunctionMode::Across), error(JunctionMode::Point));
        // Exact corners but for the slides: across, the solve stops at its step tolerance (1e-3 px).
        assert!(across < 1e-6, "across: {across} m");
        assert!(point > 0.1e-3, "point: {point} m");
        // A design (junctions found from its corners) counts them whole unless told otherwise.
        assert_eq!(error(JunctionMode::Auto), point);
        // A target file that names its junctions (a built or refined one) is read the same way.
        let mut named = target.clone();
        named.name_junctions(Some(&target.junction_corners()));
        let named = Target::parse(&named.to_toml()).unwrap();
        assert_eq!(named.junction_corners(), target.junction_corners());
        let mut moved = named.clone();
        moved.markers[4].corners_m[2].z += 0.3e-3; // no longer on the face, still a junction
        assert_eq!(moved.junction_corners(), target.junction_corners());
        // One that names them (as built or refined) counts them across, also after a design.
        let offset = |found: PoseResult| {
            (found.camera_from_target.translation.vector - pose.translation.vector).norm()
        };
        let mut estimator = PoseEstimator::new(PoseConfig { tracking: false, ..PoseConfig::default() });
        let mut plain = moved.clone();
        plain.name_junctions(None);
        assert!(offset(estimator.estimate(&camera, &plain, &seen).unwrap()) > 0.1e-3);
        assert!(offset(estimator.estimate(&camera, &moved, &seen).unwrap()) < 0.05e-3);
        // Across, a target that names none counts its corners whole: what the estimator knew of the last
        // target's junctions goes when the target changes.
        let mut none = moved.clone();
        none.name_junctions(Some(&[]));
        assert!(none.names_junctions() && none.junction_corners().iter().flatten().all(|on| !on));
        let config = PoseConfig { tracking: false, junctions: JunctionMode::Across, ..PoseConfig::default() };
        let mut estimator = PoseEstimator::new(config);
        assert!(offset(estimator.estimate(&camera, &moved, &seen).unwrap()) < 0.05e-3);
        assert!(offset(estimator.estimate(&camera, &none, &seen).unwrap()) > 0.1e-3);
        // Named in the file, all-false flags stay named.
        let back = Target::parse(&none.to_toml()).unwrap();
        assert!(back.names_junctions() && back.junction_corners() == none.junction_corners());
    }
}
