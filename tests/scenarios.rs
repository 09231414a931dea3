//! The scenarios end to end, as CI runs them: short versions of the six processes through `millpose run`,
//! with accuracy KPIs, the recording's contents, the dataset files read back by `evaluate`, and determinism.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use millpose_core::correct::MethodName;
use millpose_core::io::report::{MethodReport, ReportDocument};

fn millpose(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_millpose")).args(args).output().unwrap()
}

fn scenario(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios").join(format!("{name}.toml")).display().to_string()
}

/// Runs `name` for `seconds` with `methods` into `out`; returns the JSON document.
fn run(name: &str, seconds: &str, methods: &str, out: &Path, extra: &[&str]) -> ReportDocument {
    let out_s = out.display().to_string();
    let file = scenario(name);
    let mut args = vec!["run", &file, "--duration", seconds, "--method", methods, "--out", &out_s, "--json"];
    args.extend_from_slice(extra);
    let output = millpose(&args);
    assert!(output.status.success(), "{name}: {}", String::from_utf8_lossy(&output.stderr));
    serde_json::from_slice(&output.stdout).unwrap()
}

fn method(doc: &ReportDocument, name: MethodName) -> &MethodReport {
    doc.processes[0].method(name).unwrap()
}

/// The KPIs every scenario must meet on its short version.
fn check_kpis(name: &str, doc: &ReportDocument) {
    let d = doc.detection.as_ref().unwrap();
    let frames = d.frames;
    assert!(frames > 0, "{name}: no frames");
    let with_pose = d.frames_with_pose;
    assert!(with_pose as f64 >= 0.98 * frames as f64, "{name}: {with_pose} of {frames} frames gave a pose");
    let clear_rate = d.clear_detection_rate;
    assert!(clear_rate >= 0.97, "{name}: clear detection rate {clear_rate}");
    assert!(d.markers_per_frame.mean >= 4.0, "{name}: {d:?}");
    // Partly hidden markers seen at grazing angles are sometimes misread as ids the target does not have
    // (the pose estimator ignores them); they stay rare.
    let false_detections = d.truth.false_detections;
    assert!(
        false_detections * 50 <= frames,
        "{name}: {false_detections} false detections in {frames} frames"
    );

    // The LM pose is wrong for physical reasons by about what the real cell's is (the paper: 2.3-8.6 mm,
    // 0.2-1.3 deg), with a margin for the short runs and the drawn errors.
    let lm = method(doc, MethodName::Lm);
    let (et, er) = (lm.metric.et_mm, lm.metric.er_deg);
    assert!((1.0..15.0).contains(&et), "{name}: LM E_T {et} mm");
    assert!((0.05..2.0).contains(&er), "{name}: LM E_R {er} deg");

    // The tracker is the AT960: micrometres.
    let um = doc.tracker.unwrap().position_um_mean;
    assert!((1.0..50.0).contains(&um), "{name}: tracker error {um} um");

    // Each correction method improves on the LM pose when trained on the largest split (a short run's 30 %
    // split is too short for the paper's 325-column SNFIR library).
    let last_split = |m: &MethodReport| m.splits.last().unwrap().metric.et_mm;
    let lm_last = last_split(lm);
    for m in doc.processes[0].methods.iter().filter(|m| m.method != MethodName::Lm) {
        let m_et = last_split(m);
        assert!(
            m_et < 0.8 * lm_last,
            "{name}: {} E_T {m_et} mm is not clearly below LM's {lm_last}",
            m.method
        );
    }
    // The EKF improves on all three splits.
    let ekf = method(doc, MethodName::Ekf).metric.et_mm;
    assert!(ekf < 0.8 * et, "{name}: EKF E_T {ekf} mm vs LM {et} mm");
}

#[test]
fn milling_1_end_to_end_with_recording_and_dataset_files() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m1");
    let doc = run("milling-1", "120", "lm,ekf,snfir-paper", &out, &[]);
    check_kpis("milling-1", &doc);

    // `evaluate` reads the streams unchanged and gets the same LM figures.
    let out_s = out.display().to_string();
    let output =
        millpose(&["evaluate", "--dataset", &out_s, "--process", "milling-1", "--method", "lm", "--json"]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let evaluated: ReportDocument = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(evaluated.processes[0].methods[0].metric.et_mm, method(&doc, MethodName::Lm).metric.et_mm);
    assert_eq!(evaluated.processes[0].rows, doc.processes[0].rows);

    // Plots and the report are there.
    assert!(out.join("milling-1_position.png").is_file());
    let report: ReportDocument = millpose_core::io::read_json(&out.join("report.json")).unwrap();
    assert_eq!(report.processes, doc.processes);

    // The recording holds the robot, target, camera with images and corners, trajectories and errors.
    let rrd = out.join("milling-1.rrd");
    let entities = recording_entities(&rrd);
    for expected in [
        "/world/robot/link_0",
        "/world/robot/link_6",
        "/world/target",
        "/world/camera",
        "/world/camera/image",
        "/world/camera/image/corners",
        "/world/trajectories/truth",
        "/world/trajectories/lm",
        "/world/trajectories/snfir-paper",
        "/world/trajectories/ekf",
        "/world/tool/snfir-paper",
        "/errors/position_mm/lm",
        "/errors/rotation_deg/snfir-paper",
    ] {
        assert!(entities.contains(expected), "{expected} missing from the recording: {entities:?}");
    }
}

/// Entity paths in a rerun recording.
fn recording_entities(path: &PathBuf) -> BTreeSet<String> {
    use rerun::external::re_log_encoding::DecoderApp;
    use rerun::log::{Chunk, LogMsg};
    let reader = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let mut entities = BTreeSet::new();
    for msg in DecoderApp::decode_eager(reader).unwrap() {
        if let LogMsg::ArrowMsg(_, arrow) = msg.unwrap() {
            let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
            entities.insert(chunk.entity_path().to_string());
        }
    }
    entities
}

#[test]
fn the_other_processes_meet_their_kpis() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["milling-2", "hole-milling", "milling-roll", "milling-yaw", "milling-pitch"] {
        let out = dir.path().join(name);
        let doc = run(name, "120", "lm,ekf,snfir-paper", &out, &["--no-recording"]);
        check_kpis(name, &doc);
    }
}

#[test]
fn same_scenario_and_seed_give_the_same_bits() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    // Frames rendered on one thread or on three (each with its own renderer) are the same frames.
    let doc_a = run("hole-milling", "15", "lm,snfir", &a, &["--no-recording", "--render-threads", "3"]);
    let doc_b = run("hole-milling", "15", "lm", &b, &["--no-recording", "--render-threads", "1"]);
    assert_eq!(doc_a.scenario.as_ref().unwrap().render_threads, 3);
    // A run too short for a method leaves it out and says so.
    let skipped = doc_a.skipped_methods.as_ref().unwrap();
    assert_eq!(skipped[0].method, MethodName::Snfir, "{skipped:?}");
    assert_eq!(doc_a.processes[0].methods.len(), 1);
    for file in ["Camera_LM_Milling_3.mat", "Ground_Truth_Milling_3.mat", "Torques_Milling_3.mat"] {
        let (x, y) = (std::fs::read(a.join(file)).unwrap(), std::fs::read(b.join(file)).unwrap());
        assert!(x == y, "{file} differs between two runs");
    }
    assert_eq!(doc_a.detection, doc_b.detection);
    assert_eq!(method(&doc_a, MethodName::Lm).metric, method(&doc_b, MethodName::Lm).metric);
}

#[test]
fn bad_scenarios_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "name = \"x\"\nprocess = \"milling-1\"\nduration_s = 10.0\n[errors]\nfocal_length_rel = -1.0\n",
    )
    .unwrap();
    let output = millpose(&["run", &bad.display().to_string(), "--out", &dir.path().display().to_string()]);
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("focal_length_rel"), "{stderr}");

    std::fs::write(
        &bad,
        "name = \"x\"\nprocess = \"milling-1\"\nduration_s = 10.0\n[evaluation]\nmethods = [\"magic\"]\n",
    )
    .unwrap();
    let output = millpose(&["run", &bad.display().to_string(), "--out", &dir.path().display().to_string()]);
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("magic"), "{stderr}");

    std::fs::write(&bad, "name = \"x\"\nprocess = \"milling-1\"\nduration_s = 10.0\ncolour = 3\n").unwrap();
    let output = millpose(&["run", &bad.display().to_string(), "--out", &dir.path().display().to_string()]);
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("colour"), "{stderr}");
}
