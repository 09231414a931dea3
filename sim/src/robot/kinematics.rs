//! Forward kinematics, the geometric Jacobian and a numeric inverse kinematics of the [`RobotModel`].
//!
//! Inverse kinematics: damped least squares (Levenberg-Marquardt on the pose error) started from a seed,
//! normally the previous path point's solution, so that consecutive points keep one configuration (shoulder,
//! elbow and wrist flips cannot happen between points a fraction of a millimetre apart). The pose error is
//! the position error and the rotation vector of `target * current^-1`, both in the base frame.

use nalgebra::{Isometry3, Matrix6, Rotation3, UnitQuaternion, Vector3, Vector6};

use super::model::RobotModel;

/// Joint angles A1..A6, rad.
pub type Joints = [f64; 6];

/// Settings of the inverse kinematics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkConfig {
    /// Iterations at most.
    pub max_iterations: usize,
    /// Position tolerance, m.
    pub tolerance_m: f64,
    /// Orientation tolerance, rad.
    pub tolerance_rad: f64,
    /// Damping of the least-squares step (m-equivalent).
    pub damping: f64,
    /// Smallest accepted singular value of the Jacobian with rotations scaled by 1 m (below: singular).
    pub min_singular_value: f64,
}

impl Default for IkConfig {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            tolerance_m: 1e-9,
            tolerance_rad: 1e-9,
            damping: 1e-4,
            min_singular_value: 0.02,
        }
    }
}

/// Why inverse kinematics failed.
#[derive(Clone, Debug, PartialEq)]
pub enum IkFailure {
    /// No convergence: the pose is out of reach from this seed.
    NotConverged {
        /// Remaining position error, m.
        position_m: f64,
        /// Remaining orientation error, rad.
        rotation_rad: f64,
    },
    /// Converged next to a singularity.
    Singular {
        /// The smallest singular value found.
        singular_value: f64,
    },
}

impl RobotModel {
    /// `base_from_link_i` for i = 0 (base) .. 6.
    pub fn link_poses(&self, q: &Joints) -> [Isometry3<f64>; 7] {
        let mut poses = [Isometry3::identity(); 7];
        for (i, joint) in self.joints.iter().enumerate() {
            let turn = UnitQuaternion::from_axis_angle(&joint.axis, q[i]);
            poses[i + 1] =
                poses[i] * joint.origin * Isometry3::from_parts(nalgebra::Translation3::identity(), turn);
        }
        poses
    }

    /// `base_from_flange`.
    pub fn flange_pose(&self, q: &Joints) -> Isometry3<f64> {
        self.link_poses(q)[6] * self.link6_from_flange
    }

    /// The geometric Jacobian of a point fixed to the flange (`flange_from_tcp`), in the base frame:
    /// rows 0..3 the linear velocity of the point, rows 3..6 the angular velocity, per unit joint rate.
    pub fn jacobian(&self, q: &Joints, flange_from_tcp: &Isometry3<f64>) -> Matrix6<f64> {
        let poses = self.link_poses(q);
        let tcp = (poses[6] * self.link6_from_flange * flange_from_tcp).translation.vector;
        let mut j = Matrix6::zeros();
        for (i, joint) in self.joints.iter().enumerate() {
            // Joint i turns link i+1; its frame is poses[i] * origin.
            let frame = poses[i] * joint.origin;
            let axis = frame.rotation * joint.axis.into_inner();
            let linear = axis.cross(&(tcp - frame.translation.vector));
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&linear);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&axis);
        }
        j
    }

    /// Joint angles that put `flange_from_tcp` at `base_from_tcp`, starting from `seed`.
    pub fn inverse_kinematics(
        &self,
        base_from_tcp: &Isometry3<f64>,
        flange_from_tcp: &Isometry3<f64>,
        seed: &Joints,
        config: &IkConfig,
    ) -> Result<Joints, IkFailure> {
        let mut q = *seed;
        let mut error = pose_error(base_from_tcp, &(self.flange_pose(&q) * flange_from_tcp));
        for _ in 0..config.max_iterations {
            let (p, r) = (error.fixed_rows::<3>(0).norm(), error.fixed_rows::<3>(3).norm());
            if p < config.tolerance_m && r < config.tolerance_rad {
                let singular_value = smallest_singular_value(&self.jacobian(&q, flange_from_tcp));
                if singular_value < config.min_singular_value {
                    return Err(IkFailure::Singular { singular_value });
                }
                return Ok(q);
            }
            let j = self.jacobian(&q, flange_from_tcp);
            // dq = J^T (J J^T + lambda^2 I)^-1 e
            let mut jjt = j * j.transpose();
            for k in 0..6 {
                jjt[(k, k)] += config.damping * config.damping;
            }
            let Some(solve) = jjt.cholesky() else { break };
            let dq = j.transpose() * solve.solve(&error);
            for k in 0..6 {
                q[k] += dq[k];
            }
            error = pose_error(base_from_tcp, &(self.flange_pose(&q) * flange_from_tcp));
        }
        Err(IkFailure::NotConverged {
            position_m: error.fixed_rows::<3>(0).norm(),
            rotation_rad: error.fixed_rows::<3>(3).norm(),
        })
    }
}

/// `[target.t - current.t; rotation vector of target.R * current.R^-1]`.
pub fn pose_error(target: &Isometry3<f64>, current: &Isometry3<f64>) -> Vector6<f64> {
    let dp: Vector3<f64> = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// Smallest singular value of a 6 x 6 matrix.
pub fn smallest_singular_value(j: &Matrix6<f64>) -> f64 {
    (j.transpose() * j).symmetric_eigenvalues().min().max(0.0).sqrt()
}

/// A rotation from roll, pitch, yaw in degrees (millpose's one convention, see `millpose_core::pose`).
pub fn rotation_deg(roll: f64, pitch: f64, yaw: f64) -> Rotation3<f64> {
    Rotation3::from_euler_angles(roll.to_radians(), pitch.to_radians(), yaw.to_radians())
}

#[cfg(test)]
mod tests {
    use super::super::kr240;
    use super::*;

    fn model() -> RobotModel {
        RobotModel::from_urdf(&kr240::urdf()).unwrap()
    }

    fn deg(q: [f64; 6]) -> Joints {
        q.map(f64::to_radians)
    }

    /// The facts file's checks, to 0.1 mm: all axes at zero stretch the arm horizontally.
    #[test]
    fn forward_kinematics_meets_the_dh_checks() {
        let m = model();
        let poses = m.link_poses(&[0.0; 6]);
        let wrist = poses[5].translation.vector * 1000.0;
        let flange = m.flange_pose(&[0.0; 6]).translation.vector * 1000.0;
        assert!((wrist - Vector3::new(2900.0, 0.0, 634.0)).norm() < 0.1, "{wrist}");
        assert!((flange - Vector3::new(3140.0, 0.0, 634.0)).norm() < 0.1, "{flange}");
        // KUKA home: upper arm vertical, forearm forward: wrist at (350 + 1200, 0, 675 + 1350 - 41).
        let home = m.link_poses(&deg([0.0, -90.0, 90.0, 0.0, 0.0, 0.0]))[5].translation.vector * 1000.0;
        assert!((home - Vector3::new(1550.0, 0.0, 1984.0)).norm() < 0.1, "{home}");
        // Positive A1 turns clockwise seen from above: the stretched wrist moves to negative y.
        let turned = m.link_poses(&deg([30.0, 0.0, 0.0, 0.0, 0.0, 0.0]))[5].translation.vector;
        assert!(turned.y < 0.0);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let m = model();
        let q = deg([12.0, -70.0, 95.0, 20.0, 40.0, -30.0]);
        let tcp = Isometry3::translation(0.0, 0.05, 0.3);
        let j = m.jacobian(&q, &tcp);
        let h = 1e-7;
        for k in 0..6 {
            let (mut a, mut b) = (q, q);
            a[k] += h;
            b[k] -= h;
            let pa = m.flange_pose(&a) * tcp;
            let pb = m.flange_pose(&b) * tcp;
            let numeric = pose_error(&pa, &pb) / (2.0 * h);
            for r in 0..6 {
                assert!((numeric[r] - j[(r, k)]).abs() < 1e-6, "joint {k} row {r}");
            }
        }
    }

    #[test]
    fn inverse_kinematics_recovers_joint_angles() {
        let m = model();
        let tcp = Isometry3::translation(0.0, 0.0, 0.25);
        let q = deg([5.0, -60.0, 80.0, 10.0, 45.0, -20.0]);
        let target = m.flange_pose(&q) * tcp;
        let seed = deg([3.0, -57.0, 77.0, 8.0, 48.0, -18.0]);
        let solved = m.inverse_kinematics(&target, &tcp, &seed, &IkConfig::default()).unwrap();
        let reached = m.flange_pose(&solved) * tcp;
        assert!((reached.translation.vector - target.translation.vector).norm() < 1e-9);
        for k in 0..6 {
            assert!((solved[k] - q[k]).abs() < 1e-7, "joint {k}");
        }
    }

    #[test]
    fn unreachable_and_singular_poses_fail() {
        let m = model();
        let tcp = Isometry3::identity();
        let far = Isometry3::translation(5.0, 0.0, 1.0);
        assert!(matches!(
            m.inverse_kinematics(&far, &tcp, &[0.0, -1.5, 1.5, 0.0, 0.5, 0.0], &IkConfig::default()),
            Err(IkFailure::NotConverged { .. })
        ));
        // A5 = 0 aligns A4 and A6: the wrist singularity.
        let q = deg([0.0, -60.0, 80.0, 0.0, 0.0, 0.0]);
        let target = m.flange_pose(&q);
        assert!(matches!(
            m.inverse_kinematics(&target, &tcp, &q, &IkConfig::default()),
            Err(IkFailure::Singular { .. })
        ));
    }
}
