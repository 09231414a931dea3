//! Scenario files (TOML): which process the robot machines and for how long, the cell's layout, the camera
//! (model, placement, sensor defects), the target, the construction and calibration errors, the renderer,
//! the evaluation and the seed. Paths in a scenario are relative to its file; unknown fields are errors.
//! `scenarios/*.toml` write every section out with its defaults.
//!
//! ```toml
//! name = "milling-1"
//! process = "milling-1"        # milling-1, milling-2, hole-milling, milling-roll, milling-yaw, milling-pitch
//! duration_s = 60.0
//! seed = 1
//! sample_rate_hz = 10.0        # synchronised samples (LM, torques, tracker)
//!
//! [cell]                       # base_mm, base_yaw_deg, tracker_mm, tracker_yaw_deg, target_on_flange_mm,
//!                              # target_on_flange_rpy_deg, tool_length_mm (defaults: `Cell::default`)
//! [camera]
//! file = "../assets/camera_basler_640x480.toml"   # or inline: [camera.intrinsics] width, height, fx, ...
//! distance_mm = 1500.0          # from the centre of the target's travel (auto placement) ...
//! direction = [0.35, 1.0, 0.5]  # ... along this direction (FB, from the target towards the camera)
//! # position_mm = [...]; look_at_mm = [...]   (explicit placement instead)
//!
//! [target]
//! file = "../assets/five_face_target.toml"       # default: the paper's five-face target
//!
//! [errors]                      # standard deviations, drawn once from the seed (see `ErrorsSection`)
//! focal_length_rel = 0.002
//!
//! [render]
//! passes = 16                   # jittered passes: area samples per pixel
//!
//! [sensor]
//! frame_rate_hz = 10.0          # and every field of the sensor model (see `render::sensor`)
//!
//! [evaluation]                  # what `millpose run` trains and validates
//! methods = ["lm", "ekf", "snfir-paper", "snfir", "lstm"]
//! train_fractions = [0.3, 0.5, 0.7]
//!
//! [recording]                   # the rerun recording
//! image_every = 20
//! robot_every = 1
//! ```

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use millpose_core::camera::Camera;
use millpose_core::camera::CameraFile;
use millpose_core::correct::MethodName;
use millpose_core::dataset::Process;
use millpose_core::eval::PAPER_TRAIN_FRACTIONS;
use millpose_core::pose::MM_PER_M;
use millpose_core::target::Target;
use millpose_core::target::five_face::FiveFaceConfig;

use crate::cell::Cell;
use crate::process::paths::ProcessSpec;
use crate::render::geometry::{Background, BodyConfig};
use crate::render::gpu::RenderSettings;
use crate::render::rig::{RigConfig, look_at};
use crate::render::sensor::SensorConfig;
use crate::{Error, Result};

/// A scenario as written in its file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Short name (reports, recordings).
    pub name: String,
    /// What it shows, one line.
    #[serde(default)]
    pub description: String,
    /// What the run does.
    #[serde(default)]
    pub kind: ScenarioKind,
    /// The process machined.
    pub process: String,
    /// Length of the run, s.
    pub duration_s: f64,
    /// Seed of every random draw.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// The camera.
    #[serde(default)]
    pub camera: CameraSection,
    /// The target.
    #[serde(default)]
    pub target: TargetSection,
    /// The renderer.
    #[serde(default)]
    pub render: RenderSection,
    /// The sensor and its clock.
    #[serde(default)]
    pub sensor: SensorConfig,
    /// Rate of the synchronised samples (LM pose, torques, tracker), Hz: the paper's 10 Hz.
    #[serde(default = "default_sample_rate")]
    pub sample_rate_hz: f64,
    /// The cell's layout (robot base, tracker, target on the flange, tool).
    #[serde(default)]
    pub cell: CellSection,
    /// Physical causes of the camera pose's error (construction and calibration), drawn from the seed.
    #[serde(default)]
    pub errors: ErrorsSection,
    /// The correction methods and the cross validation of `millpose run`.
    #[serde(default)]
    pub evaluation: EvaluationSection,
    /// What the rerun recording holds.
    #[serde(default)]
    pub recording: RecordingSection,
    /// The calibration motion (`kind = "target-calibration"`).
    #[serde(default)]
    pub calibration: CalibrationSection,
}

/// `[calibration]`: the calibration motion of a `target-calibration` scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrationSection {
    /// How far each sweep turns the target about its x, y and z axes, degrees (the paper's 30).
    pub amplitude_deg: f64,
    /// The sweeps are repeated with the target first turned about its own z axis by each of these angles,
    /// degrees, the frames shared out among them: `[0]` is the paper's motion; `[0, 90, 180, 270]` shows
    /// every side face to the camera, so that every marker is seen over a wide range of directions.
    pub headings_deg: Vec<f64>,
}

impl Default for CalibrationSection {
    fn default() -> Self {
        Self { amplitude_deg: 30.0, headings_deg: vec![0.0] }
    }
}

impl CalibrationSection {
    fn validate(&self) -> std::result::Result<(), String> {
        if !(self.amplitude_deg.is_finite() && (0.0..=90.0).contains(&self.amplitude_deg)) {
            return Err(format!("calibration.amplitude_deg = {} is outside [0, 90]", self.amplitude_deg));
        }
        if self.headings_deg.is_empty() || !self.headings_deg.iter().all(|h| h.is_finite()) {
            return Err("calibration.headings_deg needs at least one finite angle".to_string());
        }
        Ok(())
    }
}

millpose_core::named_enum! {
    /// What a scenario's run does.
    #[derive(Default)]
    pub enum ScenarioKind ("scenario kind") {
        /// Machine the process with the camera watching (the default).
        #[default]
        Machining = "machining",
        /// The paper's calibration motion for `millpose refine-target`: the target turned +-30 deg about
        /// its x, y and z axes from the process's start pose, `duration_s * sample_rate_hz` still frames.
        TargetCalibration = "target-calibration",
    }
}

fn default_sample_rate() -> f64 {
    10.0
}

/// `[cell]`: where things are; every field defaults to the cell of [`Cell::default`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellSection {
    /// The robot base's origin in FB, mm.
    pub base_mm: Option<[f64; 3]>,
    /// The robot base's rotation about FB's z, degrees.
    pub base_yaw_deg: Option<f64>,
    /// The laser tracker's origin in FB, mm.
    pub tracker_mm: Option<[f64; 3]>,
    /// The tracker's rotation about FB's z, degrees.
    pub tracker_yaw_deg: Option<f64>,
    /// The target's origin in the flange frame, mm.
    pub target_on_flange_mm: Option<[f64; 3]>,
    /// The target's orientation on the flange (roll, pitch, yaw about x, y, z), degrees.
    pub target_on_flange_rpy_deg: Option<[f64; 3]>,
    /// The tool tip's distance from the flange along its axis, mm.
    pub tool_length_mm: Option<f64>,
}

/// `[errors]`: standard deviations of the construction and calibration errors that make the camera's pose
/// wrong in the real cell. Each is drawn once per scenario from the seed: the renderer sees the true cell,
/// the pipeline the calibrated one. Zero everything for a perfectly calibrated cell.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ErrorsSection {
    /// Position of each printed face of the target (its markers move together), per axis, mm.
    pub target_face_position_mm: f64,
    /// Orientation of each face about its centre, per axis, degrees.
    pub target_face_rotation_deg: f64,
    /// Where each flat marker's print lies on its face: every corner moved within the face by this, per
    /// axis, mm (the print shifted, turned and stretched along its sides, a rectangle still; a tilted
    /// marker's print ends at its wedge's low edge, so it only moves with its face).
    pub target_print_mm: f64,
    /// Relative error of the calibrated focal lengths.
    pub focal_length_rel: f64,
    /// Error of the calibrated principal point, per axis, pixels.
    pub principal_point_px: f64,
    /// Error of the calibrated first radial distortion coefficient.
    pub distortion_k1: f64,
    /// Camera-to-base (hand-eye) calibration, position per axis, mm.
    pub camera_to_base_mm: f64,
    /// Camera-to-base calibration, rotation per axis, degrees.
    pub camera_to_base_deg: f64,
    /// Target-to-tool calibration, position per axis, mm.
    pub target_to_tool_mm: f64,
    /// Target-to-tool calibration, rotation per axis, degrees.
    pub target_to_tool_deg: f64,
}

impl Default for ErrorsSection {
    /// Typical of a careful shop-floor setup: a 3D-printed body with stuck-on markers, a checkerboard
    /// calibration of the lens, a hand-eye calibration against the tracker.
    fn default() -> Self {
        Self {
            target_face_position_mm: 0.3,
            target_face_rotation_deg: 0.3,
            target_print_mm: 0.0,
            focal_length_rel: 0.002,
            principal_point_px: 1.0,
            distortion_k1: 0.005,
            camera_to_base_mm: 1.0,
            camera_to_base_deg: 0.05,
            target_to_tool_mm: 0.5,
            target_to_tool_deg: 0.1,
        }
    }
}

impl ErrorsSection {
    /// No error at all.
    pub fn none() -> Self {
        Self {
            target_face_position_mm: 0.0,
            target_face_rotation_deg: 0.0,
            target_print_mm: 0.0,
            focal_length_rel: 0.0,
            principal_point_px: 0.0,
            distortion_k1: 0.0,
            camera_to_base_mm: 0.0,
            camera_to_base_deg: 0.0,
            target_to_tool_mm: 0.0,
            target_to_tool_deg: 0.0,
        }
    }

    fn validate(&self) -> std::result::Result<(), String> {
        let fields = [
            ("target_face_position_mm", self.target_face_position_mm, 10.0),
            ("target_face_rotation_deg", self.target_face_rotation_deg, 10.0),
            ("target_print_mm", self.target_print_mm, 1.0),
            ("focal_length_rel", self.focal_length_rel, 0.2),
            ("principal_point_px", self.principal_point_px, 100.0),
            ("distortion_k1", self.distortion_k1, 0.5),
            ("camera_to_base_mm", self.camera_to_base_mm, 100.0),
            ("camera_to_base_deg", self.camera_to_base_deg, 10.0),
            ("target_to_tool_mm", self.target_to_tool_mm, 100.0),
            ("target_to_tool_deg", self.target_to_tool_deg, 10.0),
        ];
        for (name, value, max) in fields {
            if !(value.is_finite() && (0.0..=max).contains(&value)) {
                return Err(format!("[errors] {name} = {value} is not in [0, {max}]"));
            }
        }
        Ok(())
    }
}

/// `[evaluation]`: what `millpose run` trains and validates, with `evaluate`'s protocol.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvaluationSection {
    /// Correction methods (see `millpose evaluate --help`).
    pub methods: Vec<MethodName>,
    /// Training fractions of the time-series cross validation.
    pub train_fractions: Vec<f64>,
}

impl Default for EvaluationSection {
    fn default() -> Self {
        Self { methods: MethodName::DEFAULT.to_vec(), train_fractions: PAPER_TRAIN_FRACTIONS.to_vec() }
    }
}

/// `[recording]`: how much of the run the rerun recording keeps.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordingSection {
    /// Log every this many camera frames with its image and detections (0: none).
    pub image_every: usize,
    /// Log the robot's links every this many samples.
    pub robot_every: usize,
}

impl Default for RecordingSection {
    fn default() -> Self {
        Self { image_every: 20, robot_every: 1 }
    }
}

fn default_seed() -> u64 {
    1
}

/// `[camera]`: the model (a file or inline intrinsics) and the placement.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSection {
    /// A camera file (millpose TOML or an OpenCV calibration), relative to the scenario.
    pub file: Option<PathBuf>,
    /// Inline intrinsics (when there is no file), `[camera.intrinsics]`: the fields of a camera.toml.
    pub intrinsics: Option<CameraFile>,
    /// Explicit placement: the camera centre in FB, mm.
    pub position_mm: Option<[f64; 3]>,
    /// Explicit placement: the point it looks at in FB, mm.
    pub look_at_mm: Option<[f64; 3]>,
    /// Automatic placement: distance from the centre of the target's travel, mm (default 1500).
    pub distance_mm: Option<f64>,
    /// Automatic placement: direction from the target towards the camera in FB (default [0.35, 1, 0.5]).
    pub direction: Option<[f64; 3]>,
}

/// `[target]`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetSection {
    /// A target file, relative to the scenario (default: the paper's five-face target).
    pub file: Option<PathBuf>,
    /// White margin around the markers on the printed body, in marker cells.
    pub quiet_zone_cells: Option<f64>,
}

/// `[render]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderSection {
    /// Jittered passes per frame (area samples per pixel), 1..=32.
    pub passes: u32,
    /// Ambient share of the light.
    pub ambient: f64,
    /// Radiance scale (exposure and aperture).
    pub exposure_gain: f64,
    /// Relative spread of the faces' lighting.
    pub face_gain_spread: f64,
    /// Mean radiance of the background.
    pub background: f64,
}

impl Default for RenderSection {
    fn default() -> Self {
        let r = RenderSettings::default();
        Self {
            passes: r.passes,
            ambient: r.ambient,
            exposure_gain: r.exposure_gain,
            face_gain_spread: 0.08,
            background: 0.25,
        }
    }
}

/// A loaded scenario: the file's values resolved (camera and target loaded, process parsed).
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// The file's values.
    pub file: ScenarioFile,
    /// Where it was read from.
    pub path: PathBuf,
    /// The process.
    pub process: Process,
    /// The camera model.
    pub camera: Camera,
    /// The target.
    pub target: Target,
}

/// The default camera: a plausible calibration of the paper's Basler acA2040-120um at 640 x 480 (an 8.5 mm
/// lens on 2 x 2 binned 6.9 um pixels: fx = fy = 1250 px), principal point off centre, mild barrel
/// distortion.
pub fn default_camera() -> Camera {
    let mut c = Camera::pinhole(640, 480, 1250.0, 1250.0, 318.7, 241.2);
    c.distortion = millpose_core::camera::Distortion::from_array([-0.085, 0.11, 0.0004, -0.0003, 0.0]);
    c
}

impl Scenario {
    /// Reads and checks a scenario file.
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
        Self::parse(&text, path)
    }

    /// Parses scenario text (`path` names the file in errors and anchors relative paths).
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let bad = |reason: String| Error::config(format!("scenario {}", path.display()), reason);
        let file: ScenarioFile = toml::from_str(text).map_err(|e| bad(e.to_string()))?;
        let process = Process::ALL.iter().copied().find(|p| p.name() == file.process).ok_or_else(|| {
            let names: Vec<_> = Process::ALL.iter().map(|p| p.name()).collect();
            bad(format!("process \"{}\" is not one of {}", file.process, names.join(", ")))
        })?;
        if !(file.duration_s.is_finite() && file.duration_s > 0.0 && file.duration_s <= 10_000.0) {
            return Err(bad(format!("duration_s = {} is not in (0, 10000]", file.duration_s)));
        }
        let dir = path.parent().unwrap_or(Path::new("."));
        let camera = match (&file.camera.file, &file.camera.intrinsics) {
            (Some(_), Some(_)) => return Err(bad("[camera] has both a file and inline intrinsics".into())),
            (Some(f), None) => Camera::load(&dir.join(f))?,
            (None, Some(inline)) => {
                let c = Camera::from(inline);
                c.validate().map_err(|e| bad(format!("[camera]: {e}")))?;
                c
            }
            (None, None) => default_camera(),
        };
        let target = match &file.target.file {
            Some(f) => Target::load(&dir.join(f))?,
            None => FiveFaceConfig::default().build(),
        };
        file.sensor.validate()?;
        file.errors.validate().map_err(bad)?;
        file.calibration.validate().map_err(bad)?;
        if !(file.sample_rate_hz.is_finite() && file.sample_rate_hz > 0.0 && file.sample_rate_hz <= 100.0) {
            return Err(bad(format!("sample_rate_hz = {} is not in (0, 100]", file.sample_rate_hz)));
        }
        if file.recording.robot_every == 0 {
            return Err(bad("[recording] robot_every must be at least 1".into()));
        }
        if file.evaluation.methods.is_empty() {
            return Err(bad("[evaluation] methods is empty".into()));
        }
        if let Some(f) = file.evaluation.train_fractions.iter().find(|f| !(**f > 0.0 && **f < 1.0)) {
            return Err(bad(format!("[evaluation] train_fractions: {f} is not in (0, 1)")));
        }
        if let Some(l) = file.cell.tool_length_mm
            && !(l.is_finite() && (0.0..=2000.0).contains(&l))
        {
            return Err(bad(format!("[cell] tool_length_mm = {l} is not in [0, 2000]")));
        }
        let c = &file.camera;
        if c.position_mm.is_some() != c.look_at_mm.is_some() {
            return Err(bad("[camera] needs both position_mm and look_at_mm (or neither)".into()));
        }
        if c.position_mm.is_some() && (c.distance_mm.is_some() || c.direction.is_some()) {
            return Err(bad("[camera] takes either position_mm/look_at_mm or distance_mm/direction".into()));
        }
        Ok(Self { file, path: path.to_path_buf(), process, camera, target })
    }

    /// The camera's pose in FB: explicit, or looking at the centre of the target body's travel from the
    /// configured direction and distance. The travel is the nominal one of the scenario's whole toolpath
    /// (`duration_s`, sampled at 10 Hz, without the robot's deflections), so that a shortened run or a few
    /// rendered frames see the same cell as the full run.
    pub fn fb_from_camera(&self, cell: &Cell) -> Result<Isometry3<f64>> {
        let c = &self.file.camera;
        if let (Some(p), Some(l)) = (c.position_mm, c.look_at_mm) {
            let (p, l) = (Vector3::from(p) / MM_PER_M, Point3::from(Vector3::from(l) / MM_PER_M));
            let d = p - l.coords;
            return look_at(&l, &d, d.norm());
        }
        let centre_in_target = self.body_centre();
        let duration = self.file.duration_s;
        let path = ProcessSpec::of(self.process).toolpath(duration);
        let tool_from_target = cell.flange_from_tool.inverse() * cell.flange_from_target;
        let (mut lo, mut hi) = (Vector3::repeat(f64::INFINITY), Vector3::repeat(f64::NEG_INFINITY));
        let steps = (duration * 10.0).ceil() as usize;
        for k in 0..=steps {
            let t = (k as f64 / 10.0).min(duration);
            let fb_from_target =
                cell.fb_from_workpiece * path.sample(t).workpiece_from_tool * tool_from_target;
            let p = (fb_from_target * centre_in_target).coords;
            lo = lo.inf(&p);
            hi = hi.sup(&p);
        }
        let centre = Point3::from((lo + hi) / 2.0);
        let direction = Vector3::from(c.direction.unwrap_or([0.35, 1.0, 0.5]));
        look_at(&centre, &direction, c.distance_mm.unwrap_or(1500.0) / MM_PER_M)
    }

    /// The cell with `[cell]`'s changes to the default layout.
    pub fn cell(&self) -> Cell {
        let mut cell = Cell::default();
        let c = &self.file.cell;
        let mm = |v: [f64; 3]| Vector3::from(v) / MM_PER_M;
        let yaw = |deg: f64| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians());
        if let Some(p) = c.base_mm {
            cell.fb_from_base.translation.vector = mm(p);
        }
        if let Some(d) = c.base_yaw_deg {
            cell.fb_from_base.rotation = yaw(d);
        }
        if let Some(p) = c.tracker_mm {
            cell.fb_from_tracker.translation.vector = mm(p);
        }
        if let Some(d) = c.tracker_yaw_deg {
            cell.fb_from_tracker.rotation = yaw(d);
        }
        if let Some(p) = c.target_on_flange_mm {
            cell.flange_from_target.translation.vector = mm(p);
        }
        if let Some([r, p, y]) = c.target_on_flange_rpy_deg {
            cell.flange_from_target.rotation =
                UnitQuaternion::from_euler_angles(r.to_radians(), p.to_radians(), y.to_radians());
        }
        if let Some(l) = c.tool_length_mm {
            cell.flange_from_tool.translation.vector = Vector3::new(0.0, 0.0, l / MM_PER_M);
        }
        cell
    }

    /// The centre of the target's markers (target frame).
    pub fn body_centre(&self) -> Point3<f64> {
        let n = self.target.markers.len().max(1) as f64;
        Point3::from(self.target.markers.iter().map(|m| m.centre().coords).sum::<Vector3<f64>>() / n)
    }

    /// The rig's settings.
    pub fn rig_config(&self) -> RigConfig {
        let r = &self.file.render;
        let mut body = BodyConfig::default();
        if let Some(q) = self.file.target.quiet_zone_cells {
            body.quiet_zone_cells = q;
        }
        RigConfig {
            render: RenderSettings {
                passes: r.passes,
                ambient: r.ambient,
                exposure_gain: r.exposure_gain,
                ..RenderSettings::default()
            },
            sensor: self.file.sensor,
            body,
            face_gain_spread: r.face_gain_spread,
            background: Background { mean: r.background, ..Background::default() },
            seed: self.file.seed,
        }
    }
}
