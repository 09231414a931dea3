//! Hostile and careless input through the commands, one test per class of fault: every case ends in an
//! exit code of 1 or 2 with a message that names the file or flag and what was wrong, never a panic,
//! never a write outside `--out`, never an answer from input that cannot be right.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

mod common;

use std::path::Path;
use std::process::{Command, Output};

use millpose_core::camera::Camera;
use millpose_core::target::five_face::FiveFaceConfig;

fn millpose(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_millpose")).args(args).output().unwrap()
}

/// Runs `args`, which must fail cleanly; returns stderr.
fn refused(args: &[&str]) -> String {
    let out = millpose(args);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        matches!(out.status.code(), Some(1 | 2)),
        "{args:?} should fail with 1 or 2, got {:?}: {stderr}",
        out.status.code()
    );
    assert!(!stderr.contains("panicked") && !stderr.contains("RUST_BACKTRACE"), "{args:?}: {stderr}");
    assert!(stderr.len() < 4_000, "{args:?}: {} bytes of error", stderr.len());
    stderr
}

fn assert_says(stderr: &str, parts: &[&str]) {
    for part in parts {
        assert!(stderr.contains(part), "expected `{part}` in: {stderr}");
    }
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// milling-1 with `extra` prepended (top-level keys) and `sections` appended.
fn scenario(dir: &Path, extra: &str, sections: &str) -> String {
    let root = env!("CARGO_MANIFEST_DIR");
    let base = std::fs::read_to_string(format!("{root}/scenarios/milling-1.toml")).unwrap();
    let base = base
        .lines()
        .filter(|l| !extra.lines().any(|e| e.split('=').next() == l.split('=').next()))
        .collect::<Vec<_>>()
        .join("\n");
    let file = dir.join("s.toml");
    std::fs::write(&file, format!("{extra}\n{base}\n{sections}\n")).unwrap();
    file.to_str().unwrap().to_string()
}

#[test]
fn scenario_names_cannot_leave_the_output_folder() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let s = scenario(dir.path(), "name = \"../../../../tmp/x/escaped\"", "");
    let stderr = refused(&["run", &s, "--out", path(&out), "--duration", "5"]);
    assert_says(&stderr, &["name", "file name"]);
    let s = scenario(dir.path(), &format!("name = \"{}\"", "n".repeat(5000)), "");
    let stderr = refused(&["run", &s, "--out", path(&out), "--duration", "5"]);
    assert_says(&stderr, &["5000 characters", "1 to 100"]);
    assert!(!Path::new("/tmp/x/escaped.rrd").exists());
    assert!(!out.exists(), "nothing written for a refused scenario");
}

#[test]
fn durations_are_checked_against_the_scenario_and_the_cap() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let s = format!("{}/scenarios/milling-1.toml", env!("CARGO_MANIFEST_DIR"));
    for (duration, says) in [
        ("1e12", "1929.4"),
        ("20000", "1929.4"),
        ("2000", "1929.4"),
        ("-1", "--duration"),
        ("0", "--duration"),
        ("nan", "--duration"),
    ] {
        let stderr = refused(&["run", &s, "--out", path(&out), "--duration", duration]);
        assert_says(&stderr, &[says]);
    }
    let long = scenario(dir.path(), "duration_s = 1e7", "");
    assert_says(&refused(&["run", &long, "--out", path(&out)]), &["duration_s", "10000"]);
}

#[test]
fn negative_numbers_to_flags_say_what_the_value_must_be() {
    let dir = tempfile::tempdir().unwrap();
    let s = format!("{}/scenarios/milling-1.toml", env!("CARGO_MANIFEST_DIR"));
    let out = dir.path().join("out");
    let stderr = refused(&["render", &s, "--frames", "-1", "--out", path(&out)]);
    assert_says(&stderr, &["--frames", "-1", "at least 1"]);
    assert!(!stderr.contains("unexpected argument"), "{stderr}");
    let stderr = refused(&["evaluate", "--dataset", path(dir.path()), "--seed", "-1"]);
    assert_says(&stderr, &["--seed", "-1", "at least 0"]);
    assert!(!stderr.contains("unexpected argument"), "{stderr}");
    // Read as a number, then checked against its range.
    assert_says(&refused(&["target", "--tilt-deg", "-30"]), &["--tilt-deg -30", "(0, 90)"]);
}

#[test]
fn endless_and_huge_files_are_refused_at_their_limit() {
    let dir = tempfile::tempdir().unwrap();
    let camera = dir.path().join("camera.toml");
    Camera::pinhole(640, 480, 900.0, 900.0, 319.5, 239.5).save(&camera).unwrap();
    let target = dir.path().join("target.toml");
    FiveFaceConfig::default().build().save(&target).unwrap();
    let zero = "/dev/zero";
    if !Path::new(zero).exists() {
        eprintln!("skipped: no /dev/zero");
        return;
    }
    let stderr = refused(&["pose", "--camera", zero, "--target", path(&target), path(&camera)]);
    assert_says(&stderr, &["/dev/zero", "larger than"]);
    let stderr = refused(&["pose", "--camera", path(&camera), "--target", zero, path(&camera)]);
    assert_says(&stderr, &["/dev/zero", "larger than"]);
    let out = millpose(&["detect", zero, "--json"]);
    assert_eq!(out.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("larger than"), "{stdout}");
    let out_dir = dir.path().join("out");
    assert_says(&refused(&["run", zero, "--out", path(&out_dir)]), &["/dev/zero", "larger than"]);
}

#[test]
fn images_of_another_size_than_the_camera_are_not_posed() {
    let dir = tempfile::tempdir().unwrap();
    let camera = dir.path().join("camera.toml");
    Camera::pinhole(1280, 960, 1800.0, 1800.0, 639.5, 479.5).save(&camera).unwrap();
    let target = dir.path().join("target.toml");
    FiveFaceConfig::default().build().save(&target).unwrap();
    let image = dir.path().join("small.png");
    common::render_markers(640, 480, &[], 1.0, 1).save_png(&image).unwrap();
    let out =
        millpose(&["pose", "--camera", path(&camera), "--target", path(&target), path(&image), "--json"]);
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("640 x 480") && stdout.contains("1280 x 960"), "{stdout}");
    assert!(!stdout.contains("\"converged\": true"), "{stdout}");
    let out = millpose(&["detect", "--camera", path(&camera), path(&image), "--json"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stdout).contains("1280 x 960"));
}

#[test]
fn absurd_cameras_are_refused_before_anything_is_allocated() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("target.toml");
    FiveFaceConfig::default().build().save(&target).unwrap();
    let image = dir.path().join("frame.png");
    common::render_markers(640, 480, &[], 1.0, 1).save_png(&image).unwrap();
    let camera = dir.path().join("camera.toml");
    for (text, says) in [
        (
            "width = 4000000000\nheight = 4000000000\nfx = 900.0\nfy = 900.0\ncx = 320.0\ncy = 240.0\n",
            "image size",
        ),
        ("width = 640\nheight = 480\nfx = 900.0\nfy = 900.0\ncx = 1e9\ncy = 240.0\n", "principal point"),
        ("width = 640\nheight = 480\nfx = -900.0\nfy = 900.0\ncx = 320.0\ncy = 240.0\n", "focal"),
        (
            "width = 640\nheight = 480\nfx = 900.0\nfy = 900.0\ncx = 320.0\ncy = 240.0\ndistortion = [1e10, 0, 0, 0, 0]\n",
            "distortion",
        ),
    ] {
        std::fs::write(&camera, text).unwrap();
        let stderr = refused(&["pose", "--camera", path(&camera), "--target", path(&target), path(&image)]);
        assert_says(&stderr, &["camera.toml", says]);
    }
    let out = dir.path().join("out");
    let huge = scenario(
        dir.path(),
        "",
        "[camera.intrinsics]\nwidth = 100000\nheight = 100000\nfx = 9e4\nfy = 9e4\ncx = 5e4\ncy = 5e4\n",
    );
    assert_says(&refused(&["render", &huge, "--frames", "2", "--out", path(&out)]), &["[camera]", "100000"]);
    let tiny = scenario(
        dir.path(),
        "",
        "[camera.intrinsics]\nwidth = 1\nheight = 1\nfx = 1\nfy = 1\ncx = 0.5\ncy = 0.5\n",
    );
    assert_says(&refused(&["render", &tiny, "--frames", "2", "--out", path(&out)]), &["[camera]", "16"]);
}

#[test]
fn scenario_fields_are_checked_where_they_are_read() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    for (sections, says) in [
        ("[target]\nquiet_zone_cells = -5\n", "quiet_zone_cells"),
        ("[evaluation]\nmethods = [\"bogus\"]\n", "bogus"),
        ("[evaluation]\nmethods = [\"lm\", \"lm\"]\n", "twice"),
        ("[cell]\nspindle_tilt_deg = 120\n", "spindle_tilt_deg = 120"),
    ] {
        let s = scenario(dir.path(), "", sections);
        assert_says(&refused(&["render", &s, "--frames", "2", "--out", path(&out)]), &[says]);
        assert_says(&refused(&["run", &s, "--duration", "5", "--out", path(&out)]), &[says]);
    }
    // A whole file on one line is not echoed back.
    let file = dir.path().join("long.toml");
    std::fs::write(&file, format!("name = \"{}\" x", "a".repeat(300_000))).unwrap();
    let stderr = refused(&["run", path(&file), "--out", path(&out)]);
    assert_says(&stderr, &["line 1, column"]);
}

#[test]
fn evaluate_refuses_what_it_cannot_measure() {
    let Some(dataset) = common::dataset_dir() else {
        eprintln!("skipped: no dataset");
        return;
    };
    let d = path(&dataset);
    assert_says(&refused(&["evaluate", "--dataset", d, "--method", "lm,lm"]), &["lm", "twice"]);
    assert_says(
        &refused(&["evaluate", "--dataset", d, "--train-fractions", "0.99999"]),
        &["0.99999", "leaves 1"],
    );
    assert_says(&refused(&["evaluate", "--dataset", d, "--train-fractions", "0.5,0.5"]), &["0.5", "twice"]);
    assert_says(
        &refused(&["evaluate", "--dataset", d, "--process", "milling-1,milling-1"]),
        &["milling-1", "twice"],
    );
}

#[test]
fn refine_target_says_which_setting_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let camera = dir.path().join("camera.toml");
    Camera::pinhole(640, 480, 900.0, 900.0, 319.5, 239.5).save(&camera).unwrap();
    let target = dir.path().join("target.toml");
    FiveFaceConfig::default().build().save(&target).unwrap();
    let stderr = refused(&[
        "refine-target",
        "--camera",
        path(&camera),
        "--target",
        path(&target),
        "--recording",
        path(dir.path()),
        "--shape-prior",
        "0",
        "--out",
        path(&dir.path().join("refined.toml")),
    ]);
    assert_says(&stderr, &["shape_prior_mm", "--shape-prior"]);
}

#[test]
fn io_errors_name_the_file_or_stream_once() {
    let stderr = refused(&["pose", "--camera", "/nonexistent/camera.toml", "--target", "t.toml", "i.png"]);
    assert_says(&stderr, &["/nonexistent/camera.toml"]);
    assert_eq!(stderr.matches("No such file or directory").count(), 1, "{stderr}");
    if Path::new("/dev/full").exists() {
        let out = Command::new(env!("CARGO_BIN_EXE_millpose"))
            .arg("target")
            .stdout(std::fs::File::create("/dev/full").unwrap())
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1));
        assert!(stderr.contains("stdout"), "{stderr}");
    }
}
