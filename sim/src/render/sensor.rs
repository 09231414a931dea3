//! The camera's sensor and optics after the scene's radiance: defocus, vignetting, photon shot noise, read
//! noise, gain, black level and quantisation, plus the frame clock (timestamps, dropped frames). Every
//! random draw comes from the generator passed in.
//!
//! Radiance 1 fills the full well at unit gain. Electrons: `e = radiance * V(x, y) * full_well`, shot noise
//! Poisson(e), read noise Normal(0, read_noise); digital numbers `DN = round(e * K + black)` clamped to
//! `[0, 2^bits - 1]`, with `K = (2^bits - 1) / full_well * 10^(gain_db / 20)`. So the model's variance at
//! mean signal `mu` DN (above black) is `K mu + K^2 read^2 + 1/12`.

use rand::RngExt;
use rand::rngs::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use millpose_core::camera::Camera;
use millpose_core::image::GrayImage;
use millpose_core::random::normal::{POISSON_NORMAL_ABOVE, poisson_small};
use millpose_core::random::{FrameStream, counter};

use crate::{Error, Result};

/// Thin-lens defocus.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Defocus {
    /// Distance the lens is focused at, m.
    pub focus_distance_m: f64,
    /// Aperture (entrance pupil) diameter, mm.
    pub aperture_mm: f64,
}

impl Defocus {
    /// Diameter of the circle of confusion, pixels, for an object at `distance_m` seen with focal length
    /// `focal_px` (thin lens, focal length much shorter than the distances).
    pub fn blur_diameter_px(&self, focal_px: f64, distance_m: f64) -> f64 {
        self.aperture_mm * 1e-3 * focal_px * (1.0 / self.focus_distance_m - 1.0 / distance_m).abs()
    }
}

/// The sensor and lens defects; every field has a default for the paper's camera (Basler acA2040-120um,
/// Sony IMX252, 640 x 480 region).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// Full-well capacity, electrons (the signal of radiance 1).
    pub full_well_e: f64,
    /// Read noise, electrons RMS.
    pub read_noise_e: f64,
    /// Analog gain, dB.
    pub gain_db: f64,
    /// Black level, digital numbers at the output bit depth.
    pub black_level_dn: f64,
    /// Output bit depth: 8, 10 or 12.
    pub bit_depth: u32,
    /// Photon shot and read noise on (off: a noise-free render).
    pub noise: bool,
    /// Relative illumination at the image corners (1: no vignetting), falling off with the squared radius.
    pub vignetting_corner: f64,
    /// Exposure time, s; the target's motion during it blurs the image.
    pub exposure_s: f64,
    /// Time samples over the exposure (1..=8; 1 renders the pose at mid-exposure only).
    pub exposure_samples: u32,
    /// Blur of the lens in focus (diffraction and aberrations; a Gaussian's sigma), pixels: about 0.5 for
    /// an f/4 lens on 6.9 um pixels (the Airy disc's core is 2.4 lambda N = 5.4 um wide).
    pub lens_blur_px: f64,
    /// Thin-lens defocus (none: everything in focus).
    pub defocus: Option<Defocus>,
    /// Frame rate, Hz.
    pub frame_rate_hz: f64,
    /// Trigger jitter of the timestamps, s RMS.
    pub timestamp_jitter_s: f64,
    /// Probability that a frame is dropped (never delivered).
    pub drop_rate: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            full_well_e: 10_500.0,
            read_noise_e: 2.4,
            gain_db: 0.0,
            black_level_dn: 2.0,
            bit_depth: 8,
            noise: true,
            vignetting_corner: 0.92,
            exposure_s: 0.002,
            exposure_samples: 4,
            lens_blur_px: 0.5,
            defocus: None,
            frame_rate_hz: 10.0,
            timestamp_jitter_s: 20e-6,
            drop_rate: 0.0,
        }
    }
}

impl SensorConfig {
    /// Checks every value, naming the field (`sensor.<name>`) that is wrong.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, reason: String| Err(Error::config(format!("sensor.{field}"), reason));
        let positive = [("full_well_e", self.full_well_e), ("frame_rate_hz", self.frame_rate_hz)];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, format!("{v} must be positive"));
            }
        }
        let non_negative = [
            ("read_noise_e", self.read_noise_e),
            ("black_level_dn", self.black_level_dn),
            ("exposure_s", self.exposure_s),
            ("lens_blur_px", self.lens_blur_px),
            ("timestamp_jitter_s", self.timestamp_jitter_s),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, format!("{v} must be zero or more"));
            }
        }
        if !self.gain_db.is_finite() || self.gain_db.abs() > 48.0 {
            return bad("gain_db", format!("{} is outside -48..48 dB", self.gain_db));
        }
        if ![8, 10, 12].contains(&self.bit_depth) {
            return bad("bit_depth", format!("{} is not 8, 10 or 12", self.bit_depth));
        }
        if !(self.vignetting_corner > 0.0 && self.vignetting_corner <= 1.0) {
            return bad("vignetting_corner", format!("{} is outside (0, 1]", self.vignetting_corner));
        }
        if !(1..=super::gpu::MAX_PASSES as u32).contains(&self.exposure_samples) {
            return bad(
                "exposure_samples",
                format!("{} is outside 1..={}", self.exposure_samples, super::gpu::MAX_PASSES),
            );
        }
        if !(0.0..1.0).contains(&self.drop_rate) {
            return bad("drop_rate", format!("{} is outside [0, 1)", self.drop_rate));
        }
        if self.exposure_s * self.frame_rate_hz > 1.0 {
            return bad(
                "exposure_s",
                format!("{} s is longer than a frame at {} Hz", self.exposure_s, self.frame_rate_hz),
            );
        }
        if let Some(d) = self.defocus
            && !(d.focus_distance_m.is_finite()
                && d.focus_distance_m > 0.0
                && d.aperture_mm.is_finite()
                && d.aperture_mm >= 0.0)
        {
            return bad(
                "defocus",
                format!(
                    "focus distance {} m and aperture {} mm must be positive",
                    d.focus_distance_m, d.aperture_mm
                ),
            );
        }
        Ok(())
    }

    /// The largest digital number.
    pub fn max_dn(&self) -> u16 {
        ((1u32 << self.bit_depth) - 1) as u16
    }

    /// Conversion gain, DN per electron.
    pub fn dn_per_electron(&self) -> f64 {
        f64::from(self.max_dn()) / self.full_well_e * 10f64.powf(self.gain_db / 20.0)
    }

    /// Times over the exposure of a frame whose exposure is centred on `t_mid`, evenly spaced.
    pub fn exposure_times(&self, t_mid: f64) -> Vec<f64> {
        let n = self.exposure_samples.max(1) as usize;
        if n == 1 || self.exposure_s == 0.0 {
            return vec![t_mid];
        }
        (0..n).map(|k| t_mid + self.exposure_s * ((k as f64 + 0.5) / n as f64 - 0.5)).collect()
    }
}

/// A frame as the camera delivers it: digital numbers at the configured bit depth.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SensorImage {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Bit depth of the values.
    pub bit_depth: u32,
    /// Row-major digital numbers.
    pub data: Vec<u16>,
}

impl SensorImage {
    /// The 8-bit image the detector reads (the top 8 bits).
    pub fn to_gray8(&self) -> GrayImage {
        let shift = self.bit_depth.saturating_sub(8);
        GrayImage {
            width: self.width,
            height: self.height,
            data: self.data.iter().map(|&v| (v >> shift) as u8).collect(),
        }
    }

    /// Encodes a PNG: 8-bit grey at 8 bits, otherwise 16-bit grey with the value in the top bits (as machine
    /// vision cameras pack Mono10/Mono12 into 16 bits), so any viewer shows it at the right brightness.
    pub fn encode_png(&self) -> Result<Vec<u8>> {
        use image::ImageEncoder;
        let mut out = Vec::new();
        let encoder = image::codecs::png::PngEncoder::new_with_quality(
            &mut out,
            image::codecs::png::CompressionType::Fast,
            image::codecs::png::FilterType::Sub,
        );
        let (w, h) = (self.width as u32, self.height as u32);
        let result = if self.bit_depth == 8 {
            let bytes: Vec<u8> = self.data.iter().map(|&v| v as u8).collect();
            encoder.write_image(&bytes, w, h, image::ExtendedColorType::L8)
        } else {
            let shift = 16 - self.bit_depth;
            let bytes: Vec<u8> = self.data.iter().flat_map(|&v| (v << shift).to_be_bytes()).collect();
            encoder.write_image(&bytes, w, h, image::ExtendedColorType::L16)
        };
        result.map_err(|e| Error::config("png", format!("cannot encode: {e}")))?;
        Ok(out)
    }
}

/// The optics and sensor of one camera: precomputed vignetting, and the exposure of radiance images.
#[derive(Clone, Debug)]
pub struct Sensor {
    config: SensorConfig,
    width: usize,
    height: usize,
    focal_px: f64,
    vignetting: Vec<f32>,
    scratch: Vec<f32>,
    /// The background blurred with the sigma beside it (reused while the sigma stays).
    blurred_background: Option<(f64, Vec<f32>)>,
}

impl Sensor {
    /// The sensor of `camera` with `config` (validated).
    pub fn new(camera: &Camera, config: &SensorConfig) -> Result<Self> {
        config.validate()?;
        let (width, height) = (camera.width as usize, camera.height as usize);
        // Relative illumination 1 - (1 - corner) (r / r_corner)^2 about the principal point.
        let corner_r2 = [
            (0.0, 0.0),
            (width as f64 - 1.0, 0.0),
            (0.0, height as f64 - 1.0),
            (width as f64 - 1.0, height as f64 - 1.0),
        ]
        .iter()
        .map(|&(x, y)| (x - camera.cx).powi(2) + (y - camera.cy).powi(2))
        .fold(0.0f64, f64::max)
        .max(1.0);
        let fall = 1.0 - config.vignetting_corner;
        let mut vignetting = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                let r2 = (x as f64 - camera.cx).powi(2) + (y as f64 - camera.cy).powi(2);
                vignetting.push((1.0 - fall * r2 / corner_r2) as f32);
            }
        }
        Ok(Self {
            config: *config,
            width,
            height,
            focal_px: 0.5 * (camera.fx + camera.fy),
            vignetting,
            scratch: Vec::new(),
            blurred_background: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SensorConfig {
        &self.config
    }

    /// The optical blur (Gaussian sigma, pixels) for the target at `distance_m`: the lens's own blur and the
    /// defocus (a quarter of the circle of confusion's diameter, which gives the disc's second moment),
    /// added in quadrature.
    pub fn blur_sigma_px(&self, distance_m: f64) -> f64 {
        let defocus =
            self.config.defocus.map_or(0.0, |d| d.blur_diameter_px(self.focal_px, distance_m) / 4.0);
        defocus.hypot(self.config.lens_blur_px)
    }

    /// [`expose`](Self::expose) for a radiance image that equals `background` outside `region` (what the
    /// renderer gives): the blur runs only over the region and the kernel's reach around it, the rest comes
    /// from the background blurred once. The result is the same as `expose`'s.
    pub fn expose_in_region(
        &mut self,
        radiance: &[f32],
        background: &[f32],
        region: Option<(usize, usize, usize, usize)>,
        distance_m: f64,
        noise: bool,
        rng: &mut ChaCha8Rng,
    ) -> Result<SensorImage> {
        let n = self.width * self.height;
        let sigma = self.blur_sigma_px(distance_m);
        if sigma <= 0.05 || background.len() != n || radiance.len() != n {
            return self.expose(radiance, distance_m, noise, rng);
        }
        let (w, h) = (self.width, self.height);
        let blurred = match self.blurred_background.take() {
            Some((s, b)) if (s - sigma).abs() <= 1e-9 => b,
            _ => {
                let mut b = background.to_vec();
                gaussian_blur(&mut b, w, h, sigma);
                b
            }
        };
        self.scratch.clear();
        self.scratch.extend_from_slice(&blurred);
        self.blurred_background = Some((sigma, blurred));
        if let Some((x0, y0, x1, y1)) = region {
            // The pixels within the kernel's reach of the region differ from the blurred background; their
            // kernels reach the region's second margin, which the window holds.
            let r = (3.0 * sigma).ceil() as usize;
            let (ix0, iy0, ix1, iy1) =
                (x0.saturating_sub(r), y0.saturating_sub(r), (x1 + r).min(w), (y1 + r).min(h));
            let (wx0, wy0, wx1, wy1) = (
                x0.saturating_sub(2 * r),
                y0.saturating_sub(2 * r),
                (x1 + 2 * r).min(w),
                (y1 + 2 * r).min(h),
            );
            let ww = wx1 - wx0;
            let mut window: Vec<f32> = Vec::with_capacity(ww * (wy1 - wy0));
            for y in wy0..wy1 {
                window.extend_from_slice(&radiance[y * w + wx0..y * w + wx1]);
            }
            gaussian_blur(&mut window, ww, wy1 - wy0, sigma);
            for y in iy0..iy1 {
                let src = &window[(y - wy0) * ww + (ix0 - wx0)..(y - wy0) * ww + (ix1 - wx0)];
                self.scratch[y * w + ix0..y * w + ix1].copy_from_slice(src);
            }
        }
        self.finish_exposure(noise, rng)
    }

    /// Exposes a radiance image (from the renderer) with the target at `distance_m` (for defocus); `noise`
    /// false skips the random noise (the optics still apply).
    pub fn expose(
        &mut self,
        radiance: &[f32],
        distance_m: f64,
        noise: bool,
        rng: &mut ChaCha8Rng,
    ) -> Result<SensorImage> {
        let n = self.width * self.height;
        if radiance.len() != n {
            return Err(Error::config(
                "radiance",
                format!("{} values for a {} x {} sensor", radiance.len(), self.width, self.height),
            ));
        }
        let sigma = self.blur_sigma_px(distance_m);
        self.scratch.clear();
        self.scratch.extend_from_slice(radiance);
        if sigma > 0.05 {
            gaussian_blur(&mut self.scratch, self.width, self.height, sigma);
        }
        self.finish_exposure(noise, rng)
    }

    /// Vignetting, shot and read noise, gain and quantisation of the blurred radiance in `scratch`.
    ///
    /// The noise is counter based: one 64-bit key per frame from `rng`, and each pixel's draws a hash of the
    /// key and the pixel's index, so a pixel's noise depends on nothing else (no sequence to follow, which
    /// keeps the loop short and lets any part of the image be exposed on its own with the same result).
    fn finish_exposure(&mut self, noise: bool, rng: &mut ChaCha8Rng) -> Result<SensorImage> {
        let n = self.width * self.height;
        let c = &self.config;
        let k = c.dn_per_electron();
        let max = f64::from(c.max_dn());
        let mut data = vec![0u16; n];
        if !(noise && c.noise) {
            for ((out, r), v) in data.iter_mut().zip(&self.scratch).zip(&self.vignetting) {
                let mean_e = (f64::from(*r) * f64::from(*v)).max(0.0) * c.full_well_e;
                *out = ((mean_e * k + c.black_level_dn).clamp(0.0, max) + 0.5) as u16;
            }
            return Ok(SensorImage { width: self.width, height: self.height, bit_depth: c.bit_depth, data });
        }
        let model = PixelModel {
            full_well_e: c.full_well_e as f32,
            read_var: (c.read_noise_e * c.read_noise_e) as f32,
            read_e: c.read_noise_e as f32,
            k: k as f32,
            black: c.black_level_dn as f32,
            max: max as f32,
        };
        let key: u64 = rng.random();
        let table = normal_table();
        let mut z = [0f32; NOISE_CHUNK];
        let chunks = data
            .chunks_mut(NOISE_CHUNK)
            .zip(self.scratch.chunks(NOISE_CHUNK))
            .zip(self.vignetting.chunks(NOISE_CHUNK));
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
        Ok(SensorImage { width: self.width, height: self.height, bit_depth: c.bit_depth, data })
    }
}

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
    /// Digital number of `e` electrons.
    #[inline]
    fn dn(&self, e: f32) -> u16 {
        // Clamped first, so the conversion through i32 is exact (and vectorises).
        ((e * self.k + self.black).clamp(0.0, self.max) + 0.5) as i32 as u16
    }
}

/// The standard normals of the pixels `first..first + z.len()` of the frame with `key`.
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn chunk_normals(table: &[f32], key: u64, first: u32, z: &mut [f32]) {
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

/// The inverse normal distribution function at 2^16 equally spaced probabilities (cell centres), for
/// [`table_normal`].
fn normal_table() -> &'static [f32] {
    static TABLE: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let n = 1usize << NORMAL_TABLE_BITS;
        // Cell centres at (i + 0.5) / n keep the table finite at both ends.
        (0..=n)
            .map(|i| inverse_normal_cdf(((i as f64).min(n as f64 - 0.5).max(0.5)) / n as f64) as f32)
            .collect()
    })
}

/// A standard normal from 32 uniform bits: the top 16 index the table of the inverse distribution
/// function, the low 16 interpolate linearly within the cell. Exact to about 1e-4 in the body; the tails
/// are cut at the table's ends (|z| <= 4.42, the distribution's mass beyond is 1e-5), which lowers the
/// variance by about 2e-4 of itself.
#[inline]
fn table_normal(table: &[f32], bits: u32) -> f32 {
    let i = (bits >> (32 - NORMAL_TABLE_BITS)) as usize;
    let f = (bits & ((1 << (32 - NORMAL_TABLE_BITS)) - 1)) as f32 / (1u32 << (32 - NORMAL_TABLE_BITS)) as f32;
    let (a, b) = (table[i], table[(i + 1).min(table.len() - 1)]);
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

/// In-place separable Gaussian blur (clamped borders), kernel out to 3 sigma.
pub fn gaussian_blur(data: &mut [f32], width: usize, height: usize, sigma: f64) {
    let radius = (3.0 * sigma).ceil() as usize;
    let kernel: Vec<f32> = {
        let raw: Vec<f64> = (0..=2 * radius)
            .map(|i| (-((i as f64 - radius as f64).powi(2)) / (2.0 * sigma * sigma)).exp())
            .collect();
        let sum: f64 = raw.iter().sum();
        raw.iter().map(|v| (v / sum) as f32).collect()
    };
    // One line at a time through a padded copy (the border value repeated), so the inner loop has no
    // bounds clamping.
    let blur_line = |line: &[f32], padded: &mut Vec<f32>, out: &mut [f32]| {
        let n = line.len();
        padded.clear();
        padded.extend(std::iter::repeat_n(line[0], radius));
        padded.extend_from_slice(line);
        padded.extend(std::iter::repeat_n(line[n - 1], radius));
        for (x, o) in out.iter_mut().enumerate() {
            *o = padded[x..x + kernel.len()].iter().zip(&kernel).map(|(a, b)| a * b).sum();
        }
    };
    let mut padded = Vec::with_capacity(width + 2 * radius);
    let mut out = vec![0.0f32; width];
    for y in 0..height {
        let row = &mut data[y * width..(y + 1) * width];
        blur_line(row, &mut padded, &mut out[..width]);
        row.copy_from_slice(&out[..width]);
    }
    // Columns: whole rows at a time (cache-friendly and vectorisable), borders clamped.
    let source = data.to_vec();
    for y in 0..height {
        let row = &mut data[y * width..(y + 1) * width];
        row.fill(0.0);
        for (j, w) in kernel.iter().enumerate() {
            let sy = (y + j).saturating_sub(radius).min(height - 1);
            let src = &source[sy * width..(sy + 1) * width];
            for (o, v) in row.iter_mut().zip(src) {
                *o += w * v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use millpose_core::random::poisson;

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

    #[test]
    fn exposing_only_the_region_gives_the_whole_image_result() {
        let camera = Camera::pinhole(64, 48, 100.0, 100.0, 31.5, 23.5);
        for blur in [0.5, 1.3] {
            let config = SensorConfig { lens_blur_px: blur, ..SensorConfig::default() };
            let mut sensor = Sensor::new(&camera, &config).unwrap();
            let background: Vec<f32> =
                (0..64 * 48).map(|i| 0.2 + 0.1 * ((i % 64) as f32 * 0.3).sin()).collect();
            for (x0, y0, x1, y1) in [(10, 8, 30, 20), (0, 0, 12, 9), (50, 30, 64, 48)] {
                let mut radiance = background.clone();
                for y in y0..y1 {
                    for x in x0..x1 {
                        radiance[y * 64 + x] = if (x + y) % 3 == 0 { 0.9 } else { 0.05 };
                    }
                }
                let mut rng = FrameStream::Sensor.rng(1, 0);
                let whole = sensor.expose(&radiance, 1.0, true, &mut rng).unwrap();
                let mut rng = FrameStream::Sensor.rng(1, 0);
                let part = sensor
                    .expose_in_region(&radiance, &background, Some((x0, y0, x1, y1)), 1.0, true, &mut rng)
                    .unwrap();
                assert_eq!(whole.data, part.data, "blur {blur}, region {x0} {y0} {x1} {y1}");
            }
        }
    }

    #[test]
    fn noise_free_exposure_is_the_radiance_scaled_and_quantised() {
        let camera = Camera::pinhole(4, 3, 100.0, 100.0, 1.5, 1.0);
        let config = SensorConfig {
            vignetting_corner: 1.0,
            black_level_dn: 0.0,
            lens_blur_px: 0.0,
            ..SensorConfig::default()
        };
        let mut sensor = Sensor::new(&camera, &config).unwrap();
        let mut rng = FrameStream::Sensor.rng(1, 0);
        let radiance = [0.0, 0.5, 1.0, 2.0, 0.25, 0.75, 0.1, 0.2, 0.3, 0.4, 0.6, 0.9];
        let image = sensor.expose(&radiance, 1.0, false, &mut rng).unwrap();
        let expect: Vec<u16> =
            radiance.iter().map(|r| (f64::from(*r) * 255.0).round().min(255.0) as u16).collect();
        assert_eq!(image.data, expect);
    }

    #[test]
    fn pixel_noise_is_uncorrelated_between_neighbours_and_frames_and_right_when_dark() {
        let (w, h) = (640usize, 480usize);
        let camera = Camera::pinhole(w as u32, h as u32, 800.0, 800.0, 319.5, 239.5);
        let config = SensorConfig {
            bit_depth: 12,
            vignetting_corner: 1.0,
            lens_blur_px: 0.0,
            ..SensorConfig::default()
        };
        let mut sensor = Sensor::new(&camera, &config).unwrap();
        let mut rng = FrameStream::Sensor.rng(11, 0);
        let flat = vec![0.5f32; w * h];
        let deviations = |data: &[u16]| -> Vec<f64> {
            let mean = data.iter().map(|&v| f64::from(v)).sum::<f64>() / data.len() as f64;
            data.iter().map(|&v| f64::from(v) - mean).collect()
        };
        let a = deviations(&sensor.expose(&flat, 1.0, true, &mut rng).unwrap().data);
        let b = deviations(&sensor.expose(&flat, 1.0, true, &mut rng).unwrap().data);
        let correlation = |x: &[f64], y: &[f64]| {
            let xy: f64 = x.iter().zip(y).map(|(p, q)| p * q).sum();
            let xx: f64 = x.iter().map(|p| p * p).sum();
            let yy: f64 = y.iter().map(|q| q * q).sum();
            xy / (xx * yy).sqrt()
        };
        // About 300 000 pairs each: an independent pair's correlation has a standard deviation of 0.002.
        let along_x = correlation(&a[..w * h - 1], &a[1..]);
        let along_y = correlation(&a[..w * (h - 1)], &a[w..]);
        let between_frames = correlation(&a, &b);
        for (what, rho) in [("x", along_x), ("y", along_y), ("frames", between_frames)] {
            assert!(rho.abs() < 0.01, "correlation along {what}: {rho}");
        }
        // Dark pixels (10.5 electrons) take the exact Poisson draw: mean and variance in electrons.
        let dark = vec![0.001f32; w * h];
        let image = sensor.expose(&dark, 1.0, true, &mut rng).unwrap();
        let k = config.dn_per_electron();
        let dn: Vec<f64> = image.data.iter().map(|&v| f64::from(v)).collect();
        let mean = dn.iter().sum::<f64>() / dn.len() as f64;
        let var = dn.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (dn.len() - 1) as f64;
        let electrons = 0.001 * config.full_well_e;
        let expect_mean = k * electrons + config.black_level_dn;
        let expect_var = k * k * (electrons + config.read_noise_e.powi(2)) + 1.0 / 12.0;
        // 307 200 pixels at 12 bits (variance about 2.5 DN^2, quantisation 3 % of it): the mean's standard
        // error is 0.003 DN of about 6 DN, the variance's 0.3 %; the bounds are ten times those.
        assert!((mean - expect_mean).abs() < 0.01 * expect_mean, "dark mean {mean} vs {expect_mean}");
        assert!((var / expect_var - 1.0).abs() < 0.03, "dark variance {var} vs {expect_var}");
    }

    #[test]
    fn poisson_mean_and_variance() {
        let mut rng = FrameStream::Sensor.rng(7, 0);
        for mean in [0.5, 4.0, 25.0, 400.0] {
            let n = 40_000;
            let draws: Vec<f64> = (0..n).map(|_| poisson(mean, &mut rng)).collect();
            let m = draws.iter().sum::<f64>() / n as f64;
            let v = draws.iter().map(|d| (d - m).powi(2)).sum::<f64>() / (n - 1) as f64;
            assert!((m - mean).abs() < 4.0 * (mean / n as f64).sqrt(), "mean {m} vs {mean}");
            assert!((v / mean - 1.0).abs() < 0.05, "variance {v} vs {mean}");
        }
    }

    #[test]
    fn blur_keeps_the_mean_and_spreads_a_point() {
        let (w, h) = (21, 21);
        let mut data = vec![0.0f32; w * h];
        data[10 * w + 10] = 1.0;
        gaussian_blur(&mut data, w, h, 1.5);
        let sum: f32 = data.iter().sum();
        assert!((sum - 1.0).abs() < 1e-5);
        let var_x: f64 = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| f64::from(data[y * w + x]) * (x as f64 - 10.0).powi(2))
            .sum();
        assert!((var_x - 2.25).abs() < 0.01, "{var_x}");
    }

    #[test]
    fn invalid_values_name_their_field() {
        let bad = SensorConfig { bit_depth: 9, ..SensorConfig::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("sensor.bit_depth"));
        let bad = SensorConfig { drop_rate: 1.0, ..SensorConfig::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("sensor.drop_rate"));
        let bad = SensorConfig { exposure_s: 0.2, ..SensorConfig::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("sensor.exposure_s"));
    }
}
