//! `refine-target --json`.

use serde::{Deserialize, Serialize};

use crate::refine_target::{MarkerFit, MseStats, RefineMethod};

/// The `format` of `refine-target --json`.
pub const REFINE_FORMAT: &str = "millpose-refine/1";

/// What a refinement did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RefineDocument {
    /// [`REFINE_FORMAT`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<String>,
    /// Samples used.
    pub samples_used: usize,
    /// Samples skipped, and why.
    pub samples_skipped: SkippedSamples,
    /// Detections of ids the target does not have.
    pub unknown_detections: usize,
    /// Detections left out as wrong.
    pub outlier_detections: usize,
    /// Detections left out for the view.
    pub masked_detections: usize,
    /// Corners moved.
    pub corners_refined: usize,
    /// LM: how well the images fix each refined marker.
    pub markers: Vec<MarkerFit>,
    /// The optimiser.
    pub method: RefineMethod,
    /// Per-sample reprojection MSE with the design's and with the refined corners.
    pub reprojection_mse_px: MseBeforeAfter,
    /// Wall time of the optimisation, s.
    pub optimise_secs: f64,
    /// The refined target file.
    pub out: String,
    /// With `--truth`: the corners' RMS error against the true target.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub corner_rms_mm: Option<CornerRms>,
}

/// Samples a refinement skipped.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SkippedSamples {
    /// With too few target corners.
    pub few_corners: usize,
    /// Without a tracker pose.
    pub no_pose: usize,
    /// Whose image could not be read.
    pub unreadable: usize,
}

/// Reprojection MSE before and after.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MseBeforeAfter {
    /// With the design's corners.
    pub before: MseStats,
    /// With the refined corners.
    pub after: MseStats,
}

/// Corner RMS errors against the true target, mm.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CornerRms {
    /// The design's, over the refined corners.
    pub before: f64,
    /// The refined target's, over the refined corners.
    pub after: f64,
    /// How many corners were refined.
    pub corners: usize,
    /// The design's, over every corner.
    pub all_before: f64,
    /// The refined target's, over every corner.
    pub all_after: f64,
}
