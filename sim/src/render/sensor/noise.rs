//! The sensor's noise: shot noise in its normal limit (exact Poisson draws for dark pixels) and read
//! noise, drawn per pixel from counter-based bits ([`millpose_core::random::counter`]) through a table of
//! the inverse normal distribution, in chunks the compiler vectorises.

use millpose_core::random::normal::{POISSON_NORMAL_ABOVE, poisson_small};
use millpose_core::random::{FrameStream, counter};

use super::SensorConfig;

/// Pixels exposed at a time (the normals of a chunk are drawn first, then the arithmetic runs over it).
const NOISE_CHUNK: usize = 512;

/// The per-pixel constants of the noisy exposure, f32.
struct PixelModel {
    full_well_e: f32,
    read_var: f32,
    read_e: f32,
    k: f32,
    black: f32,
    max: f32,
}

impl PixelModel {
    /// Digital number of `e` electrons: rounded half up, clamped to `0..=max` (NaN gives 0).
    #[inline]
    fn dn(&self, e: f32) -> u16 {
        // `max` and `min` send NaN to 0 as `clamp` and the cast would; the floor is then a whole number
        // in 0..=65535, which adding 2^23 places in the mantissa's low bits exactly: the same value as
        // `as i32`, without the saturating cast's range checks (which keep the loop scalar).
        let whole = ((e * self.k + self.black).max(0.0).min(self.max) + 0.5).floor();
        ((whole + EXACT_INTEGERS_FROM).to_bits() - EXACT_INTEGERS_FROM.to_bits()) as u16
    }
}

/// 2^23: an f32 at or above it has no fraction bits, so `x + 2^23` for a whole `x` in `0..2^23` is exact.
const EXACT_INTEGERS_FROM: f32 = 8_388_608.0;

/// The standard normals of the pixels `first..first + z.len()` of the frame with `key`.
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn chunk_normals(table: &NormalTable, key: u64, first: u32, z: &mut [f32]) {
    let mut bits = [0u32; NOISE_CHUNK];
    let bits = &mut bits[..z.len()];
    for (j, b) in bits.iter_mut().enumerate() {
        *b = counter::bits32(key, first + j as u32);
    }
    for (zj, &b) in z.iter_mut().zip(bits.iter()) {
        *zj = table_normal(table, b);
    }
}

/// Shot and read noise of one chunk with its standard normals `z` (the normal limit of the shot noise,
/// one draw with the summed variance of shot and read noise); returns whether some pixel is darker than
/// that limit holds for (those are redone by the caller).
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn expose_chunk(
    model: &PixelModel,
    radiance: &[f32],
    vignetting: &[f32],
    z: &[f32],
    out: &mut [u16],
) -> bool {
    let mut dark = 0u32;
    for (((o, r), v), z) in out.iter_mut().zip(radiance).zip(vignetting).zip(z) {
        let mean_e = (r * v).max(0.0) * model.full_well_e;
        dark |= u32::from(mean_e < POISSON_NORMAL_ABOVE as f32);
        let e = mean_e + (mean_e + model.read_var).sqrt() * z;
        *o = model.dn(e);
    }
    dark != 0
}

const NORMAL_TABLE_BITS: u32 = 16;

/// The table's entries: one per cell edge, `2^16 + 1` (a fixed size, so that the lookups of
/// [`table_normal`] are in bounds by their type and the loop over a chunk needs no checks).
type NormalTable = [f32; (1 << NORMAL_TABLE_BITS) + 1];

/// The inverse normal distribution function at 2^16 equally spaced probabilities (cell centres), for
/// [`table_normal`].
fn normal_table() -> &'static NormalTable {
    static TABLE: std::sync::OnceLock<Box<NormalTable>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let n = 1usize << NORMAL_TABLE_BITS;
        let mut table = Box::new([0.0; (1 << NORMAL_TABLE_BITS) + 1]);
        for (i, entry) in table.iter_mut().enumerate() {
            // Cell centres at (i + 0.5) / n keep the table finite at both ends.
            *entry = inverse_normal_cdf(((i as f64).min(n as f64 - 0.5).max(0.5)) / n as f64) as f32;
        }
        table
    })
}

/// A standard normal from 32 uniform bits: the top 16 index the table of the inverse distribution
/// function, the low 16 interpolate linearly within the cell. Exact to about 1e-4 in the body; the tails
/// are cut at the table's ends (|z| <= 4.42, the distribution's mass beyond is 1e-5), which lowers the
/// variance by about 2e-4 of itself.
#[inline]
fn table_normal(table: &NormalTable, bits: u32) -> f32 {
    // i < 2^16, so i + 1 is the table's last entry at most.
    let i = (bits >> (32 - NORMAL_TABLE_BITS)) as usize;
    let f = (bits & ((1 << (32 - NORMAL_TABLE_BITS)) - 1)) as f32 / (1u32 << (32 - NORMAL_TABLE_BITS)) as f32;
    let (a, b) = (table[i], table[i + 1]);
    a + (b - a) * f
}

/// The standard normal quantile at probability `p` in (0, 1): Acklam's rational approximation refined by
/// one Halley step on the complementary error function (error below 1e-6, limited by the erfc fit; the
/// table it fills is f32).
pub fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [7.784695709041462e-3, 3.224671290700398e-1, 2.445134137142996, 3.754408661907416];
    let tail = |q: f64| {
        let r = (-2.0 * q.ln()).sqrt();
        (((((C[0] * r + C[1]) * r + C[2]) * r + C[3]) * r + C[4]) * r + C[5])
            / ((((D[0] * r + D[1]) * r + D[2]) * r + D[3]) * r + 1.0)
    };
    let x = if p < 0.02425 {
        tail(p)
    } else if p > 1.0 - 0.02425 {
        -tail(1.0 - p)
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    };
    let e = 0.5 * erfc(-x / std::f64::consts::SQRT_2) - p;
    let u = e * (2.0 * std::f64::consts::PI).sqrt() * (x * x / 2.0).exp();
    x - u / (1.0 + x * u / 2.0)
}

/// The complementary error function (Numerical Recipes' Chebyshev fit, relative error below 1.2e-7,
/// enough for one refinement step of the quantile).
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.26551223
        + t * (1.00002368
            + t * (0.37409196
                + t * (0.09678418
                    + t * (-0.18628806
                        + t * (0.27886807
                            + t * (-1.13520398 + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277))))))));
    let r = t * poly.exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

/// Vignetting, shot and read noise, gain and quantisation of the blurred `radiance` into `data`, the
/// pixels' draws counter based on the frame's `key` (a pixel's noise depends on the key and its index
/// only).
pub fn expose_noisy(c: &SensorConfig, radiance: &[f32], vignetting: &[f32], key: u64, data: &mut [u16]) {
    let k = c.dn_per_electron();
    let max = f64::from(c.max_dn());
    let model = PixelModel {
        full_well_e: c.full_well_e as f32,
        read_var: (c.read_noise_e * c.read_noise_e) as f32,
        read_e: c.read_noise_e as f32,
        k: k as f32,
        black: c.black_level_dn as f32,
        max: max as f32,
    };
    let table = normal_table();
    let mut z = [0f32; NOISE_CHUNK];
    let chunks =
        data.chunks_mut(NOISE_CHUNK).zip(radiance.chunks(NOISE_CHUNK)).zip(vignetting.chunks(NOISE_CHUNK));
    for (index, ((out, r), v)) in chunks.enumerate() {
        let first = (index * NOISE_CHUNK) as u32;
        let z = &mut z[..out.len()];
        chunk_normals(table, key, first, z);
        let dark = expose_chunk(&model, r, v, z, out);
        if dark {
            // The few pixels below the normal limit take the exact Poisson draw.
            for j in 0..out.len() {
                let mean_e = (r[j] * v[j]).max(0.0) * model.full_well_e;
                if mean_e < POISSON_NORMAL_ABOVE as f32 {
                    let mut uniforms = FrameStream::dark_pixel(key, first + j as u32);
                    let e = poisson_small(f64::from(mean_e), &mut || uniforms.uniform()) as f32
                        + model.read_e * z[j];
                    out[j] = model.dn(e);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn digital_numbers_are_the_clamped_values_rounded_half_up() {
        let model = PixelModel {
            full_well_e: 10_000.0,
            read_var: 4.0,
            read_e: 2.0,
            k: 0.4,
            black: 64.0,
            max: 4095.0,
        };
        let cast = |e: f32| ((e * model.k + model.black).clamp(0.0, model.max) + 0.5) as i32 as u16;
        // Ties (x.5 in digital numbers), their neighbours in f32, both clamps, and values that are not numbers.
        let mut values = vec![f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -1e9, 1e9, -160.0, 0.0];
        for i in -200..12_000 {
            let e = i as f32 * 1.25; // e * 0.4 = i / 2: every half digital number
            values.extend([
                e,
                f32::from_bits(e.to_bits() + 1),
                f32::from_bits(e.to_bits().saturating_sub(1)),
            ]);
        }
        for e in values {
            assert_eq!(model.dn(e), cast(e), "{e}");
        }
    }

    #[test]
    fn normal_quantiles_and_table_draws_are_right() {
        for (p, z) in
            [(0.5, 0.0), (0.975, 1.959963984540054), (0.001, -3.090232306167813), (1e-6, -4.753424308822899)]
        {
            assert!((inverse_normal_cdf(p) - z).abs() < 1e-6, "{p}: {}", inverse_normal_cdf(p));
        }
        let table = normal_table();
        let n = 400_000;
        let (mut sum, mut sum2, mut beyond2) = (0.0, 0.0, 0usize);
        // Consecutive counters, as the pixels of a frame draw them.
        for i in 0..n {
            let z = f64::from(table_normal(table, counter::bits32(3, i)));
            sum += z;
            sum2 += z * z;
            beyond2 += usize::from(z.abs() > 2.0);
        }
        let mean = sum / n as f64;
        let var = sum2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.005, "{mean}");
        assert!((var - 1.0).abs() < 0.01, "{var}");
        let tail = beyond2 as f64 / n as f64;
        assert!((tail - 0.0455).abs() < 0.002, "{tail}");
    }
}
