//! The one camera model of millpose: pinhole with skew and Brown-Conrady distortion, OpenCV's conventions.
//!
//! Frames: the camera frame has x to the right, y down, z forward (along the optical axis). A point
//! `point_in_camera = (X, Y, Z)` with `Z > 0` projects as
//! ```text
//! x = X / Z, y = Y / Z                              normalised coordinates
//! r2 = x^2 + y^2
//! radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
//! xd = x radial + 2 p1 x y + p2 (r2 + 2 x^2)        distorted normalised coordinates
//! yd = y radial + p1 (r2 + 2 y^2) + 2 p2 x y
//! u = fx xd + skew yd + cx, v = fy yd + cy          pixels
//! ```
//! exactly OpenCV's model (skew is the camera matrix's `K[0][1]`); pixel centres are at integer coordinates,
//! so the centre of a 640 x 480 image is (319.5, 239.5). Focal lengths and principal point are in pixels.

mod file;
mod validate;

use nalgebra::{Matrix2, Matrix2x3, Point2, Point3, Vector2, Vector3};

pub use file::CameraFile;

/// Brown-Conrady distortion coefficients, OpenCV's order and meaning.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Distortion {
    /// Radial, r^2.
    pub k1: f64,
    /// Radial, r^4.
    pub k2: f64,
    /// Tangential.
    pub p1: f64,
    /// Tangential.
    pub p2: f64,
    /// Radial, r^6.
    pub k3: f64,
}

impl Distortion {
    /// As `[k1, k2, p1, p2, k3]`.
    pub fn to_array(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// From `[k1, k2, p1, p2, k3]`.
    pub fn from_array(d: [f64; 5]) -> Self {
        Self { k1: d[0], k2: d[1], p1: d[2], p2: d[3], k3: d[4] }
    }

    /// Whether all coefficients are zero.
    pub fn is_zero(&self) -> bool {
        self.to_array().iter().all(|c| *c == 0.0)
    }

    /// Distorted normalised coordinates of `p` and the Jacobian `d distorted / d p`.
    #[inline]
    pub fn apply_with_jacobian(&self, p: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let d_radial_d_r2 = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3);
        let xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        // d r2 / dx = 2x, d r2 / dy = 2y.
        let dxd_dx = radial + x * d_radial_d_r2 * 2.0 * x + 2.0 * self.p1 * y + self.p2 * 6.0 * x;
        let dxd_dy = x * d_radial_d_r2 * 2.0 * y + 2.0 * self.p1 * x + self.p2 * 2.0 * y;
        let dyd_dx = y * d_radial_d_r2 * 2.0 * x + self.p1 * 2.0 * x + 2.0 * self.p2 * y;
        let dyd_dy = radial + y * d_radial_d_r2 * 2.0 * y + self.p1 * 6.0 * y + 2.0 * self.p2 * x;
        (Vector2::new(xd, yd), Matrix2::new(dxd_dx, dxd_dy, dyd_dx, dyd_dy))
    }

    /// Distorted normalised coordinates of `p`.
    pub fn apply(&self, p: &Vector2<f64>) -> Vector2<f64> {
        if self.is_zero() {
            return *p;
        }
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        Vector2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// The undistorted normalised coordinates whose distortion is `distorted`, by Newton's method from
    /// `distorted` itself; `None` if it does not converge (far outside the calibrated field).
    pub fn remove(&self, distorted: &Vector2<f64>) -> Option<Vector2<f64>> {
        self.remove_from(distorted, distorted)
    }

    /// [`remove`](Self::remove) by Newton's method from `start` (a nearby point's undistorted coordinates
    /// shifted by the same step: one or two iterations fewer).
    pub fn remove_from(&self, distorted: &Vector2<f64>, start: &Vector2<f64>) -> Option<Vector2<f64>> {
        if self.is_zero() {
            return Some(*distorted);
        }
        let mut p = *start;
        for _ in 0..UNDISTORT_ITERATIONS {
            let (d, j) = self.apply_with_jacobian(&p);
            let step = j.try_inverse()? * (distorted - d);
            p += step;
            if step.norm_squared() < UNDISTORT_TOLERANCE * UNDISTORT_TOLERANCE {
                return Some(p);
            }
        }
        None
    }
}

/// Newton iterations of [`Distortion::remove`] (it converges in 3-5 on calibrated lenses).
const UNDISTORT_ITERATIONS: usize = 20;
/// Step size (normalised units, about 1e-9 px at f = 1000 px) at which undistortion has converged.
const UNDISTORT_TOLERANCE: f64 = 1e-12;

/// A calibrated camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Skew (`K[0][1]`), pixels.
    pub skew: f64,
    /// Lens distortion.
    pub distortion: Distortion,
}

impl Camera {
    /// A camera without distortion or skew.
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self { width, height, fx, fy, cx, cy, skew: 0.0, distortion: Distortion::default() }
    }

    /// Pixel of distorted normalised coordinates.
    pub fn pixel_from_distorted(&self, d: &Vector2<f64>) -> Point2<f64> {
        Point2::new(self.fx * d.x + self.skew * d.y + self.cx, self.fy * d.y + self.cy)
    }

    /// Distorted normalised coordinates of a pixel.
    pub fn distorted_from_pixel(&self, uv: &Point2<f64>) -> Vector2<f64> {
        let y = (uv.y - self.cy) / self.fy;
        Vector2::new((uv.x - self.cx - self.skew * y) / self.fx, y)
    }

    /// Pixel of a point in the camera frame; `None` behind the camera (`Z <= 0`).
    pub fn project(&self, point_in_camera: &Point3<f64>) -> Option<Point2<f64>> {
        (point_in_camera.z > 0.0).then(|| {
            let n =
                Vector2::new(point_in_camera.x / point_in_camera.z, point_in_camera.y / point_in_camera.z);
            self.pixel_from_distorted(&self.distortion.apply(&n))
        })
    }

    /// Pixel of a point in the camera frame and `d pixel / d point_in_camera`; `None` if `Z <= 0`.
    ///
    /// With `M = K2 D` (`K2 = [fx skew; 0 fy]`, `D` the distortion's Jacobian) and `n = (X/Z, Y/Z)`, each
    /// row of the result is `[m0 / Z, m1 / Z, -(m0 nx + m1 ny) / Z]`, written out (this is the inner loop
    /// of every pose solve).
    #[inline]
    pub fn project_with_jacobian(&self, p: &Point3<f64>) -> Option<(Point2<f64>, Matrix2x3<f64>)> {
        if p.z <= 0.0 {
            return None;
        }
        let inv_z = 1.0 / p.z;
        let n = Vector2::new(p.x * inv_z, p.y * inv_z);
        let (d, j) = if self.distortion.is_zero() {
            (n, Matrix2::identity())
        } else {
            self.distortion.apply_with_jacobian(&n)
        };
        let m00 = self.fx * j[(0, 0)] + self.skew * j[(1, 0)];
        let m01 = self.fx * j[(0, 1)] + self.skew * j[(1, 1)];
        let m10 = self.fy * j[(1, 0)];
        let m11 = self.fy * j[(1, 1)];
        let jacobian = Matrix2x3::new(
            m00 * inv_z,
            m01 * inv_z,
            -(m00 * n.x + m01 * n.y) * inv_z,
            m10 * inv_z,
            m11 * inv_z,
            -(m10 * n.x + m11 * n.y) * inv_z,
        );
        Some((self.pixel_from_distorted(&d), jacobian))
    }

    /// The undistorted normalised coordinates (a ray `(x, y, 1)`) of a pixel; `None` where undistortion
    /// does not converge.
    pub fn unproject(&self, uv: &Point2<f64>) -> Option<Vector3<f64>> {
        let n = self.distortion.remove(&self.distorted_from_pixel(uv))?;
        Some(Vector3::new(n.x, n.y, 1.0))
    }

    /// The pixel where an undistorted normalised point lands.
    pub fn distort_normalised(&self, n: &Vector2<f64>) -> Point2<f64> {
        self.pixel_from_distorted(&self.distortion.apply(n))
    }

    /// The ideal (distortion-free) pixel of a distorted pixel: what a pinhole camera with the same
    /// intrinsics would see. `None` where undistortion does not converge.
    pub fn undistort_pixel(&self, uv: &Point2<f64>) -> Option<Point2<f64>> {
        let n = self.unproject(uv)?;
        Some(Point2::new(self.fx * n.x + self.skew * n.y + self.cx, self.fy * n.y + self.cy))
    }

    /// [`undistort_pixel`](Self::undistort_pixel) from a guess of the ideal pixel (e.g. `uv` moved by a
    /// neighbouring pixel's correction): the same point to within the iteration's tolerance, sooner.
    pub fn undistort_pixel_from(&self, uv: &Point2<f64>, guess: &Point2<f64>) -> Option<Point2<f64>> {
        let start = self.distorted_from_pixel(guess);
        let n = self.distortion.remove_from(&self.distorted_from_pixel(uv), &start)?;
        Some(Point2::new(self.fx * n.x + self.skew * n.y + self.cx, self.fy * n.y + self.cy))
    }

    /// The distorted pixel of an ideal (distortion-free) pixel: the inverse of
    /// [`undistort_pixel`](Self::undistort_pixel).
    pub fn distort_pixel(&self, ideal: &Point2<f64>) -> Point2<f64> {
        self.distort_normalised(&self.distorted_from_pixel(ideal))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn camera() -> Camera {
        Camera {
            width: 640,
            height: 480,
            fx: 1100.0,
            fy: 1090.0,
            cx: 319.5,
            cy: 239.5,
            skew: 0.7,
            distortion: Distortion { k1: -0.21, k2: 0.13, p1: 0.0012, p2: -0.0007, k3: -0.02 },
        }
    }

    #[test]
    fn principal_point_is_the_pixel_of_the_axis() {
        let c = camera();
        let uv = c.project(&Point3::new(0.0, 0.0, 2.0)).unwrap();
        assert_eq!((uv.x, uv.y), (319.5, 239.5));
        assert!(c.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn projection_jacobian_matches_central_differences() {
        let c = camera();
        let p = Point3::new(0.11, -0.07, 0.9);
        let (_, j) = c.project_with_jacobian(&p).unwrap();
        let h = 1e-6;
        for k in 0..3 {
            let mut a = p;
            let mut b = p;
            a[k] += h;
            b[k] -= h;
            let numeric = (c.project(&a).unwrap() - c.project(&b).unwrap()) / (2.0 * h);
            for r in 0..2 {
                // Central differences: O(h^2) truncation ~1e-8 relative at this curvature.
                assert!((numeric[r] - j[(r, k)]).abs() < 1e-5 * j[(r, k)].abs().max(1.0), "{k} {r}");
            }
        }
    }

    #[test]
    fn distortion_jacobian_matches_central_differences() {
        let d = camera().distortion;
        let p = Vector2::new(0.31, -0.22);
        let (_, j) = d.apply_with_jacobian(&p);
        let h = 1e-7;
        for k in 0..2 {
            let mut e = Vector2::zeros();
            e[k] = h;
            let numeric = (d.apply(&(p + e)) - d.apply(&(p - e))) / (2.0 * h);
            assert!((numeric - j.column(k)).norm() < 1e-7, "{k}");
        }
    }

    proptest! {
        #[test]
        fn unproject_inverts_project(x in -0.35..0.35f64, y in -0.25..0.25f64, z in 0.3..5.0f64) {
            let c = camera();
            let p = Point3::new(x * z, y * z, z);
            let uv = c.project(&p).unwrap();
            let ray = c.unproject(&uv).unwrap();
            // Newton converges to 1e-12 in normalised units: ~1e-9 px.
            prop_assert!((ray.x - x).abs() < 1e-10 && (ray.y - y).abs() < 1e-10);
        }

        #[test]
        fn undistort_pixel_inverts_distort(x in -0.3..0.3f64, y in -0.2..0.2f64) {
            let c = camera();
            let distorted = c.distort_normalised(&Vector2::new(x, y));
            let ideal = c.undistort_pixel(&distorted).unwrap();
            let expected = Point2::new(c.fx * x + c.skew * y + c.cx, c.fy * y + c.cy);
            prop_assert!((ideal - expected).norm() < 1e-8);
        }
    }
}
