//! Scenario files (TOML): which process the robot machines and for how long, the camera (model, placement,
//! sensor defects), the target, the renderer and the seeds. Paths in a scenario are relative to its file.
//!
//! ```toml
//! name = "milling-1"
//! process = "milling-1"        # milling-1, milling-2, hole-milling, milling-roll, milling-yaw, milling-pitch
//! duration_s = 60.0
//! seed = 1
//!
//! [camera]
//! file = "../assets/camera_basler_640x480.toml"   # or inline: [camera.intrinsics] width, height, fx, ...
//! distance_mm = 1500.0          # from the centre of the target's travel (auto placement) ...
//! direction = [0.35, 1.0, 0.5]  # ... along this direction (FB, from the target towards the camera)
//! # position_mm = [...]; look_at_mm = [...]   (explicit placement instead)
//!
//! [target]
//! file = "../assets/five_face_target.toml"       # default: the paper's five-face target
//!
//! [render]
//! passes = 16                   # jittered passes: area samples per pixel
//!
//! [sensor]
//! frame_rate_hz = 10.0          # and every field of the sensor model (see `render::sensor`)
//! ```

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use millpose_core::camera::Camera;
use millpose_core::camera::CameraFile;
use millpose_core::dataset::Process;
use millpose_core::pose::MM_PER_M;
use millpose_core::target::Target;
use millpose_core::target::five_face::FiveFaceConfig;

use crate::machining::MachiningSample;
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
        if !(file.duration_s.is_finite() && file.duration_s > 0.0 && file.duration_s <= 3600.0) {
            return Err(bad(format!("duration_s = {} is not in (0, 3600]", file.duration_s)));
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
        let c = &file.camera;
        if c.position_mm.is_some() != c.look_at_mm.is_some() {
            return Err(bad("[camera] needs both position_mm and look_at_mm (or neither)".into()));
        }
        if c.position_mm.is_some() && (c.distance_mm.is_some() || c.direction.is_some()) {
            return Err(bad("[camera] takes either position_mm/look_at_mm or distance_mm/direction".into()));
        }
        Ok(Self { file, path: path.to_path_buf(), process, camera, target })
    }

    /// The camera's pose in FB: explicit, or looking at the centre of the target body's travel over
    /// `samples` from the configured direction and distance.
    pub fn fb_from_camera(&self, samples: &[MachiningSample]) -> Result<Isometry3<f64>> {
        let c = &self.file.camera;
        if let (Some(p), Some(l)) = (c.position_mm, c.look_at_mm) {
            let (p, l) = (Vector3::from(p) / MM_PER_M, Point3::from(Vector3::from(l) / MM_PER_M));
            let d = p - l.coords;
            return look_at(&l, &d, d.norm());
        }
        let centre_in_target = self.body_centre();
        let (mut lo, mut hi) = (Vector3::repeat(f64::INFINITY), Vector3::repeat(f64::NEG_INFINITY));
        for s in samples {
            let p = (s.fb_from_target * centre_in_target).coords;
            lo = lo.inf(&p);
            hi = hi.sup(&p);
        }
        if samples.is_empty() {
            return Err(Error::config("run", "no samples to place the camera by"));
        }
        let centre = Point3::from((lo + hi) / 2.0);
        let direction = Vector3::from(c.direction.unwrap_or([0.35, 1.0, 0.5]));
        look_at(&centre, &direction, c.distance_mm.unwrap_or(1500.0) / MM_PER_M)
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
