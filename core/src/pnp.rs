//! The pose of a marker target from its detected corners: `camera_from_target`.
//!
//! Start: the previous pose when tracking (kept if it fits the corners), otherwise both IPPE solutions of
//! the marker that covers the most pixels ([`ippe`], `starts`); each start is refined by
//! Levenberg-Marquardt over every detected corner of the target ([`reprojection`], solved by
//! [`crate::lsq`]) and the lowest cost wins, which resolves the planar ambiguity whenever markers of two
//! planes are seen. Corners whose residual exceeds a robust bound are rejected and the pose refined again
//! (`corner_set`). When only one plane is seen the two solutions can be close in cost: the ratio is
//! reported, and when tracking the one nearer the previous pose is kept.
//!
//! A junction corner of the target ([`crate::target::junction`]) can count only across the marker's side
//! edge through it ([`PoseConfig::junctions`]). That is right for a target whose corners are the prints'
//! own (refined with the tracker, or as built), which name their junctions; a design's corner at a junction
//! is also where its surfaces meet, which the image shows, so there the whole residual counts (see the
//! measurements in `docs/target-refinement.md`).

mod corner_set;
mod estimator;
pub mod ippe;
pub mod reprojection;
mod starts;

use nalgebra::{Isometry3, Matrix6};

use crate::lsq::LmConfig;
use crate::target::JunctionMode;

pub use estimator::PoseEstimator;
pub use reprojection::{Correspondence, PoseProblem, PoseSolution};

/// Settings of the pose estimator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseConfig {
    /// The solver.
    pub lm: LmConfig,
    /// Start from the previous pose when there is one.
    pub tracking: bool,
    /// A tracked pose is kept if its reprojection RMS is below this, pixels (else the closed form runs).
    pub tracking_accept_rms_px: f64,
    /// Corners with a residual above `max(outlier_min_px, outlier_sigmas * robust sigma)` are rejected.
    pub outlier_sigmas: f64,
    /// See `outlier_sigmas`, pixels.
    pub outlier_min_px: f64,
    /// Rounds of outlier rejection.
    pub outlier_rounds: usize,
    /// Two single-plane solutions whose costs are within this ratio count as ambiguous.
    pub ambiguity_ratio: f64,
    /// A pose whose reprojection RMS stays above this (pixels) after outlier rejection is searched again
    /// from every marker's closed-form solutions, keeping the start that most markers agree with (a marker
    /// with wrong corners, seen at a grazing angle or partly hidden, can pull the first solve into a false
    /// minimum that the corner-wise rejection cannot leave).
    pub retry_rms_px: f64,
    /// A marker agrees with a start when its corners reproject within this RMS, pixels.
    pub marker_inlier_px: f64,
    /// How junction corners' residuals count ([`JunctionMode::Auto`]: across for a target that names its
    /// junctions).
    pub junctions: JunctionMode,
}

impl Default for PoseConfig {
    fn default() -> Self {
        Self {
            lm: LmConfig::default(),
            tracking: true,
            tracking_accept_rms_px: 1.0,
            outlier_sigmas: 4.0,
            outlier_min_px: 1.5,
            outlier_rounds: 2,
            ambiguity_ratio: 2.0,
            retry_rms_px: 3.0,
            marker_inlier_px: 4.0,
            junctions: JunctionMode::Auto,
        }
    }
}

/// A pose with its diagnostics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseResult {
    /// The pose: maps target coordinates (m) into the camera frame.
    pub camera_from_target: Isometry3<f64>,
    /// RMS reprojection error of the corners used, pixels (a junction corner counted across adds its
    /// component across only).
    pub reprojection_rms_px: f64,
    /// Markers that contributed corners.
    pub markers_used: usize,
    /// Corners used.
    pub corners_used: usize,
    /// Corners rejected as outliers.
    pub corners_rejected: usize,
    /// LM iterations of the final solve.
    pub iterations: usize,
    /// Whether the final solve converged.
    pub converged: bool,
    /// Covariance of the left perturbation `(rotation vector rad, translation m)`: `s^2 (J^T J)^-1`.
    pub covariance: Matrix6<f64>,
    /// Whether all markers used lie in one plane.
    pub single_plane: bool,
    /// Cost of the other single-plane solution over this one's (`None` when two planes were seen).
    pub ambiguity_ratio: Option<f64>,
}
