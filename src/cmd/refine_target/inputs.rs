//! What `refine-target` reads: the posed images of a recording and their markers (detected here, or read
//! from `millpose detect --json`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};

use millpose_core::aruco::{Detector, DetectorConfig};
use millpose_core::camera::Camera;
use millpose_core::image::GrayImage;
use millpose_core::io::detections::{self, file_name};
use millpose_core::io::posed_images;
use millpose_core::limits::shown;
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
    let (path, recording) = posed_images::read_dir(dir).context("--recording")?;
    let mut detector =
        Detector::new(DetectorConfig::default(), camera.width as usize, camera.height as usize);
    let known = (detections.map(|file| detections::read_by_name(file, Some((camera.width, camera.height)))))
        .transpose()
        .context("--detections")?;
    let mut observations = Vec::new();
    let (mut no_pose, mut unreadable) = (0, 0);
    for (k, image) in recording.images.iter().enumerate() {
        let Some(entry) = &image.camera_from_target else {
            no_pose += 1;
            continue;
        };
        let pose = entry
            .to_isometry()
            .map_err(|e| anyhow!("{}: image {k} ({}): {e}", path.display(), shown(&image.path)))?;
        let detections = if let Some(known) = &known {
            match known.get(&file_name(&image.path)) {
                Some(Some(d)) => d.clone(),
                Some(None) => {
                    unreadable += 1;
                    continue;
                }
                None => bail!(
                    "--detections has no image named {} (image {k} of {})",
                    shown(&file_name(&image.path)),
                    path.display()
                ),
            }
        } else {
            let file = dir.join(&image.path);
            let gray = match GrayImage::load(&file).map_err(|e| e.to_string()).and_then(|g| {
                crate::cmd::detect::fits_camera(&g, camera)
                    .map(|()| g)
                    .map_err(|e| format!("{}: {e}", file.display()))
            }) {
                Ok(g) => g,
                Err(e) => {
                    // The reason names the file.
                    eprintln!("skipping image {k}: {e}");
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
