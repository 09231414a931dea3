//! `millpose sweep run-one`: one job of a plan, what a Slurm array task or a Ray task runs.

use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use millpose_core::io::sweep::{JOB_FILE, JobRecord, JobStatus, REPORT_FILE, SweepJob, digest};
use millpose_sim::scenario::{Scenario, ScenarioKind};

use crate::cmd::run::{RunArgs, check_duration, machine};

/// Run one job of a sweep: its scenario with its fields changed, into `OUT/<job id>/`.
///
/// PLAN is a plan's JSON lines (`sweep plan SWEEP.toml > plan.jsonl`) or the sweep file itself (planned
/// again: the same jobs). The job writes what `millpose run` writes (report.json, the streams as .mat
/// files, plots; the rerun recording only with `--recording`) and `job.json`: the job, `"status": "ok"` or
/// `"failed"` with the error, and its run time. The record is printed as one JSON line. A job already done
/// there is not run again (`--force` runs it anyway). Exit status: 0 when the job ran (or was done), 1 when
/// it failed (its record says why).
///
/// Example (a Slurm array over a plan of N jobs, `--array=0-(N-1)`):
///   millpose sweep run-one plan.jsonl --index $SLURM_ARRAY_TASK_ID --out results/
#[derive(clap::Args, Debug)]
pub struct RunOneArgs {
    /// The plan (JSON lines) or the sweep file.
    #[arg(value_name = "PLAN")]
    plan: PathBuf,

    /// The job's index in the plan, from 0.
    #[arg(long, value_name = "I", value_parser = crate::cmd::whole::<usize>(0))]
    index: usize,

    /// The sweep's output folder: the job writes `OUT/<job id>/`.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,

    /// Also write the job's rerun recording.
    #[arg(long)]
    recording: bool,

    /// Run the job even if `OUT/<job id>/` holds its finished record.
    #[arg(long)]
    force: bool,

    /// Threads rendering the camera's frames (default: the machine's cores; the results are the same).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u16).range(1..=16))]
    render_threads: Option<u16>,
}

pub fn run(args: &RunOneArgs) -> Result<()> {
    let jobs = super::read_plan(&args.plan)?;
    let Some(job) = jobs.get(args.index) else {
        bail!(
            "--index {}: {} has {} jobs (indices 0 to {})",
            args.index,
            args.plan.display(),
            jobs.len(),
            jobs.len() - 1
        );
    };
    let dir = args.out.join(&job.id);
    if !args.force
        && let Some(record) = finished(&dir)
        && record.job == *job
    {
        eprintln!("{} is done already ({}); --force runs it again", job.id, dir.join(JOB_FILE).display());
        return crate::output::line(&serde_json::to_string(&record)?);
    }
    let record = run_job(job, &dir, args.recording, args.render_threads)?;
    crate::output::line(&serde_json::to_string(&record)?)?;
    match record.status {
        JobStatus::Ok => Ok(()),
        JobStatus::Failed => bail!("{} failed: {}", job.id, record.error.as_deref().unwrap_or("")),
    }
}

/// The finished record in a job's folder: `job.json` saying `ok`, beside its report.
pub fn finished(dir: &Path) -> Option<JobRecord> {
    let record: JobRecord = millpose_core::io::read_json(&dir.join(JOB_FILE)).ok()?;
    (record.status == JobStatus::Ok && dir.join(REPORT_FILE).is_file()).then_some(record)
}

/// Runs `job` into `dir` and writes its record there, whatever happens to the run (an error, even a panic,
/// is the record's `error`). Fails only when the record cannot be written.
pub fn run_job(
    job: &SweepJob,
    dir: &Path,
    recording: bool,
    render_threads: Option<u16>,
) -> Result<JobRecord> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    // A record of an earlier try must not outlive this one's start.
    let record_path = dir.join(JOB_FILE);
    match std::fs::remove_file(&record_path) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e).with_context(|| format!("removing {}", record_path.display())),
    }
    let clock = std::time::Instant::now();
    let outcome =
        std::panic::catch_unwind(AssertUnwindSafe(|| machine_job(job, dir, recording, render_threads)));
    let error = match outcome {
        Ok(Ok(())) => None,
        Ok(Err(e)) => Some(format!("{e:#}")),
        Err(panic) => {
            let what = (panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "no message".to_string());
            Some(format!("the run panicked: {what} (a bug: please report it with this job's line)"))
        }
    };
    let status = if error.is_none() { JobStatus::Ok } else { JobStatus::Failed };
    let record = JobRecord::new(job.clone(), status, error, clock.elapsed().as_secs_f64());
    write_record(dir, &record)?;
    Ok(record)
}

/// Writes `job.json` whole or not at all (a killed job leaves no half record).
pub fn write_record(dir: &Path, record: &JobRecord) -> Result<()> {
    let path = dir.join(JOB_FILE);
    let partial = dir.join(format!("{JOB_FILE}.partial"));
    millpose_core::io::write_json(&partial, record)?;
    std::fs::rename(&partial, &path).with_context(|| format!("writing {}", path.display()))
}

fn machine_job(job: &SweepJob, dir: &Path, recording: bool, render_threads: Option<u16>) -> Result<()> {
    let args = RunArgs {
        scenario: PathBuf::from(&job.scenario),
        out: Some(dir.to_path_buf()),
        json: true,
        set: job.set.clone(),
        duration: job.duration_s,
        noise_free: false,
        method: job.methods.clone(),
        no_recording: !recording,
        whole_frames: false,
        rerun_connect: None,
        print_config: false,
        render_threads,
    };
    let scenario = Scenario::load_with(&args.scenario, &args.set)
        .with_context(|| format!("reading {} with --set {}", job.scenario, job.set.join(" --set ")))?;
    if let Some(planned) = &job.digest
        && *planned != digest(&scenario.resolved_toml(None)?)
    {
        bail!(
            "{}'s scenario is not what was planned: {} (or a file it names) has changed since; plan the sweep again",
            job.id,
            job.scenario
        );
    }
    if scenario.file.kind != ScenarioKind::Machining {
        bail!("{}: a sweep runs machining scenarios; this one is a {}", job.scenario, scenario.file.kind);
    }
    check_duration(&args, &scenario)?;
    machine(&args, scenario)?;
    Ok(())
}
