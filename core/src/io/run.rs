//! The sections `run` adds to its report ([`super::report::ReportDocument`]), and the document of a
//! calibration run.

use serde::{Deserialize, Serialize};

use crate::correct::MethodName;

/// The scenario a run machined.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunScenario {
    /// Its name.
    pub name: String,
    /// Its file.
    pub file: String,
    /// The process machined.
    pub process: String,
    /// The seed of every draw.
    pub seed: u64,
    /// Seconds machined.
    pub duration_s: f64,
    /// Rate of the synchronised samples, Hz.
    pub sample_rate_hz: f64,
    /// Whether the frames had no photon or read noise.
    pub noise_free: bool,
    /// The graphics adapter that rendered the frames.
    pub adapter: String,
    /// Threads that rendered them.
    pub render_threads: u16,
    /// What the cell's construction and calibration got wrong.
    pub drawn_errors: DrawnErrors,
}

/// The errors drawn for one scenario (what the calibration got wrong).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DrawnErrors {
    /// Calibrated minus true focal lengths, pixels.
    pub focal_length_px: [f64; 2],
    /// Calibrated minus true principal point, pixels.
    pub principal_point_px: [f64; 2],
    /// Calibrated minus true k1.
    pub distortion_k1: f64,
    /// Camera-to-base calibration error: position mm, rotation deg.
    pub camera_to_base_mm: f64,
    /// See `camera_to_base_mm`.
    pub camera_to_base_deg: f64,
    /// Target-to-tool calibration error: position mm, rotation deg.
    pub target_to_tool_mm: f64,
    /// See `target_to_tool_mm`.
    pub target_to_tool_deg: f64,
    /// Largest corner displacement of the built target from its design, mm.
    pub target_corner_max_mm: f64,
    /// The lens's focal length at the working distance against its calibration's, relative (focus
    /// breathing; part of `focal_length_px`).
    #[serde(default)]
    pub focus_breathing_rel: f64,
    /// Poses of the target the camera-to-base registration was solved from (0: none could be solved, and
    /// the drawn error applies at the camera).
    #[serde(default)]
    pub registration_poses: usize,
}

/// What the camera stream gave, and its detections against the renderer's truth.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DetectionReport {
    /// Frames delivered and processed.
    pub frames: usize,
    /// Frames that gave a pose.
    pub frames_with_pose: usize,
    /// Frames with markers but no pose.
    pub lm_failures: usize,
    /// Frames with no target marker.
    pub frames_without_markers: usize,
    /// Target markers detected per frame.
    pub markers_per_frame: MarkersPerFrame,
    /// Mean reprojection RMS of the poses, pixels.
    pub reprojection_rms_px_mean: f64,
    /// Synchronised samples.
    pub samples: usize,
    /// Samples that held an earlier pose.
    pub held_samples: usize,
    /// The detections against the frames' truth.
    pub truth: DetectionTruth,
    /// Share of the visible markers detected.
    pub detection_rate: f64,
    /// Share of the clearly visible markers detected.
    pub clear_detection_rate: f64,
    /// How the frames were searched (absent from reports before the search regions).
    #[serde(default)]
    pub search: crate::pipeline::SearchStats,
}

/// Target markers detected per frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MarkersPerFrame {
    /// Mean.
    pub mean: f64,
    /// Fewest.
    pub min: usize,
    /// Most.
    pub max: usize,
}

/// What the frames' truth says of detection.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DetectionTruth {
    /// Markers visible in the frames (facing the camera, centre in sight, inside the image).
    pub visible: usize,
    /// Of those, detected.
    pub detected: usize,
    /// Visible markers with their quiet zone clear, sides of at least 20 px, seen less than 70 deg off
    /// their normal (what a detector must find; beyond, grazing views fail in OpenCV too).
    pub clear: usize,
    /// Of those, detected.
    pub clear_detected: usize,
    /// Detections of ids that are not on the target (misread markers or background patterns).
    pub false_detections: usize,
    /// Detections of target markers the truth does not list as visible (partly hidden or partly outside the
    /// image; correct or not, the pose estimator's outlier rejection judges them).
    pub unlisted_detections: usize,
    /// The frames whose LM `camera_from_target` is furthest from the truth (to inspect in the recording).
    pub worst_frames: Vec<WorstFrame>,
    /// Mean error of the LM `camera_from_target` against the true pose, mm.
    pub lm_camera_position_mm_mean: f64,
    /// The same, deg.
    pub lm_camera_rotation_deg_mean: f64,
}

/// A frame with a large pose error.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorstFrame {
    /// Frame number.
    pub frame: usize,
    /// Timestamp, s.
    pub time_s: f64,
    /// Error of the LM camera pose, mm.
    pub position_mm: f64,
    /// The same, deg.
    pub rotation_deg: f64,
    /// Markers the pose used.
    pub markers_used: usize,
    /// Corners rejected as outliers.
    pub corners_rejected: usize,
    /// Reprojection RMS, pixels.
    pub reprojection_rms_px: f64,
    /// Whether all markers used lie in one plane.
    pub single_plane: bool,
}

/// A method a run left out.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SkippedMethod {
    /// The method.
    pub method: MethodName,
    /// Why.
    pub reason: String,
}

/// The tracker's error against the true tool pose over the run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackerReport {
    /// Mean position error, um.
    pub position_um_mean: f64,
    /// Largest position error, um.
    pub position_um_max: f64,
    /// Mean rotation error, deg.
    pub rotation_deg_mean: f64,
}

/// The time of each stage, s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunTimings {
    /// Simulating the machining.
    pub simulate: f64,
    /// Rendering and processing the frames.
    pub frames: f64,
    /// The simulation ran beside the frames (`simulate` is part of `frames`).
    pub simulate_overlaps_frames: bool,
    /// Frames processed per second.
    pub frames_per_s: f64,
    /// Training and validating the methods.
    pub evaluate: f64,
    /// Writing the rerun recording.
    pub recording: f64,
}

/// The files a run wrote.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunOutputs {
    /// The output folder.
    pub dir: String,
    /// The rerun recording (`None`: `--no-recording`).
    pub recording: Option<String>,
    /// The dataset files and plots.
    pub files: Vec<String>,
}

/// The `format` of a calibration run's document.
pub const CALIBRATION_RUN_FORMAT: &str = "millpose-calibration-run/1";

/// `run --json` of a calibration scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationRunDocument {
    /// [`CALIBRATION_RUN_FORMAT`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<String>,
    /// The scenario.
    pub scenario: CalibrationScenario,
    /// The files written.
    pub outputs: CalibrationOutputs,
}

/// The scenario of a calibration run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationScenario {
    /// Its name.
    pub name: String,
    /// `target-calibration`.
    pub kind: String,
    /// Frames written.
    pub frames: usize,
    /// What the cell's construction and calibration got wrong.
    pub drawn_errors: DrawnErrors,
}

/// The files of a calibration run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationOutputs {
    /// The output folder.
    pub dir: String,
    /// `recording.json`: the tracker-posed images.
    pub recording: String,
    /// `truth.json`.
    pub truth: String,
    /// `camera.toml` (the calibration).
    pub camera: String,
    /// `target.toml` (the design).
    pub target: String,
    /// `true_target.toml` (as built).
    pub true_target: String,
}
