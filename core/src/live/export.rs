//! From a recording's streams to the paper's synchronised samples (what `millpose export` writes).
//!
//! The rule, on the host clock (the receive times every stream shares):
//! - samples are taken at the multiples of the period `P` (0.1 s at 10 Hz), from the first one by which
//!   every stream has delivered (an LM pose, a robot message, a valid tracker measurement) to the last
//!   one before any stream ends;
//! - sample `k` at `t_k` takes from each stream its latest message received by `t_k` (within
//!   [`ARRIVAL_TOLERANCE_S`]): the LM pose of the latest frame that gave one, the robot's torques, the
//!   tracker's latest valid pose. This is what a sampler running live takes, and what `run` does.
//! - a stream is stale at `t_k` when its latest message is older than `P`; the LM pose is held when no
//!   new frame gave a pose since the previous sample. Such rows are kept, counted and reported (or left
//!   out with `drop_stale`).

use serde::Serialize;

use crate::io::mcap_recording::LmMessage;
use crate::pipeline::ARRIVAL_TOLERANCE_S;
use crate::pose::XyzRpy;
use crate::recording::{Recording, Sample};
use crate::sources::{RobotState, TrackerMeasurement, TrackerStatus, seconds};
use crate::{Error, Result};

/// What the export did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ExportStats {
    /// The sample period, s.
    pub period_s: f64,
    /// Host time of the first sample, s.
    pub first_sample_s: f64,
    /// Rows written.
    pub rows: usize,
    /// Rows whose LM pose was held (no new frame with a pose since the previous row).
    pub held_lm: usize,
    /// Rows whose robot message was older than the period.
    pub stale_robot: usize,
    /// Rows whose tracker measurement was older than the period.
    pub stale_tracker: usize,
    /// Rows left out because a stream was stale (with `drop_stale`).
    pub dropped_rows: usize,
    /// Frames recorded, and how many gave a pose.
    pub frames: usize,
    /// Frames with a pose.
    pub frames_with_pose: usize,
    /// Robot messages.
    pub robot_messages: usize,
    /// Tracker measurements, and how many were invalid.
    pub tracker_measurements: usize,
    /// Invalid tracker measurements (not used).
    pub tracker_invalid: usize,
}

/// The latest index of `times` at or before `t` (times ascending), advancing `cursor`.
fn latest(times: &[f64], cursor: &mut usize, t: f64) -> Option<usize> {
    while *cursor < times.len() && times[*cursor] <= t {
        *cursor += 1;
    }
    cursor.checked_sub(1)
}

/// Synchronises the recorded streams at `period_s` by the rule of this module.
pub fn synchronise_recorded(
    name: &str,
    lm: &[LmMessage],
    robot: &[RobotState],
    tracker: &[TrackerMeasurement],
    period_s: f64,
    drop_stale: bool,
) -> Result<(Recording, ExportStats)> {
    if !(period_s.is_finite() && period_s > 0.0) {
        return Err(Error::config("export rate", format!("a period of {period_s} s")));
    }
    let poses: Vec<(f64, [f64; 6])> =
        lm.iter().filter_map(|m| m.fb_from_tool.map(|p| (seconds(m.host_ts_ns), p.row()))).collect();
    let valid: Vec<&TrackerMeasurement> = tracker.iter().filter(|m| m.status == TrackerStatus::Ok).collect();
    let mut stats = ExportStats {
        period_s,
        frames: lm.len(),
        frames_with_pose: poses.len(),
        robot_messages: robot.len(),
        tracker_measurements: tracker.len(),
        tracker_invalid: tracker.len() - valid.len(),
        ..ExportStats::default()
    };
    let missing = [
        (poses.is_empty(), "frames with an LM pose (/pose/lm)"),
        (robot.is_empty(), "robot messages (/robot/state)"),
        (valid.is_empty(), "valid tracker measurements (/tracker/pose)"),
    ];
    if let Some((_, what)) = missing.iter().find(|(empty, _)| *empty) {
        return Err(Error::source(name, format!("the recording has no {what}: nothing to synchronise")));
    }
    let lm_times: Vec<f64> = poses.iter().map(|p| p.0).collect();
    let robot_times: Vec<f64> = robot.iter().map(|r| r.time_s).collect();
    let tracker_times: Vec<f64> = valid.iter().map(|m| m.time_s).collect();
    let first = lm_times[0].max(robot_times[0]).max(tracker_times[0]);
    let last = [&lm_times, &robot_times, &tracker_times]
        .iter()
        .map(|t| t[t.len() - 1])
        .fold(f64::INFINITY, f64::min);
    let k0 = ((first - ARRIVAL_TOLERANCE_S) / period_s).ceil() as i64;
    let k1 = ((last + ARRIVAL_TOLERANCE_S) / period_s).floor() as i64;
    let count = k1.saturating_sub(k0).saturating_add(1);
    if count > crate::limits::MAX_MAT_ROWS as i64 {
        return Err(Error::source(
            name,
            format!(
                "the streams overlap from {first:.3} s to {last:.3} s: {count} samples, more than the {} a dataset file may hold",
                crate::limits::MAX_MAT_ROWS
            ),
        ));
    }
    stats.first_sample_s = k0 as f64 * period_s;
    let (mut a, mut b, mut c) = (0, 0, 0);
    let mut previous_lm = None;
    let mut samples = Vec::new();
    for k in k0..=k1 {
        let t = k as f64 * period_s;
        let window = t + ARRIVAL_TOLERANCE_S;
        let (Some(i), Some(j), Some(m)) = (
            latest(&lm_times, &mut a, window),
            latest(&robot_times, &mut b, window),
            latest(&tracker_times, &mut c, window),
        ) else {
            continue;
        };
        let held = previous_lm == Some(i);
        previous_lm = Some(i);
        let robot_stale = t - robot_times[j] > period_s + ARRIVAL_TOLERANCE_S;
        let tracker_stale = t - tracker_times[m] > period_s + ARRIVAL_TOLERANCE_S;
        stats.held_lm += usize::from(held);
        stats.stale_robot += usize::from(robot_stale);
        stats.stale_tracker += usize::from(tracker_stale);
        if drop_stale && (held || robot_stale || tracker_stale) {
            stats.dropped_rows += 1;
            continue;
        }
        samples.push(Sample {
            camera_lm: XyzRpy::from_dataset_row(&poses[i].1),
            truth: XyzRpy::from_isometry(&valid[m].fb_from_tool),
            torques_nm: robot[j].torques_nm,
        });
    }
    stats.rows = samples.len();
    if samples.is_empty() {
        return Err(Error::source(
            name,
            "the streams never overlap for a whole sample period: no rows".to_string(),
        ));
    }
    Ok((Recording { name: name.to_string(), sample_period_secs: period_s, samples }, stats))
}
