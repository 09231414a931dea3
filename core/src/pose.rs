//! Poses: nalgebra's `Isometry3<f64>` is the one pose type; [`XyzRpy`] is its coordinates as the dataset
//! writes them.
//!
//! Convention (the only Euler convention in millpose): roll, pitch, yaw are rotations about the fixed
//! X, Y and Z axes applied in that order, `R = Rz(yaw) * Ry(pitch) * Rx(roll)`, which is nalgebra's
//! `Rotation3::from_euler_angles(roll, pitch, yaw)`. Inside the code positions are metres and angles radians;
//! [`XyzRpy::from_dataset_row`] and [`XyzRpy::to_dataset_row`] convert from and to the dataset's
//! millimetres and degrees, once, at the edge.

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Millimetres per metre.
pub const MM_PER_M: f64 = 1000.0;

/// A pose as position and roll-pitch-yaw angles (SI units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct XyzRpy {
    /// Position in metres.
    pub position_m: Vector3<f64>,
    /// Roll, pitch, yaw in radians (see the module docs for the convention).
    pub rpy_rad: Vector3<f64>,
}

impl XyzRpy {
    /// A pose from its position (m) and roll, pitch, yaw (rad).
    pub fn new(position_m: Vector3<f64>, rpy_rad: Vector3<f64>) -> Self {
        Self { position_m, rpy_rad }
    }

    /// From a dataset row `[Tx, Ty, Tz (mm), roll, pitch, yaw (deg)]`.
    pub fn from_dataset_row(row: &[f64; 6]) -> Self {
        Self {
            position_m: Vector3::new(row[0], row[1], row[2]) / MM_PER_M,
            rpy_rad: Vector3::new(row[3].to_radians(), row[4].to_radians(), row[5].to_radians()),
        }
    }

    /// To a dataset row `[Tx, Ty, Tz (mm), roll, pitch, yaw (deg)]`.
    pub fn to_dataset_row(&self) -> [f64; 6] {
        let p = self.position_m * MM_PER_M;
        [p.x, p.y, p.z, self.rpy_rad.x.to_degrees(), self.rpy_rad.y.to_degrees(), self.rpy_rad.z.to_degrees()]
    }

    /// The rotation these angles describe.
    pub fn rotation(&self) -> Rotation3<f64> {
        Rotation3::from_euler_angles(self.rpy_rad.x, self.rpy_rad.y, self.rpy_rad.z)
    }

    /// The rigid transform (`a_from_b` when these are the coordinates of frame b in frame a).
    pub fn to_isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.position_m),
            UnitQuaternion::from_rotation_matrix(&self.rotation()),
        )
    }

    /// The coordinates of a rigid transform (pitch in [-pi/2, pi/2]).
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        let (roll, pitch, yaw) = iso.rotation.euler_angles();
        Self { position_m: iso.translation.vector, rpy_rad: Vector3::new(roll, pitch, yaw) }
    }
}

/// `angle_rad` wrapped into (-pi, pi].
pub fn wrap_angle_rad(angle_rad: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let wrapped = angle_rad - two_pi * ((angle_rad + std::f64::consts::PI) / two_pi).floor();
    // floor maps +pi to -pi; keep +pi so that wrap(pi) == pi.
    if wrapped == -std::f64::consts::PI { std::f64::consts::PI } else { wrapped }
}

/// Geodesic angle (rad, in [0, pi]) between two rotations: the angle of `a^-1 * b`. Computed from the
/// quaternion as `2 atan2(|v|, |w|)`, which stays accurate (and defined) near 0 and pi where the
/// trace-based `acos` loses digits or leaves its domain by rounding.
pub fn rotation_angle_between_rad(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
    let q = UnitQuaternion::from_rotation_matrix(&a.rotation_to(b));
    2.0 * q.imag().norm().atan2(q.w.abs())
}

/// The mean of `rotations` (`None` when there are none): from the first, `rounds` steps that each apply the
/// mean of the rotations' turns from the mean so far, as rotation vectors (the Karcher mean's iteration; one
/// step suffices for rotations a few degrees apart).
pub fn mean_rotation(rotations: &[UnitQuaternion<f64>], rounds: usize) -> Option<UnitQuaternion<f64>> {
    let mut mean = *rotations.first()?;
    for _ in 0..rounds {
        let sum: Vector3<f64> = rotations.iter().map(|r| (r * mean.inverse()).scaled_axis()).sum();
        mean = UnitQuaternion::from_scaled_axis(sum / rotations.len() as f64) * mean;
    }
    Some(mean)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn the_mean_of_rotations_spread_about_one_is_that_one() {
        let base = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        let turn = |x: f64, y: f64| UnitQuaternion::from_scaled_axis(Vector3::new(x, y, 0.0)) * base;
        let rotations = [turn(0.05, 0.0), turn(-0.05, 0.0), turn(0.0, 0.04), turn(0.0, -0.04)];
        let mean = mean_rotation(&rotations, 2).unwrap();
        assert!(mean.angle_to(&base) < 1e-6, "{}", mean.angle_to(&base));
        // From the first alone (no rounds) it is the first; with none there is no mean.
        assert_eq!(mean_rotation(&rotations, 0), Some(rotations[0]));
        assert_eq!(mean_rotation(&[], 2), None);
    }

    #[test]
    fn dataset_row_round_trip_is_exact_to_rounding() {
        let row = [178.254738, -0.194215069, 160.220695, 1.11861307, -0.0656888404, -0.37345418];
        let back = XyzRpy::from_dataset_row(&row).to_dataset_row();
        for (a, b) in row.iter().zip(back.iter()) {
            // Two multiplications by constants: a few ulps of the value.
            assert!((a - b).abs() <= 4.0 * f64::EPSILON * a.abs().max(1.0), "{a} vs {b}");
        }
    }

    #[test]
    fn convention_is_z_y_x_about_fixed_axes() {
        let (roll, pitch, yaw) = (0.1, -0.2, 0.3);
        let pose = XyzRpy::new(Vector3::zeros(), Vector3::new(roll, pitch, yaw));
        let expected = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), pitch)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), roll);
        assert!((pose.rotation().matrix() - expected.matrix()).norm() < 1e-15);
    }

    #[test]
    fn wrap_angle_edges() {
        use std::f64::consts::PI;
        assert_eq!(wrap_angle_rad(PI), PI);
        assert!((wrap_angle_rad(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle_rad(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
        assert_eq!(wrap_angle_rad(0.25), 0.25);
    }

    #[test]
    fn rotation_angle_is_defined_at_zero_and_accurate_for_tiny_angles() {
        let r = XyzRpy::new(Vector3::zeros(), Vector3::new(0.3, -1.2, 2.9)).rotation();
        assert_eq!(rotation_angle_between_rad(&r, &r), 0.0);
        let tiny = r * Rotation3::from_axis_angle(&Vector3::y_axis(), 1e-9);
        assert!((rotation_angle_between_rad(&r, &tiny) - 1e-9).abs() < 1e-15);
        let half_turn = r * Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        assert!((rotation_angle_between_rad(&r, &half_turn) - std::f64::consts::PI).abs() < 1e-9);
    }

    proptest! {
        #[test]
        fn isometry_round_trip(x in -3.0..3.0f64, y in -3.0..3.0f64, z in -3.0..3.0f64,
                               roll in -3.1..3.1f64, pitch in -1.5..1.5f64, yaw in -3.1..3.1f64) {
            let pose = XyzRpy::new(Vector3::new(x, y, z), Vector3::new(roll, pitch, yaw));
            let back = XyzRpy::from_isometry(&pose.to_isometry());
            // Away from pitch = +/-90 deg the angles are unique; quaternion round trips cost ~1e-15.
            prop_assert!((back.position_m - pose.position_m).norm() < 1e-12);
            prop_assert!((back.rpy_rad - pose.rpy_rad).norm() < 1e-9);
        }
    }
}
