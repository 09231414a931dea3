//! Error metrics: the paper's, and per-sample statistics beside it.
//!
//! The paper's metric (verified to reproduce every LM row of its Tables 7-12 on the public dataset): for
//! one validation split, `E_T = sqrt(mean|ex|^2 + mean|ey|^2 + mean|ez|^2)`, the norm of the vector of
//! per-axis mean absolute errors (mm), and `E_R` the same over roll, pitch, yaw (deg); the "std" figures are
//! the norm of the per-axis standard deviations of |e| (population, divided by N). Angle errors are wrapped
//! into (-180, 180] degrees before taking their absolute value.
//!
//! Because the paper's metric hides outliers, [`PerSampleStats`] gives the mean, median, p95 and max of the
//! Euclidean position error and of the geodesic rotation error of each sample.

use crate::pose::{MM_PER_M, XyzRpy, rotation_angle_between_rad, wrap_angle_rad};
use crate::stats::quantile_linear;

/// The paper's figures for one series.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PaperMetric {
    /// Norm of the per-axis mean absolute position errors, mm.
    pub et_mm: f64,
    /// Norm of the per-axis mean absolute angle errors, degrees.
    pub er_deg: f64,
    /// Norm of the per-axis standard deviations of the absolute position errors, mm.
    pub et_std_mm: f64,
    /// Norm of the per-axis standard deviations of the absolute angle errors, degrees.
    pub er_std_deg: f64,
}

/// Summary statistics of a per-sample error.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Summary {
    /// Mean.
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// 95th percentile (linear interpolation between order statistics).
    pub p95: f64,
    /// Maximum.
    pub max: f64,
}

/// Per-sample error statistics.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PerSampleStats {
    /// Euclidean position error, mm.
    pub position_mm: Summary,
    /// Geodesic rotation error (angle of `truth^-1 * estimate`), degrees.
    pub rotation_deg: Summary,
}

/// Per-axis errors of one sample in report units: `[ex, ey, ez (mm), eroll, epitch, eyaw (deg)]`.
pub fn axis_errors(estimate: &XyzRpy, truth: &XyzRpy) -> [f64; 6] {
    let dp = (estimate.position_m - truth.position_m) * MM_PER_M;
    let da = |i: usize| wrap_angle_rad(estimate.rpy_rad[i] - truth.rpy_rad[i]).to_degrees();
    [dp.x, dp.y, dp.z, da(0), da(1), da(2)]
}

/// The paper's metric over paired estimates and truths (empty input gives zeros).
pub fn paper_metric(estimates: &[XyzRpy], truths: &[XyzRpy]) -> PaperMetric {
    let n = estimates.len().min(truths.len());
    if n == 0 {
        return PaperMetric::default();
    }
    let mut sum = [0.0f64; 6];
    let mut sum_sq = [0.0f64; 6];
    for (e, t) in estimates.iter().zip(truths) {
        for (axis, err) in axis_errors(e, t).into_iter().enumerate() {
            sum[axis] += err.abs();
            sum_sq[axis] += err * err;
        }
    }
    let count = n as f64;
    let mean: [f64; 6] = std::array::from_fn(|a| sum[a] / count);
    // Variance of |e| = E[e^2] - E[|e|]^2 (clamped: rounding can make it slightly negative).
    let std: [f64; 6] = std::array::from_fn(|a| (sum_sq[a] / count - mean[a] * mean[a]).max(0.0).sqrt());
    let norm3 = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    PaperMetric {
        et_mm: norm3(&mean[..3]),
        er_deg: norm3(&mean[3..]),
        et_std_mm: norm3(&std[..3]),
        er_std_deg: norm3(&std[3..]),
    }
}

/// Per-sample statistics over paired estimates and truths.
pub fn per_sample_stats(estimates: &[XyzRpy], truths: &[XyzRpy]) -> PerSampleStats {
    let mut position: Vec<f64> =
        estimates.iter().zip(truths).map(|(e, t)| (e.position_m - t.position_m).norm() * MM_PER_M).collect();
    let mut rotation: Vec<f64> = estimates
        .iter()
        .zip(truths)
        .map(|(e, t)| rotation_angle_between_rad(&t.rotation(), &e.rotation()).to_degrees())
        .collect();
    PerSampleStats { position_mm: summarise(&mut position), rotation_deg: summarise(&mut rotation) }
}

/// Summary of `values` (sorted in place; NaNs sort last). Empty input gives zeros.
pub fn summarise(values: &mut [f64]) -> Summary {
    if values.is_empty() {
        return Summary::default();
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    let mean = values.iter().sum::<f64>() / n as f64;
    Summary {
        mean,
        median: quantile_linear(values, 0.5),
        p95: quantile_linear(values, 0.95),
        max: values[n - 1],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn pose(row: [f64; 6]) -> XyzRpy {
        XyzRpy::from_dataset_row(&row)
    }

    #[test]
    fn paper_metric_is_norm_of_per_axis_mean_absolute_errors() {
        let truth = vec![pose([0.0; 6]); 2];
        // x errors +3 and -1 (mean |e| = 2), y 0, z errors 0 and 2 (mean 1); angles: roll 1 and -1 deg.
        let est = vec![pose([3.0, 0.0, 0.0, 1.0, 0.0, 0.0]), pose([-1.0, 0.0, 2.0, -1.0, 0.0, 0.0])];
        let m = paper_metric(&est, &truth);
        assert!((m.et_mm - 5f64.sqrt()).abs() < 1e-12, "{m:?}");
        assert!((m.er_deg - 1.0).abs() < 1e-12);
        // std of |ex| = {3, 1} is 1, of |ez| = {0, 2} is 1; angles have equal |e| so std 0.
        assert!((m.et_std_mm - 2f64.sqrt()).abs() < 1e-12);
        assert!(m.er_std_deg.abs() < 1e-6);
    }

    #[test]
    fn angle_errors_wrap() {
        let truth = [pose([0.0, 0.0, 0.0, 179.0, 0.0, 0.0])];
        let est = [pose([0.0, 0.0, 0.0, -179.0, 0.0, 0.0])];
        assert!((paper_metric(&est, &truth).er_deg - 2.0).abs() < 1e-9);
    }

    #[test]
    fn per_sample_stats_use_euclidean_and_geodesic_errors() {
        let truth = vec![XyzRpy::new(Vector3::zeros(), Vector3::zeros()); 3];
        let est = vec![
            XyzRpy::new(Vector3::new(0.003, 0.004, 0.0), Vector3::new(0.0, 0.0, 0.1)),
            XyzRpy::new(Vector3::new(0.0, 0.0, 0.001), Vector3::zeros()),
            XyzRpy::new(Vector3::new(0.0, 0.0, 0.002), Vector3::zeros()),
        ];
        let s = per_sample_stats(&est, &truth);
        assert!((s.position_mm.max - 5.0).abs() < 1e-9);
        assert!((s.position_mm.median - 2.0).abs() < 1e-9);
        assert!((s.position_mm.mean - 8.0 / 3.0).abs() < 1e-9);
        // p95 between the 2nd and 3rd order statistics: 2 + 0.9 * (5 - 2).
        assert!((s.position_mm.p95 - 4.7).abs() < 1e-9);
        assert!((s.rotation_deg.max - 0.1f64.to_degrees()).abs() < 1e-9);
    }

    #[test]
    fn empty_inputs_give_zeros() {
        assert_eq!(paper_metric(&[], &[]), PaperMetric::default());
        assert_eq!(summarise(&mut []), Summary::default());
    }
}
