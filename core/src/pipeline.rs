//! The production pipeline from sources to a synchronised recording: each camera frame is detected and
//! solved for `camera_from_target` (LM), put into the fixed base frame through the calibrated chain
//! `fb_from_tool = fb_from_camera * camera_from_target * target_from_tool` (the paper's Eq. 11), and sampled
//! with the joint torques and the tracker's truth at the synchronised rate (the paper's 10 Hz).
//!
//! A sample whose frame was dropped or gave no pose holds the last pose (what a live system would feed
//! its correction); such samples are counted, never hidden.

use nalgebra::Isometry3;
use serde::Serialize;

mod keep;
mod synchronise;

pub use synchronise::{
    ARRIVAL_TOLERANCE_S, FrameObserver, SampleSchedule, StreamStats, Synchronised, synchronise,
};

use crate::aruco::threshold::TILE;
use crate::aruco::{Detection, Detector, DetectorConfig, Region};
use crate::camera::Camera;
use crate::pnp::{PoseConfig, PoseEstimator, PoseResult};
use crate::sources::CameraFrame;
use crate::target::Target;

/// Settings of the pipeline.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PipelineConfig {
    /// The marker detector.
    pub detector: DetectorConfig,
    /// The pose estimator.
    pub pose: PoseConfig,
    /// Where each frame is searched for markers.
    pub search: SearchConfig,
    /// Markers the last frame used and this frame's search missed are looked for again where this frame's
    /// pose puts them, and kept where their bits read their ids (`keep`). Off by default here (`record`
    /// and `track` turn it on with `--keep-markers`); the twin's scenarios keep markers unless told not to
    /// (`[sensor] keep_markers`), since with it the twin's rotation error holds plateaus as the real one
    /// does (docs/fidelity.md, sessions 10 and 11).
    pub keep_markers: bool,
}

/// Where each frame is searched for markers.
///
/// With `track_region`, a frame after one with a pose is searched only around the target's projection at
/// that pose, widened for the target's motion (a quarter of the frame or less where the target is small in
/// it: detection's threshold, labelling and contours cost in proportion to the area). Where the two frames
/// before had poses, the motion is the projection's largest move between them, per camera frame counted,
/// times the frames since the last, times `motion_gain`, plus `min_motion_margin_px` (at most the fixed
/// margin): a camera at hundreds of frames a second moves the target a pixel or two a frame, and the region
/// shrinks to the target with its guard. The result stands
/// only if the whole target, projected at the pose it gives, lies inside the region by the detector's guard
/// ([`Detector::region_guard_px`]): then every target marker the whole frame would show was searched for
/// exactly as in the whole frame, and detections and pose are the same bit for bit. Otherwise (the target
/// moved farther than the margin, or no pose) the frame is searched again whole and solved from the same
/// start. Markers of other targets are only seen in the region.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SearchConfig {
    /// Search around the target's last projection.
    pub track_region: bool,
    /// The region's margin for the target's motion between frames, pixels beyond the guard...
    pub motion_margin_px: f64,
    /// ... plus this fraction of the projection's larger side.
    pub motion_margin_fraction: f64,
    /// The motion margin where the last two frames had poses: their projections' largest move (per camera
    /// frame, times the frames since the last) times this...
    pub motion_gain: f64,
    /// ... plus this, pixels (never above the fixed margin above).
    pub min_motion_margin_px: f64,
}

impl PipelineConfig {
    /// The default settings, searching every frame whole where `whole_frames` says so.
    pub fn searching(whole_frames: bool) -> Self {
        let search = SearchConfig { track_region: !whole_frames, ..SearchConfig::default() };
        Self { search, ..Self::default() }
    }
}

impl Default for SearchConfig {
    fn default() -> Self {
        Self {
            track_region: true,
            motion_margin_px: 24.0,
            motion_margin_fraction: 0.15,
            motion_gain: 2.0,
            min_motion_margin_px: 4.0,
        }
    }
}

/// How the frames were searched.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct SearchStats {
    /// Frames whose pose came from the region around the target's last projection.
    pub in_region: usize,
    /// Frames searched whole from the start (no pose before, or `track_region` off).
    pub whole: usize,
    /// Frames searched in a region first, then whole (the target reached beyond it, or no pose).
    pub widened: usize,
    /// Markers kept from the frame before, which the search had missed (summed over the frames).
    #[serde(default)]
    pub kept_markers: usize,
}

/// The bounding box of the target's corners projected at `camera_from_target`: `[min x, min y, max x,
/// max y]` pixels; `None` if a corner is behind the camera.
fn projected_box(camera: &Camera, target: &Target, camera_from_target: &Isometry3<f64>) -> Option<[f64; 4]> {
    let mut b = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
    for p in target.markers.iter().flat_map(|m| &m.corners_m) {
        let uv = camera.project(&(camera_from_target * p))?;
        b = [b[0].min(uv.x), b[1].min(uv.y), b[2].max(uv.x), b[3].max(uv.y)];
    }
    b.iter().all(|v| v.is_finite()).then_some(b)
}

/// The calibrated cell as the pipeline knows it (the calibration, not the truth).
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    /// The camera's intrinsics.
    pub camera: Camera,
    /// The target's marker corners.
    pub target: Target,
    /// Camera to fixed base (hand-eye calibration).
    pub fb_from_camera: Isometry3<f64>,
    /// The reported tool frame in the target's (the end effector's calibration).
    pub target_from_tool: Isometry3<f64>,
}

/// What one frame gave.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameEstimate {
    /// The frame's counter.
    pub index: usize,
    /// The frame's timestamp, s.
    pub time_s: f64,
    /// Ids of the markers detected (target or not; other targets only where they lie in the region searched:
    /// [`SearchConfig`]).
    pub detected_ids: Vec<u32>,
    /// The LM pose and its diagnostics, `None` if no pose was found.
    pub pose: Option<PoseResult>,
    /// The tool in the fixed base frame through the calibrated chain.
    pub fb_from_tool: Option<Isometry3<f64>>,
}

/// Detector, pose estimator and calibrated frames.
#[derive(Debug)]
pub struct PosePipeline {
    calibration: Calibration,
    search: SearchConfig,
    detector: Detector,
    estimator: PoseEstimator,
    detections: Vec<Detection>,
    /// The target's projection at the last pose (`None` after a frame without one), and that frame's index.
    last_box: Option<([f64; 4], usize)>,
    /// The projection's largest move per camera frame between the last two frames, where both had a pose.
    motion_px: Option<f64>,
    search_stats: SearchStats,
    keep_markers: bool,
    kept: keep::KeptMarkers,
}

impl PosePipeline {
    /// A pipeline for `calibration`.
    pub fn new(calibration: Calibration, config: &PipelineConfig) -> Self {
        let (w, h) = (calibration.camera.width as usize, calibration.camera.height as usize);
        Self {
            detector: Detector::new(config.detector, w, h),
            estimator: PoseEstimator::new(config.pose),
            calibration,
            search: config.search,
            detections: Vec::new(),
            last_box: None,
            motion_px: None,
            search_stats: SearchStats::default(),
            keep_markers: config.keep_markers,
            kept: keep::KeptMarkers::default(),
        }
    }

    /// How the frames processed so far were searched.
    pub fn search_stats(&self) -> SearchStats {
        self.search_stats
    }

    /// The region to search in frame `index`: the target's last projection widened by the guard and the
    /// motion margin, within the image.
    fn next_region(&self, index: usize, w: usize, h: usize) -> Option<Region> {
        let (b, last) = self.last_box.filter(|_| self.search.track_region)?;
        let guard = self.detector.region_guard_px(w, h) as f64;
        let side = (b[2] - b[0]).max(b[3] - b[1]);
        let s = &self.search;
        let fixed = s.motion_margin_px + s.motion_margin_fraction * side;
        let motion = match self.motion_px {
            Some(per_frame) => {
                let frames = index.saturating_sub(last).max(1) as f64;
                (s.min_motion_margin_px + s.motion_gain * per_frame * frames).min(fixed)
            }
            None => fixed,
        };
        let margin = guard + motion;
        let clamp = |v: f64, limit: usize| v.clamp(0.0, limit as f64);
        let region = Region {
            x0: clamp((b[0] - margin).floor(), w) as usize,
            y0: clamp((b[1] - margin).floor(), h) as usize,
            x1: clamp((b[2] + margin).ceil() + 1.0, w) as usize,
            y1: clamp((b[3] + margin).ceil() + 1.0, h) as usize,
        };
        Some(region.aligned(TILE, w, h))
    }

    /// Whether the projection `b` lies inside `region` by the detector's guard on every side that is not
    /// the image's border.
    fn covers(&self, region: &Region, b: &[f64; 4], w: usize, h: usize) -> bool {
        let guard = self.detector.region_guard_px(w, h) as f64;
        (region.x0 == 0 || b[0] >= (region.x0 as f64) + guard)
            && (region.y0 == 0 || b[1] >= (region.y0 as f64) + guard)
            && (region.x1 == w || b[2] + guard < region.x1 as f64)
            && (region.y1 == h || b[3] + guard < region.y1 as f64)
    }

    /// The calibration used.
    pub fn calibration(&self) -> &Calibration {
        &self.calibration
    }

    /// The detections of the last frame processed.
    pub fn detections(&self) -> &[Detection] {
        &self.detections
    }

    /// Refuses a frame of another size than the calibration's camera (another camera, or the wrong
    /// calibration: its poses would be wrong without any other sign).
    pub fn check_frame(&self, frame: &CameraFrame) -> Result<(), String> {
        let (w, h) = (frame.image.width, frame.image.height);
        let c = &self.calibration.camera;
        if (w, h) != (c.width as usize, c.height as usize) {
            return Err(format!(
                "frame {} is {w} x {h} pixels, the calibration's camera {} x {}: wrong camera or calibration",
                frame.index, c.width, c.height
            ));
        }
        Ok(())
    }

    /// Detects, solves and transforms one frame.
    pub fn process(&mut self, frame: &CameraFrame) -> FrameEstimate {
        self.process_timed(frame).0
    }

    /// [`process`](Self::process), with the seconds spent detecting and solving.
    pub fn process_timed(&mut self, frame: &CameraFrame) -> (FrameEstimate, [f64; 2]) {
        let view = frame.image.view();
        let (w, h) = (view.width(), view.height());
        let mut times = [0.0; 2];
        let region = self.next_region(frame.index, w, h).filter(|r| !r.is_whole(w, h));
        let start = self.estimator.previous();
        let mut pose = self.detect_and_solve(&view, region, &mut times);
        let c = &self.calibration;
        let mut projection = pose.and_then(|p| projected_box(&c.camera, &c.target, &p.camera_from_target));
        match region {
            Some(r) if projection.is_some_and(|b| self.covers(&r, &b, w, h)) => {
                self.search_stats.in_region += 1
            }
            Some(_) => {
                self.search_stats.widened += 1;
                self.estimator.set_previous(start);
                pose = self.detect_and_solve(&view, None, &mut times);
                let c = &self.calibration;
                projection = pose.and_then(|p| projected_box(&c.camera, &c.target, &p.camera_from_target));
            }
            None => self.search_stats.whole += 1,
        }
        if self.keep_markers
            && let Some(found) = pose
            && let Some(with_kept) = self.solve_with_kept(&view, start, &found, &mut times)
        {
            pose = Some(with_kept);
            let c = &self.calibration;
            projection = projected_box(&c.camera, &c.target, &with_kept.camera_from_target);
        }
        self.kept.remember(&self.detections);
        self.motion_px = match (self.last_box, projection) {
            (Some((before, last)), Some(now)) => {
                let moved = (0..4).map(|k| (now[k] - before[k]).abs()).fold(0.0, f64::max);
                Some(moved / frame.index.saturating_sub(last).max(1) as f64)
            }
            _ => None,
        };
        self.last_box = projection.map(|b| (b, frame.index));
        let [detect_s, pose_s] = times;
        let c = &self.calibration;
        let fb_from_tool = pose.map(|p| c.fb_from_camera * p.camera_from_target * c.target_from_tool);
        let estimate = FrameEstimate {
            index: frame.index,
            time_s: frame.time_s,
            detected_ids: self.detections.iter().map(|d| d.id).collect(),
            pose,
            fb_from_tool,
        };
        (estimate, [detect_s, pose_s])
    }

    /// Looks again for the markers of the frame before that this frame's search missed, where `found` puts
    /// them ([`keep`]), and solves the pose again from `start` with those kept; `None` when none was kept
    /// (or the pose could not be solved again, which leaves `found` the last pose). Adds the seconds to
    /// `times`.
    fn solve_with_kept(
        &mut self,
        view: &crate::image::GrayView<'_>,
        start: Option<Isometry3<f64>>,
        found: &PoseResult,
        times: &mut [f64; 2],
    ) -> Option<PoseResult> {
        let clock = std::time::Instant::now();
        let c = &self.calibration;
        let kept = self.kept.look_again(
            &mut self.detector,
            view,
            c,
            &found.camera_from_target,
            &mut self.detections,
        );
        times[0] += clock.elapsed().as_secs_f64();
        if kept == 0 {
            return None;
        }
        let clock = std::time::Instant::now();
        self.search_stats.kept_markers += kept;
        self.estimator.set_previous(start);
        let solved = self.estimator.estimate(&c.camera, &c.target, &self.detections);
        if solved.is_none() {
            self.estimator.set_previous(Some(found.camera_from_target));
        }
        times[1] += clock.elapsed().as_secs_f64();
        solved
    }

    /// Detects the markers of `region` (the whole frame for `None`) and solves the pose, adding the seconds
    /// of each to `times`.
    fn detect_and_solve(
        &mut self,
        view: &crate::image::GrayView<'_>,
        region: Option<Region>,
        times: &mut [f64; 2],
    ) -> Option<PoseResult> {
        let c = &self.calibration;
        let clock = std::time::Instant::now();
        self.detector.detect_in(view, region, Some(&c.camera), &mut self.detections);
        let detect_s = clock.elapsed().as_secs_f64();
        let pose = self.estimator.estimate(&c.camera, &c.target, &self.detections);
        times[0] += detect_s;
        times[1] += clock.elapsed().as_secs_f64() - detect_s;
        pose
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]
    use super::*;
    use crate::target::five_face::FiveFaceConfig;

    fn pipeline() -> PosePipeline {
        let calibration = Calibration {
            camera: Camera::pinhole(640, 480, 800.0, 800.0, 320.0, 240.0),
            target: FiveFaceConfig::default().build(),
            fb_from_camera: Isometry3::identity(),
            target_from_tool: Isometry3::identity(),
        };
        PosePipeline::new(calibration, &PipelineConfig::default())
    }

    /// The region's margin beyond the box on its left side (the box lies well inside the image).
    fn left_margin(p: &PosePipeline, index: usize) -> f64 {
        let region = p.next_region(index, 640, 480).unwrap();
        200.0 - region.x0 as f64
    }

    #[test]
    fn the_region_shrinks_to_the_motion_seen_and_grows_with_the_frames_skipped() {
        let mut p = pipeline();
        let guard = p.detector.region_guard_px(640, 480) as f64;
        p.last_box = Some(([200.0, 150.0, 300.0, 250.0], 10));
        // No motion known yet: the fixed margin (24 px plus 15 % of the 100 px side).
        let fixed = left_margin(&p, 11);
        assert!((fixed - (guard + 24.0 + 15.0)).abs() <= TILE as f64, "{fixed}");
        // 1.5 px a frame: 4 + 2 x 1.5 px beyond the guard on the next frame, within a tile.
        p.motion_px = Some(1.5);
        let next = left_margin(&p, 11);
        assert!((next - (guard + 7.0)).abs() <= TILE as f64, "{next}");
        // Five frames on (four dropped): 4 + 2 x 1.5 x 5.
        let later = left_margin(&p, 15);
        assert!((later - (guard + 19.0)).abs() <= TILE as f64, "{later}");
        // Never beyond the fixed margin.
        p.motion_px = Some(40.0);
        assert_eq!(left_margin(&p, 11), fixed);
        // Frames out of order count as one frame on.
        p.motion_px = Some(1.5);
        assert_eq!(left_margin(&p, 3), next);
    }
}
