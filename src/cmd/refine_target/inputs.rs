//! What `refine-target` reads: the posed images of a recording and their markers (detected here, or read
//! from `millpose detect --json`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};

use millpose_core::aruco::{Detection, Detector, DetectorConfig};
use millpose_core::camera::Camera;
use millpose_core::image::GrayImage;
use millpose_core::io::detections::{DETECTIONS_FORMAT, DetectionsFile, MarkerCorners};
use millpose_core::io::posed_images::{POSED_IMAGES_FORMAT, PosedImages};
use millpose_core::io::truth::TRUTH_FORMAT;
use millpose_core::io::{self};
use millpose_core::refine_target::Observation;

/// The observations of a recording, and the images left out.
pub struct Observations {
    /// The recording file read.
    pub path: PathBuf,
    /// One per usable image.
    pub observations: Vec<Observation>,
    /// Images without a tracker pose.
    pub no_pose: usize,
    /// Images that could not be read (or whose detection failed).
    pub unreadable: usize,
}

/// The observations of the recording in `dir`, their markers detected with `camera` or read from
/// `detections`.
pub fn observations(camera: &Camera, dir: &Path, detections: Option<&Path>) -> Result<Observations> {
    let (path, recording) = read_recording(dir)?;
    let mut detector =
        Detector::new(DetectorConfig::default(), camera.width as usize, camera.height as usize);
    let known = detections.map(read_detections).transpose()?;
    let mut observations = Vec::new();
    let (mut no_pose, mut unreadable) = (0, 0);
    for (k, image) in recording.images.iter().enumerate() {
        let Some(entry) = &image.camera_from_target else {
            no_pose += 1;
            continue;
        };
        let pose = entry
            .to_isometry()
            .map_err(|e| anyhow!("{}: image {k} ({}): {e}", path.display(), image.path))?;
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
            let gray = match GrayImage::load(&dir.join(&image.path)) {
                Ok(g) => g,
                Err(e) => {
                    eprintln!("skipping {}: {e}", image.path);
                    unreadable += 1;
                    continue;
                }
            };
            let mut detections = Vec::new();
            detector.detect(&gray.view(), Some(camera), &mut detections);
            detections
        };
        observations.push(Observation { camera_from_target: pose, detections });
    }
    Ok(Observations { path, observations, no_pose, unreadable })
}

/// The posed images of `dir`: its recording.json, else its truth.json (posed by the truth).
fn read_recording(dir: &Path) -> Result<(PathBuf, PosedImages)> {
    let recording = dir.join("recording.json");
    if recording.is_file() {
        let file: PosedImages = io::read_json(&recording)?;
        io::check_format(file.header.format.as_deref(), POSED_IMAGES_FORMAT)
            .map_err(|e| anyhow!("{}: {e}", recording.display()))?;
        return Ok((recording, file));
    }
    // A truth file (the twin's, or the shared marker cases', which carry fewer fields) read for its
    // images' paths and poses only.
    let truth = dir.join("truth.json");
    if truth.is_file() {
        let file: PosedImages = io::read_json(&truth)?;
        io::check_format(file.header.format.as_deref(), TRUTH_FORMAT)
            .map_err(|e| anyhow!("{}: {e}", truth.display()))?;
        return Ok((truth, file));
    }
    bail!("--recording {}: no recording.json (or truth.json) there", dir.display())
}

/// The markers of `file` by image file name; `None` for an image whose detection failed.
fn read_detections(file: &Path) -> Result<HashMap<String, Option<Vec<Detection>>>> {
    let parsed: DetectionsFile = io::read_json(file).with_context(|| {
        format!("--detections {}: not the JSON of `millpose detect --json`", file.display())
    })?;
    io::check_format(parsed.format.as_deref(), DETECTIONS_FORMAT)
        .map_err(|e| anyhow!("--detections {}: {e}", file.display()))?;
    let mut by_name = HashMap::new();
    for (k, image) in parsed.images.into_iter().enumerate() {
        let name = file_name(&image.path);
        let markers = (image.markers.iter())
            .map(MarkerCorners::to_detection)
            .collect::<std::result::Result<Vec<_>, String>>()
            .map_err(|e| anyhow!("--detections {}: image {k} ({}): {e}", file.display(), image.path))?;
        let entry = image.error.is_none().then_some(markers);
        if by_name.insert(name.clone(), entry).is_some() {
            bail!("--detections {}: two images are named {name}; cannot tell which is which", file.display());
        }
    }
    Ok(by_name)
}

fn file_name(path: &str) -> String {
    Path::new(path).file_name().map_or_else(|| path.to_string(), |n| n.to_string_lossy().into_owned())
}
