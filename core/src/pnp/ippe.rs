//! Closed-form pose of a plane from a homography: infinitesimal plane-based pose estimation (IPPE,
//! Collins and Bartoli 2014), which gives the two poses a planar target is ambiguous between.
//!
//! With the plane's points `(a, b, 0)` mapped by the homography `H` to undistorted normalised image
//! coordinates, the image of the plane origin is `v = H(0, 0)` and the Jacobian of `H` there is `J`. For the
//! true pose `(R, t)`, `J = (1 / t_z) [I | -v] R[:, :2]`; rotating the viewing ray of `v` onto the optical
//! axis (`Rv`) turns this into `A = B^-1 J = R'_{2x2} / t_z` with `R' = Rv R`, so `1 / t_z` is the largest
//! singular value of `A`, the top-left 2 x 2 block of `R'` is `A t_z`, and the rest of `R'` follows from
//! orthonormality up to the sign of its third column's top: the two solutions. The translation is then
//! the least-squares one given the rotation.

use nalgebra::{Matrix2, Matrix3, Point2, Point3, Rotation3, Unit, Vector2, Vector3};

/// The two candidate `camera_from_plane` rotations and translations for points `plane_points` (on z = 0,
/// at least 4, not collinear) seen at undistorted normalised coordinates `image`; `None` if degenerate.
pub fn ippe(
    plane_points: &[Point2<f64>],
    image: &[Vector2<f64>],
) -> Option<[(Rotation3<f64>, Vector3<f64>); 2]> {
    let h = homography(plane_points, image)?;
    // Normalise so that h33 > 0 (the plane origin in front of the camera).
    let h = if h[(2, 2)] < 0.0 { -h } else { h };
    let w = h[(2, 2)];
    if w.abs() < 1e-12 {
        return None;
    }
    let v = Vector2::new(h[(0, 2)] / w, h[(1, 2)] / w);
    let j = Matrix2::new(
        h[(0, 0)] - h[(2, 0)] * v.x,
        h[(0, 1)] - h[(2, 1)] * v.x,
        h[(1, 0)] - h[(2, 0)] * v.y,
        h[(1, 1)] - h[(2, 1)] * v.y,
    ) / w;
    let ray = Vector3::new(v.x, v.y, 1.0).normalize();
    let rv = rotation_onto_z(&ray);
    let rvt = rv.transpose();
    // B = [I | -v] Rv^T[:, :2]
    let b = Matrix2::new(
        rvt[(0, 0)] - v.x * rvt[(2, 0)],
        rvt[(0, 1)] - v.x * rvt[(2, 1)],
        rvt[(1, 0)] - v.y * rvt[(2, 0)],
        rvt[(1, 1)] - v.y * rvt[(2, 1)],
    );
    let a = b.try_inverse()? * j;
    let gamma = largest_singular_value(&a);
    if gamma <= 0.0 {
        return None;
    }
    let r22 = a / gamma;
    let m = Matrix2::identity() - r22 * r22.transpose();
    let b1 = m[(0, 0)].max(0.0).sqrt();
    let b2 = if b1 > 1e-12 { m[(0, 1)] / b1 } else { m[(1, 1)].max(0.0).sqrt() };
    let solve = |sign: f64| -> Option<(Rotation3<f64>, Vector3<f64>)> {
        let row1 = Vector3::new(r22[(0, 0)], r22[(0, 1)], sign * b1);
        let row2 = Vector3::new(r22[(1, 0)], r22[(1, 1)], sign * b2);
        let row3 = row1.cross(&row2);
        let r_prime = Matrix3::from_rows(&[row1.transpose(), row2.transpose(), row3.transpose()]);
        // Re-orthonormalise against rounding.
        let rotation = Rotation3::from_matrix_eps(&(rvt * r_prime), 1e-12, 20, Rotation3::identity());
        let t = translation_given_rotation(&rotation, plane_points, image)?;
        Some((rotation, t))
    };
    Some([solve(1.0)?, solve(-1.0)?])
}

/// The rotation taking unit vector `ray` onto +z (Rodrigues).
fn rotation_onto_z(ray: &Vector3<f64>) -> Matrix3<f64> {
    let z = Vector3::z();
    let axis = ray.cross(&z);
    let sin = axis.norm();
    let cos = ray.dot(&z);
    if sin < 1e-12 {
        return Matrix3::identity();
    }
    *Rotation3::from_axis_angle(&Unit::new_normalize(axis), sin.atan2(cos)).matrix()
}

fn largest_singular_value(a: &Matrix2<f64>) -> f64 {
    let ata = a.transpose() * a;
    let trace = ata.trace();
    let det = ata.determinant();
    (0.5 * (trace + (trace * trace - 4.0 * det).max(0.0).sqrt())).max(0.0).sqrt()
}

/// Least-squares translation: for each point `x - u z = 0`, `y - v z = 0` with `(x, y, z) = R p + t`.
fn translation_given_rotation(
    r: &Rotation3<f64>,
    plane_points: &[Point2<f64>],
    image: &[Vector2<f64>],
) -> Option<Vector3<f64>> {
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for (p, uv) in plane_points.iter().zip(image) {
        let q = r * Point3::new(p.x, p.y, 0.0);
        for (row, rhs) in [
            (Vector3::new(1.0, 0.0, -uv.x), uv.x * q.z - q.x),
            (Vector3::new(0.0, 1.0, -uv.y), uv.y * q.z - q.y),
        ] {
            ata += row * row.transpose();
            atb += row * rhs;
        }
    }
    ata.try_inverse().map(|inv| inv * atb)
}

/// The homography from plane points to image points by the direct linear transform with Hartley's
/// normalisation (exact for 4 points, least squares for more).
pub fn homography(plane: &[Point2<f64>], image: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    let n = plane.len().min(image.len());
    if n < 4 {
        return None;
    }
    let normaliser = |points: &mut dyn Iterator<Item = Vector2<f64>>| -> Option<Matrix3<f64>> {
        let pts: Vec<Vector2<f64>> = points.collect();
        let mean = pts.iter().fold(Vector2::zeros(), |a, p| a + p) / pts.len() as f64;
        let spread = pts.iter().map(|p| (p - mean).norm()).sum::<f64>() / pts.len() as f64;
        (spread > 1e-15).then(|| {
            let s = std::f64::consts::SQRT_2 / spread;
            Matrix3::new(s, 0.0, -s * mean.x, 0.0, s, -s * mean.y, 0.0, 0.0, 1.0)
        })
    };
    let tp = normaliser(&mut plane.iter().map(|p| p.coords))?;
    let ti = normaliser(&mut image.iter().copied())?;
    let apply = |t: &Matrix3<f64>, p: Vector2<f64>| {
        let q = t * Vector3::new(p.x, p.y, 1.0);
        Vector2::new(q.x, q.y)
    };
    // A^T A of the 2n x 9 DLT system, accumulated directly (9 x 9).
    let mut ata = nalgebra::SMatrix::<f64, 9, 9>::zeros();
    for k in 0..n {
        let p = apply(&tp, plane[k].coords);
        let q = apply(&ti, image[k]);
        let r1 =
            nalgebra::SVector::<f64, 9>::from([-p.x, -p.y, -1.0, 0.0, 0.0, 0.0, q.x * p.x, q.x * p.y, q.x]);
        let r2 =
            nalgebra::SVector::<f64, 9>::from([0.0, 0.0, 0.0, -p.x, -p.y, -1.0, q.y * p.x, q.y * p.y, q.y]);
        ata += r1 * r1.transpose() + r2 * r2.transpose();
    }
    let eigen = ata.symmetric_eigen();
    let (smallest, _) = eigen
        .eigenvalues
        .iter()
        .enumerate()
        .fold((0, f64::INFINITY), |best, (i, &l)| if l < best.1 { (i, l) } else { best });
    let hv = eigen.eigenvectors.column(smallest);
    let hn = Matrix3::new(hv[0], hv[1], hv[2], hv[3], hv[4], hv[5], hv[6], hv[7], hv[8]);
    let h = ti.try_inverse()? * hn * tp;
    (h.iter().all(|v| v.is_finite())).then_some(h)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    #[test]
    fn one_of_the_two_solutions_is_the_true_pose() {
        let s = 0.05;
        let plane = [Point2::new(-s, s), Point2::new(s, s), Point2::new(s, -s), Point2::new(-s, -s)];
        let rotation = UnitQuaternion::from_euler_angles(0.4, -0.3, 1.1).to_rotation_matrix();
        let t = Vector3::new(0.05, -0.02, 0.8);
        let image: Vec<Vector2<f64>> = plane
            .iter()
            .map(|p| {
                let q = rotation * Point3::new(p.x, p.y, 0.0) + t;
                Vector2::new(q.x / q.z, q.y / q.z)
            })
            .collect();
        let candidates = ippe(&plane, &image).unwrap();
        let best = candidates
            .iter()
            .map(|(r, tt)| r.rotation_to(&rotation).angle() + (tt - t).norm())
            .fold(f64::INFINITY, f64::min);
        // Exact data: the true pose is recovered to the homography's precision (the DLT solves the
        // normal equations of its 9 x 9 system, which squares the condition: ~1e-8 here). It only
        // starts the Levenberg-Marquardt refinement.
        assert!(best < 1e-6, "{best}");
    }

    #[test]
    fn homography_maps_the_points() {
        let plane = [
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(1.0, 1.0),
            Point2::new(0.0, 1.0),
            Point2::new(0.3, 0.7),
        ];
        let h_true = Matrix3::new(1.2, 0.1, 0.3, -0.2, 0.9, 0.1, 0.05, -0.03, 1.0);
        let image: Vec<Vector2<f64>> = plane
            .iter()
            .map(|p| {
                let q = h_true * Vector3::new(p.x, p.y, 1.0);
                Vector2::new(q.x / q.z, q.y / q.z)
            })
            .collect();
        let h = homography(&plane, &image).unwrap();
        for (p, q) in plane.iter().zip(&image) {
            let r = h * Vector3::new(p.x, p.y, 1.0);
            assert!((Vector2::new(r.x / r.z, r.y / r.z) - q).norm() < 1e-10);
        }
    }
}
