//! SNFIR: sparse nonlinear finite impulse response regression (paper Section 2.4).
//!
//! The corrected pose at time t is a sparse combination of library terms built from the LM pose and the
//! joint torques at t, t-1, ..., t-k ([`library`]), found by sequentially thresholded least squares
//! ([`stlsq`]) on normal equations built once ([`gram`]).
//!
//! Two modes:
//! - `snfir-paper`: exactly the paper's method: raw inputs in mm, deg and N m, k = 1 (325 columns), target
//!   the ground-truth pose, threshold 1e-4 on raw coefficients, 10 rounds.
//! - `snfir`: the improved mode; see [`SnfirConfig::improved`] for what it changes and why.

pub mod gram;
pub mod library;
pub mod model;
pub mod solve;
pub mod stlsq;

use crate::correct::features::{INPUTS, OUTPUTS, paper_inputs, paper_outputs};
use crate::correct::{Corrector, Method};
use crate::progress::Progress;
use crate::recording::Sample;
use crate::{Error, Result};
use gram::{GramPlan, NormalEquations};
use library::Library;
use model::SnfirModel;
use stlsq::{StlsqConfig, stlsq};

/// Settings of SNFIR training.
#[derive(Clone, Debug, PartialEq)]
pub struct SnfirConfig {
    /// Name in reports (`snfir-paper`, `snfir`).
    pub name: String,
    /// Lags k: the library uses inputs at t .. t-k.
    pub lags: usize,
    /// Thresholding.
    pub stlsq: StlsqConfig,
    /// Standardise each input with the training mean and standard deviation before building the library.
    pub standardise: bool,
    /// Regress the correction `truth - LM` instead of the pose itself.
    pub residual: bool,
}

impl SnfirConfig {
    /// The paper's method, unchanged.
    pub fn paper() -> Self {
        Self {
            name: "snfir-paper".to_string(),
            lags: 1,
            stlsq: StlsqConfig::default(),
            standardise: false,
            residual: false,
        }
    }
}

/// The SNFIR method with its settings.
#[derive(Clone, Debug, PartialEq)]
pub struct Snfir {
    /// Settings.
    pub config: SnfirConfig,
}

impl Snfir {
    /// SNFIR with `config`.
    pub fn new(config: SnfirConfig) -> Self {
        Self { config }
    }

    /// Trains a model on `training` (oldest first).
    pub fn train_model(&self, training: &[Sample]) -> Result<SnfirModel> {
        let config = &self.config;
        if config.lags > library::MAX_LAGS {
            return Err(Error::config(
                "SNFIR lags",
                format!("{} is more than {}", config.lags, library::MAX_LAGS),
            ));
        }
        if !(config.stlsq.threshold >= 0.0 && config.stlsq.ridge >= 0.0) {
            return Err(Error::config("SNFIR threshold and ridge", "must be finite and non-negative"));
        }
        let library = Library::new(INPUTS, config.lags);
        let required = self.min_training_rows();
        if training.len() < required {
            return Err(Error::TooFewRows {
                what: format!("an SNFIR library of {} columns with {} lags", library.columns(), config.lags),
                required,
                actual: training.len(),
            });
        }
        let inputs: Vec<[f64; INPUTS]> = training.iter().map(|s| paper_inputs(&s.measurement())).collect();
        let targets: Vec<[f64; OUTPUTS]> = training
            .iter()
            .map(|s| {
                let truth = paper_outputs(&s.truth);
                if config.residual {
                    let lm = paper_outputs(&s.camera_lm);
                    std::array::from_fn(|o| truth[o] - lm[o])
                } else {
                    truth
                }
            })
            .collect();
        let (offset, scale) = if config.standardise { standardisation(&inputs) } else { identity_scaling() };
        let scaled: Vec<[f64; INPUTS]> =
            inputs.iter().map(|x| std::array::from_fn(|i| (x[i] - offset[i]) / scale[i])).collect();
        let plan = GramPlan::new(&library);
        let lags = config.lags;
        let mut z = vec![0.0; library.variables()];
        let ne = NormalEquations::build(&plan, OUTPUTS, training.len() - lags, |row, phi, y| {
            let t = row + lags;
            for lag in 0..=lags {
                z[lag * INPUTS..(lag + 1) * INPUTS].copy_from_slice(&scaled[t - lag]);
            }
            library.fill_row(&z, phi);
            y.copy_from_slice(&targets[t]);
        });
        let coefficients = stlsq(&ne, &config.stlsq, None);
        if coefficients.iter().flatten().any(|c| !c.is_finite()) {
            return Err(Error::Numerical {
                what: "SNFIR least squares".to_string(),
                reason: "non-finite coefficients".to_string(),
            });
        }
        Ok(SnfirModel::from_dense(&config.name, library, offset, scale, config.residual, &coefficients))
    }
}

impl Method for Snfir {
    fn name(&self) -> String {
        self.config.name.clone()
    }

    /// At least as many equations as library columns, plus the lags.
    fn min_training_rows(&self) -> usize {
        Library::new(INPUTS, self.config.lags).columns() + self.config.lags
    }

    fn train(&self, training: &[Sample], _progress: &dyn Progress) -> Result<Box<dyn Corrector>> {
        Ok(Box::new(self.train_model(training)?.corrector()))
    }
}

fn identity_scaling() -> ([f64; INPUTS], [f64; INPUTS]) {
    ([0.0; INPUTS], [1.0; INPUTS])
}

/// Mean and standard deviation of each input (a constant input keeps scale 1).
fn standardisation(inputs: &[[f64; INPUTS]]) -> ([f64; INPUTS], [f64; INPUTS]) {
    let n = inputs.len().max(1) as f64;
    let mean: [f64; INPUTS] = std::array::from_fn(|i| inputs.iter().map(|x| x[i]).sum::<f64>() / n);
    let scale: [f64; INPUTS] = std::array::from_fn(|i| {
        let var = inputs.iter().map(|x| (x[i] - mean[i]).powi(2)).sum::<f64>() / n;
        if var > 0.0 { var.sqrt() } else { 1.0 }
    });
    (mean, scale)
}
