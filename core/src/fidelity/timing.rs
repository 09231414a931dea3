//! The time offset of the LM pose against the truth (`offset_s`).

use super::{Rows, mean};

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
