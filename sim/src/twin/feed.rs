//! The machining samples shared between the thread that simulates and those that read them (the camera's
//! renderers, the torque and tracker sources): readers wait for the samples they need, so the physics runs
//! ahead of everything else and every stream is the same as if the run had been simulated first.

use nalgebra::Isometry3;

use millpose_core::recording::JOINTS;
use millpose_core::sources::{
    RobotState, RobotStream, TorqueSource, TrackerMeasurement, TrackerSource, TrackerStatus, TrackerStream,
};

use super::{Twin, tool_from_reported};
use crate::Result;
use crate::machining::{MachiningRun, MachiningSample};
use millpose_core::progress::Progress;

/// The machining samples as the physics takes them, shared between the thread that simulates and those
/// that read (camera, torques, tracker): readers wait for the samples they need.
#[derive(Debug, Default)]
pub struct SampleFeed {
    state: std::sync::Mutex<FeedState>,
    grown: std::sync::Condvar,
}

#[derive(Debug, Default)]
struct FeedState {
    samples: Vec<MachiningSample>,
    finished: bool,
    failed: Option<String>,
    cancelled: bool,
}

/// The samples around a span of time (see [`SampleFeed::window`]).
#[derive(Debug)]
pub struct SampleWindow {
    /// The samples from the last one before the span to the first one after it.
    pub samples: Vec<MachiningSample>,
    /// The run's last sample time, once the run has finished (`None` before, or when it kept none).
    pub end_s: Option<f64>,
}

impl SampleFeed {
    /// Simulates the twin's run into the feed (to call on its own thread while others read); returns the
    /// finished run, whose samples the feed then holds too. Readers waiting when the run fails get its error.
    pub fn simulate(&self, twin: &Twin, progress: &dyn Progress) -> Result<MachiningRun> {
        let mut batch = Vec::with_capacity(16);
        let mut on_sample = |sample: &MachiningSample| {
            batch.push(*sample);
            if batch.len() < 16 {
                return true;
            }
            self.extend(&mut batch)
        };
        let result = crate::machining::simulate_with(&twin.cell, &twin.machining, progress, &mut on_sample);
        let mut state = self.lock();
        state.samples.append(&mut batch);
        state.finished = true;
        if let Err(e) = &result {
            state.failed = Some(format!("the machining run failed: {e}"));
        }
        drop(state);
        self.grown.notify_all();
        result
    }

    /// Tells the simulating thread to stop (its run ends with an error), e.g. when the readers failed.
    pub fn cancel(&self) {
        self.lock().cancelled = true;
        self.grown.notify_all();
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, FeedState> {
        // A reader that panicked holding the lock left the samples as they were: they are still valid.
        self.state.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Appends `batch` (emptying it); false when the readers cancelled the run.
    fn extend(&self, batch: &mut Vec<MachiningSample>) -> bool {
        let mut state = self.lock();
        state.samples.append(batch);
        let go_on = !state.cancelled;
        drop(state);
        self.grown.notify_all();
        go_on
    }

    /// Waits until a sample later than `after_s` exists or the run has finished, then runs `read` on the
    /// samples so far and whether the run has finished.
    fn when_past<T>(
        &self,
        after_s: f64,
        read: impl FnOnce(&[MachiningSample], bool) -> T,
    ) -> std::result::Result<T, String> {
        let mut state = self.lock();
        loop {
            if let Some(e) = &state.failed {
                return Err(e.clone());
            }
            if state.finished || state.samples.last().is_some_and(|s| s.time_secs > after_s) {
                return Ok(read(&state.samples, state.finished));
            }
            state = self.grown.wait(state).unwrap_or_else(std::sync::PoisonError::into_inner);
        }
    }

    /// The samples that bracket `[from_s, to_s]` (the last one before `from_s` to the first one after
    /// `to_s`, as far as they exist), waiting for them: interpolating in them gives what interpolating in the
    /// whole run gives inside the span.
    pub fn window(&self, from_s: f64, to_s: f64) -> std::result::Result<SampleWindow, String> {
        self.when_past(to_s, |samples, finished| {
            let first = samples.partition_point(|s| s.time_secs < from_s).saturating_sub(1);
            let last = (samples.partition_point(|s| s.time_secs <= to_s) + 1).min(samples.len());
            SampleWindow {
                samples: samples[first..last.max(first)].to_vec(),
                end_s: if finished { samples.last().map(|s| s.time_secs) } else { Some(f64::INFINITY) },
            }
        })
    }

    /// Sample `index` of the run, waiting for it; `None` past the run's last sample.
    pub fn sample(&self, index: usize) -> std::result::Result<Option<MachiningSample>, String> {
        let mut state = self.lock();
        loop {
            if let Some(e) = &state.failed {
                return Err(e.clone());
            }
            if let Some(s) = state.samples.get(index) {
                return Ok(Some(*s));
            }
            if state.finished {
                return Ok(None);
            }
            state = self.grown.wait(state).unwrap_or_else(std::sync::PoisonError::into_inner);
        }
    }

    /// The sample nearest the latest update at or before `time_s` of a device that updates every
    /// `held_period_s` (sample and hold; `None`: the sample nearest `time_s`).
    fn held(&self, time_s: f64, held_period_s: Option<f64>) -> millpose_core::Result<MachiningSample> {
        match held_period_s {
            Some(p) => self.nearest(last_update_s(time_s, p)),
            None => self.nearest(time_s),
        }
    }

    /// The sample nearest `time_s` (waiting for the samples around it).
    fn nearest(&self, time_s: f64) -> millpose_core::Result<MachiningSample> {
        self.when_past(time_s, |samples, _| nearest(samples, time_s).copied())
            .map_err(|e| millpose_core::Error::config("machining run", e))?
    }
}

/// When a device that updates every `period_s` from the run's start last updated, at or before `time_s`
/// (a time on the update itself counts, to a nanosecond).
pub fn last_update_s(time_s: f64, period_s: f64) -> f64 {
    ((time_s + 1e-9) / period_s).floor() * period_s
}

/// The controller's torque reports from a [`SampleFeed`] (at the machining samples, nearest in time), held
/// between the updates that reach the sampler every `self.1` seconds where that is given.
#[derive(Clone, Copy, Debug)]
pub struct FedTorques<'a>(pub &'a SampleFeed, pub Option<f64>);

impl TorqueSource for FedTorques<'_> {
    fn torques_at(&mut self, time_s: f64) -> millpose_core::Result<[f64; JOINTS]> {
        Ok(self.0.held(time_s, self.1)?.torques_nm)
    }
}

/// The AT960's tool poses through the calibrated frame chain, from a [`SampleFeed`] (at the machining
/// samples, nearest in time), in the reported tool frame ([`tool_from_reported`]), held between the updates
/// that reach the sampler every `self.1` seconds where that is given.
#[derive(Clone, Copy, Debug)]
pub struct FedTracker<'a>(pub &'a SampleFeed, pub Option<f64>);

impl TrackerSource for FedTracker<'_> {
    fn fb_from_tool_at(&mut self, time_s: f64) -> millpose_core::Result<Isometry3<f64>> {
        Ok(self.0.held(time_s, self.1)?.fb_from_tool_tracker * tool_from_reported())
    }
}

/// The controller's messages from a [`SampleFeed`]: one per machining sample, stamped with its time on
/// both clocks (the twin's host receives instantly), until `end_s`.
#[derive(Clone, Copy, Debug)]
pub struct FedRobot<'a> {
    /// The feed.
    pub feed: &'a SampleFeed,
    /// The next sample's index.
    pub next: usize,
    /// No messages after this time, s.
    pub end_s: f64,
}

impl RobotStream for FedRobot<'_> {
    fn next_state(&mut self) -> millpose_core::Result<Option<RobotState>> {
        let Some((index, s)) = next_sample(self.feed, &mut self.next, self.end_s, "twin robot")? else {
            return Ok(None);
        };
        Ok(Some(RobotState {
            seq: index as u64,
            time_s: s.time_secs,
            device_time_s: s.time_secs,
            torques_nm: s.torques_nm,
            joints_rad: Some(s.joints_rad),
            flange_mm_deg: None,
        }))
    }
}

/// The AT960's measurements from a [`SampleFeed`]: one per machining sample, in the reported tool frame, until
/// `end_s`.
#[derive(Clone, Copy, Debug)]
pub struct FedTrackerStream<'a> {
    /// The feed.
    pub feed: &'a SampleFeed,
    /// The next sample's index.
    pub next: usize,
    /// No measurements after this time, s.
    pub end_s: f64,
}

impl TrackerStream for FedTrackerStream<'_> {
    fn next_measurement(&mut self) -> millpose_core::Result<Option<TrackerMeasurement>> {
        let Some((index, s)) = next_sample(self.feed, &mut self.next, self.end_s, "twin tracker")? else {
            return Ok(None);
        };
        Ok(Some(TrackerMeasurement {
            meas_id: index as u64,
            time_s: s.time_secs,
            device_time_s: s.time_secs,
            fb_from_tool: s.fb_from_tool_tracker * tool_from_reported(),
            status: TrackerStatus::Ok,
        }))
    }
}

/// Sample `*next` of the feed with its index, if it is not past `end_s` (waiting for it), moving `*next` on.
fn next_sample(
    feed: &SampleFeed,
    next: &mut usize,
    end_s: f64,
    stream: &str,
) -> millpose_core::Result<Option<(usize, MachiningSample)>> {
    let sample = feed.sample(*next).map_err(|e| millpose_core::Error::source(stream, e))?;
    let Some(s) = sample.filter(|s| s.time_secs <= end_s) else { return Ok(None) };
    *next += 1;
    Ok(Some((*next - 1, s)))
}

fn nearest(samples: &[MachiningSample], time_s: f64) -> millpose_core::Result<&MachiningSample> {
    let i = samples.partition_point(|s| s.time_secs < time_s);
    let candidates = [i.checked_sub(1), Some(i)];
    candidates
        .into_iter()
        .flatten()
        .filter_map(|k| samples.get(k))
        .min_by(|a, b| (a.time_secs - time_s).abs().total_cmp(&(b.time_secs - time_s).abs()))
        .ok_or_else(|| millpose_core::Error::config("machining run", "no samples"))
}
