//! A pose as files write it: `{"rotation": [[..], [..], [..]], "translation_mm": [x, y, z]}`, the rotation
//! matrix by rows, the translation in millimetres.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::pose::MM_PER_M;

/// A rigid transform in a file.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseMm {
    /// Rotation matrix, by rows.
    pub rotation: [[f64; 3]; 3],
    /// Translation, mm.
    pub translation_mm: [f64; 3],
}

/// How far from orthonormal a file's rotation may be (its entries are printed to full precision; a
/// hand-edited one to about four digits).
const ROTATION_TOLERANCE: f64 = 1e-3;

impl PoseMm {
    /// From an isometry in metres.
    pub fn of(pose: &Isometry3<f64>) -> Self {
        let r = pose.rotation.to_rotation_matrix();
        let m = r.matrix();
        let t = pose.translation.vector * MM_PER_M;
        Self {
            rotation: std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)])),
            translation_mm: [t.x, t.y, t.z],
        }
    }

    /// The isometry in metres; an error when a value is not finite or the rotation is not a rotation
    /// matrix.
    pub fn to_isometry(&self) -> Result<Isometry3<f64>, String> {
        let m = Matrix3::from_fn(|r, c| self.rotation[r][c]);
        if !(m.iter().chain(&self.translation_mm).all(|v| v.is_finite())) {
            return Err("a pose has non-finite values".to_string());
        }
        if ((m.transpose() * m) - Matrix3::identity()).norm() > ROTATION_TOLERANCE || m.determinant() < 0.0 {
            return Err("a rotation is not a rotation matrix".to_string());
        }
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&m));
        Ok(Isometry3::from_parts(Translation3::from(Vector3::from(self.translation_mm) / MM_PER_M), rotation))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_bad_rotations() {
        let pose = Isometry3::new(Vector3::new(0.1, -0.2, 1.5), Vector3::new(0.3, -1.2, 2.0));
        let back = PoseMm::of(&pose).to_isometry().ok();
        let close = back.is_some_and(|b| {
            (b.translation.vector - pose.translation.vector).norm() < 1e-15
                && b.rotation.angle_to(&pose.rotation) < 1e-12
        });
        assert!(close, "{back:?}");
        let mut bad = PoseMm::of(&pose);
        bad.rotation[0][0] *= 2.0;
        assert!(bad.to_isometry().is_err());
        bad.rotation = [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(bad.to_isometry().is_err(), "a reflection is no rotation");
        bad.translation_mm[1] = f64::NAN;
        assert!(bad.to_isometry().is_err());
    }
}
