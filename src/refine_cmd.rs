//! `millpose refine-target`: the target's corners from images posed by the laser tracker.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use nalgebra::{Isometry3, Matrix3, Point2, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;
use serde_json::json;

use millpose_core::aruco::{Detection, Detector, DetectorConfig};
use millpose_core::camera::Camera;
use millpose_core::image::GrayImage;
use millpose_core::pose::MM_PER_M;
use millpose_core::refine_target::{Observation, RefineConfig, RefineMethod, corner_rms_m, refine_target};
use millpose_core::target::{JunctionMode, Target};

/// Refine a marker target's corner positions with poses from the laser tracker (paper Section 2.5).
///
/// Reads DIR/recording.json: `{"images": [{"path": "frame_000.png", "camera_from_target": {"rotation": 3x3
/// rows, "translation_mm": [x, y, z]}}, ...]}`, each pose derived from the tracker through the calibrated
/// chain (Eq. 30), the layout of `millpose render`'s truth.json (which it also reads when there is no
/// recording.json). Detects the markers in each image and moves every marker seen in at least three images
/// to where the tracker-posed reprojections put it. Images that cannot be read, have no pose or too few
/// corners are skipped and counted.
///
/// Methods: `lm` (default; per-marker Levenberg-Marquardt over all images at once, Huber-weighted: a rigid
/// motion of the CAD square plus an offset per corner; at junction corners, where a marker's print meets
/// another face, only the residual across the side edge, see --junctions) or
/// `adam` (the paper's: Adam steps one image at a time, several passes).
///
/// With `--detections DET.json` (the output of `millpose detect --json`, or any file of that shape:
/// `{"images": [{"path": .., "markers": [{"id": .., "corners_px": [[x, y] x 4]}]}]}`) the markers are read
/// from there instead of detected again; its images are matched to the recording's by file name.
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
    /// The true target (twin recordings): reports the corners' RMS error before and after, over the refined
    /// corners (`before`, `after`) and over all (`all_before`, `all_after`).
    #[arg(long, value_name = "FILE")]
    truth: Option<PathBuf>,
    /// Markers already detected (`millpose detect --json` output) instead of detecting in the images.
    #[arg(long, value_name = "DET.json")]
    detections: Option<PathBuf>,
    /// Leave out detections of a marker seen further than this from its normal, degrees. With `--min-gap 1`,
    /// 60 recovers the printed corners of the markers seen well more closely (and refines fewer); the
    /// default keeps every detection, whose consistent errors the refined corners then absorb, which gives
    /// the better pose from images of the same camera.
    #[arg(long, value_name = "DEG", default_value_t = RefineConfig::default().max_view_angle_deg)]
    max_view_angle: f64,
    /// Leave out detections of a marker with another marker's print nearer its outline in the image than
    /// this many of its cells (0: keep them).
    #[arg(long, value_name = "CELLS", default_value_t = RefineConfig::default().min_gap_cells)]
    min_gap: f64,
    /// With --max-view-angle or --min-gap: a marker with fewer detections than this that pass them keeps
    /// all its detections (0: the masks apply to every marker, and those seen cleanly too seldom keep
    /// their CAD corners).
    #[arg(long, value_name = "N", default_value_t = RefineConfig::default().min_clean_views)]
    min_clean_views: usize,
    /// How far a corner may lie from its marker's square moved rigidly, mm (1 sigma per axis; lm): the
    /// print's own distortion (0.05: true to about 0.1 % of a 40 mm marker). It keeps the markers seen in
    /// few images square and places junction corners along their side edges; raise it for a print that
    /// is stretched or bent.
    #[arg(long, value_name = "MM", default_value_t = RefineConfig::default().shape_prior_mm)]
    shape_prior: f64,
    /// How a junction corner's detections count (lm): `across` (only across the marker's side edge through
    /// it) or `point` (all of the residual). A junction corner stands on another face of the target (the
    /// low edge of a tilted marker's wedge on the face below): the edge between two such corners is where
    /// the surfaces meet, which a face in front cuts or a gap moves, so its corners slide along the side
    /// edges; across them the image still fixes the corner, and the printed square fixes where along.
    /// With `across` the refined target names its junction corners (`junction = [..]` in the file), and
    /// `millpose pose` counts them across too.
    #[arg(long, value_name = "MODE", default_value = "across", value_parser = ["across", "point"])]
    junctions: String,
    /// Weigh each detection by cos^P of its marker's view angle (lm; 0: all alike): corners seen at grazing
    /// angles are placed worse (on the twin their spread grows as 1 / cos, their consistent errors
    /// faster), and 4 fixes the corners from the views nearer face-on.
    #[arg(long, value_name = "P", default_value_t = RefineConfig::default().view_weight_power)]
    view_weight: f64,
    /// Print one JSON document on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Deserialize)]
struct DetectedMarker {
    id: u32,
    corners_px: [[f64; 2]; 4],
}

#[derive(Deserialize)]
struct DetectedImage {
    path: String,
    #[serde(default)]
    error: Option<String>,
    markers: Vec<DetectedMarker>,
}

#[derive(Deserialize)]
struct DetectionsFile {
    images: Vec<DetectedImage>,
}

/// The markers of `file` by image file name; `None` for an image whose detection failed.
fn read_detections(file: &Path) -> Result<std::collections::HashMap<String, Option<Vec<Detection>>>> {
    let text =
        std::fs::read_to_string(file).with_context(|| format!("reading --detections {}", file.display()))?;
    let parsed: DetectionsFile = serde_json::from_str(&text).with_context(|| {
        format!("--detections {}: not the JSON of `millpose detect --json`", file.display())
    })?;
    let mut by_name = std::collections::HashMap::new();
    for (k, image) in parsed.images.into_iter().enumerate() {
        let name = file_name(&image.path);
        let mut markers = Vec::with_capacity(image.markers.len());
        for m in &image.markers {
            if !m.corners_px.iter().flatten().all(|v| v.is_finite()) {
                bail!(
                    "--detections {}: image {k} ({}): marker {} has non-finite corners",
                    file.display(),
                    image.path,
                    m.id
                );
            }
            markers.push(Detection {
                id: m.id,
                corners_px: m.corners_px.map(|[x, y]| Point2::new(x, y)),
                bit_errors: 0,
                edge_rms_px: None,
            });
        }
        let entry = image.error.is_none().then_some(markers);
        if by_name.insert(name.clone(), entry).is_some() {
            bail!("--detections {}: two images are named {name}; cannot tell which is which", file.display());
        }
    }
    Ok(by_name)
}

/// Corner RMS errors against the true target, mm.
#[derive(Clone, Copy)]
struct CornerRms {
    before: f64,
    after: f64,
    all_before: f64,
    all_after: f64,
}

fn file_name(path: &str) -> String {
    Path::new(path).file_name().map_or_else(|| path.to_string(), |n| n.to_string_lossy().into_owned())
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
    let known = args.detections.as_deref().map(read_detections).transpose()?;
    let mut observations = Vec::new();
    let (mut no_pose, mut unreadable) = (0, 0);
    for (k, image) in recording.images.iter().enumerate() {
        let Some(entry) = &image.camera_from_target else {
            no_pose += 1;
            continue;
        };
        let pose =
            pose_of(entry).with_context(|| format!("{}: image {k} ({})", path.display(), image.path))?;
        let detections = if let Some(known) = &known {
            match known.get(&file_name(&image.path)) {
                Some(Some(d)) => d.clone(),
                Some(None) => {
                    unreadable += 1;
                    continue;
                }
                None => bail!(
                    "--detections has no image named {} (image {k} of {})",
                    file_name(&image.path),
                    path.display()
                ),
            }
        } else {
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
            detections
        };
        observations.push(Observation { camera_from_target: pose, detections });
    }
    let config = RefineConfig {
        method: if args.method == "adam" { RefineMethod::Adam } else { RefineMethod::Lm },
        max_view_angle_deg: args.max_view_angle,
        min_gap_cells: args.min_gap,
        min_clean_views: args.min_clean_views,
        shape_prior_mm: args.shape_prior,
        junctions: if args.junctions == "point" { JunctionMode::Point } else { JunctionMode::Across },
        view_weight_power: args.view_weight,
        ..RefineConfig::default()
    };
    let clock = std::time::Instant::now();
    let (refined, report) = refine_target(&camera, &target, &observations, &config)
        .with_context(|| format!("refining {} with {}", args.target.display(), path.display()))?;
    let secs = clock.elapsed().as_secs_f64();
    refined.save(&args.out)?;
    // Against the truth: over the refined markers' corners (the others keep their CAD position), and over
    // every corner.
    let corner_rms = match &args.truth {
        Some(t) => {
            let truth = Target::load(t)?;
            let only_refined = |t: &Target| {
                let mut t = t.clone();
                t.markers.retain(|m| report.refined_markers.contains(&m.id));
                t
            };
            let rms = |a: &Target| corner_rms_m(a, &truth).map(|r| r * MM_PER_M);
            Some(CornerRms {
                before: rms(&only_refined(&target))?,
                after: rms(&only_refined(&refined))?,
                all_before: rms(&target)?,
                all_after: rms(&refined)?,
            })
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
        "masked_detections": report.masked_detections,
        "corners_refined": report.corners_refined,
        "markers": report.markers,
        "method": args.method,
        "reprojection_mse_px": {"before": report.before, "after": report.after},
        "optimise_secs": secs,
        "out": args.out,
    });
    if let Some(c) = corner_rms {
        doc["corner_rms_mm"] = json!({
            "before": c.before,
            "after": c.after,
            "corners": report.corners_refined,
            "all_before": c.all_before,
            "all_after": c.all_after,
        });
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
        if let Some(c) = corner_rms {
            text.push_str(&format!(
                "corner RMS against the truth: {:.4} mm -> {:.4} mm over the {} refined corners ({:.4} -> {:.4} \
                 mm over all)\n",
                c.before, c.after, report.corners_refined, c.all_before, c.all_after
            ));
        }
        text.push_str(&format!("wrote {}\n", args.out.display()));
        crate::output::stdout(&text)?;
    }
    Ok(())
}
