//! A trained LSTM: its weights and standardisation, the streaming step (plain f64, no candle), the
//! corrector, and the model files.
//!
//! Files, written by [`LstmModel::save`] into a directory for a stem:
//! - `<stem>.safetensors`: every tensor in f64 (the weights as trained in f32 convert exactly):
//!   `lstm.input_weights (4H, 18)`, `lstm.recurrent_weights (4H, H)`, `lstm.gate_bias (4H)` (gate blocks in
//!   the order i, f, g, o, as PyTorch's `weight_ih_l0`, `weight_hh_l0` and `bias_ih_l0 + bias_hh_l0`),
//!   `head.weights (6, H)`, `head.bias (6)`, `skip.weights (6, 18)`, `inputs.mean (18)`,
//!   `inputs.scale (18)`, `targets.mean (6)`, `targets.scale (6)`.
//! - `<stem>.lstm.toml`: the format tag, the weights' file name, the hidden size, the gate order, the
//!   names of the inputs and outputs (checked on loading), and what the model was trained with (for the
//!   record).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::LstmConfig;
use super::features::{FEATURE_NAMES, FEATURES, FeatureStream, Standardiser};
use crate::correct::Corrector;
use crate::correct::features::{OUTPUT_NAMES, OUTPUTS};
use crate::pose::XyzRpy;
use crate::recording::Measurement;
use crate::{Error, Result};

mod file;
mod weights;

pub use weights::{LstmState, LstmWeights};

/// The `format` field of the model files this version reads and writes.
pub const MODEL_FORMAT: &str = "millpose-lstm/1";

/// The gate order of the weight blocks, as the model file states it.
pub const GATE_ORDER: &str = "i f g o";

/// The largest hidden size a model file may declare (a sanity bound against damaged files).
pub const MAX_HIDDEN: usize = 4096;

/// What a model was trained with, kept in its file for the record.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingRecord {
    /// The settings.
    pub config: LstmConfig,
    /// Training rows.
    pub rows: usize,
    /// Windows the batches were drawn from (those not crossing a ground-truth jump).
    pub windows: usize,
    /// Mean loss of the last 5 % of the steps (standardised units).
    pub final_loss: f64,
}

/// A trained LSTM correction model.
#[derive(Clone, Debug, PartialEq)]
pub struct LstmModel {
    weights: LstmWeights,
    inputs: Standardiser<FEATURES>,
    targets: Standardiser<OUTPUTS>,
    training: Option<TrainingRecord>,
}

impl LstmModel {
    /// A model from its parts, checked (sizes, finite values, positive scales).
    pub fn new(
        weights: LstmWeights,
        inputs: Standardiser<FEATURES>,
        targets: Standardiser<OUTPUTS>,
        training: Option<TrainingRecord>,
    ) -> Result<Self> {
        let invalid = |reason: String| Error::config("LSTM model", reason);
        if weights.features != FEATURES {
            return Err(invalid(format!("{} inputs, expected {FEATURES}", weights.features)));
        }
        weights.check().map_err(invalid)?;
        let bad_mean = |m: &[f64]| m.iter().any(|v| !v.is_finite());
        let bad_scale = |s: &[f64]| s.iter().any(|v| !(v.is_finite() && *v > 0.0));
        if bad_mean(&inputs.mean) || bad_mean(&targets.mean) {
            return Err(invalid("a standardisation mean is not finite".to_string()));
        }
        if bad_scale(&inputs.scale) || bad_scale(&targets.scale) {
            return Err(invalid("a standardisation scale is not finite and positive".to_string()));
        }
        Ok(Self { weights, inputs, targets, training })
    }

    /// The weights.
    pub fn weights(&self) -> &LstmWeights {
        &self.weights
    }

    /// Hidden units.
    pub fn hidden(&self) -> usize {
        self.weights.hidden
    }

    /// The standardisation of the inputs (training statistics).
    pub fn input_scaling(&self) -> &Standardiser<FEATURES> {
        &self.inputs
    }

    /// The standardisation of the targets `truth - LM` (training statistics).
    pub fn target_scaling(&self) -> &Standardiser<OUTPUTS> {
        &self.targets
    }

    /// What the model was trained with (`None` for a model built from parts).
    pub fn training(&self) -> Option<&TrainingRecord> {
        self.training.as_ref()
    }

    /// The standardised inputs of a stream of measurements, from its start.
    pub fn standardised_inputs(&self, measurements: &[Measurement]) -> Vec<[f64; FEATURES]> {
        let mut stream = FeatureStream::new();
        measurements.iter().map(|m| self.inputs.standardise(&stream.push(m))).collect()
    }

    /// The corrected pose for a measurement whose LM pose row is `lm` and standardised output `z`.
    pub fn pose(&self, lm: &[f64; OUTPUTS], z: &[f64; OUTPUTS]) -> XyzRpy {
        let correction = self.targets.restore(z);
        XyzRpy::from_dataset_row(&std::array::from_fn(|k| lm[k] + correction[k]))
    }

    /// A corrector that applies this model to a stream, from a zero state.
    pub fn corrector(self) -> LstmCorrector {
        LstmCorrector {
            state: LstmState::zeros(self.hidden()),
            gates: vec![0.0; 4 * self.hidden()],
            stream: FeatureStream::new(),
            model: std::sync::Arc::new(self),
        }
    }
}

/// An [`LstmModel`] applied to a stream: the state runs on from the first sample, never reset by itself.
#[derive(Clone, Debug)]
pub struct LstmCorrector {
    /// Shared: a copy of the corrector (the live loop's between-step frames) copies only the state.
    model: std::sync::Arc<LstmModel>,
    stream: FeatureStream,
    state: LstmState,
    gates: Vec<f64>,
}

impl LstmCorrector {
    /// The model.
    pub fn model(&self) -> &LstmModel {
        &self.model
    }

    /// The recurrent state now.
    pub fn state(&self) -> &LstmState {
        &self.state
    }
}

impl Corrector for LstmCorrector {
    /// A measurement with a non-finite value is returned as it came (its LM pose) and leaves the state
    /// and the previous LM pose untouched, so that one bad sample does not poison the rest of the stream.
    fn correct(&mut self, measurement: &Measurement) -> XyzRpy {
        let lm = &measurement.camera_lm;
        let finite = lm.position_m.iter().chain(lm.rpy_rad.iter()).chain(&measurement.torques_nm);
        if !finite.into_iter().all(|v| v.is_finite()) {
            return measurement.camera_lm;
        }
        let x = self.stream.push(measurement);
        let z = self.model.inputs.standardise(&x);
        let y = self.model.weights.step(&z, &mut self.state, &mut self.gates);
        let lm_row: [f64; OUTPUTS] = std::array::from_fn(|k| x[k]);
        self.model.pose(&lm_row, &y)
    }

    fn reset(&mut self) {
        self.stream.clear();
        self.state.clear();
    }

    fn save(&self, dir: &Path, stem: &str) -> Result<Vec<PathBuf>> {
        self.model.save(dir, stem)
    }

    fn clone_box(&self) -> Box<dyn Corrector> {
        Box::new(self.clone())
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    format: String,
    weights: String,
    hidden: usize,
    gate_order: String,
    inputs: Vec<String>,
    outputs: Vec<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    training: Option<TrainingFile>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct TrainingFile {
    rows: usize,
    windows: usize,
    final_loss: f64,
    window: usize,
    batch: usize,
    steps: usize,
    learning_rate: f64,
    clip: f64,
    input_noise: f64,
    jump_threshold_mm: f64,
    /// As a string: TOML integers are signed 64-bit.
    seed: String,
}

impl From<&TrainingRecord> for TrainingFile {
    fn from(r: &TrainingRecord) -> Self {
        let c = &r.config;
        Self {
            rows: r.rows,
            windows: r.windows,
            final_loss: r.final_loss,
            window: c.window,
            batch: c.batch,
            steps: c.steps,
            learning_rate: c.learning_rate,
            clip: c.clip,
            input_noise: c.input_noise,
            jump_threshold_mm: c.jump_threshold_mm,
            seed: c.seed.to_string(),
        }
    }
}

impl TrainingFile {
    fn to_record(&self, hidden: usize) -> std::result::Result<TrainingRecord, String> {
        let seed = self
            .seed
            .parse()
            .map_err(|e| format!("training seed {}: {e}", crate::limits::shown(&self.seed)))?;
        Ok(TrainingRecord {
            config: LstmConfig {
                hidden,
                window: self.window,
                batch: self.batch,
                steps: self.steps,
                learning_rate: self.learning_rate,
                clip: self.clip,
                input_noise: self.input_noise,
                jump_threshold_mm: self.jump_threshold_mm,
                seed,
            },
            rows: self.rows,
            windows: self.windows,
            final_loss: self.final_loss,
        })
    }
}
