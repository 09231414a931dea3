//! A machining run of the twin: the robot follows a process's toolpath at the control rate while the
//! cutting forces push on the tool, the drives report torques and the tracker measures the probe; a sample
//! of every stream is kept at the synchronised data rate (the paper's 10 Hz).
//!
//! Each control period: the path gives the desired tool pose one period ahead; inverse kinematics (seeded
//! with the previous solution, so the configuration never flips) gives the joint angles, central
//! differences their rates and accelerations; the joint limits and speeds are checked; the controller winds
//! the motors; the cutting force at the tool tip (feed frame from the path's direction) is applied; the
//! plant steps.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Vector3};

use crate::cell::Cell;
use crate::error::{Error, Result};
use crate::process::ProcessPath;
use crate::process::paths::ProcessSpec;
use crate::process::replay::ReplayedPath;
use crate::robot::controller::{Controller, ControllerConfig};
use crate::robot::dynamics::{Dynamics, Wrench};
use crate::robot::kinematics::{IkConfig, IkFailure, Joints};
use crate::robot::kr240;
use crate::robot::model::RobotModel;
use crate::robot::plant::{Plant, PlantConfig};
use crate::tracker::{Tracker, TrackerConfig};
use millpose_core::progress::Progress;
use millpose_core::random::Stream;

/// Settings of a run.
#[derive(Clone, Debug, PartialEq)]
pub struct MachiningConfig {
    /// The process and its cut.
    pub process: ProcessSpec,
    /// Length of the run, s.
    pub duration_secs: f64,
    /// Rate of the kept samples, Hz.
    pub sample_rate_hz: f64,
    /// Seconds the robot settles at the start pose before the run's clock starts.
    pub settle_secs: f64,
    /// The drives.
    pub controller: ControllerConfig,
    /// The gearboxes and the physics step.
    pub plant: PlantConfig,
    /// The tracker.
    pub tracker: TrackerConfig,
    /// Inverse kinematics.
    pub ik: IkConfig,
    /// Seed of the torque-report noise (the scenario's: the noise is its [`Stream::Torques`]).
    pub seed: u64,
    /// Apply the cutting forces (off: air cutting, for comparisons).
    pub cutting_forces: bool,
    /// A recorded path to follow instead of the process's programmed one.
    pub replay: Option<Arc<ReplayedPath>>,
}

impl MachiningConfig {
    /// The paper's settings for `process` over `duration_secs`.
    pub fn new(process: ProcessSpec, duration_secs: f64) -> Self {
        Self {
            process,
            duration_secs,
            sample_rate_hz: 10.0,
            settle_secs: 0.5,
            controller: ControllerConfig::default(),
            plant: default_plant(),
            tracker: TrackerConfig::default(),
            ik: IkConfig::default(),
            seed: 1,
            cutting_forces: true,
            replay: None,
        }
    }

    /// The path the run follows: the replayed one, else the process's toolpath over the run.
    pub fn path(&self) -> ProcessPath {
        ProcessPath::new(&self.process, self.replay.as_ref(), self.duration_secs)
    }
}

/// The KR240's gearboxes (facts file) with about 10 % of critical damping at typical link inertias.
pub fn default_plant() -> PlantConfig {
    PlantConfig {
        stiffness_nm_per_rad: kr240::STIFFNESS_NM_PER_RAD,
        damping_nm_s_per_rad: [3.0e4, 3.0e4, 1.5e4, 600.0, 500.0, 150.0],
        step_secs: 1e-3,
        gravity: Vector3::new(0.0, 0.0, -9.81),
    }
}

/// One kept sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MachiningSample {
    /// Time since the run's start, s.
    pub time_secs: f64,
    /// True joint angles, rad.
    pub joints_rad: Joints,
    /// Reported joint torques (with the drives' noise), N m.
    pub torques_nm: Joints,
    /// Where the tool tip really is, FB.
    pub fb_from_tool: Isometry3<f64>,
    /// Where the path wanted it, FB.
    pub fb_from_tool_commanded: Isometry3<f64>,
    /// The tracker's measurement of its probe.
    pub tracker_from_probe: Isometry3<f64>,
    /// The ground-truth tool pose from the tracker through the calibrated chain, FB.
    pub fb_from_tool_tracker: Isometry3<f64>,
    /// Where the camera target really is, FB.
    pub fb_from_target: Isometry3<f64>,
    /// The mean cutting force on the tool over the last control period, FB, N.
    pub cutting_force_n: Vector3<f64>,
    /// Whether the tool is cutting.
    pub cutting: bool,
}

/// A finished run.
#[derive(Clone, Debug)]
pub struct MachiningRun {
    /// The kept samples.
    pub samples: Vec<MachiningSample>,
    /// Physics steps done.
    pub steps: usize,
}

/// Joint angles that reach the path's first pose, from a handful of typical seeds (elbow up, A5 of the sign
/// `a5_negative` asks for: the wrist's configuration, KUKA's Status bit 2), each turning joint at its angle
/// nearest 0, the best-conditioned one kept.
pub fn start_configuration(
    model: &RobotModel,
    base_from_tool: &Isometry3<f64>,
    flange_from_tool: &Isometry3<f64>,
    a5_negative: bool,
    config: &IkConfig,
) -> Result<Joints> {
    let p = base_from_tool.translation.vector;
    let a1 = -p.y.atan2(p.x);
    let mut best: Option<(f64, Joints)> = None;
    for a2 in [-40.0f64, -60.0, -80.0] {
        for a3 in [60.0f64, 90.0, 120.0] {
            // The wrist's two configurations: A4 near 0 with A5 one way, near 180 deg with it the other.
            for (a4, a5) in
                [(0.0f64, 60.0f64), (0.0, 90.0), (0.0, -60.0), (0.0, -90.0), (180.0, -60.0), (180.0, -90.0)]
            {
                let seed = [a1, a2.to_radians(), a3.to_radians(), a4.to_radians(), a5.to_radians(), 0.0];
                if let Ok(q) = model.inverse_kinematics(base_from_tool, flange_from_tool, &seed, config) {
                    let q = nearest_turn(model, q);
                    let within = (q[4] < 0.0) == a5_negative
                        && model.joints.iter().zip(&q).all(|(j, v)| *v >= j.lower_rad && *v <= j.upper_rad);
                    let margin = crate::robot::kinematics::smallest_singular_value(
                        &model.jacobian(&q, flange_from_tool),
                    );
                    if within && best.is_none_or(|(m, _)| margin > m) {
                        best = Some((margin, q));
                    }
                }
            }
        }
    }
    best.map(|(_, q)| q).ok_or_else(|| Error::Unreachable {
        time_secs: 0.0,
        what: "the path's first point".to_string(),
        reason: format!(
            "no seed reaches tool position {:?} m in the robot's base frame within the joint limits",
            p.as_slice()
        ) + if a5_negative {
            " with A5 below 0 (the cell's wrist: `[cell] a5_negative = false` asks for the other)"
        } else {
            " with A5 at or above 0 (the cell's wrist: `[cell] a5_negative = true` asks for the other)"
        },
    })
}

/// `q` with each joint that can turn a whole revolution or more (A1, A4, A6) taken to its angle nearest 0:
/// the same pose, as far from the joint's limits as it can be.
fn nearest_turn(model: &RobotModel, mut q: Joints) -> Joints {
    for (v, joint) in q.iter_mut().zip(&model.joints) {
        if joint.upper_rad - joint.lower_rad >= std::f64::consts::TAU {
            *v -= std::f64::consts::TAU * (*v / std::f64::consts::TAU).round();
        }
    }
    q
}

/// Runs `config` in `cell`.
pub fn simulate(cell: &Cell, config: &MachiningConfig, progress: &dyn Progress) -> Result<MachiningRun> {
    simulate_with(cell, config, progress, &mut |_| true)
}

/// The time of the last sample a run of `config` keeps (what [`simulate`]'s last sample says, to the bit),
/// `None` when it keeps none.
pub fn last_sample_time(config: &MachiningConfig) -> Option<f64> {
    let dt = config.plant.step_secs;
    let steps = (config.duration_secs / dt).round() as usize;
    let sample_every = ((1.0 / config.sample_rate_hz) / dt).round().max(1.0) as usize;
    let kept = steps / sample_every;
    // The sample of step s is stamped `s as f64 * dt + dt`, as the loop computes it.
    (kept > 0).then(|| (kept * sample_every - 1) as f64 * dt + dt)
}

/// [`simulate`], handing each sample to `on_sample` as soon as it is taken (for consumers that run beside
/// the physics); `on_sample` returning false stops the run with an error.
pub fn simulate_with(
    cell: &Cell,
    config: &MachiningConfig,
    progress: &dyn Progress,
    on_sample: &mut dyn FnMut(&MachiningSample) -> bool,
) -> Result<MachiningRun> {
    if !(config.duration_secs > 0.0 && config.duration_secs <= millpose_core::limits::MAX_DURATION_S) {
        return Err(Error::config(
            "duration_secs",
            format!("{} s is not in (0, {}] s", config.duration_secs, millpose_core::limits::MAX_DURATION_S),
        ));
    }
    if !(config.sample_rate_hz > 0.0 && config.sample_rate_hz <= 1.0 / config.plant.step_secs) {
        return Err(Error::config(
            "sample_rate_hz",
            format!("{} Hz is not in (0, the control rate]", config.sample_rate_hz),
        ));
    }
    let model = RobotModel::from_urdf(&kr240::urdf())?;
    let dynamics = Dynamics::new(model.clone(), Some(cell.payload));
    let controller = Controller::new(config.controller, &config.plant);
    let path = config.path();
    let dt = config.plant.step_secs;
    if let Some(replay) = &config.replay
        && config.duration_secs > replay.duration_secs() + crate::process::replay::END_TOLERANCE_S
    {
        return Err(Error::config(
            "duration_secs",
            format!(
                "{} s is longer than the replayed path from {} ({:.1} s)",
                config.duration_secs,
                replay.source.display(),
                replay.duration_secs()
            ),
        ));
    }
    let base_from_fb = cell.fb_from_base.inverse();
    let desired = |t: f64| base_from_fb * cell.fb_from_workpiece * path.sample(t).workpiece_from_tool;
    let ik = |target: &Isometry3<f64>, seed: &Joints, t: f64| -> Result<Joints> {
        model.inverse_kinematics(target, &cell.flange_from_tool, seed, &config.ik).map_err(|failure| {
            match failure {
                IkFailure::NotConverged { position_m, rotation_rad } => Error::Unreachable {
                    time_secs: t,
                    what: format!("tool at {:?} m in the base frame", target.translation.vector.as_slice()),
                    reason: format!(
                        "inverse kinematics left {:.3} mm and {:.4} deg",
                        position_m * 1e3,
                        rotation_rad.to_degrees()
                    ),
                },
                IkFailure::Singular { singular_value } => Error::Singular {
                    time_secs: t,
                    reason: format!(
                        "the Jacobian's smallest singular value is {singular_value:.4} (limit {})",
                        config.ik.min_singular_value
                    ),
                },
            }
        })
    };
    let q0 =
        start_configuration(&model, &desired(0.0), &cell.flange_from_tool, cell.a5_negative, &config.ik)?;
    check_limits(&model, &q0, 0.0)?;
    let mut plant = Plant::new(&dynamics, config.plant, &q0)?;
    plant.set_motor_positions(&controller.motor_angles(&dynamics, &q0, &[0.0; 6], &[0.0; 6]));
    for _ in 0..(config.settle_secs / dt).round() as usize {
        plant.step(None)?;
    }
    let mut tracker = Tracker::new(config.tracker, cell.fb_from_tracker, cell.probe_from_tool());
    let mut rng = Stream::Torques.rng(config.seed);
    let steps = (config.duration_secs / dt).round() as usize;
    let sample_every = ((1.0 / config.sample_rate_hz) / dt).round().max(1.0) as usize;
    let mut samples = Vec::with_capacity(steps / sample_every + 1);
    progress.start(&format!("simulating {}", config.process.process.name()), steps as u64);
    let (mut previous, mut current) = (q0, q0);
    for step in 0..steps {
        let t = step as f64 * dt;
        let next = ik(&desired(t + dt), &current, t + dt)?;
        check_limits(&model, &next, t + dt)?;
        let qd: Joints = std::array::from_fn(|i| (next[i] - previous[i]) / (2.0 * dt));
        let qdd: Joints = std::array::from_fn(|i| (next[i] - 2.0 * current[i] + previous[i]) / (dt * dt));
        check_speeds(&model, &qd, t)?;
        // The plant integrates to t + dt: command the state there.
        plant.set_motor_positions(&controller.motor_angles(&dynamics, &next, &qd, &qdd));
        let here = path.sample(t);
        let base_from_tool_actual = plant.link_pose(6).unwrap_or_else(Isometry3::identity)
            * model.link6_from_flange
            * cell.flange_from_tool;
        let force = if here.cutting && config.cutting_forces {
            feed_frame_force(
                config,
                &base_from_tool_actual,
                &(base_from_fb.rotation * cell.fb_from_workpiece.rotation * here.direction),
                t,
                dt,
            )
        } else {
            Vector3::zeros()
        };
        let wrench = (force != Vector3::zeros()).then(|| Wrench {
            force_n: force,
            torque_nm: Vector3::zeros(),
            point_m: Point3::from(base_from_tool_actual.translation.vector),
        });
        plant.step(wrench.as_ref())?;
        (previous, current) = (current, next);
        if (step + 1) % sample_every == 0 {
            let base_from_flange =
                plant.link_pose(6).unwrap_or_else(Isometry3::identity) * model.link6_from_flange;
            let fb_from_flange = cell.fb_from_base * base_from_flange;
            let fb_from_probe = fb_from_flange * cell.flange_from_probe;
            let measurement = tracker.measure(&fb_from_probe);
            let joints_rad = plant.joint_positions();
            let sample = MachiningSample {
                time_secs: t + dt,
                joints_rad,
                torques_nm: controller.report(
                    &plant.joint_torques(),
                    &dynamics.gravity_torques(&joints_rad, &config.plant.gravity),
                    &qd,
                    &mut rng,
                ),
                fb_from_tool: fb_from_flange * cell.flange_from_tool,
                fb_from_tool_commanded: cell.fb_from_workpiece * path.sample(t + dt).workpiece_from_tool,
                tracker_from_probe: measurement,
                fb_from_tool_tracker: tracker.tool_in_fb(&measurement),
                fb_from_target: fb_from_flange * cell.flange_from_target,
                cutting_force_n: cell.fb_from_base.rotation * force,
                cutting: here.cutting,
            };
            if !on_sample(&sample) {
                return Err(Error::config("run", format!("stopped by its consumer at t = {:.3} s", t + dt)));
            }
            samples.push(sample);
        }
        if step % 1000 == 999 {
            progress.advance(1000);
        }
    }
    Ok(MachiningRun { samples, steps })
}

/// The mean cutting force over `[t, t + dt]` on the tool, in the base frame.
fn feed_frame_force(
    config: &MachiningConfig,
    base_from_tool: &Isometry3<f64>,
    direction_in_base: &Vector3<f64>,
    t: f64,
    dt: f64,
) -> Vector3<f64> {
    let axis = base_from_tool.rotation * Vector3::z();
    // The feed direction in the plane normal to the tool axis (plunges have none: axial force only).
    let in_plane = direction_in_base - axis * axis.dot(direction_in_base);
    let local = config.process.cut.mean_force(t, t + dt, 8);
    match in_plane.try_normalize(1e-6) {
        Some(x) => {
            let y = axis.cross(&x);
            x * local.x + y * local.y + axis * local.z
        }
        None => axis * local.z,
    }
}

fn check_limits(model: &RobotModel, q: &Joints, t: f64) -> Result<()> {
    for (i, (joint, &angle)) in model.joints.iter().zip(q).enumerate() {
        if angle < joint.lower_rad || angle > joint.upper_rad || !angle.is_finite() {
            return Err(Error::JointLimit {
                joint: i + 1,
                angle_deg: angle.to_degrees(),
                lower_deg: joint.lower_rad.to_degrees(),
                upper_deg: joint.upper_rad.to_degrees(),
                time_secs: t,
            });
        }
    }
    Ok(())
}

fn check_speeds(model: &RobotModel, qd: &Joints, t: f64) -> Result<()> {
    for (i, (joint, &rate)) in model.joints.iter().zip(qd).enumerate() {
        if rate.abs() > joint.max_speed_rad_s {
            return Err(Error::config(
                "toolpath",
                format!(
                    "A{} would turn at {:.1} deg/s at t = {t:.3} s, above its {:.1} deg/s",
                    i + 1,
                    rate.to_degrees(),
                    joint.max_speed_rad_s.to_degrees()
                ),
            ));
        }
    }
    Ok(())
}

/// The tracker's ground truth of `samples` as rows of the public dataset's `Ground_Truth` layout
/// (`[Tx Ty Tz (mm), roll pitch yaw (deg)]` of the tool in FB).
pub fn ground_truth_rows(samples: &[MachiningSample]) -> Vec<[f64; 6]> {
    samples
        .iter()
        .map(|s| millpose_core::pose::XyzRpy::from_isometry(&s.fb_from_tool_tracker).to_dataset_row())
        .collect()
}

/// The reported torques of `samples` as rows of the dataset's `Torques` layout (N m).
pub fn torque_rows(samples: &[MachiningSample]) -> Vec<[f64; 6]> {
    samples.iter().map(|s| s.torques_nm).collect()
}
