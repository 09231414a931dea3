//! The time offset of the LM pose against the truth (`offset_s`), and how much the two rows' times jitter
//! against each other (`timing_sd_s`).

use super::{Rows, mean, var};

/// The timing fit's speed bins, mm/s: `[lo, lo + BIN_MM_S)` for `lo` from `FIRST_BIN_MM_S` below
/// `LAST_BIN_MM_S`. Below 10 mm/s a jitter of 10 ms moves the truth by under 0.1 mm, lost in the pose's
/// own noise; above 130 mm/s the recordings have too few rows (their fast moves reach about 200 mm/s).
const FIRST_BIN_MM_S: f64 = 10.0;
const BIN_MM_S: f64 = 10.0;
const LAST_BIN_MM_S: f64 = 130.0;

/// Fewest rows a speed bin needs to count in the timing fit (its variance then has a sampling error of
/// about 10 %).
const MIN_BIN_ROWS: usize = 200;

/// The timing fit of a residual: how far the truth's and the pose's times jitter against each other, and
/// what does not grow with the speed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct TimingJitter {
    /// RMS of the jitter, s (0 where the variance does not grow with the speed).
    pub sd_s: f64,
    /// The along-track residual's variance at no speed, mm^2.
    pub floor_mm2: f64,
    /// Speed bins the fit had (fewer than two: no fit, both 0).
    pub bins: usize,
}

/// The timing jitter between the LM pose and the truth from the position `residual` after pose + torques
/// and the truth's `velocity` (mm/s, per axis). A row whose truth was taken `dt` off the pose's time has an
/// along-track residual of about `-v dt`, so over rows binned by speed (10 mm/s bins from 10 to 130 mm/s,
/// those with [`MIN_BIN_ROWS`] or more) the along-track residual's variance is `floor + sd^2 v^2`: the
/// least-squares line of the bins' variances on their mean `v^2`. A white jitter of the truth's time gives
/// it back; the sample and hold of a device slower than the rows gives the RMS of its staleness.
pub(super) fn timing_jitter(residual: &[[f64; 6]], velocity: &[Vec<f64>]) -> TimingJitter {
    let n = residual.len();
    let speed: Vec<f64> =
        (0..n).map(|i| (0..3).map(|j| velocity[j][i].powi(2)).sum::<f64>().sqrt()).collect();
    let along: Vec<f64> = (0..n)
        .map(|i| (0..3).map(|j| residual[i][j] * velocity[j][i]).sum::<f64>() / speed[i].max(1e-9))
        .collect();
    let (mut v2, mut variances) = (Vec::new(), Vec::new());
    let mut lo = FIRST_BIN_MM_S;
    while lo < LAST_BIN_MM_S {
        let rows: Vec<usize> = (0..n).filter(|&i| speed[i] >= lo && speed[i] < lo + BIN_MM_S).collect();
        if rows.len() >= MIN_BIN_ROWS {
            v2.push(mean(&rows.iter().map(|&i| speed[i] * speed[i]).collect::<Vec<_>>()));
            variances.push(var(&rows.iter().map(|&i| along[i]).collect::<Vec<_>>()));
        }
        lo += BIN_MM_S;
    }
    let bins = v2.len();
    if bins < 2 {
        return TimingJitter { sd_s: 0.0, floor_mm2: 0.0, bins };
    }
    let (mx, my) = (mean(&v2), mean(&variances));
    let sxx: f64 = v2.iter().map(|x| (x - mx) * (x - mx)).sum();
    let sxy: f64 = v2.iter().zip(&variances).map(|(x, y)| (x - mx) * (y - my)).sum();
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    TimingJitter { sd_s: slope.max(0.0).sqrt(), floor_mm2: my - slope * mx, bins }
}

/// The shift d in [-0.3, 0.3] s (steps of 5 ms) minimising the summed variance over x, y, z of LM(t) -
/// truth(t + d), truth interpolated linearly between its rows, over the rows where t + d lies inside the
/// recording; rounded to 1 ms.
pub(super) fn time_offset(rows: &Rows, period: f64) -> f64 {
    let n = rows.lm.len();
    // numpy's `arange(n) / rate` and `arange(-0.3, 0.3001, 0.005)` (start + i * (second - start)), so that
    // the rows inside each shift's window are the script's to the last bit.
    let rate = 1.0 / period;
    let t: Vec<f64> = (0..n).map(|i| i as f64 / rate).collect();
    let last = t[n - 1];
    let start = -0.3;
    let delta = (start + 0.005) - start;
    let mut best = (f64::INFINITY, 0.0);
    let mut v = Vec::with_capacity(n);
    for step in 0..=120 {
        let d = start + step as f64 * delta;
        let mut total = 0.0;
        for j in 0..3 {
            v.clear();
            for i in 0..n {
                let x = t[i] + d;
                if !(0.0..=last).contains(&x) {
                    continue;
                }
                // The row at or before x (t is uniform; rounding checked both ways).
                let mut k = ((x / period).floor() as usize).min(n - 1);
                while k > 0 && t[k] > x {
                    k -= 1;
                }
                while k + 1 < n && t[k + 1] <= x {
                    k += 1;
                }
                let g = if k + 1 < n {
                    let slope = (rows.truth[k + 1][j] - rows.truth[k][j]) / (t[k + 1] - t[k]);
                    slope * (x - t[k]) + rows.truth[k][j]
                } else {
                    rows.truth[k][j]
                };
                v.push(rows.lm[i][j] - g);
            }
            if !v.is_empty() {
                // Two passes, as numpy's var: the mean first (the LM bias may be large).
                let m = mean(&v);
                total += v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64;
            }
        }
        if total < best.0 {
            best = (total, d);
        }
    }
    (best.1 * 1000.0).round() / 1000.0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rows at speeds spread evenly over 5-125 mm/s along x, each with an along-track residual of
    /// `-v dt` plus a white error, `dt` and the error uniform (from a fixed generator), and a cross-track
    /// residual that must not count.
    fn jittered(n: usize, dt_max_s: f64, white_mm: f64) -> (Vec<[f64; 6]>, Vec<Vec<f64>>) {
        let mut state = 99u64;
        let mut uniform = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let speed: Vec<f64> = (0..n).map(|i| 5.0 + 120.0 * i as f64 / n as f64).collect();
        let residual = speed
            .iter()
            .map(|v| {
                [
                    -v * 2.0 * dt_max_s * uniform() + 2.0 * white_mm * uniform(),
                    5.0 * uniform(),
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                ]
            })
            .collect();
        (residual, vec![speed, vec![0.0; n], vec![0.0; n]])
    }

    #[test]
    fn the_timing_fit_gives_back_a_white_jitter_and_the_floor() {
        // dt uniform in +-17.3 ms: RMS 10 ms; the white error uniform in +-1 mm: 1/3 mm^2. The bins' 1 667
        // rows each leave a sampling error of about 4 % in the variance: 5 % on the RMS, 0.05 mm^2.
        let (residual, velocity) = jittered(20_000, 0.01 * 3f64.sqrt(), 1.0);
        let fit = timing_jitter(&residual, &velocity);
        assert_eq!(fit.bins, 12);
        assert!((fit.sd_s - 0.010).abs() < 0.0005, "{fit:?}");
        assert!((fit.floor_mm2 - 1.0 / 3.0).abs() < 0.05, "{fit:?}");
        // No jitter: no slope beyond the sampling error's (4 % of 1/3 mm^2 over v^2 up to 15 000 mm^2/s^2
        // is about 1 ms).
        let (residual, velocity) = jittered(20_000, 0.0, 1.0);
        let fit = timing_jitter(&residual, &velocity);
        assert!(fit.sd_s < 0.002 && (fit.floor_mm2 - 1.0 / 3.0).abs() < 0.05, "{fit:?}");
        // Too few rows in each bin: no fit.
        let (residual, velocity) = jittered(1_000, 0.01, 1.0);
        assert_eq!(timing_jitter(&residual, &velocity), TimingJitter { sd_s: 0.0, floor_mm2: 0.0, bins: 0 });
    }
}
