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

use nalgebra::DMatrix;

use super::{Design, Rows, lag1_acf, mean, std};
use crate::Result;
use crate::linalg::lstsq;

/// The rotation figures of one recording (see [`super::FidelityStats`]).
pub(super) struct RotationFigures {
    pub resid_sd: f64,
    pub lag1_acf: f64,
    pub bimodality: f64,
    pub lever_r2: f64,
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

/// The figures of `rows` (all rows).
pub(super) fn figures(rows: &Rows) -> Result<RotationFigures> {
    let (_, resid_sd, worst) = widest_residual(rows)?;
    Ok(RotationFigures {
        resid_sd,
        lag1_acf: lag1_acf(&worst),
        bimodality: bimodality(&worst),
        lever_r2: lever_r2(&rows.error)?,
    })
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
