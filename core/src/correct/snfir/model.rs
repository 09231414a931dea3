//! A trained SNFIR model: sparse coefficients over the library, applied one sample at a time, and its
//! readable file (the paper's Tables 13-18 in TOML: one list of terms and coefficients per output).

use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::library::{Library, Term};
use crate::correct::Corrector;
use crate::correct::features::{
    INPUT_NAMES, INPUTS, OUTPUT_NAMES, OUTPUTS, paper_inputs, pose_from_paper_outputs,
};
use crate::pose::XyzRpy;
use crate::recording::Measurement;
use crate::{Error, Result};

/// The `format` field of model files this version reads and writes.
pub const MODEL_FORMAT: &str = "millpose-snfir/1";

/// One nonzero term of an output, with its factors resolved for evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
struct SparseTerm {
    /// Factor variable indices plus one (0: no factor), so `Constant = (0, 0)`, `Linear(i) = (0, i + 1)`.
    factors: (u16, u16),
    coefficient: f64,
}

/// A trained SNFIR model.
#[derive(Clone, Debug, PartialEq)]
pub struct SnfirModel {
    mode: String,
    library: Library,
    /// Inputs are used as `(x - offset) / scale` (identity in the paper's mode).
    input_offset: [f64; INPUTS],
    input_scale: [f64; INPUTS],
    /// Whether the library predicts the correction `truth - LM` (added to the LM pose) or the pose itself.
    residual: bool,
    outputs: Vec<Vec<(Term, SparseTerm)>>,
}

impl SnfirModel {
    /// A model from dense coefficients `[output][column]` over `library`'s terms (zeros are dropped).
    pub fn from_dense(
        mode: &str,
        library: Library,
        input_offset: [f64; INPUTS],
        input_scale: [f64; INPUTS],
        residual: bool,
        coefficients: &[Vec<f64>],
    ) -> Self {
        let terms = library.terms();
        let outputs = coefficients
            .iter()
            .map(|row| {
                terms
                    .iter()
                    .zip(row)
                    .filter(|(_, c)| **c != 0.0)
                    .map(|(&term, &coefficient)| (term, SparseTerm { factors: factors(term), coefficient }))
                    .collect()
            })
            .collect();
        Self { mode: mode.to_string(), library, input_offset, input_scale, residual, outputs }
    }

    /// The library the coefficients refer to.
    pub fn library(&self) -> &Library {
        &self.library
    }

    /// Nonzero coefficients per output.
    pub fn nonzeros(&self) -> Vec<usize> {
        self.outputs.iter().map(Vec::len).collect()
    }

    /// The scaled inputs of a measurement.
    pub fn scaled_inputs(&self, measurement: &Measurement) -> [f64; INPUTS] {
        let x = paper_inputs(measurement);
        std::array::from_fn(|i| (x[i] - self.input_offset[i]) / self.input_scale[i])
    }

    /// Evaluates the library part at lagged scaled inputs `z` (the regression output, before adding LM).
    pub fn evaluate(&self, z: &[f64]) -> [f64; OUTPUTS] {
        let value = |index: u16| if index == 0 { 1.0 } else { z[usize::from(index - 1)] };
        let mut y = [0.0; OUTPUTS];
        for (out, terms) in y.iter_mut().zip(&self.outputs) {
            *out = terms.iter().map(|(_, t)| t.coefficient * value(t.factors.0) * value(t.factors.1)).sum();
        }
        y
    }

    /// A corrector that applies this model to a stream.
    pub fn corrector(self) -> SnfirCorrector {
        SnfirCorrector {
            history: VecDeque::with_capacity(self.library.lags() + 1),
            z: Vec::new(),
            model: self,
        }
    }

    /// Writes the model file.
    pub fn save(&self, path: &Path) -> Result<()> {
        let file = ModelFile {
            format: MODEL_FORMAT.to_string(),
            mode: self.mode.clone(),
            inputs: INPUT_NAMES.iter().map(|s| s.to_string()).collect(),
            lags: self.library.lags(),
            residual: self.residual,
            input_offset: self.input_offset.to_vec(),
            input_scale: self.input_scale.to_vec(),
            outputs: self
                .outputs
                .iter()
                .zip(OUTPUT_NAMES)
                .map(|(terms, name)| OutputFile {
                    name: name.to_string(),
                    terms: terms.iter().map(|(term, _)| self.library.term_name(*term)).collect(),
                    coefficients: terms.iter().map(|(_, t)| t.coefficient).collect(),
                })
                .collect(),
        };
        let text = toml::to_string(&file)
            .map_err(|e| Error::BadModelFile { path: path.to_path_buf(), reason: e.to_string() })?;
        let header = "# millpose SNFIR model. Each output = sum of coefficient * term; inputs are used as\n\
                      # (x - input_offset) / input_scale in mm, deg and N m; with residual = true the sum is\n\
                      # added to the LM pose. Terms name the input and its lag, e.g. tau3(t-1).\n";
        std::fs::write(path, format!("{header}{text}")).map_err(|e| Error::io(path, e))
    }

    /// Reads a model file, checking it against this version's inputs and library.
    pub fn load(path: &Path) -> Result<Self> {
        let bad = |reason: String| Error::BadModelFile { path: path.to_path_buf(), reason };
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let file: ModelFile = toml::from_str(&text).map_err(|e| bad(format!("not an SNFIR model: {e}")))?;
        if file.format != MODEL_FORMAT {
            return Err(bad(format!("format `{}`, expected `{MODEL_FORMAT}`", file.format)));
        }
        if file.inputs != INPUT_NAMES {
            return Err(bad(format!("inputs {:?} differ from this version's {INPUT_NAMES:?}", file.inputs)));
        }
        if file.lags > super::library::MAX_LAGS {
            return Err(bad(format!(
                "{} lags, at most {} are supported",
                file.lags,
                super::library::MAX_LAGS
            )));
        }
        let vector = |name: &str, values: &[f64], positive: bool| -> Result<[f64; INPUTS]> {
            let array: [f64; INPUTS] = values
                .try_into()
                .map_err(|_| bad(format!("{name} has {} values, expected {INPUTS}", values.len())))?;
            if let Some(v) = array.iter().find(|v| !v.is_finite() || (positive && **v <= 0.0)) {
                return Err(bad(format!("{name} holds {v}")));
            }
            Ok(array)
        };
        let input_offset = vector("input_offset", &file.input_offset, false)?;
        let input_scale = vector("input_scale", &file.input_scale, true)?;
        if file.outputs.len() != OUTPUTS {
            return Err(bad(format!("{} outputs, expected {OUTPUTS}", file.outputs.len())));
        }
        let library = Library::new(INPUTS, file.lags);
        let by_name: HashMap<String, Term> =
            library.terms().into_iter().map(|t| (library.term_name(t), t)).collect();
        let mut outputs = Vec::with_capacity(OUTPUTS);
        for (output, expected) in file.outputs.iter().zip(OUTPUT_NAMES) {
            if output.name != expected {
                return Err(bad(format!("output `{}` where `{expected}` was expected", output.name)));
            }
            if output.terms.len() != output.coefficients.len() {
                return Err(bad(format!(
                    "output {}: {} terms but {} coefficients",
                    output.name,
                    output.terms.len(),
                    output.coefficients.len()
                )));
            }
            let mut terms = Vec::with_capacity(output.terms.len());
            for (name, &coefficient) in output.terms.iter().zip(&output.coefficients) {
                let term = *by_name.get(name).ok_or_else(|| {
                    bad(format!(
                        "output {}: unknown term `{name}` for a library with {} lags",
                        output.name, file.lags
                    ))
                })?;
                if !coefficient.is_finite() {
                    return Err(bad(format!(
                        "output {}: coefficient of {name} is {coefficient}",
                        output.name
                    )));
                }
                terms.push((term, SparseTerm { factors: factors(term), coefficient }));
            }
            outputs.push(terms);
        }
        Ok(Self { mode: file.mode, library, input_offset, input_scale, residual: file.residual, outputs })
    }
}

fn factors(term: Term) -> (u16, u16) {
    match term {
        Term::Constant => (0, 0),
        Term::Linear(i) => (0, i + 1),
        Term::Quadratic(i, j) => (i + 1, j + 1),
    }
}

/// An [`SnfirModel`] applied to a stream: keeps the last `lags` inputs.
#[derive(Clone, Debug)]
pub struct SnfirCorrector {
    model: SnfirModel,
    /// Scaled inputs, newest first.
    history: VecDeque<[f64; INPUTS]>,
    z: Vec<f64>,
}

impl SnfirCorrector {
    /// The model.
    pub fn model(&self) -> &SnfirModel {
        &self.model
    }
}

impl Corrector for SnfirCorrector {
    /// Before `lags` samples have been seen, the missing past inputs are taken equal to the oldest one seen.
    fn correct(&mut self, measurement: &Measurement) -> XyzRpy {
        let lags = self.model.library.lags();
        let u = self.model.scaled_inputs(measurement);
        self.history.push_front(u);
        self.history.truncate(lags + 1);
        self.z.clear();
        for lag in 0..=lags {
            let past = self.history.get(lag).or(self.history.back()).unwrap_or(&u);
            self.z.extend_from_slice(past);
        }
        let mut y = self.model.evaluate(&self.z);
        if self.model.residual {
            let lm = measurement.camera_lm.to_dataset_row();
            for (out, base) in y.iter_mut().zip(lm) {
                *out += base;
            }
        }
        pose_from_paper_outputs(&y)
    }

    fn reset(&mut self) {
        self.history.clear();
    }

    fn save(&self, dir: &Path, stem: &str) -> Result<Vec<PathBuf>> {
        let path = dir.join(format!("{stem}.snfir.toml"));
        self.model.save(&path)?;
        Ok(vec![path])
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    format: String,
    mode: String,
    inputs: Vec<String>,
    lags: usize,
    residual: bool,
    input_offset: Vec<f64>,
    input_scale: Vec<f64>,
    outputs: Vec<OutputFile>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct OutputFile {
    name: String,
    terms: Vec<String>,
    coefficients: Vec<f64>,
}
