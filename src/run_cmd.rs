//! `millpose run`: a scenario end to end, the product's main job.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use serde_json::json;

use millpose_core::dataset;
use millpose_core::eval::CrossValidationConfig;
use millpose_core::pipeline::{PipelineConfig, PosePipeline, StreamStats, synchronise};
use millpose_core::pose::{MM_PER_M, XyzRpy, rotation_angle_between_rad};
use millpose_core::progress::NoProgress;
use millpose_sim::render::rig::PoseTruth;
use millpose_sim::robot::{RobotModel, kr240};
use millpose_sim::scenario::Scenario;
use millpose_sim::twin::{FedTorques, FedTracker, FrameTruth, SampleFeed, Twin};

use crate::evaluate::{ProcessReport, evaluate_recording};
use crate::progress::TerminalProgress;
use crate::report;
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
/// hand-eye calibration, sensor noise and blur), drawn from the seed; nothing is added to the answer.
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
    scenario: PathBuf,

    /// Output folder.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,

    /// Print one JSON document on stdout (`evaluate --json`'s, with the detection statistics) instead of
    /// the table.
    #[arg(long)]
    json: bool,

    /// Machine only this many seconds of the scenario (a shorter run of the same cell).
    #[arg(long, value_name = "SECONDS")]
    duration: Option<f64>,

    /// Render noise-free frames (the optics still apply).
    #[arg(long)]
    noise_free: bool,

    /// Correction methods, comma separated (default: the scenario's `[evaluation] methods`); see
    /// `millpose evaluate --help` for the names.
    #[arg(long, value_name = "LIST", value_delimiter = ',')]
    method: Option<Vec<String>>,

    /// Do not write the rerun recording.
    #[arg(long)]
    no_recording: bool,

    /// Threads that render, expose and judge camera frames ahead of the detector, each with its own
    /// renderer (default: the machine's cores). The frames are the same whatever the count.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u16).range(1..=16))]
    render_threads: Option<u16>,
}

/// The default of `--render-threads`: one per core.
fn default_render_threads() -> u16 {
    std::thread::available_parallelism().map_or(1, |n| n.get().min(16) as u16)
}

/// What the frames' truth says of detection.
#[derive(serde::Serialize, Default)]
struct DetectionTruth {
    /// Markers visible in the frames (facing the camera, centre in sight, inside the image).
    visible: usize,
    /// Of those, detected.
    detected: usize,
    /// Visible markers with their quiet zone clear, sides of at least 20 px, seen less than 70 deg off
    /// their normal (what a detector must find; beyond, grazing views fail in OpenCV too).
    clear: usize,
    /// Of those, detected.
    clear_detected: usize,
    /// Detections of ids that are not on the target (misread markers or background patterns).
    false_detections: usize,
    /// Detections of target markers the truth does not list as visible (partly hidden or partly outside the
    /// image; correct or not, the pose estimator's outlier rejection judges them).
    unlisted_detections: usize,
    /// The frames whose LM `camera_from_target` is furthest from the truth (to inspect in the recording).
    worst_frames: Vec<WorstFrame>,
    /// Mean error of the LM `camera_from_target` against the true pose, mm and deg.
    lm_camera_position_mm_mean: f64,
    /// See above.
    lm_camera_rotation_deg_mean: f64,
}

pub fn run(args: &RunArgs) -> Result<()> {
    let scenario =
        Scenario::load(&args.scenario).with_context(|| format!("reading {}", args.scenario.display()))?;
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration {d}: must be a positive number of seconds");
    }
    if scenario.file.kind == "target-calibration" {
        return run_calibration(args, scenario);
    }
    let names = args.method.as_ref().unwrap_or(&scenario.file.evaluation.methods);
    let methods = (names.iter())
        .map(|name| crate::methods::method(name, &crate::methods::MethodOptions::default()))
        .collect::<Result<Vec<_>>>()
        .with_context(|| match &args.method {
            Some(_) => "--method".to_string(),
            None => format!("[evaluation] methods of {}", args.scenario.display()),
        })?;
    let name = scenario.file.name.clone();
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("runs").join(&name));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let process = scenario.process;
    let fractions = scenario.file.evaluation.train_fractions.clone();

    let progress = TerminalProgress::new(2 + methods.len() as u64);
    let duration = args.duration.unwrap_or(scenario.file.duration_s);
    let mut twin = Twin::prepare(scenario, args.duration).context("setting up the cell")?;
    let mut pipeline = PosePipeline::new(twin.calibration.clone(), &PipelineConfig::default());
    let schedule = twin.schedule();
    let rrd = out.join(format!("{name}.rrd"));
    let log = if args.no_recording {
        None
    } else {
        let robot = RobotModel::from_urdf(&kr240::urdf())?;
        Some(RunLog::create(
            &rrd,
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
    let mut log_error: Option<anyhow::Error> = None;
    let workers = args.render_threads.unwrap_or_else(default_render_threads);
    let mut adapter = String::new();
    let feed = SampleFeed::default();
    let (mut torques, mut tracker) = (FedTorques(&feed), FedTracker(&feed));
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
    let detection = detection_truth(&twin.calibration.target, &truth, &frame_results);
    let clock = std::time::Instant::now();

    let written = dataset::write_suffix(&out, process.suffix(), &synced.recording)
        .with_context(|| format!("writing the streams to {}", out.display()))?;
    let cv = CrossValidationConfig { train_fractions: fractions.clone() };
    // A short run may not give a method the rows its smallest split needs: it is left out, saying so.
    let smallest = fractions.iter().copied().fold(1.0, f64::min);
    let train_rows = (smallest * synced.recording.len() as f64).floor() as usize;
    let (methods, skipped): (Vec<_>, Vec<_>) =
        methods.into_iter().partition(|m| m.min_training_rows() <= train_rows);
    let skipped: Vec<serde_json::Value> = skipped
        .iter()
        .map(|m| {
            let reason = format!(
                "needs {} training rows, the {:.0} % split has {train_rows}",
                m.min_training_rows(),
                smallest * 100.0
            );
            eprintln!("leaving out {}: {reason} (run longer or drop it with --method)", m.name());
            json!({"method": m.name(), "reason": reason})
        })
        .collect();
    let report =
        evaluate_recording(&name, synced.recording.clone(), &methods, &cv, &progress, None, !args.json)?;
    let evaluate_s = clock.elapsed().as_secs_f64();
    let plots = report::plots::write_all(&out, std::slice::from_ref(&report))?;
    let clock = std::time::Instant::now();

    if let Some(log) = log {
        progress.job("rerun recording".to_string());
        log_run(&log, &twin, &schedule_times(&synced.recording), &report)?;
        log.finish()?;
        progress.job_done();
    }
    progress.finish();
    let recording_s = clock.elapsed().as_secs_f64();

    let mut document = report::json::document(std::slice::from_ref(&report));
    let files: Vec<String> = written.iter().chain(&plots).map(|p| p.display().to_string()).collect();
    document["scenario"] = json!({
        "name": name,
        "file": args.scenario,
        "process": process.name(),
        "seed": twin.scenario.file.seed,
        "duration_s": duration,
        "sample_rate_hz": twin.scenario.file.sample_rate_hz,
        "noise_free": args.noise_free,
        "adapter": adapter,
        "render_threads": workers,
        "drawn_errors": twin.errors,
    });
    document["detection"] = detection_json(&synced.stats, &detection);
    document["skipped_methods"] = json!(skipped);
    document["tracker"] = tracker_json(&twin);
    document["timings_s"] = json!({
        "simulate": simulate_s,
        "frames": frames_s,
        "simulate_overlaps_frames": true,
        "frames_per_s": synced.stats.frames as f64 / frames_s.max(1e-9),
        "evaluate": evaluate_s,
        "recording": recording_s,
    });
    document["outputs"] = json!({
        "dir": out,
        "recording": (!args.no_recording).then(|| rrd.display().to_string()),
        "files": files,
    });
    std::fs::write(out.join("report.json"), serde_json::to_string_pretty(&document)?)
        .with_context(|| format!("writing {}", out.join("report.json").display()))?;
    if args.json {
        crate::output::line(&serde_json::to_string_pretty(&document)?)?;
    } else {
        let mut text = report::table::render(std::slice::from_ref(&report), &fractions);
        text.push_str(&detection_text(&synced.stats, &detection));
        if !args.no_recording {
            text.push_str(&format!("recording: {} (view: rerun {})\n", rrd.display(), rrd.display()));
        }
        text.push_str(&format!("streams and plots: {}\n", out.display()));
        crate::output::stdout(&text)?;
    }
    Ok(())
}

fn schedule_times(recording: &millpose_core::recording::Recording) -> Vec<f64> {
    (0..recording.len()).map(|k| k as f64 * recording.sample_period_secs).collect()
}

fn detection_truth(
    target: &millpose_core::target::Target,
    truth: &[FrameTruth],
    results: &[(Vec<u32>, Option<millpose_core::pnp::PoseResult>)],
) -> DetectionTruth {
    let mut d = DetectionTruth::default();
    let (mut pos_sum, mut rot_sum, mut poses) = (0.0, 0.0, 0usize);
    for (frame, (ids, pose)) in truth.iter().zip(results) {
        for m in &frame.markers {
            let found = ids.contains(&m.id);
            d.visible += 1;
            d.detected += usize::from(found);
            if m.clear && m.side_px >= 20.0 && m.view_angle_deg < 70.0 {
                d.clear += 1;
                d.clear_detected += usize::from(found);
            }
        }
        for id in ids {
            if target.marker(*id).is_none() {
                d.false_detections += 1;
            } else if !frame.markers.iter().any(|m| m.id == *id) {
                d.unlisted_detections += 1;
            }
        }
        if let Some(r) = pose {
            let p = &r.camera_from_target;
            let mm = (p.translation.vector - frame.camera_from_target.translation.vector).norm() * MM_PER_M;
            let deg = p.rotation.angle_to(&frame.camera_from_target.rotation).to_degrees();
            pos_sum += mm;
            rot_sum += deg;
            poses += 1;
            d.worst_frames.push(WorstFrame {
                frame: frame.index,
                time_s: frame.time_s,
                position_mm: mm,
                rotation_deg: deg,
                markers_used: r.markers_used,
                corners_rejected: r.corners_rejected,
                reprojection_rms_px: r.reprojection_rms_px,
                single_plane: r.single_plane,
            });
            d.worst_frames.sort_by(|a, b| b.position_mm.total_cmp(&a.position_mm));
            d.worst_frames.truncate(5);
        }
    }
    if poses > 0 {
        d.lm_camera_position_mm_mean = pos_sum / poses as f64;
        d.lm_camera_rotation_deg_mean = rot_sum / poses as f64;
    }
    d
}

/// The tracker's error against the true tool pose over the run.
fn tracker_json(twin: &Twin) -> serde_json::Value {
    let samples = &twin.run.samples;
    let (mut sum, mut max, mut rot) = (0.0f64, 0.0f64, 0.0f64);
    for s in samples {
        let d = (s.fb_from_tool_tracker.translation.vector - s.fb_from_tool.translation.vector).norm() * 1e6;
        sum += d;
        max = max.max(d);
        rot += s.fb_from_tool_tracker.rotation.angle_to(&s.fb_from_tool.rotation).to_degrees();
    }
    let n = samples.len().max(1) as f64;
    json!({ "position_um_mean": sum / n, "position_um_max": max, "rotation_deg_mean": rot / n })
}

/// A frame with a large pose error.
#[derive(serde::Serialize)]
struct WorstFrame {
    frame: usize,
    time_s: f64,
    position_mm: f64,
    rotation_deg: f64,
    markers_used: usize,
    corners_rejected: usize,
    reprojection_rms_px: f64,
    single_plane: bool,
}

fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 { 0.0 } else { a as f64 / b as f64 }
}

fn detection_json(stats: &StreamStats, truth: &DetectionTruth) -> serde_json::Value {
    json!({
        "frames": stats.frames,
        "frames_with_pose": stats.frames_with_pose,
        "lm_failures": stats.lm_failures,
        "frames_without_markers": stats.frames_without_markers,
        "markers_per_frame": {
            "mean": stats.markers_per_frame_mean,
            "min": stats.markers_per_frame_min,
            "max": stats.markers_per_frame_max,
        },
        "reprojection_rms_px_mean": stats.reprojection_rms_px_mean,
        "samples": stats.samples,
        "held_samples": stats.held_samples,
        "truth": truth,
        "detection_rate": ratio(truth.detected, truth.visible),
        "clear_detection_rate": ratio(truth.clear_detected, truth.clear),
    })
}

fn detection_text(stats: &StreamStats, truth: &DetectionTruth) -> String {
    format!(
        "\ndetection: {} frames, {} with a pose, {} LM failures, {} without markers; markers per frame {:.1} \
         (min {}, max {}); {:.1} % of visible markers found ({:.1} % of clear ones), {} false; reprojection \
         RMS {:.3} px; {} of {} samples held a pose\ncamera pose against the truth: {:.3} mm, {:.4} deg mean\n",
        stats.frames,
        stats.frames_with_pose,
        stats.lm_failures,
        stats.frames_without_markers,
        stats.markers_per_frame_mean,
        stats.markers_per_frame_min,
        stats.markers_per_frame_max,
        100.0 * ratio(truth.detected, truth.visible),
        100.0 * ratio(truth.clear_detected, truth.clear),
        truth.false_detections,
        stats.reprojection_rms_px_mean,
        stats.held_samples,
        stats.samples,
        truth.lm_camera_position_mm_mean,
        truth.lm_camera_rotation_deg_mean,
    )
}

/// The robot, the trajectories and the errors, once everything is known.
fn log_run(log: &RunLog, twin: &Twin, times: &[f64], report: &ProcessReport) -> Result<()> {
    let samples = &twin.run.samples;
    let every = twin.scenario.file.recording.robot_every;
    for t in times.iter().step_by(every) {
        let i = samples.partition_point(|s| s.time_secs < *t).min(samples.len().saturating_sub(1));
        let s = &samples[i];
        log.robot(*t, &s.joints_rad, &s.fb_from_target)?;
    }
    let recording = &report.recording;
    let truth: Vec<XyzRpy> = recording.samples.iter().map(|s| s.truth).collect();
    log.trajectory("truth", times, &truth)?;
    for m in &report.methods {
        // The largest training split: its validation rows, and for `lm` every row.
        let Some(split) = m.splits.iter().max_by(|a, b| a.train_fraction.total_cmp(&b.train_fraction)) else {
            continue;
        };
        let (start, estimates): (usize, Vec<XyzRpy>) = if m.method == "lm" {
            (0, recording.samples.iter().map(|s| s.camera_lm).collect())
        } else {
            (split.train_rows, split.estimates.clone())
        };
        let ts = &times[start..start + estimates.len()];
        log.trajectory(&m.method, ts, &estimates)?;
        let (mut pe, mut re) = (Vec::with_capacity(estimates.len()), Vec::with_capacity(estimates.len()));
        for (e, s) in estimates.iter().zip(&recording.samples[start..]) {
            pe.push((e.position_m - s.truth.position_m).norm() * MM_PER_M);
            re.push(rotation_angle_between_rad(&e.rotation(), &s.truth.rotation()).to_degrees());
        }
        log.errors(&m.method, ts, &pe, &re)?;
    }
    Ok(())
}

/// A target-calibration scenario: the paper's calibration motion rendered from the true cell, with the
/// tracker-derived poses that `millpose refine-target` reads.
fn run_calibration(args: &RunArgs, scenario: Scenario) -> Result<()> {
    use millpose_core::progress::Progress;
    let name = scenario.file.name.clone();
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("runs").join(&name));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let duration = args.duration.unwrap_or(scenario.file.duration_s);
    let count = (duration * scenario.file.sample_rate_hz).round().max(1.0) as usize;
    let progress = TerminalProgress::new(2);
    progress.job("placing the cell".to_string());
    // One second of the process places the robot and the camera; the calibration motion starts there.
    let twin = Twin::build(scenario, Some(1.0), &progress).context("simulating the cell")?;
    progress.job_done();
    let mut rig = twin.rig()?;
    let camera_from_fb = twin.fb_from_camera.inverse();
    let calibrated_camera_from_fb = twin.calibration.fb_from_camera.inverse();
    let motion = &twin.scenario.file.calibration;
    let poses = twin.calibration_poses(count, motion.amplitude_deg, &motion.headings_deg);
    // The AT960 that measures the machining run measures the calibration motion: its noise is the
    // scenario's tracker stream.
    let mut tracker = millpose_sim::tracker::Tracker::new(
        twin.machining.tracker,
        twin.cell.fb_from_tracker,
        nalgebra::Isometry3::identity(),
    );
    progress.job(format!("rendering {count} calibration frames on {}", rig.adapter()));
    progress.start("frames", count as u64);
    let (mut recorded, mut truth) = (Vec::with_capacity(count), Vec::with_capacity(count));
    for (k, fb_from_target) in poses.iter().enumerate() {
        let time_s = k as f64 / twin.scenario.file.sample_rate_hz;
        let camera_from_target = camera_from_fb * fb_from_target;
        let frame = rig.capture_still(k, time_s, &camera_from_target, !args.noise_free)?;
        let file = format!("frame_{k:04}.png");
        std::fs::write(out.join(&file), frame.image.encode_png()?)
            .with_context(|| format!("writing {}", out.join(&file).display()))?;
        // Eq. 30: the tracker measures the target's pose in FB (5 um, 0.005 deg); the calibrated camera pose
        // brings it into the camera frame.
        let tracker_from_target = tracker.measure(fb_from_target);
        let measured = calibrated_camera_from_fb * tracker.tool_in_fb(&tracker_from_target);
        recorded
            .push(json!({"path": file, "time_s": time_s, "camera_from_target": PoseTruth::of(&measured)}));
        truth.push(json!({
            "path": file,
            "time_s": time_s,
            "camera_from_target": PoseTruth::of(&camera_from_target),
            "markers": frame.markers,
        }));
        progress.advance(1);
    }
    progress.job_done();
    progress.finish();
    twin.calibration.camera.save(&out.join("camera.toml"))?;
    twin.calibration.target.save(&out.join("target.toml"))?;
    twin.target.save(&out.join("true_target.toml"))?;
    let write = |file: &str, value: &serde_json::Value| -> Result<()> {
        std::fs::write(out.join(file), serde_json::to_string_pretty(value)?)
            .with_context(|| format!("writing {}", out.join(file).display()))
    };
    write(
        "recording.json",
        &json!({"kind": "millpose-target-calibration", "scenario": name, "images": recorded}),
    )?;
    write("truth.json", &json!({"kind": "millpose-render", "scenario": name, "images": truth}))?;
    let doc = json!({
        "scenario": {"name": name, "kind": "target-calibration", "frames": count, "drawn_errors": twin.errors},
        "outputs": {
            "dir": out,
            "recording": out.join("recording.json"),
            "truth": out.join("truth.json"),
            "camera": out.join("camera.toml"),
            "target": out.join("target.toml"),
            "true_target": out.join("true_target.toml"),
        },
    });
    if args.json {
        crate::output::line(&serde_json::to_string_pretty(&doc)?)?;
    } else {
        crate::output::stdout(&format!(
            "wrote {count} calibration frames, recording.json (tracker poses), truth.json, camera.toml, target.toml \
             (CAD) and true_target.toml to {}\nnext: millpose refine-target --camera {0}/camera.toml --target \
             {0}/target.toml --recording {0} --out {0}/refined.toml --truth {0}/true_target.toml\n",
            out.display()
        ))?;
    }
    Ok(())
}
