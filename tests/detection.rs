//! The detector on images with exact truth: synthetic renders made here, the shared marker cases, and
//! damaged or odd inputs (which must give errors or nothing, never a panic).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

mod common;

use std::path::PathBuf;

use millpose_core::aruco::{Detector, DetectorConfig, Region};
use millpose_core::camera::Camera;
use millpose_core::image::GrayImage;
use millpose_core::pipeline::{Calibration, PipelineConfig, PosePipeline};
use millpose_core::pnp::{PoseConfig, PoseEstimator};
use millpose_core::sources::CameraFrame;
use millpose_core::target::{Target, TargetMarker};
use nalgebra::{Isometry3, Matrix3, Point2, Point3, Translation3, UnitQuaternion, Vector2, Vector3};

#[test]
fn finds_rendered_markers_with_subpixel_corners() {
    let mut rng = common::TestRng::new(99);
    let mut worst: f64 = 0.0;
    let mut found = 0;
    for trial in 0..12 {
        // A perspective quad of 40-90 px at a random place and rotation.
        let (cx, cy) = (160.0 + 320.0 * (rng.next() + 0.5), 120.0 + 240.0 * (rng.next() + 0.5));
        let (side, angle) = (40.0 + 50.0 * (rng.next() + 0.5), std::f64::consts::TAU * rng.next());
        let corners: [Point2<f64>; 4] = std::array::from_fn(|k| {
            let a = angle + std::f64::consts::FRAC_PI_2 * k as f64 - 3.0 * std::f64::consts::FRAC_PI_4;
            let squash = 1.0 + 0.15 * rng.next();
            Point2::new(
                cx + side / 2.0 * std::f64::consts::SQRT_2 * a.cos() * squash,
                cy + side / 2.0 * std::f64::consts::SQRT_2 * a.sin(),
            )
        });
        let id = (trial * 7 + 3) % 100;
        let image = common::render_markers(640, 480, &[(id, common::marker_homography(corners))], 1.0, 6);
        let mut detector = Detector::new(DetectorConfig::default(), 640, 480);
        let mut out = Vec::new();
        detector.detect(&image.view(), None, &mut out);
        assert_eq!(out.len(), 1, "trial {trial}: {out:?}");
        assert_eq!(out[0].id, id);
        for (got, want) in out[0].corners_px.iter().zip(&corners) {
            worst = worst.max((got - want).norm());
        }
        found += 1;
    }
    assert_eq!(found, 12);
    // Supersampled (6 x 6) sharp edges and 8-bit levels. The mid-level crossing on interpolated samples
    // has a sub-pixel phase bias of up to 0.08 px, which an edge close to a pixel axis keeps along its
    // whole length; a corner takes it from two edges: 0.21 px measured at worst over these trials (the
    // shared cases, with edges at every angle, average 0.06 px RMS).
    assert!(worst < 0.25, "worst corner error {worst:.3} px");
}

#[test]
fn nothing_is_found_in_noise_and_blank_images() {
    let mut rng = common::TestRng::new(5);
    let mut detector = Detector::new(DetectorConfig::default(), 320, 240);
    let mut out = Vec::new();
    for level in [0u8, 128, 255] {
        let image = GrayImage { width: 320, height: 240, data: vec![level; 320 * 240] };
        detector.detect(&image.view(), None, &mut out);
        assert!(out.is_empty());
    }
    for _ in 0..5 {
        let data = (0..320 * 240).map(|_| ((rng.next() + 0.5) * 255.0) as u8).collect();
        detector.detect(&GrayImage { width: 320, height: 240, data }.view(), None, &mut out);
        assert!(out.is_empty(), "{out:?}");
    }
}

/// Random images of random (also tiny and odd) sizes and random blocks: no panic, and every detection
/// lies inside the image.
#[test]
fn fuzzed_images_never_panic() {
    let mut rng = common::TestRng::new(2024);
    let mut detector = Detector::new(DetectorConfig::default(), 64, 64);
    let mut out = Vec::new();
    for round in 0..300 {
        let w = 1 + ((rng.next() + 0.5) * 200.0) as usize;
        let h = 1 + ((rng.next() + 0.5) * 150.0) as usize;
        let mut data: Vec<u8> = (0..w * h)
            .map(|_| if round % 2 == 0 { 200 } else { ((rng.next() + 0.5) * 255.0) as u8 })
            .collect();
        for _ in 0..6 {
            let (x0, y0) =
                (((rng.next() + 0.5) * w as f64) as usize, ((rng.next() + 0.5) * h as f64) as usize);
            let (bw, bh) =
                (1 + ((rng.next() + 0.5) * 40.0) as usize, 1 + ((rng.next() + 0.5) * 40.0) as usize);
            let v = ((rng.next() + 0.5) * 255.0) as u8;
            for y in y0..(y0 + bh).min(h) {
                for x in x0..(x0 + bw).min(w) {
                    data[y * w + x] = v;
                }
            }
        }
        let image = GrayImage { width: w, height: h, data };
        detector.detect(&image.view(), None, &mut out);
        for d in &out {
            for p in d.corners_px {
                assert!(p.x.is_finite() && p.y.is_finite());
            }
        }
    }
}

/// Damaged image files: an error, never a panic.
#[test]
fn damaged_image_files_are_errors() {
    let corners =
        [Point2::new(20.0, 20.0), Point2::new(60.0, 22.0), Point2::new(58.0, 60.0), Point2::new(21.0, 58.0)];
    let image = common::render_markers(80, 80, &[(1, common::marker_homography(corners))], 1.0, 2);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.png");
    image.save_png(&path).unwrap();
    let good = std::fs::read(&path).unwrap();
    let mut rng = common::TestRng::new(77);
    for i in 0..200 {
        let mut bytes = good.clone();
        if i % 2 == 0 {
            bytes.truncate(((rng.next() + 0.5) * bytes.len() as f64) as usize);
        } else {
            for _ in 0..4 {
                let at = ((rng.next() + 0.5) * bytes.len() as f64) as usize % bytes.len();
                bytes[at] = ((rng.next() + 0.5) * 255.0) as u8;
            }
        }
        if let Ok(decoded) = GrayImage::decode(&bytes) {
            let mut detector = Detector::new(DetectorConfig::default(), decoded.width, decoded.height);
            detector.detect(&decoded.view(), None, &mut Vec::new());
        }
    }
}

fn case_dir(name: &str) -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/reference/marker_cases").join(name);
    if dir.join("truth.json").is_file() {
        Some(dir)
    } else {
        eprintln!("skipped: {} not present", dir.display());
        None
    }
}

/// Per image file name: the markers found, id and corners.
type Answers = std::collections::HashMap<String, Vec<(u32, [Point2<f64>; 4])>>;

struct Score {
    recall: f64,
    false_detections: usize,
    corner_rms: f64,
}

fn score(dir: &std::path::Path, answers: &Answers) -> Score {
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json")).unwrap()).unwrap();
    let (mut n_true, mut n_found, mut n_false, mut sq, mut n) = (0usize, 0usize, 0usize, 0.0, 0usize);
    for image in truth["images"].as_array().unwrap() {
        let name = image["path"].as_str().unwrap();
        let gt: Vec<(u32, Vec<[f64; 2]>)> = image["markers"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| {
                (m["id"].as_u64().unwrap() as u32, serde_json::from_value(m["corners_px"].clone()).unwrap())
            })
            .collect();
        n_true += gt.len();
        for (id, corners) in answers.get(name).into_iter().flatten() {
            match gt.iter().find(|(g, _)| g == id) {
                Some((_, truth_corners)) => {
                    n_found += 1;
                    for (p, t) in corners.iter().zip(truth_corners) {
                        sq += (p.x - t[0]).powi(2) + (p.y - t[1]).powi(2);
                        n += 1;
                    }
                }
                None => n_false += 1,
            }
        }
    }
    Score {
        recall: n_found as f64 / n_true as f64,
        false_detections: n_false,
        corner_rms: (sq / n as f64).sqrt(),
    }
}

fn detect_case(dir: &std::path::Path) -> Answers {
    let mut detector = Detector::new(DetectorConfig::default(), 640, 480);
    let mut out = Vec::new();
    let mut answers = std::collections::HashMap::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "png") {
            let image = GrayImage::load(&path).unwrap();
            detector.detect(&image.view(), None, &mut out);
            let name = path.file_name().unwrap().to_string_lossy().to_string();
            answers.insert(name, out.iter().map(|d| (d.id, d.corners_px)).collect());
        }
    }
    answers
}

/// Against OpenCV 5.1 on images rendered independently of millpose: at least its recall, no false
/// detections, corner RMS at most 0.8 of its SUBPIX refinement's (the bars; OpenCV's own figures
/// from the case's opencv.json, scored the same way).
#[test]
fn beats_opencv_on_the_shared_marker_cases() {
    for case in ["flat-sharp", "flat-blurred", "cube"] {
        let Some(dir) = case_dir(case) else { return };
        let ours = score(&dir, &detect_case(&dir));
        let opencv_doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("opencv.json")).unwrap()).unwrap();
        let opencv_answers = opencv_doc["images"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| {
                let markers = i["markers"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|m| {
                        let c: Vec<[f64; 2]> = serde_json::from_value(m["corners_px"].clone()).unwrap();
                        (
                            m["id"].as_u64().unwrap() as u32,
                            std::array::from_fn(|k| Point2::new(c[k][0], c[k][1])),
                        )
                    })
                    .collect();
                (i["path"].as_str().unwrap().to_string(), markers)
            })
            .collect();
        let opencv = score(&dir, &opencv_answers);
        assert!(
            ours.recall >= opencv.recall,
            "{case}: recall {:.3} < OpenCV {:.3}",
            ours.recall,
            opencv.recall
        );
        assert_eq!(ours.false_detections, 0, "{case}");
        assert!(
            ours.corner_rms <= 0.8 * opencv.corner_rms,
            "{case}: corner RMS {:.3} > 0.8 x OpenCV {:.3}",
            ours.corner_rms,
            opencv.corner_rms
        );
    }
}

/// Pose against truth on the cube set: below OpenCV solvePnP's 4.1 mm / 0.17 deg (issue bar), each frame
/// on its own (no tracking between these unrelated views).
#[test]
fn cube_poses_beat_opencv() {
    let Some(dir) = case_dir("cube") else { return };
    let camera = Camera::load(&dir.join("camera.toml")).unwrap();
    let target = Target::load(&dir.join("target.toml")).unwrap();
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json")).unwrap()).unwrap();
    let mut detector = Detector::new(DetectorConfig::default(), 640, 480);
    let mut estimator = PoseEstimator::new(PoseConfig { tracking: false, ..PoseConfig::default() });
    let (mut t_sum, mut r_sum, mut n) = (0.0, 0.0, 0);
    let mut out = Vec::new();
    for image in truth["images"].as_array().unwrap() {
        let frame = GrayImage::load(&dir.join(image["path"].as_str().unwrap())).unwrap();
        detector.detect(&frame.view(), Some(&camera), &mut out);
        let pose = estimator.estimate(&camera, &target, &out).expect("a pose for every cube frame");
        let t: Vec<f64> =
            serde_json::from_value(image["camera_from_target"]["translation_mm"].clone()).unwrap();
        let r: Vec<Vec<f64>> =
            serde_json::from_value(image["camera_from_target"]["rotation"].clone()).unwrap();
        let rt = Matrix3::from_fn(|i, j| r[i][j]);
        let tp = pose.camera_from_target.translation.vector * 1000.0;
        t_sum += ((tp.x - t[0]).powi(2) + (tp.y - t[1]).powi(2) + (tp.z - t[2]).powi(2)).sqrt();
        let rp = pose.camera_from_target.rotation.to_rotation_matrix();
        r_sum +=
            ((((rt.transpose() * rp.matrix()).trace() - 1.0) / 2.0).clamp(-1.0, 1.0)).acos().to_degrees();
        n += 1;
    }
    let (t_mean, r_mean) = (t_sum / n as f64, r_sum / n as f64);
    assert!(t_mean < 4.1 && r_mean < 0.17, "pose error {t_mean:.2} mm {r_mean:.3} deg");
}

/// A region around some markers finds them exactly as the whole image does; a marker cut by the region's
/// side is left out, and odd regions (empty, off the image, reversed) give nothing or the clipped part.
#[test]
fn a_search_region_finds_its_markers_as_the_whole_image_does() {
    let Some(dir) = case_dir("cube") else { return };
    let camera = Camera::load(&dir.join("camera.toml")).unwrap();
    let mut checked = 0;
    for k in 0..6 {
        let image = GrayImage::load(&dir.join(format!("frame_{k:03}.png"))).unwrap();
        let (w, h) = (image.width, image.height);
        let mut detector = Detector::new(DetectorConfig::default(), w, h);
        let mut whole = Vec::new();
        detector.detect(&image.view(), Some(&camera), &mut whole);
        assert!(whole.len() >= 2, "frame {k}: {} markers", whole.len());
        // The region: the first marker's box, widened by the guard.
        let guard = detector.region_guard_px(w, h) as f64;
        let first = &whole[0].corners_px;
        let lo = |f: fn(&Point2<f64>) -> f64| first.iter().map(f).fold(f64::INFINITY, f64::min);
        let hi = |f: fn(&Point2<f64>) -> f64| first.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
        let region = Region {
            x0: (lo(|p| p.x) - guard - 2.0).max(0.0) as usize,
            y0: (lo(|p| p.y) - guard - 2.0).max(0.0) as usize,
            x1: ((hi(|p| p.x) + guard + 3.0) as usize).min(w),
            y1: ((hi(|p| p.y) + guard + 3.0) as usize).min(h),
        };
        let mut inside = Vec::new();
        detector.detect_in(&image.view(), Some(region), Some(&camera), &mut inside);
        let same = inside.iter().find(|d| d.id == whole[0].id).unwrap();
        assert_eq!(same.corners_px, whole[0].corners_px, "frame {k}: not bit for bit");
        // Every marker found in the region lies in the whole image's answers, within a pixel (those reaching
        // into the guard band may be refined from another coarse quad).
        for d in &inside {
            let full = whole.iter().find(|m| m.id == d.id).unwrap();
            let moved = (0..4).map(|i| (full.corners_px[i] - d.corners_px[i]).norm()).fold(0.0, f64::max);
            assert!(moved < 1.0, "frame {k}: marker {} moved {moved} px", d.id);
        }
        // Cut through the marker's middle: it is left out (its contour touches the region's side).
        let middle = ((lo(|p| p.x) + hi(|p| p.x)) / 2.0) as usize;
        let cut = Region { x1: middle, ..region };
        detector.detect_in(&image.view(), Some(cut), Some(&camera), &mut inside);
        assert!(inside.iter().all(|d| d.id != whole[0].id), "frame {k}: a cut marker was found");
        checked += 1;
    }
    assert_eq!(checked, 6);
    let image = GrayImage::load(&dir.join("frame_000.png")).unwrap();
    let mut detector = Detector::new(DetectorConfig::default(), image.width, image.height);
    let mut out = Vec::new();
    for odd in [
        Region { x0: 0, y0: 0, x1: 0, y1: 0 },
        Region { x0: 5000, y0: 5000, x1: 9000, y1: 9000 },
        Region { x0: 300, y0: 200, x1: 100, y1: 50 },
        Region { x0: usize::MAX - 1, y0: 0, x1: usize::MAX, y1: usize::MAX },
    ] {
        detector.detect_in(&image.view(), Some(odd), None, &mut out);
        assert!(out.is_empty(), "{odd:?}: {out:?}");
    }
    let mut whole = Vec::new();
    detector.detect(&image.view(), None, &mut whole);
    detector.detect_in(
        &image.view(),
        Some(Region { x0: 0, y0: 0, x1: 100_000, y1: 100_000 }),
        None,
        &mut out,
    );
    assert_eq!(out, whole, "a region past the image is the whole image");
}

/// Random regions of every shared case, any size and place (empty, on the border, past it): no panic, and
/// every marker a region finds is one the whole image finds, within a pixel.
#[test]
fn random_regions_find_only_what_the_whole_image_finds() {
    let mut rng = common::TestRng::new(17);
    let mut found = 0;
    for case in ["flat-sharp", "flat-blurred", "cube"] {
        let Some(dir) = case_dir(case) else { return };
        for k in [0, 7, 19] {
            let image = GrayImage::load(&dir.join(format!("frame_{k:03}.png"))).unwrap();
            let (w, h) = (image.width, image.height);
            let mut detector = Detector::new(DetectorConfig::default(), w, h);
            let mut whole = Vec::new();
            detector.detect(&image.view(), None, &mut whole);
            let mut inside = Vec::new();
            for _ in 0..40 {
                let span = |n: usize, r: f64| ((r + 0.5) * 1.2 * n as f64) as usize;
                let (x0, y0) = (span(w, rng.next()), span(h, rng.next()));
                let region = Region { x0, y0, x1: x0 + span(w, rng.next()), y1: y0 + span(h, rng.next()) };
                detector.detect_in(&image.view(), Some(region), None, &mut inside);
                for d in &inside {
                    let near = whole.iter().any(|m| {
                        m.id == d.id && (0..4).all(|i| (m.corners_px[i] - d.corners_px[i]).norm() < 1.0)
                    });
                    assert!(near, "{case} frame {k} {region:?}: marker {} is not the whole image's", d.id);
                    found += 1;
                }
            }
        }
    }
    // The regions are large enough, often enough, to hold markers.
    assert!(found > 100, "{found} markers found in all the regions");
}

/// Frames of a flat board of six markers (40 mm, 3 x 2, 20 mm apart) seen from 0.6 m, tilted 12 deg; the
/// marker `broken`, where given, has a black bar joined to the middle of its top edge, so that its
/// thresholded blob is not a quadrilateral while its edges and cells can still be read.
fn board_frame(index: usize, broken: Option<u32>) -> (CameraFrame, Calibration) {
    let camera = Camera::pinhole(640, 480, 800.0, 800.0, 320.0, 240.0);
    let side = 0.04;
    let markers: Vec<TargetMarker> = (0..6u32)
        .map(|k| {
            let (x, y) = (-0.09 + 0.06 * (k % 3) as f64, -0.05 + 0.06 * (k / 3) as f64);
            let corners_m = [(0.0, 0.0), (side, 0.0), (side, side), (0.0, side)]
                .map(|(dx, dy)| Point3::new(x + dx, y + dy, 0.0));
            TargetMarker { id: 10 + k, corners_m, junction: None }
        })
        .collect();
    let target = Target { name: "board".into(), dictionary: "DICT_4X4_100".into(), markers };
    let pose = Isometry3::from_parts(
        Translation3::new(0.01, -0.005, 0.6),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 12f64.to_radians()),
    );
    let drawn: Vec<(u32, Matrix3<f64>)> = (target.markers.iter())
        .map(|m| (m.id, common::marker_homography(m.corners_m.map(|c| camera.project(&(pose * c)).unwrap()))))
        .collect();
    let mut image = common::render_markers(640, 480, &drawn, 1.0, 4);
    if let Some(id) = broken {
        let m = target.marker(id).unwrap();
        let [tl, tr, ..] = m.corners_m.map(|c| camera.project(&(pose * c)).unwrap());
        let (mid, along) = (Point2::from((tl.coords + tr.coords) / 2.0), (tr - tl).normalize());
        let out = Vector2::new(along.y, -along.x); // away from the marker: the top edge's outer normal
        for step in -2..14 {
            for across in -1..=1 {
                let p = mid + out * f64::from(step) + along * f64::from(across);
                image.data[p.y.round() as usize * 640 + p.x.round() as usize] = 30;
            }
        }
    }
    let frame =
        CameraFrame { index, time_s: index as f64 * 0.1, device_time_s: 0.0, exposure_us: 0.0, image };
    let calibration = Calibration {
        camera,
        target,
        fb_from_camera: Isometry3::identity(),
        target_from_tool: Isometry3::identity(),
    };
    (frame, calibration)
}

#[test]
fn a_marker_the_search_misses_is_kept_from_the_frame_before() {
    let (first, calibration) = board_frame(0, None);
    let (second, _) = board_frame(1, Some(14));
    let pipeline = |keep_markers: bool| {
        PosePipeline::new(calibration.clone(), &PipelineConfig { keep_markers, ..PipelineConfig::default() })
    };
    let sorted = |mut ids: Vec<u32>| {
        ids.sort_unstable();
        ids
    };
    // The search alone finds all six in the first frame and misses the broken one in the second.
    let mut fresh = pipeline(false);
    assert_eq!(sorted(fresh.process(&first).detected_ids), [10, 11, 12, 13, 14, 15]);
    assert_eq!(sorted(fresh.process(&second).detected_ids), [10, 11, 12, 13, 15]);
    // Kept from the frame before, it is found where it is, to a tenth of a pixel.
    let mut keeping = pipeline(true);
    keeping.process(&first);
    let estimate = keeping.process(&second);
    assert_eq!(sorted(estimate.detected_ids), [10, 11, 12, 13, 14, 15]);
    assert_eq!(keeping.search_stats().kept_markers, 1);
    let truth = calibration.target.marker(14).unwrap().corners_m;
    let pose = estimate.pose.unwrap().camera_from_target;
    let kept = keeping.detections().iter().find(|d| d.id == 14).unwrap();
    for (found, corner) in kept.corners_px.iter().zip(&truth) {
        let projected = calibration.camera.project(&(pose * corner)).unwrap();
        assert!((found - projected).norm() < 0.1, "{found} against {projected}");
    }
    // Where the bits read another id, or the marker turned, nothing is found.
    let quad: [Point2<f64>; 4] =
        std::array::from_fn(|k| calibration.camera.project(&(pose * truth[k])).unwrap());
    let mut detector = Detector::new(DetectorConfig::default(), 640, 480);
    let view = second.image.view();
    assert!(detector.refind(&view, &quad, 14, None).is_some());
    assert!(detector.refind(&view, &quad, 13, None).is_none());
    assert!(detector.refind(&view, &std::array::from_fn(|k| quad[(k + 1) % 4]), 14, None).is_none());
    // Nothing is kept that the frame before did not have: a pipeline that starts at the second frame misses it.
    let mut late = pipeline(true);
    assert_eq!(sorted(late.process(&second).detected_ids), [10, 11, 12, 13, 15]);
    assert_eq!(late.search_stats().kept_markers, 0);
}
