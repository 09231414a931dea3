//! The LSTM's inputs and targets in the dataset's units (mm, deg, N m), and their standardisation.
//!
//! Inputs per time step (18): the LM pose row `[Tx Ty Tz (mm), roll pitch yaw (deg)]`, the torques
//! `tau1..tau6 (N m)`, and the LM step `LM_t - LM_{t-1}` (zero at the first sample of a stream). Target: the
//! correction `truth - LM` (6). Angle differences are wrapped into (-180, 180] degrees, as the metric
//! ([`axis_errors`](crate::eval::metric::axis_errors)) wraps them, so that an angle crossing +-180 deg
//! does not look like a huge step or a huge correction.

use crate::correct::features::{INPUT_NAMES, OUTPUTS};
use crate::pose::XyzRpy;
use crate::recording::{JOINTS, Measurement};

/// Inputs per time step.
pub const FEATURES: usize = 2 * OUTPUTS + JOINTS;

/// Names of the inputs, in order.
pub const FEATURE_NAMES: [&str; FEATURES] = [
    "Tx", "Ty", "Tz", "roll", "pitch", "yaw", "tau1", "tau2", "tau3", "tau4", "tau5", "tau6", "dTx", "dTy",
    "dTz", "droll", "dpitch", "dyaw",
];

/// The inputs that training leaves without noise: the LM angles and their steps (they are tiny and
/// informative; noise on them only hurt in the prototype).
pub const NOISELESS_FEATURES: [usize; 6] = [3, 4, 5, 15, 16, 17];

const _: () = assert!(INPUT_NAMES.len() + OUTPUTS == FEATURES);

/// `angle_deg` wrapped into (-180, 180]; exact for angles already inside.
pub fn wrap_deg(angle_deg: f64) -> f64 {
    if angle_deg > -180.0 && angle_deg <= 180.0 {
        return angle_deg;
    }
    let wrapped = angle_deg - 360.0 * ((angle_deg + 180.0) / 360.0).floor();
    if wrapped <= -180.0 { wrapped + 360.0 } else { wrapped }
}

/// `a - b` for two pose rows, the angles wrapped.
pub fn row_difference(a: &[f64; OUTPUTS], b: &[f64; OUTPUTS]) -> [f64; OUTPUTS] {
    std::array::from_fn(|k| if k < 3 { a[k] - b[k] } else { wrap_deg(a[k] - b[k]) })
}

/// The training target of one sample: `truth - LM` in dataset units, the angles wrapped.
pub fn residual(truth: &XyzRpy, camera_lm: &XyzRpy) -> [f64; OUTPUTS] {
    row_difference(&truth.to_dataset_row(), &camera_lm.to_dataset_row())
}

/// Builds the inputs of a stream, one measurement at a time (it remembers the previous LM pose).
#[derive(Clone, Debug, Default)]
pub struct FeatureStream {
    previous_lm: Option<[f64; OUTPUTS]>,
}

impl FeatureStream {
    /// A stream before its first sample.
    pub fn new() -> Self {
        Self::default()
    }

    /// The inputs of the next measurement.
    pub fn push(&mut self, measurement: &Measurement) -> [f64; FEATURES] {
        let lm = measurement.camera_lm.to_dataset_row();
        let step = self.previous_lm.map_or([0.0; OUTPUTS], |previous| row_difference(&lm, &previous));
        self.previous_lm = Some(lm);
        let mut x = [0.0; FEATURES];
        x[..OUTPUTS].copy_from_slice(&lm);
        x[OUTPUTS..OUTPUTS + JOINTS].copy_from_slice(&measurement.torques_nm);
        x[OUTPUTS + JOINTS..].copy_from_slice(&step);
        x
    }

    /// Forgets the previous LM pose: the next step is zero.
    pub fn clear(&mut self) {
        self.previous_lm = None;
    }
}

/// Standardisation `(x - mean) / scale` with statistics of training rows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Standardiser<const N: usize> {
    /// Mean of each column.
    pub mean: [f64; N],
    /// Population standard deviation of each column (1 where a column is constant).
    pub scale: [f64; N],
}

impl<const N: usize> Standardiser<N> {
    /// Mean and population standard deviation of the columns of `rows` (two passes; a column whose
    /// deviation is below 1e-9 of its units gets scale 1, so that it is only centred).
    pub fn fit(rows: &[[f64; N]]) -> Self {
        let n = rows.len().max(1) as f64;
        let mean: [f64; N] = std::array::from_fn(|k| rows.iter().map(|r| r[k]).sum::<f64>() / n);
        let scale = std::array::from_fn(|k| {
            let var = rows.iter().map(|r| (r[k] - mean[k]).powi(2)).sum::<f64>() / n;
            let std = var.sqrt();
            if std > 1e-9 { std } else { 1.0 }
        });
        Self { mean, scale }
    }

    /// `(x - mean) / scale`.
    pub fn standardise(&self, x: &[f64; N]) -> [f64; N] {
        std::array::from_fn(|k| (x[k] - self.mean[k]) / self.scale[k])
    }

    /// `z * scale + mean`.
    pub fn restore(&self, z: &[f64; N]) -> [f64; N] {
        std::array::from_fn(|k| z[k] * self.scale[k] + self.mean[k])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn wrap_keeps_inside_values_exactly_and_wraps_outside() {
        assert_eq!(wrap_deg(0.123), 0.123);
        assert_eq!(wrap_deg(180.0), 180.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert!((wrap_deg(358.0) + 2.0).abs() < 1e-12);
        assert!((wrap_deg(-541.0) - 179.0).abs() < 1e-12);
    }

    #[test]
    fn stream_steps_start_at_zero_and_wrap() {
        let lm = |yaw_deg: f64| Measurement {
            camera_lm: XyzRpy::from_dataset_row(&[1.0, 2.0, 3.0, 0.0, 0.0, yaw_deg]),
            torques_nm: [7.0; JOINTS],
        };
        let mut stream = FeatureStream::new();
        let first = stream.push(&lm(179.0));
        assert!(first[12..].iter().all(|&d| d == 0.0));
        assert_eq!(first[6..12], [7.0; JOINTS]);
        let second = stream.push(&lm(-179.0));
        assert!((second[17] - 2.0).abs() < 1e-9, "{}", second[17]);
        stream.clear();
        assert!(stream.push(&lm(10.0))[12..].iter().all(|&d| d == 0.0));
        let truth = XyzRpy::new(Vector3::zeros(), Vector3::new(0.0, 0.0, (-179.5f64).to_radians()));
        let camera = XyzRpy::new(Vector3::zeros(), Vector3::new(0.0, 0.0, 179.5f64.to_radians()));
        assert!((residual(&truth, &camera)[5] - 1.0).abs() < 1e-9);
    }

    #[test]
    fn standardiser_centres_scales_and_restores() {
        let rows = [[1.0, 5.0], [3.0, 5.0]];
        let s = Standardiser::fit(&rows);
        assert_eq!(s.mean, [2.0, 5.0]);
        assert_eq!(s.scale, [1.0, 1.0]);
        assert_eq!(s.standardise(&[3.0, 6.0]), [1.0, 1.0]);
        assert_eq!(s.restore(&[1.0, 1.0]), [3.0, 6.0]);
    }
}
