//! The machining process: toolpaths of the paper's processes and the cutting forces along them.

pub mod cutting;
pub mod paths;
pub mod replay;
pub mod toolpath;

use std::sync::Arc;

use replay::ReplayedPath;
use toolpath::{PathSample, Toolpath};

/// The path a run follows: a process's programmed toolpath, or a recorded one replayed.
#[derive(Clone, Debug)]
pub enum ProcessPath {
    /// The synthetic toolpath of the process ([`paths`]).
    Programmed(Toolpath),
    /// A real recording's ground truth ([`replay`]).
    Replayed(Arc<ReplayedPath>),
}

impl ProcessPath {
    /// The replayed path where there is one, else the toolpath of `process` over `duration_s`.
    pub fn new(process: &paths::ProcessSpec, replay: Option<&Arc<ReplayedPath>>, duration_s: f64) -> Self {
        match replay {
            Some(replay) => Self::Replayed(Arc::clone(replay)),
            None => Self::Programmed(process.toolpath(duration_s)),
        }
    }

    /// The path at time `t` (clamped to its span).
    pub fn sample(&self, t: f64) -> PathSample {
        match self {
            Self::Programmed(p) => p.sample(t),
            Self::Replayed(p) => p.sample(t),
        }
    }

    /// Its length, s.
    pub fn duration_secs(&self) -> f64 {
        match self {
            Self::Programmed(p) => p.duration_secs(),
            Self::Replayed(p) => p.duration_secs(),
        }
    }
}
