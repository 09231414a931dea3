//! Fitting the EKF's models on the training rows (see the parent module for the models).

use nalgebra::{DMatrix, Matrix6, SMatrix, Vector6};

use super::EkfConfig;
use crate::correct::features::{OUTPUTS, paper_outputs};
use crate::linalg::{covariance, fit_var1, lstsq, stabilise};
use crate::recording::{JOINTS, Sample};
use crate::{Error, Result};

/// Monomials of the torque model: 1, the 6 pose coordinates, and their 21 products `p_i p_j`, `i <= j`.
pub const QUADRATIC_FEATURES: usize = 28;
/// Regressors of the LM error model: 1, the position (3), the torques (6).
pub const BIAS_FEATURES: usize = 10;
/// Spectral-radius cap of the torque-residual VAR(1) whose long-run covariance is the torque noise.
const ERROR_RADIUS_FOR_LONG_RUN: f64 = 0.98;

/// The fitted models of the EKF.
#[derive(Clone, Debug, PartialEq)]
pub struct EkfModel {
    /// Process: intercept `C` of the per-axis AR(2).
    pub intercept: Vector6<f64>,
    /// Process: first AR coefficient per axis.
    pub ar1: Vector6<f64>,
    /// Process: second AR coefficient per axis.
    pub ar2: Vector6<f64>,
    /// Process noise covariance `Qp` of the pose.
    pub process_covariance: Matrix6<f64>,
    /// LM error model `B` (rows: 1, x, y, z, tau1..6; columns: pose axes).
    pub bias: SMatrix<f64, BIAS_FEATURES, OUTPUTS>,
    /// Coloured LM error transition `Ac`.
    pub error_transition: Matrix6<f64>,
    /// Coloured LM error innovation covariance `Qc`.
    pub error_covariance: Matrix6<f64>,
    /// Torque model `Wt` over [`quadratic_features`] and its noise covariance, if used.
    pub torque_model: Option<(SMatrix<f64, QUADRATIC_FEATURES, JOINTS>, Matrix6<f64>)>,
    /// Variance of the white LM measurement noise.
    pub lm_white_variance: f64,
}

/// The torque model's monomials of pose `p`.
pub fn quadratic_features(p: &Vector6<f64>) -> SMatrix<f64, QUADRATIC_FEATURES, 1> {
    let mut q = SMatrix::<f64, QUADRATIC_FEATURES, 1>::zeros();
    q[0] = 1.0;
    for i in 0..6 {
        q[1 + i] = p[i];
    }
    let mut at = 7;
    for i in 0..6 {
        for j in i..6 {
            q[at] = p[i] * p[j];
            at += 1;
        }
    }
    q
}

/// Jacobian of [`quadratic_features`] with respect to `p`.
pub fn quadratic_jacobian(p: &Vector6<f64>) -> SMatrix<f64, QUADRATIC_FEATURES, 6> {
    let mut j = SMatrix::<f64, QUADRATIC_FEATURES, 6>::zeros();
    for i in 0..6 {
        j[(1 + i, i)] = 1.0;
    }
    let mut at = 7;
    for a in 0..6 {
        for b in a..6 {
            j[(at, a)] += p[b];
            j[(at, b)] += p[a];
            at += 1;
        }
    }
    j
}

/// The LM error model's regressors.
pub fn bias_features(position_mm: &[f64], torques_nm: &[f64; JOINTS]) -> SMatrix<f64, BIAS_FEATURES, 1> {
    let mut f = SMatrix::<f64, BIAS_FEATURES, 1>::zeros();
    f[0] = 1.0;
    for i in 0..3 {
        f[1 + i] = position_mm[i];
    }
    for i in 0..JOINTS {
        f[4 + i] = torques_nm[i];
    }
    f
}

fn fixed<const R: usize, const C: usize>(m: &DMatrix<f64>) -> SMatrix<f64, R, C> {
    SMatrix::<f64, R, C>::from_fn(|r, c| m[(r, c)])
}

impl EkfModel {
    /// Fits every model on `training` (oldest first).
    pub fn fit(training: &[Sample], config: &EkfConfig) -> Result<Self> {
        let k = training.len();
        let required = 2 * (QUADRATIC_FEATURES + 2);
        if k < required {
            return Err(Error::TooFewRows {
                what: "fitting the EKF's models".to_string(),
                required,
                actual: k,
            });
        }
        let truth: Vec<[f64; 6]> = training.iter().map(|s| paper_outputs(&s.truth)).collect();
        let lm: Vec<[f64; 6]> = training.iter().map(|s| paper_outputs(&s.camera_lm)).collect();

        // Process: per-axis AR(2) with intercept.
        let mut intercept = Vector6::zeros();
        let mut ar1 = Vector6::zeros();
        let mut ar2 = Vector6::zeros();
        let mut process_residuals = DMatrix::zeros(k - 2, 6);
        for axis in 0..6 {
            let x = DMatrix::from_fn(k - 2, 3, |r, c| [1.0, truth[r + 1][axis], truth[r][axis]][c]);
            let y = DMatrix::from_fn(k - 2, 1, |r, _| truth[r + 2][axis]);
            let w = lstsq(&x, &y, "the EKF's AR(2) process model")?;
            intercept[axis] = w[0];
            ar1[axis] = w[1];
            ar2[axis] = w[2];
            let residual = &y - &x * &w;
            process_residuals.set_column(axis, &residual.column(0));
        }
        let process_covariance = fixed::<6, 6>(&covariance(&process_residuals));

        // LM error model and its coloured residual.
        let xb = DMatrix::from_fn(k, BIAS_FEATURES, |r, c| {
            bias_features(&truth[r][..3], &training[r].torques_nm)[c]
        });
        let errors = DMatrix::from_fn(k, 6, |r, c| lm[r][c] - truth[r][c]);
        let bias = lstsq(&xb, &errors, "the EKF's LM error model")?;
        let residual = &errors - &xb * &bias;
        let var = fit_var1(&residual, "the EKF's coloured LM error")?;
        let error_transition = fixed::<6, 6>(&stabilise(&var.transition, config.max_error_spectral_radius));

        let torque_model =
            if config.torque_measurement { Some(fit_torque_model(training, &truth)?) } else { None };
        let model = Self {
            intercept,
            ar1,
            ar2,
            process_covariance,
            bias: fixed(&bias),
            error_transition,
            error_covariance: fixed::<6, 6>(&var.innovation_covariance),
            torque_model,
            lm_white_variance: config.lm_white_variance,
        };
        Ok(model)
    }
}

/// The torque model on all training rows, and its out-of-fold long-run noise covariance.
fn fit_torque_model(
    training: &[Sample],
    truth: &[[f64; 6]],
) -> Result<(SMatrix<f64, QUADRATIC_FEATURES, JOINTS>, Matrix6<f64>)> {
    let features = |rows: std::ops::Range<usize>| {
        DMatrix::from_fn(rows.len(), QUADRATIC_FEATURES, |r, c| {
            quadratic_features(&Vector6::from_row_slice(&truth[rows.start + r]))[c]
        })
    };
    let torques = |rows: std::ops::Range<usize>| {
        DMatrix::from_fn(rows.len(), JOINTS, |r, c| training[rows.start + r].torques_nm[c])
    };
    let k = training.len();
    let what = "the EKF's torque model";
    let w = lstsq(&features(0..k), &torques(0..k), what)?;
    let half = k / 2;
    let mut long_run = DMatrix::zeros(JOINTS, JOINTS);
    for (fit_rows, test_rows) in [(0..half, half..k), (half..k, 0..half)] {
        let w_fold = lstsq(&features(fit_rows.clone()), &torques(fit_rows), what)?;
        let residual = torques(test_rows.clone()) - features(test_rows) * w_fold;
        let var = fit_var1(&residual, "the EKF's torque noise model")?;
        // Capped like the LM error so that (I - A) stays invertible.
        let a = stabilise(&var.transition, ERROR_RADIUS_FOR_LONG_RUN);
        let inverse =
            (DMatrix::identity(JOINTS, JOINTS) - a).try_inverse().ok_or_else(|| Error::Numerical {
                what: "the EKF's torque noise model".to_string(),
                reason: "I - A is singular".to_string(),
            })?;
        long_run += &inverse * &var.innovation_covariance * inverse.transpose() * 0.5;
    }
    let long_run = (&long_run + long_run.transpose()) * 0.5;
    Ok((fixed(&w), fixed(&long_run)))
}
