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
use millpose_core::random::SplitMix64;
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

/// Deterministic test data: uniforms in [-0.5, 0.5) from the core's SplitMix64 stream of a seed.
pub struct TestRng(SplitMix64);

impl TestRng {
    pub fn new(seed: u64) -> Self {
        Self(SplitMix64::new(seed))
    }

    pub fn next(&mut self) -> f64 {
        self.0.uniform() - 0.5
    }
}

/// A synthetic machining-like recording: a tool path, torques that depend on the pose, and an LM pose
/// whose error is a smooth function of the torques plus a little noise (so correction methods can win).
pub fn synthetic_recording(rows: usize, seed: u64) -> Recording {
    let mut rng = TestRng::new(seed);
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

use millpose_core::aruco::dictionary::Dictionary;
use millpose_core::image::GrayImage;
use nalgebra::{Matrix3, Point2, Vector3 as V3};

/// Renders markers into a grey image by supersampling (`ss x ss` samples per pixel, pixel centres at
/// integer coordinates): each marker is given by the homography from its unit square (marker image, (0,0)
/// top-left, 6 x 6 cells) to the image, drawn on a white margin of `margin_cells` on a grey background.
pub fn render_markers(
    width: usize,
    height: usize,
    markers: &[(u32, Matrix3<f64>)],
    margin_cells: f64,
    ss: usize,
) -> GrayImage {
    let dictionary = Dictionary::default();
    let inverse: Vec<(Matrix3<f64>, [[u8; 4]; 4])> =
        markers.iter().map(|(id, h)| (h.try_inverse().unwrap(), dictionary.bits(*id).unwrap())).collect();
    let (background, white, black) = (110.0, 215.0, 30.0);
    let mut img = GrayImage::new(width, height);
    for y in 0..height {
        for x in 0..width {
            let mut sum = 0.0;
            for sy in 0..ss {
                for sx in 0..ss {
                    let px = x as f64 - 0.5 + (sx as f64 + 0.5) / ss as f64;
                    let py = y as f64 - 0.5 + (sy as f64 + 0.5) / ss as f64;
                    let mut value = background;
                    for (inv, bits) in &inverse {
                        let q = inv * V3::new(px, py, 1.0);
                        let (u, v) = (q.x / q.z * 6.0, q.y / q.z * 6.0);
                        let m = margin_cells;
                        if u >= -m && u < 6.0 + m && v >= -m && v < 6.0 + m {
                            value = if u < 0.0 || v < 0.0 || u >= 6.0 || v >= 6.0 {
                                white
                            } else {
                                let (c, r) = (u as usize, v as usize);
                                if r == 0 || c == 0 || r == 5 || c == 5 || bits[r - 1][c - 1] == 0 {
                                    black
                                } else {
                                    white
                                }
                            };
                        }
                    }
                    sum += value;
                }
            }
            img.data[y * width + x] = (sum / (ss * ss) as f64).round() as u8;
        }
    }
    img
}

/// The homography of a marker whose corners (top-left, top-right, bottom-right, bottom-left) land at
/// `corners`.
pub fn marker_homography(corners: [Point2<f64>; 4]) -> Matrix3<f64> {
    millpose_core::aruco::sample::square_to_quad(&corners).unwrap()
}
