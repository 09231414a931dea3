//! Inverse dynamics of the [`RobotModel`] by the recursive Newton-Euler algorithm, in the base frame.
//!
//! `torques(q, qd, qdd, gravity, tool wrench)` are the joint torques that produce the accelerations `qdd`
//! at `(q, qd)` with gravity and with the environment pushing on the tool: the controller's model-based
//! feedforward, and the reference the plant's measured torques are checked against. An optional payload
//! (spindle, target, probe) adds to the last link's mass properties.

use nalgebra::{Matrix3, Point3, Vector3};

use super::kinematics::Joints;
use super::model::{Inertial, RobotModel};

/// A force and torque the environment applies to the tool, base frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Wrench {
    /// Force, N.
    pub force_n: Vector3<f64>,
    /// Torque about `point_m`, N m.
    pub torque_nm: Vector3<f64>,
    /// Where the force acts, base frame, m.
    pub point_m: Point3<f64>,
}

/// Mass properties of two bodies combined (both in the same frame).
pub fn combine(a: &Inertial, b: &Inertial) -> Inertial {
    let mass_kg = a.mass_kg + b.mass_kg;
    let com_m = (a.com_m * a.mass_kg + b.com_m * b.mass_kg) / mass_kg;
    // Parallel-axis theorem: I_about_c = I_com + m (|d|^2 I - d d^T).
    let shift = |i: &Inertial| {
        let d = i.com_m - com_m;
        i.inertia + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * i.mass_kg
    };
    Inertial { mass_kg, com_m, inertia: shift(a) + shift(b) }
}

/// The model's dynamics with an optional payload on the last link.
#[derive(Clone, Debug)]
pub struct Dynamics {
    model: RobotModel,
    /// Mass properties of links 1..6 (payload included in the last).
    inertials: [Inertial; 6],
}

impl Dynamics {
    /// Dynamics of `model` carrying `payload` (in the last link's frame).
    pub fn new(model: RobotModel, payload: Option<Inertial>) -> Self {
        let mut inertials: [Inertial; 6] = std::array::from_fn(|i| model.links[i + 1].inertial);
        if let Some(p) = payload {
            inertials[5] = combine(&inertials[5], &p);
        }
        Self { model, inertials }
    }

    /// The kinematic model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// Mass properties of link `i` (1..=6), payload included.
    pub fn inertial(&self, i: usize) -> &Inertial {
        &self.inertials[i - 1]
    }

    /// Joint torques (N m) for `qdd` at `(q, qd)` under `gravity` (m/s^2, base frame) and `wrench`.
    pub fn torques(
        &self,
        q: &Joints,
        qd: &Joints,
        qdd: &Joints,
        gravity: &Vector3<f64>,
        wrench: Option<&Wrench>,
    ) -> Joints {
        let poses = self.model.link_poses(q);
        let mut origin = [Vector3::zeros(); 6];
        let mut axis = [Vector3::zeros(); 6];
        let mut omega = [Vector3::zeros(); 6];
        let mut alpha = [Vector3::zeros(); 6];
        let mut accel = [Vector3::zeros(); 6];
        let (mut w, mut dw, mut a, mut p) = (Vector3::zeros(), Vector3::zeros(), -gravity, Vector3::zeros());
        for i in 0..6 {
            let frame = poses[i] * self.model.joints[i].origin;
            let z = frame.rotation * self.model.joints[i].axis.into_inner();
            let pi = frame.translation.vector;
            // The joint's frame moves with the parent link.
            let r = pi - p;
            a += dw.cross(&r) + w.cross(&w.cross(&r));
            dw += z * qdd[i] + w.cross(&(z * qd[i]));
            w += z * qd[i];
            (origin[i], axis[i], omega[i], alpha[i], accel[i]) = (pi, z, w, dw, a);
            p = pi;
        }
        let mut f_next = Vector3::zeros();
        let mut n_next = Vector3::zeros();
        let mut p_next = Vector3::zeros();
        let mut tau = [0.0; 6];
        for i in (0..6).rev() {
            let inertial = &self.inertials[i];
            let rotation = poses[i + 1].rotation.to_rotation_matrix();
            let com = poses[i + 1] * Point3::from(inertial.com_m);
            let c = com.coords - origin[i];
            let a_com = accel[i] + alpha[i].cross(&c) + omega[i].cross(&omega[i].cross(&c));
            let inertia = rotation * inertial.inertia * rotation.transpose();
            let force = a_com * inertial.mass_kg;
            let moment = inertia * alpha[i] + omega[i].cross(&(inertia * omega[i]));
            let mut f = force + f_next;
            let mut n = moment + n_next + c.cross(&force) + (p_next - origin[i]).cross(&f_next);
            if i == 5
                && let Some(wrench) = wrench
            {
                // The environment's push on the tool is a force the joints do not have to supply.
                let lever = wrench.point_m.coords - origin[i];
                f -= wrench.force_n;
                n -= lever.cross(&wrench.force_n) + wrench.torque_nm;
            }
            tau[i] = n.dot(&axis[i]);
            (f_next, n_next, p_next) = (f, n, origin[i]);
        }
        tau
    }

    /// Gravity torques at `q`.
    pub fn gravity_torques(&self, q: &Joints, gravity: &Vector3<f64>) -> Joints {
        self.torques(q, &[0.0; 6], &[0.0; 6], gravity, None)
    }
}

#[cfg(test)]
mod tests {
    use super::super::kr240;
    use super::*;
    use nalgebra::Isometry3;

    fn dynamics() -> Dynamics {
        let payload = Inertial {
            mass_kg: 35.0,
            com_m: Vector3::new(0.0, 0.0, 0.15),
            inertia: Matrix3::identity() * 0.4,
        };
        Dynamics::new(RobotModel::from_urdf(&kr240::urdf()).unwrap(), Some(payload))
    }

    const G: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

    /// Static torques are the gradient of the potential energy (an independent derivation).
    #[test]
    fn gravity_torques_are_the_gradient_of_potential_energy() {
        let d = dynamics();
        let q: Joints = [0.3, -1.2, 1.4, 0.4, 0.8, -0.5];
        let potential = |q: &Joints| {
            let poses = d.model().link_poses(q);
            (1..=6)
                .map(|i| {
                    -d.inertial(i).mass_kg * G.dot(&(poses[i] * Point3::from(d.inertial(i).com_m)).coords)
                })
                .sum::<f64>()
        };
        let tau = d.gravity_torques(&q, &G);
        for k in 0..6 {
            let (mut a, mut b) = (q, q);
            a[k] += 1e-6;
            b[k] -= 1e-6;
            let gradient = (potential(&a) - potential(&b)) / 2e-6;
            assert!(
                (tau[k] - gradient).abs() < 1e-4 * gradient.abs().max(1.0),
                "joint {k}: {} vs {gradient}",
                tau[k]
            );
        }
    }

    /// A static wrench on the tool maps to joint torques through the Jacobian transpose.
    #[test]
    fn tool_wrench_maps_through_the_jacobian_transpose() {
        let d = dynamics();
        let q: Joints = [-0.2, -1.0, 1.6, -0.3, 0.9, 0.2];
        let tcp = Isometry3::translation(0.0, 0.0, 0.3);
        let point = (d.model().flange_pose(&q) * tcp).translation.vector;
        let force = Vector3::new(40.0, -70.0, 25.0);
        let wrench = Wrench { force_n: force, torque_nm: Vector3::zeros(), point_m: Point3::from(point) };
        let with = d.torques(&q, &[0.0; 6], &[0.0; 6], &G, Some(&wrench));
        let without = d.gravity_torques(&q, &G);
        let jt_f = d.model().jacobian(&q, &tcp).transpose()
            * nalgebra::Vector6::new(force.x, force.y, force.z, 0.0, 0.0, 0.0);
        for k in 0..6 {
            // The joints hold against the push: the torques change by -J^T F.
            assert!((with[k] - without[k] + jt_f[k]).abs() < 1e-9, "joint {k}");
        }
    }

    /// Kinetic energy rate equals power: qd . tau(q, qd, qdd, no gravity) = d/dt (1/2 qd^T M qd).
    #[test]
    fn inertial_torques_conserve_energy() {
        let d = dynamics();
        let kinetic = |q: &Joints, qd: &Joints| {
            let h = 1e-7;
            let moved: Joints = std::array::from_fn(|k| q[k] + qd[k] * h);
            let (p0, p1) = (d.model().link_poses(q), d.model().link_poses(&moved));
            (1..=6)
                .map(|i| {
                    let c0 = p0[i] * Point3::from(d.inertial(i).com_m);
                    let c1 = p1[i] * Point3::from(d.inertial(i).com_m);
                    let v = (c1 - c0) / h;
                    let w = (p1[i].rotation * p0[i].rotation.inverse()).scaled_axis() / h;
                    let r = p0[i].rotation.to_rotation_matrix();
                    let inertia = r * d.inertial(i).inertia * r.transpose();
                    0.5 * d.inertial(i).mass_kg * v.norm_squared() + 0.5 * w.dot(&(inertia * w))
                })
                .sum::<f64>()
        };
        let q: Joints = [0.1, -1.1, 1.3, 0.2, 0.7, 0.4];
        let qd: Joints = [0.3, -0.2, 0.4, 0.5, -0.3, 0.6];
        let qdd: Joints = [0.5, 0.3, -0.4, 0.2, 0.6, -0.5];
        let tau = d.torques(&q, &qd, &qdd, &Vector3::zeros(), None);
        let power: f64 = (0..6).map(|k| tau[k] * qd[k]).sum();
        let dt = 1e-5;
        let forward: Joints = std::array::from_fn(|k| q[k] + qd[k] * dt + 0.5 * qdd[k] * dt * dt);
        let forward_v: Joints = std::array::from_fn(|k| qd[k] + qdd[k] * dt);
        let backward: Joints = std::array::from_fn(|k| q[k] - qd[k] * dt + 0.5 * qdd[k] * dt * dt);
        let backward_v: Joints = std::array::from_fn(|k| qd[k] - qdd[k] * dt);
        let rate = (kinetic(&forward, &forward_v) - kinetic(&backward, &backward_v)) / (2.0 * dt);
        // Kinetic energy by differences of poses (h = 1e-7) and of states (dt = 1e-5): ~1e-4 relative.
        assert!((power - rate).abs() < 2e-3 * power.abs().max(1.0), "{power} vs {rate}");
    }
}
