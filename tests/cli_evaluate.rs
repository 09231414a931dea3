//! `millpose evaluate` as users run it: the JSON shape their scripts read, plots, models, clear errors.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

mod common;

use std::path::Path;
use std::process::{Command, Output};

use millpose_core::dataset;

fn millpose(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_millpose")).args(args).output().unwrap()
}

/// A synthetic milling-1 dataset big enough for every method's 30 % split.
fn synthetic_dataset(dir: &Path) {
    dataset::write_suffix(dir, "1", &common::synthetic_recording(6000, 11)).unwrap();
}

#[test]
fn json_has_the_documented_shape_and_nothing_else_on_stdout() {
    let dir = tempfile::tempdir().unwrap();
    synthetic_dataset(dir.path());
    let d = dir.path().to_str().unwrap();
    let out = millpose(&["evaluate", "--dataset", d, "--method", "lm,ekf,snfir-paper,snfir", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stdout is one JSON document");
    let processes = doc["processes"].as_array().unwrap();
    assert_eq!(processes.len(), 1);
    let p = &processes[0];
    assert_eq!(p["process"], "milling-1");
    assert_eq!(p["rows"], 6000);
    let methods = p["methods"].as_array().unwrap();
    let names: Vec<&str> = methods.iter().map(|m| m["method"].as_str().unwrap()).collect();
    assert_eq!(names, ["lm", "ekf", "snfir-paper", "snfir"]);
    for m in methods {
        for key in ["et_mm", "er_deg", "et_std_mm", "er_std_deg"] {
            assert!(m[key].as_f64().unwrap() >= 0.0, "{key}");
        }
        for key in ["mean", "median", "p95", "max"] {
            assert!(m["per_sample"]["position_mm"][key].is_number(), "{key}");
            assert!(m["per_sample"]["rotation_deg"][key].is_number(), "{key}");
        }
        let splits = m["splits"].as_array().unwrap();
        let fractions: Vec<f64> = splits.iter().map(|s| s["train_fraction"].as_f64().unwrap()).collect();
        assert_eq!(fractions, [0.3, 0.5, 0.7]);
        for s in splits {
            assert!(s["train_secs"].as_f64().unwrap() >= 0.0);
            assert!(s["et_mm"].is_number() && s["er_deg"].is_number());
        }
        // The average of the splits is what the method reports.
        let mean = splits.iter().map(|s| s["et_mm"].as_f64().unwrap()).sum::<f64>() / 3.0;
        let reported = m["et_mm"].as_f64().unwrap();
        assert!((mean - reported).abs() <= 1e-12 * reported.max(1.0), "{} {mean} {reported}", m["method"]);
    }
    // The synthetic LM error is a function of the torques: the regularised corrections must beat LM (the
    // paper's unregularised SNFIR extrapolates wildly on these nearly collinear synthetic torques).
    let et = |name: &str| methods.iter().find(|m| m["method"] == name).unwrap()["et_mm"].as_f64().unwrap();
    for name in ["ekf", "snfir"] {
        assert!(et(name) < et("lm"), "{name} {} vs lm {}", et(name), et("lm"));
    }
}

#[test]
fn text_table_lists_each_method_with_the_papers_figures() {
    let dir = tempfile::tempdir().unwrap();
    synthetic_dataset(dir.path());
    let out =
        millpose(&["evaluate", "--dataset", dir.path().to_str().unwrap(), "--method", "lm,snfir-paper"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("milling-1: 6000 rows"), "{text}");
    let snfir_line = text.lines().find(|l| l.starts_with("snfir-paper")).unwrap();
    assert!(snfir_line.contains("2.12"), "the paper's E_T beside ours: {snfir_line}");
}

#[test]
fn plots_and_models_are_written() {
    let dir = tempfile::tempdir().unwrap();
    synthetic_dataset(dir.path());
    let plots = dir.path().join("plots");
    let models = dir.path().join("models");
    let out = millpose(&[
        "evaluate",
        "--dataset",
        dir.path().to_str().unwrap(),
        "--method",
        "lm,snfir",
        "--train-fractions",
        "0.5",
        "--plots",
        plots.to_str().unwrap(),
        "--save-models",
        models.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for name in ["milling-1_position.png", "milling-1_orientation_error.png", "milling-1_position_error.png"]
    {
        let bytes = std::fs::read(plots.join(name)).unwrap();
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n") && bytes.len() > 10_000, "{name}");
    }
    let model = models.join("milling-1_snfir_train50.snfir.toml");
    millpose_core::correct::snfir::model::SnfirModel::load(&model).unwrap();
}

fn fails_with(args: &[&str], needle: &str) {
    let out = millpose(args);
    assert_eq!(out.status.code(), Some(1), "{args:?}");
    assert!(out.stdout.is_empty(), "nothing on stdout when failing");
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains(needle), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bad_input_gives_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    fails_with(&["evaluate", "--dataset", "/nonexistent/dir"], "no such folder");
    fails_with(&["evaluate", "--dataset", d], "no process has its three files");
    synthetic_dataset(dir.path());
    fails_with(&["evaluate", "--dataset", d, "--method", "magic"], "known: lm, ekf");
    fails_with(&["evaluate", "--dataset", d, "--process", "milling-9"], "unknown process");
    fails_with(&["evaluate", "--dataset", d, "--process", "milling-2"], "Camera_LM_Milling_2.mat");
    fails_with(
        &["evaluate", "--dataset", d, "--train-fractions", "1.5", "--method", "lm"],
        "1.5 is not inside (0, 1)",
    );
    let small = tempfile::tempdir().unwrap();
    dataset::write_suffix(small.path(), "1", &common::synthetic_recording(500, 1)).unwrap();
    fails_with(
        &["evaluate", "--dataset", small.path().to_str().unwrap(), "--method", "snfir"],
        "too few rows",
    );
}

#[test]
fn help_explains_the_metric() {
    let out = millpose(&["evaluate", "--help"]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("norm of the per-axis mean absolute"), "{text}");
    assert!(text.contains("--train-fractions"));
}

#[test]
fn lstm_flags_seed_and_saved_models() {
    let dir = tempfile::tempdir().unwrap();
    synthetic_dataset(dir.path());
    let d = dir.path().to_str().unwrap();
    let models = dir.path().join("models");
    let run = |seed: &str, save: bool| {
        let mut args = vec![
            "evaluate",
            "--dataset",
            d,
            "--method",
            "lm,lstm",
            "--train-fractions",
            "0.5",
            "--lstm-state",
            "8",
            "--lstm-iterations",
            "60",
            "--seed",
            seed,
            "--json",
        ];
        let models_s = models.display().to_string();
        if save {
            args.extend(["--save-models", models_s.as_str()]);
        }
        let out = millpose(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let lstm = doc["processes"][0]["methods"][1].clone();
        assert_eq!(lstm["method"], "lstm");
        assert!(lstm["splits"][0]["train_secs"].as_f64().unwrap() > 0.0);
        lstm["et_mm"].as_f64().unwrap()
    };
    let a = run("7", true);
    assert_eq!(a, run("7", false), "same seed, same model");
    assert_ne!(a, run("8", false), "another seed, another model");
    let model = models.join("milling-1_lstm_train50.lstm.toml");
    millpose_core::correct::lstm::LstmModel::load(&model).unwrap();

    let out = millpose(&["evaluate", "--dataset", d, "--method", "lstm", "--lstm-state", "0"]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("LSTM"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
