//! The block kernels: a block's library columns from its variables, and the tiles' dot products.

use super::plan::Tile;
use super::{BLOCK_ROWS, LANES, TILE_A, TILE_B};

pub(super) fn column(block: &[f64], c: usize) -> &[f64; BLOCK_ROWS] {
    let start = c * BLOCK_ROWS;
    // The slice is exactly BLOCK_ROWS long by construction of the blocks.
    <&[f64; BLOCK_ROWS]>::try_from(&block[start..start + BLOCK_ROWS]).unwrap_or(&[0.0; BLOCK_ROWS])
}

/// Each library column of the block as the product of its two factor columns.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
pub(super) fn form_columns(w: &[f64], factors: &[(u16, u16)], out: &mut [f64]) {
    for (column_out, &(f, g)) in out.chunks_exact_mut(BLOCK_ROWS).zip(factors) {
        let (wf, wg) = (column(w, usize::from(f)), column(w, usize::from(g)));
        for r in 0..BLOCK_ROWS {
            column_out[r] = wf[r] * wg[r];
        }
    }
}

/// Adds this block's dot products of every tile's pairs to their sums: with AVX2 and FMA where the CPU has
/// them ([`x86::accumulate_tiles`]), else in portable code with the same partial sums. With FMA each product
/// is rounded once, so the last bits of the sums differ between machines with and without it (results are
/// the same on every run of a machine, whatever the number of threads).
pub(super) fn accumulate_tiles(block: &[f64], tiles: &[Tile], sums: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        #[allow(unsafe_code, reason = "calling a function compiled for AVX2 and FMA after detecting them")]
        // SAFETY: the function's only requirement is that the CPU has AVX2 and FMA, checked just above.
        unsafe {
            x86::accumulate_tiles(block, tiles, sums);
        }
        return;
    }
    accumulate_tiles_portable(block, tiles, sums);
}

/// [`accumulate_tiles`] without SIMD intrinsics: partial sum `l` of a dot product takes the rows
/// `r = l mod LANES`, and the partial sums are added as `(s0 + s1) + (s2 + s3)`, as in the AVX2 kernel.
fn accumulate_tiles_portable(block: &[f64], tiles: &[Tile], sums: &mut [f64]) {
    for tile in tiles {
        let ca: [&[f64; BLOCK_ROWS]; TILE_A] = std::array::from_fn(|i| column(block, tile.a[i] as usize));
        let cb: [&[f64; BLOCK_ROWS]; TILE_B] = std::array::from_fn(|k| column(block, tile.b[k] as usize));
        for i in 0..TILE_A {
            for k in 0..TILE_B {
                let mut s = [0.0f64; LANES];
                for r in (0..BLOCK_ROWS).step_by(LANES) {
                    for l in 0..LANES {
                        s[l] += ca[i][r + l] * cb[k][r + l];
                    }
                }
                sums[tile.dest[i][k] as usize] += (s[0] + s[1]) + (s[2] + s[3]);
            }
        }
    }
}

/// The AVX2 + FMA kernel.
#[cfg(target_arch = "x86_64")]
pub(in crate::correct::snfir) mod x86 {
    use std::arch::x86_64::{
        __m256d, _mm_cvtsd_f64, _mm_hadd_pd, _mm256_castpd256_pd128, _mm256_extractf128_pd, _mm256_fmadd_pd,
        _mm256_set_pd, _mm256_setzero_pd,
    };

    use super::super::{BLOCK_ROWS, LANES, TILE_A, TILE_B};
    use super::Tile;

    const QUADS: usize = BLOCK_ROWS / LANES;

    /// Column `c` of a block in groups of four rows.
    #[inline]
    fn quads(block: &[f64], c: usize) -> &[[f64; LANES]; QUADS] {
        let start = c * BLOCK_ROWS;
        let (groups, _) = block[start..start + BLOCK_ROWS].as_chunks::<LANES>();
        // Exactly QUADS groups by construction of the blocks.
        <&[[f64; LANES]; QUADS]>::try_from(groups).unwrap_or(&[[0.0; LANES]; QUADS])
    }

    /// Four consecutive values (the compiler makes one unaligned vector load of them).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn load(x: &[f64; LANES]) -> __m256d {
        _mm256_set_pd(x[3], x[2], x[1], x[0])
    }

    /// `(s0 + s1) + (s2 + s3)` of a vector of partial sums.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(in crate::correct::snfir) fn sum(v: __m256d) -> f64 {
        let pairs = _mm_hadd_pd(_mm256_castpd256_pd128(v), _mm256_extractf128_pd::<1>(v));
        _mm_cvtsd_f64(_mm_hadd_pd(pairs, pairs))
    }

    /// The register tile: the `R x C` dot products of rows `a` and `b`, given in groups of four values (the
    /// first `quads` groups of each), as `R x C` vector accumulators (partial sum `l` over the values
    /// `l mod 4`). Per group the `R + C` rows are loaded once each for `R x C` fused multiply-adds. Also the
    /// Cholesky's tiles (`solve.rs`).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(in crate::correct::snfir) fn tile_products<const R: usize, const C: usize>(
        a: [&[[f64; LANES]]; R],
        b: [&[[f64; LANES]]; C],
        quads: usize,
    ) -> [[__m256d; C]; R] {
        let mut acc = [[_mm256_setzero_pd(); C]; R];
        let mut x = [_mm256_setzero_pd(); R];
        for q in 0..quads {
            for i in 0..R {
                x[i] = load(&a[i][q]);
            }
            for k in 0..C {
                let y = load(&b[k][q]);
                for i in 0..R {
                    acc[i][k] = _mm256_fmadd_pd(x[i], y, acc[i][k]);
                }
            }
        }
        acc
    }

    /// Each tile's 12 dot products over the block's rows ([`tile_products`]), added to their sums.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn accumulate_tiles(block: &[f64], tiles: &[Tile], sums: &mut [f64]) {
        for tile in tiles {
            let column = |c: u32| &quads(block, c as usize)[..];
            let a = [column(tile.a[0]), column(tile.a[1]), column(tile.a[2])];
            let b = [column(tile.b[0]), column(tile.b[1]), column(tile.b[2]), column(tile.b[3])];
            let acc = tile_products(a, b, QUADS);
            for i in 0..TILE_A {
                for k in 0..TILE_B {
                    sums[tile.dest[i][k] as usize] += sum(acc[i][k]);
                }
            }
        }
    }
}
