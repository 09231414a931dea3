//! The sweep's table: one row per job, its parameters and every method's figures, as `sweep.csv` (and
//! `sweep.parquet`, [`super::parquet`]).
//!
//! Columns, in this order: `job_id`, `index`, `status` (`ok`, `failed`, or `missing`: planned, never
//! recorded), `error`, `seed`, one per swept field (its dotted path), `duration_s`, `rows`,
//! `skipped_methods` (the methods a short run could not train, with why; a swept field named like one of
//! these columns is `set.<name>`), then for each
//! method `<m>_et_mm`, `<m>_er_deg` (the paper's metric, mean over the splits), `<m>_p95_mm`, `<m>_p95_deg`
//! (95th percentile of the per-sample errors), `<m>_gain_et_pct` and `<m>_gain_er_pct` (the reduction from
//! LM's, in %; not for `lm`), then the detection statistics (`frames`, `frames_with_pose`,
//! `markers_per_frame`, `clear_detection_rate`, `false_detections`, `reprojection_rms_px`,
//! `lm_camera_position_mm`), what the seed drew for the cell (`drawn_camera_to_base_mm`, `.._deg`,
//! `drawn_target_to_tool_mm`, `.._deg`, `drawn_focal_length_px`, `drawn_principal_point_px`: the norms of
//! the calibration errors), `tracker_um`, and last `run_time_s` (the only column that differs between two
//! runs of the same plan).

use std::collections::BTreeSet;
use std::fmt::Write as _;

use millpose_core::correct::MethodName;
use millpose_core::io::report::ReportDocument;
use millpose_core::io::sweep::{JobRecord, SweepJob};

/// One cell of the table.
#[derive(Clone, Debug, PartialEq)]
pub enum Cell {
    /// No value (a failed job's figures, a method it did not run).
    Empty,
    /// A whole number.
    Int(i64),
    /// A number.
    Float(f64),
    /// Text.
    Text(String),
}

impl Cell {
    /// The number in the cell.
    pub fn number(&self) -> Option<f64> {
        match self {
            Cell::Int(i) => Some(*i as f64),
            Cell::Float(x) if x.is_finite() => Some(*x),
            _ => None,
        }
    }

    fn of_json(value: &serde_json::Value) -> Cell {
        match value {
            serde_json::Value::Number(n) => match n.as_i64() {
                Some(i) => Cell::Int(i),
                None => n.as_f64().map_or(Cell::Empty, Cell::Float),
            },
            serde_json::Value::String(s) => Cell::Text(s.clone()),
            serde_json::Value::Bool(b) => Cell::Text(b.to_string()),
            serde_json::Value::Null => Cell::Empty,
            other => Cell::Text(other.to_string()),
        }
    }
}

/// One job as the table sees it: what was planned, what became of it.
pub struct JobRow {
    /// The job.
    pub job: SweepJob,
    /// Its record (`None`: never recorded).
    pub record: Option<JobRecord>,
    /// Its run's report (`None` unless it ran).
    pub report: Option<ReportDocument>,
}

impl JobRow {
    /// `ok`, `failed` or `missing`.
    pub fn status(&self) -> &'static str {
        self.record.as_ref().map_or("missing", |r| r.status.name())
    }

    /// The figures of `method`, where the job ran it.
    pub fn method(&self, method: MethodName) -> Option<&millpose_core::io::report::MethodReport> {
        self.report.as_ref()?.processes.first()?.method(method)
    }
}

/// The table: column names and rows of cells.
pub struct Table {
    /// Column names.
    pub columns: Vec<String>,
    /// Rows, each one cell per column.
    pub rows: Vec<Vec<Cell>>,
    /// The columns of the swept fields ([`parameter_column`]).
    pub parameters: Vec<String>,
    /// The methods (in the order of first appearance).
    pub methods: Vec<MethodName>,
}

impl Table {
    /// The column named `name`.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }
}

/// The table of `rows`.
pub fn build(rows: &[JobRow]) -> Table {
    let parameters: Vec<String> = rows
        .iter()
        .flat_map(|r| r.job.overrides.keys().cloned())
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    // The methods in the plan's order, then any other a report names (a plan that leaves them to the
    // scenario).
    let planned = rows.iter().flat_map(|r| r.job.methods.iter().flatten().copied());
    let named = (rows.iter())
        .flat_map(|r| r.report.iter().flat_map(|d| d.processes.iter()))
        .flat_map(|p| p.methods.iter().map(|m| m.method));
    let mut methods: Vec<MethodName> = Vec::new();
    for m in planned.chain(named) {
        if !methods.contains(&m) {
            methods.push(m);
        }
    }
    let mut columns: Vec<String> = ["job_id", "index", "status", "error", "seed"].map(String::from).to_vec();
    let parameter_columns: Vec<String> = parameters.iter().map(|p| parameter_column(p)).collect();
    columns.extend(parameter_columns.iter().cloned());
    columns.extend(["duration_s", "rows", "skipped_methods"].map(String::from));
    for m in &methods {
        for figure in ["et_mm", "er_deg", "p95_mm", "p95_deg"] {
            columns.push(format!("{m}_{figure}"));
        }
        if *m != MethodName::Lm {
            columns.push(format!("{m}_gain_et_pct"));
            columns.push(format!("{m}_gain_er_pct"));
        }
    }
    columns.extend(DETECTION.map(String::from));
    columns.extend(DRAWN.map(String::from));
    columns.extend(["tracker_um", "run_time_s"].map(String::from));

    let table_rows = rows.iter().map(|row| cells(row, &parameters, &methods)).collect();
    Table { columns, rows: table_rows, parameters: parameter_columns, methods }
}

/// The fixed columns a swept field's column could be confused with.
const FIXED: [&str; 3] = ["duration_s", "rows", "index"];

/// The column of a swept field: its dotted path, or `set.<path>` where that is a fixed column's name
/// (`duration_s` swept is `set.duration_s`; `duration_s` stays the seconds machined).
pub fn parameter_column(path: &str) -> String {
    if FIXED.contains(&path) { format!("set.{path}") } else { path.to_string() }
}

const DETECTION: [&str; 7] = [
    "frames",
    "frames_with_pose",
    "markers_per_frame",
    "clear_detection_rate",
    "false_detections",
    "reprojection_rms_px",
    "lm_camera_position_mm",
];

const DRAWN: [&str; 6] = [
    "drawn_camera_to_base_mm",
    "drawn_camera_to_base_deg",
    "drawn_target_to_tool_mm",
    "drawn_target_to_tool_deg",
    "drawn_focal_length_px",
    "drawn_principal_point_px",
];

fn cells(row: &JobRow, parameters: &[String], methods: &[MethodName]) -> Vec<Cell> {
    let float = |x: Option<f64>| x.map_or(Cell::Empty, Cell::Float);
    let int = |x: Option<usize>| x.map_or(Cell::Empty, |n| Cell::Int(n as i64));
    let job = &row.job;
    let mut cells = vec![
        Cell::Text(job.id.clone()),
        Cell::Int(job.index as i64),
        Cell::Text(row.status().to_string()),
        row.record.as_ref().and_then(|r| r.error.clone()).map_or(Cell::Empty, Cell::Text),
        Cell::Int(i64::try_from(job.seed).unwrap_or(i64::MAX)),
    ];
    cells.extend(parameters.iter().map(|p| job.overrides.get(p).map_or(Cell::Empty, Cell::of_json)));
    let report = row.report.as_ref();
    let scenario = report.and_then(|d| d.scenario.as_ref());
    cells.push(float(scenario.map(|s| s.duration_s).or(job.duration_s)));
    cells.push(int(report.and_then(|d| d.processes.first()).map(|p| p.rows)));
    let skipped = report.and_then(|d| d.skipped_methods.as_ref()).filter(|s| !s.is_empty());
    cells.push(skipped.map_or(Cell::Empty, |s| {
        Cell::Text(s.iter().map(|m| format!("{}: {}", m.method, m.reason)).collect::<Vec<_>>().join("; "))
    }));
    let lm = row.method(MethodName::Lm);
    let gain = |value: f64, base: f64| (base > 0.0).then(|| 100.0 * (1.0 - value / base));
    for &m in methods {
        let r = row.method(m);
        cells.push(float(r.map(|r| r.metric.et_mm)));
        cells.push(float(r.map(|r| r.metric.er_deg)));
        cells.push(float(r.map(|r| r.per_sample.position_mm.p95)));
        cells.push(float(r.map(|r| r.per_sample.rotation_deg.p95)));
        if m != MethodName::Lm {
            cells.push(float(r.zip(lm).and_then(|(r, lm)| gain(r.metric.et_mm, lm.metric.et_mm))));
            cells.push(float(r.zip(lm).and_then(|(r, lm)| gain(r.metric.er_deg, lm.metric.er_deg))));
        }
    }
    let d = report.and_then(|d| d.detection.as_ref());
    cells.push(int(d.map(|d| d.frames)));
    cells.push(int(d.map(|d| d.frames_with_pose)));
    cells.push(float(d.map(|d| d.markers_per_frame.mean)));
    cells.push(float(d.map(|d| d.clear_detection_rate)));
    cells.push(int(d.map(|d| d.truth.false_detections)));
    cells.push(float(d.map(|d| d.reprojection_rms_px_mean)));
    cells.push(float(d.map(|d| d.truth.lm_camera_position_mm_mean)));
    let e = scenario.map(|s| &s.drawn_errors);
    cells.push(float(e.map(|e| e.camera_to_base_mm)));
    cells.push(float(e.map(|e| e.camera_to_base_deg)));
    cells.push(float(e.map(|e| e.target_to_tool_mm)));
    cells.push(float(e.map(|e| e.target_to_tool_deg)));
    cells.push(float(e.map(|e| e.focal_length_px[0].hypot(e.focal_length_px[1]))));
    cells.push(float(e.map(|e| e.principal_point_px[0].hypot(e.principal_point_px[1]))));
    cells.push(float(report.and_then(|d| d.tracker).map(|t| t.position_um_mean)));
    cells.push(float(row.record.as_ref().map(|r| r.run_time_s)));
    cells
}

/// The table as CSV (RFC 4180: a header row, fields with a comma, a quote or a line break quoted; empty
/// fields for no value; numbers as the shortest text that reads back to the same value).
pub fn csv(table: &Table) -> String {
    let mut text = String::new();
    let field = |text: &mut String, s: &str| {
        if s.contains([',', '"', '\n', '\r']) {
            text.push('"');
            text.push_str(&s.replace('"', "\"\""));
            text.push('"');
        } else {
            text.push_str(s);
        }
    };
    for (k, c) in table.columns.iter().enumerate() {
        if k > 0 {
            text.push(',');
        }
        field(&mut text, c);
    }
    text.push('\n');
    for row in &table.rows {
        for (k, cell) in row.iter().enumerate() {
            if k > 0 {
                text.push(',');
            }
            match cell {
                Cell::Empty => {}
                Cell::Int(i) => {
                    let _ = write!(text, "{i}");
                }
                Cell::Float(x) if x.is_finite() => {
                    let _ = write!(text, "{x:?}");
                }
                // A non-finite figure is no value, as in the Parquet file.
                Cell::Float(_) => {}
                Cell::Text(s) => field(&mut text, s),
            }
        }
        text.push('\n');
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_quotes_what_needs_it_and_leaves_empty_cells_empty() {
        let table = Table {
            columns: vec!["a".into(), "b,c".into(), "d".into()],
            rows: vec![vec![Cell::Text("x \"y\"\nz".into()), Cell::Float(0.1), Cell::Empty]],
            parameters: vec![],
            methods: vec![],
        };
        assert_eq!(csv(&table), "a,\"b,c\",d\n\"x \"\"y\"\"\nz\",0.1,\n");
    }
}
