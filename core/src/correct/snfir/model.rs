//! A trained SNFIR model: coefficients over the library, applied one sample at a time, and its readable
//! file (the paper's Tables 13-18 in TOML: the variables, then one list of terms and coefficients per
//! output; zero coefficients are left out).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::history::{InputHistory, InputScaling};
use super::library::{Library, MAX_LAGS, Term, Variable, VariableKind, max_lag, term_name};
use crate::correct::Corrector;
use crate::correct::features::{
    INPUT_NAMES, INPUTS, OUTPUT_NAMES, OUTPUTS, paper_inputs, pose_from_paper_outputs,
};
use crate::limits::{shown, shown_names};
use crate::pose::XyzRpy;
use crate::recording::Measurement;
use crate::{Error, Result};

/// The `format` field of model files this version reads and writes.
pub const MODEL_FORMAT: &str = "millpose-snfir/1";

/// A trained SNFIR model.
#[derive(Clone, Debug, PartialEq)]
pub struct SnfirModel {
    mode: String,
    /// The variables (with their statistics); the terms of the outputs refer to them.
    variables: Vec<Variable>,
    scaling: InputScaling,
    jump_threshold_mm: f64,
    /// Whether the sum is the correction `truth - LM` (added to the LM pose) or the pose itself.
    residual: bool,
    /// The terms some output uses, in library order, with each output's coefficient (0 where unused).
    terms: Vec<Term>,
    /// `terms[k].factors()`, kept for evaluation.
    factors: Vec<(u16, u16)>,
    weights: Vec<[f64; OUTPUTS]>,
}

impl SnfirModel {
    /// A model from dense coefficients `[output][column]` over `library`'s terms (zeros are dropped).
    pub fn from_dense(
        mode: &str,
        library: Library,
        scaling: InputScaling,
        jump_threshold_mm: f64,
        residual: bool,
        coefficients: &[Vec<f64>],
    ) -> Self {
        let mut model = Self {
            mode: mode.to_string(),
            variables: library.variables,
            scaling,
            jump_threshold_mm,
            residual,
            terms: Vec::new(),
            factors: Vec::new(),
            weights: Vec::new(),
        };
        for (column, &term) in library.terms.iter().enumerate() {
            let weights: [f64; OUTPUTS] =
                std::array::from_fn(|o| coefficients.get(o).map_or(0.0, |c| c[column]));
            if weights.iter().any(|w| *w != 0.0) {
                model.push_term(term, weights);
            }
        }
        model
    }

    fn push_term(&mut self, term: Term, weights: [f64; OUTPUTS]) {
        self.terms.push(term);
        self.factors.push(term.factors());
        self.weights.push(weights);
    }

    /// The variables the terms refer to.
    pub fn variables(&self) -> &[Variable] {
        &self.variables
    }

    /// Nonzero coefficients per output.
    pub fn nonzeros(&self) -> Vec<usize> {
        (0..OUTPUTS).map(|o| self.weights.iter().filter(|w| w[o] != 0.0).count()).collect()
    }

    /// Evaluates the outputs' sums at variable values `v` (before adding the LM pose): each used term is
    /// computed once and shared by the outputs.
    pub fn evaluate(&self, v: &[f64]) -> [f64; OUTPUTS] {
        let value = |index: u16| if index == 0 { 1.0 } else { v[usize::from(index - 1)] };
        let mut y = [0.0; OUTPUTS];
        for (&(a, b), weights) in self.factors.iter().zip(&self.weights) {
            let term = value(a) * value(b);
            for (out, w) in y.iter_mut().zip(weights) {
                *out += w * term;
            }
        }
        y
    }

    /// A corrector that applies this model to a stream.
    pub fn corrector(self) -> SnfirCorrector {
        let history = InputHistory::new(self.scaling, self.jump_threshold_mm, max_lag(&self.variables));
        SnfirCorrector { values: vec![0.0; self.variables.len()], history, model: std::sync::Arc::new(self) }
    }

    /// Writes the model file.
    pub fn save(&self, path: &Path) -> Result<()> {
        let file = ModelFile {
            format: MODEL_FORMAT.to_string(),
            mode: self.mode.clone(),
            inputs: INPUT_NAMES.iter().map(|s| s.to_string()).collect(),
            residual: self.residual,
            jump_threshold_mm: self.jump_threshold_mm,
            input_offset: self.scaling.offset.to_vec(),
            input_scale: self.scaling.scale.to_vec(),
            variables: self.variables.iter().map(VariableFile::from).collect(),
            outputs: OUTPUT_NAMES
                .iter()
                .enumerate()
                .map(|(o, name)| {
                    let used = || self.terms.iter().zip(&self.weights).filter(move |(_, w)| w[o] != 0.0);
                    OutputFile {
                        name: name.to_string(),
                        terms: used().map(|(t, _)| term_name(&self.variables, *t)).collect(),
                        coefficients: used().map(|(_, w)| w[o]).collect(),
                    }
                })
                .collect(),
        };
        let text = toml::to_string(&file)
            .map_err(|e| Error::BadModelFile { path: path.to_path_buf(), reason: e.to_string() })?;
        let header = "# millpose SNFIR model. Each output is the sum of coefficient * term. Inputs (mm, deg, N m)\n\
                      # are scaled as (x - input_offset) / input_scale; the variables are those scaled inputs\n\
                      # at a lag, or clipped ([..]) and scaled differences ([d..]); with residual = true the\n\
                      # sum is added to the LM pose. A jump of the LM position above jump_threshold_mm starts\n\
                      # a new segment: lags do not reach back across it.\n";
        std::fs::write(path, format!("{header}{text}")).map_err(|e| Error::io(path, e))
    }

    /// Reads a model file, checking every field.
    pub fn load(path: &Path) -> Result<Self> {
        let bad = |reason: String| Error::BadModelFile { path: path.to_path_buf(), reason };
        let text = crate::limits::read_text_capped(path, crate::limits::MAX_TEXT_FILE_BYTES)?;
        let file: ModelFile = toml::from_str(&text)
            .map_err(|e| bad(format!("not an SNFIR model: {}", crate::limits::toml_error(&e, &text))))?;
        if file.format != MODEL_FORMAT {
            return Err(bad(format!("format {}, expected `{MODEL_FORMAT}`", shown(&file.format))));
        }
        if file.inputs != INPUT_NAMES {
            return Err(bad(format!(
                "inputs differ from this version's: {}",
                shown_names(&file.inputs, &INPUT_NAMES)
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
        let scaling = InputScaling {
            offset: vector("input_offset", &file.input_offset, false)?,
            scale: vector("input_scale", &file.input_scale, true)?,
        };
        if file.jump_threshold_mm.is_nan() || file.jump_threshold_mm <= 0.0 {
            return Err(bad(format!("jump_threshold_mm is {}", file.jump_threshold_mm)));
        }
        let variables = file
            .variables
            .iter()
            .map(|v| v.to_variable().map_err(&bad))
            .collect::<Result<Vec<Variable>>>()?;
        if variables.len() >= usize::from(u16::MAX) {
            return Err(bad(format!("{} variables", variables.len())));
        }
        let by_name: HashMap<String, u16> =
            variables.iter().enumerate().map(|(i, v)| (v.name(), i as u16)).collect();
        if by_name.len() != variables.len() {
            return Err(bad("two variables have the same name".to_string()));
        }
        if file.outputs.len() != OUTPUTS {
            return Err(bad(format!("{} outputs, expected {OUTPUTS}", file.outputs.len())));
        }
        let mut model = Self {
            mode: file.mode.clone(),
            variables,
            scaling,
            jump_threshold_mm: file.jump_threshold_mm,
            residual: file.residual,
            terms: Vec::new(),
            factors: Vec::new(),
            weights: Vec::new(),
        };
        let mut index_of: HashMap<Term, usize> = HashMap::new();
        for (o, (output, expected)) in file.outputs.iter().zip(OUTPUT_NAMES).enumerate() {
            if output.name != expected {
                return Err(bad(format!("output {} where `{expected}` was expected", shown(&output.name))));
            }
            if output.terms.len() != output.coefficients.len() {
                return Err(bad(format!(
                    "output {}: {} terms but {} coefficients",
                    output.name,
                    output.terms.len(),
                    output.coefficients.len()
                )));
            }
            for (name, &coefficient) in output.terms.iter().zip(&output.coefficients) {
                let term = parse_term(name, &by_name)
                    .ok_or_else(|| bad(format!("output {}: unknown term {}", output.name, shown(name))))?;
                if !coefficient.is_finite() {
                    return Err(bad(format!(
                        "output {}: coefficient of {name} is {coefficient}",
                        output.name
                    )));
                }
                let k = *index_of.entry(term).or_insert_with(|| {
                    model.push_term(term, [0.0; OUTPUTS]);
                    model.terms.len() - 1
                });
                if model.weights[k][o] != 0.0 {
                    return Err(bad(format!("output {}: term {} appears twice", output.name, shown(name))));
                }
                model.weights[k][o] = coefficient;
            }
        }
        // The library order, as training writes it, so that a loaded model sums in the same order.
        let mut order: Vec<usize> = (0..model.terms.len()).collect();
        order.sort_by_key(|&k| term_order(model.terms[k]));
        let (terms, weights) = (model.terms.clone(), model.weights.clone());
        model.terms = order.iter().map(|&k| terms[k]).collect();
        model.factors = model.terms.iter().map(|t| t.factors()).collect();
        model.weights = order.iter().map(|&k| weights[k]).collect();
        Ok(model)
    }
}

/// The position of a term in library order: constant, single variables, then products by first factor.
fn term_order(term: Term) -> (u8, u16, u16) {
    match term {
        Term::Constant => (0, 0, 0),
        Term::Linear(v) => (1, v, 0),
        Term::Quadratic(v, w) => (2, v, w),
    }
}

/// `1`, a variable's name, or two names joined by `*`.
fn parse_term(name: &str, variables: &HashMap<String, u16>) -> Option<Term> {
    if name == "1" {
        return Some(Term::Constant);
    }
    match name.split_once('*') {
        None => variables.get(name).map(|&v| Term::Linear(v)),
        Some((a, b)) => {
            let (a, b) = (*variables.get(a)?, *variables.get(b)?);
            Some(Term::Quadratic(a.min(b), a.max(b)))
        }
    }
}

/// An [`SnfirModel`] applied to a stream.
#[derive(Clone, Debug)]
pub struct SnfirCorrector {
    /// Shared: a copy of the corrector (the live loop's between-step frames) copies only the lags.
    model: std::sync::Arc<SnfirModel>,
    history: InputHistory,
    /// Variable values of the current sample.
    values: Vec<f64>,
}

impl SnfirCorrector {
    /// The model.
    pub fn model(&self) -> &SnfirModel {
        &self.model
    }
}

impl Corrector for SnfirCorrector {
    /// Before a segment has `lag` samples, lagged inputs are taken equal to its first sample.
    fn correct(&mut self, measurement: &Measurement) -> XyzRpy {
        let x = paper_inputs(measurement);
        self.history.push(&x);
        self.history.variables(&self.model.variables, &mut self.values);
        let mut y = self.model.evaluate(&self.values);
        if self.model.residual {
            for (out, lm) in y.iter_mut().zip(&x[..OUTPUTS]) {
                *out += lm;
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

    fn clone_box(&self) -> Box<dyn Corrector> {
        Box::new(self.clone())
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    format: String,
    mode: String,
    inputs: Vec<String>,
    residual: bool,
    jump_threshold_mm: f64,
    input_offset: Vec<f64>,
    input_scale: Vec<f64>,
    variables: Vec<VariableFile>,
    outputs: Vec<OutputFile>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct VariableFile {
    name: String,
    kind: String,
    input: String,
    lag: usize,
    scale: f64,
    min: f64,
    max: f64,
}

impl From<&Variable> for VariableFile {
    fn from(v: &Variable) -> Self {
        let (kind, input, lag) = match v.kind {
            VariableKind::Lagged { input, lag } => ("lagged", input, lag),
            VariableKind::Clipped { input } => ("clipped", input, 0),
            VariableKind::Difference { input } => ("difference", input, 1),
        };
        Self {
            name: v.name(),
            kind: kind.to_string(),
            input: INPUT_NAMES[usize::from(input) % INPUTS].to_string(),
            lag: usize::from(lag),
            scale: v.scale,
            min: v.min,
            max: v.max,
        }
    }
}

impl VariableFile {
    fn to_variable(&self) -> std::result::Result<Variable, String> {
        let input =
            INPUT_NAMES.iter().position(|n| *n == self.input).ok_or_else(|| {
                format!("variable {}: unknown input {}", shown(&self.name), shown(&self.input))
            })? as u8;
        if self.lag > MAX_LAGS {
            return Err(format!("variable {}: lag {} exceeds {MAX_LAGS}", self.name, self.lag));
        }
        let kind = match self.kind.as_str() {
            "lagged" => VariableKind::Lagged { input, lag: self.lag as u8 },
            "clipped" => VariableKind::Clipped { input },
            "difference" => VariableKind::Difference { input },
            other => return Err(format!("variable {}: unknown kind {}", shown(&self.name), shown(other))),
        };
        if !(self.scale.is_finite() && self.scale > 0.0)
            || self.min.is_nan()
            || self.max.is_nan()
            || self.min > self.max
        {
            return Err(format!(
                "variable {}: scale {} and range [{}, {}]",
                self.name, self.scale, self.min, self.max
            ));
        }
        let variable = Variable { kind, scale: self.scale, min: self.min, max: self.max };
        if variable.name() != self.name {
            return Err(format!("variable {} is described as `{}`", shown(&self.name), variable.name()));
        }
        Ok(variable)
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct OutputFile {
    name: String,
    terms: Vec<String>,
    coefficients: Vec<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> SnfirModel {
        let mut library = Library::improved(2, 1);
        library.variables[30].scale = 0.5;
        library.variables[30].min = -3.0;
        library.variables[30].max = 2.5;
        let coefficients: Vec<Vec<f64>> = (0..OUTPUTS)
            .map(|o| (0..library.columns()).map(|c| ((c * 7 + o) % 5) as f64 * 0.1 - 0.2).collect())
            .collect();
        SnfirModel::from_dense("snfir", library, InputScaling::identity(), 42.0, true, &coefficients)
    }

    #[test]
    fn save_and_load_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.snfir.toml");
        let original = model();
        original.save(&path).unwrap();
        let loaded = SnfirModel::load(&path).unwrap();
        assert_eq!(loaded, original);
        assert_eq!(loaded.variables, original.variables);
        assert_eq!(loaded.scaling, original.scaling);
    }

    #[test]
    fn damaged_files_are_refused_with_a_reason() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.snfir.toml");
        model().save(&path).unwrap();
        let good = std::fs::read_to_string(&path).unwrap();
        for (from, to, expect) in [
            ("format = \"millpose-snfir/1\"", "format = \"other/9\"", "format"),
            ("\"tau6\"]", "\"tau7\"]", "inputs"),
            ("kind = \"clipped\"", "kind = \"cubic\"", "unknown kind"),
            ("name = \"Tx\"", "name = \"X\"", "output"),
            ("jump_threshold_mm = 42.0", "jump_threshold_mm = -1.0", "jump_threshold_mm"),
        ] {
            assert!(good.contains(from), "{from}");
            std::fs::write(&path, good.replacen(from, to, 1)).unwrap();
            let err = SnfirModel::load(&path).unwrap_err().to_string();
            assert!(err.contains(expect), "{from}: {err}");
        }
        std::fs::write(&path, "not toml [").unwrap();
        assert!(SnfirModel::load(&path).unwrap_err().to_string().contains("not an SNFIR model"));
    }
}
