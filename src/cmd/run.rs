//! `millpose run`: a scenario end to end, the product's main job.

mod calibration;
mod detection;
mod recording;

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use millpose_core::correct::{MethodName, MethodOptions};
use millpose_core::dataset;
use millpose_core::eval::CrossValidationConfig;
use millpose_core::io::report::ReportDocument;
use millpose_core::io::run::{RunOutputs, RunScenario, RunTimings, SkippedMethod};
use millpose_core::io::{self};
use millpose_core::pipeline::{PipelineConfig, PosePipeline, synchronise};
use millpose_core::progress::NoProgress;
use millpose_sim::robot::{RobotModel, kr240};
use millpose_sim::scenario::{Scenario, ScenarioKind};
use millpose_sim::twin::{FedTorques, FedTracker, SampleFeed, Twin};

use crate::cmd::named;
use crate::progress::TerminalProgress;
use crate::report::{self, evaluate_recording};
use crate::rerun_log::RunLog;

/// Run a scenario end to end: simulate, render, detect, estimate, correct, evaluate.
///
/// The robot machines the scenario's process in the simulated cell (rapier3d, cutting forces, the AT960
/// emulator); the fixed camera's frames of the target are rendered (wgpu) from the true cell and go through
/// the production core exactly like a real camera's: ArUco detection, LM pose, the calibrated frame chain
/// into the fixed base frame. The camera poses, the joint torques and the tracker's poses are sampled at
/// the scenario's rate (10 Hz) and every correction method of `[evaluation]` is trained and validated with
/// `evaluate`'s protocol (first 30/50/70 % of the rows, validated on the rest).
///
/// The LM error comes from physical causes (`[errors]` of the scenario: target construction, intrinsic and
/// hand-eye calibration, sensor noise and blur, drawn from the seed; the lens's focus breathing; the camera's
/// registration to the tracker along the path; `[sensor]` the camera's latency; `[drives]` the drives'
/// friction); nothing is added to the answer.
///
/// `[toolpath] replay = "PATH/Ground_Truth_Milling_1.mat"` drives the robot along a real recording's path
/// instead of the process's programmed one: `millpose run scenarios/replay/milling-1.toml` replays the public
/// dataset's milling-1 (from `../shared/dataset`), and `millpose fidelity` compares the run with it.
///
/// Writes into DIR (default `runs/<scenario>`): `<scenario>.rrd` (rerun recording: `pip install
/// rerun-sdk==0.36.3`, then `rerun DIR/<scenario>.rrd`), the synchronised streams as the public dataset's
/// three .mat files (`millpose evaluate --dataset DIR --process <process>` reads them), PNG plots, and
/// `report.json` (the `--json` document).
///
/// Example: millpose run scenarios/milling-1.toml --duration 60 --out runs/m1
#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// The scenario file.
    #[arg(value_name = "SCENARIO.toml")]
    pub scenario: PathBuf,

    /// Output folder.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,

    /// Print one JSON document on stdout (`evaluate --json`'s, with the detection statistics) instead of
    /// the table.
    #[arg(long)]
    pub json: bool,

    /// Change one field of the scenario, as the file would say it: `--set errors.camera_to_base_mm=2.5`,
    /// `--set seed=7`, `--set camera.distance_mm=2500` (repeatable; checked like the file's fields;
    /// `--print-config` shows the result).
    #[arg(long = "set", value_name = "SECTION.FIELD=VALUE")]
    pub set: Vec<String>,

    /// Machine only this many seconds of the scenario (a shorter run of the same cell).
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub duration: Option<f64>,

    /// Render noise-free frames (the optics still apply).
    #[arg(long)]
    pub noise_free: bool,

    /// Correction methods, comma separated (default: the scenario's `[evaluation] methods`); see
    /// `millpose evaluate --help` for what each is.
    #[arg(long, value_name = "LIST", value_parser = named::<MethodName>(), value_delimiter = ',')]
    pub method: Option<Vec<MethodName>>,

    /// Do not write the rerun recording.
    #[arg(long)]
    pub no_recording: bool,

    /// Search every camera frame whole for markers, not around the target's last projection first (the
    /// same poses, bit for bit, while the target stays in view; slower: for comparison and diagnosis).
    #[arg(long)]
    pub whole_frames: bool,

    /// Also stream the recording, dashboard included, to a running rerun viewer (start `rerun` first):
    /// `--rerun-connect` for a local viewer, `--rerun-connect=rerun+http://HOST:9876/proxy` for another.
    /// The .rrd file is written all the same.
    #[arg(long, value_name = "URL", num_args = 0..=1, require_equals = true, conflicts_with = "no_recording",
          default_missing_value = crate::rerun_log::DEFAULT_VIEWER_URL, value_parser = crate::rerun_log::viewer_url)]
    pub rerun_connect: Option<String>,

    /// Print the scenario's whole resolved configuration (every field with its value, defaults included) as
    /// a scenario file, and run nothing: saved, it runs the same as the scenario (with the same
    /// `--duration`, which a comment repeats).
    #[arg(long)]
    pub print_config: bool,

    /// Threads that render, expose and judge camera frames ahead of the detector, each with its own
    /// renderer (default: the machine's cores). The frames are the same whatever the count.
    #[arg(long, value_name = "N", allow_negative_numbers = true, value_parser = clap::value_parser!(u16).range(1..=16))]
    pub render_threads: Option<u16>,
}

/// The default of `--render-threads`: one per core.
fn default_render_threads() -> u16 {
    std::thread::available_parallelism().map_or(1, |n| n.get().min(16) as u16)
}

pub fn run(args: &RunArgs) -> Result<()> {
    let scenario = Scenario::load_with(&args.scenario, &args.set)
        .with_context(|| format!("reading {}", args.scenario.display()))?;
    check_duration(args, &scenario)?;
    if args.print_config {
        return crate::output::stdout(&scenario.resolved_toml(args.duration)?);
    }
    if scenario.file.kind == ScenarioKind::TargetCalibration {
        return calibration::run(args, scenario);
    }
    let (document, text) = machine(args, scenario)?;
    match text {
        Some(text) => crate::output::stdout(&text),
        None => crate::output::line(&io::to_json(&document)?),
    }
}

/// Refuses a `--duration` that is not a positive number of seconds within the scenario's.
pub fn check_duration(args: &RunArgs, scenario: &Scenario) -> Result<()> {
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0 && d <= scenario.file.duration_s)
    {
        bail!(
            "--duration {d}: must be a positive number of seconds, at most the scenario's {} s (duration_s of {})",
            scenario.file.duration_s,
            args.scenario.display()
        );
    }
    Ok(())
}

/// Machines a (machining) scenario as `args` say, writes its outputs into the output folder and returns
/// its report with the text `run` prints (`None` with `--json`).
pub fn machine(args: &RunArgs, scenario: Scenario) -> Result<(ReportDocument, Option<String>)> {
    let names = args.method.as_ref().unwrap_or(&scenario.file.evaluation.methods);
    let methods = (names.iter())
        .map(|name| name.build(&MethodOptions::default()))
        .collect::<millpose_core::Result<Vec<_>>>()
        .with_context(|| match &args.method {
            Some(_) => "--method".to_string(),
            None => format!("[evaluation] methods of {}", args.scenario.display()),
        })?;
    let name = scenario.file.name.clone();
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("runs").join(&name));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let process = scenario.file.process;
    let fractions = scenario.file.evaluation.train_fractions.clone();

    let progress = TerminalProgress::new(2 + methods.len() as u64);
    let duration = args.duration.unwrap_or(scenario.file.duration_s);
    let keep_markers = scenario.file.sensor.keep_markers;
    let mut twin = Twin::prepare(scenario, args.duration).context("setting up the cell")?;
    // The pipeline uses the calibration as its file holds it (the same bits `record` and `track` read back).
    let (calibration, calibration_text) = crate::live::twin_calibration(&twin)?;
    let calibration_path = out.join("calibration.toml");
    std::fs::write(&calibration_path, calibration_text)
        .with_context(|| format!("writing {}", calibration_path.display()))?;
    let mut pipeline = PosePipeline::new(
        calibration,
        &PipelineConfig { keep_markers, ..PipelineConfig::searching(args.whole_frames) },
    );
    let schedule = twin.schedule();
    // The splits' validation parts, checked before anything is simulated (a short run gives few rows).
    CrossValidationConfig { train_fractions: fractions.clone() }
        .split_rows(schedule.count, 1, "lm")
        .with_context(|| {
            format!(
                "{} s at {} Hz give {} samples: run longer (--duration) or train on smaller fractions",
                duration, twin.scenario.file.sample_rate_hz, schedule.count
            )
        })?;
    let rrd = out.join(format!("{name}.rrd"));
    let log = if args.no_recording {
        None
    } else {
        let robot = RobotModel::from_urdf(&kr240::urdf())?;
        Some(RunLog::create(
            &rrd,
            args.rerun_connect.as_deref(),
            robot,
            twin.cell.fb_from_base,
            &twin.target,
            &twin.camera,
            &twin.fb_from_camera,
        )?)
    };
    // The physics runs on its own thread, ahead of the camera's renderers and the pose pipeline, which
    // wait for the samples they need: the same streams as simulating first, sooner.
    progress.job(format!("machining {duration} s of {} with the camera watching", process.name()));
    let clock = std::time::Instant::now();
    let image_every = twin.scenario.file.recording.image_every;
    let mut frame_results = Vec::new();
    let mut detection_series = Vec::new();
    let mut log_error: Option<anyhow::Error> = None;
    let workers = args.render_threads.unwrap_or_else(default_render_threads);
    let mut adapter = String::new();
    let feed = SampleFeed::default();
    let held = twin.held_period_s();
    let (mut torques, mut tracker) = (FedTorques(&feed, held), FedTracker(&feed, held));
    let (physics, frames) = std::thread::scope(|scope| {
        let physics = scope.spawn(|| {
            let started = std::time::Instant::now();
            let run = feed.simulate(&twin, &NoProgress);
            (run, started.elapsed().as_secs_f64())
        });
        let frames = twin.with_pipelined_camera(&feed, !args.noise_free, usize::from(workers), |camera| {
            adapter = camera.adapter().to_string();
            let synced = synchronise(
                &name,
                camera,
                &mut torques,
                &mut tracker,
                &mut pipeline,
                &schedule,
                &progress,
                &mut |frame, estimate, detections| {
                    let rms = estimate.pose.as_ref().map(|p| p.reprojection_rms_px);
                    detection_series.push((frame.time_s, estimate.detected_ids.len(), rms));
                    frame_results.push((estimate.detected_ids.clone(), estimate.pose));
                    if let Some(log) = &log
                        && image_every > 0
                        && frame.index % image_every == 0
                        && log_error.is_none()
                        && let Err(e) = log.frame(frame, detections)
                    {
                        log_error = Some(e);
                    }
                    Ok(())
                },
            );
            (synced, camera.take_truth())
        });
        if !matches!(frames, Ok((Ok(_), _))) {
            feed.cancel();
        }
        (physics.join(), frames)
    });
    let (run, simulate_s) = physics.map_err(|_| anyhow::anyhow!("the physics thread panicked"))?;
    // The frames' error first: a failed run reaches them too (with its reason), and when they fail
    // first the run only says it was stopped.
    let (synced, truth) = frames.context("starting the camera's renderers")?;
    let synced = synced.context("running the camera, torque and tracker streams through the pipeline")?;
    twin.run = run.context("simulating the cell")?;
    if let Some(e) = log_error {
        return Err(e);
    }
    progress.job_done();
    let frames_s = clock.elapsed().as_secs_f64();
    let detection = detection::detection_truth(&twin.calibration.target, &truth, &frame_results);
    let clock = std::time::Instant::now();

    let written = dataset::write_suffix(&out, process.suffix(), &synced.recording)
        .with_context(|| format!("writing the streams to {}", out.display()))?;
    let cv = CrossValidationConfig { train_fractions: fractions.clone() };
    // A short run may not give a method the rows its smallest split needs: it is left out, saying so.
    let smallest = fractions.iter().copied().fold(1.0, f64::min);
    let train_rows = (smallest * synced.recording.len() as f64).floor() as usize;
    let (methods, skipped): (Vec<_>, Vec<_>) =
        methods.into_iter().partition(|m| m.min_training_rows() <= train_rows);
    let skipped: Vec<SkippedMethod> = skipped
        .iter()
        .map(|m| {
            let reason = format!(
                "needs {} training rows, the {:.0} % split has {train_rows}",
                m.min_training_rows(),
                smallest * 100.0
            );
            eprintln!("leaving out {}: {reason} (run longer or drop it with --method)", m.name());
            SkippedMethod { method: m.name(), reason }
        })
        .collect();
    // Evaluated as read back from the files, so that `evaluate` on them gives the same figures to the bit
    // (mm in the files, metres in memory: a value does not always survive the round trip exactly).
    let stored = dataset::load_suffix(&out, process.suffix(), &name)
        .with_context(|| format!("reading back the streams from {}", out.display()))?;
    let results = evaluate_recording(&name, stored, &methods, &cv, &progress, None, !args.json)?;
    let evaluate_s = clock.elapsed().as_secs_f64();
    let plots = report::plots::write_all(&out, std::slice::from_ref(&results))?;
    let clock = std::time::Instant::now();
    let detection = detection::detection_report(&synced.stats, detection);
    let mut table = report::table::render(std::slice::from_ref(&results), &fractions);
    table.push_str(&detection::detection_text(&detection));

    if let Some(log) = log {
        progress.job("rerun recording".to_string());
        let times: Vec<f64> =
            (0..synced.recording.len()).map(|k| k as f64 * synced.recording.sample_period_secs).collect();
        recording::log_run(&log, &twin, &times, &results)?;
        log.detection(&detection_series)?;
        for frame in truth.iter().filter(|f| image_every > 0 && f.index % image_every == 0) {
            let corners: Vec<[f64; 2]> = frame.markers.iter().flat_map(|m| m.corners_px).collect();
            log.true_corners(frame.time_s, &corners)?;
        }
        let mut summary = report::table::markdown(std::slice::from_ref(&results));
        summary.push_str(&detection::detection_text(&detection));
        log.table(&summary)?;
        log.finish()?;
        progress.job_done();
    }
    progress.finish();
    let recording_s = clock.elapsed().as_secs_f64();

    let mut document = report::document(std::slice::from_ref(&results));
    document.scenario = Some(RunScenario {
        name: name.clone(),
        file: args.scenario.display().to_string(),
        process: process.name().to_string(),
        seed: twin.scenario.file.seed,
        duration_s: duration,
        sample_rate_hz: twin.scenario.file.sample_rate_hz,
        noise_free: args.noise_free,
        adapter,
        render_threads: workers,
        drawn_errors: twin.errors.clone(),
    });
    document.skipped_methods = Some(skipped);
    document.tracker = Some(detection::tracker_report(&twin));
    document.timings_s = Some(RunTimings {
        simulate: simulate_s,
        frames: frames_s,
        simulate_overlaps_frames: true,
        frames_per_s: synced.stats.frames as f64 / frames_s.max(1e-9),
        evaluate: evaluate_s,
        recording: recording_s,
    });
    document.outputs = Some(RunOutputs {
        dir: out.display().to_string(),
        recording: (!args.no_recording).then(|| rrd.display().to_string()),
        files: written
            .iter()
            .chain(&plots)
            .chain([&calibration_path])
            .map(|p| p.display().to_string())
            .collect(),
    });
    let text = if args.json {
        None
    } else {
        let mut text = table;
        if !args.no_recording {
            text.push_str(&format!("recording: {} (view: rerun {})\n", rrd.display(), rrd.display()));
        }
        text.push_str(&format!("streams and plots: {}\n", out.display()));
        Some(text)
    };
    document.detection = Some(detection);
    io::write_json(&out.join("report.json"), &document)?;
    Ok((document, text))
}
