//! Distributions over the generators: a standard normal from two uniforms of any `rand` generator (one
//! value per pair, so that a draw's place in its stream is fixed; [`SplitMix64::normal`](super::SplitMix64::normal)
//! uses both values of a pair, as the LSTM's training has from the start), and a small Poisson draw by
//! multiplying uniforms.

use rand::{Rng, RngExt};

/// A standard normal draw (Box-Muller, one value per two uniforms: a draw's place in its stream is fixed,
/// which keeps streams simple to reproduce).
pub fn standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Mean below which a Poisson draw is made exactly ([`poisson_small`]); above it, the normal limit is
/// close enough for shot noise.
pub const POISSON_NORMAL_ABOVE: f64 = 30.0;

/// A Poisson draw of a small `mean` by multiplying `uniform`s in [0, 1).
pub fn poisson_small(mean: f64, uniform: &mut dyn FnMut() -> f64) -> f64 {
    if mean <= 0.0 {
        return 0.0;
    }
    let limit = (-mean).exp();
    let mut k = 0.0;
    let mut p = uniform();
    while p > limit {
        k += 1.0;
        p *= uniform();
    }
    k
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_poisson_draws_have_the_mean_as_mean_and_variance() {
        let mut rng = crate::random::SplitMix64::new(7);
        for mean in [0.5, 4.0, 25.0] {
            let n = 40_000;
            let draws: Vec<f64> = (0..n).map(|_| poisson_small(mean, &mut || rng.uniform())).collect();
            let m = draws.iter().sum::<f64>() / n as f64;
            let v = draws.iter().map(|d| (d - m).powi(2)).sum::<f64>() / (n - 1) as f64;
            assert!((m - mean).abs() < 4.0 * (mean / n as f64).sqrt(), "mean {m} vs {mean}");
            assert!((v / mean - 1.0).abs() < 0.05, "variance {v} vs {mean}");
        }
    }
}
