//! `millpose render` as users run it: the files it writes, the truth they can score against, and the
//! errors for a bad scenario or a machine without a usable driver.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

use std::path::Path;
use std::process::{Command, Output};

use millpose_core::aruco::{Detector, DetectorConfig};
use millpose_core::camera::Camera;
use millpose_core::image::GrayImage;
use millpose_core::io::truth::{RenderSummary, TruthFile};

fn millpose(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_millpose"));
    command.args(args);
    for (key, value) in env {
        command.env(key, value);
    }
    command.output().unwrap()
}

fn scenario() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/milling-1.toml").display().to_string()
}

#[test]
fn render_writes_frames_camera_target_and_truth() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("frames");
    let out_s = out.display().to_string();
    let output = millpose(&["render", &scenario(), "--frames", "3", "--out", &out_s, "--json"], &[]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let summary: RenderSummary = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(summary.frames, 3);
    let delivered = summary.delivered;
    assert!(delivered >= 2, "{summary:?}");

    let truth: TruthFile = millpose_core::io::read_json(&out.join("truth.json")).unwrap();
    let meta = truth.meta.as_ref().unwrap();
    assert_eq!((truth.header.kind.as_str(), meta.kind.as_str()), ("millpose-render", "millpose-render"));
    assert_eq!((truth.header.scenario.as_str(), meta.scenario.as_str()), ("milling-1", "milling-1"));
    let images = &truth.images;
    assert_eq!(images.len(), delivered);
    let camera = Camera::load(&out.join("camera.toml")).unwrap();
    assert!(out.join("target.toml").is_file());

    // Each delivered frame decodes, and the detector finds the markers the truth says are clearly visible,
    // within a pixel of the truth's corners.
    let mut detector =
        Detector::new(DetectorConfig::default(), camera.width as usize, camera.height as usize);
    let mut found = Vec::new();
    let mut clear = 0;
    for image in images {
        let path = out.join(&image.path);
        let gray = GrayImage::load(&path).unwrap();
        assert_eq!((gray.width as u32, gray.height as u32), (camera.width, camera.height));
        assert!(image.camera_from_target.to_isometry().is_ok(), "{image:?}");
        detector.detect(&gray.view(), Some(&camera), &mut found);
        for marker in &image.markers {
            if !marker.clear || marker.side_px < 25.0 {
                continue;
            }
            clear += 1;
            let id = marker.id;
            let detection = found
                .iter()
                .find(|d| d.id == id)
                .unwrap_or_else(|| panic!("marker {id} not found in {path:?}"));
            for (corner, expected) in detection.corners_px.iter().zip(&marker.corners_px) {
                let dx = corner.x - expected[0];
                let dy = corner.y - expected[1];
                assert!(dx.hypot(dy) < 1.0, "marker {id} corner off by ({dx}, {dy}) px");
            }
        }
    }
    assert!(clear >= 2, "too few clearly visible markers to test: {clear}");
}

#[test]
fn bad_scenarios_and_missing_drivers_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("frames").display().to_string();

    let missing = dir.path().join("nope.toml").display().to_string();
    let output = millpose(&["render", &missing, "--frames", "1", "--out", &out], &[]);
    assert!(!output.status.success());
    assert!(String::from_utf8_lossy(&output.stderr).contains("nope.toml"));

    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "name = \"x\"\nprocess = \"turning\"\nduration_s = 1.0\nseed = 1\n").unwrap();
    let output = millpose(&["render", &bad.display().to_string(), "--frames", "1", "--out", &out], &[]);
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("turning"), "{stderr}");

    let output = millpose(&["render", &scenario(), "--frames", "0", "--out", &out], &[]);
    assert!(!output.status.success());

    // A backend no machine here has: the error says which packages provide a CPU driver.
    let output =
        millpose(&["render", &scenario(), "--frames", "1", "--out", &out], &[("WGPU_BACKEND", "dx12")]);
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("mesa-vulkan-drivers"), "{stderr}");
}
