//! Where a pose solve starts: the two closed-form (IPPE) poses of one detected marker.

use nalgebra::{Isometry3, Matrix3, Point2, Rotation3, Translation3, UnitQuaternion, Vector2};

use super::ippe;
use crate::aruco::Detection;
use crate::camera::Camera;
use crate::target::TargetMarker;

/// Shoelace area of a quad, pixels^2.
pub fn area(q: &[Point2<f64>; 4]) -> f64 {
    0.5 * (0..4).map(|k| q[k].x * q[(k + 1) % 4].y - q[(k + 1) % 4].x * q[k].y).sum::<f64>().abs()
}

/// The two IPPE poses of one detected marker, as `camera_from_target`.
pub fn closed_form_starts(
    camera: &Camera,
    marker: &TargetMarker,
    detection: &Detection,
) -> Option<[Isometry3<f64>; 2]> {
    let [tl, tr, _, _] = marker.corners_m;
    let centre = marker.centre();
    let e1 = (tr - tl).normalize();
    let normal = marker.normal();
    let e2 = normal.cross(&e1);
    // target_from_plane maps (a, b, 0) in the marker's plane frame into the target frame.
    let basis = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[e1, e2, normal]));
    let target_from_plane = Isometry3::from_parts(
        Translation3::from(centre.coords),
        UnitQuaternion::from_rotation_matrix(&basis),
    );
    let plane_points: Vec<Point2<f64>> = marker
        .corners_m
        .iter()
        .map(|p| {
            let q = target_from_plane.inverse() * p;
            Point2::new(q.x, q.y)
        })
        .collect();
    let image: Vec<Vector2<f64>> = detection
        .corners_px
        .iter()
        .map(|uv| camera.unproject(uv).map(|r| Vector2::new(r.x, r.y)))
        .collect::<Option<_>>()?;
    let solutions = ippe::ippe(&plane_points, &image)?;
    Some(solutions.map(|(r, t)| {
        let camera_from_plane =
            Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&r));
        camera_from_plane * target_from_plane.inverse()
    }))
}
