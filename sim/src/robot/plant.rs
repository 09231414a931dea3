//! The physical robot: the [`RobotModel`](crate::robot::model::RobotModel) as a rapier3d multibody.
//!
//! Each joint is a rapier revolute multibody joint whose frames reproduce the URDF's origin and axis, so
//! rapier's joint coordinate is KUKA's axis angle. The drive is modelled as it acts on the link: the motor,
//! held by its servo, winds the gearbox to `theta_m`, and the gearbox (stiffness from the facts file, with
//! some damping) pulls the link towards it: `tau = k (theta_m - q) - d qd`. Rapier integrates this spring
//! and damper implicitly, which keeps the stiff wrist stable at a 1 ms step. The joint torque the
//! controller reports is that gearbox torque. Forces of the process act on the last link at the tool tip.
//!
//! Rapier works in f32 and glam types: conversion to and from the simulator's f64 nalgebra types happens
//! here only (f32 resolves 0.2 um at 3 m and 1e-7 rad, far below what is measured).

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;

use super::dynamics::{Dynamics, Wrench};
use super::kinematics::Joints;
use crate::error::{Error, Result};

/// The revolute degree of freedom in rapier's joint coordinates (linear x, y, z, then angular x, y, z).
const ANGULAR_X: usize = 3;

/// Settings of the plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantConfig {
    /// Gearbox stiffness per joint, N m / rad.
    pub stiffness_nm_per_rad: Joints,
    /// Gearbox damping per joint, N m s / rad.
    pub damping_nm_s_per_rad: Joints,
    /// Physics step, s.
    pub step_secs: f64,
    /// Gravity in the base frame, m/s^2.
    pub gravity: Vector3<f64>,
}

/// Conversions at the rapier boundary.
fn to_rapier(p: &Isometry3<f64>) -> Pose {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

fn from_rapier(p: &Pose) -> Isometry3<f64> {
    let (t, r) = (p.translation, p.rotation);
    Isometry3::from_parts(
        Translation3::new(f64::from(t.x), f64::from(t.y), f64::from(t.z)),
        UnitQuaternion::from_quaternion(Quaternion::new(
            f64::from(r.w),
            f64::from(r.x),
            f64::from(r.y),
            f64::from(r.z),
        )),
    )
}

fn vector(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

/// The robot in rapier.
pub struct Plant {
    world: PhysicsWorld,
    links: [RigidBodyHandle; 6],
    joints: [MultibodyJointHandle; 6],
    config: PlantConfig,
    motor: Joints,
    time_secs: f64,
}

impl Plant {
    /// The robot at rest at joint angles `q0` (the bodies' poses follow from them).
    pub fn new(dynamics: &Dynamics, config: PlantConfig, q0: &Joints) -> Result<Self> {
        if !(config.step_secs > 0.0 && config.step_secs <= 0.01) {
            return Err(Error::config(
                "plant.step_secs",
                format!("{} is not in (0, 0.01] s", config.step_secs),
            ));
        }
        let model = dynamics.model();
        let mut world = PhysicsWorld::new();
        world.gravity = vector(&config.gravity);
        world.integration_parameters.dt = config.step_secs as f32;
        let base = world.insert_body(RigidBodyBuilder::fixed());
        let zero_poses = model.link_poses(&[0.0; 6]);
        let mut links = Vec::with_capacity(6);
        let mut joints = Vec::with_capacity(6);
        let mut parent = base;
        for i in 0..6 {
            let inertial = dynamics.inertial(i + 1);
            let inertia = inertial.inertia;
            // glam's Mat3 is column-major: element k is (row k % 3, column k / 3).
            let mprops = MassProperties::with_inertia_matrix(
                vector(&inertial.com_m),
                inertial.mass_kg as f32,
                Matrix::from_cols_array(&std::array::from_fn(|k| inertia[(k % 3, k / 3)] as f32)),
            );
            let body = RigidBodyBuilder::dynamic()
                .pose(to_rapier(&zero_poses[i + 1]))
                .additional_mass_properties(mprops)
                .can_sleep(false);
            let child = world.insert_body(body);
            // Rapier's revolute joint turns about its frames' x axis: rotate x onto the URDF axis.
            let joint = &model.joints[i];
            let align = UnitQuaternion::rotation_between(&Vector3::x(), &joint.axis)
                .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI));
            let align = Isometry3::from_parts(Translation3::identity(), align);
            let generic = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                .local_frame1(to_rapier(&(joint.origin * align)))
                .local_frame2(to_rapier(&align))
                .build();
            let handle = world.insert_multibody_joint(parent, child, generic).ok_or_else(|| {
                Error::BadRobot { path: None, reason: format!("rapier refused joint {}", joint.name) }
            })?;
            links.push(child);
            joints.push(handle);
            parent = child;
        }
        let links: [RigidBodyHandle; 6] = std::array::from_fn(|i| links[i]);
        let joints: [MultibodyJointHandle; 6] = std::array::from_fn(|i| joints[i]);
        let mut plant = Self { world, links, joints, config, motor: *q0, time_secs: 0.0 };
        plant.set_state(q0);
        let ndofs = plant.with_link(0, |mb, _| mb.ndofs()).unwrap_or(0);
        if ndofs != 6 {
            return Err(Error::BadRobot {
                path: None,
                reason: format!("the rapier multibody has {ndofs} degrees of freedom, not 6"),
            });
        }
        // The multibody's degrees of freedom are its links' in insertion order (the fixed root has none).
        plant.with_link(0, |mb, _| {
            for (d, value) in mb.damping_mut().iter_mut().zip(config.damping_nm_s_per_rad) {
                *d = value as f32;
            }
        });
        Ok(plant)
    }

    fn with_link<R>(&mut self, joint: usize, f: impl FnOnce(&mut Multibody, usize) -> R) -> Option<R> {
        let (mb, link_id) = self.world.multibody_joints.get_mut(self.joints[joint])?;
        Some(f(mb, link_id))
    }

    /// Puts the robot at `q` at rest, with the motors there too.
    pub fn set_state(&mut self, q: &Joints) {
        let displacement: Vec<f32> = (0..6).map(|i| (q[i] - self.joint_positions()[i]) as f32).collect();
        if let Some((mb, _)) = self.world.multibody_joints.get_mut(self.joints[0]) {
            // Settles the root type (the fixed base: no degrees of freedom) before displacing the joints.
            mb.forward_kinematics(&self.world.bodies, true);
            mb.apply_displacements(&displacement);
            mb.generalized_velocity_mut().fill(0.0);
            mb.forward_kinematics(&self.world.bodies, false);
            mb.update_rigid_bodies(&mut self.world.bodies, false);
        }
        self.motor = *q;
        self.set_motor_positions(q);
    }

    /// Winds the gearboxes towards motor angles `theta_m` (rad).
    pub fn set_motor_positions(&mut self, theta_m: &Joints) {
        self.motor = *theta_m;
        for i in 0..6 {
            let (k, rest) = (self.config.stiffness_nm_per_rad[i] as f32, theta_m[i] as f32);
            self.with_link(i, |mb, link_id| {
                if let Some(link) = mb.link_mut(link_id) {
                    link.joint.set_spring(ANGULAR_X, k, rest);
                }
            });
        }
    }

    /// Advances one step with the environment pushing on the tool (`None`: free motion).
    pub fn step(&mut self, wrench: Option<&Wrench>) -> Result<()> {
        for &handle in &self.links {
            if let Some(body) = self.world.bodies.get_mut(handle) {
                body.reset_forces(false);
                body.reset_torques(false);
            }
        }
        if let Some(w) = wrench
            && let Some(body) = self.world.bodies.get_mut(self.links[5])
        {
            body.add_force_at_point(vector(&w.force_n), vector(&w.point_m.coords), false);
            body.add_torque(vector(&w.torque_nm), false);
        }
        self.world.step();
        self.time_secs += self.config.step_secs;
        let q = self.joint_positions();
        if q.iter().chain(self.joint_velocities().iter()).any(|v| !v.is_finite()) {
            return Err(Error::Diverged { time_secs: self.time_secs, reason: format!("joint state {q:?}") });
        }
        Ok(())
    }

    /// Joint angles, rad.
    pub fn joint_positions(&self) -> Joints {
        std::array::from_fn(|i| {
            self.world
                .multibody_joints
                .get(self.joints[i])
                .and_then(|(mb, id)| mb.link(id))
                .map_or(f64::NAN, |l| f64::from(l.joint.coords()[ANGULAR_X]))
        })
    }

    /// Joint rates, rad/s.
    pub fn joint_velocities(&self) -> Joints {
        std::array::from_fn(|i| {
            self.world
                .multibody_joints
                .get(self.joints[i])
                .and_then(|(mb, id)| mb.link(id).map(|l| mb.joint_velocity(l)[0]))
                .map_or(f64::NAN, f64::from)
        })
    }

    /// The gearbox torques now, N m: what the drives report.
    pub fn joint_torques(&self) -> Joints {
        let (q, qd) = (self.joint_positions(), self.joint_velocities());
        std::array::from_fn(|i| {
            self.config.stiffness_nm_per_rad[i] * (self.motor[i] - q[i])
                - self.config.damping_nm_s_per_rad[i] * qd[i]
        })
    }

    /// `base_from_link_i` of the moving links (1..=6) as rapier has them.
    pub fn link_pose(&self, i: usize) -> Option<Isometry3<f64>> {
        self.world.bodies.get(self.links[i - 1]).map(|b| from_rapier(b.position()))
    }

    /// Simulated time, s.
    pub fn time_secs(&self) -> f64 {
        self.time_secs
    }
}

#[cfg(test)]
mod tests {
    use super::super::kr240;
    use super::super::model::{Inertial, RobotModel};
    use super::*;

    fn dynamics() -> Dynamics {
        let payload = Inertial {
            mass_kg: 35.0,
            com_m: Vector3::new(0.0, 0.0, 0.15),
            inertia: nalgebra::Matrix3::identity() * 0.4,
        };
        Dynamics::new(RobotModel::from_urdf(&kr240::urdf()).unwrap(), Some(payload))
    }

    fn config() -> PlantConfig {
        PlantConfig {
            stiffness_nm_per_rad: kr240::STIFFNESS_NM_PER_RAD,
            damping_nm_s_per_rad: [3e4, 3e4, 1.5e4, 600.0, 500.0, 150.0],
            step_secs: 1e-3,
            gravity: Vector3::new(0.0, 0.0, -9.81),
        }
    }

    #[test]
    fn starts_where_forward_kinematics_puts_it() {
        let d = dynamics();
        let q: Joints = [0.2, -1.3, 1.5, 0.3, 0.7, -0.4];
        let plant = Plant::new(&d, config(), &q).unwrap();
        let read = plant.joint_positions();
        let poses = d.model().link_poses(&q);
        for i in 0..6 {
            assert!((read[i] - q[i]).abs() < 1e-6, "joint {i}: {} vs {}", read[i], q[i]);
            let p = plant.link_pose(i + 1).unwrap();
            // f32 poses: a few micrometres at 3 m.
            assert!((p.translation.vector - poses[i + 1].translation.vector).norm() < 1e-5, "link {}", i + 1);
        }
    }

    /// Motors wound by the gravity torque over the stiffness hold the arm where it is; the gearbox torques
    /// then equal the model's gravity torques.
    #[test]
    fn gravity_feedforward_holds_the_arm() {
        let d = dynamics();
        let cfg = config();
        let q: Joints = [0.1, -1.2, 1.6, 0.2, 0.8, -0.3];
        let mut plant = Plant::new(&d, cfg, &q).unwrap();
        let tau = d.gravity_torques(&q, &cfg.gravity);
        let motor: Joints = std::array::from_fn(|i| q[i] + tau[i] / cfg.stiffness_nm_per_rad[i]);
        plant.set_motor_positions(&motor);
        for _ in 0..1500 {
            plant.step(None).unwrap();
        }
        let held = plant.joint_positions();
        let torques = plant.joint_torques();
        for i in 0..6 {
            // f32 coordinates: ~1e-6 rad; the arm settles within 1.5 s at these dampings.
            assert!((held[i] - q[i]).abs() < 2e-5, "joint {i} drifted {:e} rad", held[i] - q[i]);
            assert!(
                (torques[i] - tau[i]).abs() < 0.02 * tau[i].abs().max(50.0),
                "joint {i}: {} vs {}",
                torques[i],
                tau[i]
            );
        }
    }
}
