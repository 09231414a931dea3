//! The per-pass uniforms: the pose, the camera, the sub-pixel jitter and the lighting of each pass, in
//! WGSL's uniform layout.

use nalgebra::{Isometry3, Vector3};

use super::{FrameScene, MAX_POSES, NEAR_M, PASS_STRIDE, Renderer};
use crate::{Error, Result};

impl Renderer {
    /// Writes the per-pass uniforms; returns each pass's pose.
    pub(super) fn upload(&mut self, frame: &FrameScene<'_>) -> Result<Vec<Isometry3<f64>>> {
        let poses = frame.camera_from_target;
        if poses.is_empty() || poses.len() > MAX_POSES {
            return Err(Error::config(
                "frame",
                format!("{} poses over the exposure (1..={MAX_POSES} expected)", poses.len()),
            ));
        }
        if !frame.face_gain.is_empty() && frame.face_gain.len() != self.scene.faces.len() {
            return Err(Error::config(
                "frame.face_gain",
                format!("{} gains for {} faces", frame.face_gain.len(), self.scene.faces.len()),
            ));
        }
        if poses
            .iter()
            .any(|p| !p.translation.vector.iter().chain(p.rotation.coords.iter()).all(|v| v.is_finite()))
        {
            return Err(Error::config("frame", "a pose is not finite"));
        }
        if frame.face_gain.iter().any(|g| !(g.is_finite() && *g >= 0.0)) {
            return Err(Error::config("frame.face_gain", "gains must be finite and not negative"));
        }
        let s = self.settings;
        let light_in_camera = s.light_in_camera.try_normalize(0.0).unwrap_or_else(|| -Vector3::z());
        let passes = s.passes as usize;
        let c = &self.camera;
        let d = c.distortion.to_array();
        let mut bytes = vec![0u8; PASS_STRIDE * passes];
        let mut pass_poses = Vec::with_capacity(passes);
        let time_step = coprime_near(passes, 0.382);
        for k in 0..passes {
            // Times decorrelated from the jitter (another stride through the passes).
            let pose = poses[(k * time_step % passes) * poses.len() / passes];
            pass_poses.push(pose);
            let light = pose.inverse().rotation * light_in_camera;
            let (jx, jy) = jitter(k, passes);
            let mut w = Std140::default();
            let m = pose.to_homogeneous();
            for col in 0..4 {
                w.f32x4([m[(0, col)], m[(1, col)], m[(2, col)], m[(3, col)]]);
            }
            w.f32x4([c.fx, c.fy, c.cx, c.cy]);
            w.f32x4([c.skew, d[0], d[1], d[2]]);
            w.f32x4([d[3], d[4], f64::from(c.width), f64::from(c.height)]);
            w.f32x4([jx, jy, NEAR_M, 0.0]);
            w.f32x4([light.x, light.y, light.z, s.ambient]);
            let mut gains = [s.exposure_gain; 64];
            for (fi, g) in gains.iter_mut().take(self.scene.faces.len()).enumerate() {
                *g *= frame.face_gain.get(fi).copied().unwrap_or(1.0);
            }
            for chunk in gains.chunks_exact(4) {
                w.f32x4([chunk[0], chunk[1], chunk[2], chunk[3]]);
            }
            bytes[k * PASS_STRIDE..k * PASS_STRIDE + w.bytes.len()].copy_from_slice(&w.bytes);
        }
        self.queue.write_buffer(&self.pipelines.passes, 0, &bytes);
        Ok(pass_poses)
    }
}

/// The integer in `1..n` nearest `fraction * n` that is coprime with `n` (1 for `n <= 2`).
fn coprime_near(n: usize, fraction: f64) -> usize {
    if n <= 2 {
        return 1;
    }
    let gcd = |mut a: usize, mut b: usize| {
        while b != 0 {
            (a, b) = (b, a % b);
        }
        a
    };
    let target = (fraction * n as f64).round() as usize;
    (0..n)
        .flat_map(|d| [target + d, target.saturating_sub(d)])
        .find(|&s| s >= 1 && s < n && gcd(s, n) == 1)
        .unwrap_or(1)
}

/// Sub-pixel jitter of pass `k` of `n` (pixels, about the pixel centre): a rook pattern, `n` distinct
/// evenly spaced offsets along x and along y, the y order a stride of about 0.618 n through them (a
/// lattice close to the Fibonacci one), so edges of any direction are area-sampled in steps of `1 / n`.
pub fn jitter(k: usize, n: usize) -> (f64, f64) {
    let stride = coprime_near(n, 0.618);
    let x = (k as f64 + 0.5) / n as f64 - 0.5;
    let y = ((k * stride) % n) as f64 + 0.5;
    (x, y / n as f64 - 0.5)
}

/// Packs values in WGSL's uniform layout (everything here is 16-byte vectors).
#[derive(Default)]
struct Std140 {
    bytes: Vec<u8>,
}

impl Std140 {
    fn f32x4(&mut self, v: [f64; 4]) {
        for x in v {
            self.bytes.extend_from_slice(&(x as f32).to_le_bytes());
        }
    }
}
