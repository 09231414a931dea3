//! The twin camera against the clock: one 640 x 480 frame of the five-face target with the spindle behind
//! it (the default camera, 1.4 m away), rendered offscreen and read back, for 1, 4 and 16 jittered passes
//! (area samples per pixel), and the sensor model (blur, shot and read noise, quantisation) on its own, over
//! the whole image and as the twin's frames take it (only the scene's region blurred; `sensor-640x480-region`).
//! `capture-milling-1` is one frame of the twin's camera as a run takes it (`CameraRig::capture` along the
//! first seconds of the milling-1 scenario: 4 passes over the exposure, the draw order, readback, exposure,
//! the markers' truth), frame after frame along the path.
//!
//! Run: `cargo bench -p millpose-sim --bench render` (WGPU_BACKEND=vulkan or gl picks the driver). The
//! issue's goal is 300 frames/s of rendering and readback on the 2-core development machine; frames/s is
//! one over the time per iteration.

#![allow(clippy::unwrap_used, reason = "benchmarks fail loudly")]

use criterion::{Criterion, criterion_group, criterion_main};
use millpose_core::progress::NoProgress;
use millpose_core::random::FrameStream;
use millpose_core::target::five_face::FiveFaceConfig;
use millpose_sim::cell::Cell;
use millpose_sim::render::geometry::{BodyConfig, SceneGeometry};
use millpose_sim::render::{FrameScene, RenderSettings, Renderer, Sensor, SensorConfig};
use millpose_sim::scenario::{Scenario, default_camera};
use millpose_sim::twin::Twin;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

fn scene() -> SceneGeometry {
    let target = FiveFaceConfig::default().build();
    let mut scene = SceneGeometry::from_target(&target, &BodyConfig::default()).unwrap();
    let cell = Cell::default();
    let target_from_flange = cell.flange_from_target.inverse();
    scene.cylinders.extend(cell.flange_shapes.iter().map(|s| s.cylinder(&target_from_flange)));
    scene
}

fn pose() -> Isometry3<f64> {
    let rotation = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 2.55)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.3);
    Isometry3::from_parts(Translation3::new(0.0, 0.0, 1.4), rotation)
}

fn render(c: &mut Criterion) {
    let camera = default_camera();
    let scene = scene();
    let mut group = c.benchmark_group("render");
    group.sample_size(20);
    let poses = [pose()];
    for passes in [1, 4, 16] {
        let settings = RenderSettings { passes, ..RenderSettings::default() };
        let mut renderer = Renderer::new(&camera, &scene, &settings).unwrap();
        let mut out = Vec::new();
        group.bench_function(format!("640x480-{passes}-passes"), |b| {
            b.iter(|| {
                renderer.render(&FrameScene { camera_from_target: &poses, face_gain: &[] }, &mut out).unwrap()
            })
        });
    }
    let mut renderer = Renderer::new(&camera, &scene, &RenderSettings::default()).unwrap();
    let mut radiance = Vec::new();
    renderer.render(&FrameScene { camera_from_target: &poses, face_gain: &[] }, &mut radiance).unwrap();
    let mut sensor = Sensor::new(&camera, &SensorConfig::default()).unwrap();
    let mut rng = FrameStream::Sensor.rng(1, 0);
    group.bench_function("sensor-640x480", |b| {
        b.iter(|| sensor.expose(&radiance, 1.4, true, &mut rng).unwrap())
    });
    let region = renderer.last_region().map(|r| (r.x0 as usize, r.y0 as usize, r.x1 as usize, r.y1 as usize));
    group.bench_function("sensor-640x480-region", |b| {
        b.iter(|| {
            sensor.expose_in_region(&radiance, renderer.background(), region, 1.4, true, &mut rng).unwrap()
        })
    });

    // 300 frames of the milling-1 scenario's camera (10 Hz), taken in turn.
    const FRAMES: usize = 300;
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/milling-1.toml");
    let scenario = Scenario::load(&path).unwrap();
    let rate = scenario.file.sensor.frame_rate_hz;
    let twin = Twin::build(scenario, Some(FRAMES as f64 / rate + 1.0), &NoProgress).unwrap();
    let mut rig = twin.rig().unwrap();
    let exposure = rig.sensor().exposure_s;
    let mut index = 0;
    group.bench_function("capture-milling-1", |b| {
        b.iter(|| {
            index = (index + 1) % FRAMES;
            rig.capture(&twin.run.samples, index, (index as f64 / rate).max(exposure), true).unwrap()
        })
    });
    group.finish();
}

criterion_group!(benches, render);
criterion_main!(benches);
