//! `millpose detect`: markers in image files.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Result, bail};
use millpose_core::aruco::{Detector, DetectorConfig};
use millpose_core::camera::Camera;
use millpose_core::image::GrayImage;
use millpose_core::io::detections::{DETECTIONS_FORMAT, DetectionsFile, ImageDetections, MarkerCorners};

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

/// Whether `image` is of `camera`'s size: the intrinsics of another size put every ray elsewhere.
pub fn fits_camera(image: &GrayImage, camera: &Camera) -> std::result::Result<(), String> {
    if (image.width, image.height) == (camera.width as usize, camera.height as usize) {
        return Ok(());
    }
    Err(format!(
        "the image is {} x {} pixels, the camera's {} x {}: its intrinsics do not apply",
        image.width, image.height, camera.width, camera.height
    ))
}

/// Reads each image of `paths` in turn: the entry of each is what `read` makes of it or, for one that
/// cannot be read or used (`read` says why; said on stderr), what `unreadable` makes of the reason; returns
/// the entries in order and how many failed.
pub fn each_image<T>(
    paths: &[PathBuf],
    mut read: impl FnMut(&Path, GrayImage) -> Result<std::result::Result<T, String>>,
    unreadable: impl Fn(&Path, String) -> T,
) -> Result<(Vec<T>, usize)> {
    let (mut entries, mut failures) = (Vec::with_capacity(paths.len()), 0);
    for path in paths {
        let outcome = match GrayImage::load(path) {
            Ok(image) => read(path, image)?,
            Err(e) => Err(format!("{:#}", anyhow::Error::from(e))),
        };
        match outcome {
            Ok(entry) => entries.push(entry),
            Err(reason) => {
                // A reading error names the file already; a reason from `read` does not.
                let shown = path.display().to_string();
                if reason.starts_with(&shown) {
                    eprintln!("error: {reason}");
                } else {
                    eprintln!("error: {shown}: {reason}");
                }
                failures += 1;
                entries.push(unreadable(path, reason));
            }
        }
    }
    Ok((entries, failures))
}

pub fn run(args: &DetectArgs) -> Result<()> {
    let camera = args.camera.as_deref().map(Camera::load).transpose()?;
    let mut detector: Option<Detector> = None;
    let mut detections = Vec::new();
    let read = |path: &Path, image: GrayImage| -> Result<std::result::Result<ImageDetections, String>> {
        if let Some(camera) = &camera
            && let Err(e) = fits_camera(&image, camera)
        {
            return Ok(Err(e));
        }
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
        Ok(Ok(ImageDetections {
            path: path.display().to_string(),
            width: Some(image.width),
            height: Some(image.height),
            detect_secs: Some(detect_secs),
            error: None,
            markers: detections.iter().map(MarkerCorners::of).collect(),
        }))
    };
    let (images, failures) = each_image(&args.images, read, |path, error| {
        ImageDetections::unreadable(path.display().to_string(), error)
    })?;
    let file = DetectionsFile { format: millpose_core::io::format_tag(DETECTIONS_FORMAT), images };
    finish(args.json.then_some(&file), failures, args.images.len())
}

/// Prints `document` (the `--json` output, if asked for) and fails when some of the `total` images could
/// not be read.
pub fn finish(document: Option<&impl serde::Serialize>, failures: usize, total: usize) -> Result<()> {
    if let Some(document) = document {
        crate::output::line(&millpose_core::io::to_json(document)?)?;
    }
    if failures > 0 {
        bail!("{failures} of {total} images could not be read or used");
    }
    Ok(())
}
