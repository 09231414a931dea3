//! The camera-to-base registration through the production pipeline (`sim::twin::hand_eye`): in a cell with
//! nothing wrong it finds the true camera, up to the pipeline's own error on rendered frames, and the
//! faces' construction errors move it by what they make the pipeline's poses say.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

use std::path::Path;

use millpose_sim::scenario::Scenario;
use millpose_sim::twin::Twin;

/// milling-1's cell with `errors` set as given (`--set` syntax), registered along its path.
fn registered(errors: &[&str]) -> (nalgebra::Isometry3<f64>, nalgebra::Isometry3<f64>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/milling-1.toml");
    let overrides: Vec<String> = errors.iter().map(|e| format!("errors.{e}")).collect();
    let twin = Twin::prepare(Scenario::load_with(&path, &overrides).unwrap(), Some(60.0)).unwrap();
    assert_eq!(twin.errors.registration_poses, 200);
    (twin.fb_from_camera, twin.calibration.fb_from_camera)
}

/// Distance (mm) and angle (deg) between two poses.
fn apart(a: &nalgebra::Isometry3<f64>, b: &nalgebra::Isometry3<f64>) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.translation.vector.norm() * 1e3, d.rotation.angle().to_degrees())
}

#[test]
fn the_registration_finds_the_true_camera_of_an_exact_cell() {
    let exact = [
        "target_face_position_mm=0",
        "target_face_rotation_deg=0",
        "focal_length_rel=0",
        "principal_point_px=0",
        "distortion_k1=0",
        "intrinsics_calibrated_at_mm=0",
        "camera_to_base_mm=0",
        "camera_to_base_deg=0",
    ];
    let (truth, found) = registered(&exact);
    let (mm, deg) = apart(&truth, &found);
    // What is left is the pipeline's own error on noise-free renders, which a real registration absorbs
    // alike: about 0.05 deg a pose (the shared cube case: 0.053 deg), 1.2 mm at 1.5 m (measured 1.24 mm,
    // 0.046 deg).
    assert!(mm < 2.0 && deg < 0.08, "{mm} mm, {deg} deg off the true camera");
    // The faces as glued (1 mm, 1 deg each, the default draw) turn the pipeline's poses of the target by
    // about a degree on average, which the registration absorbs by turning the camera: measured 1.19 deg,
    // 29 mm at the camera 1.4 m from the path.
    let glued = &exact[2..];
    let (truth, found) = registered(glued);
    let (mm, deg) = apart(&truth, &found);
    assert!(deg > 0.5 && deg < 2.0 && mm > 10.0 && mm < 60.0, "{mm} mm, {deg} deg off with glued faces");
}
