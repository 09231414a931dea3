//! The files of a sweep (many scenario runs of one study): the plan's job lines and each job's record.
//!
//! `millpose sweep plan SWEEP.toml` prints one [`SweepJob`] per line (JSON lines: `{"id", "index", "sweep",
//! "scenario", "overrides", "seed", "duration_s", "methods", "set"}`); `sweep run` keeps them as
//! `DIR/plan.jsonl`. `sweep run-one PLAN --index I --out DIR` runs one and writes `DIR/<id>/job.json`, a
//! [`JobRecord`] (`{"format", "job", "status", "error", "run_time_s", "report"}`), beside the run's own
//! `report.json` ([`super::report::ReportDocument`]). `sweep collect DIR` reads both.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::correct::MethodName;

/// The `format` of job records.
pub const JOB_RECORD_FORMAT: &str = "millpose-sweep-job/1";

/// File name of the plan in a sweep's folder.
pub const PLAN_FILE: &str = "plan.jsonl";
/// File name of a job's record in its folder.
pub const JOB_FILE: &str = "job.json";
/// File name of a job's run report in its folder.
pub const REPORT_FILE: &str = "report.json";

/// One job of a sweep: a scenario with fields changed, a seed, a length and the methods.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepJob {
    /// The job's name, also its folder's: `job-` and the index, zero-padded.
    pub id: String,
    /// Its place in the plan, from 0 (a Slurm array task's `SLURM_ARRAY_TASK_ID`).
    pub index: usize,
    /// The sweep's name.
    pub sweep: String,
    /// The base scenario file, absolute.
    pub scenario: String,
    /// The swept fields: dotted path into the scenario (`errors.camera_to_base_deg`) to its value.
    pub overrides: BTreeMap<String, serde_json::Value>,
    /// The scenario's seed for this job (what the cell's errors are drawn from).
    pub seed: u64,
    /// Seconds machined (`None`: the scenario's whole `duration_s`).
    pub duration_s: Option<f64>,
    /// The methods evaluated (`None`: the scenario's `[evaluation] methods`).
    pub methods: Option<Vec<MethodName>>,
    /// The same job as `millpose run` arguments: `--set` values (the overrides, then the seed).
    pub set: Vec<String>,
    /// [`digest`] of the job's whole resolved scenario (`run --print-config` with its `--set` values) when
    /// it was planned: `run-one` refuses to run a job whose scenario has changed since (`None`: unchecked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub digest: Option<String>,
}

/// A 64-bit FNV-1a digest of `text` as 16 hex digits: it tells an edited file from the planned one (it is
/// no defence against a forger).
pub fn digest(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The `--set` values a job's overrides and seed mean (what the planner writes as `set`).
pub fn set_values(overrides: &BTreeMap<String, serde_json::Value>, seed: u64) -> Result<Vec<String>, String> {
    let mut set = Vec::with_capacity(overrides.len() + 1);
    for (path, value) in overrides {
        let toml =
            toml::Value::try_from(value).map_err(|e| format!("{}: {e}", crate::limits::shown(path)))?;
        set.push(format!("{path}={toml}"));
    }
    set.push(format!("seed={seed}"));
    Ok(set)
}

/// How a job ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum JobStatus {
    /// It ran; its report is beside the record.
    Ok,
    /// It failed; the record says why.
    Failed,
}

impl JobStatus {
    /// The name in files and tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::Failed => "failed",
        }
    }
}

/// What became of one job (`job.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobRecord {
    /// [`JOB_RECORD_FORMAT`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<String>,
    /// The job, as planned.
    pub job: SweepJob,
    /// How it ended.
    pub status: JobStatus,
    /// Why it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Wall time of the job, s.
    pub run_time_s: f64,
    /// The run's report, relative to the record's folder (`None` when it failed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub report: Option<String>,
}

impl JobRecord {
    /// The record of `job` that ended with `status`.
    pub fn new(job: SweepJob, status: JobStatus, error: Option<String>, run_time_s: f64) -> Self {
        let report = (status == JobStatus::Ok).then(|| REPORT_FILE.to_string());
        Self { format: super::format_tag(JOB_RECORD_FORMAT), job, status, error, run_time_s, report }
    }
}

/// The `format` of sweep summaries.
pub const SUMMARY_FORMAT: &str = "millpose-sweep-summary/1";

/// What `sweep collect` makes of a sweep (`summary.json`, `sweep collect --json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepSummary {
    /// [`SUMMARY_FORMAT`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<String>,
    /// The sweep's name.
    pub sweep: String,
    /// Jobs planned (or found).
    pub jobs: usize,
    /// Jobs that ran.
    pub ok: usize,
    /// Jobs that failed.
    pub failed: usize,
    /// Jobs planned and never recorded.
    pub missing: usize,
    /// The failed jobs and why.
    pub failures: Vec<Failure>,
    /// Every method over the jobs that ran.
    pub methods: Vec<MethodSpread>,
    /// Each swept field: the methods for each of its values (or ranges of them).
    pub parameters: Vec<ParameterEffect>,
    /// Spearman's rank correlation of each method's E_T with each swept field and with what the seeds drew
    /// for the cell (`drawn_*` columns), over the jobs that ran.
    pub rank_correlations: Vec<RankCorrelation>,
    /// The files written.
    pub files: Vec<String>,
}

/// A failed job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Failure {
    /// Its id.
    pub job_id: String,
    /// Why (`missing`: never recorded).
    pub error: String,
}

/// The median and the 5 % and 95 % quantiles of a figure over jobs (linear interpolation, numpy's default).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    /// Median.
    pub median: f64,
    /// 5 % quantile.
    pub p05: f64,
    /// 95 % quantile.
    pub p95: f64,
    /// Jobs with the figure.
    pub n: usize,
}

/// One method's figures over a set of jobs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodSpread {
    /// The method.
    pub method: MethodName,
    /// E_T, mm.
    pub et_mm: Option<Spread>,
    /// E_R, deg.
    pub er_deg: Option<Spread>,
    /// Reduction of E_T from LM's, % (`None` for LM).
    pub gain_et_pct: Option<Spread>,
    /// Reduction of E_R from LM's, %.
    pub gain_er_pct: Option<Spread>,
}

/// The methods for each value of one swept field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParameterEffect {
    /// The field's dotted path.
    pub parameter: String,
    /// Its values, or for a field with many values, its quartiles as ranges.
    pub groups: Vec<ParameterGroup>,
}

/// The jobs of one value (or range of values) of a field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParameterGroup {
    /// The value, or the range `[low, high]`.
    pub label: String,
    /// Jobs in the group (that ran).
    pub jobs: usize,
    /// Each method over them.
    pub methods: Vec<MethodSpread>,
}

/// Rank correlations of every method's E_T with one column of the table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RankCorrelation {
    /// The column.
    pub column: String,
    /// Per method: Spearman's rho of its E_T with the column (`None` where it is constant).
    pub et_mm: Vec<(MethodName, Option<f64>)>,
}

/// Reads a plan's job lines (`path` names the file in errors; blank lines are skipped).
pub fn parse_plan(text: &str, path: &str) -> crate::Result<Vec<SweepJob>> {
    let mut jobs: Vec<SweepJob> = Vec::new();
    let mut ids = std::collections::HashMap::new();
    for (number, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let job: SweepJob = serde_json::from_str(line).map_err(|e| {
            crate::Error::config(
                format!("{path} line {}", number + 1),
                format!("not a sweep job: {}", crate::limits::capped(&e.to_string())),
            )
        })?;
        if job.index != jobs.len() {
            return Err(crate::Error::config(
                format!("{path} line {}", number + 1),
                format!(
                    "job index {} where {} was expected (the jobs are numbered from 0)",
                    job.index,
                    jobs.len()
                ),
            ));
        }
        let at = || format!("{path} line {}", number + 1);
        if let Some(earlier) = ids.insert(job.id.clone(), job.index) {
            return Err(crate::Error::config(
                at(),
                format!("job id {} is also job {earlier}'s", crate::limits::shown(&job.id)),
            ));
        }
        crate::limits::check_file_name(&job.id)
            .map_err(|e| crate::Error::config(at(), format!("job id {e}")))?;
        let expected = set_values(&job.overrides, job.seed).map_err(|e| crate::Error::config(at(), e))?;
        if job.set != expected {
            return Err(crate::Error::config(
                at(),
                format!(
                    "its set ({}) is not what its overrides and seed say ({}): edit both, or plan again",
                    crate::limits::capped(&job.set.join(" ")),
                    crate::limits::capped(&expected.join(" "))
                ),
            ));
        }
        jobs.push(job);
    }
    Ok(jobs)
}

/// The job lines of a plan, one JSON document per line.
pub fn plan_lines(jobs: &[SweepJob]) -> crate::Result<String> {
    let mut text = String::new();
    for job in jobs {
        text.push_str(&serde_json::to_string(job).map_err(|e| crate::Error::config("plan", e.to_string()))?);
        text.push('\n');
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(index: usize) -> SweepJob {
        SweepJob {
            id: format!("job-{index:04}"),
            index,
            sweep: "s".into(),
            scenario: "/x/milling-1.toml".into(),
            overrides: BTreeMap::from([("camera.distance_mm".to_string(), serde_json::json!(2500.0))]),
            seed: 3,
            duration_s: Some(30.0),
            methods: Some(vec![MethodName::Lm, MethodName::Ekf]),
            set: vec!["camera.distance_mm=2500.0".into(), "seed=3".into()],
            digest: Some(digest("x")),
        }
    }

    #[test]
    fn digests_are_fnv1a_64() {
        // The FNV-1a reference values of "" and "a".
        assert_eq!(digest(""), "cbf29ce484222325");
        assert_eq!(digest("a"), "af63dc4c8601ec8c");
    }

    #[test]
    fn plans_read_back_what_was_written() {
        let jobs = vec![job(0), job(1)];
        let text = plan_lines(&jobs).unwrap();
        assert_eq!(text.lines().count(), 2);
        assert_eq!(parse_plan(&text, "plan").unwrap(), jobs);
    }

    #[test]
    fn plans_out_of_order_or_with_twin_ids_are_refused() {
        let text = plan_lines(&[job(1)]).unwrap();
        let e = parse_plan(&text, "plan").unwrap_err().to_string();
        assert!(e.contains("plan line 1") && e.contains("index 1 where 0"), "{e}");
        let mut twin = job(1);
        twin.id = "job-0000".into();
        let e = parse_plan(&plan_lines(&[job(0), twin]).unwrap(), "plan").unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("also job 0"), "{e}");
        let mut bad = job(0);
        bad.id = "../x".into();
        assert!(parse_plan(&plan_lines(&[bad]).unwrap(), "plan").is_err());
        let mut edited = job(0);
        edited.seed = 4;
        let e = parse_plan(&plan_lines(&[edited]).unwrap(), "plan").unwrap_err().to_string();
        assert!(e.contains("seed=3") && e.contains("seed=4"), "{e}");
        let e = parse_plan("{\"id\": 1}\n", "p").unwrap_err().to_string();
        assert!(e.contains("p line 1") && e.contains("not a sweep job"), "{e}");
    }
}
