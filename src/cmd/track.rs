//! `millpose track`: the corrected pose of every camera frame, live, without the tracker.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};

use millpose_core::correct::model_file;
use millpose_core::correct::{Corrector, LmOnly};
use millpose_core::io::mcap_recording::{McapRecorder, PoseRow};
use millpose_core::live::queue::FrameQueue;
use millpose_core::live::track::{LatencyLog, LiveCorrector, StageLatency, TrackLine, TrackSummary};
use millpose_core::pipeline::{ARRIVAL_TOLERANCE_S, PipelineConfig, PosePipeline};
use millpose_core::pose::XyzRpy;
use millpose_core::recording::{DATASET_SAMPLE_PERIOD_SECS, Measurement};
use millpose_core::sources::{CameraFrame, RobotState};

use crate::live::{Inputs, Uris, calibration_for, deliver_frames, with_inputs};
use crate::rerun_log::track::TrackLog;

/// Track the tool: per camera frame, detection, LM pose, the calibrated chain and the correction with the
/// latest torques, as one JSON line.
///
/// Each line: `frame`, `time_s` (host), `device_time_s`, `markers`, `markers_used`, `lm` and `corrected`
/// (`fb_from_tool` as x_mm, y_mm, z_mm, roll_deg, pitch_deg, yaw_deg), `model_step`, `covariance_mm_deg`
/// (the LM pose's: position mm and rotation vector deg, fixed base frame), `reprojection_rms_px`, `stale`
/// (`robot_s`: how old the torques were) and `latency_ms` (detect, pose, correct, total from the frame's
/// arrival). The model steps on its training period (0.1 s; a frame up to half a frame interval early
/// counts); frames between steps are corrected on a copy
/// of its state. When processing falls behind a `--realtime` camera the oldest frames are dropped and
/// counted (at most 2 wait); an unpaced replay loses nothing. The summary at the end (frames, drops, stale
/// inputs, latency p50/p99/max per stage, and what each device link counted) goes to stderr, or stdout
/// with --json.
///
/// Sources as `record`'s (docs/live.md, docs/wire.md): a live cell is e.g. `--camera genicam:NAME?fps=375`
/// or `--camera folder:DIR?follow`, `--robot rsi:0.0.0.0:49152` or `--robot kvp:HOST`.
///
/// Example: millpose track --camera mcap:m1.mcap --robot mcap:m1.mcap --model models/m1.model.toml --out jsonl:m1.jsonl
#[derive(clap::Args, Debug)]
pub struct TrackArgs {
    /// Camera source URI.
    #[arg(long, value_name = "URI")]
    pub camera: String,
    /// Robot source URI (the torques).
    #[arg(long, value_name = "URI")]
    pub robot: String,
    /// calibration.toml (absent: an mcap camera's recording's, a twin camera's own).
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
    /// The model `train` wrote (absent: no correction, `corrected` is the LM pose).
    #[arg(long, value_name = "MODEL")]
    pub model: Option<PathBuf>,
    /// Where the lines go: `-` (stdout), `jsonl:FILE`, `udp:HOST:PORT` (one datagram per line).
    #[arg(long, value_name = "SINK", default_value = "-")]
    pub out: String,
    /// Stream the live view (the image, the LM and corrected tool, the latency) to a running rerun viewer
    /// (start `rerun` first): `--rerun-connect rerun+http://127.0.0.1:9876/proxy` for a local one.
    #[arg(long, value_name = "ADDR", value_parser = crate::rerun_log::viewer_url)]
    pub rerun_connect: Option<String>,
    /// Write the live view to a rerun recording (`rerun FILE` opens it).
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun_save: Option<PathBuf>,
    /// In the rerun view, the camera image of every N-th frame.
    #[arg(long, value_name = "N", default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..))]
    pub rerun_image_every: u32,
    /// Also record what was read and the LM poses into an MCAP file.
    #[arg(long, value_name = "REC.mcap")]
    pub record: Option<PathBuf>,
    /// Pace a replay by its timestamps, as a live camera delivers.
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
    /// Track only this many seconds (host time from the first frame).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Threads that render a twin camera's frames.
    #[arg(long, value_name = "N", default_value_t = 2, value_parser = clap::value_parser!(u16).range(1..=16))]
    pub render_threads: u16,
    /// Print the summary as JSON on stdout (the lines must then go to a file or UDP).
    #[arg(long)]
    pub json: bool,
}

/// Frames that may wait for the pipeline behind a live (`--realtime`) camera: more only add latency.
const LIVE_QUEUE: usize = 2;

/// Where the lines go.
enum Sink {
    Stdout(std::io::StdoutLock<'static>),
    File(std::io::BufWriter<std::fs::File>),
    Udp(std::net::UdpSocket),
}

impl Sink {
    fn open(spec: &str) -> Result<Self> {
        if spec == "-" {
            return Ok(Self::Stdout(std::io::stdout().lock()));
        }
        if let Some(path) = spec.strip_prefix("jsonl:") {
            let file =
                std::fs::File::create(path).with_context(|| format!("--out {spec}: creating {path}"))?;
            return Ok(Self::File(std::io::BufWriter::new(file)));
        }
        if let Some(address) = spec.strip_prefix("udp:") {
            let socket = std::net::UdpSocket::bind(("0.0.0.0", 0)).context("--out udp: opening a socket")?;
            socket.connect(address).with_context(|| format!("--out {spec}: not a reachable HOST:PORT"))?;
            return Ok(Self::Udp(socket));
        }
        bail!("--out {spec}: expected `-`, `jsonl:FILE` or `udp:HOST:PORT`")
    }

    fn line(&mut self, text: &str) -> Result<()> {
        match self {
            Self::Stdout(out) => writeln!(out, "{text}").context("writing to stdout"),
            Self::File(out) => writeln!(out, "{text}").context("writing the lines"),
            // A datagram that finds no listener is lost, as UDP is; the loop goes on.
            Self::Udp(socket) => {
                let _ = socket.send(text.as_bytes());
                Ok(())
            }
        }
    }

    fn finish(&mut self) -> Result<()> {
        match self {
            Self::Stdout(out) => out.flush().context("writing to stdout"),
            Self::File(out) => out.flush().context("writing the lines"),
            Self::Udp(_) => Ok(()),
        }
    }
}

pub fn run(args: &TrackArgs) -> Result<()> {
    if args.json && args.out == "-" {
        bail!(
            "--json prints the summary on stdout: send the lines elsewhere with --out jsonl:FILE or udp:HOST:PORT"
        );
    }
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration {d}: must be a positive number of seconds");
    }
    let mut uris = Uris::parse(&args.camera, &args.robot, None)?;
    uris.size_camera_from(args.calibration.as_deref())?;
    let (corrector, period_s): (Box<dyn Corrector>, f64) = match &args.model {
        Some(path) => {
            let (manifest, _, corrector) = model_file::load(path)?;
            (corrector, manifest.sample_period_s)
        }
        None => (Box::new(LmOnly), DATASET_SAMPLE_PERIOD_SECS),
    };
    let mut sink = Sink::open(&args.out)?;
    let clock = Instant::now();
    let mut summary = with_inputs(&uris, args.duration, usize::from(args.render_threads), |inputs| {
        track(args, &uris, inputs, LiveCorrector::new(corrector, period_s), &mut sink)
    })?;
    sink.finish()?;
    summary.wall_s = clock.elapsed().as_secs_f64();
    summary.frames_per_s = summary.frames as f64 / summary.wall_s.max(1e-9);
    if args.json {
        return crate::output::line(&serde_json::to_string(&summary)?);
    }
    let l = &summary.latency_ms;
    eprintln!(
        "tracked {} frames ({} with a pose, {} dropped, {} with stale torques) in {:.2} s ({:.0} frames/s); latency ms p50/p99/max: detect {:.2}/{:.2}/{:.2}, pose {:.2}/{:.2}/{:.2}, correct {:.3}/{:.3}/{:.3}, total {:.2}/{:.2}/{:.2}",
        summary.frames,
        summary.frames_with_pose,
        summary.dropped_frames,
        summary.stale_robot_frames,
        summary.wall_s,
        summary.frames_per_s,
        l.detect.p50,
        l.detect.p99,
        l.detect.max,
        l.pose.p50,
        l.pose.p99,
        l.pose.max,
        l.correct.p50,
        l.correct.p99,
        l.correct.max,
        l.total.p50,
        l.total.p99,
        l.total.max
    );
    eprint!("{}", crate::live::links_text(&summary.links));
    Ok(())
}

fn track(
    args: &TrackArgs,
    uris: &Uris,
    inputs: Inputs<'_>,
    mut live: LiveCorrector,
    sink: &mut Sink,
) -> Result<TrackSummary> {
    let Inputs { camera, robot, twin_calibration, .. } = inputs;
    let (calibration, text) = calibration_for(args.calibration.as_deref(), uris, twin_calibration.as_ref())?;
    let mut pipeline = PosePipeline::new(
        calibration.clone(),
        &PipelineConfig { keep_markers: args.keep_markers, ..PipelineConfig::searching(args.whole_frames) },
    );
    let mut recorder = match &args.record {
        Some(path) => {
            Some(McapRecorder::create(path, &text).with_context(|| format!("creating {}", path.display()))?)
        }
        None => None,
    };
    let view = if args.rerun_save.is_some() || args.rerun_connect.is_some() {
        Some(TrackLog::create(
            args.rerun_save.as_deref(),
            args.rerun_connect.as_deref(),
            &calibration,
            args.rerun_image_every as usize,
        )?)
    } else {
        None
    };
    let queue: FrameQueue<(CameraFrame, Instant)> =
        FrameQueue::new(if args.realtime { LIVE_QUEUE } else { 8 }, args.realtime);
    let mut summary =
        TrackSummary { format: "millpose-track-summary/1".to_string(), ..TrackSummary::default() };
    let mut latencies = LatencyLog::default();
    let realtime = args.realtime;
    let result = std::thread::scope(|scope| -> Result<()> {
        let queue = &queue;
        let producer =
            scope.spawn(move || -> millpose_core::Result<Option<millpose_core::sources::LinkReport>> {
                let result =
                    deliver_frames(&mut *camera, realtime, |frame| queue.push((frame, Instant::now())));
                queue.close();
                result.map(|()| camera.link_report())
            });
        let consumed = (|| -> Result<()> {
            let mut latest: Option<RobotState> = None;
            let mut next = robot.next_state()?;
            let (mut first, mut last) = (None, None);
            while let Some((frame, arrived)) = queue.pop() {
                // Latency counts from the frame's arrival for a paced camera; an unpaced replay's frames wait
                // in the queue by design, so theirs counts from when the pipeline takes them.
                let arrived = if realtime { arrived } else { Instant::now() };
                let t0 = *first.get_or_insert(frame.time_s);
                if args.duration.is_some_and(|d| frame.time_s - t0 > d) {
                    break;
                }
                pipeline.check_frame(&frame).map_err(|e| anyhow::anyhow!("{}: {e}", uris.camera))?;
                while let Some(state) = next.filter(|s| s.time_s <= frame.time_s + ARRIVAL_TOLERANCE_S) {
                    if let Some(r) = recorder.as_mut() {
                        r.robot(&state)?;
                    }
                    latest = Some(state);
                    next = robot.next_state()?;
                }
                let (estimate, [detect_s, pose_s]) = pipeline.process_timed(&frame);
                let mut line =
                    TrackLine::of(frame.index, frame.time_s, frame.device_time_s, &estimate, &calibration);
                let clock = Instant::now();
                if let (Some(fb), Some(state)) = (&estimate.fb_from_tool, &latest) {
                    let measurement =
                        Measurement { camera_lm: XyzRpy::from_isometry(fb), torques_nm: state.torques_nm };
                    let (pose, step) = live.correct(frame.time_s, &measurement);
                    line.corrected = Some(PoseRow::of(&pose));
                    line.model_step = step;
                    summary.model_steps += u64::from(step);
                }
                let correct_s = clock.elapsed().as_secs_f64();
                line.stale.robot_s = latest.map(|s| frame.time_s - s.time_s);
                if line.lm.is_some()
                    && line.stale.robot_s.is_none_or(|s| s > live.period_s() + ARRIVAL_TOLERANCE_S)
                {
                    summary.stale_robot_frames += 1;
                }
                line.latency_ms = StageLatency {
                    detect: detect_s * 1e3,
                    pose: pose_s * 1e3,
                    correct: correct_s * 1e3,
                    total: arrived.elapsed().as_secs_f64() * 1e3,
                };
                latencies.push(&line.latency_ms);
                summary.frames += 1;
                summary.frames_with_pose += u64::from(line.lm.is_some());
                sink.line(&serde_json::to_string(&line)?)?;
                if let Some(view) = &view {
                    view.frame(&frame, &line, pipeline.detections())?;
                }
                if let Some(r) = recorder.as_mut() {
                    r.frame(&frame)?;
                    r.lm(&frame, &estimate)?;
                }
                last = Some(frame.time_s);
            }
            // The robot's messages up to a period after the last frame belong to the recording (as `record`
            // keeps them).
            if let (Some(r), Some(last)) = (recorder.as_mut(), last) {
                while let Some(state) = next.filter(|s| s.time_s <= last + live.period_s()) {
                    r.robot(&state)?;
                    next = robot.next_state()?;
                }
            }
            Ok(())
        })();
        queue.close();
        let produced = producer.join().map_err(|_| anyhow::anyhow!("the camera's thread panicked"))?;
        consumed?;
        summary.links.extend(produced?);
        summary.links.extend(robot.link_report());
        Ok(())
    });
    result?;
    if let Some(r) = recorder {
        r.finish()?;
    }
    if let Some(view) = view {
        view.finish()?;
    }
    summary.dropped_frames = queue.dropped();
    summary.latency_ms = latencies.summary();
    summary.search = pipeline.search_stats();
    Ok(summary)
}
