//! The correction methods by name: the names users type (`--method`, `[evaluation] methods`) and reports
//! carry, and the method each builds.

use super::ekf::Ekf;
use super::lstm::{Lstm, LstmConfig};
use super::snfir::{Snfir, SnfirConfig};
use super::{LmOnly, Method};
use crate::Result;

crate::named_enum! {
    /// A correction method.
    pub enum MethodName ("method") {
        /// The camera's LM pose, uncorrected.
        Lm = "lm",
        /// Extended Kalman filter with LM and torque measurements.
        Ekf = "ekf",
        /// The paper's SNFIR exactly: raw inputs, 325 columns, lambda 1e-4, 10 rounds.
        SnfirPaper = "snfir-paper",
        /// Improved SNFIR (see [`SnfirConfig::improved`]).
        Snfir = "snfir",
        /// One-layer LSTM on the LM pose, torques and LM velocity (paper Section 2.3).
        Lstm = "lstm",
    }
}

impl MethodName {
    /// The methods `run` and `evaluate` train when not told otherwise: all of them.
    pub const DEFAULT: &'static [Self] = Self::ALL;

    /// The family whose figures the paper reports (`snfir-paper` and `snfir` are both its SNFIR).
    pub fn paper_family(self) -> &'static str {
        match self {
            Self::SnfirPaper | Self::Snfir => "snfir",
            other => other.name(),
        }
    }

    /// The method, with the settings of `options` where it has any.
    pub fn build(self, options: &MethodOptions) -> Result<Box<dyn Method>> {
        Ok(match self {
            Self::Lm => Box::new(LmOnly),
            Self::Ekf => Box::new(Ekf::default()),
            Self::SnfirPaper => Box::new(Snfir::new(SnfirConfig::paper())),
            Self::Snfir => Box::new(Snfir::new(SnfirConfig::improved())),
            Self::Lstm => {
                let config = LstmConfig {
                    hidden: options.lstm_state,
                    steps: options.lstm_iterations,
                    seed: options.seed,
                    ..LstmConfig::default()
                };
                config.validate()?;
                Box::new(Lstm::new(config))
            }
        })
    }
}

/// Settings of the methods that have any, as users give them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MethodOptions {
    /// LSTM state size.
    pub lstm_state: usize,
    /// LSTM training iterations (Adam steps).
    pub lstm_iterations: usize,
    /// Seed of the LSTM's initialisation, batches and noise.
    pub seed: u64,
}

impl Default for MethodOptions {
    fn default() -> Self {
        let c = LstmConfig::default();
        Self { lstm_state: c.hidden, lstm_iterations: c.steps, seed: c.seed }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_builds_the_method_of_that_name() {
        for &name in MethodName::ALL {
            let method = name.build(&MethodOptions::default());
            assert_eq!(method.map(|m| m.name()).ok(), Some(name));
        }
        assert_eq!(MethodName::SnfirPaper.paper_family(), "snfir");
        assert_eq!(MethodName::Lm.paper_family(), "lm");
        let bad = MethodOptions { lstm_state: 0, ..MethodOptions::default() };
        assert!(MethodName::Lstm.build(&bad).is_err());
    }
}
