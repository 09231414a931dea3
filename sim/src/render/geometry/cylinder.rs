//! Cylinders of the scene: the flange, the spindle and the tool.

use nalgebra::{Isometry3, Point3, Vector3};

/// A solid cylinder (flange, spindle, tool) with flat caps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cylinder {
    /// Centre of the first cap (target frame, m).
    pub base: Point3<f64>,
    /// Unit axis from the first cap to the second.
    pub axis: Vector3<f64>,
    /// Length, m.
    pub length_m: f64,
    /// Radius, m.
    pub radius_m: f64,
    /// Reflectance (0..1).
    pub albedo: f64,
}

impl Cylinder {
    /// The nearest positive ray parameter where the ray enters the cylinder (side or caps).
    pub fn intersect(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let a = self.axis;
        let w = o - self.base;
        let dp = d - d.dot(&a) * a;
        let wp = w - w.dot(&a) * a;
        let mut best: Option<f64> = None;
        let mut consider = |t: f64| {
            if t > 0.0 && best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        };
        let qa = dp.dot(&dp);
        let qb = 2.0 * dp.dot(&wp);
        let qc = wp.dot(&wp) - self.radius_m * self.radius_m;
        let disc = qb * qb - 4.0 * qa * qc;
        if qa > 0.0 && disc >= 0.0 {
            let t = (-qb - disc.sqrt()) / (2.0 * qa);
            let h = (w + t * d).dot(&a);
            if (0.0..=self.length_m).contains(&h) {
                consider(t);
            }
        }
        let da = d.dot(&a);
        if da.abs() > 1e-12 {
            for h in [0.0, self.length_m] {
                let t = (h - w.dot(&a)) / da;
                let q = w + t * d - h * a;
                if q.norm_squared() <= self.radius_m * self.radius_m {
                    consider(t);
                }
            }
        }
        best
    }

    /// The cylinder moved by a rigid transform.
    pub fn transformed(&self, by: &Isometry3<f64>) -> Self {
        Self { base: by * self.base, axis: by * self.axis, ..*self }
    }
}
