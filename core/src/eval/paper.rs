//! The figures the paper reports (Bilal, Unel, Tunc, Gonul, RCIM 2022, Tables 7-12), for comparison in
//! reports. These are the paper's measurements, not ours: nothing in millpose derives a result from them.

use super::PaperMetric;
use crate::correct::MethodName;

/// The paper's figures for one method on one process.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperRow {
    /// Process name (`milling-1`, ...).
    pub process: &'static str,
    /// Method family (`lm`, `ekf`, `lstm`, `snfir`).
    pub method: &'static str,
    /// Mean E_T (mm), mean E_R (deg), std E_T (mm), std E_R (deg).
    pub metric: PaperMetric,
}

const fn row(
    process: &'static str,
    method: &'static str,
    et: f64,
    er: f64,
    et_std: f64,
    er_std: f64,
) -> PaperRow {
    PaperRow {
        process,
        method,
        metric: PaperMetric { et_mm: et, er_deg: er, et_std_mm: et_std, er_std_deg: er_std },
    }
}

/// Tables 7-12 of the paper.
#[allow(clippy::approx_constant, reason = "6.28 mm is a figure of the paper, not an approximation of tau")]
pub const PAPER_ROWS: [PaperRow; 24] = [
    row("milling-1", "lm", 6.42, 0.67, 4.76, 0.43),
    row("milling-1", "ekf", 5.98, 0.66, 4.59, 0.42),
    row("milling-1", "lstm", 3.00, 0.04, 2.68, 0.03),
    row("milling-1", "snfir", 2.12, 0.03, 1.98, 0.02),
    row("milling-2", "lm", 6.69, 0.69, 4.51, 0.42),
    row("milling-2", "ekf", 6.49, 0.68, 4.48, 0.40),
    row("milling-2", "lstm", 4.43, 0.03, 4.25, 0.02),
    row("milling-2", "snfir", 2.49, 0.02, 2.23, 0.02),
    row("hole-milling", "lm", 4.02, 0.52, 2.53, 0.21),
    row("hole-milling", "ekf", 3.95, 0.49, 2.31, 0.20),
    row("hole-milling", "lstm", 1.27, 0.02, 1.02, 0.02),
    row("hole-milling", "snfir", 1.55, 0.05, 1.29, 0.04),
    row("milling-roll", "lm", 2.28, 0.22, 1.80, 0.23),
    row("milling-roll", "ekf", 2.16, 0.37, 2.02, 0.36),
    row("milling-roll", "lstm", 1.65, 0.36, 1.91, 0.30),
    row("milling-roll", "snfir", 0.59, 0.12, 0.48, 0.13),
    row("milling-yaw", "lm", 6.16, 0.68, 2.51, 0.45),
    row("milling-yaw", "ekf", 5.90, 0.65, 2.28, 0.43),
    row("milling-yaw", "lstm", 1.49, 0.57, 1.60, 0.44),
    row("milling-yaw", "snfir", 0.45, 0.10, 0.37, 0.11),
    row("milling-pitch", "lm", 8.55, 1.31, 6.28, 0.66),
    row("milling-pitch", "ekf", 7.99, 1.29, 6.14, 0.64),
    row("milling-pitch", "lstm", 3.37, 0.48, 2.80, 0.44),
    row("milling-pitch", "snfir", 1.54, 0.18, 1.40, 0.19),
];

/// The paper's figures for `method` on `process` (a variant such as `snfir-paper` has its family's).
pub fn paper_figures(process: &str, method: MethodName) -> Option<PaperMetric> {
    let family = method.paper_family();
    PAPER_ROWS.iter().find(|r| r.process == process && r.method == family).map(|r| r.metric)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lookup_maps_variants_to_their_family() {
        assert_eq!(paper_figures("milling-roll", MethodName::SnfirPaper).map(|m| m.et_mm), Some(0.59));
        assert_eq!(paper_figures("milling-1", MethodName::Lm).map(|m| m.er_std_deg), Some(0.43));
        assert!(paper_figures("somewhere", MethodName::Lm).is_none());
    }

    /// The table above must say what the shared reference file says (when the shared folder is present).
    #[test]
    fn table_matches_the_shared_reference_file() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../shared/reference/paper_results.toml");
        let Ok(text) = std::fs::read_to_string(&path) else {
            eprintln!("skipped: {} not present", path.display());
            return;
        };
        let doc: toml::Table = text.parse().unwrap();
        let results = doc["results"].as_table().unwrap();
        let mut checked = 0;
        for (process, methods) in results {
            for (method, figures) in methods.as_table().unwrap() {
                let f = |k: &str| figures[k].as_float().unwrap();
                let ours = paper_figures(process, method.parse().unwrap()).unwrap();
                assert_eq!(
                    (ours.et_mm, ours.er_deg, ours.et_std_mm, ours.er_std_deg),
                    (f("et"), f("er"), f("et_std"), f("er_std")),
                    "{process} {method}"
                );
                checked += 1;
            }
        }
        assert_eq!(checked, PAPER_ROWS.len());
    }
}
