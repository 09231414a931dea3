//! The correction methods the command line knows, by name.

use anyhow::{Result, bail};
use millpose_core::correct::ekf::Ekf;
use millpose_core::correct::snfir::{Snfir, SnfirConfig};
use millpose_core::correct::{LmOnly, Method};

/// Method names with a line of description each, for `--help` and errors.
pub const METHODS: [(&str, &str); 4] = [
    ("lm", "the camera's LM pose, uncorrected"),
    ("ekf", "extended Kalman filter with LM and torque measurements"),
    ("snfir-paper", "the paper's SNFIR exactly: raw inputs, 325 columns, lambda 1e-4, 10 rounds"),
    ("snfir", "improved SNFIR (see the README)"),
];

/// The method called `name`.
pub fn method(name: &str) -> Result<Box<dyn Method>> {
    Ok(match name {
        "lm" => Box::new(LmOnly),
        "ekf" => Box::new(Ekf::default()),
        "snfir-paper" => Box::new(Snfir::new(SnfirConfig::paper())),
        "snfir" => Box::new(Snfir::new(SnfirConfig::improved())),
        _ => {
            let known: Vec<&str> = METHODS.iter().map(|(n, _)| *n).collect();
            bail!("unknown method `{name}` (known: {})", known.join(", "))
        }
    })
}
