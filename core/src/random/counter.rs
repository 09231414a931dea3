//! Counter-based random bits: a hash of a key and a counter, for draws that must not depend on any
//! sequence (a pixel's noise depends on its frame's key and its index only, so any part of an image can be
//! exposed on its own, in any order, with the same result).

/// 32 well-mixed bits of `key` and `counter`: two rounds of a 32-bit integer hash (Wellons' lowbias32:
/// xor-shift, multiply, xor-shift, multiply, xor-shift), the key's halves mixed in before each, so each key
/// gives its own permutation of the counters' draws.
#[inline]
pub fn bits32(key: u64, counter: u32) -> u32 {
    let round = |mut x: u32| {
        x ^= x >> 16;
        x = x.wrapping_mul(0x7feb_352d);
        x ^= x >> 15;
        x = x.wrapping_mul(0x846c_a68b);
        x ^ (x >> 16)
    };
    round(round(counter ^ key as u32) ^ (key >> 32) as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bits_are_balanced_and_keys_permute_differently() {
        let n = 1 << 16;
        let ones: u32 = (0..n).map(|c| bits32(7, c).count_ones()).sum();
        // 2^16 draws of 32 bits: half of them set, within 4 standard deviations (0.0018 of the total).
        let share = f64::from(ones) / f64::from(32 * n);
        assert!((share - 0.5).abs() < 4.0 * 0.5 / f64::from(32 * n).sqrt(), "{share}");
        let same = (0..1000).filter(|&c| bits32(7, c) == bits32(8, c)).count();
        assert_eq!(same, 0);
    }
}
