//! The cell owner's camera-to-base (hand-eye) calibration, done the way the real one is: the camera's pose
//! of the target is registered to the laser tracker's over poses along the machining path, so that the
//! camera's poses carried into FB agree with the tracker's on average there.
//!
//! The camera's poses in this registration are the production pipeline's ([`pipeline_pose`]): a still
//! frame of the true cell (the lens as it images, the target as built) rendered without noise and run
//! through the detector and the pose estimator, which know the calibrated lens and the designed target.
//! What the lens and the target as built get wrong (the focal length's breathing, a face off its design)
//! is absorbed by the registration where the target was, and left to grow with the distance from there;
//! and the registration sees the markers the pipeline sees, so a marker the detector misses or the
//! estimator rejects biases neither. The image noise's share of the registration's error is drawn
//! ([`ErrorsSection::camera_to_base_deg`](crate::scenario::ErrorsSection), applied about the poses'
//! centre, where a registration's translation is best determined).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use millpose_core::pipeline::PosePipeline;
use millpose_core::pose::mean_rotation;
use millpose_core::sources::CameraFrame;

use crate::Result;
use crate::render::rig::CameraRig;

/// The pipeline's pose of the target held still at `camera_from_target` (true) before `rig`, frame `index`
/// rendered without noise; `None` where the pipeline finds none.
pub fn pipeline_pose(
    rig: &mut CameraRig,
    pipeline: &mut PosePipeline,
    index: usize,
    camera_from_target: &Isometry3<f64>,
) -> Result<Option<Isometry3<f64>>> {
    let frame = rig.capture_still(index, 0.0, camera_from_target, false)?;
    let frame = CameraFrame {
        index,
        time_s: 0.0,
        device_time_s: 0.0,
        exposure_us: 0.0,
        image: frame.image.to_gray8(),
    };
    Ok(pipeline.process(&frame).pose.map(|p| p.camera_from_target))
}

/// The registered `fb_from_camera`: the mean over `fb_from_targets` (true poses of the target) of what
/// each pose says the camera's pose is, the tracker's truth against the camera's pose of the target
/// (`solve`'s, from the true `camera_from_target` at the camera's true pose `fb_from_camera`); then turned
/// and shifted by `error` about the centre of the poses solved. `None` when no pose could be solved.
pub fn register(
    fb_from_camera: &Isometry3<f64>,
    fb_from_targets: &[Isometry3<f64>],
    error: &Isometry3<f64>,
    mut solve: impl FnMut(&Isometry3<f64>) -> Result<Option<Isometry3<f64>>>,
) -> Result<Option<Isometry3<f64>>> {
    let (mut solved_poses, mut estimates) = (Vec::new(), Vec::new());
    for fb_from_target in fb_from_targets {
        if let Some(solved) = solve(&(fb_from_camera.inverse() * fb_from_target))? {
            solved_poses.push(fb_from_target);
            estimates.push(fb_from_target * solved.inverse());
        }
    }
    let rotations: Vec<UnitQuaternion<f64>> = estimates.iter().map(|e| e.rotation).collect();
    let Some(rotation) = mean_rotation(&rotations, 1) else { return Ok(None) };
    let n = estimates.len() as f64;
    let translation = estimates.iter().map(|e| e.translation.vector).sum::<Vector3<f64>>() / n;
    let registered = Isometry3::from_parts(Translation3::from(translation), rotation);
    let centre = solved_poses.iter().map(|p| p.translation.vector).sum::<Vector3<f64>>() / n;
    let about = Isometry3::from_parts(Translation3::from(centre), UnitQuaternion::identity());
    Ok(Some(about * error * about.inverse() * registered))
}

/// The relative change of a lens's focal length (its image distance, which the pinhole model's focal length
/// is) between focus at `calibrated_at_m` and at `working_m`, for a lens of focal length `lens_m` (thin-lens
/// law `v = f d / (d - f)`): the true focal length is the calibrated one times `1 +` this. Zero when either
/// distance is no longer than the lens's focal length (0: focused where calibrated; scenarios refuse other
/// such distances).
pub fn focus_breathing(lens_m: f64, calibrated_at_m: f64, working_m: f64) -> f64 {
    if lens_m <= 0.0 || calibrated_at_m <= lens_m || working_m <= lens_m {
        return 0.0;
    }
    let image_distance = |d: f64| lens_m * d / (d - lens_m);
    image_distance(working_m) / image_distance(calibrated_at_m) - 1.0
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests fail loudly")]
    use super::*;
    use crate::scenario::default_camera;
    use millpose_core::camera::Camera;
    use millpose_core::lsq::LmConfig;
    use millpose_core::pnp::{Correspondence, reprojection};
    use millpose_core::target::Target;
    use millpose_core::target::five_face::FiveFaceConfig;

    // A pose solver without a renderer, for the registration's arithmetic: every corner of the markers
    // facing the camera, projected exactly, solved with the calibrated lens and the design.

    /// A marker takes part in a pose when it faces the camera at least this much (the cosine between its
    /// normal and the direction to the camera: within about 70 deg).
    const FACING_COS: f64 = 0.35;

    /// The lens and target the pipeline knows, and the true ones the camera images (for the solver below).
    #[derive(Clone, Copy, Debug)]
    struct Optics<'a> {
        /// The lens as calibrated.
        calibrated: &'a Camera,
        /// The lens as it images at the working distance.
        true_camera: &'a Camera,
        /// The target's design.
        design: &'a Target,
        /// The target as built.
        built: &'a Target,
    }

    /// The camera's pose of the target at `camera_from_target` (true), solved from the built target's visible
    /// corners projected through the true lens, with the calibrated lens and the design; `None` where fewer
    /// than two markers face the camera within the image.
    fn camera_pose(optics: &Optics<'_>, camera_from_target: &Isometry3<f64>) -> Option<Isometry3<f64>> {
        let mut correspondences = Vec::new();
        let mut markers = 0;
        for (built, design) in optics.built.markers.iter().zip(&optics.design.markers) {
            let centre = camera_from_target * built.centre();
            let normal = camera_from_target.rotation * built.normal();
            if normal.dot(&(-centre.coords.normalize())) < FACING_COS {
                continue;
            }
            let seen: Vec<_> = built
                .corners_m
                .iter()
                .zip(&design.corners_m)
                .filter_map(|(b, d)| {
                    let px = optics.true_camera.project(&(camera_from_target * b))?;
                    let inside = px.x >= 0.0
                        && px.y >= 0.0
                        && px.x < f64::from(optics.true_camera.width)
                        && px.y < f64::from(optics.true_camera.height);
                    inside.then(|| Correspondence::point(*d, px))
                })
                .collect();
            if seen.len() == 4 {
                correspondences.extend(seen);
                markers += 1;
            }
        }
        if markers < 2 {
            return None;
        }
        let active = vec![true; correspondences.len()];
        let solution = reprojection::solve(
            optics.calibrated,
            &correspondences,
            &active,
            camera_from_target,
            &LmConfig::default(),
        );
        solution.cost.is_finite().then_some(solution.state)
    }

    #[test]
    fn breathing_of_an_8_5_mm_lens_calibrated_at_0_3_m_and_used_at_1_5_m() {
        let b = focus_breathing(0.0085, 0.3, 1.5);
        // v(0.3) = 8.748 mm, v(1.5) = 8.548 mm.
        assert!((b + 0.02281).abs() < 1e-4, "{b}");
        assert_eq!(focus_breathing(0.0085, 0.0, 1.5), 0.0);
        assert!(focus_breathing(0.0085, 1.5, 1.5).abs() < 1e-15);
    }

    #[test]
    fn the_registration_absorbs_a_scale_error_where_the_target_was() {
        let design = FiveFaceConfig::default().build();
        let calibrated = default_camera();
        let mut lens = calibrated;
        lens.fx *= 0.98;
        lens.fy *= 0.98;
        let optics = Optics { calibrated: &calibrated, true_camera: &lens, design: &design, built: &design };
        // The camera 1.5 m from the target, looking at it (+z of the camera towards the target).
        let fb_from_camera = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 1.5),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
        let turned = |x: f64| {
            Isometry3::from_parts(
                Translation3::new(0.0, 0.0, x),
                UnitQuaternion::from_euler_angles(0.3, -0.2, 0.1),
            )
        };
        let poses: Vec<_> = [-0.1, 0.0, 0.1].iter().map(|&x| turned(x)).collect();
        let solve = |camera_from_target: &Isometry3<f64>| Ok(camera_pose(&optics, camera_from_target));
        let registered = register(&fb_from_camera, &poses, &Isometry3::identity(), solve).unwrap().unwrap();
        // Unregistered, the 2 % too long focal length puts the target 30 mm too far; registered, the mean
        // error over the poses (1.4 to 1.6 m away) is gone, while each keeps the part that grows with its
        // depth from their centre (2 % of 0.1 m).
        let error_at = |cal: &Isometry3<f64>, pose: &Isometry3<f64>| {
            let solved = camera_pose(&optics, &(fb_from_camera.inverse() * pose)).unwrap();
            ((cal * solved).translation.vector - pose.translation.vector) * 1e3
        };
        let before = error_at(&fb_from_camera, &poses[1]).norm();
        assert!(before > 25.0, "{before} mm before");
        let errors: Vec<_> = poses.iter().map(|p| error_at(&registered, p)).collect();
        let mean = errors.iter().sum::<Vector3<f64>>() / 3.0;
        assert!(mean.norm() < 0.05, "{mean:?} mm mean");
        assert!(errors[0].norm() > 1.5 && errors[0].norm() < 2.5, "{:?} mm at the farthest", errors[0]);
    }
}
