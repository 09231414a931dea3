//! The statistics of a recording's LM pose error that tell a real cell's recording from the twin's: how much
//! of the error a bias, a linear map of the pose, or of the pose and torques removes, how it is correlated
//! in time and with the motion, how late the camera is, how often the error jumps, and how much the torques
//! vary. `millpose fidelity` prints them side by side with a reference (the real process) and says which fall
//! inside the bands a faithful twin must meet ([`bands`]).
//!
//! The definitions are those of `../shared/checks/fidelity_stats.py` (the reference implementation, tested
//! against it on the public dataset): e = LM - truth per row (mm, deg, angles wrapped to [-180, 180)); the
//! paper's metric (norm of the per-axis mean |e|) averaged over the 30/50/70 % training splits, validated on
//! the rows after the split.

use nalgebra::DMatrix;

mod bands;
mod figures;
pub mod rotation;
mod series;
mod timing;

pub use bands::{Band, bands};
pub use figures::FidelityStats;
pub use series::{Series, gradient, series};

use crate::linalg::lstsq;
use crate::recording::Recording;
use crate::{Error, Result};

/// The training splits the statistics average over (the paper's).
pub const SPLITS: [f64; 3] = [0.3, 0.5, 0.7];

/// Fewest rows the statistics are computed on.
pub const MIN_ROWS: usize = 100;

/// What the linear maps are fitted on.
#[derive(Clone, Copy, PartialEq)]
enum Design {
    Bias,
    Pose,
    PoseTorques,
    /// A constant, the true position and the torques.
    TruthTorques,
}

/// The rows of a recording in the dataset's units: LM pose, truth, torques, and the error (LM - truth,
/// angles wrapped).
struct Rows {
    lm: Vec<[f64; 6]>,
    truth: Vec<[f64; 6]>,
    torques: Vec<[f64; 6]>,
    error: Vec<[f64; 6]>,
}

/// `a` wrapped to [-180, 180) degrees.
fn wrap_deg(a: f64) -> f64 {
    (a + 180.0).rem_euclid(360.0) - 180.0
}

/// numpy's `unwrap` of angles in degrees (steps of more than 180 deg taken the short way round).
fn unwrap_deg(values: &[f64]) -> Vec<f64> {
    let pi = std::f64::consts::PI;
    let mut out = Vec::with_capacity(values.len());
    let mut correction = 0.0;
    for (i, v) in values.iter().enumerate() {
        let p = v.to_radians();
        if i > 0 {
            let d = p - values[i - 1].to_radians();
            let mut dmod = (d + pi).rem_euclid(2.0 * pi) - pi;
            if dmod == -pi && d > 0.0 {
                dmod = pi;
            }
            if d.abs() >= pi {
                correction += dmod - d;
            }
        }
        out.push((p + correction).to_degrees());
    }
    out
}

/// The paper's metric of `e`: the norms of the per-axis mean |e| of positions and of angles.
fn paper(e: &[[f64; 6]]) -> (f64, f64) {
    let n = e.len().max(1) as f64;
    let mut m = [0.0; 6];
    for row in e {
        for j in 0..6 {
            m[j] += row[j].abs() / n;
        }
    }
    ((m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt(), (m[3] * m[3] + m[4] * m[4] + m[5] * m[5]).sqrt())
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Population variance (numpy's default).
fn var(v: &[f64]) -> f64 {
    let m = mean(v);
    v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len().max(1) as f64
}

/// Population standard deviation (numpy's default).
fn std(v: &[f64]) -> f64 {
    var(v).sqrt()
}

/// numpy's median (the mean of the two middle values for an even count).
fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    crate::stats::median_midpoint(&mut s)
}

impl Rows {
    fn of(recording: &Recording) -> Self {
        let lm: Vec<[f64; 6]> = recording.samples.iter().map(|s| s.camera_lm.to_dataset_row()).collect();
        let truth: Vec<[f64; 6]> = recording.samples.iter().map(|s| s.truth.to_dataset_row()).collect();
        let torques = recording.samples.iter().map(|s| s.torques_nm).collect();
        let error = (lm.iter().zip(&truth))
            .map(|(l, t)| std::array::from_fn(|j| if j < 3 { l[j] - t[j] } else { wrap_deg(l[j] - t[j]) }))
            .collect();
        Self { lm, truth, torques, error }
    }

    /// The design matrix of `design`: a constant, then the LM pose (angles unwrapped), then the torques.
    fn design(&self, design: Design) -> DMatrix<f64> {
        let n = self.lm.len();
        let cols = match design {
            Design::Bias => 1,
            Design::Pose => 7,
            Design::PoseTorques => 13,
            Design::TruthTorques => 10,
        };
        let mut x = DMatrix::from_element(n, cols, 1.0);
        if design == Design::Bias {
            return x;
        }
        if design == Design::TruthTorques {
            for (i, (p, t)) in self.truth.iter().zip(&self.torques).enumerate() {
                for j in 0..3 {
                    x[(i, 1 + j)] = p[j];
                }
                for j in 0..6 {
                    x[(i, 4 + j)] = t[j];
                }
            }
            return x;
        }
        for j in 0..6 {
            let column: Vec<f64> = self.lm.iter().map(|r| r[j]).collect();
            let column = if j >= 3 { unwrap_deg(&column) } else { column };
            for (i, v) in column.iter().enumerate() {
                x[(i, 1 + j)] = *v;
            }
        }
        if design == Design::PoseTorques {
            for (i, t) in self.torques.iter().enumerate() {
                for j in 0..6 {
                    x[(i, 7 + j)] = t[j];
                }
            }
        }
        x
    }

    /// The error less its least-squares fit on `design`, fitted on the first `k` rows (standardised by
    /// their mean and standard deviation; a constant column stays as it is).
    fn residual(&self, design: Design, k: usize) -> Result<Vec<[f64; 6]>> {
        let mut x = self.design(design);
        let (n, cols) = x.shape();
        for c in 1..cols {
            let column: Vec<f64> = (0..k).map(|i| x[(i, c)]).collect();
            let (mu, sd) = (mean(&column), std(&column));
            let sd = if sd == 0.0 { 1.0 } else { sd };
            for i in 0..n {
                x[(i, c)] = (x[(i, c)] - mu) / sd;
            }
        }
        let y = DMatrix::from_fn(n, 6, |i, j| self.error[i][j]);
        let w = lstsq(&x.rows(0, k).into_owned(), &y.rows(0, k).into_owned(), "fidelity fit")?;
        let fit = &x * &w;
        Ok((0..n).map(|i| std::array::from_fn(|j| self.error[i][j] - fit[(i, j)])).collect())
    }
}

/// The statistics of `recording` (rows at `recording.sample_period_secs`).
pub fn stats(recording: &Recording) -> Result<FidelityStats> {
    let n = recording.len();
    if n < MIN_ROWS {
        return Err(Error::TooFewRows {
            what: format!("the fidelity statistics of {}", recording.name),
            required: MIN_ROWS,
            actual: n,
        });
    }
    let rows = Rows::of(recording);
    let mut raw = Vec::new();
    let (mut bias, mut pose, mut posetq, mut share) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for fraction in SPLITS {
        let k = (fraction * n as f64).floor() as usize;
        raw.push(paper(&rows.error[k..]));
        let r = rows.residual(Design::Bias, k)?;
        bias.push(paper(&r[k..]));
        let ms = |e: &[[f64; 6]]| -> f64 {
            (0..3).map(|j| e.iter().map(|row| row[j] * row[j]).sum::<f64>() / e.len() as f64).sum()
        };
        share.push(1.0 - ms(&r[k..]) / ms(&rows.error[k..]));
        pose.push(paper(&rows.residual(Design::Pose, k)?[k..]));
        posetq.push(paper(&rows.residual(Design::PoseTorques, k)?[k..]));
    }
    let avg = |v: &[(f64, f64)], second: bool| {
        mean(&v.iter().map(|p| if second { p.1 } else { p.0 }).collect::<Vec<_>>())
    };

    let residual = rows.residual(Design::PoseTorques, n)?;
    let axis = |e: &[[f64; 6]], j: usize| -> Vec<f64> { e.iter().map(|r| r[j]).collect() };
    let lag1 = mean(&(0..3).map(|j| lag1_acf(&axis(&residual, j))).collect::<Vec<_>>());

    let period = recording.sample_period_secs;
    let offset_s = timing::time_offset(&rows, period);

    let velocity: Vec<Vec<f64>> = (0..3).map(|j| gradient(&axis(&rows.truth, j), period)).collect();
    let corr_ev =
        mean(&(0..3).map(|j| crate::stats::pearson(&axis(&rows.error, j), &velocity[j])).collect::<Vec<_>>());

    let jump_share = mean(
        &(0..3)
            .map(|j| {
                let r = axis(&residual, j);
                let jumps: Vec<f64> = r.windows(2).map(|w| w[1] - w[0]).collect();
                let m = median(&jumps);
                let d: Vec<f64> = jumps.iter().map(|v| v - m).collect();
                let sigma = 1.4826 * median(&d.iter().map(|v| v.abs()).collect::<Vec<_>>());
                if sigma > 0.0 {
                    d.iter().filter(|v| v.abs() > 5.0 * sigma).count() as f64 / d.len() as f64
                } else {
                    0.0
                }
            })
            .collect::<Vec<_>>(),
    );
    let tq: Vec<f64> = (0..6).map(|j| std(&axis(&rows.torques, j))).collect();
    let tq_lag1: Vec<f64> = (0..6).map(|j| lag1_acf(&axis(&rows.torques, j))).collect();
    let tq_mean: Vec<f64> = (0..6).map(|j| mean(&axis(&rows.torques, j))).collect();
    let rotation = rotation::figures(&rows, period)?;
    let timing = timing::timing_jitter(&residual, &velocity);
    Ok(FidelityStats {
        raw_et: avg(&raw, false),
        raw_er: avg(&raw, true),
        bias_et: avg(&bias, false),
        pose_et: avg(&pose, false),
        posetq_et: avg(&posetq, false),
        posetq_er: avg(&posetq, true),
        bias_share: mean(&share),
        lag1_acf: lag1,
        offset_s,
        corr_ev,
        jump_share,
        rot_resid_sd: rotation.resid_sd,
        rot_lag1_acf: rotation.lag1_acf,
        rot_bimodality: rotation.bimodality,
        lever_r2: rotation.lever_r2,
        rot_step_median: rotation.step_median,
        rot_jump_rate: rotation.jump_rate_hz,
        rot_revisit_sd: rotation.revisit_sd,
        rot_revisits: rotation.revisits,
        timing_sd_s: timing.sd_s,
        timing_floor_mm2: timing.floor_mm2,
        timing_bins: timing.bins,
        tq_std_1: tq[0],
        tq_std_2: tq[1],
        tq_std_3: tq[2],
        tq_std_4: tq[3],
        tq_std_5: tq[4],
        tq_std_6: tq[5],
        tq_lag1_1: tq_lag1[0],
        tq_lag1_2: tq_lag1[1],
        tq_lag1_3: tq_lag1[2],
        tq_lag1_4: tq_lag1[3],
        tq_lag1_5: tq_lag1[4],
        tq_lag1_6: tq_lag1[5],
        tq_mean_1: tq_mean[0],
        tq_mean_2: tq_mean[1],
        tq_mean_3: tq_mean[2],
        tq_mean_4: tq_mean[3],
        tq_mean_5: tq_mean[4],
        tq_mean_6: tq_mean[5],
        rows: n,
    })
}

/// Lag-1 autocorrelation of `r` about its mean (0 for a constant).
fn lag1_acf(r: &[f64]) -> f64 {
    let m = mean(r);
    let c: Vec<f64> = r.iter().map(|v| v - m).collect();
    let num: f64 = c.windows(2).map(|w| w[0] * w[1]).sum();
    let den: f64 = c.iter().map(|v| v * v).sum();
    if den > 0.0 { num / den } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unwrap_and_wrap_follow_numpy() {
        assert_eq!(wrap_deg(190.0), -170.0);
        assert_eq!(wrap_deg(-180.0), -180.0);
        assert_eq!(wrap_deg(180.0), -180.0);
        let u = unwrap_deg(&[170.0, -175.0, -160.0, 175.0]);
        let expected = [170.0, 185.0, 200.0, 175.0];
        assert!(u.iter().zip(expected).all(|(a, b)| (a - b).abs() < 1e-9), "{u:?}");
    }

    #[test]
    fn gradients_are_numpys() {
        assert_eq!(gradient(&[1.0, 2.0, 4.0, 7.0], 0.5), [2.0, 3.0, 5.0, 6.0]);
    }
}
