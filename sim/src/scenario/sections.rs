//! The sections of a scenario file, each with the defaults of the paper's cell.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use millpose_core::camera::CameraFile;
use millpose_core::correct::MethodName;
use millpose_core::eval::PAPER_TRAIN_FRACTIONS;

use crate::render::gpu::RenderSettings;

mod errors;
pub use errors::ErrorsSection;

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
    pub(super) fn validate(&self) -> Result<(), String> {
        if !(self.amplitude_deg.is_finite() && (0.0..=90.0).contains(&self.amplitude_deg)) {
            return Err(format!("calibration.amplitude_deg = {} is outside [0, 90]", self.amplitude_deg));
        }
        if self.headings_deg.is_empty() || !self.headings_deg.iter().all(|h| h.is_finite()) {
            return Err("calibration.headings_deg needs at least one finite angle".to_string());
        }
        Ok(())
    }
}

/// `[cell]`: where things are; every field defaults to the cell of [`Cell::default`](crate::cell::Cell).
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
    /// The target's origin in the flange frame with the spindle upright (before its tilt), mm.
    pub target_on_flange_mm: Option<[f64; 3]>,
    /// The target's orientation on the flange with the spindle upright (roll, pitch, yaw about x, y, z),
    /// degrees.
    pub target_on_flange_rpy_deg: Option<[f64; 3]>,
    /// The tool tip's distance from the flange along the spindle's axis, mm.
    pub tool_length_mm: Option<f64>,
    /// The spindle mount's tilt from A6 about the flange's y axis, degrees in [-90, 90]: it turns the whole
    /// end effector (tool, probe, target, payload) on the flange.
    pub spindle_tilt_deg: Option<f64>,
    /// The robot program's wrist configuration: true puts A5 below 0 (KUKA's Status bit 2).
    pub a5_negative: Option<bool>,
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

/// `[drives]`: what the joint drives report as torque. A KUKA drive's torque comes from its motor current,
/// so it holds, beside the gearbox's output torque (what moves the link), the friction of the motor and the
/// gear train, which the servo overcomes: Coulomb friction, whose sign follows the joint's direction of
/// motion (`tanh(qd / friction_transition_rad_s)`, a smooth sign), and viscous friction. It changes what
/// the drives report, not how the arm moves (the servo holds the motor where the controller puts it).
///
/// The default Coulomb friction is sized from the public dataset: each real torque has two modes, one per
/// direction of its joint's motion along the replayed path, and half the distance between their medians
/// (`sim/tests/replay_posture.rs`) is 306, 642, 301, 137, 203, 77 N m on milling-1 (milling-2: 324, 634,
/// 295, 137, 206, 75). A2's and A3's are larger where the path reverses them all the time: 947 and 599 on
/// hole-milling's helices, 991 and 715 on milling-roll's roll (hole-milling's A3 falls from about 780 to
/// 540 over its 761 s, as a gearbox warming does; milling-roll's holds about 710 over 4 600 s). One cell
/// cannot give both, so A2 and A3 take the four recordings' mean, 800 and 480, which puts each recording's
/// torque spread in its band (milling-roll's tau3 was out at 330: 325 N m against 740); the other joints
/// agree between the recordings and keep milling-1's.
///
/// The wrist's drive trains add viscous friction, sized on milling-roll: a least-squares fit of each real
/// torque to a constant, the smooth sign of the replayed joint's rate and the rate itself gave 231 N m s /
/// rad on A4 and 432 on A6 in size while the spindle was upright, where the replayed tool turns A4 and A6
/// at 12.3 and 10.5 deg/s (their signs come out reversed with the Coulomb terms', as A1's do: see the
/// replay's placement; explaining 90 % and 95 % of their variance, against 87 % and 85 % with the sign
/// alone). The spindle's tilt from A6 ([`crate::cell::SPINDLE_TILT_DEG`]) makes the wrist turn them at 18.5
/// and 15.0 deg/s for the same roll of the tool, so the same torques need 154 and 301 (the coefficients
/// scaled by the rates). Elsewhere the wrist turns them at 0.74 deg/s at most on average (milling-1's A6),
/// where this adds under 4 N m.
/// The arm's joints show none that agrees between the recordings.
///
/// A2's counterbalance carries most of the arm's weight moment about A2: the real tau2's mean is -98, -109,
/// -99 and -323 N m on milling-1, milling-2, hole-milling and milling-roll, where the model's gravity torque
/// along the replayed paths averages -2 508, -2 352, -2 311 and -2 658 N m (shares 0.96, 0.95, 0.96, 0.88),
/// and the real tau2 does not follow the gravity torque's changes along a path (its least-squares gain on
/// them, beside the friction's modes, is -0.1 and -0.3 on milling-1 and milling-2, where that torque's
/// standard deviation is 490 and 520 N m).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DrivesSection {
    /// Coulomb friction of each joint's drive train at the joint, N m (0: none).
    pub coulomb_friction_nm: [f64; 6],
    /// Viscous friction, N m s / rad.
    pub viscous_friction_nm_s_per_rad: [f64; 6],
    /// The joint rate over which the Coulomb friction changes sign, rad/s (the gear ratios of about 150-250
    /// put it at a motor's 0.02 rad/s).
    pub friction_transition_rad_s: f64,
    /// Standard deviation of the reported torques' noise per joint, N m.
    pub torque_noise_nm: [f64; 6],
    /// Share of A2's gravity torque its counterbalance carries, in [0, 1] (0: none).
    pub counterbalance_share: f64,
}

impl Default for DrivesSection {
    fn default() -> Self {
        // The controller's own defaults, but for the friction and the counterbalance sized from the dataset.
        let drives = crate::robot::controller::ControllerConfig::default();
        Self {
            coulomb_friction_nm: [290.0, 800.0, 480.0, 130.0, 200.0, 80.0],
            viscous_friction_nm_s_per_rad: [0.0, 0.0, 0.0, 154.0, 0.0, 301.0],
            friction_transition_rad_s: drives.friction_transition_rad_s,
            torque_noise_nm: drives.torque_noise_nm,
            counterbalance_share: 0.95,
        }
    }
}

impl DrivesSection {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), String> {
        let fields = [
            ("coulomb_friction_nm", &self.coulomb_friction_nm),
            ("viscous_friction_nm_s_per_rad", &self.viscous_friction_nm_s_per_rad),
            ("torque_noise_nm", &self.torque_noise_nm),
        ];
        for (name, values) in fields {
            if let Some(v) = values.iter().find(|v| !(v.is_finite() && **v >= 0.0 && **v <= 1e5)) {
                return Err(format!("[drives] {name}: {v} is not in [0, 100000]"));
            }
        }
        let t = self.friction_transition_rad_s;
        if !(t.is_finite() && t > 0.0 && t <= 1.0) {
            return Err(format!("[drives] friction_transition_rad_s = {t} is not in (0, 1]"));
        }
        let share = self.counterbalance_share;
        if !(0.0..=1.0).contains(&share) {
            return Err(format!("[drives] counterbalance_share = {share} is not in [0, 1]"));
        }
        Ok(())
    }
}

/// `[logger]`: the data logger that wrote a recording's rows, where the data shows it is not the 10 Hz it
/// is said to be (a recording's property, like its sync offset). The logger's loop takes, each time round,
/// the latest value of every stream: the camera's latest pose, and the tracker's and the controller's
/// latest values, which reach it `held_rate_hz` times a second (sample and hold). A loop slower than the
/// devices' updates makes a row step one update or two (never more while it is under twice as slow): on
/// milling-1's steady contours about 29 % of the updates are skipped (steps of 1.99 and 3.98 mm at the 19.9
/// mm/s feed), so its loop ran at 7.07 Hz; milling-2 about 21 % (7.86 Hz), hole-milling 28 % (7.19 Hz). The rows
/// are written as the dataset's, said to be 10 Hz (`sample_rate_hz`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoggerSection {
    /// How often the logger's loop takes a row, Hz (default: `sample_rate_hz`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
    /// How often the tracker's and the controller's values reach the logger, Hz (default: with every
    /// machining sample, 100 Hz).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub held_rate_hz: Option<f64>,
}

impl LoggerSection {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), String> {
        for (name, value) in [("rate_hz", self.rate_hz), ("held_rate_hz", self.held_rate_hz)] {
            if let Some(v) = value
                && !(v.is_finite() && v > 0.0 && v <= 100.0)
            {
                return Err(format!("[logger] {name} = {v} is not in (0, 100]"));
            }
        }
        Ok(())
    }
}

/// `[toolpath]`: what the robot follows. Left out, the process's programmed toolpath
/// ([`crate::process::paths`]); with `replay`, a real recording's ground truth (see
/// [`crate::process::replay`] for how its rows are timed, smoothed and placed into the cell).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ToolpathSection {
    /// A `Ground_Truth_Milling_*.mat` of the public dataset's layout, relative to the scenario file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay: Option<PathBuf>,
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
    /// Automatic placement: direction from the target towards the camera in FB (default [1, 0.3, 0.4]).
    pub direction: Option<[f64; 3]>,
}

/// The automatic placement of the camera: its distance from the centre of the target's travel (mm) and the
/// direction from there towards it (FB): 1.5 m away along the robot's reach (+x), 17 deg towards +y and
/// 21 deg above the part. Sized from the real cell's error, which points there: the position error's
/// principal axis lies 17-40 deg from +x towards +y on all four public recordings (a depth error along the
/// camera's line of sight), its rotation error turns about the horizontal axis across it (docs/fidelity.md,
/// sessions 9 and 11).
pub fn default_camera_placement() -> (f64, [f64; 3]) {
    (1500.0, [1.0, 0.3, 0.4])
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

/// Jittered passes of a scenario's frames: enough for the edges of moving frames, whose exposure samples
/// the passes also spread over (a still frame, as in a calibration motion, wants more: up to 32).
pub const SCENARIO_RENDER_PASSES: u32 = 4;

impl Default for RenderSection {
    fn default() -> Self {
        let r = RenderSettings::default();
        Self {
            passes: SCENARIO_RENDER_PASSES,
            ambient: r.ambient,
            exposure_gain: r.exposure_gain,
            face_gain_spread: 0.08,
            background: 0.25,
        }
    }
}

/// `value` is finite and within `bound` of zero.
fn within(value: f64, bound: f64) -> bool {
    value.is_finite() && value.abs() <= bound
}

/// Largest distance from the cell's origin a placement may name, mm (a cell is a few metres across).
const MAX_PLACEMENT_MM: f64 = 100_000.0;

impl CellSection {
    /// Checks every value given: finite positions within 100 m of the origin, finite angles, a tool of 0 to
    /// 2000 mm.
    pub(super) fn validate(&self) -> Result<(), String> {
        let positions = [
            ("base_mm", self.base_mm),
            ("tracker_mm", self.tracker_mm),
            ("target_on_flange_mm", self.target_on_flange_mm),
        ];
        for (name, value) in positions {
            if let Some(v) = value
                && !v.iter().all(|x| within(*x, MAX_PLACEMENT_MM))
            {
                return Err(format!("[cell] {name} = {v:?} must be finite and within {MAX_PLACEMENT_MM} mm"));
            }
        }
        let angles = [("base_yaw_deg", self.base_yaw_deg), ("tracker_yaw_deg", self.tracker_yaw_deg)];
        for (name, value) in angles {
            if let Some(a) = value
                && !within(a, 360.0)
            {
                return Err(format!("[cell] {name} = {a} must be in [-360, 360]"));
            }
        }
        if let Some(rpy) = self.target_on_flange_rpy_deg
            && !rpy.iter().all(|a| within(*a, 360.0))
        {
            return Err(format!("[cell] target_on_flange_rpy_deg = {rpy:?} must each be in [-360, 360]"));
        }
        if let Some(l) = self.tool_length_mm
            && !(l.is_finite() && (0.0..=2000.0).contains(&l))
        {
            return Err(format!("[cell] tool_length_mm = {l} is not in [0, 2000]"));
        }
        if let Some(t) = self.spindle_tilt_deg
            && !within(t, 90.0)
        {
            return Err(format!("[cell] spindle_tilt_deg = {t} is not in [-90, 90]"));
        }
        Ok(())
    }
}

impl CameraSection {
    /// Checks the placement: either explicit (both points, finite, apart) or automatic (a positive distance,
    /// a finite direction), not both.
    pub(super) fn validate_placement(&self) -> Result<(), String> {
        if self.position_mm.is_some() != self.look_at_mm.is_some() {
            return Err("[camera] needs both position_mm and look_at_mm (or neither)".into());
        }
        if self.position_mm.is_some() && (self.distance_mm.is_some() || self.direction.is_some()) {
            return Err("[camera] takes either position_mm/look_at_mm or distance_mm/direction".into());
        }
        for (name, point) in [
            ("position_mm", self.position_mm),
            ("look_at_mm", self.look_at_mm),
            ("direction", self.direction),
        ] {
            if let Some(p) = point
                && !p.iter().all(|x| within(*x, MAX_PLACEMENT_MM))
            {
                return Err(format!("[camera] {name} = {p:?} must be finite and within {MAX_PLACEMENT_MM}"));
            }
        }
        if let Some(d) = self.distance_mm
            && !(d.is_finite() && d > 0.0 && d <= MAX_PLACEMENT_MM)
        {
            return Err(format!("[camera] distance_mm = {d} is not in (0, {MAX_PLACEMENT_MM}]"));
        }
        Ok(())
    }
}

impl TargetSection {
    /// Checks the quiet zone: 0 to 10 cells.
    pub(super) fn validate(&self) -> Result<(), String> {
        if let Some(q) = self.quiet_zone_cells
            && !(q.is_finite() && (0.0..=10.0).contains(&q))
        {
            return Err(format!("[target] quiet_zone_cells = {q} is not in [0, 10]"));
        }
        Ok(())
    }
}

impl RenderSection {
    /// Checks the lighting (the renderer checks the passes, ambient and exposure gain when it starts).
    pub(super) fn validate(&self) -> Result<(), String> {
        if !(self.background.is_finite() && (0.0..=10.0).contains(&self.background)) {
            return Err(format!("[render] background = {} is not in [0, 10]", self.background));
        }
        if !(self.face_gain_spread.is_finite() && (0.0..0.5).contains(&self.face_gain_spread)) {
            return Err(format!("[render] face_gain_spread = {} is not in [0, 0.5)", self.face_gain_spread));
        }
        Ok(())
    }
}
