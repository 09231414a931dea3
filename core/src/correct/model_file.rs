//! A trained correction as `train` writes it and `track` reads it: `MODEL` (e.g. `m1.model.toml`), a
//! manifest with the method, the input layout the model expects and what it was trained on, beside the
//! method's own files (`<stem>.snfir.toml`, `<stem>.lstm.toml` + `<stem>.safetensors`, `<stem>.ekf.toml`).
//!
//! ```toml
//! format = "millpose-model/1"
//! method = "snfir-paper"
//! inputs = ["Tx", "Ty", "Tz", "roll", "pitch", "yaw", "tau1", "tau2", "tau3", "tau4", "tau5", "tau6"]
//! units = "mm, deg, N m"
//! sample_period_s = 0.1
//! files = ["m1.snfir.toml"]
//! [trained_on]
//! dataset = "runs/m1"
//! process = "milling-1"
//! rows = 19295
//! first_row = 0
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::ekf::filter::EkfCorrector;
use super::ekf::fit::EkfModel;
use super::features::INPUT_NAMES;
use super::lstm::model::LstmModel;
use super::snfir::model::SnfirModel;
use super::{Corrector, LmOnly, MethodName};
use crate::{Error, Result};

/// The manifest's `format`.
pub const MODEL_MANIFEST_FORMAT: &str = "millpose-model/1";

/// The units of the inputs.
pub const INPUT_UNITS: &str = "mm, deg, N m";

/// What a model was trained on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainedOn {
    /// The dataset folder.
    pub dataset: String,
    /// The process.
    pub process: String,
    /// Rows trained on.
    pub rows: usize,
    /// The first of them (0-based).
    pub first_row: usize,
}

/// The manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelManifest {
    /// `millpose-model/1`.
    pub format: String,
    /// The method.
    pub method: String,
    /// The input layout, one name per value of a measurement (the LM pose, then the torques).
    pub inputs: Vec<String>,
    /// Their units.
    pub units: String,
    /// The time between the samples the model steps on, s (its lags and state are in these steps).
    pub sample_period_s: f64,
    /// The method's files, relative to the manifest.
    pub files: Vec<String>,
    /// What it was trained on.
    pub trained_on: TrainedOn,
}

/// Writes `corrector` (trained with `method`) as the manifest `path` and its files beside it; returns the
/// paths written, the manifest first.
pub fn save(
    path: &Path,
    method: MethodName,
    corrector: &dyn Corrector,
    sample_period_s: f64,
    trained_on: TrainedOn,
) -> Result<Vec<PathBuf>> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let stem = stem(path);
    let files = corrector.save(dir, &stem)?;
    let manifest = ModelManifest {
        format: MODEL_MANIFEST_FORMAT.to_string(),
        method: method.name().to_string(),
        inputs: INPUT_NAMES.iter().map(|s| s.to_string()).collect(),
        units: INPUT_UNITS.to_string(),
        sample_period_s,
        files: files.iter().filter_map(|f| f.file_name()?.to_str().map(str::to_string)).collect(),
        trained_on,
    };
    let text = toml::to_string(&manifest)
        .map_err(|e| Error::BadModelFile { path: path.to_path_buf(), reason: e.to_string() })?;
    let header = "# millpose trained correction: `millpose track --model` reads this file and the method's files\n\
                  # beside it. `inputs` is the layout the model expects, stepped every sample_period_s.\n";
    std::fs::write(path, format!("{header}{text}")).map_err(|e| Error::io(path, e))?;
    Ok(std::iter::once(path.to_path_buf()).chain(files).collect())
}

/// The stem the method's files take from the manifest's name (`m1.model.toml` -> `m1`).
fn stem(path: &Path) -> String {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("model");
    let name = name.strip_suffix(".toml").unwrap_or(name);
    let name = name.strip_suffix(".model").unwrap_or(name);
    if name.is_empty() { "model".to_string() } else { name.to_string() }
}

/// Reads a manifest and its model, checking that its input layout is this version's.
pub fn load(path: &Path) -> Result<(ModelManifest, MethodName, Box<dyn Corrector>)> {
    let bad = |reason: String| Error::BadModelFile { path: path.to_path_buf(), reason };
    let text = crate::limits::read_text_capped(path, crate::limits::MAX_TEXT_FILE_BYTES)?;
    let manifest: ModelManifest = toml::from_str(&text).map_err(|e| {
        bad(format!(
            "not a millpose model (`millpose train` writes them): {}",
            crate::limits::toml_error(&e, &text)
        ))
    })?;
    if manifest.format != MODEL_MANIFEST_FORMAT {
        return Err(bad(format!(
            "format {}, expected `{MODEL_MANIFEST_FORMAT}`",
            crate::limits::shown(&manifest.format)
        )));
    }
    if manifest.inputs != INPUT_NAMES || manifest.units != INPUT_UNITS {
        return Err(bad(format!(
            "trained for the input layout [{}] in {}; this millpose feeds [{}] in {INPUT_UNITS}: train it again",
            crate::limits::shown(&manifest.inputs.join(", ")),
            crate::limits::shown(&manifest.units),
            INPUT_NAMES.join(", ")
        )));
    }
    if !(manifest.sample_period_s.is_finite() && manifest.sample_period_s > 0.0) {
        return Err(bad(format!("sample_period_s is {}", manifest.sample_period_s)));
    }
    let method: MethodName =
        manifest.method.parse().map_err(|e: crate::names::UnknownName| bad(e.to_string()))?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let file = |suffix: &str| -> Result<PathBuf> {
        let found = manifest.files.iter().find(|f| f.ends_with(suffix));
        let name = found.ok_or_else(|| bad(format!("files lists no {suffix} file for {}", method.name())))?;
        Ok(dir.join(name))
    };
    let corrector: Box<dyn Corrector> = match method {
        MethodName::Lm => Box::new(LmOnly),
        MethodName::Snfir | MethodName::SnfirPaper => {
            Box::new(SnfirModel::load(&file(".snfir.toml")?)?.corrector())
        }
        MethodName::Lstm => Box::new(LstmModel::load(&file(".lstm.toml")?)?.corrector()),
        MethodName::Ekf => Box::new(EkfCorrector::new(EkfModel::load(&file(".ekf.toml")?)?)),
    };
    Ok((manifest, method, corrector))
}
