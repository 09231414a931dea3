//! `millpose fidelity` on the public dataset: the same figures as the reference script
//! (`../shared/checks/fidelity_stats.py`), the figures of the real cell, the bands, plots and errors.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

mod common;

use std::path::PathBuf;
use std::process::{Command, Output};

use millpose_core::io::fidelity::FidelityDocument;

fn millpose(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_millpose")).args(args).output().unwrap()
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn fidelity(dir: &str, process: &str, extra: &[&str]) -> FidelityDocument {
    let mut args = vec!["fidelity", dir, "--process", process, "--json"];
    args.extend(extra);
    let out = millpose(&args);
    assert!(out.status.success(), "{}", text(&out));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// A Python with numpy and scipy for the reference script, or `None` (that part skipped, saying so).
fn python_with_scipy() -> Option<String> {
    let candidates = [
        std::env::var("MILLPOSE_PYTHON").ok(),
        std::env::var("HOME").ok().map(|h| format!("{h}/.cache/millpose/venv/bin/python")),
        Some("python3".to_string()),
    ];
    let found = candidates.into_iter().flatten().find(|p| {
        Command::new(p).args(["-c", "import numpy, scipy"]).output().is_ok_and(|o| o.status.success())
    });
    if found.is_none() {
        eprintln!("skipped the comparison with the reference script: no Python with numpy and scipy");
    }
    found
}

#[test]
fn the_figures_are_the_reference_scripts_on_the_public_dataset() {
    let Some(dataset) = common::dataset_dir() else { return };
    let dir = dataset.display().to_string();
    let doc = fidelity(&dir, "milling-1", &[]);
    let r = doc.recording;
    // The real milling-1 as issue 17 reports it, to the digits it quotes (half a unit of its last digit).
    let near = |value: f64, expected: f64, tolerance: f64| (value - expected).abs() <= tolerance;
    assert!(near(r.raw_et, 6.42, 0.005) && near(r.raw_er, 0.669, 0.0005), "{r:?}");
    assert!(
        near(r.bias_et, 6.43, 0.005) && near(r.pose_et, 3.21, 0.005) && near(r.posetq_et, 2.56, 0.005),
        "{r:?}"
    );
    assert!(near(r.bias_share, 0.01, 0.005) && near(r.lag1_acf, 0.76, 0.005), "{r:?}");
    assert!(
        near(r.offset_s, -0.09, 1e-9) && near(r.corr_ev, -0.45, 0.005) && near(r.jump_share, 0.032, 0.0005),
        "{r:?}"
    );
    let tq = [r.tq_std_1, r.tq_std_2, r.tq_std_3, r.tq_std_4, r.tq_std_5, r.tq_std_6];
    for (value, expected) in tq.iter().zip([320.0, 704.0, 356.0, 136.0, 207.0, 81.0]) {
        assert!(near(*value, expected, 0.5), "{tq:?}");
    }

    let Some(python) = python_with_scipy() else { return };
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/checks/fidelity_stats.py");
    if !script.is_file() {
        eprintln!("skipped the comparison with the reference script: {} is absent", script.display());
        return;
    }
    for (process, suffix) in
        [("milling-1", "1"), ("milling-2", "2"), ("hole-milling", "3"), ("milling-roll", "Roll")]
    {
        let out = Command::new(&python).arg(&script).args([&dir, suffix, "--json"]).output().unwrap();
        assert!(out.status.success(), "{}", text(&out));
        let theirs: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let ours = serde_json::to_value(fidelity(&dir, process, &[]).recording).unwrap();
        for (key, value) in theirs["recording"].as_object().unwrap() {
            let (a, b) = (ours[key].as_f64().unwrap(), value.as_f64().unwrap());
            // The least-squares fits cut small singular values differently (1e-12 relative here, numpy's
            // eps * max(M, N)) and sum in another order: the figures agree to about 1e-10 relative.
            assert!((a - b).abs() <= 1e-9 + 1e-7 * b.abs(), "{process} {key}: ours {a}, the script's {b}");
        }
    }
}

#[test]
fn the_real_rotation_error_is_slow_and_flips_between_two_levels_on_hole_milling() {
    let Some(dataset) = common::dataset_dir() else { return };
    let dir = dataset.display().to_string();
    // The values docs/fidelity.md reports (checked there against numpy: the same to the digits given).
    let near = |value: f64, expected: f64| (value - expected).abs() <= 0.005;
    let r = fidelity(&dir, "milling-1", &[]).recording;
    assert!(
        near(r.rot_resid_sd, 0.399) && near(r.rot_lag1_acf, 0.930) && near(r.rot_bimodality, 0.478),
        "{r:?}"
    );
    assert!(near(r.lever_r2, 0.310), "{r:?}");
    let h = fidelity(&dir, "hole-milling", &[]).recording;
    assert!(
        near(h.rot_resid_sd, 0.532) && near(h.rot_lag1_acf, 0.958) && near(h.rot_bimodality, 0.790),
        "{h:?}"
    );
    assert!(near(h.lever_r2, 0.683), "{h:?}");
    // The pose map removes the same error from E_R: the LM rotation explains itself.
    assert!(h.posetq_er < 0.02 && h.raw_er > 0.5, "{h:?}");
}

#[test]
fn the_real_rotation_error_holds_plateaus_and_does_not_come_back_with_the_place() {
    let Some(dataset) = common::dataset_dir() else { return };
    let dir = dataset.display().to_string();
    // An independent numpy computation (scipy's cKDTree for the revisits) gives these to the digits given,
    // and the revisit counts exactly.
    let near = |value: f64, expected: f64| (value - expected).abs() <= 0.0005;
    for (process, step, rate, revisit, revisits) in
        [("milling-1", 0.0529, 0.7127, 0.3471, 11_784), ("hole-milling", 0.0460, 0.9468, 0.5927, 41)]
    {
        let r = fidelity(&dir, process, &[]).recording;
        assert!(near(r.rot_step_median, step) && near(r.rot_jump_rate, rate), "{process}: {r:?}");
        assert!(near(r.rot_revisit_sd, revisit) && r.rot_revisits == revisits, "{process}: {r:?}");
    }
}

#[test]
fn the_real_rows_timing_jitter_is_numpys() {
    let Some(dataset) = common::dataset_dir() else { return };
    let dir = dataset.display().to_string();
    // An independent numpy computation (the residual after pose + torques, its along-track part, the
    // variance per 10 mm/s bin of the speed with 200 rows or more, and numpy's polyfit of those on the
    // bins' mean speed squared) gives these to the digits given, and the bins exactly. hole-milling's
    // helices run under 20 mm/s: one bin, no fit.
    for (process, sd, floor, bins) in [
        ("milling-1", 0.030909, 5.5645, 5),
        ("milling-2", 0.031913, 8.1720, 8),
        ("hole-milling", 0.0, 0.0, 1),
        ("milling-roll", 0.008556, 0.5321, 11),
    ] {
        let r = fidelity(&dir, process, &[]).recording;
        assert!((r.timing_sd_s - sd).abs() <= 5e-7, "{process}: {r:?}");
        assert!((r.timing_floor_mm2 - floor).abs() <= 5e-5 && r.timing_bins == bins, "{process}: {r:?}");
    }
}

#[test]
fn the_real_torques_smoothness_and_means_are_numpys() {
    let Some(dataset) = common::dataset_dir() else { return };
    let dir = dataset.display().to_string();
    // An independent numpy computation (each torque's lag-1 autocorrelation about its mean, and its mean)
    // gives these to the digits given.
    let near = |value: f64, expected: f64| (value - expected).abs() <= 0.00005;
    for (process, lag1, means) in [
        (
            "milling-1",
            [0.9500, 0.9664, 0.9496, 0.9798, 0.9696, 0.9680],
            [33.2924, -98.0074, -1650.7672, -39.5177, 284.6489, -3.4151],
        ),
        (
            "milling-roll",
            [0.7902, 0.8049, 0.8528, 0.8574, 0.7837, 0.8238],
            [108.5654, -323.1258, -2199.5457, -41.2173, 249.5512, 0.0649],
        ),
    ] {
        let r = fidelity(&dir, process, &[]).recording;
        let ours = [r.tq_lag1_1, r.tq_lag1_2, r.tq_lag1_3, r.tq_lag1_4, r.tq_lag1_5, r.tq_lag1_6];
        assert!(ours.iter().zip(lag1).all(|(a, b)| near(*a, b)), "{process}: lag-1 {ours:?}");
        let ours = [r.tq_mean_1, r.tq_mean_2, r.tq_mean_3, r.tq_mean_4, r.tq_mean_5, r.tq_mean_6];
        assert!(ours.iter().zip(means).all(|(a, b)| near(*a, b)), "{process}: means {ours:?}");
    }
}

#[test]
fn a_recording_against_itself_is_inside_every_band_and_plots_are_written() {
    let Some(dataset) = common::dataset_dir() else { return };
    let dir = dataset.display().to_string();
    let plots = tempfile::tempdir().unwrap();
    let doc = fidelity(&dir, "milling-roll", &["--against", &dir, "--plots", plots.path().to_str().unwrap()]);
    assert_eq!(doc.reference, Some(doc.recording));
    assert_eq!((doc.judged, doc.inside), (13, 13), "{:?}", doc.comparison);
    for c in &doc.comparison {
        assert!(c.ratio.is_none_or(|r| (r - 1.0).abs() < 1e-12), "{c:?}");
    }
    for plot in [
        "error_spectrum.png",
        "autocorrelation.png",
        "error_vs_velocity.png",
        "torques.png",
        "torque_series.png",
        "rotation_residual.png",
    ] {
        let bytes = std::fs::read(plots.path().join(plot)).unwrap();
        assert!(bytes.starts_with(b"\x89PNG") && bytes.len() > 10_000, "{plot}");
    }
    // Another process as the reference: the figures differ, and the table says which bands they miss.
    let out = millpose(&[
        "fidelity",
        &dir,
        "--process",
        "milling-roll",
        "--against",
        &dir,
        "--against-process",
        "milling-1",
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        table.contains("raw_et") && table.contains("NO") && table.contains("judged figures inside"),
        "{table}"
    );
}

#[test]
fn a_short_twin_run_is_judged_against_the_real_process() {
    let Some(dataset) = common::dataset_dir() else { return };
    let run = tempfile::tempdir().unwrap();
    let scenario = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios/milling-1.toml");
    let out = millpose(&[
        "run",
        scenario.to_str().unwrap(),
        "--duration",
        "30",
        "--method",
        "lm",
        "--no-recording",
        "--out",
        run.path().to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let doc = fidelity(run.path().to_str().unwrap(), "milling-1", &["--against", dataset.to_str().unwrap()]);
    assert_eq!(doc.recording.rows, 301);
    assert_eq!(doc.judged, 14, "{:?}", doc.comparison);
    assert!(doc.comparison.iter().all(|c| c.value.is_finite() && c.reference.is_some_and(f64::is_finite)));
    // The drives report their friction: the twin's torques vary by hundreds of N m, as the real ones do.
    let r = doc.recording;
    assert!(r.tq_std_1 > 100.0 && r.tq_std_2 > 200.0, "{r:?}");

    // A run sampled at another rate than the dataset's 10 Hz is refused, its report naming the rate.
    let report = run.path().join("report.json");
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    json["scenario"]["sample_rate_hz"] = serde_json::json!(20.0);
    std::fs::write(&report, serde_json::to_string(&json).unwrap()).unwrap();
    let out = millpose(&["fidelity", run.path().to_str().unwrap(), "--process", "milling-1"]);
    assert!(!out.status.success() && text(&out).contains("20 Hz"), "{}", text(&out));
}

/// The square roots of the eigenvalues of the positions' covariance, mm, largest first (the path's spread,
/// whatever frame it is written in).
fn spread(rows: &[[f64; 6]]) -> [f64; 3] {
    let n = rows.len() as f64;
    let points: Vec<nalgebra::Vector3<f64>> =
        rows.iter().map(|r| nalgebra::Vector3::new(r[0], r[1], r[2])).collect();
    let mean = points.iter().sum::<nalgebra::Vector3<f64>>() / n;
    let covariance =
        points.iter().map(|p| (p - mean) * (p - mean).transpose()).sum::<nalgebra::Matrix3<f64>>() / n;
    let mut values: Vec<f64> = covariance.symmetric_eigenvalues().iter().map(|v| v.max(0.0).sqrt()).collect();
    values.sort_by(|a, b| b.total_cmp(a));
    [values[0], values[1], values[2]]
}

#[test]
fn a_replayed_path_moves_as_the_real_one_and_bad_replays_are_refused() {
    let Some(dataset) = common::dataset_dir() else { return };
    let run = tempfile::tempdir().unwrap();
    let scenario = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios/replay/milling-1.toml");
    let truth = dataset.join("Ground_Truth_Milling_1.mat");
    let replay = format!("toolpath.replay={}", truth.display());
    let args = |extra: &[&str]| {
        let mut a =
            vec!["run", scenario.to_str().unwrap(), "--method", "lm", "--no-recording", "--set", &replay];
        a.extend_from_slice(extra);
        a.iter().map(|s| s.to_string()).collect::<Vec<_>>()
    };
    let out = Command::new(env!("CARGO_BIN_EXE_millpose"))
        .args(args(&["--duration", "60", "--out", run.path().to_str().unwrap()]))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    // The twin's tracker saw the tool spread over the path as the real tracker did over the rows of the same
    // minute (the frames differ; the spread does not depend on them), within 5 % (the smoothing, the
    // deflections and the row at the minute's end). Rows the real sampler held for several periods take their time in the replay.
    let cut =
        millpose_sim::process::paths::ProcessSpec::of(millpose_core::dataset::Process::Milling1).replay_cut();
    let replay = millpose_sim::process::replay::ReplayedPath::load(&truth, &cut).unwrap();
    let rows = replay.rows_by(60.0);
    let real = millpose_core::dataset::read_rows(&truth).unwrap();
    let twin = millpose_core::dataset::read_rows(&run.path().join("Ground_Truth_Milling_1.mat")).unwrap();
    // The scenario's logger takes 7.07 rows a second, as the real one did: about as many rows as the real
    // recording has over the same motion (within 3 %: its first rows, at rest, are timed at the mean).
    assert_eq!(twin.len(), 425);
    assert!(
        rows.abs_diff(twin.len()) <= rows / 30,
        "{rows} real rows in the first minute, {} of the twin",
        twin.len()
    );
    eprintln!(
        "milling-1's replay: {} rows, {:.1} s; {} held, {} gaps",
        replay.rows,
        replay.duration_secs(),
        replay.held_rows,
        replay.gaps
    );
    let (a, b) = (spread(&real[..rows]), spread(&twin));
    for (r, t) in a.iter().zip(&b) {
        assert!((t - r).abs() <= 0.05 * r.max(5.0), "spread {b:?} mm against the real {a:?}");
    }
    let doc = fidelity(run.path().to_str().unwrap(), "milling-1", &["--against", dataset.to_str().unwrap()]);
    assert_eq!(doc.judged, 14, "{:?}", doc.comparison);
    // The real path turns joint 4, which the synthetic one barely does.
    assert!(doc.recording.tq_std_4 > 50.0, "{:?}", doc.recording);

    for (extra, says) in [
        (vec!["--set", "toolpath.replay=no/such/file.mat"], "[toolpath] replay"),
        (vec!["--set", "duration_s=5000"], "longer than the replayed path"),
    ] {
        let mut all = args(&["--out", run.path().to_str().unwrap()]);
        all.extend(extra.iter().map(|s| s.to_string()));
        let out = Command::new(env!("CARGO_BIN_EXE_millpose")).args(&all).output().unwrap();
        assert!(!out.status.success() && text(&out).contains(says), "{extra:?}: {}", text(&out));
    }
}

#[test]
fn bad_input_is_a_clear_error() {
    let out = millpose(&["fidelity", "/no/such/dir", "--process", "milling-1"]);
    assert!(!out.status.success() && text(&out).contains("no such folder"), "{}", text(&out));
    let out = millpose(&["fidelity", ".", "--process", "milling-9"]);
    assert!(!out.status.success() && text(&out).contains("milling-1"), "{}", text(&out));
    // A recording too short for the statistics.
    let dir = tempfile::tempdir().unwrap();
    let short = common::synthetic_recording(50, 1);
    millpose_core::dataset::write_suffix(dir.path(), "1", &short).unwrap();
    let out = millpose(&["fidelity", dir.path().to_str().unwrap(), "--process", "milling-1"]);
    assert!(!out.status.success() && text(&out).contains("100"), "{}", text(&out));
    // A value that is not a number.
    let mut holed = common::synthetic_recording(200, 1);
    holed.samples[17].camera_lm.position_m.x = f64::NAN;
    let dir = tempfile::tempdir().unwrap();
    millpose_core::dataset::write_suffix(dir.path(), "1", &holed).unwrap();
    let out = millpose(&["fidelity", dir.path().to_str().unwrap(), "--process", "milling-1"]);
    assert!(!out.status.success() && text(&out).contains("row 18, column 1"), "{}", text(&out));
    let out = millpose(&["fidelity", ".", "--process", "milling-1", "--against-process", "milling-2"]);
    assert!(!out.status.success() && text(&out).contains("--against"), "{}", text(&out));
}
