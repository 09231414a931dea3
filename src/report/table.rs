//! The text table, laid out like the paper's Tables 7-12 with the paper's figures and gains beside ours.

use std::fmt::Write;

use millpose_core::eval::paper::paper_figures;

use millpose_core::correct::MethodName;

use super::ProcessResults;

/// The change of `method`'s E_T against LM's, `-` for LM itself or where either is unknown.
fn change(method: MethodName, value: Option<f64>, lm: Option<f64>) -> String {
    match (value, lm) {
        (Some(v), Some(b)) if b > 0.0 && method != MethodName::Lm => {
            format!("{:+.1} %", 100.0 * (v / b - 1.0))
        }
        _ => "-".to_string(),
    }
}

/// Renders every process's table.
pub fn render(reports: &[ProcessResults], fractions: &[f64]) -> String {
    let mut out = String::new();
    let fractions: Vec<String> = fractions.iter().map(|f| format!("{:.0}", f * 100.0)).collect();
    for report in reports {
        let _ = writeln!(
            out,
            "\n{}: {} rows; trained on the first {} % of the rows, validated on the rest (means of {} splits)",
            report.process,
            report.recording.len(),
            fractions.join("/"),
            fractions.len()
        );
        let _ = writeln!(
            out,
            "{:<12} {:>8} {:>7} {:>8} {:>7} | {:>6} {:>5} {:>6} {:>5} | {:>8} {:>8} | {:>7} {:>7} | {:>7}",
            "method",
            "E_T mm",
            "std",
            "E_R deg",
            "std",
            "paper",
            "std",
            "E_R",
            "std",
            "vs LM",
            "paper",
            "p95 mm",
            "max mm",
            "train s"
        );
        let lm = report.methods.iter().find(|m| m.method == MethodName::Lm).map(|m| m.metric.et_mm);
        let paper_lm = paper_figures(&report.process, MethodName::Lm).map(|m| m.et_mm);
        for m in &report.methods {
            let paper = paper_figures(&report.process, m.method);
            let paper_cols = paper.map_or_else(
                || format!("{:>6} {:>5} {:>6} {:>5}", "-", "-", "-", "-"),
                |p| format!("{:>6.2} {:>5.2} {:>6.2} {:>5.2}", p.et_mm, p.et_std_mm, p.er_deg, p.er_std_deg),
            );
            let ours_gain = change(m.method, Some(m.metric.et_mm), lm);
            let paper_gain = change(m.method, paper.map(|p| p.et_mm), paper_lm);
            let train_secs: f64 =
                m.splits.iter().map(|s| s.train_secs).sum::<f64>() / m.splits.len().max(1) as f64;
            let _ = writeln!(
                out,
                "{:<12} {:>8.3} {:>7.3} {:>8.3} {:>7.3} | {} | {:>8} {:>8} | {:>7.2} {:>7.2} | {:>7.3}",
                m.method.name(),
                m.metric.et_mm,
                m.metric.et_std_mm,
                m.metric.er_deg,
                m.metric.er_std_deg,
                paper_cols,
                ours_gain,
                paper_gain,
                m.per_sample.position_mm.p95,
                m.per_sample.position_mm.max,
                train_secs
            );
        }
    }
    out.push_str(
        "\nE_T, E_R: norm of the per-axis mean absolute errors (the paper's metric); std likewise; vs LM: change of \
         E_T against the LM row;\np95, max: per-sample Euclidean position error (means over the splits); train s: \
         mean training time per split.\n",
    );
    out
}

/// Every process's figures as a Markdown table (the recording's results panel): ours beside the paper's,
/// and the change of E_T against LM.
pub fn markdown(reports: &[ProcessResults]) -> String {
    let mut out = String::new();
    for report in reports {
        let _ = writeln!(
            out,
            "**{}**, {} rows (means over the splits)\n",
            report.process,
            report.recording.len()
        );
        out.push_str("| method | E_T mm | E_R deg | paper E_T | paper E_R | vs LM | p95 mm | max mm |\n");
        out.push_str("|---|---:|---:|---:|---:|---:|---:|---:|\n");
        let lm = report.methods.iter().find(|m| m.method == MethodName::Lm).map(|m| m.metric.et_mm);
        for m in &report.methods {
            let paper = paper_figures(&report.process, m.method);
            let (paper_et, paper_er) = paper.map_or(("-".to_string(), "-".to_string()), |p| {
                (format!("{:.2}", p.et_mm), format!("{:.2}", p.er_deg))
            });
            let gain = change(m.method, Some(m.metric.et_mm), lm);
            let _ = writeln!(
                out,
                "| {} | {:.3} | {:.3} | {paper_et} | {paper_er} | {gain} | {:.2} | {:.2} |",
                m.method.name(),
                m.metric.et_mm,
                m.metric.er_deg,
                m.per_sample.position_mm.p95,
                m.per_sample.position_mm.max,
            );
        }
        out.push('\n');
    }
    out
}
