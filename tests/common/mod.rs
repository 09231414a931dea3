//! Shared helpers of the integration tests: synthetic recordings and the public dataset's location.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    reason = "tests and benchmarks fail loudly"
)]
#![allow(dead_code, reason = "each test binary uses a different subset of the helpers")]

use std::path::PathBuf;

use millpose_core::pose::XyzRpy;
use millpose_core::recording::{DATASET_SAMPLE_PERIOD_SECS, Recording, Sample};
use nalgebra::Vector3;

/// The paper's public dataset: `$MILLPOSE_DATASET`, else `../shared/dataset` beside the checkout (where CI
/// has it). `None` (and the test is skipped, saying so) on a machine without it.
pub fn dataset_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("MILLPOSE_DATASET")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/dataset"));
    if dir.join("Camera_LM_Milling_1.mat").is_file() {
        Some(dir)
    } else {
        eprintln!("skipped: the public dataset is not at {} (set MILLPOSE_DATASET)", dir.display());
        None
    }
}

/// A deterministic uniform in [-0.5, 0.5).
pub struct Lcg(pub u64);

impl Lcg {
    pub fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    }
}

/// A synthetic machining-like recording: a tool path, torques that depend on the pose, and an LM pose
/// whose error is a smooth function of the torques plus a little noise (so correction methods can win).
pub fn synthetic_recording(rows: usize, seed: u64) -> Recording {
    let mut rng = Lcg(seed);
    let samples = (0..rows)
        .map(|i| {
            let t = i as f64 * 0.05;
            let position_m =
                Vector3::new(0.15 * (t * 0.3).sin(), -0.1 + 0.02 * (t * 0.11).cos(), 0.1 * (t * 0.2).cos());
            let rpy_rad = Vector3::new(0.01 * (t * 0.05).sin(), -0.002, 0.004 * (t * 0.07).cos());
            let truth = XyzRpy::new(position_m, rpy_rad);
            let torques_nm: [f64; 6] = std::array::from_fn(|j| {
                let base = [-300.0, -1500.0, -3500.0, 180.0, -30.0, 170.0][j];
                base + 400.0 * position_m[j % 3] + 20.0 * rng.next()
            });
            let error_m = Vector3::new(
                2e-6 * torques_nm[1] + 0.0005 * rng.next(),
                1e-6 * torques_nm[2] + 0.0005 * rng.next(),
                -1.5e-6 * torques_nm[0] + 0.0005 * rng.next(),
            );
            let error_rad = Vector3::new(1e-7 * torques_nm[3], 2e-7 * torques_nm[4], 0.0)
                + Vector3::repeat(1e-4 * rng.next());
            let camera_lm = XyzRpy::new(position_m + error_m, rpy_rad + error_rad);
            Sample { camera_lm, truth, torques_nm }
        })
        .collect();
    Recording { name: "synthetic".to_string(), sample_period_secs: DATASET_SAMPLE_PERIOD_SECS, samples }
}
