//! The paper's optimiser (Section 2.5): Adam steps on every corner, one sample's masked mean squared
//! reprojection error at a time, over several passes through the samples.

use nalgebra::{Isometry3, Point3, Vector2, Vector3};

use super::RefineConfig;
use super::marker_fit::corner_residual;
use super::sightings::Sightings;
use crate::camera::Camera;

/// The paper's optimiser: Adam on the corners, one sample's masked mean squared error at a time.
pub fn adam(
    camera: &Camera,
    poses: &[Isometry3<f64>],
    sightings: &[Sightings],
    movable: &[bool],
    corners: &mut [Point3<f64>],
    config: &RefineConfig,
) {
    // Per sample, the corners it saw.
    let mut by_sample: Vec<Vec<(usize, Vector2<f64>)>> = vec![Vec::new(); poses.len()];
    for (c, list) in sightings.iter().enumerate() {
        if movable[c] {
            for (s, uv) in list {
                by_sample[*s].push((c, *uv));
            }
        }
    }
    let (b1, b2, eps) = (0.9, 0.999, 1e-12);
    let mut m = vec![Vector3::zeros(); corners.len()];
    let mut v = vec![Vector3::zeros(); corners.len()];
    let mut t = vec![0i32; corners.len()];
    for _ in 0..config.adam_epochs {
        for (s, seen) in by_sample.iter().enumerate() {
            let n = seen.len().max(1) as f64;
            for (c, uv) in seen {
                let Some((r, j)) = corner_residual(camera, &poses[s], &corners[*c], uv) else {
                    continue;
                };
                let grad = 2.0 / n * j.transpose() * r;
                t[*c] += 1;
                m[*c] = b1 * m[*c] + (1.0 - b1) * grad;
                v[*c] = b2 * v[*c] + (1.0 - b2) * grad.component_mul(&grad);
                let mh = m[*c] / (1.0 - b1.powi(t[*c]));
                let vh = v[*c] / (1.0 - b2.powi(t[*c]));
                let step = mh.zip_map(&vh, |a, b| a / (b.sqrt() + eps));
                corners[*c] -= config.adam_learning_rate_m * step;
            }
        }
    }
}
