//! Which detections a view makes unreliable, judged from the CAD target posed by the tracker: a marker
//! seen too far off its normal, or with another marker's print too near its outline in the image (the
//! quiet zone a detector needs to place the border; on the five-face target the wedges' markers meet their
//! neighbours' across a corner with a fraction of a cell between, and such detections are off the same way
//! in every view).

use nalgebra::{Isometry3, Point3, Vector2};

use super::RefineConfig;
use crate::camera::Camera;
use crate::target::Target;

/// The markers of a target as one view sees them: each marker's outline in the image and its view angle,
/// with the CAD corners posed by the tracker.
pub struct MarkerViews {
    /// Per marker: the projected corners (if all are in front of the camera) and the cosine of the angle
    /// between its normal and the direction to the camera.
    markers: Vec<(Option<[Vector2<f64>; 4]>, f64)>,
}

impl MarkerViews {
    /// The markers of `target` as a camera at `camera_from_target` sees them.
    pub fn new(camera: &Camera, target: &Target, camera_from_target: &Isometry3<f64>) -> Self {
        let eye = camera_from_target.inverse() * Point3::origin();
        let markers = target
            .markers
            .iter()
            .map(|m| {
                let to_eye = eye - m.centre();
                let cos = m.normal().dot(&to_eye) / to_eye.norm().max(f64::MIN_POSITIVE);
                let mut outline = [Vector2::zeros(); 4];
                let mut whole = cos > 0.0;
                for (q, c) in outline.iter_mut().zip(&m.corners_m) {
                    match camera.project(&(camera_from_target * c)) {
                        Some(p) => *q = p.coords,
                        None => whole = false,
                    }
                }
                (whole.then_some(outline), cos)
            })
            .collect();
        Self { markers }
    }

    /// Whether marker `i`'s detection can be trusted in this view: seen within the view-angle bound, and no
    /// other marker that faces the camera within `min_gap_cells` of its outline in the image.
    pub fn usable(&self, i: usize, config: &RefineConfig) -> bool {
        let (Some(outline), cos) = self.markers[i] else { return false };
        if cos < config.max_view_angle_deg.to_radians().cos() {
            return false;
        }
        if config.min_gap_cells <= 0.0 {
            return true;
        }
        let side = (0..4).map(|k| (outline[(k + 1) % 4] - outline[k]).norm()).sum::<f64>() / 4.0;
        let gap = config.min_gap_cells * side / 6.0;
        self.markers.iter().enumerate().all(|(j, (other, _))| {
            j == i || other.as_ref().is_none_or(|other| quad_gap(&outline, other) >= gap)
        })
    }
}

/// The distance between two convex quadrilaterals in the plane (0 where they overlap).
pub fn quad_gap(a: &[Vector2<f64>; 4], b: &[Vector2<f64>; 4]) -> f64 {
    let inside = |p: &Vector2<f64>, q: &[Vector2<f64>; 4]| {
        let sides: Vec<f64> = (0..4).map(|k| (q[(k + 1) % 4] - q[k]).perp(&(p - q[k]))).collect();
        sides.iter().all(|&s| s >= 0.0) || sides.iter().all(|&s| s <= 0.0)
    };
    if a.iter().any(|p| inside(p, b)) || b.iter().any(|p| inside(p, a)) {
        return 0.0;
    }
    let to_segment = |p: &Vector2<f64>, s: &Vector2<f64>, e: &Vector2<f64>| {
        let d = e - s;
        let t = ((p - s).dot(&d) / d.norm_squared().max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
        (p - (s + t * d)).norm()
    };
    let mut gap = f64::INFINITY;
    for (x, y) in [(a, b), (b, a)] {
        for p in x {
            for k in 0..4 {
                gap = gap.min(to_segment(p, &y[k], &y[(k + 1) % 4]));
            }
        }
    }
    gap
}
