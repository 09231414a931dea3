//! `millpose detect` and `millpose pose`: markers and target poses in image files.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Result, bail};
use millpose_core::aruco::{Detection, Detector, DetectorConfig};
use millpose_core::camera::Camera;
use millpose_core::image::GrayImage;
use millpose_core::pnp::{PoseConfig, PoseEstimator, PoseResult};
use millpose_core::target::JunctionMode;
use millpose_core::target::Target;
use serde_json::{Value, json};

/// Detect ArUco markers (DICT_4X4_100) and their subpixel corners in images.
///
/// Corners are in pixels with pixel centres at integer coordinates (OpenCV's convention), in OpenCV's
/// order: top-left, top-right, bottom-right, bottom-left of the marker image. Colour images are converted
/// to grey, 16-bit ones scaled to 8 bits. An image that cannot be read is reported (on stderr, and with an
/// "error" field in the JSON) and the others are still processed; the exit status is then 1.
///
/// Example: millpose detect frame_*.png --json > markers.json
#[derive(clap::Args, Debug)]
pub struct DetectArgs {
    /// Image files (PNG, JPEG, BMP, PNM, TIFF).
    #[arg(required = true, value_name = "IMAGE")]
    images: Vec<PathBuf>,

    /// Camera file (camera.toml or an OpenCV calibration): refine corners on straight edges in
    /// undistorted coordinates (use it when the lens has noticeable distortion).
    #[arg(long, value_name = "FILE")]
    camera: Option<PathBuf>,

    /// Print one JSON document on stdout instead of the text report.
    #[arg(long)]
    json: bool,
}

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
    #[arg(long, value_name = "MODE", default_value = "auto", value_parser = ["auto", "across", "point"])]
    junctions: String,

    /// Print one JSON document on stdout instead of the text report.
    #[arg(long)]
    json: bool,
}

fn marker_json(d: &Detection) -> Value {
    json!({
        "id": d.id,
        "corners_px": d.corners_px.iter().map(|p| [p.x, p.y]).collect::<Vec<_>>(),
    })
}

fn load(path: &std::path::Path) -> Result<GrayImage> {
    Ok(GrayImage::load(path)?)
}

pub fn run_detect(args: &DetectArgs) -> Result<()> {
    let camera = args.camera.as_deref().map(Camera::load).transpose()?;
    let mut detector: Option<Detector> = None;
    let mut detections = Vec::new();
    let mut images = Vec::with_capacity(args.images.len());
    let mut failures = 0;
    for path in &args.images {
        let image = match load(path) {
            Ok(image) => image,
            Err(e) => {
                eprintln!("error: {e:#}");
                failures += 1;
                images.push(json!({"path": path, "error": format!("{e:#}"), "markers": []}));
                continue;
            }
        };
        let detector = detector
            .get_or_insert_with(|| Detector::new(DetectorConfig::default(), image.width, image.height));
        let started = Instant::now();
        detector.detect(&image.view(), camera.as_ref(), &mut detections);
        let detect_secs = started.elapsed().as_secs_f64();
        if !args.json {
            let s = detector.stats();
            let mut text = format!(
                "{}: {} markers in {:.3} ms ({} candidates: {} not quadrilateral, {} low contrast, {} bad border, {} no code)\n",
                path.display(),
                detections.len(),
                detect_secs * 1e3,
                s.components,
                s.not_quad,
                s.low_contrast,
                s.bad_border,
                s.no_code
            );
            for d in &detections {
                let corners: Vec<String> =
                    d.corners_px.iter().map(|p| format!("({:.3}, {:.3})", p.x, p.y)).collect();
                text.push_str(&format!("  id {:3}  {}\n", d.id, corners.join(" ")));
            }
            crate::output::stdout(&text)?;
        }
        images.push(json!({
            "path": path,
            "width": image.width,
            "height": image.height,
            "detect_secs": detect_secs,
            "markers": detections.iter().map(marker_json).collect::<Vec<_>>(),
        }));
    }
    if args.json {
        crate::output::line(&serde_json::to_string_pretty(&json!({ "images": images }))?)?;
    }
    if failures > 0 {
        bail!("{failures} of {} images could not be read", args.images.len());
    }
    Ok(())
}

fn pose_json(result: &PoseResult) -> Value {
    let r = result.camera_from_target.rotation.to_rotation_matrix();
    let t = result.camera_from_target.translation.vector * 1000.0;
    json!({
        "rotation": (0..3).map(|i| (0..3).map(|j| r[(i, j)]).collect::<Vec<_>>()).collect::<Vec<_>>(),
        "translation_mm": [t.x, t.y, t.z],
    })
}

pub fn run_pose(args: &PoseArgs) -> Result<()> {
    let camera = Camera::load(&args.camera)?;
    let target = Target::load(&args.target)?;
    let mut detector =
        Detector::new(DetectorConfig::default(), camera.width as usize, camera.height as usize);
    let mut estimator = PoseEstimator::new(PoseConfig {
        junctions: match args.junctions.as_str() {
            "across" => JunctionMode::Across,
            "point" => JunctionMode::Point,
            _ => JunctionMode::Auto,
        },
        ..PoseConfig::default()
    });
    let mut detections = Vec::new();
    let mut images = Vec::with_capacity(args.images.len());
    let mut failures = 0;
    for path in &args.images {
        let image = match load(path) {
            Ok(image) => image,
            Err(e) => {
                eprintln!("error: {e:#}");
                failures += 1;
                images.push(json!({"path": path, "error": format!("{e:#}"), "markers": [], "camera_from_target": null}));
                continue;
            }
        };
        if (image.width, image.height) != (camera.width as usize, camera.height as usize) {
            eprintln!(
                "warning: {} is {} x {}, the camera {} x {}",
                path.display(),
                image.width,
                image.height,
                camera.width,
                camera.height
            );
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
        images.push(json!({
            "path": path,
            "detect_secs": detect_secs,
            "markers": detections.iter().map(marker_json).collect::<Vec<_>>(),
            "camera_from_target": result.as_ref().map(pose_json),
            "pose_secs": pose_secs,
            "reprojection_rms_px": result.as_ref().map(|p| p.reprojection_rms_px),
            "markers_used": result.as_ref().map(|p| p.markers_used),
            "iterations": result.as_ref().map(|p| p.iterations),
            "converged": result.as_ref().map(|p| p.converged),
        }));
    }
    if args.json {
        crate::output::line(&serde_json::to_string_pretty(&json!({ "images": images }))?)?;
    }
    if failures > 0 {
        bail!("{failures} of {} images could not be read", args.images.len());
    }
    Ok(())
}
