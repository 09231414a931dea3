//! SplitMix64 (Steele, Lea and Flood 2014): one 64-bit state, a Weyl increment and a mixing function. It
//! passes BigCrush, needs no dependency, gives the same stream on every platform, and starting a stream is
//! free, which is what a per-key stream needs.

/// The Weyl increment (the golden ratio's fractional part, 2^64 / phi).
pub const GOLDEN_GAMMA: u64 = 0x9e37_79b9_7f4a_7c15;

/// SplitMix64's output function: 64 well-mixed bits of `z`.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Uniform in [0, 1) with the top 53 of 64 random bits.
#[inline]
pub fn unit(bits: u64) -> f64 {
    (bits >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A uniform in [0, 1) that depends only on `key` and `counter` (SplitMix64's mixing of the two, with no
/// state to carry): for test data and other draws indexed by position.
pub fn uniform_at(key: u64, counter: u64) -> f64 {
    unit(mix64(key ^ counter.wrapping_mul(GOLDEN_GAMMA)))
}

/// SplitMix64 with uniform, integer and Gaussian draws.
#[derive(Clone, Debug)]
pub struct SplitMix64 {
    state: u64,
    /// The second Box-Muller value, returned by the next [`SplitMix64::normal`].
    spare_normal: Option<f64>,
}

impl SplitMix64 {
    /// A generator whose state starts at `seed`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed, spare_normal: None }
    }

    /// An independent generator for stream number `stream` of `seed` (different streams of one seed do
    /// not overlap in any practical run length).
    pub fn stream(seed: u64, stream: u64) -> Self {
        let mut mixer = Self::new(seed ^ stream.wrapping_mul(0xd1b5_4a32_d192_ed03));
        Self::new(mixer.next_u64())
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GOLDEN_GAMMA);
        mix64(self.state)
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        unit(self.next_u64())
    }

    /// Uniform in [-bound, bound).
    pub fn symmetric(&mut self, bound: f64) -> f64 {
        bound * (2.0 * self.uniform() - 1.0)
    }

    /// Uniform integer in [0, n) (`n > 0`), by rejection so that every value is equally likely.
    pub fn below(&mut self, n: usize) -> usize {
        let n = n.max(1) as u64;
        // Reject the lowest 2^64 mod n products so that the high words are exactly uniform (Lemire 2019).
        let threshold = n.wrapping_neg() % n;
        loop {
            let product = u128::from(self.next_u64()) * u128::from(n);
            if (product as u64) >= threshold {
                return (product >> 64) as usize;
            }
        }
    }

    /// Standard normal (Box-Muller, both values used).
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare_normal.take() {
            return z;
        }
        // 1 - uniform is in (0, 1]: the logarithm is finite.
        let radius = (-2.0 * (1.0 - self.uniform()).ln()).sqrt();
        let angle = std::f64::consts::TAU * self.uniform();
        self.spare_normal = Some(radius * angle.sin());
        radius * angle.cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_values_of_splitmix64() {
        // The first outputs for seed 1234567 from the reference implementation.
        let mut rng = SplitMix64::new(1_234_567);
        assert_eq!(rng.next_u64(), 6_457_827_717_110_365_317);
        assert_eq!(rng.next_u64(), 3_203_168_211_198_807_973);
    }

    #[test]
    fn draws_have_the_expected_moments() {
        let mut rng = SplitMix64::stream(7, 2);
        let n = 200_000;
        let normals: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
        let mean = normals.iter().sum::<f64>() / n as f64;
        let var = normals.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / n as f64;
        // 200 000 draws: the mean's standard error is 0.0022, the variance's 0.0032.
        assert!(mean.abs() < 0.01 && (var - 1.0).abs() < 0.02, "{mean} {var}");
        let mut counts = [0usize; 7];
        for _ in 0..70_000 {
            counts[rng.below(7)] += 1;
        }
        // 10 000 expected per value, standard deviation 93.
        assert!(counts.iter().all(|&c| (9_500..10_500).contains(&c)), "{counts:?}");
        assert!((0..1000).all(|_| (0.0..1.0).contains(&rng.uniform())));
        // Keyed uniforms: 100 000 of them have mean 1/2 (standard error 0.0009) and variance 1/12.
        let keyed: Vec<f64> = (0..100_000).map(|k| uniform_at(5, k)).collect();
        let mean = keyed.iter().sum::<f64>() / keyed.len() as f64;
        let var = keyed.iter().map(|u| (u - mean).powi(2)).sum::<f64>() / keyed.len() as f64;
        assert!((mean - 0.5).abs() < 0.005 && (var - 1.0 / 12.0).abs() < 0.002, "{mean} {var}");
        assert!(keyed.iter().all(|u| (0.0..1.0).contains(u)) && uniform_at(5, 1) != uniform_at(6, 1));
    }
}
