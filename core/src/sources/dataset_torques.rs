//! `mat:PATH`: the public dataset's joint torques (`Torques_Milling_<n>.mat`) as a robot stream at the
//! dataset's 10 Hz, message `k` at `k / 10` s on both clocks. PATH is the file, or a folder that holds
//! exactly one torque file.

use std::path::{Path, PathBuf};

use super::{RobotState, RobotStream};
use crate::recording::DATASET_SAMPLE_PERIOD_SECS;
use crate::{Error, Result};

/// The dataset's torques replayed as a robot stream.
#[derive(Debug)]
pub struct DatasetTorques {
    rows: Vec<[f64; 6]>,
    next: usize,
}

impl DatasetTorques {
    /// Reads the torque file at `path` (or the one in the folder `path`); `name` is the URI.
    pub fn open(path: &Path, name: &str) -> Result<Self> {
        let file = torque_file(path).map_err(|reason| Error::source(name, reason))?;
        let rows = crate::dataset::load_torques(&file).map_err(|e| Error::source(name, e.to_string()))?;
        if rows.is_empty() {
            return Err(Error::source(name, format!("{} has no rows", file.display())));
        }
        Ok(Self { rows, next: 0 })
    }
}

/// The torque file `path` names.
fn torque_file(path: &Path) -> std::result::Result<PathBuf, String> {
    if !path.is_dir() {
        return if path.is_file() {
            Ok(path.to_path_buf())
        } else {
            Err(format!("{} does not exist", path.display()))
        };
    }
    let mut found: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| format!("cannot list {}: {e}", path.display()))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("Torques_") && n.ends_with(".mat"))
        })
        .collect();
    found.sort();
    match found.as_slice() {
        [one] => Ok(one.clone()),
        [] => Err(format!("{} holds no Torques_*.mat file", path.display())),
        many => Err(format!(
            "{} holds {} torque files ({}): name one, e.g. mat:{}",
            path.display(),
            many.len(),
            many.iter().filter_map(|p| p.file_name()?.to_str()).collect::<Vec<_>>().join(", "),
            many[0].display()
        )),
    }
}

impl RobotStream for DatasetTorques {
    fn next_state(&mut self) -> Result<Option<RobotState>> {
        let Some(row) = self.rows.get(self.next) else { return Ok(None) };
        let t = self.next as f64 * DATASET_SAMPLE_PERIOD_SECS;
        let state = RobotState {
            seq: self.next as u64,
            time_s: t,
            device_time_s: t,
            torques_nm: *row,
            joints_rad: None,
            flange_mm_deg: None,
        };
        self.next += 1;
        Ok(Some(state))
    }
}
