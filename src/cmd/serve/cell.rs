//! The emulated cell's shared state: the twin's clock on the wall clock, the robot's latest message, and
//! the stop flag every device thread watches.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use millpose_core::sources::RobotState;

/// What the device threads share.
pub struct Cell {
    /// The wall time of the twin's zero: set by [`Cell::start`] once the camera has its first frame, so
    /// that no device runs ahead of a camera still setting up.
    t0: OnceLock<Instant>,
    /// The run's end, twin seconds.
    pub end_s: f64,
    robot: Mutex<Option<RobotState>>,
    stop: AtomicBool,
    /// Bumped by each `disconnect@T` fault: connections of an older generation close.
    pub generation: AtomicU64,
}

impl Cell {
    /// A cell whose twin time starts now.
    pub fn new(end_s: f64) -> Self {
        Self {
            t0: OnceLock::new(),
            end_s,
            robot: Mutex::new(None),
            stop: AtomicBool::new(false),
            generation: AtomicU64::new(0),
        }
    }

    /// Starts the twin's clock (again is a no-op).
    pub fn start(&self) {
        let _ = self.t0.set(Instant::now());
    }

    /// Whether the clock started.
    pub fn started(&self) -> bool {
        self.t0.get().is_some()
    }

    /// The wall time of the twin's zero, once started (waits for it; `None` if the cell stopped first).
    pub fn t0(&self) -> Option<Instant> {
        loop {
            if let Some(t0) = self.t0.get() {
                return Some(*t0);
            }
            if self.stopped() {
                return None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// The twin's time now, s (0 before the start).
    pub fn now_s(&self) -> f64 {
        self.t0.get().map_or(0.0, |t0| t0.elapsed().as_secs_f64())
    }

    /// Sleeps until twin time `t_s`; false when the cell stopped meanwhile.
    pub fn sleep_until(&self, t_s: f64) -> bool {
        let Some(t0) = self.t0() else { return false };
        let due = t0 + Duration::from_secs_f64(t_s.max(0.0));
        loop {
            if self.stopped() {
                return false;
            }
            let now = Instant::now();
            if now >= due {
                return true;
            }
            std::thread::sleep((due - now).min(Duration::from_millis(50)));
        }
    }

    /// The robot's latest message.
    pub fn robot(&self) -> Option<RobotState> {
        *self.robot.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Sets the robot's latest message.
    pub fn set_robot(&self, state: RobotState) {
        *self.robot.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some(state);
    }

    /// Stops every device.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// Whether the cell stopped.
    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Runs the `disconnect@T` events at their times (on its own thread until the cell stops).
    pub fn disconnects(&self, times: &[f64]) -> u64 {
        let mut times = times.to_vec();
        times.sort_by(f64::total_cmp);
        let mut done = 0;
        for t in times {
            if !self.sleep_until(t) {
                break;
            }
            self.generation.fetch_add(1, Ordering::SeqCst);
            done += 1;
        }
        done
    }
}
