//! The paper's public dataset layout: per process three MATLAB MAT-files, each one N x 6 float64 matrix
//! named like the file (`Camera_LM_Milling_1.mat` holds `Camera_LM_Milling_1`).
//!
//! Poses are `[Tx Ty Tz (mm), roll pitch yaw (deg)]`, torques `tau1..tau6 (N m)`; rows of the three files
//! line up one to one at 10 Hz. The loader converts to SI once ([`XyzRpy::from_dataset_row`]); the writer
//! converts back, so recordings of the twin can be read by the same code.

mod mat;

use std::path::{Path, PathBuf};

use crate::pose::XyzRpy;
use crate::recording::{DATASET_SAMPLE_PERIOD_SECS, Recording, Sample};
use crate::{Error, Result};

pub use mat::{decode_n_by_6, read_n_by_6, write_matrix, write_n_by_6};

crate::named_enum! {
    /// The paper's six processes, with the file suffix each uses.
    pub enum Process ("process") {
        /// NAS 979 milling, first pass (suffix `1`).
        Milling1 = "milling-1",
        /// NAS 979 milling, second pass (suffix `2`).
        Milling2 = "milling-2",
        /// Helical hole milling (suffix `3`).
        HoleMilling = "hole-milling",
        /// Free-form milling with the tool rolling (suffix `Roll`).
        MillingRoll = "milling-roll",
        /// Free-form milling with the tool yawing (suffix `Yaw`).
        MillingYaw = "milling-yaw",
        /// Free-form milling with the tool pitching (suffix `Pitch`).
        MillingPitch = "milling-pitch",
    }
}

impl Process {
    /// The file suffix (`Camera_LM_Milling_<suffix>.mat`).
    pub fn suffix(self) -> &'static str {
        match self {
            Process::Milling1 => "1",
            Process::Milling2 => "2",
            Process::HoleMilling => "3",
            Process::MillingRoll => "Roll",
            Process::MillingYaw => "Yaw",
            Process::MillingPitch => "Pitch",
        }
    }

    /// Whether the tool orientation changes during the process (the paper sizes its LSTM by this).
    pub fn orientation_varies(self) -> bool {
        matches!(self, Process::MillingRoll | Process::MillingYaw | Process::MillingPitch)
    }

    /// The process with this name.
    pub fn from_name(name: &str) -> Result<Self> {
        name.parse().map_err(|_| Error::UnknownProcess {
            name: name.to_string(),
            known: Self::NAMES.iter().map(|n| n.to_string()).collect(),
        })
    }
}

/// The three file kinds of the layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FileKind {
    /// `Camera_LM`: pose from the camera.
    CameraLm,
    /// `Ground_Truth`: pose from the laser tracker.
    GroundTruth,
    /// `Torques`: joint torques.
    Torques,
}

impl FileKind {
    fn prefix(self) -> &'static str {
        match self {
            FileKind::CameraLm => "Camera_LM",
            FileKind::GroundTruth => "Ground_Truth",
            FileKind::Torques => "Torques",
        }
    }

    /// The variable name for a suffix (also the file stem).
    pub fn variable(self, suffix: &str) -> String {
        format!("{}_Milling_{suffix}", self.prefix())
    }

    /// The file path in `dir` for a suffix.
    pub fn path(self, dir: &Path, suffix: &str) -> PathBuf {
        dir.join(format!("{}.mat", self.variable(suffix)))
    }
}

/// Loads one process of the dataset from `dir`.
pub fn load_process(dir: &Path, process: Process) -> Result<Recording> {
    load_suffix(dir, process.suffix(), process.name())
}

/// Loads the three files with `suffix` from `dir` into a recording called `name`.
pub fn load_suffix(dir: &Path, suffix: &str, name: &str) -> Result<Recording> {
    let lm_path = FileKind::CameraLm.path(dir, suffix);
    let truth_path = FileKind::GroundTruth.path(dir, suffix);
    let torque_path = FileKind::Torques.path(dir, suffix);
    let lm = read_n_by_6(&lm_path, &FileKind::CameraLm.variable(suffix))?;
    let truth = read_n_by_6(&truth_path, &FileKind::GroundTruth.variable(suffix))?;
    let torques = read_n_by_6(&torque_path, &FileKind::Torques.variable(suffix))?;
    check_plausible(&lm_path, &lm, POSE_BOUNDS)?;
    check_plausible(&truth_path, &truth, POSE_BOUNDS)?;
    check_plausible(&torque_path, &torques, [MAX_TORQUE_NM; 6])?;
    if lm.len() != truth.len() || lm.len() != torques.len() {
        return Err(Error::RowCountMismatch {
            process: name.to_string(),
            lm_path,
            lm_rows: lm.len(),
            truth_path,
            truth_rows: truth.len(),
            torque_path,
            torque_rows: torques.len(),
        });
    }
    let samples = lm
        .iter()
        .zip(&truth)
        .zip(&torques)
        .map(|((lm, truth), torques)| Sample {
            camera_lm: XyzRpy::from_dataset_row(lm),
            truth: XyzRpy::from_dataset_row(truth),
            torques_nm: *torques,
        })
        .collect();
    Ok(Recording { name: name.to_string(), sample_period_secs: DATASET_SAMPLE_PERIOD_SECS, samples })
}

/// Reads one torque file of the layout (variable named as the file, `Torques_Milling_<suffix>`), checked like
/// [`load_suffix`] checks it.
pub fn load_torques(path: &Path) -> Result<Vec<[f64; 6]>> {
    let rows = read_rows(path)?;
    check_plausible(path, &rows, [MAX_TORQUE_NM; 6])?;
    Ok(rows)
}

/// Reads one pose file of the layout (`Camera_LM_*` or `Ground_Truth_*`, variable named as the file), checked
/// like [`load_suffix`] checks it.
pub fn load_poses(path: &Path) -> Result<Vec<[f64; 6]>> {
    let rows = read_rows(path)?;
    check_plausible(path, &rows, POSE_BOUNDS)?;
    Ok(rows)
}

/// The rows of one file of the layout exactly as stored (variable named as the file), unchecked.
pub fn read_rows(path: &Path) -> Result<Vec<[f64; 6]>> {
    let variable = path.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
    read_n_by_6(path, variable)
}

/// Largest position a pose file may hold, mm (a robot cell is a few metres across).
const MAX_POSITION_MM: f64 = 1.0e5;
/// Largest angle a pose file may hold, degrees (angles unwrapped over a long run stay far below).
const MAX_ANGLE_DEG: f64 = 1.0e5;
/// Largest joint torque a torque file may hold, N m (a KR240's largest is about 10^4).
const MAX_TORQUE_NM: f64 = 1.0e6;
/// Per column of a pose file, the largest magnitude it may hold.
const POSE_BOUNDS: [f64; 6] =
    [MAX_POSITION_MM, MAX_POSITION_MM, MAX_POSITION_MM, MAX_ANGLE_DEG, MAX_ANGLE_DEG, MAX_ANGLE_DEG];

/// Refuses a file whose values cannot be a recording: one beyond its column's bound, or nothing but zeros
/// (a placeholder, not a measurement).
fn check_plausible(path: &Path, rows: &[[f64; 6]], bounds: [f64; 6]) -> Result<()> {
    for (r, row) in rows.iter().enumerate() {
        for (c, (value, bound)) in row.iter().zip(&bounds).enumerate() {
            if !value.is_finite() {
                return Err(Error::config(
                    path.display().to_string(),
                    format!(
                        "{value} at row {}, column {}: every value must be a finite number",
                        r + 1,
                        c + 1
                    ),
                ));
            }
            if value.abs() > *bound {
                return Err(Error::config(
                    path.display().to_string(),
                    format!(
                        "{value} at row {}, column {} is beyond {bound}: not a recording in mm, deg and N m",
                        r + 1,
                        c + 1
                    ),
                ));
            }
        }
    }
    if !rows.is_empty() && rows.iter().flatten().all(|v| *v == 0.0) {
        return Err(Error::config(
            path.display().to_string(),
            format!("all {} rows are zero: not a recording", rows.len()),
        ));
    }
    Ok(())
}

/// Writes a recording as the three files of the layout with `suffix` into `dir` (created if missing).
pub fn write_suffix(dir: &Path, suffix: &str, recording: &Recording) -> Result<[PathBuf; 3]> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let lm: Vec<[f64; 6]> = recording.samples.iter().map(|s| s.camera_lm.to_dataset_row()).collect();
    let truth: Vec<[f64; 6]> = recording.samples.iter().map(|s| s.truth.to_dataset_row()).collect();
    let torques: Vec<[f64; 6]> = recording.samples.iter().map(|s| s.torques_nm).collect();
    let kinds = [FileKind::CameraLm, FileKind::GroundTruth, FileKind::Torques];
    let paths = kinds.map(|kind| kind.path(dir, suffix));
    for ((kind, path), rows) in kinds.iter().zip(&paths).zip([&lm, &truth, &torques]) {
        write_n_by_6(path, &kind.variable(suffix), rows)?;
    }
    Ok(paths)
}
