//! The live loop end to end on the twin: `run` for reference, `record` from the twin, `export`, `train`,
//! `track` on the recording and on `folder:` + `mat:` + `csv:` sources, the LM poses bit for bit against
//! `run`'s, a recording killed mid-run, and bad input.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use millpose_core::io::mcap_recording::{McapCamera, McapTracker};
use millpose_core::sources::tracker_csv;
use millpose_core::sources::{CameraSource, TrackerStream};

const SCENARIO: &str = "scenarios/milling-1.toml";
/// Long enough for the paper's SNFIR (its library needs a few hundred training rows).
const SECONDS: &str = "45";

fn millpose(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_millpose")).args(args).env("LP_NUM_THREADS", "1").output().unwrap()
}

fn ok(args: &[&str]) -> String {
    let out = millpose(args);
    assert!(out.status.success(), "millpose {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

fn fails(args: &[&str], expected: &str) -> String {
    let out = millpose(args);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.status.success(), "millpose {args:?} should fail");
    assert!(err.contains(expected), "millpose {args:?}: expected `{expected}` in:\n{err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn lines(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

fn lm_row(line: &serde_json::Value) -> Option<[f64; 6]> {
    let lm = line.get("lm")?.as_object()?;
    let keys = ["x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg"];
    Some(keys.map(|k| lm[k].as_f64().unwrap()))
}

/// `run`'s sampling rule: sample k at k/10 s takes the latest frame (arrival stamp) at or before it
/// (1 ms tolerance) that gave a pose; before the first, the first pose.
fn sampled_like_run(track: &[serde_json::Value], samples: usize) -> Vec<[f64; 6]> {
    let posed: Vec<(f64, [f64; 6])> =
        track.iter().filter_map(|l| Some((l["time_s"].as_f64()?, lm_row(l)?))).collect();
    (0..samples)
        .map(|k| {
            let t = k as f64 * 0.1 + 1e-3;
            posed.iter().rev().find(|(time, _)| *time <= t).unwrap_or(&posed[0]).1
        })
        .collect()
}

#[test]
fn record_export_train_track_on_the_twin() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let run_dir = d.join("run");
    ok(&[
        "run",
        SCENARIO,
        "--duration",
        SECONDS,
        "--method",
        "lm",
        "--no-recording",
        "--json",
        "--out",
        s(&run_dir),
    ]);
    let calibration = run_dir.join("calibration.toml");
    assert!(calibration.is_file());

    // record from the twin, then export: the paper's 10 Hz files.
    let rec = d.join("m1.mcap");
    let mut args = record_twin(SECONDS, &rec);
    args.extend(["--calibration", s(&calibration), "--json"].map(String::from));
    let summary = ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let summary: serde_json::Value = serde_json::from_str(&summary).unwrap();
    // 45 s of a 10 Hz camera is 450 frames; the bound leaves room for the sensor's dropped frames.
    assert!(summary["messages"]["images"].as_u64().unwrap() >= 440, "{summary}");
    python_reader(&rec, &summary);
    let export = d.join("export");
    let doc: serde_json::Value =
        serde_json::from_str(&ok(&["export", s(&rec), "--out", s(&export), "--json"])).unwrap();
    let rows = doc["stats"]["rows"].as_u64().unwrap();
    // At most one row per 0.1 s of the 45 s (451 with both ends); from the first multiple of 0.1 s after the
    // first frame arrived (0.09 s), 449 without drops.
    assert!((440..=451).contains(&rows), "{doc}");
    assert!(doc["truncated"].is_null());

    // train the paper's SNFIR on the export, track the recording with it.
    let model = d.join("models/m1.model.toml");
    ok(&[
        "train",
        "--dataset",
        s(&export),
        "--process",
        "milling-1",
        "--method",
        "snfir-paper",
        "--out",
        s(&model),
    ]);
    assert!(d.join("models/m1.snfir.toml").is_file());
    let mcap = format!("mcap:{}", rec.display());
    // `track` on the recording, one JSON line a frame into `name`, keeping markers from frame to frame as
    // the scenario's pipeline does (`[sensor] keep_markers`, on by default).
    let track_into = |name: &str, flag: &str| {
        let jsonl = d.join(name);
        let out = format!("jsonl:{}", jsonl.display());
        let summary = ok(&[
            "track",
            "--camera",
            &mcap,
            "--robot",
            &mcap,
            "--model",
            s(&model),
            "--out",
            &out,
            "--keep-markers",
            flag,
        ]);
        (lines(&jsonl), summary)
    };
    let (track, summary) = track_into("track.jsonl", "--json");
    let summary: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert_eq!(track.len() as u64, summary["frames"].as_u64().unwrap());
    assert_eq!(summary["dropped_frames"], 0);
    let corrected = track.iter().filter(|l| !l["corrected"].is_null()).count();
    // Only a frame without a pose, or before the first robot message, goes uncorrected: a few at most.
    assert!(corrected as f64 > 0.95 * track.len() as f64, "{corrected} of {}", track.len());
    assert!(track.iter().all(|l| l["latency_ms"]["total"].as_f64().unwrap() >= 0.0));

    // The LM poses are run's, bit for bit, on the same frames.
    let run_lm = millpose_core::dataset::read_rows(&run_dir.join("Camera_LM_Milling_1.mat")).unwrap();
    let from_track = sampled_like_run(&track, run_lm.len());
    let differing =
        run_lm.iter().zip(&from_track).filter(|(a, b)| a.map(f64::to_bits) != b.map(f64::to_bits)).count();
    assert_eq!(
        differing,
        0,
        "{differing} of {} samples differ from run's: {:?} vs {:?}",
        run_lm.len(),
        &run_lm[..3],
        &from_track[..3]
    );

    // Searching around the target's last projection (the default) gives the whole frames' poses, bit for
    // bit; nearly every frame after the first is searched in a region.
    let regions = summary["search"]["in_region"].as_u64().unwrap();
    assert!(regions as f64 > 0.9 * track.len() as f64, "{summary}");
    let (whole, _) = track_into("whole.jsonl", "--whole-frames");
    assert_eq!(whole.len(), track.len());
    assert!(track.iter().zip(&whole).all(|(a, b)| a["lm"] == b["lm"]), "whole frames give other LM poses");

    // The same frames as files: folder: + mat: + csv:.
    let frames = d.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    let mut camera = McapCamera::open(&rec, "rec").unwrap();
    let mut rows_csv = Vec::new();
    while let Some(f) = camera.next_frame().unwrap() {
        f.image.save_png(&frames.join(format!("frame_{:06}.png", f.index))).unwrap();
        rows_csv.push((
            f.index,
            (f.device_time_s * 1e9).round() as i64,
            (f.time_s * 1e9).round() as i64,
            f.exposure_us,
        ));
    }
    std::fs::write(frames.join("frames.csv"), millpose_core::sources::folder::frames_csv(&rows_csv)).unwrap();
    let mut tracker = McapTracker::open(&rec, "rec").unwrap();
    let mut csv = format!("{}\n", tracker_csv::HEADER);
    while let Some(m) = tracker.next_measurement().unwrap() {
        csv.push_str(&tracker_csv::line(&m));
        csv.push('\n');
    }
    let tracker_file = d.join("tracker.csv");
    std::fs::write(&tracker_file, csv).unwrap();
    let folder = format!("folder:{}", frames.display());
    let mat = format!("mat:{}", export.join("Torques_Milling_1.mat").display());
    let rec2 = d.join("files.mcap");
    ok(&[
        "record",
        "--camera",
        &folder,
        "--robot",
        &mat,
        "--tracker",
        &format!("csv:{}", tracker_file.display()),
        "--calibration",
        s(&calibration),
        "--out",
        s(&rec2),
    ]);
    let doc: serde_json::Value =
        serde_json::from_str(&ok(&["export", s(&rec2), "--out", s(&d.join("export2")), "--json"])).unwrap();
    // The same 45 s from files (the torques at the dataset's 10 Hz): about as many rows as the twin's export.
    assert!(doc["stats"]["rows"].as_u64().unwrap() > 400, "{doc}");
    let jsonl2 = d.join("track2.jsonl");
    ok(&[
        "track",
        "--camera",
        &folder,
        "--robot",
        &mat,
        "--calibration",
        s(&calibration),
        "--model",
        s(&model),
        "--out",
        &format!("jsonl:{}", jsonl2.display()),
        "--keep-markers",
    ]);
    let track2 = lines(&jsonl2);
    assert_eq!(track2.len(), track.len());
    assert!(track.iter().zip(&track2).all(|(a, b)| a["lm"] == b["lm"]), "folder frames give other LM poses");

    bad_input(d, &rec, &calibration, &frames, &model);
}

/// The PyPI `mcap` reader (in `$MILLPOSE_PYTHON`'s environment, which `.ci/run` makes) opens the
/// recording and finds every message `record` counted.
fn python_reader(rec: &Path, summary: &serde_json::Value) {
    let python = std::env::var("MILLPOSE_PYTHON").unwrap_or_else(|_| "python3".to_string());
    let has = Command::new(&python).args(["-c", "import mcap"]).output().is_ok_and(|o| o.status.success());
    if !has {
        eprintln!("skipping the PyPI mcap reader: `{python}` has no mcap module (pip install mcap==1.6.0)");
        return;
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/mcap_topics.py");
    let out = Command::new(&python).args([script, s(rec)]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let read: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let m = &summary["messages"];
    assert_eq!(read["counts"]["/camera/image"], m["images"], "{read}");
    assert_eq!(read["counts"]["/robot/state"], m["robot"], "{read}");
    assert_eq!(read["counts"]["/tracker/pose"], m["tracker"], "{read}");
    assert_eq!(read["counts"]["/pose/lm"], m["lm"], "{read}");
    assert_eq!(read["schemas"]["foxglove.RawImage"], "jsonschema");
}

fn bad_input(d: &Path, rec: &Path, calibration: &Path, frames: &Path, model: &Path) {
    let mcap = format!("mcap:{}", rec.display());
    fails(&["track", "--camera", "rtsp://cam", "--robot", &mcap], "unknown scheme `rtsp`");
    fails(&["track", "--camera", "csv:x.csv", "--robot", &mcap], "cannot deliver camera data");
    fails(&["track", "--camera", "mcap:/no/such.mcap", "--robot", &mcap], "/no/such.mcap");
    fails(&["export", "/no/such.mcap", "--out", s(&d.join("x"))], "no such recording");
    let junk = d.join("junk.mcap");
    std::fs::write(&junk, "not a recording").unwrap();
    fails(&["export", s(&junk), "--out", s(&d.join("x"))], "not a readable MCAP recording");

    // Frames of another size than the calibration's camera.
    let text = std::fs::read_to_string(calibration).unwrap();
    let width = text.lines().find(|l| l.starts_with("width")).unwrap().to_string();
    let small = d.join("small.toml");
    std::fs::write(&small, text.replace(&width, "width = 320")).unwrap();
    let folder = format!("folder:{}", frames.display());
    fails(
        &["track", "--camera", &folder, "--robot", &mcap, "--calibration", s(&small)],
        "the calibration's camera 320 x",
    );

    // Host times going backwards.
    let back = d.join("backwards");
    std::fs::create_dir_all(&back).unwrap();
    for i in 0..2 {
        std::fs::copy(frames.join(format!("frame_{i:06}.png")), back.join(format!("frame_{i:06}.png")))
            .unwrap();
    }
    std::fs::write(
        back.join("frames.csv"),
        "index,device_ts_ns,host_ts_ns,exposure_us\n0,0,200000000,500\n1,100000000,100000000,500\n",
    )
    .unwrap();
    fails(
        &[
            "track",
            "--camera",
            &format!("folder:{}", back.display()),
            "--robot",
            &mcap,
            "--calibration",
            s(calibration),
        ],
        "goes backwards",
    );

    // A model for another input layout.
    let other = model.with_file_name("other.model.toml");
    std::fs::write(&other, std::fs::read_to_string(model).unwrap().replace("\"tau6\"", "\"tau7\"")).unwrap();
    fails(&["track", "--camera", &mcap, "--robot", &mcap, "--model", s(&other)], "input layout");

    // A calibration whose target is a file beside it: the recording keeps it inline and stands alone.
    use millpose_core::io::calibration::{CALIBRATION_FORMAT, CalibrationFile, TargetEntry};
    let c = millpose_core::io::calibration::load(calibration).unwrap();
    let by_path = d.join("by-path");
    std::fs::create_dir_all(&by_path).unwrap();
    c.target.save(&by_path.join("t.toml")).unwrap();
    let file = CalibrationFile {
        format: CALIBRATION_FORMAT.to_string(),
        target: TargetEntry::Path("t.toml".to_string()),
        camera: millpose_core::camera::CameraFile::from(&c.camera),
        fb_from_camera: millpose_core::io::PoseMm::of(&c.fb_from_camera),
        target_from_tool: millpose_core::io::PoseMm::of(&c.target_from_tool),
    };
    let with_path = by_path.join("calibration.toml");
    std::fs::write(&with_path, toml::to_string(&file).unwrap()).unwrap();

    // A recording without a tracker cannot be exported to truth.
    let no_tracker = d.join("no-tracker.mcap");
    ok(&[
        "record",
        "--camera",
        &folder,
        "--robot",
        &mcap,
        "--calibration",
        s(&with_path),
        "--duration",
        "2",
        "--out",
        s(&no_tracker),
    ]);
    let short = format!("mcap:{}", no_tracker.display());
    let tracked = ok(&["track", "--camera", &short, "--robot", &short]);
    // 2 s of a 10 Hz camera: 20 frames or 21, each a line.
    assert!(tracked.lines().count() >= 20 && tracked.contains("\"lm\":{"), "{tracked}");

    // The same lines as datagrams to a listener on this machine, one per frame.
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    socket.set_read_timeout(Some(std::time::Duration::from_secs(5))).unwrap();
    let udp = format!("udp:{}", socket.local_addr().unwrap());
    let summary: serde_json::Value =
        serde_json::from_str(&ok(&["track", "--camera", &short, "--robot", &short, "--out", &udp, "--json"]))
            .unwrap();
    let mut buffer = vec![0u8; 65536];
    let (mut received, mut previous) = (0, None);
    while let Ok(n) = socket.recv(&mut buffer) {
        let line: serde_json::Value = serde_json::from_slice(&buffer[..n]).unwrap();
        let frame = line["frame"].as_u64();
        assert!(frame > previous, "datagrams in frame order: {frame:?} after {previous:?}");
        previous = frame;
        received += 1;
        if received == summary["frames"].as_u64().unwrap() {
            break;
        }
    }
    assert_eq!(received, summary["frames"].as_u64().unwrap());

    // The live view written to a rerun recording; a bad viewer address refused.
    let rrd = d.join("track.rrd");
    ok(&[
        "track",
        "--camera",
        &short,
        "--robot",
        &short,
        "--out",
        &format!("jsonl:{}", d.join("v.jsonl").display()),
        "--rerun-save",
        s(&rrd),
    ]);
    // A recording with content: one frame with its image is about 140 kB (measured), so this checks only
    // that the view was written, not what it holds.
    assert!(std::fs::metadata(&rrd).unwrap().len() > 10_000);
    fails(
        &["track", "--camera", &short, "--robot", &short, "--rerun-connect", "nowhere"],
        "not a viewer's address",
    );
    fails(&["export", s(&no_tracker), "--out", s(&d.join("x"))], "no valid tracker measurements");
}

/// `record`'s arguments for every stream of the twin of [`SCENARIO`], for `seconds`, into `out`.
fn record_twin(seconds: &str, out: &Path) -> Vec<String> {
    let twin = format!("twin:{SCENARIO}");
    let args = [
        "record",
        "--camera",
        &twin,
        "--robot",
        &twin,
        "--tracker",
        &twin,
        "--duration",
        seconds,
        "--out",
        s(out),
    ];
    args.map(String::from).to_vec()
}

#[test]
fn a_recording_killed_mid_run_is_read_to_its_last_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let rec: PathBuf = dir.path().join("killed.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_millpose"))
        .args(record_twin("600", &rec))
        .env("LP_NUM_THREADS", "1")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while std::fs::metadata(&rec).map_or(0, |m| m.len()) < 4 << 20 {
        assert!(started.elapsed().as_secs() < 120, "the recording did not grow");
        assert!(child.try_wait().unwrap().is_none(), "record ended before it was killed");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let doc: serde_json::Value =
        serde_json::from_str(&ok(&["export", s(&rec), "--out", s(&dir.path().join("export")), "--json"]))
            .unwrap();
    // 4 MB of chunks hold about 20 frames (200 kB each): at least a second of rows survives the kill.
    assert!(doc["stats"]["rows"].as_u64().unwrap() >= 10, "{doc}");
    assert!(!doc["truncated"].is_null(), "a killed recording ends early: {doc}");
}
