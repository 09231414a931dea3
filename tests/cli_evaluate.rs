//! `millpose evaluate` as users run it: the JSON shape their scripts read, plots, models, clear errors.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

mod common;

use std::path::Path;
use std::process::{Command, Output};

use millpose_core::correct::MethodName;
use millpose_core::dataset;
use millpose_core::eval::PaperMetric;
use millpose_core::io::report::ReportDocument;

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
    let doc: ReportDocument = serde_json::from_slice(&out.stdout).expect("stdout is one report document");
    assert_eq!(doc.format.as_deref(), Some(millpose_core::io::report::REPORT_FORMAT));
    assert_eq!(doc.processes.len(), 1);
    let p = &doc.processes[0];
    assert_eq!((p.process.as_str(), p.rows), ("milling-1", 6000));
    let names: Vec<MethodName> = p.methods.iter().map(|m| m.method).collect();
    assert_eq!(names, [MethodName::Lm, MethodName::Ekf, MethodName::SnfirPaper, MethodName::Snfir]);
    for m in &p.methods {
        let PaperMetric { et_mm, er_deg, et_std_mm, er_std_deg } = m.metric;
        assert!([et_mm, er_deg, et_std_mm, er_std_deg].iter().all(|v| *v >= 0.0), "{m:?}");
        let fractions: Vec<f64> = m.splits.iter().map(|s| s.train_fraction).collect();
        assert_eq!(fractions, [0.3, 0.5, 0.7]);
        assert!(m.splits.iter().all(|s| s.train_secs >= 0.0 && s.metric.et_mm.is_finite()));
        // The average of the splits is what the method reports.
        let mean = m.splits.iter().map(|s| s.metric.et_mm).sum::<f64>() / 3.0;
        assert!((mean - et_mm).abs() <= 1e-12 * et_mm.max(1.0), "{} {mean} {et_mm}", m.method);
    }
    // The synthetic LM error is a function of the torques: the regularised corrections must beat LM (the
    // paper's unregularised SNFIR extrapolates wildly on these nearly collinear synthetic torques).
    let et = |name: MethodName| p.method(name).unwrap().metric.et_mm;
    for name in [MethodName::Ekf, MethodName::Snfir] {
        assert!(et(name) < et(MethodName::Lm), "{name} {} vs lm {}", et(name), et(MethodName::Lm));
    }
    // The field names users' scripts read (the shape documented in core::io::report), whatever the Rust types call them.
    let raw: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let keys = |v: &serde_json::Value| -> Vec<String> {
        let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
        k.sort();
        k
    };
    let method = &raw["processes"][0]["methods"][0];
    assert_eq!(
        keys(method),
        ["er_deg", "er_std_deg", "et_mm", "et_std_mm", "method", "paper", "per_sample", "splits"]
    );
    assert_eq!(keys(&method["per_sample"]["position_mm"]), ["max", "mean", "median", "p95"]);
    assert_eq!(
        keys(&method["splits"][0]),
        [
            "correct_secs_per_sample",
            "er_deg",
            "er_std_deg",
            "et_mm",
            "et_std_mm",
            "per_sample",
            "train_fraction",
            "train_rows",
            "train_secs"
        ]
    );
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

/// Fails with exit status 1 (a run-time error) saying `needle`.
fn fails_with(args: &[&str], needle: &str) {
    fails_with_status(args, needle, 1);
}

/// Fails with exit status `status` (1 for a run-time error, 2 for a usage error such as a wrong flag
/// value, as clap reports them) saying `needle`.
fn fails_with_status(args: &[&str], needle: &str, status: i32) {
    let out = millpose(args);
    assert_eq!(out.status.code(), Some(status), "{args:?}");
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
    fails_with_status(&["evaluate", "--dataset", d, "--method", "magic"], "known: lm, ekf", 2);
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
        let doc: ReportDocument = serde_json::from_slice(&out.stdout).unwrap();
        let lstm = &doc.processes[0].methods[1];
        assert_eq!(lstm.method, MethodName::Lstm);
        assert!(lstm.splits[0].train_secs > 0.0);
        lstm.metric.et_mm
    };
    let a = run("7", true);
    assert_eq!(a, run("7", false), "same seed, same model");
    assert_ne!(a, run("8", false), "another seed, another model");
    let model = models.join("milling-1_lstm_train50.lstm.toml");
    millpose_core::correct::lstm::LstmModel::load(&model).unwrap();

    let out = millpose(&["evaluate", "--dataset", d, "--method", "lstm", "--lstm-state", "0"]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr)
            .contains("--lstm-state <N>': 0 must be a whole number of at least 1"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
