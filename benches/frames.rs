//! The twin camera's cost per frame, stage by stage, on one thread: rendering and exposing a frame of a
//! machining run (`CameraRig::capture`: the renderer's passes, the readback, defocus, noise, the truth of the
//! markers), and the sensor's exposure alone as the frames take it (the background blurred once, the
//! target's region blurred into it; vignetting, shot and read noise and quantisation of the whole image).
//!
//! Run: `cargo bench --bench frames` (about half a minute). `MILLPOSE_BENCH_SCENARIO=FILE` picks another
//! scenario, `MILLPOSE_BENCH_FRAMES=N` the frames timed (300). Each figure is the fastest of five rounds.

use std::time::Instant;

use millpose_core::progress::NoProgress;
use millpose_core::random::FrameStream;
use millpose_sim::render::sensor::Sensor;
use millpose_sim::scenario::Scenario;
use millpose_sim::twin::Twin;

const ROUNDS: usize = 5;

fn fail(message: &str) -> ! {
    eprintln!("{message}");
    std::process::exit(1);
}

/// The fastest of [`ROUNDS`] rounds of `round`, seconds.
fn fastest(mut round: impl FnMut()) -> f64 {
    (0..ROUNDS)
        .map(|_| {
            let start = Instant::now();
            round();
            start.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let root = env!("CARGO_MANIFEST_DIR");
    let path = std::env::var("MILLPOSE_BENCH_SCENARIO")
        .unwrap_or_else(|_| format!("{root}/scenarios/milling-1.toml"));
    let frames: usize = match std::env::var("MILLPOSE_BENCH_FRAMES") {
        Ok(text) => {
            text.parse().unwrap_or_else(|_| fail(&format!("MILLPOSE_BENCH_FRAMES={text} is not a count")))
        }
        Err(_) => 300,
    };
    let scenario =
        Scenario::load(std::path::Path::new(&path)).unwrap_or_else(|e| fail(&format!("{path}: {e}")));
    let rate = scenario.file.sensor.frame_rate_hz;
    let duration = frames as f64 / rate + 1.0;
    let twin = Twin::build(scenario, Some(duration), &NoProgress)
        .unwrap_or_else(|e| fail(&format!("simulating: {e}")));
    let mut rig = twin.rig().unwrap_or_else(|e| fail(&format!("camera: {e}")));
    let samples = &twin.run.samples;
    let exposure = rig.sensor().exposure_s;
    let mut last = None;
    let capture = fastest(|| {
        for index in 0..frames {
            let mid = (index as f64 / rate).max(exposure);
            match rig.capture(samples, index, mid, true) {
                Ok(frame) => last = Some(frame),
                Err(e) => fail(&format!("frame {index}: {e}")),
            }
        }
    });
    let Some(frame) = last else { fail("no frame was rendered") };

    let mut sensor =
        Sensor::new(&twin.camera, rig.sensor()).unwrap_or_else(|e| fail(&format!("sensor: {e}")));
    let n = (twin.camera.width * twin.camera.height) as usize;
    // The last frame's region of the scene (the rest is background): white print and black cells in it.
    let (w, h) = (twin.camera.width as usize, twin.camera.height as usize);
    let region = (w / 2 - 100, h / 2 - 100, w / 2 + 100, h / 2 + 100);
    let background = vec![0.25f32; n];
    let radiance: Vec<f32> = (0..n)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let inside = (region.0..region.2).contains(&x) && (region.1..region.3).contains(&y);
            if inside { [0.8, 0.05][(x / 7 + y / 7) % 2] } else { 0.25 }
        })
        .collect();
    let mut rng = FrameStream::Sensor.rng(1, 0);
    let expose = fastest(|| {
        for _ in 0..frames {
            if let Err(e) = sensor.expose_in_region(&radiance, &background, Some(region), 1.5, true, &mut rng)
            {
                fail(&format!("exposing: {e}"));
            }
        }
    });
    println!("scenario      {path}");
    println!("adapter       {}", rig.adapter());
    println!(
        "camera        {} x {}, {} markers in the last frame",
        twin.camera.width,
        twin.camera.height,
        frame.markers.len()
    );
    println!(
        "capture       {:.3} ms a frame (render, readback, exposure, truth; {frames} frames)",
        1e3 * capture / frames as f64
    );
    println!(
        "exposure      {:.3} ms a frame (the sensor alone: a 200 x 200 region, noise on)",
        1e3 * expose / frames as f64
    );
}
