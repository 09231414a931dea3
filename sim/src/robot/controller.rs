//! The joint controller: every control period it takes the desired joint trajectory and winds each motor
//! so that the gearbox delivers the model's inverse-dynamics torque at the desired state,
//! `theta_m = q_d + (tau_ff + d qd_d) / k` with `tau_ff` from [`Dynamics::torques`] (gravity, inertia,
//! Coriolis; the process forces are not known to it). The link then follows the path up to the gearbox's
//! compliance: under a cutting force it deflects by about `K^-1 J^T F`, as a real arm does.
//!
//! The drives' torque reports are the gearbox torques with sensor noise, read out at the controller's
//! reporting rate (10 Hz in the paper's cell).

use millpose_core::random::standard_normal;
use nalgebra::Vector3;
use rand::rngs::ChaCha8Rng;

use super::dynamics::Dynamics;
use super::kinematics::Joints;
use super::plant::PlantConfig;

/// Settings of the controller and its torque reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerConfig {
    /// Control rate, Hz (the plant steps once per control period).
    pub rate_hz: f64,
    /// Standard deviation of the reported torques' noise per joint, N m.
    pub torque_noise_nm: Joints,
    /// Include the inertial and Coriolis terms in the feedforward (gravity is always included).
    pub inertial_feedforward: bool,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self { rate_hz: 1000.0, torque_noise_nm: [4.0, 6.0, 5.0, 1.5, 1.5, 1.0], inertial_feedforward: true }
    }
}

/// The controller.
#[derive(Clone, Debug)]
pub struct Controller {
    config: ControllerConfig,
    stiffness: Joints,
    damping: Joints,
    gravity: Vector3<f64>,
}

impl Controller {
    /// A controller for a plant with `plant` gearboxes.
    pub fn new(config: ControllerConfig, plant: &PlantConfig) -> Self {
        Self {
            config,
            stiffness: plant.stiffness_nm_per_rad,
            damping: plant.damping_nm_s_per_rad,
            gravity: plant.gravity,
        }
    }

    /// The settings.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// Motor angles for the desired state `(q, qd, qdd)`.
    pub fn motor_angles(&self, dynamics: &Dynamics, q: &Joints, qd: &Joints, qdd: &Joints) -> Joints {
        let tau = if self.config.inertial_feedforward {
            dynamics.torques(q, qd, qdd, &self.gravity, None)
        } else {
            dynamics.gravity_torques(q, &self.gravity)
        };
        std::array::from_fn(|i| q[i] + (tau[i] + self.damping[i] * qd[i]) / self.stiffness[i])
    }

    /// A torque report: the true gearbox torques with the drives' noise.
    pub fn report(&self, torques_nm: &Joints, rng: &mut ChaCha8Rng) -> Joints {
        std::array::from_fn(|i| torques_nm[i] + self.config.torque_noise_nm[i] * standard_normal(rng))
    }
}
