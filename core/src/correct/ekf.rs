//! An extended Kalman filter baseline that uses the LM pose and the joint torques as measurements.
//!
//! Units are the paper's (mm, deg, N m; see [`features`](crate::correct::features)). Everything is fitted on
//! the training rows only ([`fit::EkfModel::fit`]); the filter is causal.
//!
//! State (18): `x = [p_t (6), p_{t-1} (6), c_t (6)]`, the true pose now and one sample ago, and the
//! camera's coloured LM error.
//! - Process: per axis an AR(2) model with intercept fitted on the training truth,
//!   `p_t = C + a1 p_{t-1} + a2 p_{t-2} + w` (positions come out near constant velocity with damping;
//!   orientations, nearly fixed in milling, are pulled back towards their training mean), `w ~ N(0, Qp)`
//!   with `Qp` the residual covariance; the error follows a full VAR(1), `c_t = Ac c_{t-1} + v`, fitted on the
//!   training residual of the LM error model below (the cross-coupling between translation and rotation
//!   error matters). `Ac` is capped at spectral radius 0.98.
//! - LM measurement: `z_lm = p + B^T [1, p_xyz, tau] + c + r`: the LM error is a linear function of the
//!   position and the torques (fitted by least squares on the training rows) plus the coloured error;
//!   `r ~ N(0, 1e-4 I)` only keeps the update well posed, all the randomness sits in `c`.
//! - Torque measurement (the "extended" part): `tau = Wt^T q(p) + n` with `q(p)` the 28 quadratic monomials
//!   of the pose (gravity dominates the torques and depends on the configuration), linearised at the
//!   estimate after the LM update. `n`'s covariance is the long-run covariance `(I - A)^-1 S (I - A)^-T` of
//!   a VAR(1) on out-of-fold residuals (fit on one half of the training rows, residuals on the other, both
//!   ways, averaged): the in-sample residual covariance is ten to twenty times too optimistic because the
//!   residuals are autocorrelated.
//!
//! Updates use the Joseph form with symmetrisation, gains come from solving with the innovation covariance.
//! The filter starts at the first sample it sees: `p` from inverting the LM model with `c = 0`, `c`'s
//! covariance the VAR(1)'s stationary covariance.

pub mod file;
pub mod filter;
pub mod fit;

use crate::Result;
use crate::correct::{Corrector, Method, MethodName};
use crate::progress::Progress;
use crate::recording::Sample;

/// Settings of the EKF baseline.
#[derive(Clone, Debug, PartialEq)]
pub struct EkfConfig {
    /// Use the torque measurement (off: torques only enter the LM error model).
    pub torque_measurement: bool,
    /// Variance of the white part of the LM measurement noise (mm^2 and deg^2).
    pub lm_white_variance: f64,
    /// Largest spectral radius allowed for the coloured-error transition.
    pub max_error_spectral_radius: f64,
}

impl Default for EkfConfig {
    fn default() -> Self {
        Self { torque_measurement: true, lm_white_variance: 1e-4, max_error_spectral_radius: 0.98 }
    }
}

/// The EKF baseline method.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Ekf {
    /// Settings.
    pub config: EkfConfig,
}

impl Method for Ekf {
    fn name(&self) -> MethodName {
        MethodName::Ekf
    }

    /// Enough rows for the 28-column torque model on each half of the training rows.
    fn min_training_rows(&self) -> usize {
        2 * (fit::QUADRATIC_FEATURES + 2)
    }

    fn train(&self, training: &[Sample], _progress: &dyn Progress) -> Result<Box<dyn Corrector>> {
        let model = fit::EkfModel::fit(training, &self.config)?;
        Ok(Box::new(filter::EkfCorrector::new(model)))
    }
}
