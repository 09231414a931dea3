//! From the observations to the sightings the optimisers fit: each corner's detections with the sample
//! that saw it, after the detections that cannot be trusted are left out (unknown ids, wrong detections,
//! optionally those the view makes unreliable).

use nalgebra::{Isometry3, Point3, Vector2};

use super::RefineConfig;
use super::view_mask::MarkerViews;
use crate::aruco::Detection;
use crate::camera::Camera;
use crate::target::{Counted, Target};
use crate::{Error, Result};

/// One image's evidence: the tracker-derived pose and the detected markers.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// `camera_from_target` from the tracker chain (Eq. 30).
    pub camera_from_target: Isometry3<f64>,
    /// The markers detected in the image.
    pub detections: Vec<Detection>,
}

/// One corner's sightings: (sample, observed pixel).
pub type Sightings = Vec<(usize, Vector2<f64>)>;

/// The indices of marker `i`'s corners in the flat corner lists.
pub fn corners_of(i: usize) -> std::ops::Range<usize> {
    4 * i..4 * i + 4
}

/// The sightings of every corner of a target (four lists per marker, in the target's order), the samples'
/// poses, and what was left out.
#[derive(Debug)]
pub struct Collected {
    /// `camera_from_target` of each sample used.
    pub poses: Vec<Isometry3<f64>>,
    /// Per corner, its sightings.
    pub sightings: Vec<Sightings>,
    /// Samples skipped for too few target corners.
    pub skipped: usize,
    /// Detections of ids the target does not have.
    pub unknown: usize,
    /// Detections too far from the posed CAD corners.
    pub outliers: usize,
    /// Detections left out for the view.
    pub masked: usize,
}

/// Collects the usable sightings of `target`'s corners in `observations`; an error when none is left.
pub fn collect(
    camera: &Camera,
    target: &Target,
    observations: &[Observation],
    config: &RefineConfig,
) -> Result<Collected> {
    let corners = target.markers.len() * 4;
    let mut c = Collected {
        poses: Vec::new(),
        sightings: vec![Vec::new(); corners],
        skipped: 0,
        unknown: 0,
        outliers: 0,
        masked: 0,
    };
    // The sightings that the view mask leaves out, per corner, for markers seen cleanly too seldom.
    let mut crowded: Vec<Sightings> = vec![Vec::new(); corners];
    for o in observations {
        let known: Vec<(usize, &Detection)> = o
            .detections
            .iter()
            .filter_map(|d| target.markers.iter().position(|m| m.id == d.id).map(|i| (i, d)))
            .collect();
        c.unknown += o.detections.len() - known.len();
        let before = known.len();
        let known: Vec<(usize, &Detection)> = known
            .into_iter()
            .filter(|(i, d)| {
                let m = &target.markers[*i];
                let sq: f64 = (m.corners_m.iter().zip(&d.corners_px))
                    .map(|(p, uv)| {
                        camera
                            .project(&(o.camera_from_target * p))
                            .map_or(f64::INFINITY, |q| (q - uv).norm_squared())
                    })
                    .sum();
                (sq / 4.0).sqrt() <= config.outlier_px
            })
            .collect();
        c.outliers += before - known.len();
        let mut ids: Vec<u32> = known.iter().map(|(_, d)| d.id).collect();
        ids.sort_unstable();
        ids.dedup();
        if known.len() * 4 < config.min_corners || ids.len() != known.len() {
            c.skipped += 1;
            continue;
        }
        let sample = c.poses.len();
        c.poses.push(o.camera_from_target);
        let views = MarkerViews::new(camera, target, &o.camera_from_target);
        for (i, d) in known {
            let list = if views.usable(i, config) { &mut c.sightings } else { &mut crowded };
            for (k, uv) in d.corners_px.iter().enumerate() {
                list[4 * i + k].push((sample, uv.coords));
            }
        }
    }
    for i in 0..target.markers.len() {
        let span = corners_of(i);
        let clean = c.sightings[span.clone()].iter().map(Vec::len).max().unwrap_or(0);
        if clean < config.min_clean_views {
            for k in span {
                let mut all = std::mem::take(&mut crowded[k]);
                all.append(&mut c.sightings[k]);
                all.sort_unstable_by_key(|(s, _)| *s);
                c.sightings[k] = all;
            }
        } else {
            c.masked += crowded[4 * i].len();
        }
    }
    if c.poses.is_empty() {
        return Err(Error::config(
            "refine-target recording",
            format!(
                "no usable sample: {} skipped with fewer than {} target corners (of {})",
                c.skipped,
                config.min_corners,
                observations.len()
            ),
        ));
    }
    if c.sightings.iter().all(Vec::is_empty) {
        return Err(Error::config(
            "refine-target recording",
            format!(
                "no usable detection in {} samples: {} left out for the view, {} too far from the CAD corners, \
                 {} samples with fewer than {} target corners",
                observations.len(),
                c.masked,
                c.outliers,
                c.skipped,
                config.min_corners
            ),
        ));
    }
    Ok(c)
}

/// Per corner of `target` (flat), the corner whose side edge a junction corner's residual is measured
/// across (`None`: the whole residual counts): its one neighbour clear of the junction.
pub fn junction_partners(target: &Target, across: bool) -> Vec<Option<usize>> {
    let junctions = target.junction_corners();
    (0..4 * target.markers.len())
        .map(|c| {
            let (i, k) = (c / 4, c % 4);
            Target::junction_partner(&junctions[i], k).filter(|_| across).map(|p| 4 * i + p)
        })
        .collect()
}

/// Per sighting, how its residual counts: a junction corner's across its side edge between the `cad`
/// corners posed by the sample's pose (`partners` from [`junction_partners`]).
pub fn counted(
    camera: &Camera,
    poses: &[Isometry3<f64>],
    cad: &[Point3<f64>],
    partners: &[Option<usize>],
    sightings: &[Sightings],
) -> Vec<Vec<Counted>> {
    (sightings.iter().enumerate())
        .map(|(c, list)| {
            list.iter()
                .map(|(s, _)| {
                    let edge = partners[c].and_then(|p| {
                        let corner = camera.project(&(poses[*s] * cad[c]))?;
                        let partner = camera.project(&(poses[*s] * cad[p]))?;
                        Some(Counted::across_side_edge(&corner, &partner))
                    });
                    edge.unwrap_or(Counted::Whole)
                })
                .collect()
        })
        .collect()
}

/// The smallest view cosine a sighting's weight is computed from (a marker seen edge-on still counts a
/// little; the detector finds none beyond about 80 degrees).
const MIN_VIEW_COS: f64 = 0.05;

/// Per sighting, its weight for the view angle of its marker of `target` (see
/// [`RefineConfig::view_weight_power`]).
pub fn view_weights(
    target: &Target,
    poses: &[Isometry3<f64>],
    sightings: &[Sightings],
    power: f64,
) -> Vec<Vec<f64>> {
    (sightings.iter().enumerate())
        .map(|(c, list)| {
            let m = &target.markers[c / 4];
            list.iter()
                .map(|(s, _)| {
                    let eye = poses[*s].inverse() * Point3::origin();
                    let d = eye - m.centre();
                    (m.normal().dot(&d) / d.norm()).max(MIN_VIEW_COS).powf(power)
                })
                .collect()
        })
        .collect()
}

/// Removes the sightings of every (sample, marker) whose corners reproject further than `bound_px` (RMS)
/// from `corners`, each residual counted as `counted` says; returns how many markers' sightings went.
pub fn drop_disagreeing_markers(
    camera: &Camera,
    poses: &[Isometry3<f64>],
    sightings: &mut [Sightings],
    counted: &[Vec<Counted>],
    corners: &[Point3<f64>],
    bound_px: f64,
) -> usize {
    let mut sums = std::collections::BTreeMap::<(usize, usize), (f64, usize)>::new();
    for (c, list) in sightings.iter().enumerate() {
        for ((s, uv), how) in list.iter().zip(&counted[c]) {
            let e = camera
                .project(&(poses[*s] * corners[c]))
                .map_or(f64::INFINITY, |q| how.residual(q.coords - uv).norm_squared());
            let entry = sums.entry((*s, c / 4)).or_insert((0.0, 0));
            entry.0 += e;
            entry.1 += 1;
        }
    }
    let bad: std::collections::BTreeSet<(usize, usize)> = sums
        .iter()
        .filter(|(_, (sum, n))| (sum / *n as f64).sqrt() > bound_px)
        .map(|(key, _)| *key)
        .collect();
    for (c, list) in sightings.iter_mut().enumerate() {
        list.retain(|(s, _)| !bad.contains(&(*s, c / 4)));
    }
    bad.len()
}
