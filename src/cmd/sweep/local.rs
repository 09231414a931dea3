//! `millpose sweep run`: the local runner, N jobs side by side on this machine, each in its own process.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use millpose_core::io::sweep::{self as files, JOB_FILE, JobRecord, JobStatus, PLAN_FILE, SweepJob};

use super::run_one::{finished, write_record};

/// Run a sweep on this machine: plan it, run its jobs N at a time, collect the table.
///
/// Writes into DIR (default `sweeps/<sweep name>`): `plan.jsonl`, one folder per job (`job.json`, the
/// run's `report.json` and streams, `log.txt` with what the job printed), then what `sweep collect`
/// writes (`sweep.csv`, `sweep.parquet`, `summary.md`, `summary.json`, `plots/`). Each job runs in its own
/// process (`sweep run-one`), so one that fails, even by crashing, is recorded with its error and the others
/// go on. Run it again to resume: jobs already done are skipped, failed and missing ones run. A DIR that
/// holds another plan, or that another `sweep run` is running, is refused. Exit status: 0 when every job ran, 2 when the sweep
/// finished with failed jobs (the table and summary say which and why), 1 for an error.
///
/// Example: millpose sweep run scenarios/sweeps/m1-calibration.toml --jobs 2 --out sweeps/m1
#[derive(clap::Args, Debug)]
pub struct LocalArgs {
    /// The sweep file.
    #[arg(value_name = "SWEEP.toml")]
    sweep: PathBuf,

    /// Jobs side by side (each one process; default 1). The cores are shared out between them for
    /// rendering; the results are the same whatever the count.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = super::job_count())]
    jobs: usize,

    /// Output folder.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,

    /// Also write each job's rerun recording.
    #[arg(long)]
    recording: bool,

    /// Print the summary as one JSON document on stdout (`summary.json`) instead of the text.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &LocalArgs) -> Result<()> {
    let (sweep, jobs) = super::plan_file(&args.sweep)?;
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("sweeps").join(&sweep.file.name));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let _lock = Lock::take(&out)?;
    keep_plan(&out, &jobs)?;
    let todo: Vec<&SweepJob> =
        jobs.iter().filter(|j| finished(&out.join(&j.id)).is_none_or(|r| r.job != **j)).collect();
    let done = jobs.len() - todo.len();
    if done > 0 {
        eprintln!(
            "{done} of {} jobs are done already in {}: running the other {}",
            jobs.len(),
            out.display(),
            todo.len()
        );
    }
    let exe = std::env::current_exe().context("finding this program to run the jobs")?;
    let threads = super::threads_per_job(args.jobs);
    let progress = Progress::new(todo.len() as u64);
    let next = AtomicUsize::new(0);
    let failed = AtomicUsize::new(0);
    let plan_path = out.join(PLAN_FILE);
    let fault: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..args.jobs.min(todo.len()) {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(job) = todo.get(k) else { break };
                    match run_child(&exe, &plan_path, job, &out, threads, args.recording) {
                        Ok(record) => {
                            if record.status == JobStatus::Failed {
                                failed.fetch_add(1, Ordering::Relaxed);
                            }
                            progress.done(&record, failed.load(Ordering::Relaxed));
                        }
                        Err(e) => {
                            // The job's folder cannot be written: the sweep cannot go on there.
                            if let Ok(mut f) = fault.lock() {
                                f.get_or_insert(e);
                            }
                            next.store(todo.len(), Ordering::Relaxed);
                            break;
                        }
                    }
                }
            });
        }
    });
    progress.finish();
    if let Some(e) = fault.into_inner().ok().flatten() {
        return Err(e);
    }
    super::collect::collect_and_report(&out, args.json)
}

/// A sweep folder's lock: `DIR/sweep.lock`, locked by the operating system for as long as the runner lives
/// (a runner that is killed, even with SIGKILL, releases it), holding the runner's process id for the
/// message. Two runners in one folder would run the same jobs twice and write the same records. The file
/// stays; only the lock on it matters.
struct Lock {
    _file: std::fs::File,
}

impl Lock {
    fn take(dir: &Path) -> Result<Self> {
        use std::io::{Read as _, Seek as _, Write as _};
        let path = dir.join("sweep.lock");
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("opening {}", path.display()))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                bail!(
                    "{} is being run by another `sweep run` (process {}): wait for it to end",
                    dir.display(),
                    millpose_core::limits::shown(holder.trim())
                );
            }
            Err(std::fs::TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("locking {}", path.display()));
            }
        }
        file.set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| writeln!(file, "{}", std::process::id()))
            .with_context(|| format!("writing {}", path.display()))?;
        Ok(Self { _file: file })
    }
}

/// Writes the plan into the sweep's folder, or checks that the one there is the same (a resumed sweep).
fn keep_plan(out: &Path, jobs: &[SweepJob]) -> Result<()> {
    let path = out.join(PLAN_FILE);
    let text = files::plan_lines(jobs)?;
    if path.exists() {
        let old = millpose_core::limits::read_text_capped(&path, millpose_core::limits::MAX_JSON_FILE_BYTES)?;
        let old_jobs = files::parse_plan(&old, &path.display().to_string())?;
        if old_jobs != jobs {
            let differ = (old_jobs.iter().zip(jobs))
                .position(|(a, b)| a != b)
                .unwrap_or(old_jobs.len().min(jobs.len()));
            bail!(
                "{} holds another plan ({} jobs; this sweep plans {}, and they differ from job {differ} on): \
                 use another --out, or delete the folder to start again",
                path.display(),
                old_jobs.len(),
                jobs.len()
            );
        }
        return Ok(());
    }
    let partial = out.join(format!("{PLAN_FILE}.partial"));
    std::fs::write(&partial, text).with_context(|| format!("writing {}", partial.display()))?;
    std::fs::rename(&partial, &path).with_context(|| format!("writing {}", path.display()))
}

/// Runs one job as a child process (`sweep run-one`), its output into the job's `log.txt`; a child that
/// leaves no record (it crashed, or was killed) is recorded as failed with its exit status.
fn run_child(
    exe: &Path,
    plan: &Path,
    job: &SweepJob,
    out: &Path,
    threads: u16,
    recording: bool,
) -> Result<JobRecord> {
    let dir = out.join(&job.id);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let log_path = dir.join("log.txt");
    let log = std::fs::File::create(&log_path).with_context(|| format!("creating {}", log_path.display()))?;
    let clock = std::time::Instant::now();
    let mut command = Command::new(exe);
    command
        .args(["sweep", "run-one"])
        .arg(plan)
        .arg("--index")
        .arg(job.index.to_string())
        .arg("--out")
        .arg(out)
        .arg("--force")
        .arg("--render-threads")
        .arg(threads.to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(log);
    // Mesa's CPU rasteriser starts a thread per core in every process unless told otherwise: N jobs would
    // each start one per core. Each job gets its share (the images are the same whatever the count).
    if std::env::var_os("LP_NUM_THREADS").is_none() {
        command.env("LP_NUM_THREADS", threads.to_string());
    }
    if recording {
        command.arg("--recording");
    }
    let status = command.status().with_context(|| format!("starting {} for {}", exe.display(), job.id))?;
    let record: Option<JobRecord> = millpose_core::io::read_json(&dir.join(JOB_FILE)).ok();
    match record {
        Some(record) if record.job == *job => Ok(record),
        _ => {
            let tail = log_tail(&log_path);
            let error = format!(
                "the job's process ended ({status}) without a record; the end of {}:\n{tail}",
                log_path.display()
            );
            let record =
                JobRecord::new(job.clone(), JobStatus::Failed, Some(error), clock.elapsed().as_secs_f64());
            write_record(&dir, &record)?;
            Ok(record)
        }
    }
}

/// The last lines of a log, for an error message.
fn log_tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    millpose_core::limits::capped(&lines[lines.len().saturating_sub(5)..].join("\n"))
}

/// Progress of the jobs: a bar on a terminal, else a line per finished job on stderr.
struct Progress {
    bar: Option<ProgressBar>,
    total: u64,
    count: AtomicUsize,
}

impl Progress {
    fn new(total: u64) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            if let Ok(style) =
                ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} jobs, eta {eta} {msg}")
            {
                bar.set_style(style.progress_chars("=> "));
            }
            bar
        });
        Self { bar, total, count: AtomicUsize::new(0) }
    }

    fn done(&self, record: &JobRecord, failed: usize) {
        let k = self.count.fetch_add(1, Ordering::Relaxed) + 1;
        let failures = if failed > 0 { format!(", {failed} failed") } else { String::new() };
        match &self.bar {
            Some(bar) => {
                bar.set_message(format!("({} {}{failures})", record.job.id, record.status.name()));
                bar.inc(1);
            }
            None => eprintln!(
                "{} {} in {:.1} s ({k}/{}{failures})",
                record.job.id,
                record.status.name(),
                record.run_time_s,
                self.total
            ),
        }
        if let Some(error) = &record.error {
            let line = format!("  {} failed: {}", record.job.id, millpose_core::limits::capped(error));
            match &self.bar {
                Some(bar) => bar.println(line),
                None => eprintln!("{line}"),
            }
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}
