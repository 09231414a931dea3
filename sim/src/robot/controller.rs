//! The joint controller: every control period it takes the desired joint trajectory and winds each motor
//! so that the gearbox delivers the model's inverse-dynamics torque at the desired state,
//! `theta_m = q_d + (tau_ff + d qd_d) / k` with `tau_ff` from [`Dynamics::torques`] (gravity, inertia,
//! Coriolis; the process forces are not known to it). The link then follows the path up to the gearbox's
//! compliance: under a cutting force it deflects by about `K^-1 J^T F`, as a real arm does.
//!
//! The drives' torque reports are the gearbox torques plus the drive train's friction (Coulomb, whose sign
//! follows the direction of motion, and viscous: the report comes from the motor's current, which overcomes
//! it), with sensor noise, read out at the controller's reporting rate (10 Hz in the paper's cell). A2's
//! counterbalance (the KR240's hydropneumatic cylinder between the base and link 2) carries a share of the
//! arm's weight moment about A2 beside the gearbox, so A2's gearbox, and its report, carry only the rest. The
//! link moves as without it: the feedforward winds the motor for what its gearbox carries.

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
    /// Coulomb friction of each drive train at the joint, N m: in the reports, not in the link's motion.
    pub coulomb_friction_nm: Joints,
    /// Viscous friction of each drive train, N m s / rad.
    pub viscous_friction_nm_s_per_rad: Joints,
    /// The joint rate over which the Coulomb friction changes sign, rad/s.
    pub friction_transition_rad_s: f64,
    /// Share of A2's gravity torque that its counterbalance carries, in [0, 1] (0: none).
    pub counterbalance_share: f64,
    /// Include the inertial and Coriolis terms in the feedforward (gravity is always included).
    pub inertial_feedforward: bool,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            torque_noise_nm: [4.0, 6.0, 5.0, 1.5, 1.5, 1.0],
            coulomb_friction_nm: [0.0; 6],
            viscous_friction_nm_s_per_rad: [0.0; 6],
            friction_transition_rad_s: 1e-4,
            counterbalance_share: 0.0,
            inertial_feedforward: true,
        }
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

    /// A torque report at joint rates `qd` (rad/s): the torques the joints transmit (`torques_nm`, what a
    /// gearbox without a counterbalance would carry), less what A2's counterbalance takes of the gravity
    /// torques `gravity_nm` at the link's angles, plus the friction of the drive train the motor overcomes
    /// (the report comes from the motor's current), with the drives' noise.
    pub fn report(
        &self,
        torques_nm: &Joints,
        gravity_nm: &Joints,
        qd: &Joints,
        rng: &mut ChaCha8Rng,
    ) -> Joints {
        let c = &self.config;
        std::array::from_fn(|i| {
            let friction = c.coulomb_friction_nm[i] * (qd[i] / c.friction_transition_rad_s).tanh()
                + c.viscous_friction_nm_s_per_rad[i] * qd[i];
            let counterbalance = if i == 1 { c.counterbalance_share * gravity_nm[i] } else { 0.0 };
            torques_nm[i] - counterbalance + friction + c.torque_noise_nm[i] * standard_normal(rng)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A controller with `config` on stiff gearboxes, for its reports alone.
    fn reporting(config: ControllerConfig) -> Controller {
        let plant = PlantConfig {
            stiffness_nm_per_rad: [1e7; 6],
            damping_nm_s_per_rad: [1.0; 6],
            step_secs: 1e-3,
            gravity: Vector3::zeros(),
        };
        Controller::new(config, &plant)
    }

    #[test]
    fn reports_carry_the_drive_trains_friction_with_the_direction_of_motion() {
        let config = ControllerConfig {
            torque_noise_nm: [0.0; 6],
            coulomb_friction_nm: [100.0, 200.0, 0.0, 0.0, 0.0, 10.0],
            viscous_friction_nm_s_per_rad: [0.0, 0.0, 50.0, 0.0, 0.0, 0.0],
            friction_transition_rad_s: 1e-3,
            ..ControllerConfig::default()
        };
        let controller = reporting(config);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let gearbox = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let none = [0.0; 6];
        let moving = controller.report(&gearbox, &none, &[0.1, -0.1, 0.2, 0.0, 0.0, 5e-4], &mut rng);
        assert!((moving[0] - 101.0).abs() < 1e-9 && (moving[1] + 198.0).abs() < 1e-9, "{moving:?}");
        assert!((moving[2] - 13.0).abs() < 1e-9 && moving[3] == 4.0, "{moving:?}");
        // Within the transition the Coulomb term is a smooth share of its size.
        assert!((moving[5] - (6.0 + 10.0 * 0.5f64.tanh())).abs() < 1e-9, "{moving:?}");
        assert_eq!(controller.report(&gearbox, &none, &[0.0; 6], &mut rng), gearbox);
    }

    #[test]
    fn the_counterbalance_takes_its_share_of_a2s_gravity_torque_only() {
        let config = ControllerConfig {
            torque_noise_nm: [0.0; 6],
            counterbalance_share: 0.9,
            ..ControllerConfig::default()
        };
        let controller = reporting(config);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let transmitted = [10.0, -2500.0, -1500.0, 4.0, 5.0, 6.0];
        let gravity = [0.0, -2400.0, -1400.0, 1.0, 2.0, 0.0];
        let report = controller.report(&transmitted, &gravity, &[0.0; 6], &mut rng);
        // A2: -2500 + 0.9 * 2400 = -340; the other joints as transmitted.
        assert!((report[1] + 340.0).abs() < 1e-9, "{report:?}");
        assert_eq!([report[0], report[2], report[3], report[4], report[5]], [10.0, -1500.0, 4.0, 5.0, 6.0]);
    }
}
