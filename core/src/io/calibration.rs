//! `calibration.toml`: the calibrated cell in one file, what `record` and `track` take with
//! `--calibration` and what `run` and `refine-target` write for users to edit.
//!
//! ```toml
//! format = "millpose-calibration/1"
//! target = "target.toml"          # a path (relative to this file), or a [target] table inline
//!
//! [camera]                        # camera.toml's fields
//! width = 640
//! # ...
//!
//! [fb_from_camera]                # camera to fixed base (hand-eye calibration)
//! rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
//! translation_mm = [0.0, 0.0, 0.0]
//!
//! [target_from_tool]              # the reported tool frame in the target's
//! rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
//! translation_mm = [0.0, 0.0, 0.0]
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::PoseMm;
use crate::camera::Camera;
use crate::camera::CameraFile;
use crate::pipeline::Calibration;
use crate::target::Target;
use crate::{Error, Result};

/// The `format` of the files this version reads and writes.
pub const CALIBRATION_FORMAT: &str = "millpose-calibration/1";

/// The target: a file beside the calibration, or inline.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum TargetEntry {
    /// A `target.toml`, relative to the calibration file.
    Path(String),
    /// A `target.toml`'s contents.
    Inline(toml::Table),
}

/// The file's layout.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationFile {
    /// `millpose-calibration/1`.
    pub format: String,
    /// The target.
    pub target: TargetEntry,
    /// The camera's intrinsics.
    pub camera: CameraFile,
    /// Camera to fixed base.
    pub fb_from_camera: PoseMm,
    /// The reported tool frame in the target's.
    pub target_from_tool: PoseMm,
}

fn bad(path: &Path, reason: impl Into<String>) -> Error {
    Error::config(format!("calibration {}", path.display()), reason)
}

/// Reads and checks a `calibration.toml`.
pub fn load(path: &Path) -> Result<Calibration> {
    Ok(load_with_text(path)?.0)
}

/// [`load`], with the file's text (which a recording keeps, so that its readers parse the same bits: a
/// pose written and read back is not always the same to the last bit).
///
/// A target named by path is put inline in the text returned (the rest as the file says it, values
/// unchanged), so that the text stands on its own wherever it is read.
pub fn load_with_text(path: &Path) -> Result<(Calibration, String)> {
    let text = crate::limits::read_text_capped(path, crate::limits::MAX_TEXT_FILE_BYTES)?;
    let calibration =
        parse(&text, path.parent().unwrap_or(Path::new("."))).map_err(|reason| bad(path, reason))?;
    let mut table: toml::Table = toml::from_str(&text).map_err(|e| bad(path, e.to_string()))?;
    if matches!(table.get("target"), Some(toml::Value::String(_))) {
        let target: toml::Table =
            toml::from_str(&calibration.target.to_toml()).map_err(|e| bad(path, e.to_string()))?;
        table.insert("target".to_string(), toml::Value::Table(target));
        let text = toml::to_string(&table).map_err(|e| bad(path, e.to_string()))?;
        let inline = parse(&text, Path::new(".")).map_err(|reason| bad(path, reason))?;
        return Ok((inline, text));
    }
    Ok((calibration, text))
}

/// Parses a calibration's text; a target path is taken relative to `dir`.
pub fn parse(text: &str, dir: &Path) -> std::result::Result<Calibration, String> {
    let file: CalibrationFile = toml::from_str(text)
        .map_err(|e| format!("not a calibration.toml: {}", crate::limits::toml_error(&e, text)))?;
    if file.format != CALIBRATION_FORMAT {
        return Err(format!(
            "format {}, expected `{CALIBRATION_FORMAT}`",
            crate::limits::shown(&file.format)
        ));
    }
    let camera = Camera::from(&file.camera);
    camera.validate().map_err(|e| format!("[camera]: {e}"))?;
    let target = match &file.target {
        TargetEntry::Path(p) => Target::load(&dir.join(p)).map_err(|e| format!("target: {e}"))?,
        TargetEntry::Inline(table) => {
            let text = toml::to_string(table).map_err(|e| format!("[target]: {e}"))?;
            Target::parse(&text).map_err(|e| format!("[target]: {e}"))?
        }
    };
    let pose = |name: &str, p: &PoseMm| p.to_isometry().map_err(|e| format!("[{name}]: {e}"));
    Ok(Calibration {
        camera,
        target,
        fb_from_camera: pose("fb_from_camera", &file.fb_from_camera)?,
        target_from_tool: pose("target_from_tool", &file.target_from_tool)?,
    })
}

/// The text of a `calibration.toml` with the target inline (a file that stands on its own).
pub fn to_toml(calibration: &Calibration) -> Result<String> {
    let target: toml::Table = toml::from_str(&calibration.target.to_toml())
        .map_err(|e| Error::config("calibration target", e.to_string()))?;
    let file = CalibrationFile {
        format: CALIBRATION_FORMAT.to_string(),
        target: TargetEntry::Inline(target),
        camera: CameraFile::from(&calibration.camera),
        fb_from_camera: PoseMm::of(&calibration.fb_from_camera),
        target_from_tool: PoseMm::of(&calibration.target_from_tool),
    };
    let body = toml::to_string(&file).map_err(|e| Error::config("calibration", e.to_string()))?;
    Ok(format!(
        "# millpose calibration: the camera's intrinsics, the target's markers, the hand-eye pose fb_from_camera\n\
         # and target_from_tool (rotation by rows, translation in mm). `record` and `track` read it\n\
         # (--calibration); edit it freely. `target` may instead name a target.toml beside this file.\n{body}"
    ))
}

/// Writes `calibration` to `path`.
pub fn save(calibration: &Calibration, path: &Path) -> Result<()> {
    std::fs::write(path, to_toml(calibration)?).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Vector3};

    fn calibration() -> Calibration {
        Calibration {
            camera: Camera::from(&CameraFile {
                width: 640,
                height: 480,
                fx: 1100.0,
                fy: 1100.0,
                cx: 319.5,
                cy: 239.5,
                skew: 0.0,
                distortion: [0.01, 0.0, 0.0, 0.0, 0.0],
            }),
            target: crate::target::five_face::FiveFaceConfig::default().build(),
            fb_from_camera: Isometry3::new(Vector3::new(2.0, -0.5, 1.2), Vector3::new(0.1, 2.0, -0.3)),
            target_from_tool: Isometry3::new(Vector3::new(0.0, 0.01, 0.2), Vector3::new(3.1, 0.0, 0.0)),
        }
    }

    #[test]
    fn round_trips_and_refuses_what_is_wrong() {
        let c = calibration();
        let text = to_toml(&c).unwrap();
        let back = parse(&text, Path::new(".")).unwrap();
        assert_eq!(back.camera, c.camera);
        assert_eq!(back.target.markers.len(), c.target.markers.len());
        assert!(
            (back.fb_from_camera.translation.vector - c.fb_from_camera.translation.vector).norm() < 1e-12
        );
        assert!(back.target_from_tool.rotation.angle_to(&c.target_from_tool.rotation) < 1e-12);
        let e = parse(&text.replace("millpose-calibration/1", "millpose-calibration/9"), Path::new("."));
        assert!(e.unwrap_err().contains("expected `millpose-calibration/1`"));
        let e = parse(&text.replace("fx = 1100.0", "fx = -3.0"), Path::new(".")).unwrap_err();
        assert!(e.contains("[camera]"), "{e}");
        let e = parse("format = \"millpose-calibration/1\"\ntarget = \"nowhere.toml\"\n", Path::new("."));
        assert!(e.is_err());
    }
}
