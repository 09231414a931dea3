//! `millpose sweep`: many drawn cells of one study, planned from a `SWEEP.toml`, run locally side by side or
//! as a cluster's tasks (a Slurm array, Ray through `scripts/sweep_ray.py`), collected into one table.

mod collect;
mod local;
mod parquet;
mod plots;
mod run_one;
mod summary;
mod table;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use millpose_core::io::sweep::{self as files, SweepJob};
use millpose_sim::sweep::{self, Sweep};

use crate::cmd::whole;

/// Sweeps: one study over many cells (drawn calibration errors, camera distances, targets, process
/// parameters, seeds), each cell a scenario run.
///
/// A `SWEEP.toml` names a base scenario, the fields to vary (lists, ranges `{ from, to, steps }`,
/// distributions `{ uniform = [a, b] }` or `{ log_uniform = [a, b] }`), how to choose the points (`grid`,
/// `random`, `latin`), the seeds, fields set alike in every job (`[set]`), the methods and the seconds
/// machined; `docs/sweeps.md` and `scenarios/sweeps/` have examples.
///
/// The steps: `sweep plan` prints the jobs (JSON lines); `sweep run-one` runs one job (what a Slurm array
/// task or a Ray task calls); `sweep collect` merges the jobs' reports into one table (CSV and Parquet), a
/// summary and plots. `sweep run` does all three on this machine, N jobs at a time, and skips the jobs a
/// previous `sweep run` finished (resumable). A failed job leaves its error in the table and the sweep goes
/// on.
///
/// Example: millpose sweep run scenarios/sweeps/m1-calibration.toml --jobs 2
#[derive(clap::Args, Debug)]
pub struct SweepArgs {
    #[command(subcommand)]
    command: SweepCommand,
}

#[derive(clap::Subcommand, Debug)]
enum SweepCommand {
    Plan(PlanArgs),
    RunOne(run_one::RunOneArgs),
    Run(local::LocalArgs),
    Collect(collect::CollectArgs),
}

/// Print the jobs of a sweep, one JSON line each: `{"id", "index", "sweep", "scenario", "overrides",
/// "seed", "duration_s", "methods", "set", "digest"}`.
///
/// Every job is checked as it will run (its scenario loaded with its fields changed), so a bad value is an
/// error now, naming the job, and not hours later. `set` is the same job as `millpose run SCENARIO --set
/// ...` arguments; `digest` identifies the job's resolved scenario, which `run-one` checks. Save the lines
/// (`> plan.jsonl`) for `sweep run-one`.
///
/// Example: millpose sweep plan scenarios/sweeps/m1-calibration.toml > plan.jsonl
#[derive(clap::Args, Debug)]
struct PlanArgs {
    /// The sweep file.
    #[arg(value_name = "SWEEP.toml")]
    sweep: PathBuf,

    /// Print only the number of jobs.
    #[arg(long)]
    count: bool,
}

pub fn run(args: &SweepArgs) -> Result<()> {
    match &args.command {
        SweepCommand::Plan(a) => {
            let (_, jobs) = plan_file(&a.sweep)?;
            if a.count {
                return crate::output::line(&jobs.len().to_string());
            }
            crate::output::stdout(&files::plan_lines(&jobs)?)
        }
        SweepCommand::RunOne(a) => run_one::run(a),
        SweepCommand::Run(a) => local::run(a),
        SweepCommand::Collect(a) => collect::run(a),
    }
}

/// Reads and plans a sweep file.
fn plan_file(path: &Path) -> Result<(Sweep, Vec<SweepJob>)> {
    let sweep = Sweep::load(path).with_context(|| format!("reading {}", path.display()))?;
    let jobs = sweep::plan(&sweep).with_context(|| format!("planning {}", path.display()))?;
    Ok((sweep, jobs))
}

/// The jobs of PLAN: a plan's JSON lines, or a sweep file (`.toml`), planned anew (the same jobs).
fn read_plan(path: &Path) -> Result<Vec<SweepJob>> {
    if path.extension().is_some_and(|e| e == "toml") {
        return Ok(plan_file(path)?.1);
    }
    let text = millpose_core::limits::read_text_capped(path, millpose_core::limits::MAX_JSON_FILE_BYTES)?;
    let jobs = files::parse_plan(&text, &path.display().to_string())?;
    if jobs.is_empty() {
        anyhow::bail!("{}: the plan has no jobs", path.display());
    }
    Ok(jobs)
}

/// The `--render-threads` default of a job when `jobs` run side by side: the cores shared out.
fn threads_per_job(jobs: usize) -> u16 {
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    (cores / jobs.max(1)).clamp(1, 16) as u16
}

/// A clap parser for `--jobs`: a whole number from 1 to 256.
fn job_count() -> impl clap::builder::TypedValueParser<Value = usize> {
    use clap::builder::TypedValueParser as _;
    whole::<usize>(1)
        .try_map(|n: usize| if n <= 256 { Ok(n) } else { Err(format!("{n} jobs at once: at most 256")) })
}
