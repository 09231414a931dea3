//! `track`'s speed: detection, LM, the calibrated chain and the correction per frame on the twin's
//! 640 x 480 frames, unpaced (frames/s of the pipeline on one core) and paced at the paper's 375 Hz camera
//! (`--realtime`: drops and the latency from arrival to output).
//!
//! Run: `cargo bench --bench track` (about a minute). It records 45 s of the milling-1 twin, exports and
//! trains the paper's SNFIR on it, re-stamps the 450 frames at 375 Hz (2.67 ms apart, each with the robot
//! message of its own frame) into a second recording, and tracks that one unpaced (searching around the
//! target's last projection, then `--whole-frames`) and paced.
//!
//! `track` replays the recording on a second thread, which inflates and decodes each 300 KB frame (zstd,
//! base64, JSON) while the pipeline runs; on a machine whose two vCPUs share a core that slows the pipeline's
//! thread too. The pipeline alone is timed as well: the same frames and torques decoded first, then detection,
//! LM, the calibrated chain and the correction on one thread, the fastest of five rounds.

use std::path::Path;
use std::process::Command;

use std::time::Instant;

use millpose_core::correct::model_file;
use millpose_core::io::mcap_recording::{McapCamera, McapRecorder, McapRobot, read_calibration};
use millpose_core::live::track::LiveCorrector;
use millpose_core::pipeline::{PipelineConfig, PosePipeline};
use millpose_core::pose::XyzRpy;
use millpose_core::recording::Measurement;
use millpose_core::sources::{CameraSource, RobotStream};

const CAMERA_HZ: f64 = 375.0;

fn millpose(args: &[&str]) -> String {
    let output = match Command::new(env!("CARGO_BIN_EXE_millpose")).args(args).output() {
        Ok(o) => o,
        Err(e) => fail(&format!("cannot start millpose: {e}")),
    };
    if !output.status.success() {
        fail(&format!("millpose {args:?} failed:\n{}", String::from_utf8_lossy(&output.stderr)));
    }
    String::from_utf8_lossy(&output.stdout).into_owned()
}

fn fail(message: &str) -> ! {
    eprintln!("{message}");
    std::process::exit(1);
}

fn restamp(from: &Path, to: &Path) -> millpose_core::Result<usize> {
    let (_, text) = read_calibration(from, "bench")?;
    let mut camera = McapCamera::open(from, "bench")?;
    let mut robot = McapRobot::open(from, "bench")?;
    let mut recorder = McapRecorder::create(to, &text)?;
    let mut state = robot.next_state()?;
    let mut n = 0;
    while let Some(mut frame) = camera.next_frame()? {
        while let Some(next) = robot.next_state()? {
            let done = next.time_s > frame.time_s;
            state = Some(next);
            if done {
                break;
            }
        }
        let t = n as f64 / CAMERA_HZ;
        if let Some(mut s) = state {
            s.time_s = t;
            s.device_time_s = t;
            recorder.robot(&s)?;
        }
        frame.time_s = t;
        frame.device_time_s = t;
        recorder.frame(&frame)?;
        n += 1;
    }
    recorder.finish()?;
    Ok(n)
}

/// The pipeline alone on one thread over the recording's frames, decoded beforehand: the median seconds a
/// frame (detection, LM, chain, correction) of each of `rounds` rounds, and the frames with a pose.
fn pipeline_alone(path: &Path, model: &Path, rounds: usize) -> millpose_core::Result<(Vec<f64>, usize)> {
    let (calibration, _) = read_calibration(path, "bench")?;
    let mut camera = McapCamera::open(path, "bench")?;
    let mut robot = McapRobot::open(path, "bench")?;
    let mut frames = Vec::new();
    while let Some(frame) = camera.next_frame()? {
        frames.push(frame);
    }
    let mut states = Vec::new();
    while let Some(state) = robot.next_state()? {
        states.push(state);
    }
    let mut medians = Vec::new();
    let mut with_pose = 0;
    for _ in 0..rounds {
        let (manifest, _, corrector) = model_file::load(model)?;
        let mut live = LiveCorrector::new(corrector, manifest.sample_period_s);
        let mut pipeline = PosePipeline::new(calibration.clone(), &PipelineConfig::searching(false));
        let (mut next, mut latest) = (0, None);
        let mut per_frame = Vec::with_capacity(frames.len());
        with_pose = 0;
        for frame in &frames {
            while next < states.len() && states[next].time_s <= frame.time_s {
                latest = Some(&states[next]);
                next += 1;
            }
            let clock = Instant::now();
            let estimate = pipeline.process(frame);
            if let (Some(fb), Some(state)) = (&estimate.fb_from_tool, latest) {
                let measurement =
                    Measurement { camera_lm: XyzRpy::from_isometry(fb), torques_nm: state.torques_nm };
                std::hint::black_box(live.correct(frame.time_s, &measurement));
                with_pose += 1;
            }
            per_frame.push(clock.elapsed().as_secs_f64());
        }
        per_frame.sort_by(f64::total_cmp);
        medians.push(per_frame[per_frame.len() / 2]);
    }
    Ok((medians, with_pose))
}

/// The CPU time the hypervisor has taken from this virtual machine so far, ms (the `steal` column of
/// Linux's /proc/stat, in its 10 ms ticks); `None` where it cannot be read. Latency spikes on a shared VM
/// come with it: a stall of a few milliseconds delays every frame that arrives meanwhile.
fn stolen_ms() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let cpu = stat.lines().next()?.split_whitespace().collect::<Vec<_>>();
    (cpu.first() == Some(&"cpu")).then_some(())?;
    let ticks: f64 = cpu.get(8)?.parse().ok()?;
    Some(ticks * 10.0)
}

fn summary(json: &str) -> serde_json::Value {
    serde_json::from_str(json.trim()).unwrap_or_else(|e| fail(&format!("unreadable summary: {e}")))
}

fn main() {
    let root = env!("CARGO_MANIFEST_DIR");
    let scenario = format!("{root}/scenarios/milling-1.toml");
    let dir = std::env::temp_dir().join("millpose-bench-track");
    let _ = std::fs::remove_dir_all(&dir);
    if let Err(e) = std::fs::create_dir_all(&dir) {
        fail(&format!("{}: {e}", dir.display()));
    }
    let p = |name: &str| dir.join(name).display().to_string();
    let twin = format!("twin:{scenario}");
    millpose(&[
        "record",
        "--camera",
        &twin,
        "--robot",
        &twin,
        "--tracker",
        &twin,
        "--duration",
        "45",
        "--out",
        &p("twin.mcap"),
    ]);
    millpose(&["export", &p("twin.mcap"), "--out", &p("export")]);
    millpose(&[
        "train",
        "--dataset",
        &p("export"),
        "--process",
        "milling-1",
        "--method",
        "snfir-paper",
        "--out",
        &p("m1.model.toml"),
    ]);
    let frames =
        restamp(&dir.join("twin.mcap"), &dir.join("fast.mcap")).unwrap_or_else(|e| fail(&e.to_string()));
    let (medians, with_pose) = pipeline_alone(&dir.join("fast.mcap"), &dir.join("m1.model.toml"), 5)
        .unwrap_or_else(|e| fail(&e.to_string()));
    let best = medians.iter().copied().fold(f64::INFINITY, f64::min);
    let worst = medians.iter().copied().fold(0.0, f64::max);
    println!(
        "pipeline alone, frames decoded first: {frames} frames of 640 x 480 ({with_pose} with a pose), {:.3} ms a frame at the median (fastest of {} rounds; the slowest {:.3}) = {:.0} frames/s on one core",
        best * 1e3,
        medians.len(),
        worst * 1e3,
        1.0 / best
    );
    let fast = format!("mcap:{}", p("fast.mcap"));
    let lines = format!("jsonl:{}", p("lines.jsonl"));
    let model = p("m1.model.toml");
    for (label, extra) in [
        ("unpaced", None),
        ("unpaced --whole-frames", Some("--whole-frames")),
        ("--realtime at 375 Hz", Some("--realtime")),
    ] {
        let mut args =
            vec!["track", "--camera", &fast, "--robot", &fast, "--model", &model, "--out", &lines, "--json"];
        args.extend(extra);
        let before = stolen_ms();
        let s = summary(&millpose(&args));
        let stolen = match (before, stolen_ms()) {
            (Some(a), Some(b)) => format!("{:.0} ms", b - a),
            _ => "unknown".to_string(),
        };
        let l = &s["latency_ms"];
        let per_frame = ["detect", "pose", "correct"]
            .iter()
            .map(|k| l[k]["p50"].as_f64().unwrap_or(f64::NAN))
            .sum::<f64>();
        println!(
            "{label}: {frames} frames of 640 x 480, {} dropped, searched {}; pipeline {:.3} ms a frame at the median (detect {:.3}, pose {:.3}, correct {:.4}) = {:.0} frames/s on one core; total latency p50 {:.3} p99 {:.3} max {:.3} ms; {:.0} frames/s wall; CPU time the hypervisor took meanwhile {stolen}",
            s["dropped_frames"],
            s["search"],
            per_frame,
            l["detect"]["p50"].as_f64().unwrap_or(f64::NAN),
            l["pose"]["p50"].as_f64().unwrap_or(f64::NAN),
            l["correct"]["p50"].as_f64().unwrap_or(f64::NAN),
            1e3 / per_frame,
            l["total"]["p50"].as_f64().unwrap_or(f64::NAN),
            l["total"]["p99"].as_f64().unwrap_or(f64::NAN),
            l["total"]["max"].as_f64().unwrap_or(f64::NAN),
            s["frames_per_s"].as_f64().unwrap_or(f64::NAN),
        );
    }
}
