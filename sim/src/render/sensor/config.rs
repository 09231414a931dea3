//! The sensor's and lens's settings.

use serde::{Deserialize, Serialize};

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
    /// Time from a frame's mid-exposure until its pose reaches the sampler, s: the transfer, the
    /// detection and LM, and the offset of the camera computer's clock from the sampler's. Frames are
    /// stamped on arrival, and the 10 Hz sampler takes the latest frame that has arrived, so the LM pose is
    /// this much older than the truth beside it (or one frame period, at 10 Hz frames).
    pub pipeline_latency_s: f64,
    /// Whether the camera's pipeline keeps markers from frame to frame (core
    /// `PipelineConfig::keep_markers`: a marker the frame before used and this frame's search missed is
    /// looked for where this frame's pose puts it), in the camera's registration and in the run. On by
    /// default: the real LM rotation error holds plateaus for about a second and jumps between them 0.7-0.95
    /// times a second (milling-1, milling-2, hole-milling), which a pipeline that carries its marker set
    /// from frame to frame does, and one that finds oblique markers in some frames only does not
    /// (docs/fidelity.md, sessions 10 and 11).
    pub keep_markers: bool,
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
            pipeline_latency_s: 0.0,
            keep_markers: true,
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
            ("pipeline_latency_s", self.pipeline_latency_s),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, format!("{v} must be zero or more"));
            }
        }
        if self.pipeline_latency_s > 1.0 {
            return bad("pipeline_latency_s", format!("{} s is more than 1 s", self.pipeline_latency_s));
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
        if !(1..=crate::render::gpu::MAX_PASSES as u32).contains(&self.exposure_samples) {
            return bad(
                "exposure_samples",
                format!("{} is outside 1..={}", self.exposure_samples, crate::render::gpu::MAX_PASSES),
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests fail loudly")]
    use super::*;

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
