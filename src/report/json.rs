//! The `--json` document of `evaluate` (and of `run`): users' scripts read these field names.
//!
//! `{"processes": [{"process", "rows", "methods": [{"method", "et_mm", "er_deg", "et_std_mm", "er_std_deg",
//! "per_sample": {"position_mm": {mean, median, p95, max}, "rotation_deg": {..}}, "paper": {..} | null,
//! "splits": [{"train_fraction", "train_rows", "et_mm", "er_deg", "et_std_mm", "er_std_deg", "per_sample",
//! "train_secs", "correct_secs_per_sample"}]}]}]}`

use millpose_core::eval::MethodResult;
use millpose_core::eval::paper::paper_figures;
use serde_json::{Value, json};

use crate::evaluate::ProcessReport;

/// The whole document.
pub fn document(reports: &[ProcessReport]) -> Value {
    json!({
        "processes": reports.iter().map(process).collect::<Vec<_>>(),
    })
}

/// One process.
pub fn process(report: &ProcessReport) -> Value {
    json!({
        "process": report.process,
        "rows": report.recording.len(),
        "methods": report.methods.iter().map(|m| method(&report.process, m)).collect::<Vec<_>>(),
    })
}

fn method(process: &str, m: &MethodResult) -> Value {
    let rows = |s: &millpose_core::eval::SplitResult| s.estimates.len() + s.train_rows;
    json!({
        "method": m.method,
        "et_mm": m.metric.et_mm,
        "er_deg": m.metric.er_deg,
        "et_std_mm": m.metric.et_std_mm,
        "er_std_deg": m.metric.er_std_deg,
        "per_sample": m.per_sample,
        "paper": paper_figures(process, &m.method).map(|p| json!({
            "et_mm": p.et_mm, "er_deg": p.er_deg, "et_std_mm": p.et_std_mm, "er_std_deg": p.er_std_deg,
        })),
        "splits": m.splits.iter().map(|s| json!({
            "train_fraction": s.train_fraction,
            "train_rows": s.train_rows,
            "et_mm": s.metric.et_mm,
            "er_deg": s.metric.er_deg,
            "et_std_mm": s.metric.et_std_mm,
            "er_std_deg": s.metric.er_std_deg,
            "per_sample": s.per_sample,
            "train_secs": s.train_secs,
            "correct_secs_per_sample": s.correct_secs / rows(s).max(1) as f64,
        })).collect::<Vec<_>>(),
    })
}
