//! The EKF's model file, `<stem>.ekf.toml`: every fitted matrix by rows, in the paper's units.

use std::path::Path;

use nalgebra::{SMatrix, Vector6};
use serde::{Deserialize, Serialize};

use super::fit::{BIAS_FEATURES, EkfModel, QUADRATIC_FEATURES};
use crate::correct::features::OUTPUTS;
use crate::recording::JOINTS;
use crate::{Error, Result};

/// The `format` of EKF model files.
pub const EKF_MODEL_FORMAT: &str = "millpose-ekf/1";

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct EkfFile {
    format: String,
    lm_white_variance: f64,
    intercept: Vec<f64>,
    ar1: Vec<f64>,
    ar2: Vec<f64>,
    process_covariance: Vec<Vec<f64>>,
    bias: Vec<Vec<f64>>,
    error_transition: Vec<Vec<f64>>,
    error_covariance: Vec<Vec<f64>>,
    torque_model: Option<Vec<Vec<f64>>>,
    torque_covariance: Option<Vec<Vec<f64>>>,
}

fn rows<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> Vec<Vec<f64>> {
    (0..R).map(|r| (0..C).map(|c| m[(r, c)]).collect()).collect()
}

fn matrix<const R: usize, const C: usize>(
    name: &str,
    rows: &[Vec<f64>],
) -> std::result::Result<SMatrix<f64, R, C>, String> {
    if rows.len() != R || rows.iter().any(|r| r.len() != C) {
        return Err(format!("{name} should be {R} rows of {C} values"));
    }
    if let Some(v) = rows.iter().flatten().find(|v| !v.is_finite()) {
        return Err(format!("{name} holds {v}"));
    }
    Ok(SMatrix::from_fn(|r, c| rows[r][c]))
}

fn vector(name: &str, values: &[f64]) -> std::result::Result<Vector6<f64>, String> {
    matrix::<6, 1>(name, &values.iter().map(|v| vec![*v]).collect::<Vec<_>>())
}

impl EkfModel {
    /// Writes the model to `path`.
    pub fn save(&self, path: &Path) -> Result<()> {
        let file = EkfFile {
            format: EKF_MODEL_FORMAT.to_string(),
            lm_white_variance: self.lm_white_variance,
            intercept: self.intercept.iter().copied().collect(),
            ar1: self.ar1.iter().copied().collect(),
            ar2: self.ar2.iter().copied().collect(),
            process_covariance: rows(&self.process_covariance),
            bias: rows(&self.bias),
            error_transition: rows(&self.error_transition),
            error_covariance: rows(&self.error_covariance),
            torque_model: self.torque_model.as_ref().map(|(w, _)| rows(w)),
            torque_covariance: self.torque_model.as_ref().map(|(_, n)| rows(n)),
        };
        let text = toml::to_string(&file)
            .map_err(|e| Error::BadModelFile { path: path.to_path_buf(), reason: e.to_string() })?;
        let header = "# millpose EKF model (paper units: mm, deg, N m). State: pose now, pose one sample ago, the\n\
                      # coloured LM error. bias rows: 1, x, y, z, tau1..6; torque_model rows: the 28 quadratic\n\
                      # monomials of the pose.\n";
        std::fs::write(path, format!("{header}{text}")).map_err(|e| Error::io(path, e))
    }

    /// Reads a model file, checking every matrix's shape and values.
    pub fn load(path: &Path) -> Result<Self> {
        let bad = |reason: String| Error::BadModelFile { path: path.to_path_buf(), reason };
        let text = crate::limits::read_text_capped(path, crate::limits::MAX_TEXT_FILE_BYTES)?;
        let f: EkfFile = toml::from_str(&text)
            .map_err(|e| bad(format!("not an EKF model: {}", crate::limits::toml_error(&e, &text))))?;
        if f.format != EKF_MODEL_FORMAT {
            return Err(bad(format!(
                "format {}, expected `{EKF_MODEL_FORMAT}`",
                crate::limits::shown(&f.format)
            )));
        }
        if !(f.lm_white_variance.is_finite() && f.lm_white_variance > 0.0) {
            return Err(bad(format!("lm_white_variance is {}", f.lm_white_variance)));
        }
        let torque_model = match (&f.torque_model, &f.torque_covariance) {
            (Some(w), Some(n)) => Some((
                matrix::<QUADRATIC_FEATURES, JOINTS>("torque_model", w).map_err(bad)?,
                matrix::<6, 6>("torque_covariance", n).map_err(bad)?,
            )),
            (None, None) => None,
            _ => return Err(bad("torque_model and torque_covariance come together".to_string())),
        };
        let error_transition: nalgebra::Matrix6<f64> =
            matrix("error_transition", &f.error_transition).map_err(bad)?;
        let radius = error_transition.complex_eigenvalues().iter().map(|c| c.norm()).fold(0.0, f64::max);
        if radius.is_nan() || radius >= 1.0 {
            return Err(bad(format!(
                "error_transition has spectral radius {radius:.4}: the error would grow without bound"
            )));
        }
        Ok(Self {
            intercept: vector("intercept", &f.intercept).map_err(bad)?,
            ar1: vector("ar1", &f.ar1).map_err(bad)?,
            ar2: vector("ar2", &f.ar2).map_err(bad)?,
            process_covariance: matrix("process_covariance", &f.process_covariance).map_err(bad)?,
            bias: matrix::<BIAS_FEATURES, OUTPUTS>("bias", &f.bias).map_err(bad)?,
            error_transition,
            error_covariance: matrix("error_covariance", &f.error_covariance).map_err(bad)?,
            torque_model,
            lm_white_variance: f.lm_white_variance,
        })
    }
}
