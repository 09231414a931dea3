//! The twin camera: the GPU image against the CPU ray caster, the core's detector on noise-free renders,
//! the sensor's noise statistics, determinism, the frame clock and the configuration errors.
//!
//! These run on whatever adapter wgpu finds (lavapipe or llvmpipe in CI).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

use std::path::Path;

use millpose_core::aruco::{Detector, DetectorConfig};
use millpose_core::camera::{Camera, Distortion};
use millpose_core::progress::NoProgress;
use millpose_core::random::FrameStream;
use millpose_core::target::five_face::FiveFaceConfig;
use millpose_sim::cell::Cell;
use millpose_sim::machining::{MachiningConfig, MachiningRun, simulate};
use millpose_sim::process::paths::ProcessSpec;
use millpose_sim::render::geometry::{Background, BodyConfig, HitKind, SceneGeometry};
use millpose_sim::render::rig::CameraRig;
use millpose_sim::render::{FrameScene, RenderSettings, Renderer, Sensor, SensorConfig};
use millpose_sim::scenario::Scenario;
use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector3};

/// A short milling-1 scenario rendered with 16 passes (noise-free frames to be judged to hundredths of a
/// pixel want the full anti-aliasing).
fn scenario(extra: &str) -> Scenario {
    let text = format!(
        "name = \"test\"\nprocess = \"milling-1\"\nduration_s = 4.0\nseed = 3\n[render]\npasses = 16\n{extra}"
    );
    Scenario::parse(&text, Path::new("test.toml")).unwrap()
}

fn run(scenario: &Scenario) -> MachiningRun {
    let mut config = MachiningConfig::new(ProcessSpec::of(scenario.file.process), scenario.file.duration_s);
    config.sample_rate_hz = 100.0;
    simulate(&Cell::default(), &config, &NoProgress).unwrap()
}

fn rig(scenario: &Scenario) -> CameraRig {
    let fb_from_camera = scenario.fb_from_camera(&Cell::default()).unwrap();
    CameraRig::new(
        &scenario.camera,
        fb_from_camera,
        &scenario.target,
        &Cell::default(),
        &scenario.rig_config(),
    )
    .unwrap()
}

/// A strongly distorted camera looking at the five-face target obliquely.
fn oblique_view() -> (Camera, Isometry3<f64>) {
    let mut camera = Camera::pinhole(640, 480, 1250.0, 1250.0, 318.7, 241.2);
    camera.distortion = Distortion::from_array([-0.25, 0.15, 0.001, -0.0008, 0.0]);
    let rotation = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 2.6)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.35);
    (camera, Isometry3::from_parts(Translation3::new(0.02, -0.01, 1.35), rotation))
}

/// The renderer draws what the CPU ray caster (f64, through the core camera's own unprojection) sees: on a
/// strongly distorted camera, area-averaged over 24 x 24 rays a pixel, the GPU's 16 jittered passes agree to
/// a fraction of a percent on average, and at edges the coverage is unbiased (so edges are neither moved
/// nor widened) with the error of 16 samples.
#[test]
fn the_gpu_image_is_what_the_cpu_ray_caster_sees() {
    let (camera, pose) = oblique_view();
    let target = FiveFaceConfig::default().build();
    let mut scene = SceneGeometry::from_target(&target, &BodyConfig::default()).unwrap();
    scene.background = Background { mean: 0.25, contrast: 0.0, frequency: 1.0 };
    // Flat lighting: the radiance is the albedo.
    let settings = RenderSettings { passes: 16, ambient: 1.0, ..RenderSettings::default() };
    let mut renderer = Renderer::new(&camera, &scene, &settings).unwrap();
    let mut gpu = Vec::new();
    renderer.render(&FrameScene { camera_from_target: &[pose], face_gain: &[] }, &mut gpu).unwrap();
    assert_eq!(gpu.len(), 640 * 480);

    let target_from_camera = pose.inverse();
    let eye = target_from_camera * Point3::origin();
    let albedo = |ray: Vector3<f64>| match scene.trace(&eye, &(target_from_camera.rotation * ray)).kind {
        HitKind::Background => 0.25,
        HitKind::Face(f) => scene.faces[f].white,
        HitKind::Marker(m, cx, cy) => {
            let face = &scene.faces[scene.markers[m].face];
            if scene.markers[m].cell_is_white(cx, cy) { face.white } else { face.black }
        }
        HitKind::Cylinder(c) => scene.cylinders[c].albedo,
    };
    let n = 24;
    let (mut abs_sum, mut count, mut edge_abs, mut edge_signed, mut edges) = (0.0, 0, 0.0, 0.0, 0);
    for j in (90..410).step_by(4) {
        for i in (140..520).step_by(4) {
            let (mut sum, mut lo, mut hi) = (0.0, f64::INFINITY, f64::NEG_INFINITY);
            for a in 0..n {
                for b in 0..n {
                    let p = Point2::new(
                        i as f64 - 0.5 + (a as f64 + 0.5) / n as f64,
                        j as f64 - 0.5 + (b as f64 + 0.5) / n as f64,
                    );
                    let v = albedo(camera.unproject(&p).unwrap());
                    sum += v;
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
            }
            let diff = f64::from(gpu[j * 640 + i]) - sum / (n * n) as f64;
            abs_sum += diff.abs();
            count += 1;
            if hi - lo > 0.1 {
                edge_abs += diff.abs() / (hi - lo);
                edge_signed += diff / (hi - lo);
                edges += 1;
            }
        }
    }
    let mean_abs = abs_sum / count as f64;
    let (edge_abs, edge_signed) = (edge_abs / edges as f64, edge_signed / edges as f64);
    eprintln!(
        "GPU vs CPU: mean |diff| {mean_abs:.5}, edges {edges}: coverage error {edge_abs:.4}, bias {edge_signed:+.5}"
    );
    assert!(edges > 300, "{edges} edge pixels");
    assert!(mean_abs < 0.003, "mean |GPU - CPU| {mean_abs:.5}");
    assert!(edge_abs < 0.05, "mean coverage error at edges {edge_abs:.4}");
    assert!(edge_signed.abs() < 0.01, "coverage bias at edges {edge_signed:+.4}");
}

/// The check of renderer and detector together: on noise-free frames of a machining run (the
/// default optics and motion blur), the core's detector finds every marker that is wholly in sight, seen
/// within 60 degrees of its normal and at least 20 px wide, and where nothing else touches a marker in the
/// image (its quiet zone visible: `clear`) its corners lie within 0.05 px RMS of the projected truth. The
/// camera stands where the check was set up, on the +y side: from the default camera of the process cells
/// (along the reach), one of these frames shows two wedge markers abutting in the image (marker 13's
/// border within a pixel of its neighbour's), whose thresholded blobs merge, so the search cannot see it
/// as a quadrilateral (a stream that keeps markers, `keep_markers`, can carry it over from a frame before).
#[test]
fn the_detector_finds_every_clear_marker_of_noise_free_frames_to_five_hundredths_of_a_pixel() {
    let scenario = scenario("[camera]\ndirection = [0.35, 1.0, 0.5]\n");
    let run = run(&scenario);
    let mut rig = rig(&scenario);
    let camera = scenario.camera;
    let mut detector = Detector::new(DetectorConfig::default(), 640, 480);
    let mut found = Vec::new();
    let (mut sq, mut corners, mut easy, mut visible) = (0.0, 0, 0, 0);
    for k in 0..6 {
        let t = 0.5 + 0.6 * k as f64;
        let frame = rig.capture(&run.samples, k, t, false).unwrap();
        let gray = frame.image.to_gray8();
        detector.detect(&gray.view(), Some(&camera), &mut found);
        visible += frame.markers.len();
        for m in frame.markers.iter().filter(|m| !m.occluded && m.view_angle_deg < 60.0 && m.side_px >= 20.0)
        {
            let d = found
                .iter()
                .find(|d| d.id == m.id)
                .unwrap_or_else(|| panic!("frame {k}: marker {} missed", m.id));
            if m.clear {
                easy += 1;
                for (p, q) in d.corners_px.iter().zip(&m.corners_px) {
                    sq += (p.x - q[0]).powi(2) + (p.y - q[1]).powi(2);
                    corners += 1;
                }
            }
        }
        // Nothing is found that is not there.
        for d in &found {
            assert!(frame.markers.iter().any(|m| m.id == d.id), "frame {k}: marker {} is not visible", d.id);
        }
    }
    let rms = (sq / corners as f64).sqrt();
    eprintln!("noise-free frames: {easy} clear markers of {visible} visible, corner RMS {rms:.4} px");
    assert!(easy >= 12, "{easy} clear markers of {visible} visible");
    assert!(rms <= 0.05, "corner RMS {rms:.4} px over {easy} markers");
}

/// Mean and variance of the digital numbers at several signal levels follow the model: mean
/// `K e + black`, variance `K^2 (e + read^2) + 1/12` (shot noise, read noise, quantisation), at 8 and 12
/// bits.
#[test]
fn noise_statistics_match_the_sensor_model() {
    let camera = Camera::pinhole(320, 240, 400.0, 400.0, 159.5, 119.5);
    // No target in view: the image is the flat background.
    let mut scene = SceneGeometry {
        faces: vec![],
        markers: vec![],
        cylinders: vec![],
        background: Background::default(),
    };
    scene.background.contrast = 0.0;
    let pose = Isometry3::translation(0.0, 0.0, 2.0);
    for bits in [8, 12] {
        for level in [0.05, 0.2, 0.5, 0.8] {
            scene.background.mean = level;
            let mut renderer =
                Renderer::new(&camera, &scene, &RenderSettings { passes: 1, ..RenderSettings::default() })
                    .unwrap();
            let mut radiance = Vec::new();
            renderer
                .render(&FrameScene { camera_from_target: &[pose], face_gain: &[] }, &mut radiance)
                .unwrap();
            assert!(radiance.iter().all(|&r| (f64::from(r) - level).abs() < 1e-6));
            let config = SensorConfig {
                bit_depth: bits,
                vignetting_corner: 1.0,
                lens_blur_px: 0.0,
                ..SensorConfig::default()
            };
            let mut sensor = Sensor::new(&camera, &config).unwrap();
            let mut rng = FrameStream::Sensor.rng(bits as u64 * 100 + (level * 100.0) as u64, 0);
            let (mut sum, mut sum2, mut n) = (0.0, 0.0, 0.0);
            for _ in 0..4 {
                let image = sensor.expose(&radiance, 2.0, true, &mut rng).unwrap();
                for &v in &image.data {
                    let v = f64::from(v);
                    sum += v;
                    sum2 += v * v;
                    n += 1.0;
                }
            }
            let mean = sum / n;
            let var = sum2 / n - mean * mean;
            let k = config.dn_per_electron();
            let electrons = level * config.full_well_e;
            let expect_mean = k * electrons + config.black_level_dn;
            let expect_var = k * k * (electrons + config.read_noise_e.powi(2)) + 1.0 / 12.0;
            assert!(
                (mean - expect_mean).abs() < 0.01 * expect_mean.max(1.0),
                "{bits} bit, level {level}: mean {mean:.3} vs {expect_mean:.3}"
            );
            assert!(
                (var / expect_var - 1.0).abs() < 0.04,
                "{bits} bit, level {level}: variance {var:.4} vs {expect_var:.4}"
            );
        }
    }
}

/// The same scene and seed give the same bytes; another seed, other noise.
#[test]
fn same_scene_and_seed_give_the_same_bytes() {
    let scenario = scenario("");
    let run = run(&scenario);
    let png =
        |rig: &mut CameraRig| rig.capture(&run.samples, 3, 1.2, true).unwrap().image.encode_png().unwrap();
    let a = png(&mut rig(&scenario));
    let b = png(&mut rig(&scenario));
    assert_eq!(a, b);
    let other = Scenario {
        file: millpose_sim::scenario::ScenarioFile { seed: 4, ..scenario.file.clone() },
        ..scenario.clone()
    };
    let c = png(&mut rig(&other));
    assert_ne!(a, c);
}

/// Timestamps run at the frame rate with the configured jitter; the drop rate drops that share of frames,
/// the same ones for the same seed.
#[test]
fn the_frame_clock_has_its_rate_jitter_and_drops() {
    let scenario = scenario(
        "[sensor]\nframe_rate_hz = 50.0\ntimestamp_jitter_s = 1e-4\ndrop_rate = 0.25\nexposure_s = 0.001\n",
    );
    let rig = rig(&scenario);
    let clock: Vec<(f64, bool)> = (0..2000).map(|k| rig.clock(k, 0.0)).collect();
    let dropped = clock.iter().filter(|c| !c.1).count() as f64 / 2000.0;
    assert!((dropped - 0.25).abs() < 0.04, "dropped {dropped}");
    let jitter: Vec<f64> = clock.iter().enumerate().map(|(k, c)| c.0 - k as f64 / 50.0).collect();
    let rms = (jitter.iter().map(|j| j * j).sum::<f64>() / jitter.len() as f64).sqrt();
    assert!((rms / 1e-4 - 1.0).abs() < 0.1, "jitter RMS {rms}");
    let again: Vec<(f64, bool)> = (0..2000).map(|k| rig.clock(k, 0.0)).collect();
    assert_eq!(clock, again);
}

/// Motion blur and defocus widen edges; vignetting darkens the corners by the configured amount.
#[test]
fn optics_blur_and_vignetting_do_what_they_say() {
    let (camera, pose) = oblique_view();
    let target = FiveFaceConfig::default().build();
    let scene = SceneGeometry::from_target(&target, &BodyConfig::default()).unwrap();
    let mut renderer = Renderer::new(&camera, &scene, &RenderSettings::default()).unwrap();
    let mut still = Vec::new();
    renderer.render(&FrameScene { camera_from_target: &[pose], face_gain: &[] }, &mut still).unwrap();
    // 2 px of sideways motion during the exposure.
    let moved = Isometry3::translation(2.0 * 1.35 / 1250.0, 0.0, 0.0) * pose;
    let mut blurred = Vec::new();
    let poses = [
        pose,
        Isometry3::from_parts(
            ((pose.translation.vector + moved.translation.vector) / 2.0).into(),
            pose.rotation,
        ),
        moved,
    ];
    renderer.render(&FrameScene { camera_from_target: &poses, face_gain: &[] }, &mut blurred).unwrap();
    let sharpness = |img: &[f32]| {
        img.chunks_exact(640)
            .map(|row| row.windows(2).map(|w| f64::from((w[1] - w[0]).abs()).powi(2)).sum::<f64>())
            .sum::<f64>()
    };
    assert!(sharpness(&blurred) < 0.8 * sharpness(&still), "motion blur keeps the x gradients");

    let flat = vec![0.5f32; 640 * 480];
    let config =
        SensorConfig { vignetting_corner: 0.8, lens_blur_px: 0.0, noise: false, ..SensorConfig::default() };
    let mut sensor = Sensor::new(&camera, &config).unwrap();
    let image = sensor.expose(&flat, 1.35, false, &mut FrameStream::Sensor.rng(1, 0)).unwrap();
    let centre = f64::from(image.data[241 * 640 + 319]) - config.black_level_dn;
    let corner = f64::from(image.data[0]) - config.black_level_dn;
    assert!((corner / centre - 0.8).abs() < 0.02, "corner / centre {:.3}", corner / centre);

    let defocus = SensorConfig {
        defocus: Some(millpose_sim::render::Defocus { focus_distance_m: 1.0, aperture_mm: 6.0 }),
        lens_blur_px: 0.0,
        ..config
    };
    let sensor = Sensor::new(&camera, &defocus).unwrap();
    // Circle of confusion: 6 mm * 1250 px * |1/1 - 1/1.35| = 1.94 px, sigma = a quarter of it.
    assert!((sensor.blur_sigma_px(1.35) - 6e-3 * 1250.0 * (1.0 - 1.0 / 1.35) / 4.0).abs() < 1e-9);
    assert_eq!(sensor.blur_sigma_px(1.0), 0.0);
}

/// Bad configuration names what is wrong.
#[test]
fn bad_configuration_is_an_error_that_names_the_field() {
    let bad = |text: &str| Scenario::parse(text, Path::new("bad.toml")).unwrap_err().to_string();
    let base = "name = \"x\"\nprocess = \"milling-1\"\nduration_s = 4.0\n";
    assert!(bad("name = \"x\"\nprocess = \"drilling\"\nduration_s = 4.0\n").contains("drilling"));
    assert!(bad(&format!("{base}[sensor]\nbit_depth = 9\n")).contains("sensor.bit_depth"));
    assert!(bad(&format!("{base}[sensor]\nexposure_s = 0.5\n")).contains("sensor.exposure_s"));
    assert!(bad(&format!("{base}[camera]\nposition_mm = [0.0, 0.0, 1.0]\n")).contains("look_at_mm"));
    assert!(bad(&format!("{base}[render]\npasses = 3\ntypo = 1\n")).contains("typo"));
    assert!(bad("name = \"x\"\nprocess = \"milling-1\"\nduration_s = -1.0\n").contains("duration_s"));
    let (camera, _) = oblique_view();
    let scene =
        SceneGeometry::from_target(&FiveFaceConfig::default().build(), &BodyConfig::default()).unwrap();
    let e = Renderer::new(&camera, &scene, &RenderSettings { passes: 0, ..RenderSettings::default() })
        .unwrap_err();
    assert!(e.to_string().contains("render.passes"), "{e}");
    let mut renderer =
        Renderer::new(&camera, &scene, &RenderSettings { passes: 1, ..RenderSettings::default() }).unwrap();
    let nan = Isometry3::translation(f64::NAN, 0.0, 1.0);
    let e = renderer
        .render(&FrameScene { camera_from_target: &[nan], face_gain: &[] }, &mut Vec::new())
        .unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
}
