//! The model files: `<stem>.lstm.toml` (format, names, sizes, training record) and `<stem>.safetensors`
//! (every tensor in f64).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};

use crate::limits::{shown, shown_names};

use super::*;

impl LstmModel {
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
        let text = crate::limits::read_text_capped(&toml_path, crate::limits::MAX_TEXT_FILE_BYTES)?;
        let file: ModelFile = toml::from_str(&text).map_err(|e| {
            bad(&toml_path, format!("not an LSTM model: {}", crate::limits::toml_error(&e, &text)))
        })?;
        if file.format != MODEL_FORMAT {
            return Err(bad(
                &toml_path,
                format!("format {}, expected `{MODEL_FORMAT}`", shown(&file.format)),
            ));
        }
        if file.gate_order != GATE_ORDER {
            return Err(bad(
                &toml_path,
                format!("gate order {}, expected `{GATE_ORDER}`", shown(&file.gate_order)),
            ));
        }
        if file.inputs != FEATURE_NAMES {
            return Err(bad(
                &toml_path,
                format!("inputs differ from this version's: {}", shown_names(&file.inputs, &FEATURE_NAMES)),
            ));
        }
        if file.outputs != OUTPUT_NAMES {
            return Err(bad(
                &toml_path,
                format!("outputs differ from this version's: {}", shown_names(&file.outputs, &OUTPUT_NAMES)),
            ));
        }
        if file.hidden == 0 || file.hidden > MAX_HIDDEN {
            return Err(bad(&toml_path, format!("hidden = {} is outside 1..={MAX_HIDDEN}", file.hidden)));
        }
        if file.weights.len() > 255
            || Path::new(&file.weights).file_name().and_then(|n| n.to_str()) != Some(file.weights.as_str())
        {
            return Err(bad(&toml_path, format!("weights {} is not a file name", shown(&file.weights))));
        }
        let training = file
            .training
            .as_ref()
            .map(|t| t.to_record(file.hidden))
            .transpose()
            .map_err(|e| bad(&toml_path, e))?;

        let weights_path = toml_path.with_file_name(&file.weights);
        let bytes = crate::limits::read_capped(&weights_path, crate::limits::MAX_WEIGHTS_FILE_BYTES)?;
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
            return Err(bad(&weights_path, format!("unexpected tensor {}", shown(extra))));
        }
        Self::new(weights, inputs, targets, training).map_err(|e| bad(&weights_path, e.to_string()))
    }
}
