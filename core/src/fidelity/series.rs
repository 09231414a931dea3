//! The series the fidelity statistics are made of, for plots, and numpy's gradient that gives the velocity.

use super::{Design, MIN_ROWS, Rows, rotation};
use crate::recording::Recording;
use crate::{Error, Result};

/// The series the statistics are made of, for plots: per row, the position error (LM - truth), what the
/// pose + torques map leaves of it (fitted on all rows), and the tool's velocity, mm and mm/s; and the
/// rotation residual of the rotation figures.
pub struct Series {
    /// LM - truth, mm.
    pub error_mm: Vec<[f64; 3]>,
    /// The error less its pose + torques fit, mm.
    pub residual_mm: Vec<[f64; 3]>,
    /// The true tool's velocity, mm/s.
    pub velocity_mm_s: Vec<[f64; 3]>,
    /// The rotation error less its map of the true position and the torques, deg, on the axis where it
    /// spreads most (`rot_resid_sd`'s).
    pub rotation_residual_deg: Vec<f64>,
    /// That axis: 0 roll, 1 pitch, 2 yaw.
    pub rotation_axis: usize,
}

/// The series of `recording` (see [`Series`]).
pub fn series(recording: &Recording) -> Result<Series> {
    if recording.len() < MIN_ROWS {
        return Err(Error::TooFewRows {
            what: format!("the fidelity series of {}", recording.name),
            required: MIN_ROWS,
            actual: recording.len(),
        });
    }
    let rows = Rows::of(recording);
    let residual = rows.residual(Design::PoseTorques, rows.lm.len())?;
    let v: Vec<Vec<f64>> = (0..3)
        .map(|j| gradient(&rows.truth.iter().map(|r| r[j]).collect::<Vec<_>>(), recording.sample_period_secs))
        .collect();
    let (rotation_axis, _, rotation_residual_deg) = rotation::widest_residual(&rows)?;
    Ok(Series {
        rotation_residual_deg,
        rotation_axis,
        error_mm: rows.error.iter().map(|e| [e[0], e[1], e[2]]).collect(),
        residual_mm: residual.iter().map(|e| [e[0], e[1], e[2]]).collect(),
        velocity_mm_s: (0..rows.lm.len()).map(|i| [v[0][i], v[1][i], v[2][i]]).collect(),
    })
}

/// numpy's `gradient` with spacing `h`: central differences inside, one-sided at the ends.
pub fn gradient(f: &[f64], h: f64) -> Vec<f64> {
    let n = f.len();
    if n < 2 {
        return vec![0.0; n];
    }
    (0..n)
        .map(|i| match i {
            0 => (f[1] - f[0]) / h,
            i if i == n - 1 => (f[n - 1] - f[n - 2]) / h,
            i => (f[i + 1] - f[i - 1]) / (2.0 * h),
        })
        .collect()
}
