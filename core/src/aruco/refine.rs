//! Subpixel corners from the marker's four outer edges.
//!
//! Along each edge (away from the corners) the grey profile across the edge is sampled, as wide as a
//! fraction of the cell across that edge (on an oblique marker the border is narrower across some edges than
//! along others). In each profile the dark-to-light rise is followed from its steepest part down to its
//! trough and up to its peak. The edge point is where the profile crosses the level halfway between the
//! dark side (the marker's black border) and the light side (the white margin), refined by the area under
//! the profile within the rise; for a symmetric blur that is the true edge whatever the blur, where a corner
//! detector on the blurred corner is pulled inwards (OpenCV's SUBPIX is biased towards the marker centre:
//! `docs/vision.md`).
//!
//! The levels are read only where the profile shows them: from the profiles whose trough (peak) stays flat
//! to the profile's end, on this edge if it has a few, else on the marker's other edges. Where another
//! marker's print lies just beyond the white margin, or a white data cell just inside a narrow border, the
//! profile turns before it reaches the plateau; a level taken from it (or from a window at a fixed
//! distance) sits short of the true one and moves the crossing by a tenth of a pixel or more, always the
//! same way.
//!
//! A line is fitted to each edge's points by total least squares with one round of outlier rejection, and
//! the corners are the intersections of adjacent lines. With a camera model the lines are fitted in
//! undistorted pixel coordinates (where edges are straight) and the corners distorted back.

use nalgebra::{Point2, Vector2};

use crate::camera::Camera;
use crate::image::GrayView;

mod lines;
mod profile;

use lines::{Line, fit_line, intersect, side_lengths};

/// Settings of the refinement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineConfig {
    /// Half-width of the profile across an edge, in cells across that edge (the black border is one cell).
    pub search_cells: f64,
    /// ... but at least this, pixels...
    pub min_search_px: f64,
    /// ... and at most this (beyond a few blur widths the profile adds nothing), pixels.
    pub max_search_px: f64,
    /// Edge points sampled per edge at most (spread evenly).
    pub points_per_edge: usize,
    /// Profile sample spacing, pixels.
    pub step_px: f64,
    /// Fraction of each edge left out at both ends (near a corner the profile crosses the other edge).
    pub end_margin: f64,
    /// Least grey-level difference between the two sides for an edge point to count.
    pub min_contrast: f64,
    /// Largest move of a corner from its coarse position, in cells.
    pub max_shift_cells: f64,
    /// Refine each edge point by the area under its profile (exact for any symmetric blur, independent of
    /// where the edge falls between pixels) after the mid-level crossing; off: the crossing only.
    pub area_estimate: bool,
    /// Refine again from the refined corners where they moved by more than [`REPEAT_ABOVE_PX`]: a second
    /// pass from nearer the edges places them better for about a third more detection time (measured in
    /// `docs/vision.md`); needed by marginal markers, whose border is hardly wider than the coarse quad is
    /// off.
    pub repeat: bool,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            search_cells: 0.7,
            min_search_px: 2.0,
            max_search_px: 4.0,
            step_px: 0.5,
            points_per_edge: 16,
            end_margin: 0.15,
            min_contrast: 12.0,
            max_shift_cells: 0.6,
            area_estimate: true,
            repeat: true,
        }
    }
}

/// Points per edge at most (enough for any marker; keeps the work bounded on huge ones).
const MAX_POINTS_PER_EDGE: usize = 200;
/// Profile samples at most.
const MAX_PROFILE: usize = 512;
/// A corner moved further than this (pixels) by a refinement is refined once more.
pub const REPEAT_ABOVE_PX: f64 = 0.3;
/// Grey levels a profile may dip (noise) and still count as rising towards its plateau.
const PLATEAU_TOLERANCE: f64 = 3.0;

/// The refined corners and the RMS distance of the edge points from their lines (pixels).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Refined {
    /// Corners, same order as the input.
    pub corners: [Point2<f64>; 4],
    /// RMS of the edge points' distances from the fitted lines, pixels.
    pub edge_rms_px: f64,
}

/// Reusable buffers of the refinement.
#[derive(Debug, Default)]
pub struct Refiner {
    points: Vec<Point2<f64>>,
    profiles: Vec<f64>,
    edge_points: Vec<EdgePoint>,
    /// Edge k's points are `edge_points[edge_starts[k]..edge_starts[k + 1]]` (scanned edge by edge).
    edge_starts: [usize; 5],
    residuals: Vec<f64>,
}

/// One edge point of the first pass: its profile (in `Refiner::profiles` from `offset`), where it rises
/// most steeply, and the dark and light levels at the ends of the rise.
#[derive(Clone, Copy, Debug)]
struct EdgePoint {
    base: Point2<f64>,
    offset: usize,
    rise: usize,
    trough: usize,
    peak: usize,
    /// The profile stays at the trough's level to its inner end: the dark level is the border's own.
    open_dark: bool,
    /// The profile stays at the peak's level to its outer end: the light level is the margin's own.
    open_light: bool,
}

impl Refiner {
    /// Refines `quad` (clockwise on the screen, dark marker inside) of a marker with `cells` cells per side;
    /// `None` if an edge has too few usable points or a corner would move too far. With
    /// [`RefineConfig::repeat`], where a corner moves by more than [`REPEAT_ABOVE_PX`] the refinement runs
    /// again from the refined corners: the profiles are then centred on the edges and sized by the true
    /// cells (which matters on oblique markers, whose narrow border a profile a pixel off centre partly
    /// misses).
    pub fn refine(
        &mut self,
        image: &GrayView<'_>,
        quad: &[Point2<f64>; 4],
        cells: f64,
        camera: Option<&Camera>,
        config: &RefineConfig,
    ) -> Option<Refined> {
        let first = self.refine_once(image, quad, cells, camera, config)?;
        let moved = quad.iter().zip(&first.corners).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
        if !config.repeat || moved <= REPEAT_ABOVE_PX {
            return Some(first);
        }
        let Some(again) = self.refine_once(image, &first.corners, cells, camera, config) else {
            return Some(first);
        };
        let cell = side_lengths(quad).iter().sum::<f64>() / 4.0 / cells;
        let within = quad
            .iter()
            .zip(&again.corners)
            .all(|(a, b)| (a - b).norm() <= config.max_shift_cells * cell + 1.0);
        Some(if within { again } else { first })
    }

    fn refine_once(
        &mut self,
        image: &GrayView<'_>,
        quad: &[Point2<f64>; 4],
        cells: f64,
        camera: Option<&Camera>,
        config: &RefineConfig,
    ) -> Option<Refined> {
        let lengths = side_lengths(quad);
        let cell = lengths.iter().sum::<f64>() / 4.0 / cells;
        // Across an edge a cell is as long as the neighbouring edges' cells: on an oblique marker the
        // border is narrower across some edges than the mean cell.
        let half_widths: [f64; 4] = std::array::from_fn(|k| {
            let across = 0.5 * (lengths[(k + 3) % 4] + lengths[(k + 1) % 4]) / cells;
            (config.search_cells * across)
                .clamp(config.min_search_px, config.max_search_px.max(config.min_search_px))
        });
        let normals: [Vector2<f64>; 4] = std::array::from_fn(|k| {
            let direction = (quad[(k + 1) % 4] - quad[k]) / lengths[k];
            // Outward normal of a clockwise-on-screen polygon (y down).
            Vector2::new(direction.y, -direction.x)
        });
        let counts: [usize; 4] = std::array::from_fn(|k| {
            ((lengths[k] * (1.0 - 2.0 * config.end_margin)) as usize)
                .clamp(3, config.points_per_edge.clamp(3, MAX_POINTS_PER_EDGE))
        });
        self.profiles.clear();
        self.edge_points.clear();
        for k in 0..4 {
            self.scan_edge(
                image,
                (quad[k], quad[(k + 1) % 4]),
                normals[k],
                half_widths[k],
                counts[k],
                config,
            );
            self.edge_starts[k + 1] = self.edge_points.len();
        }
        let levels = self.levels()?;
        let mut lines = [Line { point: Point2::origin(), direction: Vector2::x() }; 4];
        let mut squared = 0.0;
        let mut count = 0usize;
        for k in 0..4 {
            self.points.clear();
            // Ideal minus distorted pixel of the edge's previous point: the next one's undistortion starts
            // there (neighbouring points are a few pixels apart).
            let mut correction = Vector2::zeros();
            for i in self.edge_starts[k]..self.edge_starts[k + 1] {
                let point = self.edge_points[i];
                let (dark, light) = levels[k];
                if let Some(offset) = self.edge_offset(&point, half_widths[k], dark, light, config) {
                    let p = point.base + normals[k] * offset;
                    let p = match camera {
                        Some(c) => {
                            let ideal = c.undistort_pixel_from(&p, &(p + correction))?;
                            correction = ideal - p;
                            ideal
                        }
                        None => p,
                    };
                    self.points.push(p);
                }
            }
            if self.points.len() < 3.max(counts[k] / 3) {
                return None;
            }
            let (line, rms) = fit_line(&mut self.points, &mut self.residuals)?;
            lines[k] = line;
            squared += rms * rms * self.points.len() as f64;
            count += self.points.len();
        }
        let mut corners = [Point2::origin(); 4];
        for k in 0..4 {
            let ideal = intersect(&lines[(k + 3) % 4], &lines[k])?;
            let corner = match camera {
                Some(c) => c.distort_pixel(&ideal),
                None => ideal,
            };
            if (corner - quad[k]).norm() > config.max_shift_cells * cell + 1.0 {
                return None;
            }
            corners[k] = corner;
        }
        Some(Refined { corners, edge_rms_px: (squared / count.max(1) as f64).sqrt() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::GrayImage;

    /// An area-sampled dark square (the "marker", side 36 px) on a light background.
    fn square_image(x0: f64, y0: f64, side: f64) -> GrayImage {
        let (w, h) = (80, 80);
        let mut img = GrayImage::new(w, h);
        let coverage = |a: f64, b: f64, lo: f64, hi: f64| (b.min(hi) - a.max(lo)).max(0.0);
        for y in 0..h {
            for x in 0..w {
                let (px, py) = (x as f64 - 0.5, y as f64 - 0.5);
                let inside = coverage(px, px + 1.0, x0, x0 + side) * coverage(py, py + 1.0, y0, y0 + side);
                img.data[y * w + x] = (220.0 - 190.0 * inside).round() as u8;
            }
        }
        img
    }

    /// Dark axis-aligned rectangles `(x0, y0, x1, y1)` area-sampled on a light background, then blurred by a
    /// Gaussian of `sigma` pixels (the lens).
    fn blurred_rectangles(rects: &[(f64, f64, f64, f64)], sigma: f64) -> GrayImage {
        let (w, h) = (80usize, 80usize);
        let coverage = |a: f64, b: f64, lo: f64, hi: f64| (b.min(hi) - a.max(lo)).max(0.0);
        let mut level = vec![0.0f64; w * h];
        for y in 0..h {
            for x in 0..w {
                let (px, py) = (x as f64 - 0.5, y as f64 - 0.5);
                let dark: f64 = rects
                    .iter()
                    .map(|&(x0, y0, x1, y1)| coverage(px, px + 1.0, x0, x1) * coverage(py, py + 1.0, y0, y1))
                    .sum();
                level[y * w + x] = 220.0 - 190.0 * dark.min(1.0);
            }
        }
        let radius = (3.0 * sigma).ceil() as isize;
        let kernel: Vec<f64> =
            (-radius..=radius).map(|i| (-0.5 * (i as f64 / sigma).powi(2)).exp()).collect();
        let total: f64 = kernel.iter().sum();
        let blur = |src: &[f64], dx: isize, dy: isize| -> Vec<f64> {
            let mut out = vec![0.0; w * h];
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let mut acc = 0.0;
                    for (i, k) in (-radius..=radius).zip(&kernel) {
                        let (sx, sy) =
                            ((x + i * dx).clamp(0, w as isize - 1), (y + i * dy).clamp(0, h as isize - 1));
                        acc += k * src[sy as usize * w + sx as usize];
                    }
                    out[y as usize * w + x as usize] = acc / total;
                }
            }
            out
        };
        let blurred = blur(&blur(&level, 1, 0), 0, 1);
        let mut img = GrayImage::new(w, h);
        for (p, v) in img.data.iter_mut().zip(&blurred) {
            *p = v.round().clamp(0.0, 255.0) as u8;
        }
        img
    }

    #[test]
    fn a_print_just_beyond_the_margin_does_not_pull_the_edge() {
        // A marker (cells of 6 px) whose lower margin is half a cell wide before another print begins, as
        // where the target's wedges meet; the lens blurs by 0.6 px. A level window at a fixed distance
        // from the edge falls on that print.
        let (x0, y0, side) = (20.3, 14.7, 36.0);
        let gap = 3.0;
        let square = (x0, y0, x0 + side, y0 + side);
        let neighbour = (x0 - 4.0, y0 + side + gap, x0 + side + 4.0, y0 + side + gap + 12.0);
        let coarse = [
            Point2::new(x0 + 0.6, y0 + 0.5),
            Point2::new(x0 + side - 0.6, y0 + 0.7),
            Point2::new(x0 + side - 0.5, y0 + side - 0.6),
            Point2::new(x0 + 0.5, y0 + side - 0.5),
        ];
        let truth = [
            Point2::new(x0, y0),
            Point2::new(x0 + side, y0),
            Point2::new(x0 + side, y0 + side),
            Point2::new(x0, y0 + side),
        ];
        for rects in [vec![square], vec![square, neighbour]] {
            let img = blurred_rectangles(&rects, 0.6);
            let refined =
                Refiner::default().refine(&img.view(), &coarse, 6.0, None, &RefineConfig::default()).unwrap();
            for (got, want) in refined.corners.iter().zip(&truth) {
                assert!((got - want).norm() < 0.06, "{} rectangles: {got} vs {want}", rects.len());
            }
        }
    }

    #[test]
    fn finds_subpixel_corners_of_a_sharp_square() {
        let (x0, y0, side) = (20.3, 17.7, 36.0);
        let img = square_image(x0, y0, side);
        // Coarse corners off by up to a pixel, clockwise on the screen.
        let coarse = [
            Point2::new(x0 + 0.8, y0 + 0.6),
            Point2::new(x0 + side - 0.7, y0 + 0.9),
            Point2::new(x0 + side - 0.5, y0 + side - 0.8),
            Point2::new(x0 + 0.6, y0 + side - 0.6),
        ];
        let refined =
            Refiner::default().refine(&img.view(), &coarse, 6.0, None, &RefineConfig::default()).unwrap();
        let truth = [
            Point2::new(x0, y0),
            Point2::new(x0 + side, y0),
            Point2::new(x0 + side, y0 + side),
            Point2::new(x0, y0 + side),
        ];
        for (got, want) in refined.corners.iter().zip(&truth) {
            // Axis-aligned edges have a constant sub-pixel phase: up to 0.08 px of interpolation bias, and
            // 8-bit rounding.
            assert!((got - want).norm() < 0.12, "{got} vs {want}");
        }
    }
}
