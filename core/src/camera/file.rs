//! Camera files: millpose's `camera.toml`, and OpenCV calibrations (cv::FileStorage YAML or JSON, also the
//! ROS camera_info YAML) with `camera_matrix` and `distortion_coefficients`, read unchanged.
//!
//! `camera.toml`:
//! ```toml
//! width = 640
//! height = 480
//! fx = 1100.0
//! fy = 1100.0
//! cx = 319.5
//! cy = 239.5
//! skew = 0.0
//! distortion = [0.0, 0.0, 0.0, 0.0, 0.0]   # k1, k2, p1, p2, k3
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{Camera, Distortion};
use crate::{Error, Result};

/// The `camera.toml` layout.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraFile {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (pixel centres at integers).
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Skew, pixels (0 if absent).
    #[serde(default)]
    pub skew: f64,
    /// `[k1, k2, p1, p2, k3]` (zeros if absent).
    #[serde(default)]
    pub distortion: [f64; 5],
}

impl From<&Camera> for CameraFile {
    fn from(c: &Camera) -> Self {
        Self {
            width: c.width,
            height: c.height,
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            skew: c.skew,
            distortion: c.distortion.to_array(),
        }
    }
}

impl From<&CameraFile> for Camera {
    fn from(f: &CameraFile) -> Self {
        Self {
            width: f.width,
            height: f.height,
            fx: f.fx,
            fy: f.fy,
            cx: f.cx,
            cy: f.cy,
            skew: f.skew,
            distortion: Distortion::from_array(f.distortion),
        }
    }
}

fn bad(path: &Path, reason: impl Into<String>) -> Error {
    Error::BadCameraFile { path: path.to_path_buf(), reason: reason.into() }
}

impl Camera {
    /// Reads a camera file: `camera.toml`, or an OpenCV calibration in YAML (`%YAML` header) or JSON.
    pub fn load(path: &Path) -> Result<Self> {
        let text = crate::limits::read_text_capped(path, crate::limits::MAX_TEXT_FILE_BYTES)?;
        let camera = Self::parse(&text).map_err(|reason| bad(path, reason))?;
        camera.validate().map_err(|reason| bad(path, reason))?;
        Ok(camera)
    }

    /// Parses the text of a camera file (any supported format).
    pub fn parse(text: &str) -> std::result::Result<Self, String> {
        let trimmed = text.trim_start();
        if trimmed.starts_with('{') {
            return parse_opencv_json(trimmed);
        }
        if trimmed.starts_with("%YAML") || trimmed.contains("camera_matrix") {
            return parse_opencv_yaml(text);
        }
        let file: CameraFile = toml::from_str(text)
            .map_err(|e| format!("not a camera.toml: {}", crate::limits::toml_error(&e, text)))?;
        Ok(Camera::from(&file))
    }

    /// Writes `camera.toml`.
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = toml::to_string(&CameraFile::from(self)).map_err(|e| bad(path, e.to_string()))?;
        let header = "# millpose camera: pinhole with skew, Brown-Conrady distortion [k1, k2, p1, p2, k3] (OpenCV's\n\
                      # model and conventions: pixel centres at integer coordinates).\n";
        std::fs::write(path, format!("{header}{text}")).map_err(|e| Error::io(path, e))
    }
}

/// From a 3x3 camera matrix (row-major), the distortion vector and the image size.
fn from_opencv(
    k: &[f64],
    d: &[f64],
    width: Option<f64>,
    height: Option<f64>,
) -> std::result::Result<Camera, String> {
    if k.len() != 9 {
        return Err(format!("camera_matrix has {} values, expected 9", k.len()));
    }
    if k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
        return Err(format!("camera_matrix {k:?} is not of the form [fx s cx; 0 fy cy; 0 0 1]"));
    }
    let distortion = match d.len() {
        0 => [0.0; 5],
        4 => [d[0], d[1], d[2], d[3], 0.0],
        5 => [d[0], d[1], d[2], d[3], d[4]],
        n if n > 5 && d[5..].iter().all(|c| *c == 0.0) => [d[0], d[1], d[2], d[3], d[4]],
        n => {
            return Err(format!(
                "{n} distortion coefficients with nonzero rational/thin-prism terms; millpose's model has \
                 k1, k2, p1, p2, k3"
            ));
        }
    };
    let size = |v: Option<f64>, name: &str| -> std::result::Result<u32, String> {
        let v = v.ok_or_else(|| format!("{name} missing (the image size is part of a millpose camera)"))?;
        if v.fract() != 0.0 || !(1.0..=1e6).contains(&v) {
            return Err(format!("{name} = {v} is not a pixel count"));
        }
        Ok(v as u32)
    };
    Ok(Camera {
        width: size(width, "image_width")?,
        height: size(height, "image_height")?,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        skew: k[1],
        distortion: Distortion::from_array(distortion),
    })
}

/// Keys under which calibrations store the matrix and the coefficients.
const MATRIX_KEYS: [&str; 3] = ["camera_matrix", "cameraMatrix", "K"];
const DISTORTION_KEYS: [&str; 4] = ["distortion_coefficients", "dist_coeffs", "distCoeffs", "D"];

fn parse_opencv_json(text: &str) -> std::result::Result<Camera, String> {
    let doc: serde_json::Value = serde_json::from_str(text).map_err(|e| format!("not JSON: {e}"))?;
    let numbers = |v: &serde_json::Value| -> Option<Vec<f64>> {
        let data = v.get("data").unwrap_or(v);
        data.as_array()?.iter().map(serde_json::Value::as_f64).collect()
    };
    let matrix = MATRIX_KEYS.iter().find_map(|k| doc.get(*k)).ok_or("no camera_matrix in the JSON")?;
    let k = numbers(matrix).ok_or("camera_matrix has no numeric data")?;
    let d = match DISTORTION_KEYS.iter().find_map(|k| doc.get(*k)) {
        Some(v) => numbers(v).ok_or("distortion_coefficients has no numeric data")?,
        None => Vec::new(),
    };
    let get = |key: &str| doc.get(key).and_then(serde_json::Value::as_f64);
    from_opencv(&k, &d, get("image_width"), get("image_height"))
}

fn parse_opencv_yaml(text: &str) -> std::result::Result<Camera, String> {
    let k = MATRIX_KEYS
        .iter()
        .find_map(|key| yaml_matrix_data(text, key))
        .ok_or("no camera_matrix with a data list in the YAML")??;
    let d = match DISTORTION_KEYS.iter().find_map(|key| yaml_matrix_data(text, key)) {
        Some(d) => d?,
        None => Vec::new(),
    };
    from_opencv(&k, &d, yaml_scalar(text, "image_width"), yaml_scalar(text, "image_height"))
}

/// The `data: [...]` list of the block that starts at top-level key `key:` (the list may span lines).
fn yaml_matrix_data(text: &str, key: &str) -> Option<std::result::Result<Vec<f64>, String>> {
    let start = find_key(text, key)?;
    let rest = &text[start..];
    // The block ends at the next top-level key (a line starting without indentation).
    let block_end = rest.match_indices('\n').map(|(i, _)| i + 1).find(|&i| {
        rest[i..].chars().next().is_some_and(|c| !c.is_whitespace() && c != ']' && c != '-' && c != '#')
    });
    let block = &rest[..block_end.unwrap_or(rest.len())];
    let data = block.find("data")?;
    let open = block[data..].find('[')? + data;
    let Some(close) = block[open..].find(']') else {
        return Some(Err(format!("{key}: data list is not closed")));
    };
    let values: std::result::Result<Vec<f64>, String> = block[open + 1..open + close]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<f64>().map_err(|_| format!("{key}: {} is not a number", crate::limits::shown(s))))
        .collect();
    Some(values)
}

/// A top-level `key: number`.
fn yaml_scalar(text: &str, key: &str) -> Option<f64> {
    let start = find_key(text, key)?;
    let line = text[start..].lines().next()?;
    line.split_once(':')?.1.trim().parse().ok()
}

/// Byte offset of a line `key:` (optionally indented by ROS-style nesting), if any.
fn find_key(text: &str, key: &str) -> Option<usize> {
    let mut offset = 0;
    for line in text.split_inclusive('\n') {
        let trimmed = line.trim_start();
        if let Some(after) = trimmed.strip_prefix(key)
            && after.trim_start().starts_with(':')
        {
            return Some(offset + (line.len() - trimmed.len()));
        }
        offset += line.len();
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    const TOML: &str = "width = 640\nheight = 480\nfx = 1100.0\nfy = 1090.0\ncx = 319.5\ncy = 239.5\n\
                        skew = 0.5\ndistortion = [-0.2, 0.1, 0.001, -0.002, 0.01]\n";

    fn expected() -> Camera {
        Camera {
            width: 640,
            height: 480,
            fx: 1100.0,
            fy: 1090.0,
            cx: 319.5,
            cy: 239.5,
            skew: 0.5,
            distortion: Distortion { k1: -0.2, k2: 0.1, p1: 0.001, p2: -0.002, k3: 0.01 },
        }
    }

    #[test]
    fn toml_round_trip() {
        assert_eq!(Camera::parse(TOML).unwrap(), expected());
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("camera.toml");
        expected().save(&path).unwrap();
        assert_eq!(Camera::load(&path).unwrap(), expected());
    }

    #[test]
    fn opencv_yaml_file_storage() {
        let yaml = "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   \
                    rows: 3\n   cols: 3\n   dt: d\n   data: [ 1100., 0.5, 319.5, 0., 1090.,\n       239.5, 0., 0., 1. ]\n\
                    distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   \
                    data: [ -2.0000000000000001e-01, 1.0000000000000001e-01, 1.0e-03,\n       -2.0e-03, 1.0e-02 ]\n\
                    avg_reprojection_error: 0.21\n";
        assert_eq!(Camera::parse(yaml).unwrap(), expected());
    }

    #[test]
    fn ros_camera_info_yaml() {
        let yaml = "image_width: 640\nimage_height: 480\ncamera_name: cam\ncamera_matrix:\n  rows: 3\n  cols: 3\n  \
                    data: [1100, 0.5, 319.5, 0, 1090, 239.5, 0, 0, 1]\ndistortion_model: plumb_bob\n\
                    distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.2, 0.1, 0.001, -0.002, 0.01]\n";
        assert_eq!(Camera::parse(yaml).unwrap(), expected());
    }

    #[test]
    fn opencv_json_file_storage() {
        let json = r#"{ "image_width": 640, "image_height": 480,
            "camera_matrix": { "type_id": "opencv-matrix", "rows": 3, "cols": 3, "dt": "d",
                               "data": [1100.0, 0.5, 319.5, 0.0, 1090.0, 239.5, 0.0, 0.0, 1.0] },
            "distortion_coefficients": { "type_id": "opencv-matrix", "rows": 5, "cols": 1, "dt": "d",
                               "data": [-0.2, 0.1, 0.001, -0.002, 0.01, 0.0, 0.0, 0.0] } }"#;
        assert_eq!(Camera::parse(json).unwrap(), expected());
    }

    #[test]
    fn bad_files_say_what_is_wrong() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.toml");
        for (text, needle) in [
            (TOML.replace("fx = 1100.0", "fx = -1.0"), "focal lengths"),
            (TOML.replace("width = 640\n", ""), "missing field `width`"),
            ("%YAML:1.0\nimage_width: 640\n".to_string(), "no camera_matrix"),
            (
                r#"{"camera_matrix": {"data": [1,0,1,0,1,1,0,0,1]}, "distortion_coefficients": {"data": [0,0,0,0,0,0.1]}}"#
                    .to_string(),
                "rational",
            ),
            (r#"{"camera_matrix": {"data": [1,0,1,0,1,1,0,0,1]}}"#.to_string(), "image_width missing"),
        ] {
            std::fs::write(&path, &text).unwrap();
            let err = Camera::load(&path).unwrap_err().to_string();
            assert!(err.contains(needle), "{needle}: {err}");
            assert!(err.contains("c.toml"), "{err}");
        }
    }
}
