//! Small dense linear-algebra helpers shared by the model fits (least squares, VAR(1) fits, discrete
//! Lyapunov equations), on nalgebra's dynamic matrices.

use nalgebra::{DMatrix, DVector};

use crate::{Error, Result};

/// Relative singular-value cutoff of [`lstsq`]: smaller singular values are treated as zero, which gives
/// the minimum-norm solution on rank-deficient problems instead of amplifying rounding noise.
const SINGULAR_CUTOFF: f64 = 1e-12;

/// Least-squares solution `W` of `X W = Y` by SVD (robust on the badly conditioned polynomial features of
/// the fits, condition numbers up to ~1e9, where normal equations would lose everything).
pub fn lstsq(x: &DMatrix<f64>, y: &DMatrix<f64>, what: &str) -> Result<DMatrix<f64>> {
    if x.nrows() != y.nrows() || x.nrows() < x.ncols() {
        return Err(Error::TooFewRows { what: what.to_string(), required: x.ncols(), actual: x.nrows() });
    }
    let svd = x.clone().svd(true, true);
    let largest = svd.singular_values.max();
    let solution = svd
        .solve(y, SINGULAR_CUTOFF * largest.max(f64::MIN_POSITIVE))
        .map_err(|e| Error::Numerical { what: what.to_string(), reason: e.to_string() })?;
    if solution.iter().any(|v| !v.is_finite()) {
        return Err(Error::Numerical { what: what.to_string(), reason: "non-finite solution".to_string() });
    }
    Ok(solution)
}

/// Sample covariance (divided by n - 1) of the rows of `x`.
pub fn covariance(x: &DMatrix<f64>) -> DMatrix<f64> {
    let n = x.nrows();
    let mean = x.row_mean();
    let mut centred = x.clone();
    for mut row in centred.row_iter_mut() {
        row -= &mean;
    }
    (centred.transpose() * &centred) / (n.saturating_sub(1).max(1) as f64)
}

/// A first-order vector autoregression `r_t - mu = A (r_{t-1} - mu) + u_t` fitted by least squares.
#[derive(Clone, Debug, PartialEq)]
pub struct Var1 {
    /// Transition matrix.
    pub transition: DMatrix<f64>,
    /// Covariance of the innovations `u`.
    pub innovation_covariance: DMatrix<f64>,
}

/// Fits a [`Var1`] to the rows of `r` (oldest first), after removing their mean.
pub fn fit_var1(r: &DMatrix<f64>, what: &str) -> Result<Var1> {
    let n = r.nrows();
    if n < r.ncols() + 2 {
        return Err(Error::TooFewRows { what: what.to_string(), required: r.ncols() + 2, actual: n });
    }
    let mean = r.row_mean();
    let mut centred = r.clone();
    for mut row in centred.row_iter_mut() {
        row -= &mean;
    }
    let past = centred.rows(0, n - 1).into_owned();
    let next = centred.rows(1, n - 1).into_owned();
    let a_transposed = lstsq(&past, &next, what)?;
    let innovations = &next - &past * &a_transposed;
    Ok(Var1 { transition: a_transposed.transpose(), innovation_covariance: covariance(&innovations) })
}

/// Spectral radius (largest eigenvalue magnitude) of a square matrix.
pub fn spectral_radius(a: &DMatrix<f64>) -> f64 {
    a.complex_eigenvalues().iter().map(|l| l.norm()).fold(0.0, f64::max)
}

/// Scales `a` down so that its spectral radius is at most `limit` (a stable transition).
pub fn stabilise(a: &DMatrix<f64>, limit: f64) -> DMatrix<f64> {
    let radius = spectral_radius(a);
    if radius > limit { a * (limit / radius) } else { a.clone() }
}

/// The stationary covariance `P = A P A^T + Q` of a stable transition `A` (spectral radius < 1), by the
/// doubling algorithm: after k steps it has summed `A^i Q A^iT` for i < 2^k.
pub fn stationary_covariance(a: &DMatrix<f64>, q: &DMatrix<f64>) -> DMatrix<f64> {
    let mut p = q.clone();
    let mut power = a.clone();
    for _ in 0..60 {
        let increment = &power * &p * power.transpose();
        let done = increment.amax() <= 1e-15 * p.amax().max(f64::MIN_POSITIVE);
        p += increment;
        if done {
            break;
        }
        power = &power * &power;
    }
    (&p + p.transpose()) * 0.5
}

/// Column vector from a slice.
pub fn column(values: &[f64]) -> DVector<f64> {
    DVector::from_column_slice(values)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lstsq_recovers_coefficients_of_badly_scaled_columns() {
        let rows = 200;
        let x = DMatrix::from_fn(rows, 3, |r, c| {
            let t = r as f64 / 10.0;
            [1.0, 1e3 * t, 1e6 * t * t][c]
        });
        let truth = DMatrix::from_row_slice(3, 1, &[2.0, -3e-3, 5e-7]);
        let y = &x * &truth;
        let w = lstsq(&x, &y, "test").unwrap();
        for (a, b) in w.iter().zip(truth.iter()) {
            assert!((a - b).abs() <= 1e-9 * b.abs(), "{a} vs {b}");
        }
    }

    #[test]
    fn stationary_covariance_solves_the_lyapunov_equation() {
        let a = DMatrix::from_row_slice(2, 2, &[0.9, 0.2, -0.1, 0.7]);
        let q = DMatrix::from_row_slice(2, 2, &[1.0, 0.3, 0.3, 2.0]);
        let p = stationary_covariance(&a, &q);
        let residual = &a * &p * a.transpose() + &q - &p;
        assert!(residual.amax() < 1e-12 * p.amax(), "{residual}");
    }

    #[test]
    fn var1_fit_recovers_a_known_transition() {
        // A deterministic pseudo-random innovation sequence.
        let mut rng = crate::random::SplitMix64::new(12345);
        let mut noise = || rng.uniform() - 0.5;
        let a = [[0.8, 0.1], [-0.2, 0.5]];
        let n = 20000;
        let mut r = DMatrix::zeros(n, 2);
        for t in 1..n {
            for i in 0..2 {
                r[(t, i)] = a[i][0] * r[(t - 1, 0)] + a[i][1] * r[(t - 1, 1)] + noise();
            }
        }
        let fit = fit_var1(&r, "test").unwrap();
        for i in 0..2 {
            for j in 0..2 {
                // Standard error of each coefficient ~ 1 / sqrt(n) ~ 0.007.
                assert!((fit.transition[(i, j)] - a[i][j]).abs() < 0.03, "{}", fit.transition);
            }
        }
        // Uniform(-0.5, 0.5) innovations have variance 1/12.
        assert!((fit.innovation_covariance[(0, 0)] - 1.0 / 12.0).abs() < 0.005);
    }

    #[test]
    fn stabilise_caps_the_spectral_radius() {
        let a = DMatrix::from_row_slice(2, 2, &[1.2, 0.0, 0.0, 0.5]);
        assert!((spectral_radius(&stabilise(&a, 0.98)) - 0.98).abs() < 1e-12);
    }
}
