//! The scenario runner's half of the twin: the true cell (with its construction and calibration errors
//! drawn from the seed), the machining run, and the sources that feed the production core: the camera's
//! frames rendered from the true cell, the controller's torques and the tracker's poses.
//!
//! The pipeline gets the [`Calibration`] (what the cell's owner measured), never the truth, so the LM pose
//! is wrong for the physical reasons the real cell's is.

mod calibration_motion;
mod camera_pool;
pub mod drawn_errors;
mod feed;
pub mod hand_eye;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use millpose_core::camera::Camera;
use millpose_core::io::run::DrawnErrors;
use millpose_core::pipeline::{Calibration, PipelineConfig, PosePipeline, SampleSchedule};
use millpose_core::pose::MM_PER_M;
use millpose_core::progress::Progress;
use millpose_core::target::Target;

use crate::Result;
use crate::cell::Cell;
use crate::machining::{MachiningConfig, MachiningRun, last_sample_time, simulate};
use crate::process::paths::ProcessSpec;
use crate::render::rig::CameraRig;
use crate::scenario::Scenario;

pub use camera_pool::{FrameTruth, PipelinedCamera};
pub use drawn_errors::{CellErrors, build_target};
pub use feed::{FedRobot, FedTorques, FedTracker, FedTrackerStream, SampleFeed, SampleWindow, last_update_s};

/// Rate of the kept machining samples at least: the frames' exposures interpolate between them.
pub const MACHINING_SAMPLE_RATE_HZ: f64 = 100.0;

/// The machining run of `scenario` over `duration_s`: its process and seed, samples kept at
/// [`MACHINING_SAMPLE_RATE_HZ`] or the camera's frame rate if that is higher (up to the control rate), so
/// that a fast camera's exposures interpolate between samples no further apart than its frames.
pub fn machining_config(scenario: &Scenario, duration_s: f64) -> MachiningConfig {
    let mut config = MachiningConfig::new(ProcessSpec::of(scenario.file.process), duration_s);
    config.seed = scenario.file.seed;
    config.tracker.seed = scenario.file.seed;
    config.replay = scenario.replay.clone();
    let drives = &scenario.file.drives;
    config.controller.coulomb_friction_nm = drives.coulomb_friction_nm;
    config.controller.viscous_friction_nm_s_per_rad = drives.viscous_friction_nm_s_per_rad;
    config.controller.friction_transition_rad_s = drives.friction_transition_rad_s;
    config.controller.torque_noise_nm = drives.torque_noise_nm;
    config.controller.counterbalance_share = drives.counterbalance_share;
    let control_rate_hz = 1.0 / config.plant.step_secs;
    config.sample_rate_hz =
        MACHINING_SAMPLE_RATE_HZ.max(scenario.file.sensor.frame_rate_hz).min(control_rate_hz);
    config
}

/// The reported tool frame in the tool's: turned half a turn about x, so that while the tool points down into
/// the part the reported frame's axes line up with FB's and its roll, pitch and yaw stay near zero (the
/// public dataset's convention; near +-180 deg the angles would wrap between samples).
pub fn tool_from_reported() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    )
}

/// Poses of the target along the scenario's whole path (nominal, every 1/[`REGISTRATION_POSES`] of it)
/// that the camera-to-base registration uses ([`hand_eye`]).
fn registration_poses(scenario: &Scenario, cell: &Cell) -> Vec<Isometry3<f64>> {
    let duration = scenario.file.duration_s;
    let path = scenario.toolpath(duration);
    (0..REGISTRATION_POSES)
        .map(|k| duration * (k as f64 + 0.5) / REGISTRATION_POSES as f64)
        .map(|t| cell.fb_from_target_nominal(&path.sample(t).workpiece_from_tool))
        .collect()
}

/// How many poses along the path the camera-to-base registration takes.
pub const REGISTRATION_POSES: usize = 200;

/// The simulated cell of a scenario, after its machining run.
#[derive(Debug)]
pub struct Twin {
    /// The scenario.
    pub scenario: Scenario,
    /// The true cell.
    pub cell: Cell,
    /// The machining run (samples at the rate of [`machining_config`]; empty after [`Twin::prepare`] until
    /// the run is simulated).
    pub run: MachiningRun,
    /// The machining run's settings.
    pub machining: MachiningConfig,
    /// The true camera (what the lens does).
    pub camera: Camera,
    /// The target as built.
    pub target: Target,
    /// The camera's true pose.
    pub fb_from_camera: Isometry3<f64>,
    /// What the pipeline is told.
    pub calibration: Calibration,
    /// What the calibration got wrong.
    pub errors: DrawnErrors,
}

impl Twin {
    /// Simulates the scenario's machining (`duration_s` overrides the file's) and draws its errors.
    pub fn build(scenario: Scenario, duration_s: Option<f64>, progress: &dyn Progress) -> Result<Self> {
        let mut twin = Self::prepare(scenario, duration_s)?;
        twin.run = simulate(&twin.cell, &twin.machining, progress)?;
        Ok(twin)
    }

    /// The cell with its drawn errors and the machining run's settings, the run not yet simulated (see
    /// [`build`](Self::build), or [`SampleFeed`] to simulate beside the camera).
    pub fn prepare(scenario: Scenario, duration_s: Option<f64>) -> Result<Self> {
        let duration = duration_s.unwrap_or(scenario.file.duration_s);
        let cell = scenario.cell();
        let config = machining_config(&scenario, duration);
        let run = MachiningRun { samples: Vec::new(), steps: 0 };
        let fb_from_camera = scenario.fb_from_camera(&cell)?;

        let mut drawn = CellErrors::draw(&scenario);
        let poses = registration_poses(&scenario, &cell);
        let centre =
            poses.iter().map(|p| p.translation.vector).sum::<Vector3<f64>>() / poses.len().max(1) as f64;
        let e = &scenario.file.errors;
        let breathing = hand_eye::focus_breathing(
            e.lens_focal_length_mm / MM_PER_M,
            e.intrinsics_calibrated_at_mm / MM_PER_M,
            (fb_from_camera.translation.vector - centre).norm(),
        );
        drawn.camera.fx *= 1.0 + breathing;
        drawn.camera.fy *= 1.0 + breathing;
        let registered = if e.hand_eye_registration {
            // The production pipeline on still frames of the true cell (the registration's noise is drawn).
            let mut rig = CameraRig::as_built(
                &drawn.camera,
                fb_from_camera,
                &scenario.target,
                &drawn.target,
                &cell,
                &scenario.rig_config(),
            )?;
            let told = Calibration {
                camera: scenario.camera,
                target: scenario.target.clone(),
                fb_from_camera,
                target_from_tool: Isometry3::identity(),
            };
            let config = PipelineConfig {
                keep_markers: scenario.file.sensor.keep_markers,
                ..PipelineConfig::searching(true)
            };
            let mut pipeline = PosePipeline::new(told, &config);
            let mut index = 0;
            hand_eye::register(&fb_from_camera, &poses, &drawn.camera_to_base, |camera_from_target| {
                index += 1;
                hand_eye::pipeline_pose(&mut rig, &mut pipeline, index, camera_from_target)
            })?
        } else {
            None
        };
        let mut errors = drawn.report(&scenario);
        errors.focus_breathing_rel = breathing;
        errors.registration_poses = if registered.is_some() { poses.len() } else { 0 };
        let target_from_tool = cell.flange_from_target.inverse() * cell.flange_from_tool;
        let calibration = Calibration {
            camera: scenario.camera,
            target: scenario.target.clone(),
            fb_from_camera: registered.unwrap_or(fb_from_camera * drawn.camera_to_base),
            target_from_tool: target_from_tool * drawn.target_to_tool * tool_from_reported(),
        };
        let CellErrors { camera, target, .. } = drawn;
        Ok(Self {
            scenario,
            cell,
            run,
            machining: config,
            camera,
            target,
            fb_from_camera,
            calibration,
            errors,
        })
    }

    /// The synchronised samples: every `1 / sample_rate_hz` over the run (or as often as the recording's
    /// `[logger]` took its rows), from its start (known before the run is simulated).
    pub fn schedule(&self) -> SampleSchedule {
        let file = &self.scenario.file;
        let period_s = 1.0 / file.logger.rate_hz.unwrap_or(file.sample_rate_hz);
        let end = last_sample_time(&self.machining).unwrap_or(0.0);
        let count = (end / period_s + 1e-9).floor() as usize + 1;
        SampleSchedule { start_s: 0.0, period_s, count }
    }

    /// How often the tracker's and the controller's values reach the sampler, as a period (`[logger]
    /// held_rate_hz`; `None`: with every machining sample).
    pub fn held_period_s(&self) -> Option<f64> {
        self.scenario.file.logger.held_rate_hz.map(|r| 1.0 / r)
    }

    /// The camera rig of the true cell.
    pub fn rig(&self) -> Result<CameraRig> {
        CameraRig::as_built(
            &self.camera,
            self.fb_from_camera,
            &self.scenario.target,
            &self.target,
            &self.cell,
            &self.scenario.rig_config(),
        )
    }
}
