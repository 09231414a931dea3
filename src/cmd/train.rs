//! `millpose train`: a correction trained on a recording, written for `track`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use serde::Serialize;

use millpose_core::correct::model_file::{self, TrainedOn};
use millpose_core::correct::{MethodName, MethodOptions};
use millpose_core::dataset::{self, Process};

use crate::cmd::{named, whole};
use crate::progress::TerminalProgress;

/// Train a correction on a dataset (the public one, or `export`'s) and write it for `track`.
///
/// Trains METHOD on the first F of the process's rows (all of them by default) and writes MODEL, a
/// manifest with the method, the input layout the model expects (the LM pose in mm and deg, then tau1..6
/// in N m, stepped every 0.1 s) and what it was trained on, beside the method's own files: SNFIR's sparse
/// coefficients per output as the paper's Tables 13-18 list them (`<stem>.snfir.toml`), the LSTM's
/// description and weights (`<stem>.lstm.toml`, `<stem>.safetensors`), the EKF's matrices (`<stem>.ekf.toml`).
///
/// SNFIR sums its normal equations on every core (MILLPOSE_THREADS=N caps the threads; the model is the
/// same bits on any number of them).
///
/// Example: millpose train --dataset runs/m1-export --process milling-1 --method snfir-paper --out models/m1.model.toml
#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// Folder holding the process's three .mat files.
    #[arg(long, value_name = "DIR")]
    pub dataset: PathBuf,
    /// The process.
    #[arg(long, value_name = "NAME", value_parser = named::<Process>())]
    pub process: Process,
    /// The method: snfir-paper (the paper's SNFIR), snfir (improved), lstm, ekf.
    #[arg(long, value_name = "METHOD", value_parser = named::<MethodName>())]
    pub method: MethodName,
    /// The model manifest to write (the method's files go beside it).
    #[arg(long, value_name = "MODEL")]
    pub out: PathBuf,
    /// Train on the first F of the rows, in (0, 1].
    #[arg(long, value_name = "F", default_value_t = 1.0, allow_negative_numbers = true)]
    pub train_fraction: f64,
    /// LSTM state size.
    #[arg(long, value_name = "N", value_parser = whole::<usize>(1), default_value_t = MethodOptions::default().lstm_state)]
    pub lstm_state: usize,
    /// LSTM training iterations.
    #[arg(long, value_name = "N", value_parser = whole::<usize>(1), default_value_t = MethodOptions::default().lstm_iterations)]
    pub lstm_iterations: usize,
    /// Seed of the LSTM's training.
    #[arg(long, value_name = "N", value_parser = whole::<u64>(0), default_value_t = MethodOptions::default().seed)]
    pub seed: u64,
    /// Print what was written as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct TrainDocument {
    format: &'static str,
    method: String,
    model: String,
    files: Vec<String>,
    rows: usize,
    train_s: f64,
}

/// The rows' period: `export`'s (its export.json in the folder says the rate it sampled at), else the
/// dataset's 10 Hz.
fn sample_period_s(args: &TrainArgs) -> Result<f64> {
    let path = args.dataset.join("export.json");
    if !path.is_file() {
        return Ok(millpose_core::recording::DATASET_SAMPLE_PERIOD_SECS);
    }
    let doc: serde_json::Value = millpose_core::io::read_json(&path)?;
    match doc["stats"]["period_s"].as_f64() {
        Some(p) if p.is_finite() && p > 0.0 => Ok(p),
        _ => bail!("{}: no stats.period_s, the period its rows were sampled at", path.display()),
    }
}

pub fn run(args: &TrainArgs) -> Result<()> {
    if !(args.train_fraction > 0.0 && args.train_fraction <= 1.0) {
        bail!("--train-fraction {}: must be in (0, 1]", args.train_fraction);
    }
    if args.method == MethodName::Lm {
        bail!("--method lm has nothing to train: track without --model gives the LM pose");
    }
    let recording = dataset::load_process(&args.dataset, args.process)
        .with_context(|| format!("reading {} from {}", args.process.name(), args.dataset.display()))?;
    let rows = ((recording.len() as f64) * args.train_fraction).floor() as usize;
    let options =
        MethodOptions { lstm_state: args.lstm_state, lstm_iterations: args.lstm_iterations, seed: args.seed };
    let method = args.method.build(&options)?;
    if rows < method.min_training_rows() {
        bail!(
            "{} needs at least {} training rows; {} of {} rows is {rows}",
            args.method.name(),
            method.min_training_rows(),
            args.train_fraction,
            recording.len()
        );
    }
    let progress = TerminalProgress::new(1);
    progress.job(format!("training {} on {rows} rows", args.method.name()));
    let clock = std::time::Instant::now();
    let pool = millpose_core::eval::kernel_pool(method.as_ref(), 1)?;
    let corrector = pool.install(|| method.train(&recording.samples[..rows], &progress))?;
    let train_s = clock.elapsed().as_secs_f64();
    progress.job_done();
    progress.finish();
    let trained_on = TrainedOn {
        dataset: args.dataset.display().to_string(),
        process: args.process.name().to_string(),
        rows,
        first_row: 0,
    };
    let files =
        model_file::save(&args.out, args.method, corrector.as_ref(), sample_period_s(args)?, trained_on)?;
    let document = TrainDocument {
        format: "millpose-train/1",
        method: args.method.name().to_string(),
        model: args.out.display().to_string(),
        files: files.iter().map(|p| p.display().to_string()).collect(),
        rows,
        train_s,
    };
    if args.json {
        return crate::output::line(&serde_json::to_string(&document)?);
    }
    crate::output::stdout(&format!(
        "trained {} on {rows} rows in {train_s:.2} s: {}\n",
        document.method,
        document.files.join(", ")
    ))
}
