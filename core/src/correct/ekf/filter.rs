//! The EKF as a streaming [`Corrector`] (models and state in the parent module's docs).

use nalgebra::{Matrix6, SMatrix, SVector, Vector6};

use super::fit::{EkfModel, bias_features, quadratic_features, quadratic_jacobian};
use crate::correct::Corrector;
use crate::correct::features::{paper_outputs, pose_from_paper_outputs};
use crate::linalg::stationary_covariance;
use crate::pose::XyzRpy;
use crate::recording::Measurement;

/// State size: pose now, pose one step ago, coloured LM error.
pub const STATE: usize = 18;
type StateVector = SVector<f64, STATE>;
type StateMatrix = SMatrix<f64, STATE, STATE>;
type Observation = SMatrix<f64, 6, STATE>;

/// Scale of the process covariance in the initial pose uncertainty (the first LM pose is far less certain
/// than one step of the motion model).
const INITIAL_PROCESS_SCALE: f64 = 10.0;
/// Added to the initial covariance's diagonal to keep it positive definite.
const INITIAL_JITTER: f64 = 1e-6;

/// The EKF applied to a stream.
#[derive(Clone, Debug)]
pub struct EkfCorrector {
    model: EkfModel,
    transition: StateMatrix,
    process_noise: StateMatrix,
    drift: StateVector,
    /// `d bias / d p`: the LM error model's dependence on the position.
    bias_jacobian: Matrix6<f64>,
    lm_observation: Observation,
    state: Option<(StateVector, StateMatrix)>,
}

impl EkfCorrector {
    /// A filter with `model`, before its first sample.
    pub fn new(model: EkfModel) -> Self {
        let mut transition = StateMatrix::zeros();
        let mut process_noise = StateMatrix::zeros();
        let mut drift = StateVector::zeros();
        for axis in 0..6 {
            transition[(axis, axis)] = model.ar1[axis];
            transition[(axis, 6 + axis)] = model.ar2[axis];
            transition[(6 + axis, axis)] = 1.0;
            drift[axis] = model.intercept[axis];
        }
        transition.fixed_view_mut::<6, 6>(12, 12).copy_from(&model.error_transition);
        process_noise.fixed_view_mut::<6, 6>(0, 0).copy_from(&model.process_covariance);
        process_noise.fixed_view_mut::<6, 6>(12, 12).copy_from(&model.error_covariance);
        let mut bias_jacobian = Matrix6::zeros();
        for output in 0..6 {
            for axis in 0..3 {
                bias_jacobian[(output, axis)] = model.bias[(1 + axis, output)];
            }
        }
        let mut lm_observation = Observation::zeros();
        lm_observation.fixed_view_mut::<6, 6>(0, 0).copy_from(&(Matrix6::identity() + bias_jacobian));
        lm_observation.fixed_view_mut::<6, 6>(0, 12).copy_from(&Matrix6::identity());
        Self { model, transition, process_noise, drift, bias_jacobian, lm_observation, state: None }
    }

    /// The fitted models.
    pub fn model(&self) -> &EkfModel {
        &self.model
    }

    fn initial_state(&self, lm: &Vector6<f64>, torques: &[f64; 6]) -> (StateVector, StateMatrix) {
        let offset = self.model.bias.transpose() * bias_features(&[0.0; 3], torques);
        let inverse =
            (Matrix6::identity() + self.bias_jacobian).try_inverse().unwrap_or_else(Matrix6::identity);
        let pose = inverse * (lm - offset);
        let mut x = StateVector::zeros();
        x.fixed_rows_mut::<6>(0).copy_from(&pose);
        x.fixed_rows_mut::<6>(6).copy_from(&pose);
        let error_cov = stationary_covariance(
            &nalgebra::DMatrix::from_iterator(6, 6, self.model.error_transition.iter().copied()),
            &nalgebra::DMatrix::from_iterator(6, 6, self.model.error_covariance.iter().copied()),
        );
        let error_cov = Matrix6::from_iterator(error_cov.iter().copied());
        let pose_cov =
            inverse * error_cov * inverse.transpose() + self.model.process_covariance * INITIAL_PROCESS_SCALE;
        let cross = -(inverse * error_cov);
        let mut p = StateMatrix::zeros();
        for (r, c) in [(0, 0), (6, 6), (0, 6), (6, 0)] {
            p.fixed_view_mut::<6, 6>(r, c).copy_from(&pose_cov);
        }
        p.fixed_view_mut::<6, 6>(12, 12).copy_from(&error_cov);
        for r in [0, 6] {
            p.fixed_view_mut::<6, 6>(r, 12).copy_from(&cross);
            p.fixed_view_mut::<6, 6>(12, r).copy_from(&cross.transpose());
        }
        p += StateMatrix::identity() * INITIAL_JITTER;
        (x, p)
    }
}

/// Joseph-form update of `(x, p)` with innovation `y`, observation `h` and noise `r`; skipped (state kept)
/// if the innovation covariance cannot be factored.
fn joseph_update(
    x: &mut StateVector,
    p: &mut StateMatrix,
    y: &Vector6<f64>,
    h: &Observation,
    r: &Matrix6<f64>,
) {
    let ph_t = *p * h.transpose();
    let s = h * ph_t + r;
    let s = (s + s.transpose()) * 0.5;
    let Some(cholesky) = s.cholesky() else { return };
    // K = P H^T S^-1, from solving S K^T = H P.
    let gain = cholesky.solve(&ph_t.transpose()).transpose();
    *x += gain * y;
    let i_kh = StateMatrix::identity() - gain * h;
    let updated = i_kh * *p * i_kh.transpose() + gain * r * gain.transpose();
    *p = (updated + updated.transpose()) * 0.5;
}

impl Corrector for EkfCorrector {
    fn correct(&mut self, measurement: &Measurement) -> XyzRpy {
        let lm = Vector6::from(paper_outputs(&measurement.camera_lm));
        let torques = &measurement.torques_nm;
        let (mut x, mut p) = match self.state.take() {
            None => self.initial_state(&lm, torques),
            Some((x, p)) => {
                let p = self.transition * p * self.transition.transpose() + self.process_noise;
                (self.transition * x + self.drift, (p + p.transpose()) * 0.5)
            }
        };
        // LM update: the torques enter the LM error model as a known input.
        let predicted = x.fixed_rows::<6>(0)
            + self.model.bias.transpose() * bias_features(&[x[0], x[1], x[2]], torques)
            + x.fixed_rows::<6>(12);
        let lm_noise = Matrix6::identity() * self.model.lm_white_variance;
        joseph_update(&mut x, &mut p, &(lm - predicted), &self.lm_observation, &lm_noise);
        // Torque update, linearised at the estimate after the LM update.
        if let Some((weights, noise)) = &self.model.torque_model {
            let pose: Vector6<f64> = x.fixed_rows::<6>(0).into_owned();
            let mut h = Observation::zeros();
            h.fixed_view_mut::<6, 6>(0, 0).copy_from(&(weights.transpose() * quadratic_jacobian(&pose)));
            let predicted = weights.transpose() * quadratic_features(&pose);
            let innovation = Vector6::from_row_slice(torques) - predicted;
            joseph_update(&mut x, &mut p, &innovation, &h, noise);
        }
        if !(x.iter().all(|v| v.is_finite()) && p.iter().all(|v| v.is_finite())) {
            // A diverged filter restarts from this measurement rather than poisoning the stream.
            (x, p) = self.initial_state(&lm, torques);
        }
        let pose: [f64; 6] = std::array::from_fn(|i| x[i]);
        self.state = Some((x, p));
        pose_from_paper_outputs(&pose)
    }

    fn reset(&mut self) {
        self.state = None;
    }

    fn save(&self, dir: &std::path::Path, stem: &str) -> crate::Result<Vec<std::path::PathBuf>> {
        let path = dir.join(format!("{stem}.ekf.toml"));
        self.model.save(&path)?;
        Ok(vec![path])
    }

    fn clone_box(&self) -> Box<dyn Corrector> {
        Box::new(self.clone())
    }
}
