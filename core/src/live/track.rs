//! `track`'s per-frame work: the LM pose through the calibrated chain, its covariance in the fixed base
//! frame, and the correction with the latest torques.
//!
//! A model steps on its training rows' period (0.1 s for the dataset's 10 Hz); a camera delivers faster. A
//! frame at or past the model's next step is a step: the corrector takes it and moves on. A frame between
//! steps is corrected on a copy of the corrector as if it were the next step, leaving the stream's state as
//! it was, so every frame gets the correction of the latest torques and lags keep their spacing.

use nalgebra::{Matrix3, Matrix6};
use serde::Serialize;

use crate::correct::Corrector;
use crate::io::mcap_recording::PoseRow;
use crate::pipeline::{ARRIVAL_TOLERANCE_S, Calibration, FrameEstimate};
use crate::pnp::PoseResult;
use crate::pose::XyzRpy;
use crate::recording::Measurement;

/// A corrector stepped on its model's period (see the module docs).
pub struct LiveCorrector {
    corrector: Box<dyn Corrector>,
    period_s: f64,
    next_step_s: Option<f64>,
    /// The last frame's time and the intervals between the last few frames, s.
    last_s: Option<f64>,
    intervals: std::collections::VecDeque<f64>,
}

impl std::fmt::Debug for LiveCorrector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveCorrector")
            .field("period_s", &self.period_s)
            .field("next_step_s", &self.next_step_s)
            .finish()
    }
}

impl LiveCorrector {
    /// `corrector` stepping every `period_s`.
    pub fn new(corrector: Box<dyn Corrector>, period_s: f64) -> Self {
        Self {
            corrector,
            period_s,
            next_step_s: None,
            last_s: None,
            intervals: std::collections::VecDeque::new(),
        }
    }

    /// How early a frame may come and still be the step's: half the camera's frame interval (the shortest of
    /// the last eight, so a gap does not widen it), at least [`ARRIVAL_TOLERANCE_S`], at most half the
    /// period. A frame jittered by a millisecond or two on a slow camera still steps the model on time.
    fn tolerance_s(&self) -> f64 {
        let frame = self.intervals.iter().copied().fold(f64::INFINITY, f64::min);
        let half = if frame.is_finite() { 0.5 * frame } else { 0.0 };
        half.clamp(ARRIVAL_TOLERANCE_S, (0.5 * self.period_s).max(ARRIVAL_TOLERANCE_S))
    }

    /// The model's period, s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// The corrected pose of a measurement at `time_s`, and whether it was a step.
    pub fn correct(&mut self, time_s: f64, measurement: &Measurement) -> (XyzRpy, bool) {
        if let Some(last) = self.last_s
            && time_s > last
        {
            self.intervals.push_back(time_s - last);
            if self.intervals.len() > 8 {
                self.intervals.pop_front();
            }
        }
        self.last_s = Some(time_s);
        let tolerance = self.tolerance_s();
        match self.next_step_s {
            Some(next) if time_s + tolerance < next => {
                (self.corrector.clone_box().correct(measurement), false)
            }
            _ => {
                // The next step is a period on, or (after a gap of more than a period) a period after this one.
                let next = match self.next_step_s {
                    Some(n) if time_s < n + self.period_s => n + self.period_s,
                    _ => time_s + self.period_s,
                };
                self.next_step_s = Some(next);
                (self.corrector.correct(measurement), true)
            }
        }
    }
}

/// The LM pose's covariance as `fb_from_tool`'s: position (mm) and rotation vector (deg), both in the fixed
/// base frame, from the estimator's covariance of the left perturbation of `camera_from_target`.
pub fn fb_covariance(
    calibration: &Calibration,
    pose: &PoseResult,
    fb_from_tool: &nalgebra::Isometry3<f64>,
) -> [[f64; 6]; 6] {
    let ra = calibration.fb_from_camera.rotation.to_rotation_matrix().into_inner();
    let arm = fb_from_tool.translation.vector - calibration.fb_from_camera.translation.vector;
    let cross = Matrix3::new(0.0, -arm.z, arm.y, arm.z, 0.0, -arm.x, -arm.y, arm.x, 0.0);
    // (omega, v) in the camera frame -> (dp, dtheta) in the fixed base frame.
    let mut j = Matrix6::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-cross * ra * 1e3));
    j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(ra * 1e3));
    j.fixed_view_mut::<3, 3>(3, 0).copy_from(&(ra * 1f64.to_degrees()));
    let c = j * pose.covariance * j.transpose();
    std::array::from_fn(|r| std::array::from_fn(|k| c[(r, k)]))
}

/// How long each stage of one frame took, ms.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StageLatency {
    /// Marker detection.
    pub detect: f64,
    /// LM pose and the frame chain.
    pub pose: f64,
    /// The correction.
    pub correct: f64,
    /// From the frame's arrival at the pipeline's queue to its line being ready.
    pub total: f64,
}

/// How stale an input was when the frame was corrected, s (host clock).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Staleness {
    /// The robot message used: the frame's time less the message's (`None`: none had arrived).
    pub robot_s: Option<f64>,
}

/// One line of `track`'s output.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrackLine {
    /// The camera's frame counter.
    pub frame: u64,
    /// The frame's host time, s.
    pub time_s: f64,
    /// The camera's timestamp, s.
    pub device_time_s: f64,
    /// Marker ids detected.
    pub markers: Vec<u32>,
    /// Markers that gave the pose.
    pub markers_used: usize,
    /// The LM `fb_from_tool` (mm, deg), `null` without a pose.
    pub lm: Option<PoseRow>,
    /// The corrected `fb_from_tool`, `null` without a pose or without torques yet.
    pub corrected: Option<PoseRow>,
    /// Whether the correction stepped the model on this frame (see [`LiveCorrector`]).
    pub model_step: bool,
    /// The LM pose's covariance: position (mm) and rotation vector (deg) in the fixed base frame.
    pub covariance_mm_deg: Option<[[f64; 6]; 6]>,
    /// RMS reprojection error, px.
    pub reprojection_rms_px: Option<f64>,
    /// How stale each input was.
    pub stale: Staleness,
    /// Latency per stage, ms.
    pub latency_ms: StageLatency,
}

impl TrackLine {
    /// The line of a frame's estimate (the correction filled in by the caller).
    pub fn of(
        frame_index: usize,
        time_s: f64,
        device_time_s: f64,
        estimate: &FrameEstimate,
        calibration: &Calibration,
    ) -> Self {
        let lm = estimate.fb_from_tool.as_ref().map(|p| PoseRow::of(&XyzRpy::from_isometry(p)));
        let covariance = match (&estimate.pose, &estimate.fb_from_tool) {
            (Some(pose), Some(fb)) => Some(fb_covariance(calibration, pose, fb)),
            _ => None,
        }
        // The estimator's covariance is infinite where it could not be computed: none, rather than NaNs.
        .filter(|c| c.iter().flatten().all(|v| v.is_finite()));
        Self {
            frame: frame_index as u64,
            time_s,
            device_time_s,
            markers: estimate.detected_ids.clone(),
            markers_used: estimate.pose.as_ref().map_or(0, |p| p.markers_used),
            lm,
            corrected: None,
            model_step: false,
            covariance_mm_deg: covariance,
            reprojection_rms_px: estimate.pose.as_ref().map(|p| p.reprojection_rms_px),
            stale: Staleness::default(),
            latency_ms: StageLatency::default(),
        }
    }
}

/// The 50th and 99th percentiles and the largest of a latency, ms.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct LatencySummary {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

impl LatencySummary {
    /// Of `values` (ms).
    pub fn of(values: &[f64]) -> Self {
        let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
        if sorted.is_empty() {
            return Self::default();
        }
        sorted.sort_by(f64::total_cmp);
        Self {
            p50: crate::stats::quantile_linear(&sorted, 0.5),
            p99: crate::stats::quantile_linear(&sorted, 0.99),
            max: sorted[sorted.len() - 1],
        }
    }
}

/// `track`'s summary (`--json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TrackSummary {
    /// `millpose-track-summary/1`.
    pub format: String,
    /// Frames processed.
    pub frames: u64,
    /// Frames that gave a pose.
    pub frames_with_pose: u64,
    /// Frames dropped because processing fell behind the camera.
    pub dropped_frames: u64,
    /// Frames corrected with a robot message older than the model's period (or with none).
    pub stale_robot_frames: u64,
    /// Model steps.
    pub model_steps: u64,
    /// Latency per stage, ms.
    pub latency_ms: StageSummary,
    /// Wall time, s.
    pub wall_s: f64,
    /// Frames processed per second of wall time.
    pub frames_per_s: f64,
    /// What each source's link to its device counted (network and followed sources).
    pub links: Vec<crate::sources::LinkReport>,
    /// How the frames were searched for markers (around the target's last projection, or whole).
    pub search: crate::pipeline::SearchStats,
}

/// Latency summaries per stage.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StageSummary {
    /// Detection.
    pub detect: LatencySummary,
    /// Pose.
    pub pose: LatencySummary,
    /// Correction.
    pub correct: LatencySummary,
    /// Arrival to output.
    pub total: LatencySummary,
}

/// Collects the latencies of the frames.
#[derive(Clone, Debug, Default)]
pub struct LatencyLog {
    stages: [Vec<f64>; 4],
}

impl LatencyLog {
    /// Adds a frame's.
    pub fn push(&mut self, l: &StageLatency) {
        for (v, x) in self.stages.iter_mut().zip([l.detect, l.pose, l.correct, l.total]) {
            v.push(x);
        }
    }

    /// The summaries.
    pub fn summary(&self) -> StageSummary {
        StageSummary {
            detect: LatencySummary::of(&self.stages[0]),
            pose: LatencySummary::of(&self.stages[1]),
            correct: LatencySummary::of(&self.stages[2]),
            total: LatencySummary::of(&self.stages[3]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::correct::LmOnly;

    /// Counts the steps it takes.
    #[derive(Clone)]
    struct Counter(u32);

    impl Corrector for Counter {
        fn correct(&mut self, m: &Measurement) -> XyzRpy {
            self.0 += 1;
            XyzRpy::new(m.camera_lm.position_m, nalgebra::Vector3::new(f64::from(self.0), 0.0, 0.0))
        }
        fn reset(&mut self) {
            self.0 = 0;
        }
        fn clone_box(&self) -> Box<dyn Corrector> {
            Box::new(self.clone())
        }
    }

    #[test]
    fn steps_on_the_models_period_and_corrects_between_on_a_copy() {
        let m = Measurement {
            camera_lm: XyzRpy::new(nalgebra::Vector3::zeros(), nalgebra::Vector3::zeros()),
            torques_nm: [0.0; 6],
        };
        let mut live = LiveCorrector::new(Box::new(Counter(0)), 0.1);
        let mut steps = Vec::new();
        // 375 Hz frames for a second: ten steps, every frame between them corrected as the next.
        for i in 0..375 {
            let (pose, step) = live.correct(i as f64 / 375.0, &m);
            if step {
                steps.push(i);
            }
            assert_eq!(pose.rpy_rad.x, (steps.len() + usize::from(!step)) as f64, "frame {i}");
        }
        assert_eq!(steps.len(), 10, "{steps:?}");
        // After a gap of more than a period (no pose for 0.35 s), the frame that ends it is a step and the
        // next step is a whole period later, not the next frame.
        let mut live = LiveCorrector::new(Box::new(Counter(0)), 0.1);
        assert!(live.correct(0.0, &m).1);
        assert!(live.correct(0.35, &m).1);
        assert!(!live.correct(0.3527, &m).1);
        assert!(!live.correct(0.44, &m).1);
        assert!(live.correct(0.45, &m).1);
        let mut lm = LiveCorrector::new(Box::new(LmOnly), 0.1);
        assert!(lm.correct(0.0, &m).1);
        // A 10 Hz camera whose frames arrive up to 3 ms early or late: every frame is a step.
        let mut slow = LiveCorrector::new(Box::new(Counter(0)), 0.1);
        let jitter = [0.0, -0.003, 0.002, -0.0015, 0.003, -0.002, 0.0, -0.003];
        for (k, j) in jitter.iter().enumerate() {
            assert!(slow.correct(k as f64 * 0.1 + j, &m).1, "frame {k}");
        }
    }
}
