//! `truth.json`: what the twin's camera really saw in each frame it wrote (by `render` and by a
//! calibration `run`): the layout of `../shared/reference/marker_cases` (its `images` with each marker's
//! `id` and `corners_px` and the `camera_from_target`) with more fields, so that any detector can be scored
//! on the frames with the same scripts. The shared cases' own files carry fewer fields; they read as
//! [`super::posed_images::PosedImages`].

use serde::{Deserialize, Serialize};

use super::{Header, PoseMm};

/// The `format` of truth files.
pub const TRUTH_FORMAT: &str = "millpose-truth/1";
/// The `kind` of truth files (the twin's renderer wrote the frames).
pub const TRUTH_KIND: &str = "millpose-render";
/// The corner convention of the markers' corners.
pub const CORNER_CONVENTION: &str =
    "outer black-border corners, OpenCV order (TL, TR, BR, BL), pixel centres at integers";

/// A truth file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthFile {
    /// [`TRUTH_FORMAT`], [`TRUTH_KIND`] and the scenario's name.
    #[serde(flatten)]
    pub header: Header,
    /// How the frames were made.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub meta: Option<TruthMeta>,
    /// The frames written, in order.
    pub images: Vec<TruthImage>,
}

/// How the frames of a truth file were made (`kind` and `scenario` repeat the header's: readers of
/// either place exist).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthMeta {
    /// [`TRUTH_KIND`].
    pub kind: String,
    /// The scenario's name.
    pub scenario: String,
    /// The process machined (or where a calibration motion starts).
    pub process: String,
    /// The scenario's seed.
    pub seed: u64,
    /// Whether the frames have no photon or read noise.
    pub noise_free: bool,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Bit depth of the pixel values.
    pub bit_depth: u32,
    /// Frames per second of the camera's clock.
    pub frame_rate_hz: f64,
    /// Exposure time, s.
    pub exposure_s: f64,
    /// Jittered render passes per frame.
    pub render_passes: u32,
    /// The graphics adapter that rendered them.
    pub adapter: String,
    /// Frame numbers dropped by the camera (no file).
    pub dropped: Vec<usize>,
    /// The camera's true pose in the fixed base frame.
    pub fb_from_camera: PoseMm,
    /// [`CORNER_CONVENTION`].
    pub corner_convention: String,
}

/// One frame's truth.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthImage {
    /// The image file, relative to the truth file.
    pub path: String,
    /// The frame number of the camera's clock.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<usize>,
    /// Timestamp (mid-exposure), s.
    pub time_s: f64,
    /// The target's true pose in the camera frame at mid-exposure.
    pub camera_from_target: PoseMm,
    /// The visible markers.
    pub markers: Vec<MarkerTruth>,
}

/// One marker's truth in a frame (the layout of the shared marker cases, plus what a test needs to judge
/// how hard the marker is).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MarkerTruth {
    /// Dictionary id.
    pub id: u32,
    /// Projected outer corners, OpenCV order, pixels (centres at integers), at mid-exposure.
    pub corners_px: [[f64; 2]; 4],
    /// Angle between the marker's normal and the line of sight to it, degrees.
    pub view_angle_deg: f64,
    /// Shortest projected side, pixels.
    pub side_px: f64,
    /// Something hides part of it (its centre is in sight).
    pub occluded: bool,
    /// Its quiet zone is visible all round too (nothing touches it in the image).
    pub clear: bool,
}

/// The `format` of `render --json`.
pub const RENDER_SUMMARY_FORMAT: &str = "millpose-render-summary/1";

/// What `render --json` prints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RenderSummary {
    /// [`RENDER_SUMMARY_FORMAT`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<String>,
    /// The output folder.
    pub out: String,
    /// Frames asked for.
    pub frames: usize,
    /// Frames delivered (written).
    pub delivered: usize,
    /// Frame numbers dropped by the camera.
    pub dropped: Vec<usize>,
    /// Visible markers over all frames.
    pub visible_markers: usize,
    /// The graphics adapter.
    pub adapter: String,
}
