//! The Leica AT960 laser tracker with a T-MAC probe, and the frame chain that turns its measurement into the
//! ground-truth tool pose (paper Eqs. 11-12):
//!
//! `fb_from_tool = fb_from_tracker * tracker_from_probe * probe_from_tool`
//!
//! with FB the cell's fixed base frame, the tracker's frame L, the probe (laser target) LT on the end
//! effector and the tool S. The tracker measures `tracker_from_probe` with noise (AT960: +/-10 um; here a
//! Gaussian of 5 um per axis, so that +/-10 um holds 95 % of the time, and 0.005 deg per axis for the
//! probe's orientation). `fb_from_tracker` and `probe_from_tool` come from the cell's calibration, which may
//! be off from the truth by configured errors.

use millpose_core::random::{Stream, standard_normal};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::ChaCha8Rng;

/// Settings of the tracker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerConfig {
    /// Standard deviation of the position noise per axis, m.
    pub position_noise_m: f64,
    /// Standard deviation of the orientation noise per axis, rad.
    pub orientation_noise_rad: f64,
    /// Error of the calibrated `fb_from_tracker` (applied on the right of the truth).
    pub tracker_calibration_error: Isometry3<f64>,
    /// Error of the calibrated `probe_from_tool`.
    pub probe_calibration_error: Isometry3<f64>,
    /// Seed of the noise (the scenario's: the noise is its [`Stream::Tracker`]).
    pub seed: u64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            position_noise_m: 5e-6,
            orientation_noise_rad: 0.005f64.to_radians(),
            tracker_calibration_error: Isometry3::identity(),
            probe_calibration_error: Isometry3::identity(),
            seed: 960,
        }
    }
}

/// The tracker in its cell.
#[derive(Debug)]
pub struct Tracker {
    config: TrackerConfig,
    fb_from_tracker: Isometry3<f64>,
    calibrated_fb_from_tracker: Isometry3<f64>,
    calibrated_probe_from_tool: Isometry3<f64>,
    rng: ChaCha8Rng,
}

impl Tracker {
    /// A tracker at `fb_from_tracker` watching a probe mounted at `probe_from_tool` (the truths).
    pub fn new(
        config: TrackerConfig,
        fb_from_tracker: Isometry3<f64>,
        probe_from_tool: Isometry3<f64>,
    ) -> Self {
        Self {
            fb_from_tracker,
            calibrated_fb_from_tracker: fb_from_tracker * config.tracker_calibration_error,
            calibrated_probe_from_tool: probe_from_tool * config.probe_calibration_error,
            rng: Stream::Tracker.rng(config.seed),
            config,
        }
    }

    /// A measurement of the probe whose true pose is `fb_from_probe`: `tracker_from_probe` with noise.
    pub fn measure(&mut self, fb_from_probe: &Isometry3<f64>) -> Isometry3<f64> {
        let truth = self.fb_from_tracker.inverse() * fb_from_probe;
        let mut noise = [0.0; 6];
        for (k, n) in noise.iter_mut().enumerate() {
            let sigma = if k < 3 { self.config.position_noise_m } else { self.config.orientation_noise_rad };
            *n = sigma * standard_normal(&mut self.rng);
        }
        let dp = Vector3::new(noise[0], noise[1], noise[2]);
        let dr = UnitQuaternion::from_scaled_axis(Vector3::new(noise[3], noise[4], noise[5]));
        Isometry3::from_parts(Translation3::from(truth.translation.vector + dp), dr * truth.rotation)
    }

    /// The ground-truth tool pose from a measurement, through the calibrated chain (Eqs. 11-12).
    pub fn tool_in_fb(&self, tracker_from_probe: &Isometry3<f64>) -> Isometry3<f64> {
        self.calibrated_fb_from_tracker * tracker_from_probe * self.calibrated_probe_from_tool
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_has_the_configured_spread_and_the_chain_recovers_the_tool() {
        let fb_from_tracker = Isometry3::new(Vector3::new(3.0, -2.0, 0.4), Vector3::new(0.0, 0.0, 2.4));
        let probe_from_tool = Isometry3::translation(-0.12, 0.03, 0.2);
        let mut tracker = Tracker::new(TrackerConfig::default(), fb_from_tracker, probe_from_tool);
        let fb_from_tool = Isometry3::new(Vector3::new(0.1, 0.05, 0.02), Vector3::new(3.1, 0.1, 0.0));
        let fb_from_probe = fb_from_tool * probe_from_tool.inverse();
        let n = 4000;
        let mut sq = 0.0;
        for _ in 0..n {
            let m = tracker.measure(&fb_from_probe);
            let tool = tracker.tool_in_fb(&m);
            sq += (m.translation.vector - (fb_from_tracker.inverse() * fb_from_probe).translation.vector)
                .norm_squared();
            // The orientation noise moves the tool tip 0.2 m from the probe by ~1.7e-5 m per axis.
            assert!((tool.translation.vector - fb_from_tool.translation.vector).norm() < 1e-4);
        }
        let sigma = (sq / (3.0 * n as f64)).sqrt();
        // 4000 x 3 draws: the estimate is within 3 % of 5 um.
        assert!((sigma - 5e-6).abs() < 0.15e-6, "{sigma}");
    }

    #[test]
    fn same_seed_same_measurements() {
        let pose = Isometry3::translation(1.0, 2.0, 3.0);
        let mut a = Tracker::new(TrackerConfig::default(), Isometry3::identity(), Isometry3::identity());
        let mut b = Tracker::new(TrackerConfig::default(), Isometry3::identity(), Isometry3::identity());
        for _ in 0..10 {
            assert_eq!(a.measure(&pose), b.measure(&pose));
        }
    }
}
