//! Vision benchmarks on the shared marker cases (images rendered independently of millpose).
//!
//! Run: `cargo bench -p millpose-core --bench vision` (images from `$MILLPOSE_MARKER_CASES`, else
//! `../shared/reference/marker_cases`). The side-by-side comparison with OpenCV on the same images and in
//! the same run is `python3 scripts/compare_opencv.py` (see docs/vision.md).
//!
//! - `detect/<case>`: one 640 x 480 frame through the whole detector (threshold, components, contours,
//!   quads, decoding, subpixel corners), one thread, buffers warm.
//! - `threshold/<case>`, `label/<case>`: the first two stages alone.
//! - `pose/lm-160`: Levenberg-Marquardt on 160 synthetic corners of the five-face target through a
//!   distorting lens, from a start 1-2 degrees and 5-10 mm off (goal: under 20 us; OpenCV's ITERATIVE
//!   solvePnP takes 160-200 us); `pose/lm-160-tracking` from a tenth of that offset (the previous frame).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "benchmarks fail loudly")]

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use millpose_core::aruco::components::Labeller;
use millpose_core::aruco::threshold::AdaptiveThreshold;
use millpose_core::aruco::{Detector, DetectorConfig};
use millpose_core::camera::Camera;
use millpose_core::image::GrayImage;
use millpose_core::lsq::LmConfig;
use millpose_core::pnp::reprojection::{self, Correspondence};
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
    // A realistic lens: the distortion terms are part of every projection and Jacobian.
    let mut camera = Camera::pinhole(640, 480, 1100.0, 1100.0, 319.5, 239.5);
    camera.distortion =
        millpose_core::camera::Distortion { k1: -0.12, k2: 0.05, p1: 0.0008, p2: -0.0005, k3: 0.0 };
    let target = FiveFaceConfig::default().build();
    let truth = Isometry3::new(Vector3::new(0.02, -0.03, 1.4), Vector3::new(0.5, -0.6, 0.3));
    // All 160 corners (a pose benchmark does not need visibility: the cost is per correspondence).
    let correspondences: Vec<Correspondence> = target
        .markers
        .iter()
        .flat_map(|m| m.corners_m)
        .map(|p| Correspondence::point(p, camera.project(&(truth * p)).unwrap()))
        .collect();
    assert_eq!(correspondences.len(), 160);
    let active = vec![true; 160];
    // Cold: a start 1-2 degrees and 5-10 mm off (a closed-form start); tracking: the previous frame's pose
    // at 10 Hz, a tenth of that.
    for (label, scale) in [("lm-160", 1.0), ("lm-160-tracking", 0.1)] {
        let start =
            reprojection::perturb(&truth, &(Vector6::new(0.01, -0.02, 0.015, 0.005, 0.004, -0.01) * scale));
        c.bench_function(&format!("pose/{label}"), |b| {
            b.iter(|| {
                reprojection::solve(
                    &camera,
                    black_box(&correspondences),
                    &active,
                    &start,
                    &LmConfig::default(),
                )
            })
        });
    }
}

criterion_group!(vision, detection, pose);
criterion_main!(vision);
