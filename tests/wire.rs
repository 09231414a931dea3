//! The live loop on the wire: `serve` plays the twin's cell on 127.0.0.1 (an RSI controller, a tracker
//! bridge, a camera writing a folder; then a KukaVarProxy), `record` and `track` read it through the
//! adapters (`rsi:`, `tcp:`, `kvp:`, `folder:DIR?follow`), every injected fault is counted on the reading
//! side, and the corrected poses agree with the in-process run's within what the wire's timing explains.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

use std::collections::HashMap;
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};

const SCENARIO: &str = "scenarios/milling-1.toml";
/// The recorded run, s (enough rows for the EKF's training).
const RECORD_S: &str = "20";
/// The tracked run, s.
const TRACK_S: &str = "10";
const FAULTS: &str =
    "loss=0.01,late=0.005,duplicate=0.005,reorder=0.005,malformed@4,disconnect@8,camera_drop=0.03";

fn command(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_millpose"));
    c.args(args).env("LP_NUM_THREADS", "1");
    c
}

fn ok(args: &[&str]) -> String {
    let out = command(args).output().unwrap();
    assert!(out.status.success(), "millpose {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

fn spawn(args: &[&str]) -> Child {
    command(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
}

fn finished(child: Child, what: &str) -> serde_json::Value {
    let out: Output = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{what} failed:\n{err}");
    assert!(!err.contains("panicked"), "{err}");
    serde_json::from_slice(&out.stdout).unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A port free on 127.0.0.1 now (the OS's choice; the listener is closed at once).
fn free_port(udp: bool) -> u16 {
    if udp {
        std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
    } else {
        std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
    }
}

fn link<'a>(summary: &'a serde_json::Value, prefix: &str) -> &'a serde_json::Value {
    summary["links"]
        .as_array()
        .unwrap()
        .iter()
        .find(|l| l["source"].as_str().unwrap().starts_with(prefix))
        .unwrap()
}

fn count(link: &serde_json::Value, name: &str) -> u64 {
    link["counts"].get(name).and_then(serde_json::Value::as_u64).unwrap_or(0)
}

fn track_lines(path: &Path) -> HashMap<u64, serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .map(|l| (l["frame"].as_u64().unwrap(), l))
        .collect()
}

fn position(pose: &serde_json::Value) -> [f64; 3] {
    ["x_mm", "y_mm", "z_mm"].map(|k| pose[k].as_f64().unwrap())
}

#[test]
fn serve_record_export_train_track_on_the_wire() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The cell's calibration as `run` writes it (serve writes the same into its frames folder).
    let run = d.join("run");
    ok(&["run", SCENARIO, "--duration", RECORD_S, "--method", "lm", "--no-recording", "--out", s(&run)]);
    let calibration = run.join("calibration.toml");

    // record over RSI, the tracker bridge and a followed folder, while serve injects faults.
    let (rsi, tracker) = (free_port(true), free_port(false));
    let cell = d.join("cell");
    let rec = d.join("cell.mcap");
    let camera = format!("folder:{}?follow&idle_s=3", cell.display());
    let rsi_uri = format!("rsi:127.0.0.1:{rsi}");
    let tracker_uri = format!("tcp:127.0.0.1:{tracker}");
    let record = spawn(&[
        "record",
        "--camera",
        &camera,
        "--robot",
        &rsi_uri,
        "--tracker",
        &tracker_uri,
        "--calibration",
        s(&calibration),
        "--out",
        s(&rec),
        "--json",
    ]);
    std::thread::sleep(std::time::Duration::from_millis(300));
    let serve: serde_json::Value = serde_json::from_str(&ok(&[
        "serve",
        SCENARIO,
        "--duration",
        RECORD_S,
        "--rsi",
        &format!("127.0.0.1:{rsi}"),
        "--tracker",
        &tracker.to_string(),
        "--frames",
        s(&cell),
        "--faults",
        FAULTS,
        "--json",
    ]))
    .unwrap();
    let recorded = finished(record, "record");
    assert_eq!(std::fs::read(&calibration).unwrap(), std::fs::read(cell.join("calibration.toml")).unwrap());

    // Every injected fault is counted where the PC sees it.
    let injected = &serve["rsi"];
    assert!(injected["stopped"].is_null(), "{serve}");
    let seen = link(&recorded, "rsi:");
    eprintln!("serve injected: {}\nrecord's links: {}", serve, recorded["links"]);
    for (pc, controller) in [
        ("lost", "lost"),
        ("duplicates", "duplicated"),
        ("out_of_order", "reordered"),
        ("malformed", "malformed"),
    ] {
        assert_eq!(count(seen, pc), injected[controller].as_u64().unwrap(), "{pc}: {seen} against {serve}");
    }
    assert!(injected["lost"].as_u64().unwrap() > 0 && injected["reordered"].as_u64().unwrap() > 0, "{serve}");
    assert!(count(seen, "late_telegrams") >= injected["late"].as_u64().unwrap(), "{seen} against {serve}");
    assert_eq!(
        count(seen, "telegrams"),
        injected["telegrams"].as_u64().unwrap() + 1,
        "{seen}: + the malformed one"
    );
    // The reply leaves well inside the cycle.
    assert!(seen["times_ms"]["reply_p99_ms"].as_f64().unwrap() < 4.0, "{seen}");
    let bridge = link(&recorded, "tcp:");
    assert_eq!(count(bridge, "reconnects"), 1, "{bridge}");
    assert_eq!(serve["tracker"]["disconnected"], 1, "{serve}");
    let folder = link(&recorded, "folder:");
    let camera_dropped =
        serve["camera"]["dropped"].as_u64().unwrap() + serve["camera"]["sensor_dropped"].as_u64().unwrap();
    assert_eq!(count(folder, "dropped"), camera_dropped, "{folder} against {serve}");
    assert_eq!(count(folder, "frames"), serve["camera"]["frames_written"].as_u64().unwrap());
    assert_eq!(recorded["messages"]["images"].as_u64().unwrap(), count(folder, "frames"));

    // export and train on what the wire delivered.
    let export = d.join("export");
    let doc: serde_json::Value =
        serde_json::from_str(&ok(&["export", s(&rec), "--out", s(&export), "--json"])).unwrap();
    let rows = doc["stats"]["rows"].as_u64().unwrap();
    // 20 s at 10 Hz is 200 rows (201 with both ends); the export starts once every stream has delivered,
    // and the injected camera drops hold an LM pose: up to 2 s of the start may go.
    eprintln!("export: {rows} rows");
    assert!((180..=201).contains(&rows), "{doc}");
    let model = d.join("models/m1.model.toml");
    ok(&["train", "--dataset", s(&export), "--process", "milling-1", "--method", "ekf", "--out", s(&model)]);

    // track through KukaVarProxy and a followed folder, the proxy dropping its connection once.
    let kvp = free_port(false);
    let cell2 = d.join("cell2");
    let wire_track = d.join("wire.jsonl");
    let camera2 = format!("folder:{}?follow&idle_s=3", cell2.display());
    let kvp_uri = format!("kvp:127.0.0.1:{kvp}?reconnect_s=1");
    let track = spawn(&[
        "track",
        "--camera",
        &camera2,
        "--robot",
        &kvp_uri,
        "--calibration",
        s(&calibration),
        "--model",
        s(&model),
        "--out",
        &format!("jsonl:{}", wire_track.display()),
        "--json",
    ]);
    std::thread::sleep(std::time::Duration::from_millis(300));
    let serve2: serde_json::Value = serde_json::from_str(&ok(&[
        "serve",
        SCENARIO,
        "--duration",
        TRACK_S,
        "--kvp",
        &kvp.to_string(),
        "--frames",
        s(&cell2),
        "--faults",
        "disconnect@5",
        "--json",
    ]))
    .unwrap();
    let tracked = finished(track, "track");
    let proxy = link(&tracked, "kvp:");
    assert!(
        count(proxy, "reconnects") >= 1 && serve2["kvp"]["disconnected"].as_u64().unwrap() >= 1,
        "{proxy} {serve2}"
    );
    // 10 s of rounds at most every 4 ms is 2 500; a tenth of that would be a proxy link that stalls.
    assert!(count(proxy, "rounds") > 1000, "{proxy}");

    // The same frames tracked in process: the LM poses bit for bit; the corrections differ by when the
    // torques were read (the proxy's latest at the frame's arrival against the twin's sample).
    let twin_track = d.join("twin.jsonl");
    let twin = format!("twin:{SCENARIO}");
    ok(&[
        "track",
        "--camera",
        &twin,
        "--robot",
        &twin,
        "--calibration",
        s(&calibration),
        "--model",
        s(&model),
        "--duration",
        TRACK_S,
        "--out",
        &format!("jsonl:{}", twin_track.display()),
    ]);
    let (wire, inproc) = (track_lines(&wire_track), track_lines(&twin_track));
    let common: Vec<u64> = inproc.keys().copied().filter(|k| wire.contains_key(k)).collect();
    // 100 frames of a 10 Hz camera in 10 s, less the few the followed folder may miss at its end.
    assert!(common.len() >= 90, "{} frames in common", common.len());
    // The frames' arrival on the wire jitters by a millisecond or two, which decides, while the EKF settles
    // (its first second), which frames step it; after that the two agree to what the torques' read time
    // explains.
    let (mut settling, mut settled) = (Vec::new(), Vec::new());
    for k in &common {
        let (w, t) = (&wire[k], &inproc[k]);
        assert_eq!(w["lm"], t["lm"], "frame {k}: the LM pose differs");
        if !(w["corrected"].is_object() && t["corrected"].is_object()) {
            continue;
        }
        let (a, b) = (position(&w["corrected"]), position(&t["corrected"]));
        let d = (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt();
        if t["time_s"].as_f64().unwrap() < 1.5 { settling.push(d) } else { settled.push(d) }
    }
    let stats = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let rms = (v.iter().map(|d| d * d).sum::<f64>() / v.len() as f64).sqrt();
        (rms, v[(v.len() * 95 / 100).min(v.len() - 1)], v.len())
    };
    let (early, late) = (stats(&mut settling), stats(&mut settled));
    eprintln!(
        "corrected position, wire against in process: first 1.5 s RMS {:.3} mm over {} frames; after it RMS {:.4} mm, p95 {:.4} mm over {} frames",
        early.0, early.2, late.0, late.1, late.2
    );
    assert!(late.2 >= 75, "{} corrected frames in common after the first 1.5 s", late.2);
    // Measured RMS 0.06-0.13 mm, p95 0.11-0.26 mm in four runs on the 2-core VM; the bound leaves twice that.
    assert!(late.0 < 0.3 && late.1 < 0.6, "the wire's corrections differ by {late:?} mm (RMS, p95)");
}

#[test]
fn bad_wire_input_is_a_clear_error() {
    for (args, expected) in [
        (vec!["serve", SCENARIO], "nothing to serve"),
        (vec!["serve", SCENARIO, "--kvp", "7000", "--faults", "jitter=0.1"], "unknown fault"),
        (vec!["serve", SCENARIO, "--tracker", "7000", "--duration", "-1"], "--duration"),
        (
            vec!["record", "--camera", "mcap:x.mcap", "--robot", "rsi:127.0.0.1:http", "--out", "x.mcap"],
            "port `http`",
        ),
        (
            vec!["record", "--camera", "mcap:x.mcap", "--robot", "kvp:127.0.0.1?speed=2", "--out", "x.mcap"],
            "unknown option `speed`",
        ),
        (
            vec![
                "record",
                "--camera",
                "folder:x",
                "--robot",
                "mat:x",
                "--tracker",
                "rsi:127.0.0.1:1",
                "--out",
                "x.mcap",
            ],
            "cannot deliver tracker",
        ),
    ] {
        let out = command(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} should fail");
        assert!(
            err.contains(expected) && !err.contains("panicked"),
            "{args:?}: expected `{expected}` in {err}"
        );
    }
}
