//! What the real cell gets wrong, drawn once per scenario from its seed ([`Stream::CellErrors`]): the
//! lens's intrinsics against their calibration, the target as built against its design, the hand-eye
//! calibrations of the camera and of the target. The renderer sees the truth, the pipeline the
//! calibration, so the LM pose is wrong for the physical reasons the real one is.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::ChaCha8Rng;

use millpose_core::camera::Camera;
use millpose_core::io::run::DrawnErrors;
use millpose_core::pose::MM_PER_M;
use millpose_core::random::{Stream, standard_normal};
use millpose_core::target::Target;

use crate::scenario::{ErrorsSection, Scenario};

/// The errors of one scenario's cell.
#[derive(Clone, Debug, PartialEq)]
pub struct CellErrors {
    /// The true camera (what the lens does; the scenario's camera is its calibration).
    pub camera: Camera,
    /// The target as built (the scenario's target is its design).
    pub target: Target,
    /// The camera-to-base calibration's error: the calibrated `fb_from_camera` is the true one times this.
    pub camera_to_base: Isometry3<f64>,
    /// The target-to-tool calibration's error, likewise on the right of the true `target_from_tool`.
    pub target_to_tool: Isometry3<f64>,
}

impl CellErrors {
    /// The errors of `scenario`, drawn from its seed in a fixed order (intrinsics, target, camera, tool).
    pub fn draw(scenario: &Scenario) -> Self {
        let e = scenario.file.errors;
        let mut rng = Stream::CellErrors.rng(e.seed.unwrap_or(scenario.file.seed));
        let calibrated = scenario.camera;
        let mut camera = calibrated;
        let focal = 1.0 + e.focal_length_rel * standard_normal(&mut rng);
        camera.fx = calibrated.fx * focal;
        camera.fy = calibrated.fy * focal * (1.0 + 0.2 * e.focal_length_rel * standard_normal(&mut rng));
        camera.cx = calibrated.cx + e.principal_point_px * standard_normal(&mut rng);
        camera.cy = calibrated.cy + e.principal_point_px * standard_normal(&mut rng);
        camera.distortion.k1 = calibrated.distortion.k1 + e.distortion_k1 * standard_normal(&mut rng);
        let target = build_target(&scenario.target, &e, &mut rng);
        let camera_to_base = perturbation(&mut rng, e.camera_to_base_mm, e.camera_to_base_deg);
        let target_to_tool = perturbation(&mut rng, e.target_to_tool_mm, e.target_to_tool_deg);
        Self { camera, target, camera_to_base, target_to_tool }
    }

    /// Their sizes, for reports (calibrated minus true for the intrinsics).
    pub fn report(&self, scenario: &Scenario) -> DrawnErrors {
        let (calibrated, camera) = (&scenario.camera, &self.camera);
        let corner_max = (scenario.target.markers.iter().zip(&self.target.markers))
            .flat_map(|(a, b)| a.corners_m.iter().zip(&b.corners_m).map(|(p, q)| (p - q).norm()))
            .fold(0.0, f64::max);
        let (cm, cd) = size_of(&self.camera_to_base);
        let (tm, td) = size_of(&self.target_to_tool);
        DrawnErrors {
            focal_length_px: [calibrated.fx - camera.fx, calibrated.fy - camera.fy],
            principal_point_px: [calibrated.cx - camera.cx, calibrated.cy - camera.cy],
            distortion_k1: calibrated.distortion.k1 - camera.distortion.k1,
            camera_to_base_mm: cm,
            camera_to_base_deg: cd,
            target_to_tool_mm: tm,
            target_to_tool_deg: td,
            target_corner_max_mm: corner_max * MM_PER_M,
            focus_breathing_rel: 0.0,
            registration_poses: 0,
        }
    }
}

/// A normal vector with standard deviation `sigma` per axis.
fn normal3(rng: &mut ChaCha8Rng, sigma: f64) -> Vector3<f64> {
    Vector3::new(standard_normal(rng), standard_normal(rng), standard_normal(rng)) * sigma
}

/// A small random rigid motion: `mm` per axis of translation, `deg` per axis of rotation.
fn perturbation(rng: &mut ChaCha8Rng, mm: f64, deg: f64) -> Isometry3<f64> {
    let t = normal3(rng, mm / MM_PER_M);
    let r = normal3(rng, deg.to_radians());
    Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_scaled_axis(r))
}

/// The angle (deg) and distance (mm) of a rigid motion.
fn size_of(p: &Isometry3<f64>) -> (f64, f64) {
    (p.translation.vector.norm() * MM_PER_M, p.rotation.angle().to_degrees())
}

/// The target as built: each face (the markers of one plane) moved rigidly about its centre, then each flat
/// rectangular marker's print (one without junction corners) moved within its face, each corner by
/// `target_print_mm` per axis (1 sigma): shifted, turned and stretched along its sides.
pub fn build_target(design: &Target, errors: &ErrorsSection, rng: &mut ChaCha8Rng) -> Target {
    let mut built = design.clone();
    // Moved faces no longer meet exactly: the built target keeps the design's junction corners.
    built.name_junctions(Some(&design.junction_corners()));
    for members in design.plane_groups() {
        let centre = members.iter().map(|&i| design.markers[i].centre().coords).sum::<Vector3<f64>>()
            / members.len() as f64;
        let motion = perturbation(rng, errors.target_face_position_mm, errors.target_face_rotation_deg);
        let about = Isometry3::from_parts(Translation3::from(centre), UnitQuaternion::identity());
        let moved = about * motion * about.inverse();
        for &i in &members {
            for c in &mut built.markers[i].corners_m {
                *c = moved * *c;
            }
        }
    }
    if errors.target_print_mm > 0.0 {
        // Shift, turn and stretch along its sides (a rectangle still, which the renderer draws): per axis a
        // corner's variance is 2 parts from the shift, 1 from the turn and 2 from the stretch, `part` each.
        let part = errors.target_print_mm / MM_PER_M / 2.5f64.sqrt();
        for (m, on) in built.markers.iter_mut().zip(design.junction_corners()) {
            let [tl, tr, _, bl] = m.corners_m;
            let (right, up) = (tr - tl, tl - bl);
            // Only rectangular flat prints (a wedge's print ends at its low edge; the renderer draws
            // rectangles).
            if on.iter().any(|j| *j) || right.dot(&up).abs() > 1e-9 * right.norm() * up.norm() {
                continue;
            }
            let centre = m.centre();
            let (hx, hy) = (right.norm() / 2.0, up.norm() / 2.0);
            let (u, v) = (right / (2.0 * hx), up / (2.0 * hy));
            let shift = u * (part * standard_normal(rng)) + v * (part * standard_normal(rng));
            let turn = part / hx.hypot(hy) * standard_normal(rng);
            let (sx, sy) = (1.0 + part / hx * standard_normal(rng), 1.0 + part / hy * standard_normal(rng));
            let (cos, sin) = (turn.cos(), turn.sin());
            for c in &mut m.corners_m {
                let d = *c - centre;
                let (a, b) = (d.dot(&u) * sx, d.dot(&v) * sy);
                *c = centre + shift + u * (cos * a - sin * b) + v * (sin * a + cos * b);
            }
        }
    }
    built
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests fail loudly")]
    use super::*;
    use crate::render::geometry::{BodyConfig, SceneGeometry};
    use millpose_core::target::five_face::FiveFaceConfig;

    #[test]
    fn prints_move_within_their_faces_and_are_drawn_there() {
        let design = FiveFaceConfig::default().build();
        let errors = ErrorsSection { target_print_mm: 0.2, ..ErrorsSection::none() };
        let built = build_target(&design, &errors, &mut Stream::CellErrors.rng(3));
        let junctions = design.junction_corners();
        let (mut squared, mut corners) = (0.0, 0);
        for ((d, b), on) in design.markers.iter().zip(&built.markers).zip(&junctions) {
            let [tl, tr, br, bl] = b.corners_m;
            assert!((tl + br.coords - tr - bl.coords).norm() < 1e-12, "marker {} is no parallelogram", b.id);
            assert!((tr - tl).dot(&(tl - bl)).abs() < 1e-12, "marker {} is no rectangle", b.id);
            for (p, q) in d.corners_m.iter().zip(&b.corners_m) {
                let offset = q - p;
                if on.iter().any(|j| *j) {
                    assert_eq!(offset.norm(), 0.0, "a wedge's print moves only with its face");
                } else {
                    assert!(offset.dot(&d.normal()).abs() < 1e-12, "marker {} leaves its face", b.id);
                    squared += offset.norm_squared();
                    corners += 1;
                }
            }
        }
        // 160 draws (80 corners, two axes, correlated within each of 20 prints): within a quarter of 0.2 mm.
        let rms = (squared / corners as f64 / 2.0).sqrt() * MM_PER_M;
        assert!(corners == 80 && rms > 0.15 && rms < 0.25, "{corners} corners, {rms} mm per axis");
        // The renderer draws each print as built: points just inside its corners are on it, from in front.
        let scene = SceneGeometry::from_built(&design, &built, &BodyConfig::default()).unwrap();
        for (i, m) in built.markers.iter().enumerate() {
            if junctions[i].iter().any(|j| *j) {
                continue;
            }
            let eye = m.centre() + m.normal();
            assert_eq!(scene.marker_visibility(&built, i, &eye), Some(true), "marker {}", m.id);
        }
    }
}
