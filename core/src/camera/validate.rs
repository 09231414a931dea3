//! Whether a camera model can be used: sizes within [`crate::limits`], focal lengths and principal point
//! where a real lens puts them, and a distortion that maps the whole image one to one (a model that folds
//! the image back on itself gives poses that are nonsense without any error).

use nalgebra::{Point2, Vector2};

use super::Camera;
use crate::limits::{MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE_PX, MIN_IMAGE_SIDE_PX};

/// Focal lengths accepted, pixels: from a fish-eye's few pixels per radian to a long lens on a large sensor.
const FOCAL_PX: std::ops::RangeInclusive<f64> = 1.0..=1.0e6;
/// Steps of the search along the radius for where the radial distortion stops growing.
const RADIAL_STEPS: usize = 4096;
/// How far a border pixel may come back from unprojecting and projecting again, pixels.
const ROUND_TRIP_PX: f64 = 1e-3;

impl Camera {
    /// Checks the model, saying what is wrong: finite values; an image of [`MIN_IMAGE_SIDE_PX`] to
    /// [`MAX_IMAGE_SIDE_PX`] a side and at most [`MAX_IMAGE_PIXELS`]; focal lengths of 1 to 10^6 px; the
    /// principal point inside the image; skew smaller than the focal length; a radial distortion that
    /// grows over the whole image (so that no two directions reach the same pixel); every border pixel
    /// unprojected and projected back to itself.
    pub fn validate(&self) -> Result<(), String> {
        let values = [self.fx, self.fy, self.cx, self.cy, self.skew];
        if values.iter().chain(self.distortion.to_array().iter()).any(|v| !v.is_finite()) {
            return Err("non-finite intrinsics or distortion".to_string());
        }
        let (w, h) = (self.width, self.height);
        let sides = MIN_IMAGE_SIDE_PX..=MAX_IMAGE_SIDE_PX;
        if !sides.contains(&w) || !sides.contains(&h) {
            return Err(format!(
                "image size {w} x {h}: each side must be {MIN_IMAGE_SIDE_PX} to {MAX_IMAGE_SIDE_PX} pixels"
            ));
        }
        if u64::from(w) * u64::from(h) > MAX_IMAGE_PIXELS {
            return Err(format!("image size {w} x {h} is more than {MAX_IMAGE_PIXELS} pixels"));
        }
        if !FOCAL_PX.contains(&self.fx) || !FOCAL_PX.contains(&self.fy) {
            return Err(format!(
                "focal lengths fx {} and fy {} must be {} to {} pixels",
                self.fx,
                self.fy,
                FOCAL_PX.start(),
                FOCAL_PX.end()
            ));
        }
        let (wf, hf) = (f64::from(w), f64::from(h));
        if !(self.cx >= -0.5 && self.cx <= wf - 0.5 && self.cy >= -0.5 && self.cy <= hf - 0.5) {
            return Err(format!("principal point ({}, {}) is outside the {w} x {h} image", self.cx, self.cy));
        }
        if self.skew.abs() >= self.fx.min(self.fy) {
            return Err(format!("skew {} is not smaller than the focal lengths", self.skew));
        }
        self.check_radial_growth()?;
        self.check_border_round_trip()
    }

    /// The normalised (distorted) radius of the image corner furthest from the principal point.
    fn corner_radius(&self) -> f64 {
        let (wf, hf) = (f64::from(self.width) - 1.0, f64::from(self.height) - 1.0);
        [(0.0, 0.0), (wf, 0.0), (0.0, hf), (wf, hf)]
            .iter()
            .map(|&(u, v)| self.distorted_from_pixel(&Point2::new(u, v)).norm())
            .fold(0.0, f64::max)
    }

    /// The radial distortion `r (1 + k1 r^2 + k2 r^4 + k3 r^6)` must grow from the centre until it reaches
    /// the image's corners.
    fn check_radial_growth(&self) -> Result<(), String> {
        let d = &self.distortion;
        let reach = self.corner_radius();
        let radial = |r: f64| {
            let r2 = r * r;
            r * (1.0 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3)))
        };
        let slope = |r: f64| {
            let r2 = r * r;
            1.0 + r2 * (3.0 * d.k1 + r2 * (5.0 * d.k2 + r2 * 7.0 * d.k3))
        };
        // The undistorted radius that reaches the corners lies below this unless the lens folds first.
        let limit = 4.0 * reach + 1.0;
        for k in 0..=RADIAL_STEPS {
            let r = limit * k as f64 / RADIAL_STEPS as f64;
            if radial(r) >= reach {
                return Ok(());
            }
            if slope(r) <= 0.0 {
                return Err(format!(
                    "distortion [k1 {}, k2 {}, k3 {}] folds the image: the radial distortion stops growing at \
                     {:.4} (normalised), before the image's corners at {reach:.4}",
                    d.k1,
                    d.k2,
                    d.k3,
                    radial(r)
                ));
            }
        }
        Err(format!(
            "distortion [k1 {}, k2 {}, k3 {}] never reaches the image's corners (normalised radius {reach:.4})",
            d.k1, d.k2, d.k3
        ))
    }

    /// Every pixel of the image's border comes back to itself through unprojection and projection.
    fn check_border_round_trip(&self) -> Result<(), String> {
        let (w, h) = (self.width, self.height);
        let border =
            (0..w).flat_map(|u| [(u, 0), (u, h - 1)]).chain((0..h).flat_map(|v| [(0, v), (w - 1, v)]));
        for (u, v) in border {
            let pixel = Point2::new(f64::from(u), f64::from(v));
            let back = self.unproject(&pixel).and_then(|ray| {
                (ray.z > 0.0).then(|| self.distort_normalised(&Vector2::new(ray.x / ray.z, ray.y / ray.z)))
            });
            match back {
                Some(b) if (b - pixel).norm() <= ROUND_TRIP_PX => {}
                _ => {
                    return Err(format!(
                        "the distortion cannot be inverted at pixel ({u}, {v}): the model folds the image there"
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absurd_models_are_refused_with_the_reason() {
        let good = Camera::pinhole(640, 480, 1250.0, 1250.0, 318.7, 241.2);
        assert_eq!(good.validate(), Ok(()));
        let mut barrel = good;
        barrel.distortion.k1 = -0.085;
        barrel.distortion.k2 = 0.11;
        assert_eq!(barrel.validate(), Ok(()));
        let cases: [(Camera, &str); 7] = [
            (Camera { width: 4_000_000_000, height: 4_000_000_000, ..good }, "image size"),
            (Camera { width: 1, height: 1, ..good }, "image size"),
            (Camera { width: 9000, height: 9000, ..good }, "pixels"),
            (Camera { cx: 1e9, ..good }, "principal point"),
            (Camera { fx: -3.0, ..good }, "focal lengths"),
            (Camera { skew: 5000.0, ..good }, "skew"),
            (
                Camera { distortion: super::super::Distortion { k1: 1e10, ..good.distortion }, ..good },
                "folds",
            ),
        ];
        for (camera, needle) in cases {
            let error = camera.validate().unwrap_err();
            assert!(error.contains(needle), "{needle}: {error}");
        }
        let strong_barrel =
            Camera { distortion: super::super::Distortion { k1: -2.0, ..good.distortion }, ..good };
        assert!(strong_barrel.validate().unwrap_err().contains("folds"));
    }
}
