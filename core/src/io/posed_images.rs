//! `recording.json`: images whose `camera_from_target` is known from the laser tracker through the
//! calibrated chain (the paper's Eq. 30), what `refine-target` reads. A calibration `run` writes it; a real
//! cell's recording in the same layout works alike (`{"images": [{"path": .., "camera_from_target": ..}]}`
//! is enough).

use serde::{Deserialize, Serialize};

use super::truth::TruthFile;
use super::{Header, PoseMm};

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

impl From<TruthFile> for PosedImages {
    /// A truth file's frames posed by their true poses.
    fn from(truth: TruthFile) -> Self {
        Self {
            header: Header { format: super::format(POSED_IMAGES_FORMAT), ..truth.header },
            images: truth
                .images
                .into_iter()
                .map(|i| PosedImage {
                    path: i.path,
                    time_s: Some(i.time_s),
                    camera_from_target: Some(i.camera_from_target),
                })
                .collect(),
        }
    }
}
