//! `millpose refine-target`: the target's corners from images posed by the laser tracker.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;
use serde_json::json;

use millpose_core::aruco::{Detector, DetectorConfig};
use millpose_core::camera::Camera;
use millpose_core::image::GrayImage;
use millpose_core::pose::MM_PER_M;
use millpose_core::refine_target::{Observation, RefineConfig, RefineMethod, corner_rms_m, refine_target};
use millpose_core::target::Target;

/// Refine a marker target's corner positions with poses from the laser tracker (paper Section 2.5).
///
/// Reads DIR/recording.json: `{"images": [{"path": "frame_000.png", "camera_from_target": {"rotation": 3x3
/// rows, "translation_mm": [x, y, z]}}, ...]}`, each pose derived from the tracker through the calibrated
/// chain (Eq. 30), the layout of `millpose render`'s truth.json (which it also reads when there is no
/// recording.json). Detects the markers in each image and moves every corner seen in at least three images
/// to where the tracker-posed reprojections put it. Images that cannot be read, have no pose or too few
/// corners are skipped and counted.
///
/// Methods: `lm` (default; per-corner Levenberg-Marquardt over all images at once, Huber-weighted) or
/// `adam` (the paper's: Adam steps one image at a time, several passes).
///
/// Example: millpose refine-target --camera cal/camera.toml --target cal/target.toml --recording cal --out
/// refined.toml --truth cal/true_target.toml --json
#[derive(clap::Args, Debug)]
pub struct RefineArgs {
    /// Camera file.
    #[arg(long, value_name = "C.toml")]
    camera: PathBuf,
    /// The target as designed (CAD).
    #[arg(long, value_name = "T.toml")]
    target: PathBuf,
    /// Folder with recording.json (or truth.json) and the images.
    #[arg(long, value_name = "DIR")]
    recording: PathBuf,
    /// Where to write the refined target.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Optimiser: lm or adam.
    #[arg(long, default_value = "lm", value_parser = ["lm", "adam"])]
    method: String,
    /// The true target (twin recordings): reports the corners' RMS error before and after.
    #[arg(long, value_name = "FILE")]
    truth: Option<PathBuf>,
    /// Print one JSON document on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Deserialize)]
struct PoseEntry {
    rotation: [[f64; 3]; 3],
    translation_mm: [f64; 3],
}

#[derive(Deserialize)]
struct ImageEntry {
    path: String,
    camera_from_target: Option<PoseEntry>,
}

#[derive(Deserialize)]
struct RecordingFile {
    images: Vec<ImageEntry>,
}

fn pose_of(entry: &PoseEntry) -> Result<Isometry3<f64>> {
    let m = Matrix3::from_fn(|r, c| entry.rotation[r][c]);
    if !(m.iter().chain(&entry.translation_mm).all(|v| v.is_finite())) {
        bail!("a pose has non-finite values");
    }
    if ((m.transpose() * m) - Matrix3::identity()).norm() > 1e-3 || m.determinant() < 0.0 {
        bail!("a rotation is not a rotation matrix");
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&m));
    Ok(Isometry3::from_parts(Translation3::from(Vector3::from(entry.translation_mm) / MM_PER_M), rotation))
}

fn read_recording(dir: &Path) -> Result<(PathBuf, RecordingFile)> {
    let path =
        ["recording.json", "truth.json"].iter().map(|f| dir.join(f)).find(|p| p.is_file()).with_context(
            || format!("--recording {}: no recording.json (or truth.json) there", dir.display()),
        )?;
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let file = serde_json::from_str(&text).with_context(|| format!("{}: not a recording", path.display()))?;
    Ok((path, file))
}

pub fn run(args: &RefineArgs) -> Result<()> {
    let camera = Camera::load(&args.camera)?;
    let target = Target::load(&args.target)?;
    let (path, recording) = read_recording(&args.recording)?;
    let mut detector =
        Detector::new(DetectorConfig::default(), camera.width as usize, camera.height as usize);
    let mut observations = Vec::new();
    let (mut no_pose, mut unreadable) = (0, 0);
    for (k, image) in recording.images.iter().enumerate() {
        let Some(entry) = &image.camera_from_target else {
            no_pose += 1;
            continue;
        };
        let pose =
            pose_of(entry).with_context(|| format!("{}: image {k} ({})", path.display(), image.path))?;
        let gray = match GrayImage::load(&args.recording.join(&image.path)) {
            Ok(g) => g,
            Err(e) => {
                eprintln!("skipping {}: {e}", image.path);
                unreadable += 1;
                continue;
            }
        };
        let mut detections = Vec::new();
        detector.detect(&gray.view(), Some(&camera), &mut detections);
        observations.push(Observation { camera_from_target: pose, detections });
    }
    let config = RefineConfig {
        method: if args.method == "adam" { RefineMethod::Adam } else { RefineMethod::Lm },
        ..RefineConfig::default()
    };
    let clock = std::time::Instant::now();
    let (refined, report) = refine_target(&camera, &target, &observations, &config)
        .with_context(|| format!("refining {} with {}", args.target.display(), path.display()))?;
    let secs = clock.elapsed().as_secs_f64();
    refined.save(&args.out)?;
    let corner_rms = match &args.truth {
        Some(t) => {
            let truth = Target::load(t)?;
            Some((corner_rms_m(&target, &truth)? * MM_PER_M, corner_rms_m(&refined, &truth)? * MM_PER_M))
        }
        None => None,
    };
    let mut doc = json!({
        "samples_used": report.samples_used,
        "samples_skipped": {
            "few_corners": report.samples_skipped_few_corners,
            "no_pose": no_pose,
            "unreadable": unreadable,
        },
        "unknown_detections": report.unknown_detections,
        "outlier_detections": report.outlier_detections,
        "corners_refined": report.corners_refined,
        "method": args.method,
        "reprojection_mse_px": {"before": report.before, "after": report.after},
        "optimise_secs": secs,
        "out": args.out,
    });
    if let Some((before, after)) = corner_rms {
        doc["corner_rms_mm"] = json!({"before": before, "after": after});
    }
    if args.json {
        crate::output::line(&serde_json::to_string_pretty(&doc)?)?;
    } else {
        let (b, a) = (report.before, report.after);
        let mut text = format!(
            "{} samples ({} skipped: {} few corners, {} without pose, {} unreadable), {} corners refined ({})\n\
             reprojection MSE px^2: before mean {:.4} max {:.4} min {:.4}; after mean {:.4} max {:.4} min {:.4} \
             ({:+.1} %)\n",
            report.samples_used,
            report.samples_skipped_few_corners + no_pose + unreadable,
            report.samples_skipped_few_corners,
            no_pose,
            unreadable,
            report.corners_refined,
            args.method,
            b.mean,
            b.max,
            b.min,
            a.mean,
            a.max,
            a.min,
            100.0 * (a.mean - b.mean) / b.mean.max(f64::MIN_POSITIVE),
        );
        if let Some((before, after)) = corner_rms {
            text.push_str(&format!("corner RMS against the truth: {before:.4} mm -> {after:.4} mm\n"));
        }
        text.push_str(&format!("wrote {}\n", args.out.display()));
        crate::output::stdout(&text)?;
    }
    Ok(())
}
