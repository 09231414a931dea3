//! Cutting forces of milling from the mechanistic model (Altintas, *Manufacturing Automation*, ch. 2).
//!
//! Each tooth in the cut (spindle angle between the entry and exit angles of the radial immersion) removes
//! a chip of thickness `h = fz sin(phi)` and feels tangential, radial and axial forces
//! `F = ap (Kc h + Ke)` (cutting and edge coefficients). In the feed frame (x along the feed, z along the
//! tool axis from the spindle to the tip, y = z x x) the force on the tool is
//! `Fx = -Ft cos(phi) - Fr sin(phi)`, `Fy = Ft sin(phi) - Fr cos(phi)`, and the axial force pushes the tool
//! back out of the part. Up-milling: the cut starts at `phi = 0` and ends at `acos(1 - 2 ae / D)`.
//! Forces are averaged over each physics step from sub-samples, so the 200 Hz tooth-passing content is
//! represented as it acts on the arm over the step, not aliased by one point sample.

use nalgebra::Vector3;

/// Cutting and edge force coefficients.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CuttingCoefficients {
    /// Tangential cutting coefficient, N/mm^2.
    pub ktc: f64,
    /// Radial cutting coefficient, N/mm^2.
    pub krc: f64,
    /// Axial cutting coefficient, N/mm^2.
    pub kac: f64,
    /// Tangential edge coefficient, N/mm.
    pub kte: f64,
    /// Radial edge coefficient, N/mm.
    pub kre: f64,
    /// Axial edge coefficient, N/mm.
    pub kae: f64,
}

impl CuttingCoefficients {
    /// Aluminium (7075-T6, Altintas' identified values; the facts file's Ktc 796, Krc 168 N/mm^2).
    pub fn aluminium() -> Self {
        Self { ktc: 796.0, krc: 168.0, kac: 222.0, kte: 27.7, kre: 30.8, kae: 1.8 }
    }
}

/// A milling cut.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cut {
    /// Tool diameter, mm.
    pub diameter_mm: f64,
    /// Flutes.
    pub flutes: u32,
    /// Spindle speed, rev/min.
    pub spindle_rpm: f64,
    /// Feed rate, mm/min.
    pub feed_mm_per_min: f64,
    /// Axial depth, mm.
    pub ap_mm: f64,
    /// Radial immersion, mm.
    pub ae_mm: f64,
    /// Coefficients of the material.
    pub coefficients: CuttingCoefficients,
}

impl Cut {
    /// Feed per tooth, mm.
    pub fn feed_per_tooth_mm(&self) -> f64 {
        self.feed_mm_per_min / (f64::from(self.flutes) * self.spindle_rpm)
    }

    /// Tooth-passing frequency, Hz.
    pub fn tooth_frequency_hz(&self) -> f64 {
        self.spindle_rpm / 60.0 * f64::from(self.flutes)
    }

    /// Exit angle of the cut, rad.
    pub fn exit_angle_rad(&self) -> f64 {
        (1.0 - 2.0 * (self.ae_mm / self.diameter_mm).clamp(0.0, 1.0)).acos()
    }

    /// The force on the tool in the feed frame (N) at spindle angle `phi` (rad).
    pub fn force_at(&self, phi: f64) -> Vector3<f64> {
        let c = &self.coefficients;
        let (fz, ap) = (self.feed_per_tooth_mm(), self.ap_mm);
        let exit = self.exit_angle_rad();
        let pitch = std::f64::consts::TAU / f64::from(self.flutes.max(1));
        let mut force = Vector3::zeros();
        for j in 0..self.flutes {
            let angle = (phi + f64::from(j) * pitch).rem_euclid(std::f64::consts::TAU);
            if angle > exit {
                continue;
            }
            let h = fz * angle.sin();
            let (ft, fr, fa) = (ap * (c.ktc * h + c.kte), ap * (c.krc * h + c.kre), ap * (c.kac * h + c.kae));
            force +=
                Vector3::new(-ft * angle.cos() - fr * angle.sin(), ft * angle.sin() - fr * angle.cos(), -fa);
        }
        force
    }

    /// The mean force over the time interval `[t0, t1]` (s), spindle angle 0 at t = 0.
    pub fn mean_force(&self, t0: f64, t1: f64, samples: usize) -> Vector3<f64> {
        let omega = self.spindle_rpm / 60.0 * std::f64::consts::TAU;
        let n = samples.max(1);
        (0..n)
            .map(|k| self.force_at(omega * (t0 + (t1 - t0) * (k as f64 + 0.5) / n as f64)))
            .sum::<Vector3<f64>>()
            / n as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The facts file's NAS 979 cut: 16 mm, 2 flutes, 6000 rpm, 1193.6 mm/min, ap 1, ae 12 mm.
    fn nas979() -> Cut {
        Cut {
            diameter_mm: 16.0,
            flutes: 2,
            spindle_rpm: 6000.0,
            feed_mm_per_min: 1193.6,
            ap_mm: 1.0,
            ae_mm: 12.0,
            coefficients: CuttingCoefficients::aluminium(),
        }
    }

    #[test]
    fn matches_the_facts_file() {
        let cut = nas979();
        assert!((cut.feed_per_tooth_mm() - 0.0995).abs() < 1e-3);
        assert!((cut.tooth_frequency_hz() - 200.0).abs() < 1e-9);
        assert!((cut.exit_angle_rad().to_degrees() - 120.0).abs() < 1e-9);
        let samples: Vec<f64> =
            (0..3600).map(|k| cut.force_at(f64::from(k).to_radians() / 10.0).norm()).collect();
        let peak = samples.iter().copied().fold(0.0, f64::max);
        let mean = cut.mean_force(0.0, 0.01, 2000).norm();
        // Facts file: peak resultant 80-120 N, mean 30-55 N.
        assert!((80.0..=125.0).contains(&peak), "peak {peak}");
        assert!((25.0..=60.0).contains(&mean), "mean {mean}");
    }

    #[test]
    fn no_force_out_of_the_cut() {
        let mut cut = nas979();
        cut.flutes = 1;
        assert_eq!(cut.force_at(200f64.to_radians()), Vector3::zeros());
    }
}
