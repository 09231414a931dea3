//! The files millpose writes and another command or a user reads: each is one serde type here, used by
//! the writer and by every reader (the commands, the tests, users' programs through the crate), and
//! versioned by its `format` field (`"millpose-<what>/<version>"`; a file without one is from before the
//! field existed, and reads as version 1). Field names never change: users' scripts read them.
//!
//! | file | type | written by | read by |
//! |---|---|---|---|
//! | `truth.json` | [`truth::TruthFile`] | `render`, `run` (calibration) | tests, `refine-target`, `../shared/checks` |
//! | `recording.json` | [`posed_images::PosedImages`] | `run` (calibration) | `refine-target` |
//! | `detect --json` | [`detections::DetectionsFile`] | `detect` | `refine-target --detections` |
//! | `pose --json` | [`detections::PosesFile`] | `pose` | scripts, `../shared/checks` |
//! | `report.json`, `run --json`, `evaluate --json` | [`report::ReportDocument`] | `run`, `evaluate` | tests, checks |
//! | `run --json` of a calibration | [`run::CalibrationRunDocument`] | `run` | scripts |
//! | `refine-target --json` | [`refine::RefineDocument`] | `refine-target` | scripts |
//! | `render --json` | [`truth::RenderSummary`] | `render` | scripts |
//! | `fidelity --json` | [`fidelity::FidelityDocument`] | `fidelity` | scripts, tests |
//! | `plan.jsonl`, `sweep plan` | [`sweep::SweepJob`] lines | `sweep plan`, `sweep run` | `sweep run-one`, `scripts/sweep_ray.py` |
//! | `job.json` of a sweep job | [`sweep::JobRecord`] | `sweep run-one`, `sweep run` | `sweep collect` |
//!
//! Poses in files are [`pose_mm::PoseMm`]: a rotation matrix by rows and a translation in mm.

pub mod calibration;
pub mod detections;
pub mod fidelity;
pub mod mcap_recording;
pub mod pose_mm;
pub mod posed_images;
pub mod refine;
pub mod report;
pub mod run;
pub mod sweep;
pub mod truth;

use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::{Error, Result};

pub use pose_mm::PoseMm;

/// The fields a file of the twin's frames starts with: its format, what made it, the scenario.
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct Header {
    /// `"millpose-<what>/<version>"` (`None`: from before the field existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<String>,
    /// What made it.
    #[serde(default)]
    pub kind: String,
    /// The scenario's name.
    #[serde(default)]
    pub scenario: String,
}

impl Header {
    /// A header of `format`, made by `kind` for `scenario`.
    pub fn new(format: &str, kind: &str, scenario: &str) -> Self {
        Self { format: format_tag(format), kind: kind.to_string(), scenario: scenario.to_string() }
    }
}

/// Whether a file of format `found` (`None`: from before the field existed) can be read as `expected`.
pub fn check_format(found: Option<&str>, expected: &str) -> std::result::Result<(), String> {
    match found {
        None => Ok(()),
        Some(f) if f == expected => Ok(()),
        Some(f) => {
            Err(format!("its format is {}; this millpose reads `{expected}`", crate::limits::shown(f)))
        }
    }
}

/// The `format` field a writer puts in a file of format `name`.
pub fn format_tag(name: &str) -> Option<String> {
    Some(name.to_string())
}

/// Reads a JSON file of type `T` (at most [`MAX_JSON_FILE_BYTES`](crate::limits::MAX_JSON_FILE_BYTES)),
/// naming the file in errors.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let bytes = crate::limits::read_capped(path, crate::limits::MAX_JSON_FILE_BYTES)?;
    serde_json::from_slice(&bytes)
        .map_err(|e| Error::config(path.display().to_string(), crate::limits::capped(&e.to_string())))
}

/// Writes `value` as pretty-printed JSON.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    let text = to_json(value)?;
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

/// `value` as pretty-printed JSON text.
pub fn to_json(value: &impl Serialize) -> Result<String> {
    serde_json::to_string_pretty(value).map_err(|e| Error::config("JSON", e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_of_other_versions_are_refused_and_missing_ones_read() {
        assert!(check_format(None, "millpose-truth/1").is_ok());
        assert!(check_format(Some("millpose-truth/1"), "millpose-truth/1").is_ok());
        let error = check_format(Some("millpose-truth/2"), "millpose-truth/1").unwrap_err();
        assert!(error.contains("millpose-truth/2"), "{error}");
    }
}
