//! The rotation error's figures, which `../shared/checks/fidelity_stats.py` does not compute: how large,
//! slow and two-levelled the LM rotation error is once what the true position and the torques explain is
//! taken out, and how much of the position error it carries.
//!
//! They tell a mechanism the position figures cannot: on the real milling-1, milling-2 and hole-milling the
//! rotation residual is 0.40-0.53 deg about one axis, slow (lag-1 0.93-0.96 at 10 Hz) and, on hole-milling,
//! switches between two levels about 1.2 deg apart (bimodality 0.79), the position error following it
//! through a lever of about 0.28 m: the signature of a pose that flips between the two solutions of a
//! nearly planar view (`docs/fidelity.md`). A rotation error the pose map removes (`posetq_er`) cannot show
//! it: the LM rotation is in that map and explains its own error whenever the true orientation hardly
//! changes.
//!
//! Three more tell how the error moves from row to row and whether it comes back where the tool does: the
//! median step between rows, how often it jumps by more than [`JUMP_DEG`], and how far apart the errors
//! of two visits to one place are ([`revisit_sd`]). The real milling-1 holds its rotation error on
//! plateaus for 0.3-1.5 s and jumps between them 0.7 times a second, and two visits to one place differ by
//! 0.35 deg (RMS over the axes, / sqrt 2): a part no map of the pose can remove. The twin's first replays
//! stepped more from row to row (grazing markers found in one frame and missed in the next) and repeated
//! more where they came back.

use std::collections::HashMap;

use nalgebra::DMatrix;

use super::{Design, Rows, lag1_acf, mean, median, std};
use crate::Result;
use crate::linalg::lstsq;

/// A step of the rotation error between two rows larger than this counts as a jump, deg: ten times the
/// real milling-1's spread at rest (0.026 deg over its first 4 s) and below its plateaus' steps (0.3-0.9
/// deg).
pub const JUMP_DEG: f64 = 0.3;

/// Two rows are at one place when their true positions lie within this, mm.
pub const REVISIT_RADIUS_MM: f64 = 2.0;

/// ... and a revisit when they are at least this far apart in time, s (well beyond the real rotation
/// error's correlation, which is gone after 5 s).
pub const REVISIT_GAP_S: f64 = 30.0;

/// Rows near a row's place (in the grid cells around it, its own first) that the search for its revisit
/// looks at, at most: it bounds the time a file whose rows crowd just beyond the radius could take to
/// this many distances a row. On the public dataset the figures are the same with no bound.
const REVISIT_CANDIDATES: usize = 512;

/// The rotation figures of one recording (see [`super::FidelityStats`]).
pub(super) struct RotationFigures {
    pub resid_sd: f64,
    pub lag1_acf: f64,
    pub bimodality: f64,
    pub lever_r2: f64,
    pub step_median: f64,
    pub jump_rate_hz: f64,
    pub revisit_sd: f64,
    pub revisits: usize,
}

/// The rotation error less its map of the true position and the torques (all rows), deg, on the axis where
/// it spreads most: that axis (0 roll, 1 pitch, 2 yaw), its standard deviation and the series.
pub(super) fn widest_residual(rows: &Rows) -> Result<(usize, f64, Vec<f64>)> {
    let residual = rows.residual(Design::TruthTorques, rows.error.len())?;
    let mut axes: Vec<Vec<f64>> = (0..3).map(|j| residual.iter().map(|r| r[3 + j]).collect()).collect();
    let (sd, widest) =
        (0..3).map(|j| (std(&axes[j]), j)).fold((0.0, 0), |best, c| if c.0 > best.0 { c } else { best });
    Ok((widest, sd, axes.swap_remove(widest)))
}

/// The figures of `rows` (all rows, `period` s apart).
pub(super) fn figures(rows: &Rows, period: f64) -> Result<RotationFigures> {
    let (_, resid_sd, worst) = widest_residual(rows)?;
    let steps: Vec<f64> = rows.error.windows(2).map(|w| angle_distance(&w[0], &w[1])).collect();
    let duration = steps.len() as f64 * period;
    let jumps = steps.iter().filter(|s| **s > JUMP_DEG).count();
    let (revisit_sd, revisits) = revisit_sd(rows, period);
    Ok(RotationFigures {
        resid_sd,
        lag1_acf: lag1_acf(&worst),
        bimodality: bimodality(&worst),
        lever_r2: lever_r2(&rows.error)?,
        step_median: median(&steps),
        jump_rate_hz: if duration > 0.0 { jumps as f64 / duration } else { 0.0 },
        revisit_sd,
        revisits,
    })
}

/// The Euclidean distance between the angle errors (deg) of two error rows.
fn angle_distance(a: &[f64; 6], b: &[f64; 6]) -> f64 {
    ((a[3] - b[3]).powi(2) + (a[4] - b[4]).powi(2) + (a[5] - b[5]).powi(2)).sqrt()
}

/// How far apart the rotation errors of two visits to one place are: for each row, its first revisit (the
/// earliest row at least [`REVISIT_GAP_S`] later whose true position lies within [`REVISIT_RADIUS_MM`]),
/// and over the rows that have one, `sqrt(mean |e_i - e_j|^2 / 2)` of their angle errors (deg): the standard
/// deviation of the part of the error that does not come back with the place, were the two visits
/// independent. Returns it and how many rows had a revisit (0 and 0 when none had). A row whose search
/// looks at [`REVISIT_CANDIDATES`] later rows near its place without finding one within the radius counts
/// as having none.
pub(super) fn revisit_sd(rows: &Rows, period: f64) -> (f64, usize) {
    let gap = (REVISIT_GAP_S / period).ceil() as usize;
    let cell =
        |p: &[f64; 6]| -> [i64; 3] { std::array::from_fn(|j| (p[j] / REVISIT_RADIUS_MM).floor() as i64) };
    // The rows in each cell of a grid as fine as the radius, in time order: a revisit lies in one of the 27
    // cells around the row's.
    let mut grid: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
    for (i, p) in rows.truth.iter().enumerate() {
        grid.entry(cell(p)).or_default().push(i);
    }
    let near = |i: usize, j: usize| {
        let (a, b) = (&rows.truth[i], &rows.truth[j]);
        (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2) < REVISIT_RADIUS_MM.powi(2)
    };
    let (mut sum, mut count) = (0.0, 0usize);
    for (i, p) in rows.truth.iter().enumerate() {
        let c = cell(p);
        let mut first: Option<usize> = None;
        let mut budget = REVISIT_CANDIDATES;
        // The row's own cell first (13 is the middle of the 3 x 3 x 3).
        for d in std::iter::once(13).chain((0..27i64).filter(|d| *d != 13)) {
            let key = [c[0] + d % 3 - 1, c[1] + (d / 3) % 3 - 1, c[2] + d / 9 - 1];
            let Some(list) = grid.get(&key) else { continue };
            let from = list.partition_point(|&j| j < i + gap);
            let bound = first.unwrap_or(usize::MAX);
            for &j in list[from..].iter().take_while(|&&j| j < bound) {
                if budget == 0 {
                    break;
                }
                budget -= 1;
                if near(i, j) {
                    first = Some(j);
                    break;
                }
            }
        }
        if let Some(j) = first {
            sum += angle_distance(&rows.error[i], &rows.error[j]).powi(2);
            count += 1;
        }
    }
    if count == 0 { (0.0, 0) } else { ((sum / count as f64 / 2.0).sqrt(), count) }
}

/// The second, third and fourth central moments of `v` (population).
fn central_moments(v: &[f64]) -> (f64, f64, f64) {
    let m = mean(v);
    let n = v.len() as f64;
    let (mut m2, mut m3, mut m4) = (0.0, 0.0, 0.0);
    for x in v {
        let d = x - m;
        let d2 = d * d;
        m2 += d2;
        m3 += d2 * d;
        m4 += d2 * d2;
    }
    (m2 / n, m3 / n, m4 / n)
}

/// Sarle's bimodality coefficient (skewness^2 + 1) / kurtosis, population moments (0 for a constant).
fn bimodality(v: &[f64]) -> f64 {
    let (m2, m3, m4) = central_moments(v);
    if m2 <= 0.0 {
        return 0.0;
    }
    (m3 * m3 / (m2 * m2 * m2) + 1.0) / (m4 / (m2 * m2))
}

/// Share of the position error's variance (x, y, z summed) explained by a least-squares map of the rotation
/// error (deg) and a constant.
fn lever_r2(error: &[[f64; 6]]) -> Result<f64> {
    let n = error.len();
    let x = DMatrix::from_fn(n, 4, |i, c| if c == 0 { 1.0 } else { error[i][2 + c] });
    let y = DMatrix::from_fn(n, 3, |i, j| error[i][j]);
    let w = lstsq(&x, &y, "fidelity lever fit")?;
    let fit = &x * &w;
    let (mut left, mut total) = (0.0, 0.0);
    for j in 0..3 {
        let m = mean(&(0..n).map(|i| y[(i, j)]).collect::<Vec<_>>());
        for i in 0..n {
            left += (y[(i, j)] - fit[(i, j)]).powi(2);
            total += (y[(i, j)] - m).powi(2);
        }
    }
    Ok(if total > 0.0 { 1.0 - left / total } else { 0.0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bimodality_is_a_third_for_a_normal_sample_and_near_one_for_two_levels() {
        // A sum of 12 uniforms (a fixed generator) is close enough to normal for the coefficient: its excess
        // kurtosis is -0.1, so the coefficient is 0.345 rather than 1/3; 0.02 also covers the sampling error
        // of 20 000 draws (about 0.004), as it does for the uniform sample's 5/9.
        let mut state = 12345u64;
        let mut uniform = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let normal: Vec<f64> = (0..20_000).map(|_| (0..12).map(|_| uniform()).sum::<f64>() - 6.0).collect();
        let b = bimodality(&normal);
        assert!((b - 1.0 / 3.0).abs() < 0.02, "{b}");
        let uniform_sample: Vec<f64> = (0..20_000).map(|_| uniform()).collect();
        assert!((bimodality(&uniform_sample) - 5.0 / 9.0).abs() < 0.02);
        // Two levels 1.1 apart, held for runs of 25 rows, with a little noise.
        let switching: Vec<f64> = (0..20_000)
            .map(|i| if (i / 25) % 2 == 0 { 0.55 } else { -0.55 } + 0.05 * (uniform() - 0.5))
            .collect();
        assert!(bimodality(&switching) > 0.95);
        assert!(lag1_acf(&switching) > 0.9 && lag1_acf(&normal).abs() < 0.03);
        assert_eq!(bimodality(&[2.0; 10]), 0.0);
    }

    /// Rows 0.1 s apart along a circle of 50 mm radius, a lap every 20 s, with the angle error `error(i)`.
    fn circling(n: usize, error: impl Fn(usize) -> [f64; 3]) -> Rows {
        let truth: Vec<[f64; 6]> = (0..n)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 200.0;
                [50.0 * a.cos(), 50.0 * a.sin(), 10.0, 0.0, 0.0, 0.0]
            })
            .collect();
        let error = (0..n)
            .map(|i| {
                let e = error(i);
                [0.0, 0.0, 0.0, e[0], e[1], e[2]]
            })
            .collect();
        Rows { lm: truth.clone(), truth, torques: vec![[0.0; 6]; n], error }
    }

    #[test]
    fn two_visits_differ_by_what_does_not_come_back_with_the_place() {
        // Rows 1.57 mm apart along the circle: a row's first revisit 30 s on is the one a row short of two
        // laps later (1.57 mm away), two laps itself being later.
        let n = 3000;
        let place = |i: usize| 0.5 * (i as f64 * std::f64::consts::TAU / 200.0).sin();
        let (sd, revisits) = revisit_sd(&circling(n, |i| [place(i), 0.2, -place(i)]), 0.1);
        assert_eq!(revisits, n - 399);
        // What the place explains comes back, less its change over 1.57 mm (about 0.02 deg).
        assert!(sd < 0.02, "{sd}");
        // A slow wave in time (period 37 s) does not: over pairs 39.9 s apart its two values differ by
        // a^2 (1 - cos(w dt)) in mean square, the phases spread over many periods.
        let (a, w) = (0.4, std::f64::consts::TAU / 37.0);
        let wave = |i: usize| a * (w * i as f64 * 0.1).sin();
        let (sd, _) = revisit_sd(&circling(n, |i| [place(i) + wave(i), 0.0, 0.0]), 0.1);
        let expected = a * ((1.0 - (w * 39.9).cos()) / 2.0).sqrt();
        assert!((sd - expected).abs() < 0.03 * expected, "{sd} against {expected}");
        // Nothing revisited: none.
        assert_eq!(revisit_sd(&circling(250, |_| [0.0; 3]), 0.1), (0.0, 0));
    }

    #[test]
    fn plateaus_step_little_and_jump_at_their_ends() {
        // Plateaus of 20 rows 0.5 deg apart on one axis, with a ripple of 0.01 deg: 49 jumps in 999 steps.
        let rows =
            circling(1000, |i| [0.5 * ((i / 20) % 2) as f64 + 0.01 * ((i % 3) as f64 - 1.0), 0.0, 0.0]);
        let f = figures(&rows, 0.1).unwrap();
        assert!((f.jump_rate_hz - 49.0 / 99.9).abs() < 1e-12, "{}", f.jump_rate_hz);
        assert!((f.step_median - 0.01).abs() < 1e-9, "{}", f.step_median);
    }

    #[test]
    fn the_lever_share_is_one_for_a_rotation_about_a_point_away_from_the_tool() {
        // A rotation error r (deg) about an axis through a point 280 mm above the tool moves the tool by
        // r x (0, 0, -280) mm; a position noise uncorrelated with it lowers the share accordingly.
        let lever = nalgebra::Vector3::new(0.0, 0.0, -280.0);
        let rows = |noise: f64| -> Vec<[f64; 6]> {
            (0..500)
                .map(|i| {
                    let t = i as f64 * 0.1;
                    let r = nalgebra::Vector3::new((0.7 * t).sin(), (0.3 * t).cos(), 0.2 * (1.1 * t).sin());
                    let p = r.map(f64::to_radians).cross(&lever);
                    let n = noise * (17.0 * t).sin();
                    [p.x + n, p.y - n, p.z + 1.0, r.x, r.y, r.z]
                })
                .collect()
        };
        let clean = rows(0.0);
        assert!((lever_r2(&clean).unwrap() - 1.0).abs() < 1e-9);
        // The share is the carried variance over the whole (the noise, a fast sinusoid of amplitude 3 mm on
        // x and y, adds 4.5 mm^2 to each).
        let variance = |j: usize| {
            let v: Vec<f64> = clean.iter().map(|r| r[j]).collect();
            central_moments(&v).0
        };
        let carried = variance(0) + variance(1) + variance(2);
        let expected = carried / (carried + 9.0);
        let partial = lever_r2(&rows(3.0)).unwrap();
        assert!((partial - expected).abs() < 0.02 && partial < 0.9, "{partial} against {expected}");
    }
}
