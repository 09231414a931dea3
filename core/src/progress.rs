//! Progress of long work, reported to whoever shows it (a terminal bar in the CLI, nothing in tests).

/// Receives progress reports. Implementations must be cheap: algorithms call them in their loops.
pub trait Progress: Sync {
    /// A new stage of `total` steps begins.
    fn start(&self, stage: &str, total: u64);
    /// `steps` more steps of the current stage are done.
    fn advance(&self, steps: u64);
}

/// Progress that goes nowhere.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn start(&self, _stage: &str, _total: u64) {}
    fn advance(&self, _steps: u64) {}
}
