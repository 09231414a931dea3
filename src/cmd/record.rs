//! `millpose record`: every message of a cell's devices into an MCAP recording, with the LM pose live.

use std::path::PathBuf;

use anyhow::{Context, Result};
use serde::Serialize;

use millpose_core::io::mcap_recording::{McapRecorder, TopicCounts};
use millpose_core::pipeline::{PipelineConfig, PosePipeline};

use crate::live::{Inputs, Pacer, Uris, calibration_for, with_inputs};

/// Record a machining run: camera frames, robot torques and joint angles, tracker poses, the LM pose.
///
/// Every message goes into an MCAP file (zstd chunks; JSON messages with JSON schemas, so Foxglove and
/// the PyPI `mcap` reader open it) with its device sequence number, device timestamp and host receive
/// time. Each frame is detected and solved as it arrives (the LM pose through the calibrated chain, topic
/// `/pose/lm`). A crash or a kill leaves a file that `export` reads up to its last whole chunk (about a
/// megabyte, a few frames).
///
/// Sources (see docs/live.md and docs/wire.md): camera `folder:DIR` (frames and frames.csv; `?follow` for a
/// folder still being written), `genicam:NAME` (a GenICam camera, with `--features genicam`), `mcap:FILE`,
/// `twin:SCENARIO`; robot `mat:PATH` (the dataset's torques), `rsi:BIND:PORT` (KUKA RSI), `kvp:HOST[:PORT]`
/// (KukaVarProxy), `mcap:FILE`, `twin:SCENARIO`; tracker `csv:FILE`, `tcp:HOST:PORT` (a tracker bridge),
/// `mcap:FILE`, `twin:SCENARIO`. Twin sources simulate the scenario's cell in process; `millpose serve`
/// puts it on the wire.
///
/// Example: millpose record --camera twin:scenarios/milling-1.toml --robot twin:scenarios/milling-1.toml
///          --tracker twin:scenarios/milling-1.toml --duration 30 --out m1.mcap
#[derive(clap::Args, Debug)]
pub struct RecordArgs {
    /// Camera source URI.
    #[arg(long, value_name = "URI")]
    pub camera: String,
    /// Robot source URI.
    #[arg(long, value_name = "URI")]
    pub robot: String,
    /// Tracker source URI (without one, the recording has no truth and cannot train a correction).
    #[arg(long, value_name = "URI")]
    pub tracker: Option<String>,
    /// calibration.toml (`run` writes one; a twin camera's own is used when absent, an mcap camera's
    /// recording's).
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
    /// The recording to write.
    #[arg(long, value_name = "REC.mcap")]
    pub out: PathBuf,
    /// Record only this many seconds (host time from the first frame).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Pace a replay by its timestamps (as the devices would deliver); otherwise as fast as possible.
    #[arg(long)]
    pub realtime: bool,

    /// Search every camera frame whole for markers, not around the target's last projection first (the
    /// same poses, bit for bit, while the target stays in view; slower: for comparison and diagnosis).
    #[arg(long)]
    pub whole_frames: bool,

    /// Keep markers from frame to frame: look again for the markers the frame before used and this frame's
    /// search missed, where this frame's pose puts them, and use those whose bits read their ids there
    /// (oblique markers, which the search finds in some frames only; docs/vision.md).
    #[arg(long)]
    pub keep_markers: bool,
    /// Threads that render a twin camera's frames.
    #[arg(long, value_name = "N", default_value_t = 2, value_parser = clap::value_parser!(u16).range(1..=16))]
    pub render_threads: u16,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// What `record` says at the end.
#[derive(Debug, Serialize)]
struct RecordSummary {
    format: &'static str,
    recording: String,
    messages: TopicCounts,
    frames_with_pose: u64,
    /// What each source's link to its device counted (network and followed sources).
    links: Vec<millpose_core::sources::LinkReport>,
    first_s: Option<f64>,
    last_s: Option<f64>,
    wall_s: f64,
}

pub fn run(args: &RecordArgs) -> Result<()> {
    let mut uris = Uris::parse(&args.camera, &args.robot, args.tracker.as_deref())?;
    uris.size_camera_from(args.calibration.as_deref())?;
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        anyhow::bail!("--duration {d}: must be a positive number of seconds");
    }
    let clock = std::time::Instant::now();
    let summary = with_inputs(&uris, args.duration, usize::from(args.render_threads), |inputs| {
        record(args, &uris, inputs)
    })?;
    let summary = RecordSummary { wall_s: clock.elapsed().as_secs_f64(), ..summary };
    if args.json {
        crate::output::line(&serde_json::to_string(&summary)?)
    } else {
        let m = &summary.messages;
        crate::output::stdout(&format!(
            "recorded {}: {} frames ({} with a pose), {} robot messages, {} tracker measurements, {:.1} s of host time in {:.1} s\n",
            summary.recording,
            m.images,
            summary.frames_with_pose,
            m.robot,
            m.tracker,
            summary.last_s.zip(summary.first_s).map_or(0.0, |(l, f)| l - f),
            summary.wall_s
        ))?;
        crate::output::stdout(&crate::live::links_text(&summary.links))
    }
}

fn record(args: &RecordArgs, uris: &Uris, inputs: Inputs<'_>) -> Result<RecordSummary> {
    let Inputs { camera, robot, mut tracker, twin_calibration } = inputs;
    let (calibration, text) = calibration_for(args.calibration.as_deref(), uris, twin_calibration.as_ref())?;
    let mut recorder =
        McapRecorder::create(&args.out, &text).with_context(|| format!("creating {}", args.out.display()))?;
    let mut pipeline = PosePipeline::new(
        calibration.clone(),
        &PipelineConfig { keep_markers: args.keep_markers, ..PipelineConfig::searching(args.whole_frames) },
    );
    let mut pacer = Pacer::new(args.realtime);
    let mut next_robot = robot.next_state()?;
    let mut next_tracker = match tracker.as_mut() {
        Some(t) => t.next_measurement()?,
        None => None,
    };
    let (mut first, mut last) = (None::<f64>, None::<f64>);
    let mut with_pose = 0;
    let progress = crate::progress::TerminalProgress::new(1);
    let mut frames = 0u64;
    while let Some(frame) = camera.next_frame()? {
        let t0 = *first.get_or_insert(frame.time_s);
        if args.duration.is_some_and(|d| frame.time_s - t0 > d) {
            break;
        }
        pipeline.check_frame(&frame).map_err(|e| anyhow::anyhow!("{}: {e}", uris.camera))?;
        while let Some(state) = next_robot.filter(|s| s.time_s <= frame.time_s) {
            recorder.robot(&state)?;
            next_robot = robot.next_state()?;
        }
        if let Some(t) = tracker.as_mut() {
            while let Some(m) = next_tracker.filter(|m| m.time_s <= frame.time_s) {
                recorder.tracker(&m)?;
                next_tracker = t.next_measurement()?;
            }
        }
        pacer.wait(frame.time_s);
        recorder.frame(&frame)?;
        let estimate = pipeline.process(&frame);
        with_pose += u64::from(estimate.fb_from_tool.is_some());
        recorder.lm(&frame, &estimate)?;
        last = Some(frame.time_s);
        frames += 1;
        if frames % 10 == 1 {
            progress.job(format!("recording: {frames} frames, {:.1} s", frame.time_s - t0));
        }
    }
    progress.finish();
    // The robot's and the tracker's messages up to the last frame's period are part of the run.
    let end = last.map_or(f64::NEG_INFINITY, |l| l + 0.1);
    while let Some(state) = next_robot.filter(|s| s.time_s <= end) {
        recorder.robot(&state)?;
        next_robot = robot.next_state()?;
    }
    if let Some(t) = tracker.as_mut() {
        while let Some(m) = next_tracker.filter(|m| m.time_s <= end) {
            recorder.tracker(&m)?;
            next_tracker = t.next_measurement()?;
        }
    }
    let messages = recorder.finish()?;
    let links = [camera.link_report(), robot.link_report(), tracker.as_ref().and_then(|t| t.link_report())];
    Ok(RecordSummary {
        format: "millpose-record-summary/1",
        recording: args.out.display().to_string(),
        messages,
        frames_with_pose: with_pose,
        links: links.into_iter().flatten().collect(),
        first_s: first,
        last_s: last,
        wall_s: 0.0,
    })
}
