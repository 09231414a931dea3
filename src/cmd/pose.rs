//! `millpose pose`: the target's pose in image files.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use millpose_core::aruco::{Detector, DetectorConfig};
use millpose_core::camera::Camera;
use millpose_core::image::GrayImage;
use millpose_core::io::PoseMm;
use millpose_core::io::detections::{ImagePose, MarkerCorners, POSES_FORMAT, PosesFile};
use millpose_core::pnp::{PoseConfig, PoseEstimator};
use millpose_core::target::{JunctionMode, Target};

use super::detect::{each_image, finish, fits_camera};
use crate::cmd::named;

/// Estimate the pose of a marker target in each image: camera_from_target.
///
/// Detects the target's markers, then runs Levenberg-Marquardt on the reprojection error of all their
/// corners from a closed-form start (or from the previous image's pose when it fits, as when tracking a
/// sequence), rejecting outlier corners. Translation in mm, rotation as a 3 x 3 matrix (rows), mapping
/// target coordinates into the camera frame (x right, y down, z forward).
///
/// Example: millpose pose --camera camera.toml --target target.toml frame_*.png --json
#[derive(clap::Args, Debug)]
pub struct PoseArgs {
    /// Camera file: camera.toml (width height fx fy cx cy skew distortion) or an OpenCV calibration
    /// (FileStorage YAML/JSON with camera_matrix and distortion_coefficients).
    #[arg(long, value_name = "FILE")]
    camera: PathBuf,

    /// Target file: target.toml with the markers' corners in mm (see `millpose target`).
    #[arg(long, value_name = "FILE")]
    target: PathBuf,

    /// Image files, in sequence order.
    #[arg(required = true, value_name = "IMAGE")]
    images: Vec<PathBuf>,

    /// How a junction corner's residual counts: `across` (only across the marker's side edge through it),
    /// `point` (all of it) or `auto` (across where the target file names its junctions, as the targets
    /// `millpose refine-target` writes and the twin's true targets do; point for a design). A junction
    /// corner stands on another face of the target (the low edge of a tilted marker's wedge on the face
    /// below), where a face in front cuts the marker or a gap moves the edge: the detected corner slides
    /// along the side edges, while a design's corner there is where the surfaces meet.
    #[arg(long, value_name = "MODE", value_parser = named::<JunctionMode>(), default_value_t = JunctionMode::Auto)]
    junctions: JunctionMode,

    /// Print one JSON document on stdout instead of the text report.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &PoseArgs) -> Result<()> {
    let camera = Camera::load(&args.camera)?;
    let target = Target::load(&args.target)?;
    let mut detector =
        Detector::new(DetectorConfig::default(), camera.width as usize, camera.height as usize);
    let mut estimator = PoseEstimator::new(PoseConfig { junctions: args.junctions, ..PoseConfig::default() });
    let mut detections = Vec::new();
    let read = |path: &Path, image: GrayImage| -> Result<std::result::Result<ImagePose, String>> {
        if let Err(e) = fits_camera(&image, &camera) {
            return Ok(Err(e));
        }
        let started = Instant::now();
        detector.detect(&image.view(), Some(&camera), &mut detections);
        let detect_secs = started.elapsed().as_secs_f64();
        let started = Instant::now();
        let result = estimator.estimate(&camera, &target, &detections);
        let pose_secs = started.elapsed().as_secs_f64();
        if !args.json {
            match &result {
                Some(p) => {
                    let t = p.camera_from_target.translation.vector * 1000.0;
                    crate::output::line(&format!(
                        "{}: {} markers, pose t = ({:.2}, {:.2}, {:.2}) mm, reprojection RMS {:.3} px, {} corners, {} iterations",
                        path.display(),
                        detections.len(),
                        t.x,
                        t.y,
                        t.z,
                        p.reprojection_rms_px,
                        p.corners_used,
                        p.iterations
                    ))?;
                }
                None => crate::output::line(&format!(
                    "{}: {} markers, no pose",
                    path.display(),
                    detections.len()
                ))?,
            }
        }
        Ok(Ok(ImagePose {
            path: path.display().to_string(),
            detect_secs: Some(detect_secs),
            error: None,
            markers: detections.iter().map(MarkerCorners::of).collect(),
            camera_from_target: result.as_ref().map(|p| PoseMm::of(&p.camera_from_target)),
            pose_secs: Some(pose_secs),
            reprojection_rms_px: result.as_ref().map(|p| p.reprojection_rms_px),
            markers_used: result.as_ref().map(|p| p.markers_used),
            iterations: result.as_ref().map(|p| p.iterations),
            converged: result.as_ref().map(|p| p.converged),
        }))
    };
    let (images, failures) = each_image(&args.images, read, |path, error| {
        ImagePose::unreadable(path.display().to_string(), error)
    })?;
    let file = PosesFile { format: millpose_core::io::format_tag(POSES_FORMAT), images };
    finish(args.json.then_some(&file), failures, args.images.len())
}
