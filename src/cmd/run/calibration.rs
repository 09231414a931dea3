//! `run` of a target-calibration scenario: the paper's calibration motion rendered from the true cell,
//! with the tracker-derived poses that `millpose refine-target` reads.

use std::path::PathBuf;

use anyhow::{Context, Result};
use nalgebra::Isometry3;

use millpose_core::io::posed_images::{CALIBRATION_KIND, POSED_IMAGES_FORMAT, PosedImage, PosedImages};
use millpose_core::io::run::{
    CALIBRATION_RUN_FORMAT, CalibrationOutputs, CalibrationRunDocument, CalibrationScenario,
};
use millpose_core::io::truth::{
    CORNER_CONVENTION, TRUTH_FORMAT, TRUTH_KIND, TruthFile, TruthImage, TruthMeta,
};
use millpose_core::io::{self, Header, PoseMm};
use millpose_core::progress::Progress;
use millpose_sim::scenario::Scenario;
use millpose_sim::tracker::Tracker;
use millpose_sim::twin::Twin;

use super::RunArgs;
use crate::progress::TerminalProgress;

/// Seconds of the process that place the robot and the camera; the calibration motion starts there.
const PLACEMENT_S: f64 = 1.0;

pub fn run(args: &RunArgs, scenario: Scenario) -> Result<()> {
    let name = scenario.file.name.clone();
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("runs").join(&name));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let duration = args.duration.unwrap_or(scenario.file.duration_s);
    let count = (duration * scenario.file.sample_rate_hz).round().max(1.0) as usize;
    let progress = TerminalProgress::new(2);
    progress.job("placing the cell".to_string());
    let twin = Twin::build(scenario, Some(PLACEMENT_S), &progress).context("simulating the cell")?;
    progress.job_done();
    let mut rig = twin.rig()?;
    let camera_from_fb = twin.fb_from_camera.inverse();
    let calibrated_camera_from_fb = twin.calibration.fb_from_camera.inverse();
    let file = &twin.scenario.file;
    let poses = twin.calibration_poses(count, file.calibration.amplitude_deg, &file.calibration.headings_deg);
    // The AT960 that measures the machining run measures the calibration motion: its noise is the
    // scenario's tracker stream.
    let mut tracker = Tracker::new(twin.machining.tracker, twin.cell.fb_from_tracker, Isometry3::identity());
    progress.job(format!("rendering {count} calibration frames on {}", rig.adapter()));
    progress.start("frames", count as u64);
    let (mut recorded, mut truth) = (Vec::with_capacity(count), Vec::with_capacity(count));
    for (k, fb_from_target) in poses.iter().enumerate() {
        let time_s = k as f64 / file.sample_rate_hz;
        let camera_from_target = camera_from_fb * fb_from_target;
        let frame = rig.capture_still(k, time_s, &camera_from_target, !args.noise_free)?;
        let path = format!("frame_{k:04}.png");
        std::fs::write(out.join(&path), frame.image.encode_png()?)
            .with_context(|| format!("writing {}", out.join(&path).display()))?;
        // Eq. 30: the tracker measures the target's pose in FB (5 um, 0.005 deg); the calibrated camera pose
        // brings it into the camera frame.
        let tracker_from_target = tracker.measure(fb_from_target);
        let measured = calibrated_camera_from_fb * tracker.tool_in_fb(&tracker_from_target);
        recorded.push(PosedImage {
            path: path.clone(),
            time_s: Some(time_s),
            camera_from_target: Some(PoseMm::of(&measured)),
        });
        truth.push(TruthImage {
            path,
            frame: Some(k),
            time_s,
            camera_from_target: PoseMm::of(&camera_from_target),
            markers: frame.markers,
        });
        progress.advance(1);
    }
    progress.job_done();
    progress.finish();
    twin.calibration.camera.save(&out.join("camera.toml"))?;
    twin.calibration.target.save(&out.join("target.toml"))?;
    twin.target.save(&out.join("true_target.toml"))?;
    io::calibration::save(&twin.calibration, &out.join("calibration.toml"))?;
    let recording =
        PosedImages { header: Header::new(POSED_IMAGES_FORMAT, CALIBRATION_KIND, &name), images: recorded };
    io::write_json(&out.join("recording.json"), &recording)?;
    let truth = TruthFile {
        header: Header::new(TRUTH_FORMAT, TRUTH_KIND, &name),
        meta: Some(TruthMeta {
            kind: TRUTH_KIND.to_string(),
            scenario: name.clone(),
            process: twin.scenario.file.process.name().to_string(),
            seed: file.seed,
            noise_free: args.noise_free,
            width: twin.camera.width,
            height: twin.camera.height,
            bit_depth: rig.sensor().bit_depth,
            frame_rate_hz: file.sample_rate_hz,
            exposure_s: rig.sensor().exposure_s,
            render_passes: file.render.passes,
            adapter: rig.adapter().to_string(),
            dropped: Vec::new(),
            fb_from_camera: PoseMm::of(&twin.fb_from_camera),
            corner_convention: CORNER_CONVENTION.to_string(),
        }),
        images: truth,
    };
    io::write_json(&out.join("truth.json"), &truth)?;
    let path = |file: &str| out.join(file).display().to_string();
    let doc = CalibrationRunDocument {
        format: io::format_tag(CALIBRATION_RUN_FORMAT),
        scenario: CalibrationScenario {
            name,
            kind: file.kind.to_string(),
            frames: count,
            drawn_errors: twin.errors.clone(),
        },
        outputs: CalibrationOutputs {
            dir: out.display().to_string(),
            recording: path("recording.json"),
            truth: path("truth.json"),
            camera: path("camera.toml"),
            target: path("target.toml"),
            true_target: path("true_target.toml"),
        },
    };
    if args.json {
        crate::output::line(&io::to_json(&doc)?)?;
    } else {
        crate::output::stdout(&format!(
            "wrote {count} calibration frames, recording.json (tracker poses), truth.json, camera.toml, target.toml \
             (CAD) and true_target.toml to {}\nnext: millpose refine-target --camera {0}/camera.toml --target \
             {0}/target.toml --recording {0} --out {0}/refined.toml --truth {0}/true_target.toml\n",
            out.display()
        ))?;
    }
    Ok(())
}
