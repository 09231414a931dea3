//! `millpose sweep collect`: every job's report merged into one table, a summary and plots.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use millpose_core::io::report::ReportDocument;
use millpose_core::io::sweep::{self as files, JOB_FILE, JobRecord, JobStatus, PLAN_FILE, SweepJob};

use super::table::{self, JobRow};
use super::{parquet, plots, summary};

/// Merge a sweep's results into one table, a summary and plots.
///
/// Reads DIR/plan.jsonl (the jobs planned; without it, every `DIR/<job>/job.json` found) and each job's
/// record and report. Writes into DIR: `sweep.csv` and `sweep.parquet` (one row per job: its id, status
/// and error, seed, the swept fields, each method's E_T / E_R / 95th percentiles / gains over LM, the
/// detection statistics, what the seed drew for the cell, the run time), `summary.md` and `summary.json`
/// (each method's median and 5-95 % over the jobs, the same for each value of each swept field, rank
/// correlations of the errors with the fields and the drawn errors, the jobs that failed) and `plots/`
/// (box plots of the errors and gains, E_T against each swept field and the drawn hand-eye error). A job
/// that failed or never ran is a row with its status and error. Prints the summary. Exit status: 0 when
/// every job ran, 2 when some failed or never ran (everything is written all the same).
///
/// Example: millpose sweep collect sweeps/m1-calibration
#[derive(clap::Args, Debug)]
pub struct CollectArgs {
    /// The sweep's folder (`sweep run --out`, or `sweep run-one --out`).
    #[arg(value_name = "DIR")]
    dir: PathBuf,

    /// Print the summary as one JSON document on stdout (`summary.json`) instead of the text.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &CollectArgs) -> Result<()> {
    collect_and_report(&args.dir, args.json)
}

/// Collects DIR and prints the summary (Markdown, or JSON with `json`).
pub fn collect_and_report(dir: &Path, json: bool) -> Result<()> {
    let rows = load(dir)?;
    let name = rows.first().map(|r| r.job.sweep.clone()).unwrap_or_default();
    let table = table::build(&rows);
    let csv = dir.join("sweep.csv");
    std::fs::write(&csv, table::csv(&table)).with_context(|| format!("writing {}", csv.display()))?;
    let pq = dir.join("sweep.parquet");
    parquet::write(&pq, &table)?;
    let mut summary = summary::summarise(&name, &table);
    let md = dir.join("summary.md");
    let js = dir.join("summary.json");
    summary.files = [&csv, &pq, &md, &js].iter().map(|p| p.display().to_string()).collect();
    // The plots last, and a plot that cannot be drawn (no font, say) costs only itself.
    match plots::write_all(&dir.join("plots"), &table) {
        Ok(plots) => summary.files.extend(plots.iter().map(|p| p.display().to_string())),
        Err(e) => eprintln!("warning: no plots: {e:#}"),
    }
    let text = summary::markdown(&summary);
    std::fs::write(&md, &text).with_context(|| format!("writing {}", md.display()))?;
    millpose_core::io::write_json(&js, &summary)?;
    if json {
        crate::output::line(&millpose_core::io::to_json(&summary)?)?;
    } else {
        crate::output::stdout(&format!(
            "{text}\ntable: {} and {}\nsummary: {}\nplots: {}/\n",
            csv.display(),
            pq.display(),
            md.display(),
            dir.join("plots").display()
        ))?;
    }
    if summary.failed + summary.missing > 0 {
        return Err(crate::cmd::Exit {
            code: 2,
            message: format!(
                "{} of {} jobs failed and {} never ran: their errors are in {} (the others' results too)",
                summary.failed,
                summary.jobs,
                summary.missing,
                csv.display()
            ),
        }
        .into());
    }
    Ok(())
}

/// The jobs of DIR, each with its record and report where there are.
pub fn load(dir: &Path) -> Result<Vec<JobRow>> {
    if !dir.is_dir() {
        bail!("{}: no such folder", dir.display());
    }
    let plan_path = dir.join(PLAN_FILE);
    let planned: Option<Vec<SweepJob>> = if plan_path.is_file() {
        let text =
            millpose_core::limits::read_text_capped(&plan_path, millpose_core::limits::MAX_JSON_FILE_BYTES)?;
        Some(files::parse_plan(&text, &plan_path.display().to_string())?)
    } else {
        None
    };
    let mut rows = Vec::new();
    match planned {
        Some(jobs) => {
            for job in jobs {
                let record = read_record(&dir.join(&job.id));
                let record = match record {
                    Some(Ok(r)) if r.job == job => Some(r),
                    Some(Ok(_)) => Some(failed(
                        &job,
                        format!(
                            "{} is another plan's job (its job differs from plan.jsonl's)",
                            dir.join(&job.id).join(JOB_FILE).display()
                        ),
                    )),
                    Some(Err(e)) => Some(failed(&job, e)),
                    None => None,
                };
                rows.push(with_report(dir, job, record));
            }
        }
        None => {
            let mut found = Vec::new();
            let entries = std::fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))?;
            for entry in entries {
                let path = entry.with_context(|| format!("listing {}", dir.display()))?.path();
                if path.join(JOB_FILE).is_file() {
                    match read_record(&path) {
                        Some(Ok(r)) => found.push(r),
                        Some(Err(e)) => eprintln!("skipping {}: {e}", path.display()),
                        None => {}
                    }
                }
            }
            if found.is_empty() {
                bail!(
                    "{} holds no sweep: no {PLAN_FILE} and no job folders with a {JOB_FILE}",
                    dir.display()
                );
            }
            found.sort_by_key(|r| r.job.index);
            for record in found {
                rows.push(with_report(dir, record.job.clone(), Some(record)));
            }
        }
    }
    Ok(rows)
}

fn failed(job: &SweepJob, error: String) -> JobRecord {
    JobRecord::new(job.clone(), JobStatus::Failed, Some(error), 0.0)
}

fn read_record(dir: &Path) -> Option<std::result::Result<JobRecord, String>> {
    let path = dir.join(JOB_FILE);
    if !path.is_file() {
        return None;
    }
    Some(
        millpose_core::io::read_json::<JobRecord>(&path)
            .map_err(|e| format!("unreadable record: {e}"))
            .and_then(|r| {
                millpose_core::io::check_format(r.format.as_deref(), files::JOB_RECORD_FORMAT)
                    .map(|()| r)
                    .map_err(|e| format!("{}: {e}", path.display()))
            }),
    )
}

fn with_report(dir: &Path, job: SweepJob, record: Option<JobRecord>) -> JobRow {
    let mut record = record;
    let mut report = None;
    if let Some(r) = &mut record
        && r.status == JobStatus::Ok
    {
        let path = dir.join(&job.id).join(r.report.as_deref().unwrap_or(files::REPORT_FILE));
        match millpose_core::io::read_json::<ReportDocument>(&path) {
            Ok(doc) => report = Some(doc),
            Err(e) => {
                r.status = JobStatus::Failed;
                r.error = Some(format!("its report is unreadable: {e}"));
            }
        }
    }
    JobRow { job, record, report }
}
