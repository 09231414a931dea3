//! `millpose evaluate`: the paper's protocol on recorded data.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use millpose_core::correct::{MethodName, MethodOptions};
use millpose_core::dataset::{self, FileKind, Process};
use millpose_core::eval::{CrossValidationConfig, PAPER_TRAIN_FRACTIONS};

use crate::cmd::{named, whole};
use crate::progress::TerminalProgress;
use crate::report::{self, evaluate_recording};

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
/// The splits train side by side; SNFIR's splits share the cores for its normal equations
/// (MILLPOSE_THREADS=N caps the threads; results are the same bits on any number of them).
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
    /// (improved), lstm (the paper's LSTM, trained with candle; the slowest to train).
    #[arg(long, value_name = "LIST", value_parser = named::<MethodName>(), value_delimiter = ',',
          default_values_t = MethodName::DEFAULT.to_vec())]
    method: Vec<MethodName>,

    /// LSTM state size (the paper: 10 for fixed orientation, 20 for changing orientation).
    #[arg(long, value_name = "N", allow_negative_numbers = true, value_parser = whole::<usize>(1),
          default_value_t = MethodOptions::default().lstm_state)]
    lstm_state: usize,

    /// LSTM training iterations (Adam steps on mini-batches of 128 windows of 32 samples).
    #[arg(long, value_name = "N", allow_negative_numbers = true, value_parser = whole::<usize>(1),
          default_value_t = MethodOptions::default().lstm_iterations)]
    lstm_iterations: usize,

    /// Seed of the LSTM's initialisation, mini-batches and input noise (same seed, same model).
    #[arg(long, value_name = "N", allow_negative_numbers = true, value_parser = whole::<u64>(0),
          default_value_t = MethodOptions::default().seed)]
    seed: u64,

    /// Training fractions of the time-series cross validation, comma separated, each in (0, 1).
    #[arg(long, value_name = "LIST", value_delimiter = ',', allow_negative_numbers = true,
          default_values_t = PAPER_TRAIN_FRACTIONS.to_vec())]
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

pub fn run(args: &EvaluateArgs) -> Result<()> {
    if !args.dataset.is_dir() {
        bail!("--dataset {}: no such folder", args.dataset.display());
    }
    let processes = select_processes(args)?;
    for (i, method) in args.method.iter().enumerate() {
        if args.method[..i].contains(method) {
            bail!("--method: {} is given twice", method.name());
        }
    }
    let options =
        MethodOptions { lstm_state: args.lstm_state, lstm_iterations: args.lstm_iterations, seed: args.seed };
    let methods =
        args.method.iter().map(|name| name.build(&options)).collect::<millpose_core::Result<Vec<_>>>()?;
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
        crate::output::line(&millpose_core::io::to_json(&report::document(&reports))?)?;
    } else {
        crate::output::stdout(&report::table::render(&reports, &args.train_fractions))?;
    }
    Ok(())
}

fn select_processes(args: &EvaluateArgs) -> Result<Vec<Process>> {
    if args.process.iter().any(|p| p == "all") {
        let present: Vec<Process> = Process::ALL
            .iter()
            .copied()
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
    let chosen = args.process.iter().map(|name| Process::from_name(name)).collect::<Result<Vec<_>, _>>()?;
    for (i, process) in chosen.iter().enumerate() {
        if chosen[..i].contains(process) {
            bail!("--process: {} is given twice", process.name());
        }
    }
    Ok(chosen)
}
