//! Scenario files (TOML): which process the robot machines and for how long, the cell's layout, the camera
//! (model, placement, sensor defects), the target, the construction and calibration errors, the renderer,
//! the evaluation and the seed. Paths in a scenario are relative to its file; unknown fields are errors.
//!
//! Every field but `name`, `process` and `duration_s` has a default (the paper's cell, [`sections`]), so a
//! scenario states only what differs; `millpose run SCENARIO --print-config` prints the whole resolved file
//! ([`Scenario::resolved_file`]), which runs the same as the scenario.
//!
//! ```toml
//! name = "milling-1"
//! process = "milling-1"        # milling-1, milling-2, hole-milling, milling-roll, milling-yaw, milling-pitch
//! duration_s = 60.0
//! seed = 1
//! sample_rate_hz = 10.0        # synchronised samples (LM, torques, tracker)
//!
//! [cell]                       # base_mm, base_yaw_deg, tracker_mm, tracker_yaw_deg, target_on_flange_mm,
//!                              # target_on_flange_rpy_deg, tool_length_mm, spindle_tilt_deg, a5_negative
//!                              # (defaults: `Cell::default`)
//! [camera]
//! file = "../assets/camera_basler_640x480.toml"   # or inline: [camera.intrinsics] width, height, fx, ...
//! distance_mm = 1500.0          # from the centre of the target's travel (auto placement) ...
//! direction = [1.0, 0.3, 0.4]   # ... along this direction (FB, from the target towards the camera)
//! # position_mm = [...]; look_at_mm = [...]   (explicit placement instead)
//!
//! [target]
//! file = "../assets/five_face_target.toml"       # default: the paper's five-face target
//!
//! [errors]                      # standard deviations, drawn once from the seed (see `ErrorsSection`)
//! focal_length_rel = 0.002
//!
//! [render]
//! passes = 4                    # jittered passes: area samples per pixel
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

mod placement;
pub mod sections;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use millpose_core::camera::{Camera, CameraFile};
use millpose_core::dataset::Process;
use millpose_core::limits::{MAX_DURATION_S, check_file_name};
use millpose_core::target::Target;
use millpose_core::target::five_face::FiveFaceConfig;

use crate::process::ProcessPath;
use crate::process::paths::ProcessSpec;
use crate::process::replay::ReplayedPath;
use crate::render::geometry::BodyConfig;
use crate::render::sensor::SensorConfig;
use crate::{Error, Result};

pub use sections::{
    CalibrationSection, CameraSection, CellSection, DrivesSection, ErrorsSection, EvaluationSection,
    LoggerSection, RecordingSection, RenderSection, TargetSection, ToolpathSection,
};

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
    pub process: Process,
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
    /// What the joint drives report as torque (friction, noise).
    #[serde(default)]
    pub drives: DrivesSection,
    /// The calibration motion (`kind = "target-calibration"`).
    #[serde(default)]
    pub calibration: CalibrationSection,
    /// What the robot follows (the process's toolpath, or a recorded path replayed).
    #[serde(default)]
    pub toolpath: ToolpathSection,
    /// The data logger that takes the rows, where a recording shows it is not `sample_rate_hz`.
    #[serde(default)]
    pub logger: LoggerSection,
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

fn default_seed() -> u64 {
    1
}

/// A loaded scenario: the file's values resolved (camera and target loaded, process parsed).
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// The file's values.
    pub file: ScenarioFile,
    /// Where it was read from.
    pub path: PathBuf,
    /// The camera model.
    pub camera: Camera,
    /// The target.
    pub target: Target,
    /// The recorded path `[toolpath] replay` names, read.
    pub replay: Option<Arc<ReplayedPath>>,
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
    /// The path the robot follows over `duration_s`: the replayed one, else the process's toolpath.
    pub fn toolpath(&self, duration_s: f64) -> ProcessPath {
        ProcessPath::new(&ProcessSpec::of(self.file.process), self.replay.as_ref(), duration_s)
    }

    /// Reads and checks a scenario file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = millpose_core::limits::read_text_capped(path, millpose_core::limits::MAX_TEXT_FILE_BYTES)?;
        Self::parse(&text, path)
    }

    /// Reads a scenario file with `overrides` applied (`section.field=value`, as `run --set` gives them:
    /// the value is TOML, or else a string), each checked like the file's own fields.
    pub fn load_with(path: &Path, overrides: &[String]) -> Result<Self> {
        let text = millpose_core::limits::read_text_capped(path, millpose_core::limits::MAX_TEXT_FILE_BYTES)?;
        Self::parse_with(&text, path, overrides)
    }

    /// Parses scenario text with `overrides` applied (see [`Scenario::load_with`]); `path` names the file
    /// in errors and anchors relative paths.
    pub fn parse_with(text: &str, path: &Path, overrides: &[String]) -> Result<Self> {
        if overrides.is_empty() {
            return Self::parse(text, path);
        }
        let bad = |reason: String| Error::config(format!("scenario {}", path.display()), reason);
        let mut table: toml::Table =
            toml::from_str(text).map_err(|e| bad(millpose_core::limits::toml_error(&e, text)))?;
        for assignment in overrides {
            apply_override(&mut table, assignment).map_err(|e| {
                Error::config(format!("--set {}", millpose_core::limits::shown(assignment)), e)
            })?;
        }
        let file: ScenarioFile = toml::Value::Table(table).try_into().map_err(|e: toml::de::Error| {
            bad(format!(
                "with --set {}: {}",
                overrides.join(" --set "),
                millpose_core::limits::capped(e.message())
            ))
        })?;
        Self::from_file(file, path)
    }

    /// Parses scenario text (`path` names the file in errors and anchors relative paths).
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let bad = |reason: String| Error::config(format!("scenario {}", path.display()), reason);
        let file: ScenarioFile =
            toml::from_str(text).map_err(|e| bad(millpose_core::limits::toml_error(&e, text)))?;
        Self::from_file(file, path)
    }

    /// Checks a parsed scenario file and builds its camera and target.
    fn from_file(file: ScenarioFile, path: &Path) -> Result<Self> {
        let bad = |reason: String| Error::config(format!("scenario {}", path.display()), reason);
        check_file_name(&file.name).map_err(|e| bad(format!("name {e}")))?;
        if !(file.duration_s.is_finite() && file.duration_s > 0.0 && file.duration_s <= MAX_DURATION_S) {
            return Err(bad(format!("duration_s = {} is not in (0, {MAX_DURATION_S}]", file.duration_s)));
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
        if let Some(twice) = file
            .evaluation
            .methods
            .iter()
            .enumerate()
            .find_map(|(i, m)| file.evaluation.methods[..i].contains(m).then_some(m))
        {
            return Err(bad(format!("[evaluation] methods names {twice} twice")));
        }
        if let Some(f) = file.evaluation.train_fractions.iter().find(|f| !(**f > 0.0 && **f < 1.0)) {
            return Err(bad(format!("[evaluation] train_fractions: {f} is not in (0, 1)")));
        }
        let fractions = &file.evaluation.train_fractions;
        if let Some(twice) =
            fractions.iter().enumerate().find_map(|(i, f)| fractions[..i].contains(f).then_some(f))
        {
            return Err(bad(format!("[evaluation] train_fractions names {twice} twice")));
        }
        file.cell.validate().map_err(bad)?;
        file.target.validate().map_err(bad)?;
        file.render.validate().map_err(bad)?;
        file.drives.validate().map_err(bad)?;
        file.logger.validate().map_err(bad)?;
        let c = &file.camera;
        c.validate_placement().map_err(bad)?;
        let replay = match &file.toolpath.replay {
            Some(f) => {
                let cut = ProcessSpec::of(file.process).replay_cut();
                let replay = ReplayedPath::load(&dir.join(f), &cut)
                    .map_err(|e| bad(format!("[toolpath] replay: {e}")))?;
                if file.duration_s > replay.duration_secs() + crate::process::replay::END_TOLERANCE_S {
                    return Err(bad(format!(
                        "duration_s = {} is longer than the replayed path ({:.1} s)",
                        file.duration_s,
                        replay.duration_secs()
                    )));
                }
                Some(Arc::new(replay))
            }
            None => None,
        };
        Ok(Self { file, path: path.to_path_buf(), camera, target, replay })
    }

    /// The whole file this scenario resolves to: every section and field written out with its value (the
    /// camera's intrinsics inline, paths absolute), so that the file runs the same as the scenario from any
    /// folder. The cell's layout stays unset where the scenario leaves it to `Cell::default` (its defaults
    /// are exact there, not round numbers in mm and degrees).
    pub fn resolved_file(&self) -> ScenarioFile {
        let mut file = self.file.clone();
        let dir = self.path.parent().unwrap_or(Path::new("."));
        file.camera.file = None;
        file.camera.intrinsics = Some(CameraFile::from(&self.camera));
        if file.camera.position_mm.is_none() {
            let (distance_mm, direction) = sections::default_camera_placement();
            file.camera.distance_mm = Some(file.camera.distance_mm.unwrap_or(distance_mm));
            file.camera.direction = Some(file.camera.direction.unwrap_or(direction));
        }
        file.target.file = file.target.file.map(|f| absolute(&dir.join(f)));
        file.toolpath.replay = file.toolpath.replay.map(|f| absolute(&dir.join(f)));
        file.target.quiet_zone_cells =
            Some(file.target.quiet_zone_cells.unwrap_or(BodyConfig::default().quiet_zone_cells));
        file
    }

    /// The resolved file as TOML text (see [`resolved_file`](Self::resolved_file)); with a shorter run's
    /// `duration_s` a comment says how to run it (the file's own duration stays: the camera is placed for
    /// the whole run, whatever part of it is machined).
    pub fn resolved_toml(&self, duration_s: Option<f64>) -> Result<String> {
        let file = self.resolved_file();
        let text = toml::to_string(&file)
            .map_err(|e| Error::config(format!("scenario {}", self.path.display()), e.to_string()))?;
        let shorter = duration_s.map_or_else(String::new, |d| {
            format!("# Run with --duration {d} to machine only the first {d} s, as asked.\n")
        });
        Ok(format!(
            "# {} resolved from {}: every field with its value (millpose run --print-config).\n\
             # [cell] fields left out take the default cell's layout.\n{shorter}{text}",
            file.name,
            self.path.display()
        ))
    }
}

/// `path` made absolute against the current folder (as it is, where that fails).
fn absolute(path: &Path) -> PathBuf {
    std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf())
}

/// Applies one `section.field=value` to a scenario's table. The value is read as TOML (a number, a boolean,
/// an array, a quoted string), else taken as a bare string; sections on the way are created where missing.
fn apply_override(table: &mut toml::Table, assignment: &str) -> std::result::Result<(), String> {
    let Some((key, raw)) = assignment.split_once('=') else {
        return Err("is not of the form section.field=value".to_string());
    };
    let (key, raw) = (key.trim(), raw.trim());
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty() || !p.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')) {
        return Err(format!(
            "{} is not a dotted path of field names (like errors.camera_to_base_mm)",
            millpose_core::limits::shown(key)
        ));
    }
    let value = match toml::from_str::<toml::Table>(&format!("v = {raw}")) {
        Ok(mut t) => t.remove("v").unwrap_or_else(|| toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.to_string()),
    };
    let (last, sections) = parts.split_last().ok_or("names no field")?;
    let mut here = table;
    for (k, section) in sections.iter().enumerate() {
        let entry = here.entry(section.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        here = entry
            .as_table_mut()
            .ok_or_else(|| format!("{} is a value, not a section", parts[..=k].join(".")))?;
    }
    here.insert(last.to_string(), value);
    Ok(())
}
