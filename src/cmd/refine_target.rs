//! `millpose refine-target`: the target's corners from images posed by the laser tracker.

mod inputs;

use std::path::PathBuf;

use anyhow::{Context, Result};

use millpose_core::camera::Camera;
use millpose_core::io::refine::{CornerRms, MseBeforeAfter, REFINE_FORMAT, RefineDocument, SkippedSamples};
use millpose_core::io::{self};
use millpose_core::pose::MM_PER_M;
use millpose_core::refine_target::{RefineConfig, RefineMethod, RefineReport, corner_rms_m, refine_target};
use millpose_core::target::{JunctionMode, Target};

use crate::cmd::{named, whole};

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
    #[arg(long, value_parser = named::<RefineMethod>(), default_value_t = RefineMethod::Lm)]
    method: RefineMethod,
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
    #[arg(long, value_name = "DEG", allow_negative_numbers = true, default_value_t = RefineConfig::default().max_view_angle_deg)]
    max_view_angle: f64,
    /// Leave out detections of a marker with another marker's print nearer its outline in the image than
    /// this many of its cells (0: keep them).
    #[arg(long, value_name = "CELLS", allow_negative_numbers = true, default_value_t = RefineConfig::default().min_gap_cells)]
    min_gap: f64,
    /// With --max-view-angle or --min-gap: a marker with fewer detections than this that pass them keeps
    /// all its detections (0: the masks apply to every marker, and those seen cleanly too seldom keep
    /// their CAD corners).
    #[arg(long, value_name = "N", allow_negative_numbers = true, value_parser = whole::<usize>(0),
          default_value_t = RefineConfig::default().min_clean_views)]
    min_clean_views: usize,
    /// How far a corner may lie from its marker's square moved rigidly, mm (1 sigma per axis; lm): the
    /// print's own distortion (0.05: true to about 0.1 % of a 40 mm marker). It keeps the markers seen in
    /// few images square and places junction corners along their side edges; raise it for a print that
    /// is stretched or bent.
    #[arg(long, value_name = "MM", allow_negative_numbers = true, default_value_t = RefineConfig::default().shape_prior_mm)]
    shape_prior: f64,
    /// How a junction corner's detections count (lm): `across` (only across the marker's side edge through
    /// it) or `point` (all of the residual). A junction corner stands on another face of the target (the
    /// low edge of a tilted marker's wedge on the face below): the edge between two such corners is where
    /// the surfaces meet, which a face in front cuts or a gap moves, so its corners slide along the side
    /// edges; across them the image still fixes the corner, and the printed square fixes where along.
    /// With `across` the refined target names its junction corners (`junction = [..]` in the file), and
    /// `millpose pose` counts them across too. `auto` is `across` here: the corners solved for are the
    /// prints' own.
    #[arg(long, value_name = "MODE", value_parser = named::<JunctionMode>(), default_value_t = JunctionMode::Across)]
    junctions: JunctionMode,
    /// Weigh each detection by cos^P of its marker's view angle (lm; 0: all alike): corners seen at grazing
    /// angles are placed worse, so the views nearer face-on fix the corners (how the default was chosen:
    /// docs/target-refinement.md).
    #[arg(long, value_name = "P", allow_negative_numbers = true, default_value_t = RefineConfig::default().view_weight_power)]
    view_weight: f64,
    /// Also put the refined target into this calibration.toml, so that `record` and `track` use it (the file
    /// is written anew: the camera and the poses as they were, the target inline, comments not kept).
    #[arg(long, value_name = "FILE")]
    update_calibration: Option<PathBuf>,
    /// Print one JSON document on stdout.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &RefineArgs) -> Result<()> {
    let camera = Camera::load(&args.camera)?;
    let target = Target::load(&args.target)?;
    let config = RefineConfig {
        method: args.method,
        max_view_angle_deg: args.max_view_angle,
        min_gap_cells: args.min_gap,
        min_clean_views: args.min_clean_views,
        shape_prior_mm: args.shape_prior,
        junctions: args.junctions,
        view_weight_power: args.view_weight,
        ..RefineConfig::default()
    };
    config.validate()?; // before the recording is read
    let inputs::Observations { path, observations, no_pose, unreadable } =
        inputs::observations(&camera, &args.recording, args.detections.as_deref())?;
    let clock = std::time::Instant::now();
    let (refined, report) = refine_target(&camera, &target, &observations, &config).with_context(|| {
        format!(
            "refining {} with {} ({} samples read; before that, {} skipped without pose and {} unreadable)",
            args.target.display(),
            path.display(),
            observations.len(),
            no_pose,
            unreadable
        )
    })?;
    let secs = clock.elapsed().as_secs_f64();
    refined.save(&args.out)?;
    if let Some(path) = &args.update_calibration {
        let mut calibration = io::calibration::load(path)?;
        calibration.target = refined.clone();
        io::calibration::save(&calibration, path)?;
    }
    let corner_rms_mm = match &args.truth {
        Some(t) => Some(corner_rms(&target, &refined, &Target::load(t)?, &report)?),
        None => None,
    };
    let doc = RefineDocument {
        format: io::format_tag(REFINE_FORMAT),
        samples_used: report.samples_used,
        samples_skipped: SkippedSamples {
            few_corners: report.samples_skipped_few_corners,
            no_pose,
            unreadable,
        },
        unknown_detections: report.unknown_detections,
        outlier_detections: report.outlier_detections,
        masked_detections: report.masked_detections,
        corners_refined: report.corners_refined,
        markers: report.markers.clone(),
        method: args.method,
        reprojection_mse_px: MseBeforeAfter { before: report.before, after: report.after },
        optimise_secs: secs,
        out: args.out.display().to_string(),
        corner_rms_mm,
    };
    if args.json {
        crate::output::line(&io::to_json(&doc)?)?;
    } else {
        crate::output::stdout(&text(&doc))?;
    }
    Ok(())
}

/// The corners' RMS error against the true target: over the refined markers' corners (the others keep
/// their CAD position), and over every corner.
fn corner_rms(design: &Target, refined: &Target, truth: &Target, report: &RefineReport) -> Result<CornerRms> {
    let only_refined = |t: &Target| {
        let mut t = t.clone();
        t.markers.retain(|m| report.refined_markers.contains(&m.id));
        t
    };
    let rms = |a: &Target| corner_rms_m(a, truth).map(|r| r * MM_PER_M);
    Ok(CornerRms {
        before: rms(&only_refined(design))?,
        after: rms(&only_refined(refined))?,
        corners: report.corners_refined,
        all_before: rms(design)?,
        all_after: rms(refined)?,
    })
}

/// The text report.
fn text(doc: &RefineDocument) -> String {
    let (b, a) = (doc.reprojection_mse_px.before, doc.reprojection_mse_px.after);
    let skipped = doc.samples_skipped;
    let mut text = format!(
        "{} samples ({} skipped: {} few corners, {} without pose, {} unreadable), {} corners refined ({})\n\
         reprojection MSE px^2: before mean {:.4} max {:.4} min {:.4}; after mean {:.4} max {:.4} min {:.4} \
         ({:+.1} %)\n",
        doc.samples_used,
        skipped.few_corners + skipped.no_pose + skipped.unreadable,
        skipped.few_corners,
        skipped.no_pose,
        skipped.unreadable,
        doc.corners_refined,
        doc.method,
        b.mean,
        b.max,
        b.min,
        a.mean,
        a.max,
        a.min,
        100.0 * (a.mean - b.mean) / b.mean.max(f64::MIN_POSITIVE),
    );
    if let Some(c) = doc.corner_rms_mm {
        text.push_str(&format!(
            "corner RMS against the truth: {:.4} mm -> {:.4} mm over the {} refined corners ({:.4} -> {:.4} \
             mm over all)\n",
            c.before, c.after, c.corners, c.all_before, c.all_after
        ));
    }
    text.push_str(&format!("wrote {}\n", doc.out));
    text
}
