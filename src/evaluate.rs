//! `millpose evaluate`: the paper's protocol on recorded data.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use millpose_core::correct::{Corrector, Method};
use millpose_core::dataset::{self, FileKind, Process};
use millpose_core::eval::{self, CrossValidationConfig, MethodResult};
use millpose_core::recording::Recording;

use crate::progress::TerminalProgress;
use crate::report;

/// Evaluate correction methods on recorded data with the paper's protocol.
///
/// For each process, reads DIR/`Camera_LM_Milling_<s>.mat`, `Ground_Truth_Milling_<s>.mat` and
/// `Torques_Milling_<s>.mat` (the paper's public dataset layout), trains each
/// method on the first 30 %, 50 % and 70 % of the rows, validates on the rest, and prints the averages like
/// the paper's Tables 7-12, with the paper's figures beside ours.
///
/// E_T and E_R are the paper's metric: the norm of the per-axis mean absolute position (mm) and angle
/// (deg) errors; "std" the norm of the per-axis standard deviations. p95 and max are per-sample Euclidean
/// position errors, which the paper's metric hides.
///
/// Example: millpose evaluate --dataset ../shared/dataset --process all --method lm,ekf,snfir --json
#[derive(clap::Args, Debug)]
pub struct EvaluateArgs {
    /// Folder holding the .mat files.
    #[arg(long, value_name = "DIR")]
    dataset: PathBuf,

    /// Processes, comma separated, or `all` for every process whose three files are in DIR.
    /// Names: milling-1, milling-2, hole-milling, milling-roll, milling-yaw, milling-pitch.
    #[arg(long, value_name = "NAME|all", default_value = "all", value_delimiter = ',')]
    process: Vec<String>,

    /// Methods, comma separated: lm (uncorrected), ekf, snfir-paper (the paper's SNFIR exactly), snfir
    /// (improved), lstm (the paper's LSTM, trained with candle: about 15 s per split here).
    #[arg(long, value_name = "LIST", default_value = "lm,ekf,snfir-paper,snfir,lstm", value_delimiter = ',')]
    method: Vec<String>,

    /// LSTM state size (the paper: 10 for fixed orientation, 20 for changing orientation).
    #[arg(long, value_name = "N", default_value_t = crate::methods::MethodOptions::default().lstm_state)]
    lstm_state: usize,

    /// LSTM training iterations (Adam steps on mini-batches of 128 windows of 32 samples).
    #[arg(long, value_name = "N", default_value_t = crate::methods::MethodOptions::default().lstm_iterations)]
    lstm_iterations: usize,

    /// Seed of the LSTM's initialisation, mini-batches and input noise (same seed, same model).
    #[arg(long, value_name = "N", default_value_t = crate::methods::MethodOptions::default().seed)]
    seed: u64,

    /// Training fractions of the time-series cross validation, comma separated, each in (0, 1).
    #[arg(long, value_name = "LIST", default_value = "0.3,0.5,0.7", value_delimiter = ',')]
    train_fractions: Vec<f64>,

    /// Print one JSON document on stdout instead of the table.
    #[arg(long)]
    json: bool,

    /// Write PNG plots (trajectories against ground truth, orientation errors) into this folder.
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,

    /// Write every trained model (one per method and split) into this folder.
    #[arg(long, value_name = "DIR")]
    save_models: Option<PathBuf>,
}

/// The results of one process.
pub struct ProcessReport {
    /// Process name.
    pub process: String,
    /// The recording (for plots).
    pub recording: Recording,
    /// One result per method, in the order asked.
    pub methods: Vec<MethodResult>,
}

pub fn run(args: &EvaluateArgs) -> Result<()> {
    if !args.dataset.is_dir() {
        bail!("--dataset {}: no such folder", args.dataset.display());
    }
    let processes = select_processes(args)?;
    let options = crate::methods::MethodOptions {
        lstm_state: args.lstm_state,
        lstm_iterations: args.lstm_iterations,
        seed: args.seed,
    };
    let methods =
        args.method.iter().map(|name| crate::methods::method(name, &options)).collect::<Result<Vec<_>>>()?;
    let cv = CrossValidationConfig { train_fractions: args.train_fractions.clone() };
    let progress = TerminalProgress::new((processes.len() * methods.len()) as u64);
    if let Some(dir) = &args.save_models {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut reports = Vec::with_capacity(processes.len());
    for process in processes {
        let recording = dataset::load_process(&args.dataset, process)
            .with_context(|| format!("loading {} from {}", process.name(), args.dataset.display()))?;
        let report = evaluate_recording(
            process.name(),
            recording,
            &methods,
            &cv,
            &progress,
            args.save_models.as_deref(),
            !args.json,
        )?;
        reports.push(report);
    }
    progress.finish();
    if let Some(dir) = &args.plots {
        let written = report::plots::write_all(dir, &reports)?;
        if !args.json {
            eprintln!("wrote {} plots to {}", written.len(), dir.display());
        }
    }
    if args.json {
        crate::output::line(&serde_json::to_string_pretty(&report::json::document(&reports))?)?;
    } else {
        crate::output::stdout(&report::table::render(&reports, &args.train_fractions))?;
    }
    Ok(())
}

/// Trains and validates every method on one recording (saving each trained model into `save_models` if
/// given, naming the files on stderr when `announce`).
pub fn evaluate_recording(
    name: &str,
    recording: Recording,
    methods: &[Box<dyn Method>],
    cv: &CrossValidationConfig,
    progress: &TerminalProgress,
    save_models: Option<&Path>,
    announce: bool,
) -> Result<ProcessReport> {
    let mut results = Vec::with_capacity(methods.len());
    for method in methods {
        progress.job(format!("{name} {}", method.name()));
        let mut save = |fraction: f64, corrector: &dyn Corrector| -> millpose_core::Result<()> {
            if let Some(dir) = save_models {
                let stem = format!("{name}_{}_train{:02.0}", method.name(), fraction * 100.0);
                for path in corrector.save(dir, &stem)? {
                    if announce {
                        eprintln!("wrote {}", path.display());
                    }
                }
            }
            Ok(())
        };
        let result = eval::evaluate_with(&recording, method.as_ref(), cv, progress, &mut save)
            .with_context(|| format!("evaluating {} on {name}", method.name()))?;
        progress.job_done();
        results.push(result);
    }
    Ok(ProcessReport { process: name.to_string(), recording, methods: results })
}

fn select_processes(args: &EvaluateArgs) -> Result<Vec<Process>> {
    if args.process.iter().any(|p| p == "all") {
        let present: Vec<Process> = Process::ALL
            .into_iter()
            .filter(|p| {
                [FileKind::CameraLm, FileKind::GroundTruth, FileKind::Torques]
                    .iter()
                    .all(|k| k.path(&args.dataset, p.suffix()).is_file())
            })
            .collect();
        if present.is_empty() {
            bail!(
                "--dataset {}: no process has its three files there (expected e.g. {})",
                args.dataset.display(),
                FileKind::CameraLm.path(&args.dataset, "1").display()
            );
        }
        return Ok(present);
    }
    args.process.iter().map(|name| Process::from_name(name).map_err(Into::into)).collect()
}
