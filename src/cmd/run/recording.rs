//! The rerun recording of a finished run: the robot, the trajectories and the errors.

use anyhow::Result;
use millpose_core::correct::MethodName;
use millpose_core::pose::{MM_PER_M, XyzRpy, rotation_angle_between_rad};
use millpose_sim::twin::Twin;

use crate::report::ProcessResults;
use crate::rerun_log::RunLog;

/// Logs the robot at the samples' `times` and every method's trajectory and errors (the validated rows of
/// its largest training split; every row for `lm`).
pub fn log_run(log: &RunLog, twin: &Twin, times: &[f64], results: &ProcessResults) -> Result<()> {
    let samples = &twin.run.samples;
    let every = twin.scenario.file.recording.robot_every;
    let (mut robot_times, mut joints, mut targets) = (Vec::new(), Vec::new(), Vec::new());
    for t in times.iter().step_by(every) {
        let i = samples.partition_point(|s| s.time_secs < *t).min(samples.len().saturating_sub(1));
        if let Some(s) = samples.get(i) {
            robot_times.push(*t);
            joints.push(s.joints_rad);
            targets.push(s.fb_from_target);
        }
    }
    log.robot(&robot_times, &joints, &targets)?;
    let recording = &results.recording;
    let truth: Vec<XyzRpy> = recording.samples.iter().map(|s| s.truth).collect();
    log.trajectory("truth", times, &truth)?;
    for m in &results.methods {
        let Some(split) = m.splits.iter().max_by(|a, b| a.train_fraction.total_cmp(&b.train_fraction)) else {
            continue;
        };
        let (start, estimates): (usize, Vec<XyzRpy>) = if m.method == MethodName::Lm {
            (0, recording.samples.iter().map(|s| s.camera_lm).collect())
        } else {
            (split.train_rows, split.estimates.clone())
        };
        let ts = &times[start..start + estimates.len()];
        log.trajectory(m.method.name(), ts, &estimates)?;
        let (mut pe, mut re) = (Vec::with_capacity(estimates.len()), Vec::with_capacity(estimates.len()));
        for (e, s) in estimates.iter().zip(&recording.samples[start..]) {
            pe.push((e.position_m - s.truth.position_m).norm() * MM_PER_M);
            re.push(rotation_angle_between_rad(&e.rotation(), &s.truth.rotation()).to_degrees());
        }
        log.errors(m.method.name(), ts, &pe, &re)?;
    }
    Ok(())
}
