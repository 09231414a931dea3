//! `millpose fidelity --json`: a recording's fidelity statistics, a reference's, and each figure judged.
//!
//! `{"format", "recording": {raw_et, raw_er, ..., tq_std_6, tq_lag1_1..6, tq_mean_1..6, rows}, "reference":
//! {..} | null, "comparison": [{"figure", "value", "reference", "ratio", "band", "inside"}], "inside", "judged",
//! "inputs"}`: `recording` and `reference` have the keys of `../shared/checks/fidelity_stats.py --json`, and
//! this project's rotation and torque figures (smoothness, means) beside them.

use serde::{Deserialize, Serialize};

use crate::fidelity::FidelityStats;

/// The `format` of fidelity documents.
pub const FIDELITY_FORMAT: &str = "millpose-fidelity/1";

/// The document.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FidelityDocument {
    /// [`FIDELITY_FORMAT`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<String>,
    /// The statistics of the recording.
    pub recording: FidelityStats,
    /// Those of the reference (`None` without `--against`).
    pub reference: Option<FidelityStats>,
    /// Each figure beside the reference's, judged where a band applies.
    pub comparison: Vec<FigureComparison>,
    /// Figures inside their band.
    pub inside: usize,
    /// Figures judged.
    pub judged: usize,
    /// What was read.
    pub inputs: FidelityInputs,
}

/// One figure against the reference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FigureComparison {
    /// The figure's key.
    pub figure: String,
    /// The recording's value.
    pub value: f64,
    /// The reference's value.
    pub reference: Option<f64>,
    /// value / reference.
    pub ratio: Option<f64>,
    /// The band a faithful twin meets, in words (`None`: not judged).
    pub band: Option<String>,
    /// Whether the value is inside it (`None`: not judged).
    pub inside: Option<bool>,
}

/// The recordings read.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FidelityInputs {
    /// The recording's folder.
    pub recording: String,
    /// Its process.
    pub process: String,
    /// The reference's folder.
    pub reference: Option<String>,
    /// Its process.
    pub reference_process: Option<String>,
}
