//! The correction methods the command line knows, by name.

use anyhow::{Result, bail};
use millpose_core::correct::ekf::Ekf;
use millpose_core::correct::lstm::{Lstm, LstmConfig};
use millpose_core::correct::snfir::{Snfir, SnfirConfig};
use millpose_core::correct::{LmOnly, Method};

/// Method names with a line of description each, for `--help` and errors.
pub const METHODS: [(&str, &str); 5] = [
    ("lm", "the camera's LM pose, uncorrected"),
    ("ekf", "extended Kalman filter with LM and torque measurements"),
    ("snfir-paper", "the paper's SNFIR exactly: raw inputs, 325 columns, lambda 1e-4, 10 rounds"),
    ("snfir", "improved SNFIR (see the README)"),
    ("lstm", "one-layer LSTM on the LM pose, torques and LM velocity (paper Section 2.3; see the README)"),
];

/// Settings of the methods that have any, from the command line.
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

/// The method called `name`.
pub fn method(name: &str, options: &MethodOptions) -> Result<Box<dyn Method>> {
    Ok(match name {
        "lm" => Box::new(LmOnly),
        "ekf" => Box::new(Ekf::default()),
        "snfir-paper" => Box::new(Snfir::new(SnfirConfig::paper())),
        "snfir" => Box::new(Snfir::new(SnfirConfig::improved())),
        "lstm" => {
            let config = LstmConfig {
                hidden: options.lstm_state,
                steps: options.lstm_iterations,
                seed: options.seed,
                ..LstmConfig::default()
            };
            config.validate()?;
            Box::new(Lstm::new(config))
        }
        _ => {
            let known: Vec<&str> = METHODS.iter().map(|(n, _)| *n).collect();
            bail!("unknown method `{name}` (known: {})", known.join(", "))
        }
    })
}
