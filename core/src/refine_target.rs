//! Refinement of a marker target's corner positions from images whose `camera_from_target` is known from
//! the laser tracker (the paper's Section 2.5, Eqs. 28-30): the printed target never matches its CAD model,
//! and the reprojection error of the tracker-posed corners says where each corner really is.
//!
//! Two optimisers of the cost of Eq. 28 (the squared reprojection error of every detected corner, each
//! sample masked to the corners it saw):
//! - [`RefineMethod::Adam`], the paper's: Adam steps on all corners, one sample at a time, over several
//!   passes through the samples (`adam`);
//! - [`RefineMethod::Lm`]: with the poses fixed by the tracker the markers decouple, so each marker is a
//!   small least-squares problem over every sample that saw it (`marker_fit`: a rigid motion of its CAD
//!   square plus an offset per corner, with priors), solved by the shared Levenberg-Marquardt of
//!   [`crate::lsq`] with Huber weights. At a junction corner ([`crate::target::junction`]: the low edge of a
//!   wedge) only the residual across the marker's side edge counts ([`RefineConfig::junctions`]); along
//!   it the printed square places the corner. Each sighting weighs by how squarely its marker faces the
//!   camera ([`RefineConfig::view_weight_power`]): grazing views place corners worse.
//!
//! Optionally, detections that the target's own geometry makes unreliable are left out before either
//! optimiser sees them (`view_mask`). That recovers the printed geometry more closely for the markers
//! seen well, but refines fewer of them; with [`RefineConfig::min_clean_views`] a marker seen cleanly too
//! seldom keeps all its detections instead. Keeping every detection (the default) lets the refined corners
//! absorb the detector's consistent errors too, which is what the pose solved from such images needs.
//!
//! Markers seen in fewer than [`RefineConfig::min_views`] samples keep their CAD corners.

mod adam;
mod config;
mod marker_fit;
mod report;
mod sightings;
mod view_mask;

use nalgebra::Point3;

use crate::Result;
use crate::camera::Camera;
use crate::target::Target;
use marker_fit::{MarkerEvidence, refine_marker};
use sightings::{Collected, Sightings, corners_of};

pub use config::{RefineConfig, RefineMethod};
pub use report::{MarkerFit, MseStats, RefineReport, corner_rms_m};
pub use sightings::Observation;

/// Refines `target`'s corners from `observations`; returns the refined target and the report.
pub fn refine_target(
    camera: &Camera,
    target: &Target,
    observations: &[Observation],
    config: &RefineConfig,
) -> Result<(Target, RefineReport)> {
    config.validate()?;
    let Collected { poses, mut sightings, skipped, unknown, mut outliers, masked } =
        sightings::collect(camera, target, observations, config)?;
    let cad: Vec<Point3<f64>> = target.markers.iter().flat_map(|m| m.corners_m).collect();
    let partners = sightings::junction_partners(target, config.counts_across());
    // Round one against the CAD corners' loose bound; round two drops the markers the refined corners
    // still miss by more than the tight bound (a marker cut by the face in front of it keeps corners off
    // by a pixel that round one's bound lets through) and solves again from the design.
    let solve = |sightings: &[Sightings]| -> Optimised {
        let counted = sightings::counted(camera, &poses, &cad, &partners, sightings);
        let weights = sightings::view_weights(target, &poses, sightings, config.view_weight_power);
        let mut refined = cad.clone();
        // A marker moves as a whole, when its best-seen corner was seen often enough.
        let movable: Vec<bool> = (0..cad.len())
            .map(|c| sightings[corners_of(c / 4)].iter().any(|s| s.len() >= config.min_views))
            .collect();
        let mut fits = Vec::new();
        match config.method {
            RefineMethod::Lm => {
                for (i, m) in target.markers.iter().enumerate() {
                    let span = corners_of(i);
                    if !movable[span.start] {
                        continue;
                    }
                    let evidence = MarkerEvidence {
                        camera,
                        poses: &poses,
                        sightings: &sightings[span.clone()],
                        counted: &counted[span.clone()],
                        weights: &weights[span.clone()],
                        cad: &cad[span.clone()],
                    };
                    let found = refine_marker(evidence, config);
                    refined[span.clone()].copy_from_slice(&found.corners);
                    let views = sightings[span].iter().map(Vec::len).max().unwrap_or(0);
                    fits.push(MarkerFit {
                        id: m.id,
                        views,
                        residual_px: found.residual_px,
                        sigma_mm: found.sigma_mm,
                    });
                }
            }
            RefineMethod::Adam => adam::adam(camera, &poses, sightings, &movable, &mut refined, config),
        }
        Optimised { corners: refined, movable, fits, counted }
    };
    let first = solve(&sightings);
    outliers += sightings::drop_disagreeing_markers(
        camera,
        &poses,
        &mut sightings,
        &first.counted,
        &first.corners,
        config.final_outlier_px,
    );
    let Optimised { corners: refined, movable, fits, .. } = solve(&sightings);
    let before = report::mse_stats(camera, &poses, &sightings, &cad);
    let after = report::mse_stats(camera, &poses, &sightings, &refined);
    let mut out = target.clone();
    // Refined across their side edges, the junction corners are the prints' own, which no longer meet the
    // face below exactly: the design's junctions go with them, and a pose counts them across too. Fitted
    // whole (Adam, or point), they are where the images show the junction, and stay plain corners.
    out.name_junctions(config.counts_across().then(|| target.junction_corners()).as_deref());
    for (i, m) in out.markers.iter_mut().enumerate() {
        m.corners_m.copy_from_slice(&refined[corners_of(i)]);
    }
    let report = RefineReport {
        samples_used: poses.len(),
        samples_skipped_few_corners: skipped,
        unknown_detections: unknown,
        outlier_detections: outliers,
        masked_detections: masked,
        corners_refined: movable.iter().filter(|m| **m).count(),
        refined_markers: (target.markers.iter().enumerate())
            .filter(|(i, _)| movable[4 * i])
            .map(|(_, m)| m.id)
            .collect(),
        markers: fits,
        before,
        after,
    };
    Ok((out, report))
}

/// One round of the optimiser: every corner, which moved, the LM fits, and how each sighting counted.
struct Optimised {
    corners: Vec<Point3<f64>>,
    movable: Vec<bool>,
    fits: Vec<MarkerFit>,
    counted: Vec<Vec<crate::target::Counted>>,
}

#[cfg(test)]
mod tests;
