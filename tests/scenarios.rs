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

    // Each correction method's gain over the LM pose, trained on the largest split (a short run's 30 % split
    // is too short for the paper's 325-column SNFIR library), lies in a band: at least 10 %, and at most 95 %,
    // since a twin whose error every method removes is too easy (the real cell's gains over whole processes:
    // 49-73 %). Measured on the runs below with the cell of issue 17 (the drives' friction, the camera's
    // latency, focus breathing, the registration through the pipeline, hand-glued faces with their wedges
    // resting on them, the camera along the reach, markers kept from frame to frame; docs/scenarios.md,
    // "Measured"): EKF 37-83 %, paper-mode SNFIR 22-86 % over two minutes; over five minutes milling-yaw
    // 47 % and 78 %, hole-milling 93 % and 94.8 % (the synthetic helix is still nearly too easy).
    let last_split = |m: &MethodReport| m.splits.last().unwrap().metric.et_mm;
    let lm_last = last_split(lm);
    for m in doc.processes[0].methods.iter().filter(|m| m.method != MethodName::Lm) {
        let gain = 1.0 - last_split(m) / lm_last;
        assert!((0.1..=0.95).contains(&gain), "{name}: {} gains {gain:.3} over LM's {lm_last} mm", m.method);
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
    let Recording { entities, blueprint, activated } = read_recording(&rrd);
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
        "/world/camera/image/true_corners",
        "/detection/markers",
        "/detection/reprojection_rms_px",
        "/report/table",
    ] {
        assert!(entities.contains(expected), "{expected} missing from the recording: {entities:?}");
    }
    // Methods not run leave nothing behind.
    assert!(!entities.iter().any(|e| e.contains("lstm")), "{entities:?}");

    // It opens as the dashboard: a blueprint, activated, with its eight views by name, each showing an
    // entity group the recording has, and each plot's time axis over the whole run.
    assert!(activated, "the blueprint is not activated");
    let views: Vec<&String> =
        blueprint.keys().filter(|p| p.matches('/').count() == 2 && p.starts_with("/view/")).collect();
    assert_eq!(views.len(), 8, "{:?}", blueprint.keys().collect::<Vec<_>>());
    let text: String = blueprint.values().cloned().collect();
    for (name, origin) in [
        ("Cell: robot, target, camera, tool paths", "/world"),
        ("Tool paths: truth, LM and each method", "/world/trajectories"),
        ("Camera: detected (cyan) and true (yellow) corners", "/world/camera/image"),
        ("Position error against the tracker (mm)", "/errors/position_mm"),
        ("Rotation error against the tracker (deg)", "/errors/rotation_deg"),
        ("Markers detected per frame", "/detection/markers"),
        ("Reprojection RMS of the LM pose (px)", "/detection/reprojection_rms_px"),
        ("Results", "/report/table"),
    ] {
        assert!(text.contains(name), "no view named {name:?}");
        assert!(entities.iter().any(|e| e.starts_with(origin)), "the view {name:?} would be empty");
    }
    let axes = blueprint.keys().filter(|p| p.ends_with("/TimeAxis")).count();
    assert_eq!(axes, 4, "one time axis a plot");
    assert!(blueprint.contains_key("/viewport") && blueprint.contains_key("/time_panel"));
}

/// What a rerun recording holds: the entity paths of its data, its blueprint's entities with their chunks
/// as text, and whether the blueprint is activated.
struct Recording {
    entities: BTreeSet<String>,
    blueprint: std::collections::BTreeMap<String, String>,
    activated: bool,
}

fn read_recording(path: &PathBuf) -> Recording {
    use rerun::external::re_log_encoding::DecoderApp;
    use rerun::log::{Chunk, LogMsg};
    let reader = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let mut out = Recording { entities: BTreeSet::new(), blueprint: Default::default(), activated: false };
    for msg in DecoderApp::decode_eager(reader).unwrap() {
        match msg.unwrap() {
            LogMsg::ArrowMsg(store, arrow) => {
                let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
                let entity = chunk.entity_path().to_string();
                if store.kind() == rerun::StoreKind::Blueprint {
                    out.blueprint.entry(entity).or_default().push_str(&chunk.to_string());
                } else {
                    out.entities.insert(entity);
                }
            }
            LogMsg::BlueprintActivationCommand(command) => out.activated |= command.make_active,
            LogMsg::SetStoreInfo(_) => {}
        }
    }
    out
}

#[test]
fn the_other_processes_meet_their_kpis() {
    let dir = tempfile::tempdir().unwrap();
    // Milling-yaw turns the target through 60 deg: two minutes do not show its correctors every face it
    // turns to, five do. Hole-milling repeats its turns (94 x 94 x 40 mm over five minutes), where the twin's
    // error is nearly a function of the pose: over two minutes, validated on the last 36 s, paper-mode SNFIR
    // removes 93 % of it; over five, 94.8 % (near the bound, which this test is there to guard).
    for (name, seconds) in [
        ("milling-2", "120"),
        ("hole-milling", "300"),
        ("milling-roll", "120"),
        ("milling-yaw", "300"),
        ("milling-pitch", "120"),
    ] {
        let out = dir.path().join(name);
        let doc = run(name, seconds, "lm,ekf,snfir-paper", &out, &["--no-recording"]);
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

    // The same cell with a pipeline that does not keep markers from frame to frame (the default keeps
    // them): fewer markers a frame (the oblique ones its search finds in some frames only).
    let plain_dir = dir.path().join("plain");
    let doc_p = run(
        "hole-milling",
        "15",
        "lm",
        &plain_dir,
        &["--no-recording", "--set", "sensor.keep_markers=false"],
    );
    let (plain, keeping) = (doc_p.detection.unwrap(), doc_b.detection.unwrap());
    assert_eq!(plain.search.kept_markers, 0);
    assert!(keeping.search.kept_markers >= keeping.frames, "{keeping:?}");
    assert!(keeping.markers_per_frame.mean > plain.markers_per_frame.mean + 1.0, "{keeping:?}");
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

#[test]
fn the_recording_streams_to_a_viewer_and_bad_addresses_are_refused() {
    use std::io::Read;
    // A stand-in for a viewer on 127.0.0.1: it takes the connection and reads what arrives. A real viewer
    // answers the gRPC handshake; this one does not, and the run must still end, its file complete.
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let server = std::thread::spawn(move || {
        let (mut stream, _) = listener.accept().unwrap();
        stream.set_read_timeout(Some(std::time::Duration::from_secs(30))).unwrap();
        let mut received = vec![0u8; 24];
        stream.read_exact(&mut received).map(|()| received)
    });
    let dir = tempfile::tempdir().unwrap();
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let doc = run("milling-1", "10", "lm", &dir.path().join("live"), &[&format!("--rerun-connect={url}")]);
    assert_eq!(doc.processes[0].methods.len(), 1);
    let received = server.join().unwrap().expect("the run connected and sent nothing");
    assert!(received.starts_with(b"PRI * HTTP/2.0"), "not a gRPC client's preface: {received:?}");
    assert!(read_recording(&dir.path().join("live/milling-1.rrd")).activated);

    let file = scenario("milling-1");
    for bad in ["http://127.0.0.1:9876", "not a url"] {
        let output = millpose(&["run", &file, "--duration", "5", &format!("--rerun-connect={bad}")]);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains("not a viewer's address") && stderr.contains("rerun+http://"), "{stderr}");
    }
    let output = millpose(&["run", &file, "--no-recording", "--rerun-connect"]);
    assert!(String::from_utf8_lossy(&output.stderr).contains("cannot be used with"));
}

#[test]
fn set_changes_fields_as_the_file_would_and_checks_them_alike() {
    let file = scenario("milling-1");
    let resolved = |sets: &[&str]| {
        let mut args = vec!["run", file.as_str(), "--print-config"];
        for s in sets {
            args.extend(["--set", s]);
        }
        millpose(&args)
    };
    let out = resolved(&["errors.camera_to_base_mm=2.5", "seed=7", "camera.distance_mm=2500", "name=m1-far"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let table: toml::Table = toml::from_str(&String::from_utf8_lossy(&out.stdout)).unwrap();
    assert_eq!(table["name"].as_str(), Some("m1-far"));
    assert_eq!(table["seed"].as_integer(), Some(7));
    assert_eq!(table["errors"]["camera_to_base_mm"].as_float(), Some(2.5));
    assert_eq!(table["camera"]["distance_mm"].as_float(), Some(2500.0));
    // The untouched fields keep the file's values.
    let plain: toml::Table = toml::from_str(&String::from_utf8_lossy(&resolved(&[]).stdout)).unwrap();
    assert_eq!(table["process"], plain["process"]);
    assert_eq!(table["errors"]["camera_to_base_deg"], plain["errors"]["camera_to_base_deg"]);
    // The drives' friction is part of the resolved file, with its default.
    assert_eq!(plain["drives"]["coulomb_friction_nm"].as_array().map(Vec::len), Some(6));
    for (set, says) in [
        ("errors.bogus=1", "unknown field `bogus`"),
        ("errors.camera_to_base_mm=-1", "camera_to_base_mm = -1"),
        ("seed=abc", "expected u64"),
        ("duration_s.x=1", "duration_s is a value, not a section"),
        ("nokey", "section.field=value"),
        ("a..b=1", "not a dotted path"),
        ("name=../../x", "file name"),
        ("drives.friction_transition_rad_s=0", "friction_transition_rad_s = 0"),
        ("drives.coulomb_friction_nm=[1, 2, 3, 4, 5, -6]", "coulomb_friction_nm: -6"),
        ("drives.coulomb_friction_nm=[1, 2]", "expected an array of length 6"),
    ] {
        let out = resolved(&[set]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{set}: {stderr}");
        assert!(stderr.contains(says), "{set}: {stderr}");
    }
}
