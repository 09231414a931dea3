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

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use serde::{Deserialize, Serialize};

use super::LstmConfig;
use super::features::{FEATURE_NAMES, FEATURES, FeatureStream, Standardiser};
use crate::correct::Corrector;
use crate::correct::features::{OUTPUT_NAMES, OUTPUTS};
use crate::pose::XyzRpy;
use crate::random::SplitMix64;
use crate::recording::Measurement;
use crate::{Error, Result};

/// The `format` field of the model files this version reads and writes.
pub const MODEL_FORMAT: &str = "millpose-lstm/1";

/// The gate order of the weight blocks, as the model file states it.
pub const GATE_ORDER: &str = "i f g o";

/// The largest hidden size a model file may declare (a sanity bound against damaged files).
pub const MAX_HIDDEN: usize = 4096;

/// The parameters of one LSTM layer with its output head, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct LstmWeights {
    /// Hidden units H.
    pub hidden: usize,
    /// Inputs per time step F.
    pub features: usize,
    /// `(4H, F)`: gate blocks i, f, g, o.
    pub input_weights: Vec<f64>,
    /// `(4H, H)`.
    pub recurrent_weights: Vec<f64>,
    /// `(4H)`: the one bias of the gates.
    pub gate_bias: Vec<f64>,
    /// `(6, H)`: the head on the hidden state.
    pub head_weights: Vec<f64>,
    /// `(6)`.
    pub head_bias: Vec<f64>,
    /// `(6, F)`: the bias-free skip from the inputs.
    pub skip_weights: Vec<f64>,
}

/// The recurrent state (hidden and cell) of a stream.
#[derive(Clone, Debug, PartialEq)]
pub struct LstmState {
    /// Hidden state h (H).
    pub hidden: Vec<f64>,
    /// Cell state c (H).
    pub cell: Vec<f64>,
}

impl LstmState {
    /// The zero state of `hidden` units.
    pub fn zeros(hidden: usize) -> Self {
        Self { hidden: vec![0.0; hidden], cell: vec![0.0; hidden] }
    }

    /// Back to zero.
    pub fn clear(&mut self) {
        self.hidden.fill(0.0);
        self.cell.fill(0.0);
    }
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

impl LstmWeights {
    /// PyTorch's initialisation, drawn from `rng`: every LSTM weight uniform in +-1/sqrt(H) (the gate bias
    /// the sum of two such draws, as `b_ih + b_hh`), the head uniform in +-1/sqrt(H), the skip in
    /// +-1/sqrt(F).
    pub fn initial(hidden: usize, features: usize, rng: &mut SplitMix64) -> Self {
        let lstm_bound = 1.0 / (hidden.max(1) as f64).sqrt();
        let skip_bound = 1.0 / (features.max(1) as f64).sqrt();
        let mut draw = |n: usize, bound: f64| -> Vec<f64> { (0..n).map(|_| rng.symmetric(bound)).collect() };
        let input_weights = draw(4 * hidden * features, lstm_bound);
        let recurrent_weights = draw(4 * hidden * hidden, lstm_bound);
        let bias_ih = draw(4 * hidden, lstm_bound);
        let bias_hh = draw(4 * hidden, lstm_bound);
        let head_weights = draw(OUTPUTS * hidden, lstm_bound);
        let head_bias = draw(OUTPUTS, lstm_bound);
        let skip_weights = draw(OUTPUTS * features, skip_bound);
        Self {
            hidden,
            features,
            input_weights,
            recurrent_weights,
            gate_bias: bias_ih.iter().zip(&bias_hh).map(|(a, b)| a + b).collect(),
            head_weights,
            head_bias,
            skip_weights,
        }
    }

    /// The name, values and shape of every tensor, in file order.
    pub fn tensors(&self) -> [(&'static str, &[f64], Vec<usize>); 6] {
        let (h, f) = (self.hidden, self.features);
        [
            ("lstm.input_weights", self.input_weights.as_slice(), vec![4 * h, f]),
            ("lstm.recurrent_weights", self.recurrent_weights.as_slice(), vec![4 * h, h]),
            ("lstm.gate_bias", self.gate_bias.as_slice(), vec![4 * h]),
            ("head.weights", self.head_weights.as_slice(), vec![OUTPUTS, h]),
            ("head.bias", self.head_bias.as_slice(), vec![OUTPUTS]),
            ("skip.weights", self.skip_weights.as_slice(), vec![OUTPUTS, f]),
        ]
    }

    /// Checks that every tensor has its size and only finite values.
    pub fn check(&self) -> std::result::Result<(), String> {
        if self.hidden == 0 || self.features == 0 {
            return Err(format!("hidden {} and features {} must be positive", self.hidden, self.features));
        }
        for (name, values, shape) in self.tensors() {
            let expected: usize = shape.iter().product();
            if values.len() != expected {
                return Err(format!("{name} has {} values, expected {expected} ({shape:?})", values.len()));
            }
            if let Some(v) = values.iter().find(|v| !v.is_finite()) {
                return Err(format!("{name} holds {v}"));
            }
        }
        Ok(())
    }

    /// One time step on standardised inputs `x` (F): updates `state` and returns the standardised output.
    /// `gates` is scratch space of 4H values.
    pub fn step(&self, x: &[f64], state: &mut LstmState, gates: &mut [f64]) -> [f64; OUTPUTS] {
        let (h, f) = (self.hidden, self.features);
        for (r, gate) in gates.iter_mut().enumerate().take(4 * h) {
            let wi = &self.input_weights[r * f..(r + 1) * f];
            let wh = &self.recurrent_weights[r * h..(r + 1) * h];
            let input: f64 = wi.iter().zip(x).map(|(w, v)| w * v).sum();
            let recurrent: f64 = wh.iter().zip(&state.hidden).map(|(w, v)| w * v).sum();
            *gate = self.gate_bias[r] + input + recurrent;
        }
        for k in 0..h {
            let input_gate = sigmoid(gates[k]);
            let forget_gate = sigmoid(gates[h + k]);
            let candidate = gates[2 * h + k].tanh();
            let output_gate = sigmoid(gates[3 * h + k]);
            state.cell[k] = forget_gate * state.cell[k] + input_gate * candidate;
            state.hidden[k] = output_gate * state.cell[k].tanh();
        }
        std::array::from_fn(|o| {
            let head: f64 =
                self.head_weights[o * h..(o + 1) * h].iter().zip(&state.hidden).map(|(w, v)| w * v).sum();
            let skip: f64 = self.skip_weights[o * f..(o + 1) * f].iter().zip(x).map(|(w, v)| w * v).sum();
            self.head_bias[o] + head + skip
        })
    }
}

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
            model: self,
        }
    }

    /// Writes `<stem>.lstm.toml` and `<stem>.safetensors` into `dir`; returns both paths (the TOML file
    /// first, which [`LstmModel::load`] takes).
    pub fn save(&self, dir: &Path, stem: &str) -> Result<Vec<PathBuf>> {
        let toml_path = dir.join(format!("{stem}.lstm.toml"));
        let weights_name = format!("{stem}.safetensors");
        let weights_path = dir.join(&weights_name);
        let bad = |path: &Path, reason: String| Error::BadModelFile { path: path.to_path_buf(), reason };
        let mut tensors: HashMap<String, Tensor> = HashMap::new();
        let mut insert = |name: &str, values: &[f64], shape: Vec<usize>| -> Result<()> {
            let t = Tensor::from_slice(values, shape, &Device::Cpu)
                .map_err(|e| bad(&weights_path, format!("{name}: {e}")))?;
            tensors.insert(name.to_string(), t);
            Ok(())
        };
        for (name, values, shape) in self.weights.tensors() {
            insert(name, values, shape)?;
        }
        insert("inputs.mean", &self.inputs.mean, vec![FEATURES])?;
        insert("inputs.scale", &self.inputs.scale, vec![FEATURES])?;
        insert("targets.mean", &self.targets.mean, vec![OUTPUTS])?;
        insert("targets.scale", &self.targets.scale, vec![OUTPUTS])?;
        candle_core::safetensors::save(&tensors, &weights_path)
            .map_err(|e| bad(&weights_path, format!("cannot write: {e}")))?;

        let file = ModelFile {
            format: MODEL_FORMAT.to_string(),
            weights: weights_name,
            hidden: self.hidden(),
            gate_order: GATE_ORDER.to_string(),
            inputs: FEATURE_NAMES.iter().map(|s| s.to_string()).collect(),
            outputs: OUTPUT_NAMES.iter().map(|s| s.to_string()).collect(),
            training: self.training.as_ref().map(TrainingFile::from),
        };
        let text = toml::to_string(&file).map_err(|e| bad(&toml_path, e.to_string()))?;
        let header = "# millpose LSTM model (one layer, gates i f g o). Inputs: the LM pose (mm, deg), the torques\n\
                      # (N m) and the LM step since the previous sample, standardised with inputs.mean/scale;\n\
                      # the output, restored with targets.mean/scale, is the correction truth - LM. Tensors\n\
                      # are in the `weights` file (safetensors, f64).\n";
        std::fs::write(&toml_path, format!("{header}{text}")).map_err(|e| Error::io(&toml_path, e))?;
        Ok(vec![toml_path, weights_path])
    }

    /// Reads a model from its `<stem>.lstm.toml` (or, given the `.safetensors` file, the TOML file beside
    /// it), checking the description against the tensors.
    pub fn load(path: &Path) -> Result<Self> {
        let toml_path = match path.file_name().and_then(|n| n.to_str()) {
            Some(name) if name.ends_with(".safetensors") => {
                path.with_file_name(format!("{}.lstm.toml", name.trim_end_matches(".safetensors")))
            }
            _ => path.to_path_buf(),
        };
        let bad = |path: &Path, reason: String| Error::BadModelFile { path: path.to_path_buf(), reason };
        let text = std::fs::read_to_string(&toml_path).map_err(|e| Error::io(&toml_path, e))?;
        let file: ModelFile =
            toml::from_str(&text).map_err(|e| bad(&toml_path, format!("not an LSTM model: {e}")))?;
        if file.format != MODEL_FORMAT {
            return Err(bad(&toml_path, format!("format `{}`, expected `{MODEL_FORMAT}`", file.format)));
        }
        if file.gate_order != GATE_ORDER {
            return Err(bad(
                &toml_path,
                format!("gate order `{}`, expected `{GATE_ORDER}`", file.gate_order),
            ));
        }
        if file.inputs != FEATURE_NAMES {
            return Err(bad(
                &toml_path,
                format!("inputs {:?} differ from this version's {FEATURE_NAMES:?}", file.inputs),
            ));
        }
        if file.outputs != OUTPUT_NAMES {
            return Err(bad(
                &toml_path,
                format!("outputs {:?} differ from this version's {OUTPUT_NAMES:?}", file.outputs),
            ));
        }
        if file.hidden == 0 || file.hidden > MAX_HIDDEN {
            return Err(bad(&toml_path, format!("hidden = {} is outside 1..={MAX_HIDDEN}", file.hidden)));
        }
        if Path::new(&file.weights).file_name().and_then(|n| n.to_str()) != Some(file.weights.as_str()) {
            return Err(bad(&toml_path, format!("weights `{}` is not a file name", file.weights)));
        }
        let training = file
            .training
            .as_ref()
            .map(|t| t.to_record(file.hidden))
            .transpose()
            .map_err(|e| bad(&toml_path, e))?;

        let weights_path = toml_path.with_file_name(&file.weights);
        let bytes = std::fs::read(&weights_path).map_err(|e| Error::io(&weights_path, e))?;
        let mut tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)
            .map_err(|e| bad(&weights_path, format!("not a safetensors file: {e}")))?;
        let (h, f) = (file.hidden, FEATURES);
        let mut take = |name: &str, shape: &[usize]| -> Result<Vec<f64>> {
            let t = tensors.remove(name).ok_or_else(|| bad(&weights_path, format!("no tensor `{name}`")))?;
            if t.dims() != shape {
                return Err(bad(
                    &weights_path,
                    format!("`{name}` has shape {:?}, expected {shape:?} for hidden = {h}", t.dims()),
                ));
            }
            let values: Vec<f64> = t
                .flatten_all()
                .and_then(|t| t.to_dtype(DType::F64))
                .and_then(|t| t.to_vec1())
                .map_err(|e| bad(&weights_path, format!("`{name}`: {e}")))?;
            if let Some(v) = values.iter().find(|v| !v.is_finite()) {
                return Err(bad(&weights_path, format!("`{name}` holds {v}")));
            }
            Ok(values)
        };
        let weights = LstmWeights {
            hidden: h,
            features: f,
            input_weights: take("lstm.input_weights", &[4 * h, f])?,
            recurrent_weights: take("lstm.recurrent_weights", &[4 * h, h])?,
            gate_bias: take("lstm.gate_bias", &[4 * h])?,
            head_weights: take("head.weights", &[OUTPUTS, h])?,
            head_bias: take("head.bias", &[OUTPUTS])?,
            skip_weights: take("skip.weights", &[OUTPUTS, f])?,
        };
        let array = |v: Vec<f64>| -> [f64; FEATURES] { std::array::from_fn(|k| v[k]) };
        let short = |v: Vec<f64>| -> [f64; OUTPUTS] { std::array::from_fn(|k| v[k]) };
        let inputs = Standardiser {
            mean: array(take("inputs.mean", &[FEATURES])?),
            scale: array(take("inputs.scale", &[FEATURES])?),
        };
        let targets = Standardiser {
            mean: short(take("targets.mean", &[OUTPUTS])?),
            scale: short(take("targets.scale", &[OUTPUTS])?),
        };
        if let Some(extra) = tensors.keys().min() {
            return Err(bad(&weights_path, format!("unexpected tensor `{extra}`")));
        }
        Self::new(weights, inputs, targets, training).map_err(|e| bad(&weights_path, e.to_string()))
    }
}

/// An [`LstmModel`] applied to a stream: the state runs on from the first sample, never reset by itself.
#[derive(Clone, Debug)]
pub struct LstmCorrector {
    model: LstmModel,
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
        let seed = self.seed.parse().map_err(|e| format!("training seed `{}`: {e}", self.seed))?;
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
