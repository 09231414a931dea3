//! What the dataset benchmarks share: finding the public dataset and loading a process from it.

use std::path::PathBuf;

use millpose_core::dataset::{self, Process};
use millpose_core::recording::Recording;

/// `$MILLPOSE_DATASET`, else `../shared/dataset` beside the checkout.
pub fn dataset_dir() -> PathBuf {
    std::env::var_os("MILLPOSE_DATASET")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/dataset"))
}

/// `process` from the dataset, or `None` (saying why, for `what`) when it cannot be read.
pub fn load(process: Process, what: &str) -> Option<Recording> {
    match dataset::load_process(&dataset_dir(), process) {
        Ok(r) => Some(r),
        Err(e) => {
            eprintln!("skipping {what} benchmarks: {e}");
            None
        }
    }
}
