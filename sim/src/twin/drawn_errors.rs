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

/// The target as built: each face (the markers of one plane) moved rigidly about its centre, a wedge then
/// lifted off the face it stands on where the motion sank it in ([`rest_on_faces`]), then each flat
/// rectangular marker's print (one without junction corners) moved within its face, each corner by
/// `target_print_mm` per axis (1 sigma): shifted, turned and stretched along its sides.
pub fn build_target(design: &Target, errors: &ErrorsSection, rng: &mut ChaCha8Rng) -> Target {
    let mut built = design.clone();
    // Moved faces no longer meet exactly: the built target keeps the design's junction corners.
    built.name_junctions(Some(&design.junction_corners()));
    let (groups, motions) = face_motions(design, errors, rng);
    move_groups(&mut built, &groups, &rest_on_faces(design, &groups, &motions));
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

/// The plane groups of `design` (its faces' flat markers, and each wedge) and each one's drawn rigid
/// motion about its centre.
fn face_motions(
    design: &Target,
    errors: &ErrorsSection,
    rng: &mut ChaCha8Rng,
) -> (Vec<Vec<usize>>, Vec<Isometry3<f64>>) {
    let groups = design.plane_groups();
    let motions = groups
        .iter()
        .map(|members| {
            let centre = members.iter().map(|&i| design.markers[i].centre().coords).sum::<Vector3<f64>>()
                / members.len() as f64;
            let motion = perturbation(rng, errors.target_face_position_mm, errors.target_face_rotation_deg);
            let about = Isometry3::from_parts(Translation3::from(centre), UnitQuaternion::identity());
            about * motion * about.inverse()
        })
        .collect();
    (groups, motions)
}

/// Moves the markers of each group of `target` by its motion.
fn move_groups(target: &mut Target, groups: &[Vec<usize>], motions: &[Isometry3<f64>]) {
    for (members, moved) in groups.iter().zip(motions) {
        for &i in members {
            for c in &mut target.markers[i].corners_m {
                *c = moved * *c;
            }
        }
    }
}

/// `motions` (one per plane group of `design`) with every group that stands on another (a wedge, whose low
/// edge lies on its face's plane) lifted along that face's moved normal until none of its corners on the face
/// is below it. A wedge is glued onto its face: drawn independently, half the motions would sink its low edge
/// into the face, which then hides a strip of its border and the marker cannot be read (a 1 mm, 1 deg
/// construction error hid 4 of the 12 markers a hole-milling replay sees, every frame). A print on the body
/// itself (a face) rests on nothing the renderer draws, so faces keep their motions.
fn rest_on_faces(design: &Target, groups: &[Vec<usize>], motions: &[Isometry3<f64>]) -> Vec<Isometry3<f64>> {
    /// A corner within this of a plane lies on it, m.
    const ON_PLANE_M: f64 = 1e-9;
    let plane = |g: &[usize]| {
        let m = &design.markers[g[0]];
        (m.corners_m[0], m.normal())
    };
    groups
        .iter()
        .zip(motions)
        .enumerate()
        .map(|(k, (members, moved))| {
            let corners: Vec<_> = members.iter().flat_map(|&i| design.markers[i].corners_m).collect();
            let (_, own) = plane(members);
            let base = groups.iter().zip(motions).enumerate().find_map(|(f, (face, face_moved))| {
                let (origin, normal) = plane(face);
                let on: Vec<_> =
                    corners.iter().filter(|c| ((*c - origin).dot(&normal)).abs() < ON_PLANE_M).collect();
                (f != k && !on.is_empty() && own.dot(&normal) < 1.0 - 1e-9)
                    .then(|| (on, face_moved * origin, face_moved.rotation * normal))
            });
            let Some((on, origin, normal)) = base else { return *moved };
            let depth = on.iter().map(|c| (moved * **c - origin).dot(&normal)).fold(0.0, f64::min);
            Translation3::from(normal * -depth) * moved
        })
        .collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests fail loudly")]
    use super::*;
    use crate::render::geometry::{BodyConfig, SceneGeometry};
    use millpose_core::target::five_face::FiveFaceConfig;

    #[test]
    fn built_wedges_rest_on_their_faces_and_stay_readable() {
        let design = FiveFaceConfig::default().build();
        let errors = ErrorsSection {
            target_face_position_mm: 1.0,
            target_face_rotation_deg: 1.0,
            ..ErrorsSection::none()
        };
        let body = BodyConfig::default();
        // Each wedge from 1 m along its own normal, and how many are wholly in sight.
        let readable = |target: &Target| {
            let scene = SceneGeometry::from_built(&design, target, &body).unwrap();
            (0..target.markers.len())
                .filter(|&i| {
                    let m = &target.markers[i];
                    design.plane_groups().iter().any(|g| g == &vec![i])
                        && scene.marker_visibility(target, i, &(m.centre() + m.normal())) == Some(true)
                })
                .count()
        };
        assert_eq!(readable(&design), 20);
        let (mut sunk, mut rested, mut lifted, mut wedges) = (0, 0, 0, 0);
        for seed in 0..10 {
            let (groups, motions) = face_motions(&design, &errors, &mut Stream::CellErrors.rng(seed));
            let mut free = design.clone();
            free.name_junctions(Some(&design.junction_corners()));
            let mut built = free.clone();
            move_groups(&mut free, &groups, &motions);
            let resting = rest_on_faces(&design, &groups, &motions);
            move_groups(&mut built, &groups, &resting);
            let as_built = build_target(&design, &errors, &mut Stream::CellErrors.rng(seed));
            assert!(built == as_built, "seed {seed}: the built target is the resting motions'");
            sunk += readable(&free);
            rested += readable(&built);
            for (g, members) in groups.iter().enumerate().filter(|(_, g)| g.len() == 1) {
                // Wedge `8 f + 4 + k` stands on face f, whose flat markers are `8 f .. 8 f + 3`.
                let i = members[0];
                let f = (design.markers[i].id as usize / 8) * 8;
                let on_face = |c: &nalgebra::Point3<f64>| {
                    let d = &design.markers[f];
                    ((c - d.corners_m[0]).dot(&d.normal())).abs() < 1e-9
                };
                let face = &built.markers[f];
                let heights: Vec<f64> = (design.markers[i].corners_m.iter().zip(&built.markers[i].corners_m))
                    .filter(|(d, _)| on_face(d))
                    .map(|(_, b)| (b - face.corners_m[0]).dot(&face.normal()))
                    .collect();
                assert_eq!(heights.len(), 2, "marker {}: its low edge", design.markers[i].id);
                let lowest = heights.iter().copied().fold(f64::INFINITY, f64::min);
                assert!(lowest > -1e-12, "marker {} sinks {lowest} m into its face", design.markers[i].id);
                lifted += usize::from(resting[g] != motions[g]);
                wedges += 1;
            }
        }
        // About half the draws sank a wedge, which was lifted until it touched. Sunk, 114 of the 200 were
        // wholly in sight; resting, 188 (the rest hidden at an edge by the neighbouring face, moved out).
        assert!(lifted > wedges / 4 && lifted < 3 * wedges / 4, "{lifted} of {wedges}");
        assert!(
            rested * 10 >= wedges * 9 && sunk * 10 < wedges * 7,
            "readable: {rested} resting, {sunk} sunk"
        );
    }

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
