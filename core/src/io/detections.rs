//! The markers found in image files: `detect --json` ([`DetectionsFile`], which `refine-target
//! --detections` reads) and `pose --json` ([`PosesFile`]).

use std::collections::HashMap;
use std::path::Path;

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

use super::PoseMm;
use crate::aruco::Detection;
use crate::aruco::dictionary::MARKERS;
use crate::limits::shown;
use crate::{Error, Result};

/// The `format` of `detect --json`.
pub const DETECTIONS_FORMAT: &str = "millpose-detections/1";
/// The `format` of `pose --json`.
pub const POSES_FORMAT: &str = "millpose-poses/1";

/// One detected marker.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MarkerCorners {
    /// Dictionary id.
    pub id: u32,
    /// Outer corners, OpenCV order, pixels (centres at integers).
    pub corners_px: [[f64; 2]; 4],
}

impl MarkerCorners {
    /// A detection's id and corners.
    pub fn of(d: &Detection) -> Self {
        Self { id: d.id, corners_px: d.corners_px.map(|p| [p.x, p.y]) }
    }

    /// The detection (without the detector's diagnostics); an error for a non-finite corner.
    pub fn to_detection(&self) -> std::result::Result<Detection, String> {
        if self.id as usize >= MARKERS {
            return Err(format!("marker id {} is outside the dictionary (0..{MARKERS})", self.id));
        }
        if !self.corners_px.iter().flatten().all(|v| v.is_finite()) {
            return Err(format!("marker {} has non-finite corners", self.id));
        }
        Ok(Detection {
            id: self.id,
            corners_px: self.corners_px.map(|[x, y]| Point2::new(x, y)),
            bit_errors: 0,
            edge_rms_px: None,
        })
    }
}

/// `detect --json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DetectionsFile {
    /// [`DETECTIONS_FORMAT`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<String>,
    /// One entry per image, in the order given.
    pub images: Vec<ImageDetections>,
}

/// The markers of one image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImageDetections {
    /// The image file as given.
    pub path: String,
    /// Width, pixels (absent when it could not be read).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width: Option<usize>,
    /// Height, pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height: Option<usize>,
    /// Time the detection took, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detect_secs: Option<f64>,
    /// Why the image could not be read.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The markers found.
    pub markers: Vec<MarkerCorners>,
}

impl ImageDetections {
    /// The entry of an image that could not be read, and why.
    pub fn unreadable(path: String, error: String) -> Self {
        Self { path, width: None, height: None, detect_secs: None, error: Some(error), markers: Vec::new() }
    }
}

/// The markers of each image of a `detect --json` file by the image's file name (`None` for an image whose
/// detection failed), every marker checked; with `camera_size`, an image of another size is refused (its
/// corners belong to another camera).
pub fn read_by_name(
    path: &Path,
    camera_size: Option<(u32, u32)>,
) -> Result<HashMap<String, Option<Vec<Detection>>>> {
    let bad = |reason: String| Error::config(path.display().to_string(), reason);
    // A file that cannot be read says so as it is; one that is not this JSON says what it should be.
    let parsed: DetectionsFile = super::read_json(path).map_err(|e| match e {
        Error::InvalidConfig { reason, .. } => {
            bad(format!("not the JSON of `millpose detect --json`: {reason}"))
        }
        other => other,
    })?;
    super::check_format(parsed.format.as_deref(), DETECTIONS_FORMAT).map_err(bad)?;
    let mut by_name = HashMap::with_capacity(parsed.images.len());
    for (k, image) in parsed.images.into_iter().enumerate() {
        let name = file_name(&image.path);
        let markers = (image.markers.iter())
            .map(MarkerCorners::to_detection)
            .collect::<std::result::Result<Vec<_>, String>>()
            .map_err(|e| bad(format!("image {k} ({}): {e}", shown(&image.path))))?;
        if let (Some((w, h)), Some(iw), Some(ih)) = (camera_size, image.width, image.height)
            && (iw, ih) != (w as usize, h as usize)
        {
            return Err(bad(format!(
                "image {k} ({}) is {iw} x {ih} pixels, the camera's {w} x {h}: detected with another camera",
                shown(&image.path)
            )));
        }
        let entry = image.error.is_none().then_some(markers);
        if by_name.insert(name.clone(), entry).is_some() {
            return Err(bad(format!("two images are named {}; cannot tell which is which", shown(&name))));
        }
    }
    Ok(by_name)
}

/// The file name of an image path as recordings and detection files give it.
pub fn file_name(path: &str) -> String {
    Path::new(path).file_name().map_or_else(|| path.to_string(), |n| n.to_string_lossy().into_owned())
}

/// `pose --json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PosesFile {
    /// [`POSES_FORMAT`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<String>,
    /// One entry per image, in the order given.
    pub images: Vec<ImagePose>,
}

/// The target's pose in one image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImagePose {
    /// The image file as given.
    pub path: String,
    /// Time the detection took, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detect_secs: Option<f64>,
    /// Why the image could not be read, or could not be used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The markers found.
    pub markers: Vec<MarkerCorners>,
    /// `camera_from_target` (`None`: no pose).
    pub camera_from_target: Option<PoseMm>,
    /// Time the pose took, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose_secs: Option<f64>,
    /// RMS reprojection error of the corners used, pixels.
    #[serde(default)]
    pub reprojection_rms_px: Option<f64>,
    /// Markers that contributed corners.
    #[serde(default)]
    pub markers_used: Option<usize>,
    /// LM iterations of the final solve.
    #[serde(default)]
    pub iterations: Option<usize>,
    /// Whether the final solve converged.
    #[serde(default)]
    pub converged: Option<bool>,
}

impl ImagePose {
    /// The entry of an image that could not be read, and why.
    pub fn unreadable(path: String, error: String) -> Self {
        Self {
            path,
            detect_secs: None,
            error: Some(error),
            markers: Vec::new(),
            camera_from_target: None,
            pose_secs: None,
            reprojection_rms_px: None,
            markers_used: None,
            iterations: None,
            converged: None,
        }
    }
}
