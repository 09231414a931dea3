//! Edge lines: total least squares through an edge's points with one round of outlier rejection, their
//! intersections (the corners), and robust statistics of the profiles' levels.

use nalgebra::{Point2, Vector2};

use crate::stats::quantile_nearest_rank;

/// A line through `point` along unit `direction`.
#[derive(Clone, Copy, Debug)]
pub struct Line {
    /// A point on it.
    pub point: Point2<f64>,
    /// Its unit direction.
    pub direction: Vector2<f64>,
}

/// The lengths of a quad's sides, side `k` from corner `k` to corner `k + 1`.
pub fn side_lengths(quad: &[Point2<f64>; 4]) -> [f64; 4] {
    std::array::from_fn(|k| (quad[(k + 1) % 4] - quad[k]).norm())
}

/// Fewest points from which a level is read.
pub const MIN_LEVEL_POINTS: usize = 3;

/// The median of `values` (reordered), if there are at least [`MIN_LEVEL_POINTS`].
pub fn median(values: &mut [f64]) -> Option<f64> {
    (values.len() >= MIN_LEVEL_POINTS).then(|| quantile_nearest_rank(values, 0.5)).flatten()
}

/// Total-least-squares line through `points`, refitted once without points farther than 3 robust sigmas
/// (at least 0.1 px); the RMS distance of the points kept.
pub fn fit_line(points: &mut Vec<Point2<f64>>, residuals: &mut Vec<f64>) -> Option<(Line, f64)> {
    let mut line = tls(points)?;
    let distance = |p: &Point2<f64>, l: &Line| {
        let d = p - l.point;
        (d.x * l.direction.y - d.y * l.direction.x).abs()
    };
    residuals.clear();
    residuals.extend(points.iter().map(|p| distance(p, &line)));
    let middle = residuals.len() / 2;
    let sigma = 1.4826 * *residuals.select_nth_unstable_by(middle, f64::total_cmp).1;
    let limit = (3.0 * sigma).max(0.1);
    points.retain(|p| distance(p, &line) <= limit);
    if points.len() >= 3 {
        line = tls(points)?;
    }
    let rms = (points.iter().map(|p| distance(p, &line).powi(2)).sum::<f64>() / points.len() as f64).sqrt();
    Some((line, rms))
}

pub fn tls(points: &[Point2<f64>]) -> Option<Line> {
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

pub fn intersect(a: &Line, b: &Line) -> Option<Point2<f64>> {
    let det = a.direction.x * b.direction.y - a.direction.y * b.direction.x;
    if det.abs() < 1e-6 {
        return None;
    }
    let d = b.point - a.point;
    let t = (d.x * b.direction.y - d.y * b.direction.x) / det;
    Some(a.point + a.direction * t)
}
