//! `millpose export`: a recording as the paper's dataset, synchronised the way its 10 Hz data is.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use serde::Serialize;

use millpose_core::dataset::{self, Process};
use millpose_core::io::mcap_recording;
use millpose_core::live::export::{ExportStats, synchronise_recorded};

use crate::cmd::named;

/// Export a recording as the dataset's three .mat files, synchronised at a fixed rate.
///
/// Samples are taken on the host clock at the multiples of 1/RATE from the first by which every stream has
/// delivered to the last before one ends; each takes the latest LM pose (of the latest frame that gave one),
/// robot message and valid tracker measurement received by then (1 ms tolerance): what a live sampler takes
/// (and how `run` takes the LM pose). A stream older than one period is stale; such rows (and held LM poses) are kept,
/// counted and reported, or left out with --drop-stale. `evaluate` and `train` read the files
/// (`--dataset DIR --process NAME`); DIR/export.json holds the counts.
///
/// Example: millpose export m1.mcap --out runs/m1-export && millpose evaluate --dataset runs/m1-export --process milling-1
#[derive(clap::Args, Debug)]
pub struct ExportArgs {
    /// The recording (`record` or `track --record` wrote it; one cut short is read to its last chunk).
    #[arg(value_name = "REC.mcap")]
    pub recording: PathBuf,
    /// Output folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Samples per second.
    #[arg(long, value_name = "HZ", default_value_t = 10.0, allow_negative_numbers = true)]
    pub rate: f64,
    /// The process the files are named for (the dataset's layout names files by process).
    #[arg(long, value_name = "NAME", value_parser = named::<Process>(), default_value = "milling-1")]
    pub process: Process,
    /// Leave out the rows where a stream is stale or the LM pose is held.
    #[arg(long)]
    pub drop_stale: bool,
    /// Print the counts as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct ExportDocument {
    format: &'static str,
    recording: String,
    process: String,
    files: Vec<String>,
    truncated: Option<String>,
    stats: ExportStats,
}

pub fn run(args: &ExportArgs) -> Result<()> {
    if !(args.rate.is_finite() && args.rate > 0.0 && args.rate <= 1000.0) {
        bail!("--rate {}: must be a positive number of samples per second, at most 1000", args.rate);
    }
    let name = args.recording.display().to_string();
    if !args.recording.is_file() {
        bail!("{name}: no such recording");
    }
    let streams = mcap_recording::read_streams(&args.recording, &name)?;
    let truncated = streams.truncated.clone();
    let (recording, stats) = synchronise_recorded(
        &name,
        &streams.lm,
        &streams.robot,
        &streams.tracker,
        1.0 / args.rate,
        args.drop_stale,
    )?;
    let written = dataset::write_suffix(&args.out, args.process.suffix(), &recording)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let document = ExportDocument {
        format: "millpose-export/1",
        recording: name,
        process: args.process.name().to_string(),
        files: written.iter().map(|p| p.display().to_string()).collect(),
        truncated,
        stats,
    };
    millpose_core::io::write_json(&args.out.join("export.json"), &document)?;
    if args.json {
        return crate::output::line(&serde_json::to_string(&document)?);
    }
    let s = &document.stats;
    let mut text = format!(
        "{} rows at {} Hz from {:.3} s into {}: {} frames ({} with a pose), {} robot messages, {} tracker measurements ({} invalid)\n\
         held LM poses {}, stale robot {}, stale tracker {}, rows left out {}\n",
        s.rows,
        args.rate,
        s.first_sample_s,
        args.out.display(),
        s.frames,
        s.frames_with_pose,
        s.robot_messages,
        s.tracker_measurements,
        s.tracker_invalid,
        s.held_lm,
        s.stale_robot,
        s.stale_tracker,
        s.dropped_rows
    );
    if let Some(t) = &document.truncated {
        text.push_str(&format!("the recording ends early (read to its last whole chunk): {t}\n"));
    }
    crate::output::stdout(&text)
}
