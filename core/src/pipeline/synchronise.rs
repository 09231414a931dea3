//! Sampling the pipeline's poses with the joint torques and the tracker's truth at the synchronised rate
//! (the paper's 10 Hz): which frame, torque read and tracker value each sample takes, and what was stale.

use nalgebra::Isometry3;
use serde::Serialize;

use super::{FrameEstimate, PosePipeline, SearchStats};
use crate::aruco::Detection;
use crate::pose::XyzRpy;
use crate::progress::Progress;
use crate::recording::{Recording, Sample};
use crate::sources::{CameraFrame, CameraSource, TorqueSource, TrackerSource};
use crate::{Error, Result};

/// When samples are taken: `count` samples every `period_s` from `start_s`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampleSchedule {
    /// Time of the first sample, s.
    pub start_s: f64,
    /// Time between samples, s.
    pub period_s: f64,
    /// Number of samples.
    pub count: usize,
}

impl SampleSchedule {
    /// Time of sample `k`.
    pub fn time(&self, k: usize) -> f64 {
        self.start_s + k as f64 * self.period_s
    }
}

/// Counts of what the stream gave.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StreamStats {
    /// Frames delivered by the camera and processed.
    pub frames: usize,
    /// Frames that gave a pose.
    pub frames_with_pose: usize,
    /// Frames with markers detected but no pose (LM failures).
    pub lm_failures: usize,
    /// Frames with no target marker detected.
    pub frames_without_markers: usize,
    /// Target markers detected per frame: mean.
    pub markers_per_frame_mean: f64,
    /// Target markers detected per frame: least.
    pub markers_per_frame_min: usize,
    /// Target markers detected per frame: most.
    pub markers_per_frame_max: usize,
    /// Mean reprojection RMS of the poses, pixels.
    pub reprojection_rms_px_mean: f64,
    /// Samples taken.
    pub samples: usize,
    /// Samples that held an earlier pose (no fresh frame with a pose in their window).
    pub held_samples: usize,
    /// How the frames were searched.
    pub search: SearchStats,
}

/// The synchronised recording and what the stream gave.
#[derive(Clone, Debug, PartialEq)]
pub struct Synchronised {
    /// The samples: LM pose, tracker truth, torques.
    pub recording: Recording,
    /// Counts.
    pub stats: StreamStats,
    /// For each sample, whether its LM pose is fresh (from a frame in its window) rather than held.
    pub fresh: Vec<bool>,
}

/// What [`synchronise`] calls with every processed frame: the frame, its estimate and its detections.
pub type FrameObserver<'a> = dyn FnMut(&CameraFrame, &FrameEstimate, &[Detection]) -> Result<()> + 'a;

/// One synchronised sample before the recording is assembled.
struct Row {
    pose: Option<Isometry3<f64>>,
    fresh: bool,
    truth: Isometry3<f64>,
    torques: [f64; 6],
}

/// How far after a sample's time a frame's stamp may lie and still count as arrived by then, s: the
/// trigger jitter of a camera triggered at the sample times (20 us RMS in the twin).
pub const ARRIVAL_TOLERANCE_S: f64 = 1e-3;

/// Runs the sources through `pipeline` and samples the result on `schedule`.
///
/// Sample `k` at `t_k` takes the pose of the latest frame stamped (on its arrival) at or before `t_k`, within
/// [`ARRIVAL_TOLERANCE_S`] (if that frame gave one and is newer than the previous sample's), the torques
/// and the tracker at `t_k`: a sampler running live can only take what has arrived. `on_frame` sees
/// every processed frame with its estimate and detections (for logging). Fails if no frame gives a pose.
#[allow(clippy::too_many_arguments, reason = "the sources, the pipeline and the schedule are all needed")]
pub fn synchronise(
    name: &str,
    camera: &mut dyn CameraSource,
    torques: &mut dyn TorqueSource,
    tracker: &mut dyn TrackerSource,
    pipeline: &mut PosePipeline,
    schedule: &SampleSchedule,
    progress: &dyn Progress,
    on_frame: &mut FrameObserver<'_>,
) -> Result<Synchronised> {
    if !(schedule.period_s.is_finite() && schedule.period_s > 0.0) || schedule.count == 0 {
        return Err(Error::config("sample schedule", format!("{schedule:?} has no samples")));
    }
    progress.start("samples", schedule.count as u64);
    let mut stats = StreamStats { markers_per_frame_min: usize::MAX, ..StreamStats::default() };
    let mut pending: Option<CameraFrame> = camera.next_frame()?;
    let mut last_pose: Option<Isometry3<f64>> = None;
    let mut rows: Vec<Row> = Vec::with_capacity(schedule.count);
    let mut rms_sum = 0.0;
    let mut marker_sum = 0usize;
    for k in 0..schedule.count {
        let t = schedule.time(k);
        let window_end = t + ARRIVAL_TOLERANCE_S;
        let mut fresh = false;
        while let Some(frame) = pending.take() {
            if frame.time_s >= window_end {
                pending = Some(frame);
                break;
            }
            let estimate = pipeline.process(&frame);
            let target_markers = estimate
                .detected_ids
                .iter()
                .filter(|id| pipeline.calibration.target.marker(**id).is_some())
                .count();
            stats.frames += 1;
            marker_sum += target_markers;
            stats.markers_per_frame_min = stats.markers_per_frame_min.min(target_markers);
            stats.markers_per_frame_max = stats.markers_per_frame_max.max(target_markers);
            match (&estimate.pose, estimate.fb_from_tool) {
                (Some(pose), Some(fb_from_tool)) => {
                    stats.frames_with_pose += 1;
                    rms_sum += pose.reprojection_rms_px;
                    last_pose = Some(fb_from_tool);
                    fresh = true;
                }
                _ if target_markers == 0 => stats.frames_without_markers += 1,
                _ => stats.lm_failures += 1,
            }
            on_frame(&frame, &estimate, pipeline.detections())?;
            pending = camera.next_frame()?;
        }
        let truth = tracker.fb_from_tool_at(t)?;
        let tau = torques.torques_at(t)?;
        rows.push(Row { pose: last_pose, fresh, truth, torques: tau });
        progress.advance(1);
    }
    let Some(first) = rows.iter().find_map(|r| r.pose) else {
        return Err(Error::config(
            "camera stream",
            format!("none of its {} frames gave a pose of the target", stats.frames),
        ));
    };
    stats.samples = rows.len();
    stats.search = pipeline.search_stats();
    stats.held_samples = rows.iter().filter(|r| !r.fresh).count();
    if stats.frames > 0 {
        stats.markers_per_frame_mean = marker_sum as f64 / stats.frames as f64;
    } else {
        stats.markers_per_frame_min = 0;
    }
    if stats.frames_with_pose > 0 {
        stats.reprojection_rms_px_mean = rms_sum / stats.frames_with_pose as f64;
    }
    let samples = rows
        .iter()
        .map(|r| Sample {
            camera_lm: XyzRpy::from_isometry(&r.pose.unwrap_or(first)),
            truth: XyzRpy::from_isometry(&r.truth),
            torques_nm: r.torques,
        })
        .collect();
    let fresh = rows.iter().map(|r| r.fresh).collect();
    Ok(Synchronised {
        recording: Recording { name: name.to_string(), sample_period_secs: schedule.period_s, samples },
        stats,
        fresh,
    })
}
