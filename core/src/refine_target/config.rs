//! The refinement's settings.

use crate::target::JunctionMode;
use crate::{Error, Result};

crate::named_enum! {
    /// Which optimiser.
    pub enum RefineMethod ("refine method") {
        /// The paper's: Adam, progressively over the samples.
        Adam = "adam",
        /// Per-marker Levenberg-Marquardt over all samples at once.
        Lm = "lm",
    }
}

/// Settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineConfig {
    /// The optimiser.
    pub method: RefineMethod,
    /// Samples with fewer target corners than this are skipped.
    pub min_corners: usize,
    /// Corners seen in fewer samples keep their CAD position.
    pub min_views: usize,
    /// Adam: passes through the samples.
    pub adam_epochs: usize,
    /// Adam: step size, metres.
    pub adam_learning_rate_m: f64,
    /// LM: iterations per marker at most.
    pub lm_iterations: usize,
    /// LM: Huber threshold of the reprojection error, pixels.
    pub huber_px: f64,
    /// LM: how far a corner is expected to lie from its CAD position (standard deviation per axis, mm): a
    /// prior that keeps corners seen from a narrow range of directions, whose depth the images hardly fix,
    /// near the design instead of letting noise move them.
    pub prior_mm: f64,
    /// LM: how far a corner is expected to lie from its marker's square moved rigidly (standard deviation
    /// per axis, mm): the print's own distortion. 0.05 is a print true to about 0.1 % of its size; it also
    /// says where along its side edges a junction corner lies (see [`JunctionMode::Across`]).
    pub shape_prior_mm: f64,
    /// LM: the corners' detection noise (pixels), weighing the priors against the images.
    pub corner_noise_px: f64,
    /// Detections of a marker seen further than this from its normal (degrees) are left out (90: none).
    pub max_view_angle_deg: f64,
    /// Detections of a marker with another marker's print nearer its outline in the image than this many
    /// of its cells (the side over 6) are left out (0: none).
    pub min_gap_cells: f64,
    /// With a view mask: a marker with fewer detections than this that pass it keeps all its detections
    /// (0: the mask applies to every marker, which then refines only those seen cleanly in `min_views`).
    pub min_clean_views: usize,
    /// A detected marker whose corners lie further than this (RMS, pixels) from the CAD corners posed by the
    /// tracker is wrong (partly hidden, misread) and left out: construction errors move corners by a
    /// fraction of that.
    pub outlier_px: f64,
    /// After a first solve, markers further than this (RMS, pixels) from the refined corners are left out
    /// too and the corners solved again.
    pub final_outlier_px: f64,
    /// LM: each sighting weighs `cos^p` of its marker's view angle (the angle between the marker's normal
    /// and the line of sight, from the CAD target posed by the tracker), `p` this power (0: all alike): the
    /// inverse variance of a detection error that grows as `1 / cos^(p/2)` from
    /// [`corner_noise_px`](Self::corner_noise_px) face-on, so a marker seen only at grazing angles leans on
    /// the priors more. Detected corners do get worse towards grazing views, their spread and their
    /// consistent errors alike (measured in `docs/target-refinement.md`, where the default was chosen).
    pub view_weight_power: f64,
    /// LM: how junction corners' detections count ([`JunctionMode::Auto`] is across here: the corners
    /// solved for are the prints' own). Counted across, the refined target names its junctions
    /// ([`Target::names_junctions`](crate::target::Target::names_junctions)), so that the pose counts them
    /// the same way.
    pub junctions: JunctionMode,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            method: RefineMethod::Lm,
            min_corners: 8,
            min_views: 3,
            adam_epochs: 30,
            adam_learning_rate_m: 2e-5,
            lm_iterations: 15,
            huber_px: 2.0,
            prior_mm: 0.5,
            shape_prior_mm: 0.05,
            corner_noise_px: 0.2,
            max_view_angle_deg: 90.0,
            min_gap_cells: 0.0,
            min_clean_views: 0,
            outlier_px: 1.5,
            final_outlier_px: 0.5,
            junctions: JunctionMode::Across,
            view_weight_power: 4.0,
        }
    }
}

impl RefineConfig {
    /// Whether junction corners count only across their side edges (LM only: Adam, the paper's, fits every
    /// corner's whole residual).
    pub fn counts_across(&self) -> bool {
        self.method == RefineMethod::Lm && self.junctions.across(true)
    }

    /// Checks every value, saying which is wrong.
    pub fn validate(&self) -> Result<()> {
        for (name, count) in [("min_views", self.min_views), ("min_corners", self.min_corners)] {
            if count == 0 {
                return Err(Error::config(name, "must be at least 1 (got 0)"));
            }
        }
        for (name, value) in [
            ("huber_px", self.huber_px),
            ("prior_mm", self.prior_mm),
            ("shape_prior_mm (--shape-prior)", self.shape_prior_mm),
            ("corner_noise_px", self.corner_noise_px),
        ] {
            if !(value > 0.0 && value.is_finite()) {
                return Err(Error::config(name, format!("must be positive and finite (got {value})")));
            }
        }
        if !(self.max_view_angle_deg > 0.0 && self.max_view_angle_deg <= 90.0) {
            return Err(Error::config(
                "max_view_angle_deg (--max-view-angle)",
                format!("must be in (0, 90] (got {})", self.max_view_angle_deg),
            ));
        }
        if !(self.min_gap_cells >= 0.0 && self.min_gap_cells.is_finite()) {
            return Err(Error::config(
                "min_gap_cells (--min-gap)",
                format!("must be at least 0 and finite (got {})", self.min_gap_cells),
            ));
        }
        if !(self.view_weight_power >= 0.0 && self.view_weight_power <= 16.0) {
            return Err(Error::config(
                "view_weight_power (--view-weight)",
                format!("must be in [0, 16] (got {})", self.view_weight_power),
            ));
        }
        Ok(())
    }
}
