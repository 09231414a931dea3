//! Vision benchmarks on the shared marker cases (images rendered independently of millpose).
//!
//! Run: `cargo bench -p millpose-core --bench vision` (images from `$MILLPOSE_MARKER_CASES`, else
//! `../shared/reference/marker_cases`). The side-by-side comparison with OpenCV on the same images and in
//! the same run is `python3 scripts/compare_opencv.py` (see the README).
//!
//! - `detect/<case>`: one 640 x 480 frame through the whole detector (threshold, components, contours,
//!   quads, decoding, subpixel corners), one thread, buffers warm.
//! - `threshold/<case>`, `label/<case>`: the first two stages alone.
//! - `pose/lm-160`: Levenberg-Marquardt from a perturbed start on 160 synthetic corners of the five-face
//!   target (goal: under 20 us; OpenCV's ITERATIVE solvePnP takes 160-200 us).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "benchmarks fail loudly")]

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use millpose_core::aruco::components::Labeller;
use millpose_core::aruco::threshold::AdaptiveThreshold;
use millpose_core::aruco::{Detector, DetectorConfig};
use millpose_core::camera::Camera;
use millpose_core::image::GrayImage;
use millpose_core::pnp::lm::{self, Correspondence, LmConfig};
use millpose_core::target::five_face::FiveFaceConfig;
use nalgebra::{Isometry3, Vector3, Vector6};

fn cases_dir() -> PathBuf {
    std::env::var_os("MILLPOSE_MARKER_CASES").map(PathBuf::from).unwrap_or_else(|| {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/reference/marker_cases")
    })
}

fn detection(c: &mut Criterion) {
    for case in ["flat-sharp", "flat-blurred", "cube"] {
        let path = cases_dir().join(case).join("frame_000.png");
        let Ok(image) = GrayImage::load(&path) else {
            eprintln!("skipping {case}: {} not readable", path.display());
            continue;
        };
        let mut detector = Detector::new(DetectorConfig::default(), image.width, image.height);
        let mut out = Vec::new();
        c.bench_function(&format!("detect/{case}"), |b| {
            b.iter(|| detector.detect(black_box(&image.view()), None, &mut out))
        });
        let mut mask = vec![0u8; image.width * image.height];
        let mut threshold = AdaptiveThreshold::default();
        c.bench_function(&format!("threshold/{case}"), |b| {
            b.iter(|| threshold.apply(black_box(&image.view()), 20, 7, &mut mask))
        });
        let mut labeller = Labeller::default();
        c.bench_function(&format!("label/{case}"), |b| {
            b.iter(|| labeller.label(black_box(&mask), image.width, image.height))
        });
    }
}

fn pose(c: &mut Criterion) {
    let camera = Camera::pinhole(640, 480, 1100.0, 1100.0, 319.5, 239.5);
    let target = FiveFaceConfig::default().build();
    let truth = Isometry3::new(Vector3::new(0.02, -0.03, 1.4), Vector3::new(0.5, -0.6, 0.3));
    // All 160 corners (a pose benchmark does not need visibility: the cost is per correspondence).
    let correspondences: Vec<Correspondence> = target
        .markers
        .iter()
        .flat_map(|m| m.corners_m)
        .map(|p| Correspondence { point_in_target: p, observed_px: camera.project(&(truth * p)).unwrap() })
        .collect();
    assert_eq!(correspondences.len(), 160);
    let active = vec![true; 160];
    let start = lm::perturb(&truth, &Vector6::new(0.01, -0.02, 0.015, 0.005, 0.004, -0.01));
    c.bench_function("pose/lm-160", |b| {
        b.iter(|| lm::solve(&camera, black_box(&correspondences), &active, &start, &LmConfig::default()))
    });
}

criterion_group!(vision, detection, pose);
criterion_main!(vision);
