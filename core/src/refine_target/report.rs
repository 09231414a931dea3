//! What a refinement did, and how close two targets' corners are.

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

use super::sightings::Sightings;
use crate::camera::Camera;
use crate::target::Target;
use crate::{Error, Result};

/// Mean, largest and smallest of the per-sample reprojection MSE (pixels^2), the paper's Fig. 10.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MseStats {
    /// Mean over the samples.
    pub mean: f64,
    /// Largest.
    pub max: f64,
    /// Smallest.
    pub min: f64,
}

/// What a refinement did.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RefineReport {
    /// Samples used.
    pub samples_used: usize,
    /// Samples skipped for having fewer than `min_corners` target corners.
    pub samples_skipped_few_corners: usize,
    /// Detections of ids the target does not have (ignored).
    pub unknown_detections: usize,
    /// Detections left out as wrong (further than `outlier_px` from the posed CAD corners, or than
    /// `final_outlier_px` from the first solve's).
    pub outlier_detections: usize,
    /// Detections left out for the view (further than `max_view_angle_deg` from the marker's normal, or
    /// another marker within `min_gap_cells` in the image).
    pub masked_detections: usize,
    /// Corners moved (seen often enough).
    pub corners_refined: usize,
    /// Ids of the markers whose corners moved, in the target's order.
    pub refined_markers: Vec<u32>,
    /// LM: how well the images fix each refined marker.
    pub markers: Vec<MarkerFit>,
    /// Per-sample reprojection MSE with the CAD corners.
    pub before: MseStats,
    /// The same with the refined corners.
    pub after: MseStats,
}

/// How well the images fix one refined marker (LM).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MarkerFit {
    /// Dictionary id.
    pub id: u32,
    /// Samples whose detection of it was used.
    pub views: usize,
    /// RMS reprojection error of its refined corners over those samples, pixels.
    pub residual_px: f64,
    /// The largest of its corners' position uncertainty (1 sigma, RMS over the three axes) given that
    /// residual, mm: large where the views span too narrow a range of directions to fix the depth.
    pub sigma_mm: f64,
}

/// Per-sample MSE statistics of `corners` under the sightings.
pub(super) fn mse_stats(
    camera: &Camera,
    poses: &[Isometry3<f64>],
    sightings: &[Sightings],
    corners: &[Point3<f64>],
) -> MseStats {
    let mut sum = vec![0.0; poses.len()];
    let mut count = vec![0usize; poses.len()];
    for (c, list) in sightings.iter().enumerate() {
        for (s, uv) in list {
            if let Some(q) = camera.project(&(poses[*s] * corners[c])) {
                sum[*s] += (q.coords - uv).norm_squared();
                count[*s] += 1;
            }
        }
    }
    let mse: Vec<f64> = sum.iter().zip(&count).filter(|(_, n)| **n > 0).map(|(s, n)| s / *n as f64).collect();
    if mse.is_empty() {
        return MseStats::default();
    }
    MseStats {
        mean: mse.iter().sum::<f64>() / mse.len() as f64,
        max: mse.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        min: mse.iter().copied().fold(f64::INFINITY, f64::min),
    }
}

/// RMS distance between corresponding corners of two targets with the same markers, metres.
pub fn corner_rms_m(a: &Target, b: &Target) -> Result<f64> {
    let mut sum = 0.0;
    let mut n = 0usize;
    for m in &a.markers {
        let other =
            b.marker(m.id).ok_or_else(|| Error::config("truth target", format!("has no marker {}", m.id)))?;
        for (p, q) in m.corners_m.iter().zip(&other.corners_m) {
            sum += (p - q).norm_squared();
            n += 1;
        }
    }
    Ok((sum / n.max(1) as f64).sqrt())
}
