//! Grey images: the detector's input, from files (any common format, colour converted to luminance,
//! 16-bit scaled to 8) or from a camera buffer without copying.

use std::path::Path;

use crate::{Error, Result};

use crate::limits::{MAX_DECODED_IMAGE_BYTES, MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE_PX};

/// A borrowed 8-bit grey image, row-major with a row stride (>= width).
#[derive(Clone, Copy, Debug)]
pub struct GrayView<'a> {
    width: usize,
    height: usize,
    stride: usize,
    data: &'a [u8],
}

impl<'a> GrayView<'a> {
    /// A view of `data` (rows of `stride` bytes, `width` of them pixels); `None` if the buffer is too small.
    pub fn new(width: usize, height: usize, stride: usize, data: &'a [u8]) -> Option<Self> {
        let needed = if height == 0 { 0 } else { (height - 1).checked_mul(stride)?.checked_add(width)? };
        (stride >= width && data.len() >= needed).then_some(Self { width, height, stride, data })
    }

    /// Width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Row `y` (exactly `width` pixels).
    pub fn row(&self, y: usize) -> &'a [u8] {
        &self.data[y * self.stride..y * self.stride + self.width]
    }

    /// The `width x height` part starting at column `x0`, row `y0` (no copy); `None` if it does not fit.
    pub fn sub(&self, x0: usize, y0: usize, width: usize, height: usize) -> Option<GrayView<'a>> {
        if x0.checked_add(width)? > self.width || y0.checked_add(height)? > self.height {
            return None;
        }
        let start = y0 * self.stride + x0;
        GrayView::new(width, height, self.stride, self.data.get(start..)?)
    }

    /// Pixel at integer coordinates (caller keeps them inside).
    pub fn get(&self, x: usize, y: usize) -> u8 {
        self.data[y * self.stride + x]
    }

    /// Bilinear sample at `(x, y)` with pixel centres at integers; `None` outside `[0, w-1] x [0, h-1]`.
    pub fn sample(&self, x: f64, y: f64) -> Option<f64> {
        self.sampler().sample(x, y)
    }

    /// A sampler giving [`sample`](Self::sample)'s values with the limits and the choice of path made once,
    /// for reading many points (a marker's cells); `sample` is one use of it.
    pub fn sampler(&self) -> Sampler<'a> {
        let fast = self.fast_bilinear();
        Sampler {
            view: *self,
            x_limit: self.width as f64 - 1.0,
            y_limit: self.height as f64 - 1.0,
            xmax: if fast { self.width as u32 - 2 } else { 0 },
            ymax: if fast { self.height as u32 - 2 } else { 0 },
            fast,
        }
    }

    /// Bilinear samples at `n` points spaced `step` along `direction` about `base`
    /// (`base + direction * (j * step + offset)`, j = 0..n), appended to `out`, each the value of
    /// [`sample`](Self::sample) there; `false` (and `out` unchanged) if any point is outside. The points lie on
    /// a segment, so checking its ends checks them all (each coordinate is monotonic in j, rounding too).
    pub fn sample_line(
        &self,
        base: (f64, f64),
        direction: (f64, f64),
        (step, offset): (f64, f64),
        n: usize,
        out: &mut Vec<f64>,
    ) -> bool {
        let at = |j: usize| {
            let t = j as f64 * step + offset;
            (base.0 + direction.0 * t, base.1 + direction.1 * t)
        };
        let inside = |(x, y): (f64, f64)| {
            x >= 0.0 && y >= 0.0 && x <= self.width as f64 - 1.0 && y <= self.height as f64 - 1.0
        };
        if n == 0 {
            return true;
        }
        if !inside(at(0)) || !inside(at(n - 1)) {
            return false;
        }
        out.reserve(n);
        if !self.fast_bilinear() {
            out.extend((0..n).map(|j| {
                let (x, y) = at(j);
                self.bilinear(x, y)
            }));
            return true;
        }
        // The loop of `bilinear`'s fast path with everything it reads in locals (`out`'s writes could
        // otherwise alias them) and j counted in f64 (exact), so `at(j)` is the same value.
        let (bx, by, dx, dy) = (base.0, base.1, direction.0, direction.1);
        let (xmax, ymax, stride, data) =
            (self.width as u32 - 2, self.height as u32 - 2, self.stride, self.data);
        let first = out.len();
        out.resize(first + n, 0.0);
        sample_affine(data, stride, (xmax, ymax), [bx, by, dx, dy, step, offset], &mut out[first..]);
        true
    }

    /// Whether [`bilinear_at`] applies: at least 2 x 2 pixels, sides that fit 31 bits.
    fn fast_bilinear(&self) -> bool {
        const FAST_BELOW: usize = 1 << 31;
        self.width >= 2 && self.height >= 2 && self.width < FAST_BELOW && self.height < FAST_BELOW
    }

    /// The bilinear sample at `(x, y)` inside `[0, w-1] x [0, h-1]`.
    #[inline]
    fn bilinear(&self, x: f64, y: f64) -> f64 {
        if self.fast_bilinear() {
            let (xmax, ymax) = (self.width as u32 - 2, self.height as u32 - 2);
            return bilinear_at(self.data, self.stride, xmax, ymax, x, y);
        }
        // Truncation is the floor for the non-negative coordinates checked above (and avoids a libm call
        // on targets without SSE4.1).
        let x0 = (x as usize).min(self.width.saturating_sub(2));
        let y0 = (y as usize).min(self.height.saturating_sub(2));
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let at = |xx: usize, yy: usize| f64::from(self.data[yy * self.stride + xx]);
        let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
        let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
        top * (1.0 - fy) + bottom * fy
    }
}

/// Bilinear sampling of a view with its limits computed once ([`GrayView::sampler`]).
#[derive(Clone, Copy, Debug)]
pub struct Sampler<'a> {
    view: GrayView<'a>,
    x_limit: f64,
    y_limit: f64,
    xmax: u32,
    ymax: u32,
    fast: bool,
}

impl Sampler<'_> {
    /// The bilinear sample at `(x, y)` with pixel centres at integers; `None` outside `[0, w-1] x [0, h-1]`.
    #[inline]
    pub fn sample(&self, x: f64, y: f64) -> Option<f64> {
        if !(x >= 0.0 && y >= 0.0 && x <= self.x_limit && y <= self.y_limit) {
            return None;
        }
        Some(if self.fast {
            bilinear_at(self.view.data, self.view.stride, self.xmax, self.ymax, x, y)
        } else {
            self.view.bilinear(x, y)
        })
    }
}

/// The bilinear sample at `(x, y)` inside an image of at least 2 x 2 pixels, `xmax` and `ymax` its width and
/// height less 2: the value of the general formula, with one bounds check and 32-bit conversions (the four
/// pixels are one slice; x0, y0 are at most `xmax`, `ymax`).
#[inline(always)]
fn bilinear_at(data: &[u8], stride: usize, xmax: u32, ymax: u32, x: f64, y: f64) -> f64 {
    let x0 = (x as u32).min(xmax);
    let y0 = (y as u32).min(ymax);
    let (fx, fy) = (x - f64::from(x0), y - f64::from(y0));
    let i = y0 as usize * stride + x0 as usize;
    let block = &data[i..i + stride + 2];
    let top = f64::from(block[0]) * (1.0 - fx) + f64::from(block[1]) * fx;
    let bottom = f64::from(block[stride]) * (1.0 - fx) + f64::from(block[stride + 1]) * fx;
    top * (1.0 - fy) + bottom * fy
}

/// [`GrayView::sample_line`]'s loop (compiled for AVX2 too: fewer instructions a sample, the same values, as
/// nothing is fused).
#[multiversion::multiversion(targets("x86_64+avx2"))]
fn sample_affine(data: &[u8], stride: usize, (xmax, ymax): (u32, u32), line: [f64; 6], out: &mut [f64]) {
    let [bx, by, dx, dy, step, offset] = line;
    let mut j = 0.0f64;
    for value in out {
        let t = j * step + offset;
        let (x, y) = (bx + dx * t, by + dy * t);
        *value = bilinear_at(data, stride, xmax, ymax, x, y);
        j += 1.0;
    }
}

/// An owned 8-bit grey image.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GrayImage {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Pixels, row-major, no padding.
    pub data: Vec<u8>,
}

impl GrayImage {
    /// A black image.
    pub fn new(width: usize, height: usize) -> Self {
        Self { width, height, data: vec![0; width * height] }
    }

    /// The view of the whole image.
    pub fn view(&self) -> GrayView<'_> {
        GrayView { width: self.width, height: self.height, stride: self.width, data: &self.data }
    }

    /// Reads an image file (PNG, JPEG, BMP, PNM, TIFF): colour is converted to luminance, 16-bit samples
    /// are scaled to 8 bits. Damaged, empty or oversized files give an error naming the file.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = crate::limits::read_capped(path, crate::limits::MAX_IMAGE_FILE_BYTES)?;
        Self::decode(&bytes).map_err(|reason| Error::BadImage { path: path.to_path_buf(), reason })
    }

    /// Decodes image bytes (see [`load`](Self::load)).
    pub fn decode(bytes: &[u8]) -> std::result::Result<Self, String> {
        if bytes.is_empty() {
            return Err("empty file".to_string());
        }
        let open = || {
            image::ImageReader::new(std::io::Cursor::new(bytes))
                .with_guessed_format()
                .map_err(|e| format!("cannot read: {e}"))
        };
        let mut reader = open()?;
        if reader.format().is_none() {
            return Err("not an image in a supported format (PNG, JPEG, BMP, PNM, TIFF)".to_string());
        }
        // The header's size, checked before anything is decoded or allocated.
        let (w, h) = open()?.into_dimensions().map_err(|e| format!("cannot read the header: {e}"))?;
        if w > MAX_IMAGE_SIDE_PX || h > MAX_IMAGE_SIDE_PX || u64::from(w) * u64::from(h) > MAX_IMAGE_PIXELS {
            return Err(format!(
                "{w} x {h} pixels is larger than the limit ({MAX_IMAGE_SIDE_PX} pixels a side, \
                 {MAX_IMAGE_PIXELS} pixels in all)"
            ));
        }
        let mut limits = image::Limits::default();
        limits.max_image_width = Some(MAX_IMAGE_SIDE_PX);
        limits.max_image_height = Some(MAX_IMAGE_SIDE_PX);
        limits.max_alloc = Some(MAX_DECODED_IMAGE_BYTES);
        reader.limits(limits);
        let decoded = reader.decode().map_err(|e| format!("cannot decode: {e}"))?;
        let gray = decoded.into_luma8();
        let (width, height) = (gray.width() as usize, gray.height() as usize);
        if width == 0 || height == 0 {
            return Err(format!("empty image ({width} x {height})"));
        }
        Ok(Self { width, height, data: gray.into_raw() })
    }

    /// Writes an 8-bit grey PNG.
    pub fn save_png(&self, path: &Path) -> Result<()> {
        let (w, h) = (u32::try_from(self.width), u32::try_from(self.height));
        let (Ok(w), Ok(h)) = (w, h) else {
            return Err(Error::BadImage {
                path: path.to_path_buf(),
                reason: "too large to write".to_string(),
            });
        };
        image::save_buffer_with_format(
            path,
            &self.data,
            w,
            h,
            image::ExtendedColorType::L8,
            image::ImageFormat::Png,
        )
        .map_err(|e| Error::BadImage { path: path.to_path_buf(), reason: e.to_string() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_and_16_bit_images_become_grey() {
        let dir = tempfile::tempdir().unwrap();
        let rgb = dir.path().join("rgb.png");
        image::save_buffer(&rgb, &[255, 0, 0, 0, 0, 255], 2, 1, image::ExtendedColorType::Rgb8).unwrap();
        let g = GrayImage::load(&rgb).unwrap();
        assert_eq!((g.width, g.height), (2, 1));
        // Rec. 709 luminance: red brighter than blue.
        assert!(g.data[0] > g.data[1] && g.data[1] > 0);
        let wide = dir.path().join("16.png");
        let samples: Vec<u8> = [0u16, 65535].iter().flat_map(|v| v.to_ne_bytes()).collect();
        image::save_buffer(&wide, &samples, 2, 1, image::ExtendedColorType::L16).unwrap();
        assert_eq!(GrayImage::load(&wide).unwrap().data, vec![0, 255]);
    }

    #[test]
    fn damaged_files_are_errors() {
        assert!(GrayImage::decode(&[]).unwrap_err().contains("empty"));
        assert!(GrayImage::decode(b"hello world").unwrap_err().contains("supported format"));
        let mut png = Vec::new();
        image::write_buffer_with_format(
            &mut std::io::Cursor::new(&mut png),
            &[7u8; 64],
            8,
            8,
            image::ExtendedColorType::L8,
            image::ImageFormat::Png,
        )
        .unwrap();
        for cut in [8, 20, png.len() - 5] {
            assert!(GrayImage::decode(&png[..cut]).is_err(), "truncated at {cut}");
        }
    }

    #[test]
    fn oversized_images_are_refused_with_their_size_before_decoding() {
        let mut png = Vec::new();
        image::write_buffer_with_format(
            &mut std::io::Cursor::new(&mut png),
            &vec![0u8; 20000],
            1,
            20000,
            image::ExtendedColorType::L8,
            image::ImageFormat::Png,
        )
        .unwrap();
        let error = GrayImage::decode(&png).unwrap_err();
        assert!(error.contains("1 x 20000 pixels") && error.contains("16384"), "{error}");
        // A header claiming 60000 x 60000 in a 100-byte file (a bomb) is refused the same way.
        let mut pgm = b"P5 60000 60000 255\n".to_vec();
        pgm.extend_from_slice(&[0; 80]);
        let error = GrayImage::decode(&pgm).unwrap_err();
        assert!(error.contains("60000 x 60000"), "{error}");
    }

    #[test]
    fn bilinear_sampling_uses_pixel_centres() {
        let img = GrayImage { width: 2, height: 2, data: vec![0, 100, 100, 200] };
        let v = img.view();
        assert_eq!(v.sample(0.0, 0.0), Some(0.0));
        assert_eq!(v.sample(1.0, 1.0), Some(200.0));
        assert_eq!(v.sample(0.5, 0.5), Some(100.0));
        assert_eq!(v.sample(1.5, 0.0), None);
        assert_eq!(v.sample(-0.1, 0.0), None);
        let strided = [0u8, 100, 9, 100, 200, 9];
        assert_eq!(GrayView::new(2, 2, 3, &strided).unwrap().sample(0.5, 0.5), Some(100.0));
        // A sampler reused over many points, on the fast path (strided) and off it (a single column).
        let points =
            [(0.0, 0.0), (0.5, 0.5), (0.25, 1.0), (1.5, 0.0), (-0.1, 0.0), (0.0, 0.75), (f64::NAN, 0.0)];
        let strided_view = GrayView::new(2, 2, 3, &strided).unwrap();
        let column = [10u8, 30];
        let column_view = GrayView::new(1, 2, 1, &column).unwrap();
        for (view, expected) in [
            (strided_view, [Some(0.0), Some(100.0), Some(125.0), None, None, Some(75.0), None]),
            (column_view, [Some(10.0), None, None, None, None, Some(25.0), None]),
        ] {
            let s = view.sampler();
            for ((x, y), want) in points.iter().zip(expected) {
                assert_eq!(s.sample(*x, *y), want, "{x} {y}");
            }
        }
        assert!(GrayView::new(2, 2, 3, &strided[..4]).is_none());
    }
}
