//! The camera's sensor and optics after the scene's radiance: defocus, vignetting, photon shot noise, read
//! noise, gain, black level and quantisation, plus the frame clock (timestamps, dropped frames). Every
//! random draw comes from the generator passed in.
//!
//! Radiance 1 fills the full well at unit gain. Electrons: `e = radiance * V(x, y) * full_well`, shot noise
//! Poisson(e), read noise Normal(0, read_noise); digital numbers `DN = round(e * K + black)` clamped to
//! `[0, 2^bits - 1]`, with `K = (2^bits - 1) / full_well * 10^(gain_db / 20)`. So the model's variance at
//! mean signal `mu` DN (above black) is `K mu + K^2 read^2 + 1/12`.

mod blur;
mod config;
mod image;
mod noise;

use rand::RngExt;
use rand::rngs::ChaCha8Rng;

use millpose_core::camera::Camera;

use crate::{Error, Result};

pub use blur::gaussian_blur;
pub use config::{Defocus, SensorConfig};
pub use image::SensorImage;
pub use noise::inverse_normal_cdf;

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
        let key: u64 = rng.random();
        noise::expose_noisy(c, &self.scratch, &self.vignetting, key, &mut data);
        Ok(SensorImage { width: self.width, height: self.height, bit_depth: c.bit_depth, data })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use millpose_core::random::FrameStream;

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
}
