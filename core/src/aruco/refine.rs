//! Subpixel corners from the marker's four outer edges.
//!
//! Along each edge (away from the corners) the grey profile across the edge is sampled, as wide as a
//! fraction of the cell across that edge (on an oblique marker the border is narrower across some edges than
//! along others). In each profile the dark-to-light rise is followed from its steepest part down to its
//! trough and up to its peak. The edge point is where the profile crosses the level halfway between the
//! dark side (the marker's black border) and the light side (the white margin), refined by the area under
//! the profile within the rise; for a symmetric blur that is the true edge whatever the blur, where a corner
//! detector on the blurred corner is pulled inwards (OpenCV's SUBPIX is biased about 0.26 px towards the
//! marker centre).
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
    /// Refine again from the refined corners where they moved by more than [`REPEAT_ABOVE_PX`]: on the
    /// shared marker cases the corner RMS falls from 0.133 to 0.113 px (blurred) and 0.045 to 0.043 px
    /// (sharp) for about a third more detection time; needed by marginal markers, whose border is hardly
    /// wider than the coarse quad is off.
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
    residuals: Vec<f64>,
}

/// A line through `point` along unit `direction`.
#[derive(Clone, Copy, Debug)]
struct Line {
    point: Point2<f64>,
    direction: Vector2<f64>,
}

/// One edge point of the first pass: its profile (in `Refiner::profiles` from `offset`), where it rises
/// most steeply, and the dark and light levels at the ends of the rise.
#[derive(Clone, Copy, Debug)]
struct EdgePoint {
    edge: usize,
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
                k,
                (quad[k], quad[(k + 1) % 4]),
                normals[k],
                half_widths[k],
                counts[k],
                config,
            );
        }
        let levels = self.levels()?;
        let mut lines = [Line { point: Point2::origin(), direction: Vector2::x() }; 4];
        let mut squared = 0.0;
        let mut count = 0usize;
        for k in 0..4 {
            self.points.clear();
            for i in 0..self.edge_points.len() {
                let point = self.edge_points[i];
                if point.edge != k {
                    continue;
                }
                let (dark, light) = levels[k];
                if let Some(offset) = self.edge_offset(&point, half_widths[k], dark, light, config) {
                    let p = point.base + normals[k] * offset;
                    let p = match camera {
                        Some(c) => c.undistort_pixel(&p)?,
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

    /// First pass over an edge: `n` profiles across it, each with its steepest dark-to-light rise and the
    /// extent of that rise (the profile climbs from the trough to the peak, dips of less than
    /// [`PLATEAU_TOLERANCE`] aside). A neighbouring marker's print just beyond the white margin, or a white
    /// data cell just inside a narrow border, ends the rise early instead of pulling a level window.
    #[allow(clippy::too_many_arguments, reason = "one edge of the marker being refined")]
    fn scan_edge(
        &mut self,
        image: &GrayView<'_>,
        edge: usize,
        (a, b): (Point2<f64>, Point2<f64>),
        normal: Vector2<f64>,
        half_width: f64,
        n: usize,
        config: &RefineConfig,
    ) {
        let step = config.step_px;
        let samples = ((2.0 * half_width / step) as usize + 1).min(MAX_PROFILE);
        'points: for i in 0..n {
            let t = config.end_margin + (1.0 - 2.0 * config.end_margin) * (i as f64 + 0.5) / n as f64;
            let base = a + (b - a) * t;
            let offset = self.profiles.len();
            for j in 0..samples {
                let p = base + normal * (j as f64 * step - half_width);
                match image.sample(p.x, p.y) {
                    Some(v) => self.profiles.push(v),
                    None => {
                        self.profiles.truncate(offset);
                        continue 'points;
                    }
                }
            }
            let profile = &self.profiles[offset..];
            // The steepest rise, in the inner part of the profile (the coarse quad is within a pixel or so
            // of the edge; farther out lie other edges).
            let reach = ((0.75 * half_width / step) as usize).max(1);
            let centre = samples / 2;
            let (lo, hi) = (centre.saturating_sub(reach), (centre + reach).min(samples - 1));
            let mut rise = lo;
            for j in lo..hi {
                if profile[j + 1] - profile[j] > profile[rise + 1] - profile[rise] {
                    rise = j;
                }
            }
            if profile[rise + 1] <= profile[rise] {
                continue;
            }
            let mut peak = rise + 1;
            let mut j = peak;
            while j + 1 < samples && profile[j + 1] >= profile[peak] - PLATEAU_TOLERANCE {
                j += 1;
                if profile[j] > profile[peak] {
                    peak = j;
                }
            }
            let open_light = j + 1 == samples;
            let mut trough = rise;
            let mut j = trough;
            while j > 0 && profile[j - 1] <= profile[trough] + PLATEAU_TOLERANCE {
                j -= 1;
                if profile[j] < profile[trough] {
                    trough = j;
                }
            }
            let open_dark = j == 0;
            if profile[peak] - profile[trough] < config.min_contrast {
                continue;
            }
            self.edge_points.push(EdgePoint {
                edge,
                base,
                offset,
                rise,
                trough,
                peak,
                open_dark,
                open_light,
            });
        }
    }

    /// Each edge's dark and light levels. A level is read where the profile shows it: from the points whose
    /// profile stays at its trough (peak) to the profile's end, the median of this edge's if it has a few,
    /// else of the marker's (where one edge is crowded all along, e.g. a wedge meeting the next face, or a
    /// narrow border has white cells behind it); with no such points, the lower (upper) quartile of the
    /// marker's troughs (peaks).
    fn levels(&mut self) -> Option<[(f64, f64); 4]> {
        if self.edge_points.is_empty() {
            return None;
        }
        let mut levels = [(0.0, 0.0); 4];
        for (dark_side, quantile) in [(true, 0.25), (false, 0.75)] {
            let value = |p: &EdgePoint| self.profiles[p.offset + if dark_side { p.trough } else { p.peak }];
            let open = |p: &EdgePoint| if dark_side { p.open_dark } else { p.open_light };
            self.residuals.clear();
            self.residuals.extend(self.edge_points.iter().filter(|p| open(p)).map(value));
            let marker_open = median(&mut self.residuals);
            self.residuals.clear();
            self.residuals.extend(self.edge_points.iter().map(value));
            let marker_any = quantile_of(&mut self.residuals, quantile);
            for (k, level) in levels.iter_mut().enumerate() {
                self.residuals.clear();
                self.residuals.extend(self.edge_points.iter().filter(|p| p.edge == k && open(p)).map(value));
                let edge_open = median(&mut self.residuals);
                let chosen = edge_open.or(marker_open).or(marker_any)?;
                if dark_side {
                    level.0 = chosen;
                } else {
                    level.1 = chosen;
                }
            }
        }
        Some(levels)
    }

    /// Offset along the normal of an edge point: the crossing of the edge's mid-level within the point's
    /// rise, refined by the area under the profile on a window symmetric about it that stays within the
    /// rise (for a step blurred by any symmetric kernel the edge lies at b minus the integral over [a, b] of
    /// (I - dark) / (light - dark), whatever the edge's phase between pixels).
    fn edge_offset(
        &self,
        point: &EdgePoint,
        half_width: f64,
        dark: f64,
        light: f64,
        config: &RefineConfig,
    ) -> Option<f64> {
        let step = config.step_px;
        let start = -half_width;
        let samples = ((2.0 * half_width / step) as usize + 1).min(MAX_PROFILE);
        let profile = &self.profiles[point.offset..point.offset + samples];
        let mid = 0.5 * (dark + light);
        // The upward crossing within the rise closest to its steepest part.
        let mut best: Option<f64> = None;
        for j in point.trough..point.peak {
            let (v0, v1) = (profile[j], profile[j + 1]);
            if v0 < mid && v1 >= mid {
                let s = j as f64 + (mid - v0) / (v1 - v0);
                if best.is_none_or(|b| (s - point.rise as f64).abs() < (b - point.rise as f64).abs()) {
                    best = Some(s);
                }
            }
        }
        let crossing = best?;
        let centre = start + crossing * step;
        if !config.area_estimate {
            return Some(centre);
        }
        let w = (crossing - point.trough as f64).min(point.peak as f64 - crossing);
        // (x + 0.5) truncated rounds the non-negative index without a libm call on baseline x86-64.
        let (a, b) = ((crossing - w + 0.5) as usize, ((crossing + w + 0.5) as usize).min(samples - 1));
        if b < a + 2 {
            return Some(centre);
        }
        let level = |v: f64| ((v - dark) / (light - dark)).clamp(0.0, 1.0);
        let mut area = 0.0;
        for j in a..b {
            area += 0.5 * (level(profile[j]) + level(profile[j + 1])) * step;
        }
        let estimate = start + b as f64 * step - area;
        Some(if (estimate - centre).abs() <= 0.25 { estimate } else { centre })
    }
}

/// The lengths of a quad's sides, side `k` from corner `k` to corner `k + 1`.
fn side_lengths(quad: &[Point2<f64>; 4]) -> [f64; 4] {
    std::array::from_fn(|k| (quad[(k + 1) % 4] - quad[k]).norm())
}

/// Fewest points from which a level is read.
const MIN_LEVEL_POINTS: usize = 3;

/// The median of `values` (reordered), if there are at least [`MIN_LEVEL_POINTS`].
fn median(values: &mut [f64]) -> Option<f64> {
    (values.len() >= MIN_LEVEL_POINTS).then(|| quantile_of(values, 0.5)).flatten()
}

/// The `q` quantile (nearest rank) of `values` (reordered); `None` if empty.
fn quantile_of(values: &mut [f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_unstable_by(f64::total_cmp);
    Some(values[((values.len() - 1) as f64 * q + 0.5) as usize])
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
