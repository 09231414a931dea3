//! Reading the bits of a candidate: a homography from the marker's cell grid to the image, the mean grey
//! level of the centre of each of the 6 x 6 cells (1-cell border around the 4 x 4 bits), and a threshold
//! between the two populations.

use nalgebra::{Matrix3, Point2, Vector3};

use super::dictionary::BITS;
use crate::image::GrayView;

/// Cells per side: the bits and their one-cell black border.
pub const CELLS: usize = BITS + 2;
/// Samples per side inside a cell, spread over its central part.
const SUBSAMPLES: usize = 3;
/// The central fraction of a cell that is sampled (edges of cells are blurred and uncertain).
const SAMPLED_FRACTION: f64 = 0.5;

/// The homography mapping the unit square `(0,0), (1,0), (1,1), (0,1)` to `quad` (in that order), or `None`
/// for a degenerate quad. (Heckbert's closed form for the square-to-quad projective map.)
pub fn square_to_quad(quad: &[Point2<f64>; 4]) -> Option<Matrix3<f64>> {
    let [p0, p1, p2, p3] = quad;
    let (dx1, dy1) = (p1.x - p2.x, p1.y - p2.y);
    let (dx2, dy2) = (p3.x - p2.x, p3.y - p2.y);
    let (sx, sy) = (p0.x - p1.x + p2.x - p3.x, p0.y - p1.y + p2.y - p3.y);
    let det = dx1 * dy2 - dx2 * dy1;
    if det.abs() < 1e-12 {
        return None;
    }
    let g = (sx * dy2 - dx2 * sy) / det;
    let h = (dx1 * sy - sx * dy1) / det;
    Some(Matrix3::new(
        p1.x - p0.x + g * p1.x,
        p3.x - p0.x + h * p3.x,
        p0.x,
        p1.y - p0.y + g * p1.y,
        p3.y - p0.y + h * p3.y,
        p0.y,
        g,
        h,
        1.0,
    ))
}

/// Applies a homography to `(u, v)`.
pub fn map(h: &Matrix3<f64>, u: f64, v: f64) -> Option<Point2<f64>> {
    let q = h * Vector3::new(u, v, 1.0);
    (q.z.abs() > 1e-12).then(|| Point2::new(q.x / q.z, q.y / q.z))
}

/// The mean grey of each cell, row-major from the cell at `quad[0]`; `None` if a sample leaves the image.
pub fn cell_means(image: &GrayView<'_>, quad: &[Point2<f64>; 4]) -> Option<[f64; CELLS * CELLS]> {
    let h = square_to_quad(quad)?;
    let sampler = image.sampler();
    let mut means = [0.0; CELLS * CELLS];
    let step = SAMPLED_FRACTION / SUBSAMPLES as f64;
    let first = 0.5 - SAMPLED_FRACTION / 2.0 + step / 2.0;
    // The grid's coordinates of the samples, the same along both axes: cell k's subsample i at
    // `along[k][i]` (computed once, not per sample).
    let along: [[f64; SUBSAMPLES]; CELLS] =
        std::array::from_fn(|k| std::array::from_fn(|i| (k as f64 + first + i as f64 * step) / CELLS as f64));
    for r in 0..CELLS {
        for c in 0..CELLS {
            let mut sum = 0.0;
            for &v in &along[r] {
                for &u in &along[c] {
                    let p = map(&h, u, v)?;
                    sum += sampler.sample(p.x, p.y)?;
                }
            }
            means[r * CELLS + c] = sum / (SUBSAMPLES * SUBSAMPLES) as f64;
        }
    }
    Some(means)
}

/// Otsu's threshold between the dark and light cells, and the two class means (no allocation).
pub fn two_level_threshold<const N: usize>(values: &[f64; N]) -> (f64, f64, f64) {
    let mut sorted = *values;
    sorted.sort_unstable_by(f64::total_cmp);
    let n = sorted.len();
    let total: f64 = sorted.iter().sum();
    let (mut best, mut best_split) = (f64::NEG_INFINITY, 1);
    let mut below = 0.0;
    for k in 1..n {
        below += sorted[k - 1];
        let (w0, w1) = (k as f64, (n - k) as f64);
        let (m0, m1) = (below / w0, (total - below) / w1);
        let between = w0 * w1 * (m1 - m0) * (m1 - m0);
        if between > best {
            best = between;
            best_split = k;
        }
    }
    let dark = sorted[..best_split].iter().sum::<f64>() / best_split as f64;
    let light = sorted[best_split..].iter().sum::<f64>() / (n - best_split).max(1) as f64;
    (0.5 * (dark + light), dark, light)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn homography_maps_the_square_corners() {
        let quad = [
            Point2::new(10.0, 12.0),
            Point2::new(50.0, 8.0),
            Point2::new(57.0, 49.0),
            Point2::new(6.0, 41.0),
        ];
        let h = square_to_quad(&quad).unwrap();
        for (uv, q) in [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)].iter().zip(&quad) {
            assert!((map(&h, uv.0, uv.1).unwrap() - q).norm() < 1e-9);
        }
    }

    #[test]
    fn otsu_splits_two_populations() {
        let (t, dark, light) = two_level_threshold(&[10.0, 12.0, 11.0, 200.0, 190.0, 9.0]);
        assert!(t > 12.0 && t < 190.0);
        assert!((dark - 10.5).abs() < 1e-12 && (light - 195.0).abs() < 1e-12);
    }
}
