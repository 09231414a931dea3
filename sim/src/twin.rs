//! The scenario runner's half of the twin: the true cell (with its construction and calibration errors
//! drawn from the seed), the machining run, and the sources that feed the production core: the camera's
//! frames rendered from the true cell, the controller's torques and the tracker's poses.
//!
//! The pipeline gets the [`Calibration`] (what the cell's owner measured), never the truth, so the LM pose
//! is wrong for the physical reasons the real cell's is.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::ChaCha8Rng;

use millpose_core::camera::Camera;
use millpose_core::image::GrayImage;
use millpose_core::io::run::DrawnErrors;
use millpose_core::io::truth::MarkerTruth;
use millpose_core::pipeline::{Calibration, SampleSchedule};
use millpose_core::pose::MM_PER_M;
use millpose_core::progress::Progress;
use millpose_core::random::{Stream, standard_normal};
use millpose_core::recording::JOINTS;
use millpose_core::sources::{CameraFrame, CameraSource, TorqueSource, TrackerSource};
use millpose_core::target::Target;

use crate::Result;
use crate::cell::Cell;
use crate::machining::{MachiningConfig, MachiningRun, MachiningSample, last_sample_time, simulate};
use crate::process::paths::ProcessSpec;
use crate::render::rig::CameraRig;
use crate::scenario::{ErrorsSection, Scenario};

/// Rate of the kept machining samples at least: the frames' exposures interpolate between them.
pub const MACHINING_SAMPLE_RATE_HZ: f64 = 100.0;

/// The machining run of `scenario` over `duration_s`: its process and seed, samples kept at
/// [`MACHINING_SAMPLE_RATE_HZ`] or the camera's frame rate if that is higher.
pub fn machining_config(scenario: &Scenario, duration_s: f64) -> MachiningConfig {
    let mut config = MachiningConfig::new(ProcessSpec::of(scenario.process), duration_s);
    config.seed = scenario.file.seed;
    config.tracker.seed = scenario.file.seed;
    config.sample_rate_hz = MACHINING_SAMPLE_RATE_HZ.max(scenario.file.sensor.frame_rate_hz);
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

/// The simulated cell of a scenario, after its machining run.
#[derive(Debug)]
pub struct Twin {
    /// The scenario.
    pub scenario: Scenario,
    /// The true cell.
    pub cell: Cell,
    /// The machining run (samples at [`MACHINING_SAMPLE_RATE_HZ`]; empty after [`Twin::prepare`] until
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

/// A normal vector with standard deviation `sigma` per axis.
fn normal3(rng: &mut ChaCha8Rng, sigma: f64) -> Vector3<f64> {
    Vector3::new(standard_normal(rng), standard_normal(rng), standard_normal(rng)) * sigma
}

/// A small random rigid motion: `mm` per axis of translation, `deg` per axis of rotation.
fn perturbation(rng: &mut ChaCha8Rng, mm: f64, deg: f64) -> Isometry3<f64> {
    let t = normal3(rng, mm / MM_PER_M);
    let r = normal3(rng, deg.to_radians());
    Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_scaled_axis(r))
}

/// The angle (deg) and distance (mm) of a rigid motion.
fn size_of(p: &Isometry3<f64>) -> (f64, f64) {
    (p.translation.vector.norm() * MM_PER_M, p.rotation.angle().to_degrees())
}

/// The target as built: each face (the markers of one plane) moved rigidly about its centre, then each flat
/// rectangular marker's print (one without junction corners) moved within its face, each corner by
/// `target_print_mm` per axis (1 sigma): shifted, turned and stretched along its sides.
pub fn build_target(design: &Target, errors: &ErrorsSection, rng: &mut ChaCha8Rng) -> Target {
    let mut built = design.clone();
    // Moved faces no longer meet exactly: the built target keeps the design's junction corners.
    built.name_junctions(Some(&design.junction_corners()));
    for members in design.plane_groups() {
        let centre = members.iter().map(|&i| design.markers[i].centre().coords).sum::<Vector3<f64>>()
            / members.len() as f64;
        let motion = perturbation(rng, errors.target_face_position_mm, errors.target_face_rotation_deg);
        let about = Isometry3::from_parts(Translation3::from(centre), UnitQuaternion::identity());
        let moved = about * motion * about.inverse();
        for &i in &members {
            for c in &mut built.markers[i].corners_m {
                *c = moved * *c;
            }
        }
    }
    if errors.target_print_mm > 0.0 {
        // Shift, turn and stretch along its sides (a rectangle still, which the renderer draws): per axis a
        // corner's variance is 2 parts from the shift, 1 from the turn and 2 from the stretch, `part` each.
        let part = errors.target_print_mm / MM_PER_M / 2.5f64.sqrt();
        for (m, on) in built.markers.iter_mut().zip(design.junction_corners()) {
            let [tl, tr, _, bl] = m.corners_m;
            let (right, up) = (tr - tl, tl - bl);
            // Only rectangular flat prints (a wedge's print ends at its low edge; the renderer draws
            // rectangles).
            if on.iter().any(|j| *j) || right.dot(&up).abs() > 1e-9 * right.norm() * up.norm() {
                continue;
            }
            let centre = m.centre();
            let (hx, hy) = (right.norm() / 2.0, up.norm() / 2.0);
            let (u, v) = (right / (2.0 * hx), up / (2.0 * hy));
            let shift = u * (part * standard_normal(rng)) + v * (part * standard_normal(rng));
            let turn = part / hx.hypot(hy) * standard_normal(rng);
            let (sx, sy) = (1.0 + part / hx * standard_normal(rng), 1.0 + part / hy * standard_normal(rng));
            let (cos, sin) = (turn.cos(), turn.sin());
            for c in &mut m.corners_m {
                let d = *c - centre;
                let (a, b) = (d.dot(&u) * sx, d.dot(&v) * sy);
                *c = centre + shift + u * (cos * a - sin * b) + v * (sin * a + cos * b);
            }
        }
    }
    built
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

        let e = scenario.file.errors;
        let mut rng = Stream::CellErrors.rng(scenario.file.seed);
        let calibrated = scenario.camera;
        let mut camera = calibrated;
        let focal = 1.0 + e.focal_length_rel * standard_normal(&mut rng);
        camera.fx = calibrated.fx * focal;
        camera.fy = calibrated.fy * focal * (1.0 + 0.2 * e.focal_length_rel * standard_normal(&mut rng));
        camera.cx = calibrated.cx + e.principal_point_px * standard_normal(&mut rng);
        camera.cy = calibrated.cy + e.principal_point_px * standard_normal(&mut rng);
        camera.distortion.k1 = calibrated.distortion.k1 + e.distortion_k1 * standard_normal(&mut rng);
        let target = build_target(&scenario.target, &e, &mut rng);
        let camera_error = perturbation(&mut rng, e.camera_to_base_mm, e.camera_to_base_deg);
        let tool_error = perturbation(&mut rng, e.target_to_tool_mm, e.target_to_tool_deg);

        let target_from_tool = cell.flange_from_target.inverse() * cell.flange_from_tool;
        let calibration = Calibration {
            camera: calibrated,
            target: scenario.target.clone(),
            fb_from_camera: fb_from_camera * camera_error,
            target_from_tool: target_from_tool * tool_error * tool_from_reported(),
        };
        let corner_max = scenario
            .target
            .markers
            .iter()
            .zip(&target.markers)
            .flat_map(|(a, b)| a.corners_m.iter().zip(&b.corners_m).map(|(p, q)| (p - q).norm()))
            .fold(0.0, f64::max);
        let (cm, cd) = size_of(&camera_error);
        let (tm, td) = size_of(&tool_error);
        let errors = DrawnErrors {
            focal_length_px: [calibrated.fx - camera.fx, calibrated.fy - camera.fy],
            principal_point_px: [calibrated.cx - camera.cx, calibrated.cy - camera.cy],
            distortion_k1: calibrated.distortion.k1 - camera.distortion.k1,
            camera_to_base_mm: cm,
            camera_to_base_deg: cd,
            target_to_tool_mm: tm,
            target_to_tool_deg: td,
            target_corner_max_mm: corner_max * MM_PER_M,
        };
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

    /// The paper's calibration motion (Fig. 9) as `count` poses of the target in FB: from the run's first
    /// pose, turned about the target's own x, then y, then z axis through its markers' centre, each sweep
    /// going through `+-amplitude_deg` in one sine period; the sweeps repeated for each of `headings_deg`
    /// (the target first turned by that much about its z axis), the frames shared out in order.
    pub fn calibration_poses(
        &self,
        count: usize,
        amplitude_deg: f64,
        headings_deg: &[f64],
    ) -> Vec<Isometry3<f64>> {
        let Some(first) = self.run.samples.first() else { return Vec::new() };
        let start = first.fb_from_target;
        let centre = self.scenario.body_centre().coords;
        let about = Isometry3::from_parts(Translation3::from(centre), UnitQuaternion::identity());
        let headings = if headings_deg.is_empty() { &[0.0][..] } else { headings_deg };
        let per_heading = count.div_ceil(headings.len()).max(1);
        (0..count)
            .map(|k| {
                let heading = headings[(k / per_heading).min(headings.len() - 1)];
                let k = k % per_heading;
                let per_axis = per_heading.div_ceil(3).max(1);
                let axis = [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()][(k / per_axis).min(2)];
                let phase = (k % per_axis) as f64 / per_axis as f64;
                let angle = amplitude_deg.to_radians() * (std::f64::consts::TAU * phase).sin();
                let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading.to_radians())
                    * UnitQuaternion::from_axis_angle(&axis, angle);
                start * about * Isometry3::from_parts(Translation3::identity(), turn) * about.inverse()
            })
            .collect()
    }

    /// The synchronised samples: every `1 / sample_rate_hz` over the run, from its start (known before
    /// the run is simulated).
    pub fn schedule(&self) -> SampleSchedule {
        let period_s = 1.0 / self.scenario.file.sample_rate_hz;
        let end = last_sample_time(&self.machining).unwrap_or(0.0);
        let count = (end / period_s + 1e-9).floor() as usize + 1;
        SampleSchedule { start_s: 0.0, period_s, count }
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

    /// The camera's frames rendered on `workers` threads (at least one) ahead of their consumer, from the
    /// machining samples of `feed` (which may still be arriving): `consume` runs on this thread with a
    /// camera that delivers the frames of the camera's clock in order, the same bits whatever the number
    /// of workers and however far the run has got (each frame's randomness depends on its index only, and
    /// a frame waits for the samples its exposure needs), while the workers render, expose and judge the
    /// next ones. Each worker has its own renderer and keeps at most two frames waiting. `consume`'s value
    /// is returned; the workers stop when it returns.
    pub fn with_pipelined_camera<T>(
        &self,
        feed: &SampleFeed,
        noise: bool,
        workers: usize,
        consume: impl FnOnce(&mut PipelinedCamera) -> T,
    ) -> Result<T> {
        let workers = workers.max(1);
        let rigs = (0..workers).map(|_| self.rig()).collect::<Result<Vec<_>>>()?;
        let adapter = rigs[0].adapter().to_string();
        Ok(std::thread::scope(|scope| {
            let mut receivers = Vec::with_capacity(workers);
            for (first, mut rig) in rigs.into_iter().enumerate() {
                let (sender, receiver) = std::sync::mpsc::sync_channel(2);
                receivers.push(receiver);
                scope.spawn(move || {
                    let exposure = rig.sensor().exposure_s;
                    for index in (first..).step_by(workers) {
                        let (time_s, delivered) = rig.clock(index, 0.0);
                        let mid = time_s.max(exposure / 2.0);
                        let message = match feed.window(mid - exposure, mid + exposure) {
                            Err(e) => Slot::Failed(e),
                            Ok(window)
                                if window.end_s.is_none_or(|end| time_s + exposure / 2.0 > end + 1e-9) =>
                            {
                                Slot::End
                            }
                            Ok(_) if !delivered => Slot::Dropped,
                            Ok(window) => match rig.capture(&window.samples, index, mid, noise) {
                                Ok(frame) => {
                                    let image: GrayImage = frame.image.to_gray8();
                                    let truth = FrameTruth {
                                        index,
                                        time_s: frame.time_s,
                                        camera_from_target: frame.camera_from_target,
                                        markers: frame.markers,
                                    };
                                    let delivered = CameraFrame { index, time_s: frame.time_s, image };
                                    Slot::Frame(Box::new((delivered, truth)))
                                }
                                Err(e) => Slot::Failed(e.to_string()),
                            },
                        };
                        let last = matches!(message, Slot::End | Slot::Failed(_));
                        // A closed channel: the consumer is done.
                        if sender.send(message).is_err() || last {
                            break;
                        }
                    }
                });
            }
            let mut camera =
                PipelinedCamera { receivers, next: 0, finished: false, adapter, truth: Vec::new() };
            consume(&mut camera)
        }))
    }
}

/// The truth of one delivered frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameTruth {
    /// Frame counter.
    pub index: usize,
    /// Timestamp, s.
    pub time_s: f64,
    /// The target's true pose.
    pub camera_from_target: Isometry3<f64>,
    /// The visible markers.
    pub markers: Vec<MarkerTruth>,
}

/// The machining samples as the physics takes them, shared between the thread that simulates and those
/// that read (camera, torques, tracker): readers wait for the samples they need.
#[derive(Debug, Default)]
pub struct SampleFeed {
    state: std::sync::Mutex<FeedState>,
    grown: std::sync::Condvar,
}

#[derive(Debug, Default)]
struct FeedState {
    samples: Vec<MachiningSample>,
    finished: bool,
    failed: Option<String>,
    cancelled: bool,
}

/// The samples around a span of time (see [`SampleFeed::window`]).
#[derive(Debug)]
pub struct SampleWindow {
    /// The samples from the last one before the span to the first one after it.
    pub samples: Vec<MachiningSample>,
    /// The run's last sample time, once the run has finished (`None` before, or when it kept none).
    pub end_s: Option<f64>,
}

impl SampleFeed {
    /// Simulates the twin's run into the feed (to call on its own thread while others read); returns the
    /// finished run, whose samples the feed then holds too. Readers waiting when the run fails get its error.
    pub fn simulate(&self, twin: &Twin, progress: &dyn Progress) -> Result<MachiningRun> {
        let mut batch = Vec::with_capacity(16);
        let mut on_sample = |sample: &MachiningSample| {
            batch.push(*sample);
            if batch.len() < 16 {
                return true;
            }
            self.extend(&mut batch)
        };
        let result = crate::machining::simulate_with(&twin.cell, &twin.machining, progress, &mut on_sample);
        let mut state = self.lock();
        state.samples.append(&mut batch);
        state.finished = true;
        if let Err(e) = &result {
            state.failed = Some(format!("the machining run failed: {e}"));
        }
        drop(state);
        self.grown.notify_all();
        result
    }

    /// Tells the simulating thread to stop (its run ends with an error), e.g. when the readers failed.
    pub fn cancel(&self) {
        self.lock().cancelled = true;
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, FeedState> {
        // A reader that panicked holding the lock left the samples as they were: they are still valid.
        self.state.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Appends `batch` (emptying it); false when the readers cancelled the run.
    fn extend(&self, batch: &mut Vec<MachiningSample>) -> bool {
        let mut state = self.lock();
        state.samples.append(batch);
        let go_on = !state.cancelled;
        drop(state);
        self.grown.notify_all();
        go_on
    }

    /// Waits until a sample later than `after_s` exists or the run has finished, then runs `read` on the
    /// samples so far and whether the run has finished.
    fn when_past<T>(
        &self,
        after_s: f64,
        read: impl FnOnce(&[MachiningSample], bool) -> T,
    ) -> std::result::Result<T, String> {
        let mut state = self.lock();
        loop {
            if let Some(e) = &state.failed {
                return Err(e.clone());
            }
            if state.finished || state.samples.last().is_some_and(|s| s.time_secs > after_s) {
                return Ok(read(&state.samples, state.finished));
            }
            state = self.grown.wait(state).unwrap_or_else(std::sync::PoisonError::into_inner);
        }
    }

    /// The samples that bracket `[from_s, to_s]` (the last one before `from_s` to the first one after
    /// `to_s`, as far as they exist), waiting for them: interpolating in them gives what interpolating in the
    /// whole run gives inside the span.
    pub fn window(&self, from_s: f64, to_s: f64) -> std::result::Result<SampleWindow, String> {
        self.when_past(to_s, |samples, finished| {
            let first = samples.partition_point(|s| s.time_secs < from_s).saturating_sub(1);
            let last = (samples.partition_point(|s| s.time_secs <= to_s) + 1).min(samples.len());
            SampleWindow {
                samples: samples[first..last.max(first)].to_vec(),
                end_s: if finished { samples.last().map(|s| s.time_secs) } else { Some(f64::INFINITY) },
            }
        })
    }

    /// The sample nearest `time_s` (waiting for the samples around it).
    fn nearest(&self, time_s: f64) -> millpose_core::Result<MachiningSample> {
        self.when_past(time_s, |samples, _| nearest(samples, time_s).copied())
            .map_err(|e| millpose_core::Error::config("machining run", e))?
    }
}

/// The controller's torque reports from a [`SampleFeed`] (at the machining samples, nearest in time).
#[derive(Clone, Copy, Debug)]
pub struct FedTorques<'a>(pub &'a SampleFeed);

impl TorqueSource for FedTorques<'_> {
    fn torques_at(&mut self, time_s: f64) -> millpose_core::Result<[f64; JOINTS]> {
        Ok(self.0.nearest(time_s)?.torques_nm)
    }
}

/// The AT960's tool poses through the calibrated frame chain, from a [`SampleFeed`] (at the machining
/// samples, nearest in time), in the reported tool frame ([`tool_from_reported`]).
#[derive(Clone, Copy, Debug)]
pub struct FedTracker<'a>(pub &'a SampleFeed);

impl TrackerSource for FedTracker<'_> {
    fn fb_from_tool_at(&mut self, time_s: f64) -> millpose_core::Result<Isometry3<f64>> {
        Ok(self.0.nearest(time_s)?.fb_from_tool_tracker * tool_from_reported())
    }
}

/// What a worker of [`Twin::with_pipelined_camera`] says about one frame index.
enum Slot {
    Frame(Box<(CameraFrame, FrameTruth)>),
    Dropped,
    End,
    Failed(String),
}

/// The camera of [`Twin::with_pipelined_camera`]: frames rendered on worker threads, delivered in order.
#[derive(Debug)]
pub struct PipelinedCamera {
    receivers: Vec<std::sync::mpsc::Receiver<Slot>>,
    next: usize,
    finished: bool,
    adapter: String,
    truth: Vec<FrameTruth>,
}

impl std::fmt::Debug for Slot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Frame(frame) => write!(f, "Frame({})", frame.0.index),
            Self::Dropped => write!(f, "Dropped"),
            Self::End => write!(f, "End"),
            Self::Failed(e) => write!(f, "Failed({e})"),
        }
    }
}

impl PipelinedCamera {
    /// The renderer's adapter.
    pub fn adapter(&self) -> &str {
        &self.adapter
    }

    /// Takes the truth of the frames delivered so far (leaving none).
    pub fn take_truth(&mut self) -> Vec<FrameTruth> {
        std::mem::take(&mut self.truth)
    }
}

impl CameraSource for PipelinedCamera {
    fn next_frame(&mut self) -> millpose_core::Result<Option<CameraFrame>> {
        while !self.finished {
            let index = self.next;
            let slot = self.receivers[index % self.receivers.len()].recv().unwrap_or_else(|_| {
                Slot::Failed(format!("the renderer of frame {index} stopped without an answer"))
            });
            self.next += 1;
            match slot {
                Slot::Dropped => continue,
                Slot::End => self.finished = true,
                Slot::Failed(e) => {
                    self.finished = true;
                    return Err(millpose_core::Error::config("simulated camera", e));
                }
                Slot::Frame(frame) => {
                    let (delivered, truth) = *frame;
                    self.truth.push(truth);
                    return Ok(Some(delivered));
                }
            }
        }
        Ok(None)
    }
}

fn nearest(samples: &[MachiningSample], time_s: f64) -> millpose_core::Result<&MachiningSample> {
    let i = samples.partition_point(|s| s.time_secs < time_s);
    let candidates = [i.checked_sub(1), Some(i)];
    candidates
        .into_iter()
        .flatten()
        .filter_map(|k| samples.get(k))
        .min_by(|a, b| (a.time_secs - time_s).abs().total_cmp(&(b.time_secs - time_s).abs()))
        .ok_or_else(|| millpose_core::Error::config("machining run", "no samples"))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests fail loudly")]
    use super::*;
    use crate::render::geometry::{BodyConfig, SceneGeometry};
    use millpose_core::target::five_face::FiveFaceConfig;

    #[test]
    fn prints_move_within_their_faces_and_are_drawn_there() {
        let design = FiveFaceConfig::default().build();
        let errors = ErrorsSection { target_print_mm: 0.2, ..ErrorsSection::none() };
        let built = build_target(&design, &errors, &mut Stream::CellErrors.rng(3));
        let junctions = design.junction_corners();
        let (mut squared, mut corners) = (0.0, 0);
        for ((d, b), on) in design.markers.iter().zip(&built.markers).zip(&junctions) {
            let [tl, tr, br, bl] = b.corners_m;
            assert!((tl + br.coords - tr - bl.coords).norm() < 1e-12, "marker {} is no parallelogram", b.id);
            assert!((tr - tl).dot(&(tl - bl)).abs() < 1e-12, "marker {} is no rectangle", b.id);
            for (p, q) in d.corners_m.iter().zip(&b.corners_m) {
                let offset = q - p;
                if on.iter().any(|j| *j) {
                    assert_eq!(offset.norm(), 0.0, "a wedge's print moves only with its face");
                } else {
                    assert!(offset.dot(&d.normal()).abs() < 1e-12, "marker {} leaves its face", b.id);
                    squared += offset.norm_squared();
                    corners += 1;
                }
            }
        }
        // 160 draws (80 corners, two axes, correlated within each of 20 prints): within a quarter of 0.2 mm.
        let rms = (squared / corners as f64 / 2.0).sqrt() * MM_PER_M;
        assert!(corners == 80 && rms > 0.15 && rms < 0.25, "{corners} corners, {rms} mm per axis");
        // The renderer draws each print as built: points just inside its corners are on it, from in front.
        let scene = SceneGeometry::from_built(&design, &built, &BodyConfig::default()).unwrap();
        for (i, m) in built.markers.iter().enumerate() {
            if junctions[i].iter().any(|j| *j) {
                continue;
            }
            let eye = m.centre() + m.normal();
            assert_eq!(scene.marker_visibility(&built, i, &eye), Some(true), "marker {}", m.id);
        }
    }
}
