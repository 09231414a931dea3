//! LSTM correction: a small recurrent network maps the LM pose, the joint torques and the LM step to the
//! correction `truth - LM` (the paper's Section 2.5, with a recipe of our own).
//!
//! The recipe, fixed once for every process (no per-process tuning), prototyped in PyTorch and ported:
//! - inputs `x_t = [LM pose (mm, deg), torques (N m), LM_t - LM_{t-1}]` (18; the step is zero at the first
//!   sample of a stream), standardised with the training rows' mean and standard deviation
//!   ([`features`]); target the correction `truth - LM` in the same units (angles wrapped), standardised
//!   the same way; the corrected pose is `LM + correction`;
//! - model: one LSTM layer of [`LstmConfig::hidden`] units (PyTorch's gate order i, f, g, o) and the output
//!   `W_o h_t + b_o + W_s x_t`, a linear head plus a bias-free linear skip from the inputs, so that the
//!   network starts from (and can fall back on) a linear correction;
//! - training ([`train`]): windows of [`LstmConfig::window`] consecutive training rows at uniformly random
//!   starts (windows crossing a ground-truth jump above [`LstmConfig::jump_threshold_mm`] are left out),
//!   zero initial state, batches of [`LstmConfig::batch`], Adam (0.9, 0.999, 1e-8) with the learning rate
//!   decaying from [`LstmConfig::learning_rate`] to 0 on a cosine over [`LstmConfig::steps`], global
//!   gradient-norm clipping at [`LstmConfig::clip`], the paper's loss (Eq. 20: mean Euclidean norm of the
//!   6-d standardised error) and Gaussian noise of [`LstmConfig::input_noise`] standard deviations on the
//!   standardised inputs except the LM angles and their steps;
//! - correction ([`model::LstmCorrector`]): a plain f64 step (no candle), state carried from the first
//!   sample of the stream on, never reset by itself: a window of 32 rows is enough to learn the dynamics,
//!   and the state it learns to use does not need the stream to restart.
//!
//! Training runs on candle (f32, CPU); the model is saved as safetensors plus a small TOML description
//! ([`model`]).

pub mod features;
pub mod model;
pub mod net;
pub mod train;

use crate::correct::{Corrector, Method, MethodName};
use crate::progress::Progress;
use crate::recording::Sample;
use crate::{Error, Result};
pub use model::{LstmCorrector, LstmModel};

/// The longest training window [`LstmConfig::validate`] accepts.
pub const MAX_WINDOW: usize = 256;

/// Settings of LSTM training.
#[derive(Clone, Debug, PartialEq)]
pub struct LstmConfig {
    /// Hidden units of the LSTM layer.
    pub hidden: usize,
    /// Rows per training window (the length the network is unrolled over).
    pub window: usize,
    /// Windows per batch.
    pub batch: usize,
    /// Optimiser steps (one batch each).
    pub steps: usize,
    /// Initial learning rate of Adam (cosine decay to 0 over the steps).
    pub learning_rate: f64,
    /// Largest global gradient norm (larger gradients are scaled down to it); infinity turns it off.
    pub clip: f64,
    /// Standard deviation of the Gaussian noise added to the standardised inputs (0: none).
    pub input_noise: f64,
    /// A ground-truth position step above this (mm) between consecutive rows marks a jump; training
    /// windows do not cross jumps.
    pub jump_threshold_mm: f64,
    /// Seed of the initialisation, the window draws and the noise.
    pub seed: u64,
}

impl Default for LstmConfig {
    /// The recipe: 16 hidden units, windows of 32, batches of 128, 1000 steps at 1e-2, clip 1, noise 0.3,
    /// jumps above 20 mm, seed 0. 1000 steps is the smallest count tried that beats the paper's LSTM on E_T
    /// and E_R on all four public processes with a margin (the steps against accuracy are in
    /// `docs/correction.md`).
    fn default() -> Self {
        Self {
            hidden: 16,
            window: 32,
            batch: 128,
            steps: 1000,
            learning_rate: 1e-2,
            clip: 1.0,
            input_noise: 0.3,
            jump_threshold_mm: 20.0,
            seed: 0,
        }
    }
}

impl LstmConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<()> {
        let positive = |field: &str, value: usize| {
            if value == 0 {
                Err(Error::config(format!("LSTM {field}"), "must be at least 1"))
            } else {
                Ok(())
            }
        };
        positive("hidden", self.hidden)?;
        if self.hidden > model::MAX_HIDDEN {
            return Err(Error::config("LSTM hidden", format!("at most {} units", model::MAX_HIDDEN)));
        }
        positive("window", self.window)?;
        if self.window > MAX_WINDOW {
            // The backward pass walks the unrolled graph recursively: very long windows exhaust the stack.
            return Err(Error::config("LSTM window", format!("at most {MAX_WINDOW} rows")));
        }
        positive("batch", self.batch)?;
        positive("steps", self.steps)?;
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(Error::config(
                "LSTM learning rate",
                format!("{} is not finite and positive", self.learning_rate),
            ));
        }
        if self.clip.is_nan() || self.clip <= 0.0 {
            return Err(Error::config("LSTM clip", format!("{} is not positive", self.clip)));
        }
        if !(self.input_noise.is_finite() && self.input_noise >= 0.0) {
            return Err(Error::config(
                "LSTM input noise",
                format!("{} is not finite and non-negative", self.input_noise),
            ));
        }
        if self.jump_threshold_mm.is_nan() || self.jump_threshold_mm <= 0.0 {
            return Err(Error::config(
                "LSTM jump threshold",
                format!("{} mm is not positive", self.jump_threshold_mm),
            ));
        }
        Ok(())
    }
}

/// The LSTM method with its settings.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Lstm {
    /// Settings.
    pub config: LstmConfig,
}

impl Lstm {
    /// The LSTM with `config`.
    pub fn new(config: LstmConfig) -> Self {
        Self { config }
    }

    /// Trains a model on `training` (oldest first), reporting one progress step per optimiser step.
    pub fn train_model(&self, training: &[Sample], progress: &dyn Progress) -> Result<LstmModel> {
        self.config.validate()?;
        let required = self.min_training_rows();
        if training.len() < required {
            return Err(Error::TooFewRows {
                what: format!("LSTM training with windows of {} rows", self.config.window),
                required,
                actual: training.len(),
            });
        }
        train::train(&self.config, training, progress)
    }
}

impl Method for Lstm {
    fn name(&self) -> MethodName {
        MethodName::Lstm
    }

    /// Two windows' worth of rows (and at least 16): fewer leave too few distinct windows to learn from
    /// and too few rows for the standardisation statistics.
    fn min_training_rows(&self) -> usize {
        self.config.window.saturating_mul(2).max(16)
    }

    fn train(&self, training: &[Sample], progress: &dyn Progress) -> Result<Box<dyn Corrector>> {
        Ok(Box::new(self.train_model(training, progress)?.corrector()))
    }
}
