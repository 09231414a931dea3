//! Quadrilaterals from contours.
//!
//! For a convex quadrilateral the point of the contour farthest from any interior point is a corner; the
//! corner farthest from it is the opposite one, and the points farthest on either side of their diagonal
//! are the other two. This needs no polygon simplification parameter and is linear in the contour. A line
//! is then fitted to the middle of each side's run of contour points (near a corner, blur rounds the
//! contour off and pulls the tip inwards), every middle point must lie near its line, and the corners are
//! the intersections of adjacent lines.

use nalgebra::{Point2, Vector2};

/// Settings of the quad fit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QuadConfig {
    /// Shortest accepted side, pixels.
    pub min_side_px: f64,
    /// Largest distance of a contour point from its side's line, as a fraction of the quad's perimeter
    /// (short sides of foreshortened markers are only a few pixels long)...
    pub max_deviation_rate: f64,
    /// ... but never less than this, pixels (pixelised edges of small markers).
    pub min_deviation_px: f64,
    /// Fraction of each side at both ends left out of its line.
    pub corner_skip_rate: f64,
}

impl Default for QuadConfig {
    fn default() -> Self {
        Self { min_side_px: 5.0, max_deviation_rate: 0.02, min_deviation_px: 1.5, corner_skip_rate: 0.2 }
    }
}

/// A line through `point` along unit `direction`.
type Line = (Vector2<f64>, Vector2<f64>);

/// The four corners of `contour` (pixel coordinates of a closed, clockwise-on-screen contour), clockwise on
/// the screen (y down), or `None` if the contour is not a convex quadrilateral. `scratch` is reused
/// between calls.
pub fn fit_quad(
    contour: &[(u32, u32)],
    config: &QuadConfig,
    scratch: &mut Vec<Vector2<f64>>,
) -> Option<[Point2<f64>; 4]> {
    let n = contour.len();
    if n < 8 {
        return None;
    }
    scratch.clear();
    scratch.extend(contour.iter().map(|&(x, y)| Vector2::new(f64::from(x), f64::from(y))));
    let points: &[Vector2<f64>] = scratch;
    let p = |i: usize| points[i];
    let centroid = points.iter().fold(Vector2::zeros(), |acc, q| acc + q) / n as f64;
    // The last of equally far points, as `Iterator::max_by` would pick.
    let farthest_from = |q: Vector2<f64>| {
        let (mut best, mut index) = (f64::NEG_INFINITY, 0);
        for (i, point) in points.iter().enumerate() {
            let d = (point - q).norm_squared();
            if d >= best {
                (best, index) = (d, i);
            }
        }
        index
    };
    let i0 = farthest_from(centroid);
    let i2 = farthest_from(p(i0));
    let diagonal = p(i2) - p(i0);
    let side = |i: usize| {
        let d = p(i) - p(i0);
        diagonal.x * d.y - diagonal.y * d.x
    };
    // The farthest on the positive side (the last of equals) and on the negative side (the first of equals),
    // as `max_by` and `min_by` pick; where either is zero the contour is rejected below, whichever it is.
    let (mut i1, mut i3) = (0, 0);
    let (mut most, mut least) = (f64::NEG_INFINITY, f64::INFINITY);
    for i in 0..n {
        let s = side(i);
        if s >= most {
            (most, i1) = (s, i);
        }
        if s < least {
            (least, i3) = (s, i);
        }
    }
    if side(i1) <= 0.0 || side(i3) >= 0.0 {
        return None; // degenerate: all points on one side of the diagonal
    }
    // Contour order of the four corners.
    let mut corners = [i0, i1, i2, i3];
    corners.sort_unstable();
    if corners.windows(2).any(|w| w[0] == w[1]) {
        return None;
    }
    let perimeter: f64 = (0..4).map(|k| (p(corners[(k + 1) % 4]) - p(corners[k])).norm()).sum();
    let tolerance = (config.max_deviation_rate * perimeter).max(config.min_deviation_px);
    let mut lines: [Line; 4] = [(Vector2::zeros(), Vector2::x()); 4];
    for k in 0..4 {
        let (start, end) = (corners[k], corners[(k + 1) % 4]);
        let (pa, pb) = (p(start), p(end));
        let length = (pb - pa).norm();
        if length < config.min_side_px {
            return None;
        }
        let direction = (pb - pa) / length;
        let skip = (config.corner_skip_rate * length).max(1.0);
        // The middle of the side's run of points (the run may wrap around the contour's start).
        let run = (end + n - start) % n;
        let (first, second) = if start + run <= n {
            (&points[start..start + run], &points[..0])
        } else {
            (&points[start..], &points[..start + run - n])
        };
        let middle = |q: &Vector2<f64>| {
            let along = (q - pa).dot(&direction);
            along > skip && along < length - skip
        };
        let parts = [first, second];
        let line = total_least_squares(&parts, middle)?;
        let normal = Vector2::new(-line.1.y, line.1.x);
        let off_line = |q: &Vector2<f64>| middle(q) && (q - line.0).dot(&normal).abs() > tolerance;
        if parts.iter().any(|part| part.iter().any(off_line)) {
            return None;
        }
        lines[k] = line;
    }
    let mut quad = [Point2::origin(); 4];
    for k in 0..4 {
        let corner = intersect(&lines[(k + 3) % 4], &lines[k])?;
        // The intersection must stay near the contour's corner, else a side was not a line.
        if (corner - p(corners[k])).norm() > 0.1 * perimeter + 2.0 {
            return None;
        }
        quad[k] = Point2::from(corner);
    }
    // Convex, clockwise on the screen: every turn has the same (positive, y down) orientation.
    for k in 0..4 {
        let (u, v, w) = (quad[k], quad[(k + 1) % 4], quad[(k + 2) % 4]);
        let cross = (v - u).x * (w - v).y - (v - u).y * (w - v).x;
        if cross <= 0.0 {
            return None;
        }
    }
    Some(quad)
}

/// The total-least-squares line through the points of `parts` (in order) that `keep` keeps (at least two
/// distinct ones). Plain loops over the parts: a chained, filtered iterator was not inlined.
fn total_least_squares(parts: &[&[Vector2<f64>]], keep: impl Fn(&Vector2<f64>) -> bool) -> Option<Line> {
    let (mut count, mut sum) = (0usize, Vector2::zeros());
    for part in parts {
        for q in part.iter().filter(|q| keep(q)) {
            count += 1;
            sum += q;
        }
    }
    if count < 2 {
        return None;
    }
    let mean = sum / count as f64;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for part in parts {
        for q in part.iter().filter(|q| keep(q)) {
            let d = q - mean;
            sxx += d.x * d.x;
            sxy += d.x * d.y;
            syy += d.y * d.y;
        }
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    (sxx + syy > 0.0).then(|| (mean, Vector2::new(angle.cos(), angle.sin())))
}

fn intersect(a: &Line, b: &Line) -> Option<Vector2<f64>> {
    let det = a.1.x * b.1.y - a.1.y * b.1.x;
    if det.abs() < 1e-6 {
        return None;
    }
    let d = b.0 - a.0;
    let t = (d.x * b.1.y - d.y * b.1.x) / det;
    Some(a.0 + a.1 * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pixel boundary of an axis-aligned filled rectangle, clockwise from the top-left pixel.
    fn rectangle(x0: u32, y0: u32, x1: u32, y1: u32) -> Vec<(u32, u32)> {
        let mut c = Vec::new();
        c.extend((x0..=x1).map(|x| (x, y0)));
        c.extend((y0 + 1..=y1).map(|y| (x1, y)));
        c.extend((x0..x1).rev().map(|x| (x, y1)));
        c.extend((y0 + 1..y1).rev().map(|y| (x0, y)));
        c
    }

    #[test]
    fn finds_the_corners_of_a_rectangle_in_clockwise_order() {
        let quad = fit_quad(&rectangle(10, 20, 40, 35), &QuadConfig::default(), &mut Vec::new()).unwrap();
        let expected = [(10.0, 20.0), (40.0, 20.0), (40.0, 35.0), (10.0, 35.0)];
        for (got, want) in quad.iter().zip(expected) {
            assert!((got.x - want.0).abs() < 1e-9 && (got.y - want.1).abs() < 1e-9, "{got}");
        }
    }

    #[test]
    fn rounded_corners_do_not_pull_the_corners_in() {
        // A rectangle whose four corner pixels are missing (a blurred, thresholded corner).
        let c: Vec<(u32, u32)> = rectangle(10, 10, 50, 40)
            .into_iter()
            .filter(|&(x, y)| !((x == 10 || x == 50) && (y == 10 || y == 40)))
            .collect();
        let quad = fit_quad(&c, &QuadConfig::default(), &mut Vec::new()).unwrap();
        // The contour now starts after the missing top-left pixel: the first corner is the top-right one.
        let expected = [(50.0, 10.0), (50.0, 40.0), (10.0, 40.0), (10.0, 10.0)];
        for (got, want) in quad.iter().zip(expected) {
            assert!((got.x - want.0).abs() < 1e-9 && (got.y - want.1).abs() < 1e-9, "{got}");
        }
    }

    #[test]
    fn rejects_small_and_non_quadrilateral_contours() {
        assert!(fit_quad(&rectangle(0, 0, 3, 3), &QuadConfig::default(), &mut Vec::new()).is_none());
        // An L shape: the extreme points make a quad the contour does not follow.
        let mut l = Vec::new();
        l.extend((0..=30).map(|x| (x, 0)));
        l.extend((1..=10).map(|y| (30, y)));
        l.extend((10..30).rev().map(|x| (x, 10)));
        l.extend((11..=30).map(|y| (10, y)));
        l.extend((0..10).rev().map(|x| (x, 30)));
        l.extend((1..30).rev().map(|y| (0, y)));
        assert!(fit_quad(&l, &QuadConfig::default(), &mut Vec::new()).is_none());
    }
}
