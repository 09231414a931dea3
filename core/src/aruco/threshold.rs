//! Adaptive threshold: a pixel is "dark" when the mean of its 3 x 3 neighbourhood is darker than the local
//! mean by more than an offset.
//!
//! - Comparing the 3 x 3 mean rather than the pixel itself cuts the sensor noise by three, which removes
//!   the single-pixel speckles of flat noisy backgrounds (thousands of tiny components per frame
//!   otherwise) without thinning a marker's border, which is at least a cell wide.
//! - The local mean is that of a square of `(2 k + 1)^2` tiles of `TILE x TILE` pixels centred on the
//!   pixel's tile (k chosen so the square is about the requested window), one value per tile: a grid a
//!   sixteenth the size of the image, built with one pass and an integral image of the grid.
//!
//! - The limit a dark pixel's 3 x 3 sum must stay below is an integer per tile (the sums are integers, so
//!   `sum < limit` and `sum < ceil(limit)` agree), so the per-pixel comparison runs on 16-bit lanes.
//!
//! Every per-pixel loop is a straight pass over contiguous rows of equal length, so the compiler vectorises
//! them (compiled for AVX2 too, picked at run time).

use crate::image::GrayView;

/// Tile side of the local-mean grid, pixels.
pub const TILE: usize = 4;

/// Reusable buffers of the threshold.
#[derive(Debug, Default)]
pub struct AdaptiveThreshold {
    tile_sums: Vec<u32>,
    integral: Vec<u32>,
    /// Per tile column: 9 / (pixel columns of its window).
    inverse_columns: Vec<f32>,
    /// Per tile: the least integer at or above 9 x (local mean - offset), the limit of a dark pixel's
    /// 3 x 3 sum, clamped to `0..=MAX_SUM9 + 1`.
    limits: Vec<i16>,
    /// The limits of the current tile row, one per pixel.
    row_limits: Vec<i16>,
    rows3: Vec<u16>,
    /// Per tile column: the first and one past the last tile column of its window.
    window_columns: Vec<(u32, u32)>,
    /// The current tile row's window sums per column prefix (a row of the integral image, differenced).
    column_sums: Vec<u32>,
}

impl AdaptiveThreshold {
    /// Writes 1 for dark pixels, 0 for the others, into `out` (`width * height`, row-major).
    ///
    /// `window` is the side of the neighbourhood of the local mean (rounded to whole tiles, at least
    /// 3 tiles); `offset` the grey levels below that mean the 3 x 3 mean must be.
    pub fn apply(&mut self, image: &GrayView<'_>, window: usize, offset: u32, out: &mut [u8]) {
        let (w, h) = (image.width(), image.height());
        if w == 0 || h == 0 {
            return;
        }
        let (tw, th) = (w.div_ceil(TILE), h.div_ceil(TILE));
        // Tile sums (partial tiles at the right and bottom are summed over their pixels): the rows of a tile
        // row are added column-wise first (vectorised), then each tile's four columns.
        self.tile_sums.clear();
        self.tile_sums.resize(tw * th, 0);
        self.rows3.clear();
        self.rows3.resize(w, 0);
        for y in 0..h {
            accumulate(&mut self.rows3, image.row(y));
            if y % TILE == TILE - 1 || y == h - 1 {
                let sums = &mut self.tile_sums[(y / TILE) * tw..(y / TILE + 1) * tw];
                let full = w / TILE;
                for (sum, c) in sums[..full].iter_mut().zip(self.rows3.chunks_exact(TILE)) {
                    *sum = u32::from(c[0]) + u32::from(c[1]) + u32::from(c[2]) + u32::from(c[3]);
                }
                if full < tw {
                    sums[full] = self.rows3[full * TILE..].iter().map(|&v| u32::from(v)).sum();
                }
                self.rows3.fill(0);
            }
        }
        // Integral image of the tile sums, (tw + 1) x (th + 1).
        let stride = tw + 1;
        self.integral.clear();
        self.integral.resize(stride * (th + 1), 0);
        for ty in 0..th {
            let (done, rest) = self.integral.split_at_mut((ty + 1) * stride);
            let (above, row) = (&done[ty * stride..], &mut rest[..stride]);
            let sums = &self.tile_sums[ty * tw..(ty + 1) * tw];
            let mut running = 0u32;
            for ((out, &above), &sum) in row[1..].iter_mut().zip(&above[1..]).zip(sums) {
                running = running.wrapping_add(sum);
                *out = above.wrapping_add(running);
            }
        }
        // Per tile: 9 x (the mean over the surrounding (2k+1)^2 tiles, over the pixels they cover) - 9 x
        // offset, the limit a 3 x 3 sum must stay below to be dark. The pixel count of a window is the
        // product of its row and column extents, so its reciprocal is a product of two precomputed ones.
        let k = (window / TILE / 2).max(1);
        let extent = |t: usize, tiles: usize, pixels: usize| -> f32 {
            let (t0, t1) = (t.saturating_sub(k), (t + k + 1).min(tiles));
            ((t1 * TILE).min(pixels) - t0 * TILE) as f32
        };
        self.inverse_columns.clear();
        self.inverse_columns.extend((0..tw).map(|tx| 9.0 / extent(tx, tw, w)));
        // Each tile's window columns: its first and one past its last tile column.
        self.window_columns.clear();
        self.window_columns
            .extend((0..tw).map(|tx| (tx.saturating_sub(k) as u32, (tx + k + 1).min(tw) as u32)));
        self.column_sums.clear();
        self.column_sums.resize(stride, 0);
        self.limits.clear();
        self.limits.resize(tw * th, 0);
        let bias = 9.0 * offset as f32;
        for ty in 0..th {
            let (y0, y1) = (ty.saturating_sub(k), (ty + k + 1).min(th));
            let inverse_rows = 1.0 / extent(ty, th, h);
            let (top, bottom) = (
                &self.integral[y0 * stride..(y0 + 1) * stride],
                &self.integral[y1 * stride..(y1 + 1) * stride],
            );
            // The window's rows summed per column prefix, then differenced between its column ends.
            for ((sum, &b), &t) in self.column_sums.iter_mut().zip(bottom).zip(top) {
                *sum = b.wrapping_sub(t);
            }
            let limits = &mut self.limits[ty * tw..(ty + 1) * tw];
            for ((limit, &(x0, x1)), &inverse_columns) in
                limits.iter_mut().zip(&self.window_columns).zip(&self.inverse_columns)
            {
                let sum = self.column_sums[x1 as usize].wrapping_sub(self.column_sums[x0 as usize]);
                *limit = integer_limit(sum as f32 * inverse_rows * inverse_columns - bias);
            }
        }
        // Vertical 3-sums of the current row (the edge row repeated at the image border).
        self.row_limits.clear();
        self.row_limits.resize(w, 0);
        for y in 0..h {
            if y % TILE == 0 {
                let limits = &self.limits[(y / TILE) * tw..(y / TILE + 1) * tw];
                let full = w / TILE;
                for (chunk, &limit) in self.row_limits.chunks_exact_mut(TILE).zip(limits) {
                    chunk.fill(limit);
                }
                if full < tw {
                    self.row_limits[full * TILE..].fill(limits[full]);
                }
            }
            let (above, below) = (image.row(y.saturating_sub(1)), image.row((y + 1).min(h - 1)));
            vertical_sums(above, image.row(y), below, &mut self.rows3);
            classify_row(&self.rows3, &self.row_limits, &mut out[y * w..(y + 1) * w]);
        }
    }
}

/// The largest 3 x 3 sum of 8-bit pixels.
const MAX_SUM9: i16 = 9 * 255;

/// The least integer at or above `limit`, clamped to `0..=MAX_SUM9 + 1` (no 3 x 3 sum is below 0, every one
/// is below `MAX_SUM9 + 1`). For the non-negative values left after the clamp, truncation is the floor.
fn integer_limit(limit: f32) -> i16 {
    let limit = limit.clamp(0.0, f32::from(MAX_SUM9 + 1));
    let floor = limit as i16;
    if f32::from(floor) < limit { floor + 1 } else { floor }
}

/// Adds a row of pixels into the column sums of the current tile row.
#[multiversion::multiversion(targets("x86_64+avx2"))]
fn accumulate(sums: &mut [u16], row: &[u8]) {
    let row = &row[..sums.len()];
    for x in 0..sums.len() {
        sums[x] += u16::from(row[x]);
    }
}

/// The vertical 3-sums of a row: `out[x] = above[x] + centre[x] + below[x]`.
#[multiversion::multiversion(targets("x86_64+avx2"))]
fn vertical_sums(above: &[u8], centre: &[u8], below: &[u8], out: &mut [u16]) {
    let n = out.len();
    let (above, centre, below) = (&above[..n], &centre[..n], &below[..n]);
    for x in 0..n {
        out[x] = u16::from(above[x]) + u16::from(centre[x]) + u16::from(below[x]);
    }
}

/// One row: 3 x 3 sums from the vertical 3-sums (edge columns repeated) against the per-pixel limits.
#[multiversion::multiversion(targets("x86_64+avx2"))]
fn classify_row(rows3: &[u16], limits: &[i16], out: &mut [u8]) {
    let w = rows3.len();
    let at = |x: usize, left: usize, right: usize| {
        let sum = rows3[left] + rows3[x] + rows3[right];
        u8::from((sum as i16) < limits[x])
    };
    if w < 3 {
        for x in 0..w {
            out[x] = at(x, x.saturating_sub(1), (x + 1).min(w - 1));
        }
        return;
    }
    out[0] = at(0, 0, 1);
    out[w - 1] = at(w - 1, w - 2, w - 1);
    // Sums of at most MAX_SUM9 fit 16 bits, signed or not.
    let n = w - 2;
    let (left, centre, right) = (&rows3[..n], &rows3[1..n + 1], &rows3[2..n + 2]);
    let (limits, out) = (&limits[1..n + 1], &mut out[1..n + 1]);
    for x in 0..n {
        out[x] = u8::from(((left[x] + centre[x] + right[x]) as i16) < limits[x]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::GrayImage;

    /// The definition written directly, for comparison.
    fn reference(img: &GrayImage, window: usize, offset: u32) -> Vec<u8> {
        let (w, h) = (img.width, img.height);
        let (tw, th) = (w.div_ceil(TILE), h.div_ceil(TILE));
        let k = (window / TILE / 2).max(1);
        let px = |x: usize, y: usize| u64::from(img.data[y * w + x]);
        let mut out = vec![0; w * h];
        for y in 0..h {
            for x in 0..w {
                let (tx, ty) = (x / TILE, y / TILE);
                let (mut sum, mut count) = (0u64, 0u64);
                for yy in ty.saturating_sub(k) * TILE..((ty + k + 1).min(th) * TILE).min(h) {
                    for xx in tx.saturating_sub(k) * TILE..((tx + k + 1).min(tw) * TILE).min(w) {
                        sum += px(xx, yy);
                        count += 1;
                    }
                }
                // Exact rational comparison: sum3 + 9 offset < 9 mean  <=>  (sum3 + 9 offset) count < 9 sum.
                let _ = count;
                let mut sum3 = 0u64;
                for dy in [-1i64, 0, 1] {
                    for dx in [-1i64, 0, 1] {
                        let xx = (x as i64 + dx).clamp(0, w as i64 - 1) as usize;
                        let yy = (y as i64 + dy).clamp(0, h as i64 - 1) as usize;
                        sum3 += px(xx, yy);
                    }
                }
                out[y * w + x] = u8::from((sum3 + 9 * u64::from(offset)) * count < 9 * sum);
            }
        }
        out
    }

    #[test]
    fn matches_the_direct_definition() {
        for (w, h) in [(37, 23), (1, 1), (2, 5), (64, 48)] {
            let data: Vec<u8> = (0..w * h).map(|i| ((i * 7919 + (i / w) * 31) % 251) as u8).collect();
            let img = GrayImage { width: w, height: h, data };
            for window in [3, 12, 21, 61] {
                let mut out = vec![0; w * h];
                AdaptiveThreshold::default().apply(&img.view(), window, 5, &mut out);
                // The limits are f32: a 3 x 3 sum within rounding of the limit may fall either way.
                let differ = out.iter().zip(reference(&img, window, 5)).filter(|(a, b)| **a != *b).count();
                assert!(differ * 200 <= w * h, "{w} x {h} window {window}: {differ} differ");
            }
        }
    }

    #[test]
    fn dark_square_on_light_background() {
        let mut img = GrayImage::new(40, 40);
        img.data.fill(200);
        for y in 10..20 {
            for x in 10..20 {
                img.data[y * 40 + x] = 20;
            }
        }
        let mut out = vec![0; 1600];
        AdaptiveThreshold::default().apply(&img.view(), 21, 7, &mut out);
        assert_eq!(out[15 * 40 + 15], 1);
        assert_eq!(out[30 * 40 + 30], 0);
        assert_eq!(out[5 * 40 + 5], 0);
    }

    #[test]
    fn flat_images_have_no_dark_pixels() {
        let img = GrayImage { width: 9, height: 4, data: vec![90; 36] };
        let mut out = vec![9; 36];
        AdaptiveThreshold::default().apply(&img.view(), 3, 1, &mut out);
        assert!(out.iter().all(|&v| v == 0));
    }
}
