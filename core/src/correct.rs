//! Correction methods: from the LM pose and the joint torques to a better pose.
//!
//! A [`Method`] is trained on the first part of a recording and gives a [`Corrector`], which corrects one
//! live measurement at a time and carries whatever state it needs (lagged inputs, a filter state) between
//! calls, so the same object serves evaluation and live use.

pub mod ekf;
pub mod features;
pub mod lstm;
pub mod methods;
pub mod model_file;
pub mod snfir;

use std::path::{Path, PathBuf};

use crate::Result;
use crate::pose::XyzRpy;
use crate::progress::Progress;
use crate::recording::{Measurement, Sample};

pub use methods::{MethodName, MethodOptions};

/// Corrects a stream of measurements, one at a time.
pub trait Corrector: Send {
    /// The corrected pose for `measurement`, the next sample of the stream.
    fn correct(&mut self, measurement: &Measurement) -> XyzRpy;

    /// Forgets the stream so far (lags, filter state), as before the first sample.
    fn reset(&mut self);

    /// Writes the trained model into `dir` as files starting with `stem`; returns the paths written.
    /// Methods without parameters write nothing.
    fn save(&self, _dir: &Path, _stem: &str) -> Result<Vec<PathBuf>> {
        Ok(Vec::new())
    }

    /// A copy of the corrector in its present state (the live loop corrects frames between samples on a
    /// copy, leaving the stream's state as it was).
    fn clone_box(&self) -> Box<dyn Corrector>;
}

/// A correction method: trains a [`Corrector`] on a training series.
pub trait Method: Sync {
    /// The name in reports and on the command line.
    fn name(&self) -> MethodName;

    /// The fewest training rows the method can work with.
    fn min_training_rows(&self) -> usize;

    /// Trains on `training` (oldest first), reporting progress on long work.
    fn train(&self, training: &[Sample], progress: &dyn Progress) -> Result<Box<dyn Corrector>>;

    /// Whether training gains from more threads in the current rayon pool (its results do not depend on
    /// their number). Callers give such a method a pool of several threads ([`crate::eval::kernel_pool`]);
    /// the others train on one.
    fn parallel_kernels(&self) -> bool {
        false
    }
}

/// The uncorrected camera pose: the paper's "LM" rows.
#[derive(Clone, Copy, Debug, Default)]
pub struct LmOnly;

impl Method for LmOnly {
    fn name(&self) -> MethodName {
        MethodName::Lm
    }

    fn min_training_rows(&self) -> usize {
        0
    }

    fn train(&self, _training: &[Sample], _progress: &dyn Progress) -> Result<Box<dyn Corrector>> {
        Ok(Box::new(LmOnly))
    }
}

impl Corrector for LmOnly {
    fn correct(&mut self, measurement: &Measurement) -> XyzRpy {
        measurement.camera_lm
    }

    fn reset(&mut self) {}

    fn clone_box(&self) -> Box<dyn Corrector> {
        Box::new(*self)
    }
}
