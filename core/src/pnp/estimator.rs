//! The pose estimator: a frame's detections in, `camera_from_target` with its diagnostics out, the previous
//! pose kept for tracking.

use nalgebra::{Isometry3, Matrix6};

use super::corner_set::{CornerSet, rms};
use super::reprojection::{Correspondence, PoseSolution};
use super::starts::{area, closed_form_starts};
use super::{PoseConfig, PoseResult};
use crate::aruco::Detection;
use crate::camera::Camera;
use crate::target::{Counted, Target, TargetMarker};

/// Estimates poses, remembering the last one for tracking.
#[derive(Debug)]
pub struct PoseEstimator {
    config: PoseConfig,
    previous: Option<Isometry3<f64>>,
    corners: CornerSet,
    /// The last target's junction corners (the target rarely changes between calls).
    junctions: Option<Junctions>,
}

/// A target's junction corners, with the markers they were found from.
#[derive(Debug)]
struct Junctions {
    markers: Vec<TargetMarker>,
    corners: Vec<[bool; 4]>,
}

/// The first solve of a frame and, with one plane seen, the cost ratio of its two solutions.
struct FirstSolve {
    solution: PoseSolution,
    ambiguity_ratio: Option<f64>,
}

impl PoseEstimator {
    /// An estimator with no previous pose.
    pub fn new(config: PoseConfig) -> Self {
        Self { config, previous: None, corners: CornerSet::default(), junctions: None }
    }

    /// Forgets the previous pose.
    pub fn reset(&mut self) {
        self.previous = None;
    }

    /// The previous pose (the next solve's tracked start).
    pub fn previous(&self) -> Option<Isometry3<f64>> {
        self.previous
    }

    /// Sets the previous pose, e.g. back to what it was before a solve that is being redone.
    pub fn set_previous(&mut self, previous: Option<Isometry3<f64>>) {
        self.previous = previous;
    }

    /// The pose of `target` from `detections` (markers not in the target are ignored); `None` when no
    /// marker of the target was detected or no start converges to a pose in front of the camera.
    pub fn estimate(
        &mut self,
        camera: &Camera,
        target: &Target,
        detections: &[Detection],
    ) -> Option<PoseResult> {
        let used = self.gather(target, detections);
        if used.is_empty() {
            return None;
        }
        self.corners.activate_all();
        let normals: Vec<_> =
            used.iter().filter_map(|(id, _)| target.marker(*id)).map(|m| m.normal()).collect();
        let single_plane = normals.iter().all(|n| n.dot(&normals[0]) > 1.0 - 1e-9);
        let FirstSolve { mut solution, ambiguity_ratio } =
            self.first_solve(camera, target, detections, &used, single_plane)?;
        let mut rejected = self.corners.refine_with_rejection(camera, &mut solution, &self.config);
        if rms(&solution, self.corners.active_count()) > self.config.retry_rms_px
            && let Some(start) = self.corners.consensus_start(camera, target, detections, &used, &self.config)
        {
            self.retry_from(camera, &start, used.len(), &mut solution, &mut rejected);
        }
        let corners_used = self.corners.active_count();
        if corners_used < 4 || !solution.cost.is_finite() {
            return None;
        }
        let dof = self.corners.residual_count().saturating_sub(6).max(1) as f64;
        let covariance =
            solution.covariance(solution.cost / dof).unwrap_or_else(|| Matrix6::from_element(f64::INFINITY));
        self.previous = Some(solution.state);
        Some(PoseResult {
            camera_from_target: solution.state,
            reprojection_rms_px: (solution.cost / corners_used as f64).sqrt(),
            markers_used: self.corners.markers_used(used.len()),
            corners_used,
            corners_rejected: rejected,
            iterations: solution.iterations,
            converged: solution.converged,
            covariance,
            single_plane,
            ambiguity_ratio,
        })
    }

    /// The correspondences of the target's detected markers (a second detection of an id is wrong: a
    /// target's ids are unique); returns the markers used as `(id, detection index)`.
    fn gather(&mut self, target: &Target, detections: &[Detection]) -> Vec<(u32, usize)> {
        self.corners.clear();
        let across = self.config.junctions.across(target.names_junctions());
        let stale = |j: &Junctions| j.markers != target.markers;
        if across && self.junctions.as_ref().is_none_or(stale) {
            self.junctions =
                Some(Junctions { markers: target.markers.clone(), corners: target.junction_corners() });
        }
        let junctions = match &self.junctions {
            Some(j) if across => j.corners.as_slice(),
            _ => &[],
        };
        let mut used: Vec<(u32, usize)> = Vec::new();
        for (k, d) in detections.iter().enumerate() {
            let Some(index) = target.markers.iter().position(|m| m.id == d.id) else { continue };
            if used.iter().any(|(id, _)| *id == d.id) {
                continue;
            }
            used.push((d.id, k));
            let on = junctions.get(index);
            for (j, (p, uv)) in target.markers[index].corners_m.iter().zip(&d.corners_px).enumerate() {
                let counted = on
                    .and_then(|on| Target::junction_partner(on, j))
                    .map_or(Counted::Whole, |partner| Counted::across_side_edge(uv, &d.corners_px[partner]));
                self.corners.correspondences.push(Correspondence {
                    point_in_target: *p,
                    observed_px: *uv,
                    counted,
                });
                self.corners.marker_of.push(used.len() - 1);
            }
        }
        used
    }

    /// The frame's first solve. The tracked start is enough when two planes are seen and it fits; with one
    /// plane the pose is ambiguous, so both closed-form solutions of the largest marker are always tried
    /// beside it.
    fn first_solve(
        &self,
        camera: &Camera,
        target: &Target,
        detections: &[Detection],
        used: &[(u32, usize)],
        single_plane: bool,
    ) -> Option<FirstSolve> {
        let previous = self.previous.filter(|_| self.config.tracking);
        let tracked = previous
            .map(|previous| self.corners.solve(camera, &previous, &self.config))
            .filter(|s| s.cost.is_finite());
        let tracked_fits = tracked
            .as_ref()
            .is_some_and(|s| rms(s, self.corners.correspondences.len()) < self.config.tracking_accept_rms_px);
        if tracked_fits && !single_plane {
            return tracked.map(|solution| FirstSolve { solution, ambiguity_ratio: None });
        }
        let (largest_id, detection_index) = *used
            .iter()
            .max_by(|a, b| area(&detections[a.1].corners_px).total_cmp(&area(&detections[b.1].corners_px)))?;
        let marker = target.marker(largest_id)?;
        let mut solutions: Vec<PoseSolution> =
            closed_form_starts(camera, marker, &detections[detection_index])
                .into_iter()
                .flatten()
                .map(|start| self.corners.solve(camera, &start, &self.config))
                .filter(|s| s.cost.is_finite())
                .collect();
        solutions.sort_by(|a, b| a.cost.total_cmp(&b.cost));
        let mut ambiguity_ratio = None;
        if single_plane && solutions.len() == 2 {
            let ratio = solutions[1].cost / solutions[0].cost.max(f64::MIN_POSITIVE);
            ambiguity_ratio = Some(ratio);
            if ratio < self.config.ambiguity_ratio
                && let Some(previous) = previous
            {
                // Ambiguous: keep the solution that continues the motion.
                let distance = |s: &PoseSolution| s.state.rotation.angle_to(&previous.rotation);
                solutions.sort_by(|a, b| distance(a).total_cmp(&distance(b)));
            }
        }
        // A tracked solution that fits better than every closed-form one wins (it is one of them, refined
        // from nearer).
        let solution = match (solutions.into_iter().next(), tracked) {
            (Some(c), Some(t))
                if t.cost < c.cost && ambiguity_ratio.is_none_or(|r| r >= self.config.ambiguity_ratio) =>
            {
                Some(t)
            }
            (Some(c), _) => Some(c),
            (None, t) => t,
        };
        solution.map(|solution| FirstSolve { solution, ambiguity_ratio })
    }

    /// Solves again from `start`, with the corners of the markers that disagree with it left out, and keeps
    /// that solution (and its rejections) where it fits its corners better than `solution` fits its own.
    fn retry_from(
        &mut self,
        camera: &Camera,
        start: &Isometry3<f64>,
        markers: usize,
        solution: &mut PoseSolution,
        rejected: &mut usize,
    ) {
        let kept_active = self.corners.active.clone();
        let kept_rms = rms(solution, self.corners.active_count());
        self.corners.keep_agreeing_markers(camera, start, markers, &self.config);
        let pre_rejected = self.corners.active.iter().filter(|a| !**a).count();
        let mut retried = self.corners.solve(camera, start, &self.config);
        let retried_rejected =
            pre_rejected + self.corners.refine_with_rejection(camera, &mut retried, &self.config);
        let active = self.corners.active_count();
        if retried.cost.is_finite() && active >= 4 && rms(&retried, active) < kept_rms {
            *solution = retried;
            *rejected = retried_rejected;
        } else {
            self.corners.active = kept_active;
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests fail loudly")]
    use super::*;
    use crate::target::JunctionMode;
    use crate::target::five_face::FiveFaceConfig;
    use nalgebra::{Point3, Vector3};
    use nalgebra::{Translation3, UnitQuaternion};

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
