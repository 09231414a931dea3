//! `recording.json`: images whose `camera_from_target` is known from the laser tracker through the
//! calibrated chain (the paper's Eq. 30), what `refine-target` reads. A calibration `run` writes it; a real
//! cell's recording in the same layout works alike (`{"images": [{"path": .., "camera_from_target": ..}]}`
//! is enough), and so does any truth.json, read for its images' paths and poses.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::truth::TRUTH_FORMAT;
use super::{Header, PoseMm};
use crate::{Error, Result};

/// The `format` of posed-image recordings.
pub const POSED_IMAGES_FORMAT: &str = "millpose-posed-images/1";
/// The `kind` a calibration run writes.
pub const CALIBRATION_KIND: &str = "millpose-target-calibration";

/// A recording of posed images.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PosedImages {
    /// [`POSED_IMAGES_FORMAT`], what made it ([`CALIBRATION_KIND`] for a twin's calibration run) and the
    /// scenario's name.
    #[serde(flatten)]
    pub header: Header,
    /// The images, in order.
    pub images: Vec<PosedImage>,
}

/// The posed images of the recording folder `dir`: its recording.json, else its truth.json (posed by the
/// truth; the twin's, or the shared marker cases', which carry fewer fields). Returns the file read.
pub fn read_dir(dir: &Path) -> Result<(PathBuf, PosedImages)> {
    for (name, format) in [("recording.json", POSED_IMAGES_FORMAT), ("truth.json", TRUTH_FORMAT)] {
        let path = dir.join(name);
        if path.is_file() {
            let file: PosedImages = super::read_json(&path)?;
            super::check_format(file.header.format.as_deref(), format)
                .map_err(|e| Error::config(path.display().to_string(), e))?;
            return Ok((path, file));
        }
    }
    Err(Error::config(dir.display().to_string(), "no recording.json (or truth.json) there"))
}

/// One image and its pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PosedImage {
    /// The image file, relative to the recording.
    pub path: String,
    /// When it was taken, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_s: Option<f64>,
    /// The target's pose in the camera frame from the tracker (`None`: not measured).
    pub camera_from_target: Option<PoseMm>,
}

#[cfg(test)]
mod tests {
    #![allow(clippy::panic, reason = "tests fail loudly")]
    use super::*;

    #[test]
    fn a_minimal_recording_and_the_shared_marker_cases_truth_read_as_posed_images() {
        let minimal = r#"{"images": [{"path": "a.png"}, {"path": "b.png", "camera_from_target":
            {"rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "translation_mm": [0, 0, 900]}}]}"#;
        let file: PosedImages = serde_json::from_str(minimal).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(file.images.len(), 2);
        assert!(file.images[0].camera_from_target.is_none() && file.images[1].camera_from_target.is_some());
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/reference/marker_cases/cube/truth.json");
        let Ok(text) = std::fs::read_to_string(&path) else {
            eprintln!("skipped: {} not present", path.display());
            return;
        };
        let cube: PosedImages = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}"));
        assert!(!cube.images.is_empty() && cube.images.iter().all(|i| i.camera_from_target.is_some()));
    }
}
