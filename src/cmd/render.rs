//! `millpose render`: the twin camera's frames of a scenario, with exact truth, in the layout of the shared
//! marker cases, so that any detector (OpenCV's included) can be checked on them.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use millpose_core::io::truth::{
    CORNER_CONVENTION, RENDER_SUMMARY_FORMAT, RenderSummary, TRUTH_FORMAT, TRUTH_KIND, TruthFile, TruthImage,
    TruthMeta,
};
use millpose_core::io::{self, Header, PoseMm};
use millpose_core::progress::Progress;
use millpose_sim::machining::simulate;
use millpose_sim::render::rig::CameraRig;
use millpose_sim::scenario::Scenario;
use millpose_sim::twin::machining_config;

use crate::progress::TerminalProgress;

/// Render the twin camera's frames of a scenario, with exact truth for every visible marker.
///
/// The robot machines the scenario's process; the fixed camera's frames of the target on the end effector
/// are rendered offscreen with wgpu (on the CPU in CI: Mesa's lavapipe or llvmpipe; WGPU_BACKEND=vulkan or
/// gl picks one) and exposed through the sensor model (shot and read noise, gain, quantisation, motion blur,
/// defocus, vignetting, per-face lighting, timestamps, drops). The cell is the design (no construction or
/// calibration errors): the frames are of the scenario's camera and target as given.
///
/// DIR receives frame_NNN.png (8-bit grey, or 16-bit with the value in the top bits at 10 and 12 bits; a
/// dropped frame leaves its number out), the camera.toml and target.toml used, and truth.json: per image
/// `path`, `time_s`, `camera_from_target` {`rotation`, `translation_mm`} and `markers` [{`id`, `corners_px`
/// (outer corners, OpenCV order, pixel centres at integers), `view_angle_deg`, `side_px`, `clear`}]. A
/// marker is listed when it faces the camera, nothing hides its corners or centre and it lies inside the
/// image; `clear` adds that its quiet zone is visible all round.
///
/// Example: millpose render scenarios/milling-1.toml --frames 20 --out /tmp/frames --noise-free
#[derive(clap::Args, Debug)]
pub struct RenderArgs {
    /// The scenario file (see scenarios/).
    #[arg(value_name = "SCENARIO.toml")]
    scenario: PathBuf,

    /// Change one field of the scenario (`--set camera.distance_mm=2500`; repeatable), as `run --set`.
    #[arg(long = "set", value_name = "SECTION.FIELD=VALUE")]
    set: Vec<String>,

    /// Frames to render, from the start of the run at the sensor's frame rate.
    #[arg(long, value_name = "N", allow_negative_numbers = true, value_parser = crate::cmd::whole::<usize>(1))]
    frames: usize,

    /// Output folder (created if missing; existing frames are overwritten).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,

    /// No photon or read noise (optics, motion blur and quantisation stay).
    #[arg(long)]
    noise_free: bool,

    /// Print a JSON summary on stdout.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &RenderArgs) -> Result<()> {
    if args.frames == 0 {
        bail!("--frames must be at least 1");
    }
    let scenario = Scenario::load_with(&args.scenario, &args.set)
        .with_context(|| format!("reading {}", args.scenario.display()))?;
    let fps = scenario.file.sensor.frame_rate_hz;
    let needed_s = (args.frames - 1) as f64 / fps + scenario.file.sensor.exposure_s;
    if needed_s > scenario.file.duration_s {
        bail!(
            "--frames {} at {fps} Hz needs {needed_s:.2} s of the run, but {} lasts {} s (duration_s)",
            args.frames,
            args.scenario.display(),
            scenario.file.duration_s
        );
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;

    let progress = TerminalProgress::new(2);
    // Only the seconds the frames need are machined; the camera stands where the full run puts it.
    let machined_s = (needed_s + 0.5).min(scenario.file.duration_s);
    progress.job(format!("simulating {} for {machined_s:.1} s", scenario.file.process.name()));
    let cell = scenario.cell();
    let run = simulate(&cell, &machining_config(&scenario, machined_s), &progress)
        .context("simulating the machining run")?;
    progress.job_done();

    let fb_from_camera = scenario.fb_from_camera(&cell)?;
    let mut rig =
        CameraRig::new(&scenario.camera, fb_from_camera, &scenario.target, &cell, &scenario.rig_config())
            .context("setting up the camera")?;
    progress.job(format!("rendering {} frames on {}", args.frames, rig.adapter()));
    progress.start("frames", args.frames as u64);
    let mut images = Vec::with_capacity(args.frames);
    let mut dropped = Vec::new();
    let digits = (args.frames.saturating_sub(1)).to_string().len().max(3);
    for index in 0..args.frames {
        let (time_s, delivered) = rig.clock(index, 0.0);
        if !delivered {
            dropped.push(index);
            progress.advance(1);
            continue;
        }
        let frame = rig.capture(&run.samples, index, time_s.max(0.0), !args.noise_free)?;
        let name = format!("frame_{index:0digits$}.png");
        let png = frame.image.encode_png()?;
        let path = args.out.join(&name);
        std::fs::write(&path, png).with_context(|| format!("writing {}", path.display()))?;
        images.push(TruthImage {
            path: name,
            frame: Some(index),
            time_s,
            camera_from_target: PoseMm::of(&frame.camera_from_target),
            markers: frame.markers,
        });
        progress.advance(1);
    }
    progress.job_done();
    progress.finish();

    scenario.camera.save(&args.out.join("camera.toml"))?;
    scenario.target.save(&args.out.join("target.toml"))?;
    let visible: usize = images.iter().map(|i| i.markers.len()).sum();
    let delivered = images.len();
    let truth = TruthFile {
        header: Header::new(TRUTH_FORMAT, TRUTH_KIND, &scenario.file.name),
        meta: Some(TruthMeta {
            kind: TRUTH_KIND.to_string(),
            scenario: scenario.file.name.clone(),
            process: scenario.file.process.name().to_string(),
            seed: scenario.file.seed,
            noise_free: args.noise_free,
            width: scenario.camera.width,
            height: scenario.camera.height,
            bit_depth: rig.sensor().bit_depth,
            frame_rate_hz: fps,
            exposure_s: rig.sensor().exposure_s,
            render_passes: scenario.file.render.passes,
            adapter: rig.adapter().to_string(),
            dropped: dropped.clone(),
            fb_from_camera: PoseMm::of(&fb_from_camera),
            corner_convention: CORNER_CONVENTION.to_string(),
        }),
        images,
    };
    io::write_json(&args.out.join("truth.json"), &truth)?;
    if args.json {
        let summary = RenderSummary {
            format: io::format_tag(RENDER_SUMMARY_FORMAT),
            out: args.out.display().to_string(),
            frames: args.frames,
            delivered,
            dropped,
            visible_markers: visible,
            adapter: rig.adapter().to_string(),
        };
        crate::output::line(&io::to_json(&summary)?)?;
    } else {
        eprintln!(
            "wrote {delivered} frames ({} dropped, {visible} visible markers) to {} on {}",
            dropped.len(),
            args.out.display(),
            rig.adapter()
        );
    }
    Ok(())
}
