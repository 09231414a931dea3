//! `millpose refine-target` on the twin's calibration recording (`scenarios/target-calibration.toml`): the
//! JSON users read, the reprojection error before and after, the poses with the refined target, bad input.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

use std::path::Path;
use std::process::{Command, Output};

use millpose_core::io::detections::PosesFile;
use millpose_core::io::refine::RefineDocument;
use millpose_core::io::run::CalibrationRunDocument;
use millpose_core::io::truth::TruthFile;
use serde::de::DeserializeOwned;

fn millpose(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_millpose")).args(args).output().unwrap()
}

fn json<T: DeserializeOwned>(output: &Output) -> T {
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    serde_json::from_slice(&output.stdout).unwrap()
}

/// Mean position error (mm) of `millpose pose` with `target` on the recording's frames against the truth.
fn pose_error_mm(dir: &Path, target: &str) -> f64 {
    let truth: TruthFile = millpose_core::io::read_json(&dir.join("truth.json")).unwrap();
    let frames: Vec<String> = truth.images.iter().map(|i| dir.join(&i.path).display().to_string()).collect();
    let camera = dir.join("camera.toml").display().to_string();
    let target = dir.join(target).display().to_string();
    let mut args = vec!["pose", "--camera", &camera, "--target", &target, "--json"];
    args.extend(frames.iter().map(String::as_str));
    let doc: PosesFile = json(&millpose(&args));
    let mut sum = 0.0;
    let mut n = 0;
    for (estimate, truth) in doc.images.iter().zip(&truth.images) {
        let Some(p) = estimate.camera_from_target else { continue };
        let t = truth.camera_from_target.translation_mm;
        let d: f64 = (0..3).map(|k| (p.translation_mm[k] - t[k]).powi(2)).sum();
        sum += d.sqrt();
        n += 1;
    }
    assert!(n > 0);
    sum / n as f64
}

#[test]
fn calibration_recording_refines_the_target() {
    let dir = tempfile::tempdir().unwrap();
    let cal = dir.path().join("cal");
    let cal_s = cal.display().to_string();
    let scenario = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/target-calibration.toml");
    let doc: CalibrationRunDocument = json(&millpose(&[
        "run",
        &scenario.display().to_string(),
        "--duration",
        "12",
        "--out",
        &cal_s,
        "--json",
    ]));
    assert_eq!(doc.scenario.frames, 120);
    for file in
        ["recording.json", "truth.json", "camera.toml", "target.toml", "true_target.toml", "frame_0000.png"]
    {
        assert!(cal.join(file).is_file(), "{file} missing");
    }
    let file = |name: &str| cal.join(name).display().to_string();
    let mut results = Vec::new();
    let mut corners = Vec::new();
    for (method, junctions) in [("lm", "across"), ("adam", "across"), ("lm", "point")] {
        let out = file(&format!("refined_{method}_{junctions}.toml"));
        let calibration = file("calibration.toml");
        let update: &[&str] = if method == "lm" && junctions == "across" {
            &["--update-calibration", &calibration]
        } else {
            &[]
        };
        let doc: RefineDocument = json(&millpose(
            &[
                &[
                    "refine-target",
                    "--camera",
                    &file("camera.toml"),
                    "--target",
                    &file("target.toml"),
                    "--recording",
                    &cal_s,
                    "--out",
                    &out,
                    "--method",
                    method,
                    "--junctions",
                    junctions,
                    "--truth",
                    &file("true_target.toml"),
                    "--json",
                ][..],
                update,
            ]
            .concat(),
        ));
        assert!(doc.samples_used >= 110, "{doc:?}");
        let mse = doc.reprojection_mse_px;
        assert!(
            mse.before.min >= 0.0 && mse.before.mean >= mse.before.min && mse.before.max >= mse.before.mean
        );
        let (before, after) = (mse.before.mean, mse.after.mean);
        assert!(after < 0.8 * before, "{method}: MSE {before} -> {after}");
        let rms = doc.corner_rms_mm.unwrap();
        assert!(rms.before > 0.2, "{doc:?}");
        results.push(after);
        corners.push(rms.after);
    }
    // LM brings the corners nearer the truth than Adam; on the paper's cost alone (every corner's whole
    // residual, which by default LM does not fit at the junction corners) it also ends lower.
    assert!(
        corners[0] < 0.8 * corners[1],
        "LM's corners {} mm should beat Adam's {} mm",
        corners[0],
        corners[1]
    );
    assert!(results[2] < results[1], "LM's MSE {} should beat Adam's {}", results[2], results[1]);
    // Refined across, the target keeps the design's junction corners, which its moved faces no longer
    // show (and the pose counts them across too); fitted whole, they are plain corners.
    let refined = std::fs::read_to_string(file("refined_lm_across.toml")).unwrap();
    // --update-calibration put that target into the calibration.toml `run` wrote.
    let updated = millpose_core::io::calibration::load(&cal.join("calibration.toml")).unwrap().target;
    let refined_target = millpose_core::target::Target::load(&cal.join("refined_lm_across.toml")).unwrap();
    assert_eq!(updated.markers.len(), refined_target.markers.len());
    for (a, b) in updated.markers.iter().zip(&refined_target.markers) {
        assert!(a.corners_m.iter().zip(&b.corners_m).all(|(p, q)| (p - q).norm() < 1e-12), "marker {}", a.id);
    }
    assert_eq!(refined.matches("junction = [false, false, true, true]").count(), 20, "{refined}");
    for whole in ["refined_lm_point.toml", "refined_adam_across.toml"] {
        assert!(!std::fs::read_to_string(file(whole)).unwrap().contains("junction"), "{whole}");
    }
    // The same from the markers `millpose detect --json` found, instead of detecting again.
    let frames: Vec<String> = (0..120).map(|k| file(&format!("frame_{k:04}.png"))).collect();
    let mut args = vec!["detect", "--json", "--camera"];
    let camera = file("camera.toml");
    args.push(&camera);
    args.extend(frames.iter().map(String::as_str));
    let detections = file("detections.json");
    std::fs::write(&detections, &millpose(&args).stdout).unwrap();
    let refine = |extra: &[&str]| {
        let mut args = vec![
            "refine-target".to_string(),
            "--camera".into(),
            file("camera.toml"),
            "--target".into(),
            file("target.toml"),
            "--recording".into(),
            cal_s.clone(),
            "--out".into(),
            file("refined_again.toml"),
            "--truth".into(),
            file("true_target.toml"),
            "--json".into(),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        json::<RefineDocument>(&millpose(&args.iter().map(String::as_str).collect::<Vec<_>>()))
    };
    let from_file = refine(&["--detections", &detections]);
    let again = from_file.reprojection_mse_px.after.mean;
    // Read back exactly (float_roundtrip), the same markers give the same solve to rounding.
    assert!((again - results[0]).abs() < 1e-12 * results[0], "{again} vs {}: {from_file:?}", results[0]);
    assert_eq!(from_file.markers.len() * 4, from_file.corners_refined);
    // The view masks leave detections out and refine fewer corners, each nearer its truth.
    let masked = refine(&["--detections", &detections, "--max-view-angle", "60", "--min-gap", "1"]);
    assert!(masked.masked_detections > 0, "{masked:?}");
    assert!(masked.corners_refined < from_file.corners_refined);
    let rms = masked.corner_rms_mm.unwrap();
    assert!(rms.after < 0.5 * rms.before, "{masked:?}");
    // A detections file that lacks the recording's images is refused, naming the image.
    std::fs::write(&detections, r#"{"images": [{"path": "other.png", "markers": []}]}"#).unwrap();
    let mut args =
        vec!["refine-target", "--camera", &camera, "--recording", &cal_s, "--detections", &detections];
    let target = file("target.toml");
    let out = file("r.toml");
    args.extend(["--target", &target, "--out", &out]);
    let output = millpose(&args);
    assert!(!output.status.success());
    assert!(
        String::from_utf8_lossy(&output.stderr).contains("frame_0000.png"),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    // The pose with the refined target is nearer the truth than with the CAD one.
    let (cad, refined) = (pose_error_mm(&cal, "target.toml"), pose_error_mm(&cal, "refined_lm_across.toml"));
    assert!(refined < 0.8 * cad, "pose error {cad} mm with CAD, {refined} mm refined");
}

#[test]
fn bad_recordings_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().display().to_string();
    let camera = dir.path().join("camera.toml");
    std::fs::write(&camera, "width = 640\nheight = 480\nfx = 1000.0\nfy = 1000.0\ncx = 320.0\ncy = 240.0\n")
        .unwrap();
    let target = dir.path().join("target.toml").display().to_string();
    assert!(millpose(&["target", "--out", &target]).status.success());
    let camera = camera.display().to_string();
    let out = dir.path().join("r.toml").display().to_string();
    let args = ["refine-target", "--camera", &camera, "--target", &target, "--recording", &d, "--out", &out];
    let output = millpose(&args);
    assert!(!output.status.success());
    assert!(
        String::from_utf8_lossy(&output.stderr).contains("recording.json"),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    // Every image without a pose or unreadable: nothing usable remains.
    std::fs::write(
        dir.path().join("recording.json"),
        r#"{"images": [{"path": "a.png"}, {"path": "missing.png", "camera_from_target": {"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation_mm": [0,0,1000]}}]}"#,
    )
    .unwrap();
    let output = millpose(&args);
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("no usable sample"), "{stderr}");
}
