//! The evaluation report: `evaluate --json`, and `run --json` / `report.json`, which add the run's own
//! sections ([`super::run`]).
//!
//! `{"format", "processes": [{"process", "rows", "methods": [{"method", "et_mm", "er_deg", "et_std_mm",
//! "er_std_deg", "per_sample": {"position_mm": {mean, median, p95, max}, "rotation_deg": {..}}, "paper":
//! {..} | null, "splits": [{"train_fraction", "train_rows", "et_mm", .., "per_sample", "train_secs",
//! "correct_secs_per_sample"}]}]}], "scenario", "detection", "skipped_methods", "tracker", "timings_s",
//! "outputs"}` (the last six from `run` only).

use serde::{Deserialize, Serialize};

use super::run::{DetectionReport, RunOutputs, RunScenario, RunTimings, SkippedMethod, TrackerReport};
use crate::correct::MethodName;
use crate::eval::paper::paper_figures;
use crate::eval::{MethodResult, PaperMetric, PerSampleStats, SplitResult};

/// The `format` of report documents.
pub const REPORT_FORMAT: &str = "millpose-report/1";

/// A report document.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReportDocument {
    /// [`REPORT_FORMAT`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<String>,
    /// One entry per process (or scenario) evaluated.
    pub processes: Vec<ProcessReport>,
    /// `run`: the scenario and what was drawn for it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scenario: Option<RunScenario>,
    /// `run`: what the camera stream gave, and its detections against the renderer's truth.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detection: Option<DetectionReport>,
    /// `run`: the methods a short run could not train.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub skipped_methods: Option<Vec<SkippedMethod>>,
    /// `run`: the tracker's error against the true tool pose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracker: Option<TrackerReport>,
    /// `run`: the time of each stage.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timings_s: Option<RunTimings>,
    /// `run`: the files written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outputs: Option<RunOutputs>,
}

impl ReportDocument {
    /// The evaluation's document, without a run's sections.
    pub fn new(processes: Vec<ProcessReport>) -> Self {
        Self {
            format: super::format_tag(REPORT_FORMAT),
            processes,
            scenario: None,
            detection: None,
            skipped_methods: None,
            tracker: None,
            timings_s: None,
            outputs: None,
        }
    }
}

/// The results of every method on one process.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProcessReport {
    /// The process (or scenario) name.
    pub process: String,
    /// Rows of the recording.
    pub rows: usize,
    /// One entry per method, in the order asked.
    pub methods: Vec<MethodReport>,
}

impl ProcessReport {
    /// The report of `methods` evaluated on `process`'s recording of `rows` rows.
    pub fn of(process: &str, rows: usize, methods: &[MethodResult]) -> Self {
        Self {
            process: process.to_string(),
            rows,
            methods: methods.iter().map(|m| MethodReport::of(process, m)).collect(),
        }
    }

    /// The entry of `method`.
    pub fn method(&self, method: MethodName) -> Option<&MethodReport> {
        self.methods.iter().find(|m| m.method == method)
    }
}

/// One method's figures: the paper's metric and per-sample statistics averaged over the splits, the
/// paper's own figures beside them, and each split.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodReport {
    /// The method.
    pub method: MethodName,
    /// E_T, E_R and their std (the paper's metric), means over the splits.
    #[serde(flatten)]
    pub metric: PaperMetric,
    /// Per-sample statistics, each averaged over the splits.
    pub per_sample: PerSampleStats,
    /// The paper's figures for the method's family on the process (`null` where it reports none).
    pub paper: Option<PaperMetric>,
    /// Each split.
    pub splits: Vec<SplitReport>,
}

impl MethodReport {
    /// The report of `m` on `process`.
    pub fn of(process: &str, m: &MethodResult) -> Self {
        Self {
            method: m.method,
            metric: m.metric,
            per_sample: m.per_sample,
            paper: paper_figures(process, m.method),
            splits: m.splits.iter().map(SplitReport::of).collect(),
        }
    }
}

/// One split of the cross validation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SplitReport {
    /// The training fraction.
    pub train_fraction: f64,
    /// Rows trained on (the first ones).
    pub train_rows: usize,
    /// The paper's metric on the validation rows.
    #[serde(flatten)]
    pub metric: PaperMetric,
    /// Per-sample statistics on the validation rows.
    pub per_sample: PerSampleStats,
    /// Wall time of training, s.
    pub train_secs: f64,
    /// Wall time of correcting one row, s.
    pub correct_secs_per_sample: f64,
}

impl SplitReport {
    /// The report of one split.
    pub fn of(s: &SplitResult) -> Self {
        let rows = s.estimates.len() + s.train_rows;
        Self {
            train_fraction: s.train_fraction,
            train_rows: s.train_rows,
            metric: s.metric,
            per_sample: s.per_sample,
            train_secs: s.train_secs,
            correct_secs_per_sample: s.correct_secs / rows.max(1) as f64,
        }
    }
}
