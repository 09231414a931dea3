//! The corners of one frame that a pose is solved from, which of them count, and the rejection of those
//! that do not fit.

use nalgebra::Isometry3;

use super::PoseConfig;
use super::reprojection::{self, Correspondence, PoseSolution};
use super::starts::closed_form_starts;
use crate::aruco::Detection;
use crate::camera::Camera;
use crate::target::Target;

/// The correspondences of the target's detected markers, each with its marker (index into the markers
/// used) and whether it counts.
#[derive(Debug, Default)]
pub struct CornerSet {
    /// Target points and where they were seen, four per marker used.
    pub correspondences: Vec<Correspondence>,
    /// Per correspondence, the index of its marker among those used.
    pub marker_of: Vec<usize>,
    /// Per correspondence, whether it counts.
    pub active: Vec<bool>,
}

/// RMS reprojection error of a solution over `n` corners, pixels.
pub fn rms(s: &PoseSolution, n: usize) -> f64 {
    (s.cost / n.max(1) as f64).sqrt()
}

impl CornerSet {
    /// Forgets the last frame's corners.
    pub fn clear(&mut self) {
        self.correspondences.clear();
        self.marker_of.clear();
        self.active.clear();
    }

    /// Counts every corner again.
    pub fn activate_all(&mut self) {
        self.active.clear();
        self.active.resize(self.correspondences.len(), true);
    }

    /// Corners that count.
    pub fn active_count(&self) -> usize {
        self.active.iter().filter(|a| **a).count()
    }

    /// The pose solved from `start` over the corners that count.
    pub fn solve(&self, camera: &Camera, start: &Isometry3<f64>, config: &PoseConfig) -> PoseSolution {
        reprojection::solve(camera, &self.correspondences, &self.active, start, &config.lm)
    }

    /// Rounds of outlier rejection and re-solving; returns the corners rejected.
    pub fn refine_with_rejection(
        &mut self,
        camera: &Camera,
        solution: &mut PoseSolution,
        config: &PoseConfig,
    ) -> usize {
        let mut rejected = 0;
        for _ in 0..config.outlier_rounds {
            let newly = self.reject_outliers(camera, &solution.state, config);
            if newly == 0 {
                break;
            }
            rejected += newly;
            *solution = self.solve(camera, &solution.state, config);
        }
        rejected
    }

    /// Deactivates corners far off the pose (beyond `max(outlier_min_px, outlier_sigmas * robust sigma)`);
    /// returns how many.
    fn reject_outliers(&mut self, camera: &Camera, pose: &Isometry3<f64>, config: &PoseConfig) -> usize {
        let mut residuals: Vec<f64> = (self.correspondences.iter().zip(&self.active))
            .filter(|(_, a)| **a)
            .map(|(c, _)| reprojection::residual(camera, pose, c).map_or(f64::INFINITY, |r| r.norm()))
            .collect();
        if residuals.len() <= 4 {
            return 0;
        }
        residuals.sort_by(f64::total_cmp);
        let sigma = 1.4826 * residuals[residuals.len() / 2];
        let limit = (config.outlier_sigmas * sigma).max(config.outlier_min_px);
        let mut count = 0;
        for (c, a) in self.correspondences.iter().zip(self.active.iter_mut()) {
            if *a && reprojection::residual(camera, pose, c).is_none_or(|r| r.norm() > limit) {
                *a = false;
                count += 1;
            }
        }
        count
    }

    /// Per used marker (of `markers`), the RMS reprojection error of all its corners under `pose`
    /// (infinite if behind the camera).
    fn marker_rms(&self, camera: &Camera, pose: &Isometry3<f64>, markers: usize) -> Vec<f64> {
        let mut sum = vec![0.0; markers];
        let mut count = vec![0usize; markers];
        for (c, &m) in self.correspondences.iter().zip(&self.marker_of) {
            sum[m] += reprojection::residual(camera, pose, c).map_or(f64::INFINITY, |r| r.norm_squared());
            count[m] += 1;
        }
        sum.iter().zip(&count).map(|(s, n)| (s / (*n).max(1) as f64).sqrt()).collect()
    }

    /// The closed-form start (two per used marker, `used` as `(id, detection index)`) that the most markers
    /// agree with, ties to the lower summed error of the agreeing markers; `None` unless two agree.
    pub fn consensus_start(
        &self,
        camera: &Camera,
        target: &Target,
        detections: &[Detection],
        used: &[(u32, usize)],
        config: &PoseConfig,
    ) -> Option<Isometry3<f64>> {
        let mut best: Option<(usize, f64, Isometry3<f64>)> = None;
        for &(id, k) in used {
            let Some(marker) = target.marker(id) else { continue };
            for start in closed_form_starts(camera, marker, &detections[k]).into_iter().flatten() {
                let per_marker = self.marker_rms(camera, &start, used.len());
                let agreeing = per_marker.iter().filter(|r| **r < config.marker_inlier_px).count();
                let error: f64 = per_marker.iter().filter(|r| **r < config.marker_inlier_px).sum();
                let wins =
                    best.as_ref().is_none_or(|(n, e, _)| agreeing > *n || (agreeing == *n && error < *e));
                if wins {
                    best = Some((agreeing, error, start));
                }
            }
        }
        best.filter(|(n, _, _)| *n >= 2).map(|(_, _, pose)| pose)
    }

    /// Counts only the corners of the markers (of `markers`) that agree with `pose`.
    pub fn keep_agreeing_markers(
        &mut self,
        camera: &Camera,
        pose: &Isometry3<f64>,
        markers: usize,
        config: &PoseConfig,
    ) {
        self.activate_all();
        let per_marker = self.marker_rms(camera, pose, markers);
        for (a, &m) in self.active.iter_mut().zip(&self.marker_of) {
            if per_marker[m] >= config.marker_inlier_px {
                *a = false;
            }
        }
    }

    /// Of `markers` used, those with a corner that counts.
    pub fn markers_used(&self, markers: usize) -> usize {
        (0..markers).filter(|&m| self.active.iter().zip(&self.marker_of).any(|(a, k)| *a && *k == m)).count()
    }

    /// Scalar residuals of the corners that count: two per corner, one per junction corner counted across.
    pub fn residual_count(&self) -> usize {
        (self.correspondences.iter().zip(&self.active))
            .filter(|(_, a)| **a)
            .map(|(c, _)| c.counted.residuals())
            .sum()
    }
}
