//! `millpose detect`, `pose` and `target` as users run them: JSON shapes, errors, the committed asset.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

mod common;

use std::path::Path;
use std::process::{Command, Output};

use millpose_core::camera::Camera;
use millpose_core::io::detections::{DetectionsFile, PosesFile};
use millpose_core::target::{Target, TargetMarker, five_face::FiveFaceConfig};
use nalgebra::{Isometry3, Point2, Point3, Vector3};

fn millpose(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_millpose")).args(args).output().unwrap()
}

/// A one-marker target (id 7, 60 mm, in the z = 0 plane), a camera, a pose, and the image they make.
fn scene(dir: &Path) -> (Isometry3<f64>, [Point2<f64>; 4]) {
    let camera = Camera::pinhole(640, 480, 900.0, 900.0, 319.5, 239.5);
    camera.save(&dir.join("camera.toml")).unwrap();
    let h = 0.03;
    let marker = TargetMarker {
        id: 7,
        corners_m: [
            Point3::new(-h, h, 0.0),
            Point3::new(h, h, 0.0),
            Point3::new(h, -h, 0.0),
            Point3::new(-h, -h, 0.0),
        ],
        junction: None,
    };
    Target { name: "one marker".into(), dictionary: "DICT_4X4_100".into(), markers: vec![marker] }
        .save(&dir.join("target.toml"))
        .unwrap();
    // Looking at the marker from 0.5 m, tilted 25 degrees about x and 10 about y (the camera's y is down,
    // the target's up: a half turn about x).
    let camera_from_target =
        Isometry3::new(Vector3::new(0.01, -0.02, 0.5), Vector3::new(std::f64::consts::PI + 0.43, 0.17, 0.05));
    let corners = marker.corners_m.map(|p| camera.project(&(camera_from_target * p)).unwrap());
    let image = common::render_markers(640, 480, &[(7, common::marker_homography(corners))], 1.0, 4);
    image.save_png(&dir.join("frame.png")).unwrap();
    (camera_from_target, corners)
}

#[test]
fn detect_json_has_the_documented_shape() {
    let dir = tempfile::tempdir().unwrap();
    let (_, corners) = scene(dir.path());
    let frame = dir.path().join("frame.png");
    let out = millpose(&["detect", frame.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let doc: DetectionsFile = serde_json::from_slice(&out.stdout).unwrap();
    let image = &doc.images[0];
    assert!(image.path.ends_with("frame.png"));
    assert!(image.detect_secs.unwrap() > 0.0);
    assert_eq!((image.width, image.height), (Some(640), Some(480)));
    let marker = &image.markers[0];
    assert_eq!(marker.id, 7);
    for (g, c) in marker.corners_px.iter().zip(&corners) {
        assert!((g[0] - c.x).hypot(g[1] - c.y) < 0.25, "{g:?} vs {c}");
    }
}

#[test]
fn pose_json_recovers_the_pose() {
    let dir = tempfile::tempdir().unwrap();
    let (truth, _) = scene(dir.path());
    let d = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let out = millpose(&[
        "pose",
        "--camera",
        &d("camera.toml"),
        "--target",
        &d("target.toml"),
        &d("frame.png"),
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let doc: PosesFile = serde_json::from_slice(&out.stdout).unwrap();
    let image = &doc.images[0];
    let pose = image.camera_from_target.unwrap();
    let (t, r) = (pose.translation_mm, pose.rotation);
    let tt = truth.translation.vector * 1000.0;
    // One 60 mm marker at 0.5 m: depth is the weakest direction; a few tenths of a mm.
    assert!((Vector3::new(t[0], t[1], t[2]) - tt).norm() < 1.0, "{t:?} vs {tt}");
    let rt = truth.rotation.to_rotation_matrix();
    for i in 0..3 {
        for j in 0..3 {
            assert!((r[i][j] - rt[(i, j)]).abs() < 0.01, "rotation rows");
        }
    }
    assert!(image.pose_secs.unwrap() > 0.0);
    assert!(image.reprojection_rms_px.unwrap() < 0.3);
    assert_eq!(image.markers_used, Some(1));
}

#[test]
fn unreadable_images_are_reported_and_the_rest_processed() {
    let dir = tempfile::tempdir().unwrap();
    scene(dir.path());
    let bad = dir.path().join("bad.png");
    std::fs::write(&bad, b"\x89PNG\r\n\x1a\n garbage").unwrap();
    let frame = dir.path().join("frame.png");
    let out = millpose(&["detect", bad.to_str().unwrap(), frame.to_str().unwrap(), "--json"]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("bad.png") && !stderr.contains("panicked"), "{stderr}");
    assert_eq!(stderr.matches("bad.png").count(), 1, "the file named once: {stderr}");
    let doc: DetectionsFile = serde_json::from_slice(&out.stdout).unwrap();
    let error = doc.images[0].error.as_deref().unwrap();
    assert!(error.contains("cannot read the header"), "{error}");
    assert_eq!(doc.images[1].markers[0].id, 7);
    let missing =
        millpose(&["pose", "--camera", "/nonexistent.toml", "--target", "/x.toml", frame.to_str().unwrap()]);
    assert_eq!(missing.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/nonexistent.toml"));
}

#[test]
fn target_command_writes_the_committed_asset() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.toml");
    assert!(millpose(&["target", "--out", path.to_str().unwrap()]).status.success());
    let written = Target::load(&path).unwrap();
    assert_eq!(written.markers.len(), 40);
    assert_eq!(written, FiveFaceConfig::default().build());
    // The asset in the repository is exactly what the generator writes.
    let asset = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/five_face_target.toml");
    assert_eq!(std::fs::read_to_string(asset).unwrap(), std::fs::read_to_string(&path).unwrap());
}
