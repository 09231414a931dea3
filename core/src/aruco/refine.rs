//! Subpixel corners from the marker's four outer edges.
//!
//! Along each edge (away from the corners) the grey profile across the edge is sampled; the edge point is
//! where it crosses the level halfway between the dark side (the marker's black border) and the light side
//! (the white margin), with both levels taken symmetrically about the current estimate and the estimate
//! re-centred once. For a symmetric blur this crossing is the true edge whatever the blur, where a corner
//! detector on the blurred corner is pulled inwards (OpenCV's SUBPIX is biased about 0.26 px towards the
//! marker centre). A line is fitted to each edge's points by total least squares with one round of outlier
//! rejection, and the corners are the intersections of adjacent lines. With a camera model the lines are
//! fitted in undistorted pixel coordinates (where edges are straight) and the corners distorted back.

use nalgebra::{Point2, Vector2};

use crate::camera::Camera;
use crate::image::GrayView;

/// Settings of the refinement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineConfig {
    /// Half-width of the profile across an edge, in cells of the marker (the black border is one cell).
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
        }
    }
}

/// Points per edge at most (enough for any marker; keeps the work bounded on huge ones).
const MAX_POINTS_PER_EDGE: usize = 200;
/// Profile samples at most.
const MAX_PROFILE: usize = 512;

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
    profile: Vec<f64>,
    residuals: Vec<f64>,
}

/// A line through `point` along unit `direction`.
#[derive(Clone, Copy, Debug)]
struct Line {
    point: Point2<f64>,
    direction: Vector2<f64>,
}

impl Refiner {
    /// Refines `quad` (clockwise on the screen, dark marker inside) of a marker with `cells` cells per side;
    /// `None` if an edge has too few usable points or a corner would move too far.
    pub fn refine(
        &mut self,
        image: &GrayView<'_>,
        quad: &[Point2<f64>; 4],
        cells: f64,
        camera: Option<&Camera>,
        config: &RefineConfig,
    ) -> Option<Refined> {
        let side = (0..4).map(|k| (quad[(k + 1) % 4] - quad[k]).norm()).sum::<f64>() / 4.0;
        let cell = side / cells;
        let half_width = (config.search_cells * cell)
            .clamp(config.min_search_px, config.max_search_px.max(config.min_search_px));
        let mut lines = [Line { point: Point2::origin(), direction: Vector2::x() }; 4];
        let mut squared = 0.0;
        let mut count = 0usize;
        for k in 0..4 {
            let (a, b) = (quad[k], quad[(k + 1) % 4]);
            let length = (b - a).norm();
            let direction = (b - a) / length;
            // Outward normal of a clockwise-on-screen polygon (y down).
            let normal = Vector2::new(direction.y, -direction.x);
            let n = ((length * (1.0 - 2.0 * config.end_margin)) as usize)
                .clamp(3, config.points_per_edge.clamp(3, MAX_POINTS_PER_EDGE));
            self.points.clear();
            for i in 0..n {
                let t = config.end_margin + (1.0 - 2.0 * config.end_margin) * (i as f64 + 0.5) / n as f64;
                let base = a + (b - a) * t;
                if let Some(offset) = self.edge_offset(image, base, normal, half_width, config) {
                    let p = base + normal * offset;
                    let p = match camera {
                        Some(c) => c.undistort_pixel(&p)?,
                        None => p,
                    };
                    self.points.push(p);
                }
            }
            if self.points.len() < 3.max(n / 3) {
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

    /// Offset along `normal` from `base` of the dark-to-light mid-level crossing: one profile across the
    /// edge, levels from its two ends, then levels again from windows placed symmetrically about the first
    /// crossing (so an off-centre start does not bias the mid-level), and the crossing of that level.
    fn edge_offset(
        &mut self,
        image: &GrayView<'_>,
        base: Point2<f64>,
        normal: Vector2<f64>,
        half_width: f64,
        config: &RefineConfig,
    ) -> Option<f64> {
        let step = config.step_px;
        let samples = ((2.0 * half_width / step) as usize + 1).min(MAX_PROFILE);
        let start = -half_width;
        self.profile.clear();
        for j in 0..samples {
            let p = base + normal * (start + j as f64 * step);
            self.profile.push(image.sample(p.x, p.y)?);
        }
        let profile = &self.profile;
        // (x + 0.5) truncated rounds the non-negative index without a libm call on baseline x86-64.
        let at = |s: f64| (((s - start) / step).max(0.0) + 0.5).min((samples - 1) as f64) as usize;
        let mean = |from: f64, to: f64| {
            let (a, b) = (at(from), at(to));
            profile[a..=b].iter().sum::<f64>() / (b - a + 1) as f64
        };
        let mut centre: f64 = 0.0;
        for _ in 0..2 {
            // Level windows [c - w, c - w/2] and [c + w/2, c + w], as wide as the profile allows.
            let w = half_width - centre.abs();
            if w < 2.0 * step {
                return None;
            }
            let (dark, light) = (mean(centre - w, centre - w / 2.0), mean(centre + w / 2.0, centre + w));
            if light - dark < config.min_contrast {
                return None;
            }
            let mid = 0.5 * (dark + light);
            // The upward crossing closest to the current centre.
            let mut best: Option<f64> = None;
            for j in 0..samples - 1 {
                let (v0, v1) = (profile[j], profile[j + 1]);
                if v0 < mid && v1 >= mid {
                    let s = start + (j as f64 + (mid - v0) / (v1 - v0)) * step;
                    if best.is_none_or(|b| (s - centre).abs() < (b - centre).abs()) {
                        best = Some(s);
                    }
                }
            }
            centre = best?;
        }
        // Area estimate on a window symmetric about the crossing: for a step blurred by any symmetric
        // kernel, the edge lies at b - integral over [a, b] of (I - dark) / (light - dark). Unlike the
        // mid-level crossing it does not depend on where the edge falls between pixels.
        let w = half_width - centre.abs();
        let (dark, light) = (mean(centre - w, centre - w / 2.0), mean(centre + w / 2.0, centre + w));
        let (a, b) = (at(centre - w), at(centre + w));
        if config.area_estimate && b > a && light - dark >= config.min_contrast {
            let level = |v: f64| ((v - dark) / (light - dark)).clamp(0.0, 1.0);
            let mut area = 0.0;
            for j in a..b {
                area += 0.5 * (level(profile[j]) + level(profile[j + 1])) * step;
            }
            let end = start + b as f64 * step;
            let estimate = end - area;
            if (estimate - centre).abs() <= 0.25 {
                return Some(estimate);
            }
        }
        Some(centre)
    }
}

/// Total-least-squares line through `points`, refitted once without points farther than 3 robust sigmas
/// (at least 0.1 px); the RMS distance of the points kept.
fn fit_line(points: &mut Vec<Point2<f64>>, residuals: &mut Vec<f64>) -> Option<(Line, f64)> {
    let mut line = tls(points)?;
    let distance = |p: &Point2<f64>, l: &Line| {
        let d = p - l.point;
        (d.x * l.direction.y - d.y * l.direction.x).abs()
    };
    residuals.clear();
    residuals.extend(points.iter().map(|p| distance(p, &line)));
    residuals.sort_unstable_by(f64::total_cmp);
    let sigma = 1.4826 * residuals[residuals.len() / 2];
    let limit = (3.0 * sigma).max(0.1);
    points.retain(|p| distance(p, &line) <= limit);
    if points.len() >= 3 {
        line = tls(points)?;
    }
    let rms = (points.iter().map(|p| distance(p, &line).powi(2)).sum::<f64>() / points.len() as f64).sqrt();
    Some((line, rms))
}

fn tls(points: &[Point2<f64>]) -> Option<Line> {
    let n = points.len() as f64;
    let mean = points.iter().fold(Vector2::zeros(), |acc, p| acc + p.coords) / n;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let d = p.coords - mean;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    // Principal direction of the 2 x 2 scatter matrix.
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let direction = Vector2::new(angle.cos(), angle.sin());
    (sxx + syy > 0.0).then_some(Line { point: Point2::from(mean), direction })
}

fn intersect(a: &Line, b: &Line) -> Option<Point2<f64>> {
    let det = a.direction.x * b.direction.y - a.direction.y * b.direction.x;
    if det.abs() < 1e-6 {
        return None;
    }
    let d = b.point - a.point;
    let t = (d.x * b.direction.y - d.y * b.direction.x) / det;
    Some(a.point + a.direction * t)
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
