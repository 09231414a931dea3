//! Rigid marker targets as data: for each marker id its four corners in the target frame.
//!
//! Corner order is OpenCV's ArUco order: top-left, top-right, bottom-right, bottom-left of the marker image
//! as seen from outside; with `right = TR - TL` and `up = TL - BL`, the outward normal is `right x up`.
//!
//! `target.toml` (millimetres in the file, metres inside; the optional `junction = [false, false, true,
//! true]` names a marker's junction corners where a built or refined target's faces no longer meet exactly,
//! see [`junction`]; once one marker has it, a marker without it has none):
//! ```toml
//! name = "five-face camera target"
//! dictionary = "DICT_4X4_100"
//! [[markers]]
//! id = 0
//! corners_mm = [[-85.0, 85.0, 110.0], [-25.0, 85.0, 110.0], [-25.0, 25.0, 110.0], [-85.0, 25.0, 110.0]]
//! ```

pub mod five_face;
pub mod junction;

pub use junction::{Counted, JunctionMode};

use std::path::Path;

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::aruco::dictionary::DICTIONARY_NAME;
use crate::pose::MM_PER_M;
use crate::{Error, Result};

/// One marker of a target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetMarker {
    /// Dictionary id.
    pub id: u32,
    /// Corners in the target frame (metres), OpenCV's order.
    pub corners_m: [Point3<f64>; 4],
    /// Which corners are junction corners, where the target names them (a built or refined one, whose
    /// faces no longer meet exactly); `None`: see [`Target::junction_corners`].
    pub junction: Option<[bool; 4]>,
}

impl TargetMarker {
    /// Outward unit normal (from the corner order; zero for a degenerate marker).
    pub fn normal(&self) -> Vector3<f64> {
        let [tl, tr, br, bl] = self.corners_m;
        let right = (tr - tl) + (br - bl);
        let up = (tl - bl) + (tr - br);
        right.cross(&up).try_normalize(0.0).unwrap_or_else(Vector3::zeros)
    }

    /// Centre (mean of the corners).
    pub fn centre(&self) -> Point3<f64> {
        let sum = self.corners_m.iter().fold(Vector3::zeros(), |acc, c| acc + c.coords);
        Point3::from(sum / 4.0)
    }

    /// Mean side length, metres.
    pub fn side_m(&self) -> f64 {
        (0..4).map(|i| (self.corners_m[(i + 1) % 4] - self.corners_m[i]).norm()).sum::<f64>() / 4.0
    }
}

/// A rigid target: named markers of one dictionary.
#[derive(Clone, Debug, PartialEq)]
pub struct Target {
    /// Name.
    pub name: String,
    /// The dictionary's name (only `DICT_4X4_100` is supported).
    pub dictionary: String,
    /// The markers, in file order.
    pub markers: Vec<TargetMarker>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct TargetFile {
    name: String,
    dictionary: String,
    markers: Vec<MarkerFile>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct MarkerFile {
    id: u32,
    corners_mm: [[f64; 3]; 4],
    /// Which corners are junction corners (written where the target names them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    junction: Option<[bool; 4]>,
}

/// Smallest marker side accepted, metres (a degenerate marker has no pose information).
const MIN_SIDE_M: f64 = 1e-3;

/// Two markers' normals this close (cosine) are parallel...
pub const COPLANAR_COS: f64 = 1.0 - 1e-9;
/// ... and with a corner this near the other's plane (metres), they share a plane.
pub const COPLANAR_DISTANCE_M: f64 = 1e-6;
/// A corner this near (metres) another plane of the target stands on it: a junction corner.
pub const JUNCTION_DISTANCE_M: f64 = 1e-5;

impl Target {
    /// The marker with `id`.
    pub fn marker(&self, id: u32) -> Option<&TargetMarker> {
        self.markers.iter().find(|m| m.id == id)
    }

    /// The markers grouped by plane (the faces of a printed body): groups in the order of their first
    /// marker, each in index order; a marker joins the first group whose first marker's plane it lies in.
    pub fn plane_groups(&self) -> Vec<Vec<usize>> {
        let mut groups: Vec<(Vector3<f64>, Point3<f64>, Vec<usize>)> = Vec::new();
        for (i, m) in self.markers.iter().enumerate() {
            let (normal, tl) = (m.normal(), m.corners_m[0]);
            match groups.iter_mut().find(|(n, o, _)| {
                n.dot(&normal) > COPLANAR_COS && (tl - *o).dot(n).abs() < COPLANAR_DISTANCE_M
            }) {
                Some(group) => group.2.push(i),
                None => groups.push((normal, tl, vec![i])),
            }
        }
        groups.into_iter().map(|(_, _, members)| members).collect()
    }

    /// Reads `target.toml`.
    pub fn load(path: &Path) -> Result<Self> {
        let text = crate::limits::read_text_capped(path, crate::limits::MAX_TEXT_FILE_BYTES)?;
        Self::parse(&text).map_err(|reason| Error::BadTargetFile { path: path.to_path_buf(), reason })
    }

    /// Parses the text of a `target.toml`, checking every marker.
    pub fn parse(text: &str) -> std::result::Result<Self, String> {
        let file: TargetFile = toml::from_str(text)
            .map_err(|e| format!("not a target.toml: {}", crate::limits::toml_error(&e, text)))?;
        if file.dictionary != DICTIONARY_NAME {
            return Err(format!(
                "dictionary {} is not supported (only {DICTIONARY_NAME})",
                crate::limits::shown(&file.dictionary)
            ));
        }
        if file.markers.is_empty() {
            return Err("no [[markers]]".to_string());
        }
        let mut markers = Vec::with_capacity(file.markers.len());
        for m in &file.markers {
            if m.id >= crate::aruco::dictionary::MARKERS as u32 {
                return Err(format!("marker id {} is outside {DICTIONARY_NAME} (0..100)", m.id));
            }
            if markers.iter().any(|other: &TargetMarker| other.id == m.id) {
                return Err(format!("marker id {} appears twice", m.id));
            }
            if m.corners_mm.iter().flatten().any(|v| !v.is_finite()) {
                return Err(format!("marker {}: non-finite corner", m.id));
            }
            let limit_mm = crate::limits::MAX_TARGET_EXTENT_M * MM_PER_M;
            if let Some(v) = m.corners_mm.iter().flatten().find(|v| v.abs() > limit_mm) {
                return Err(format!(
                    "marker {}: corner coordinate {v} mm is further than {limit_mm} mm from the target's origin \
                     (corners are in millimetres)",
                    m.id
                ));
            }
            let corners_m = m.corners_mm.map(|c| Point3::new(c[0], c[1], c[2]) / MM_PER_M);
            let marker = TargetMarker { id: m.id, corners_m, junction: m.junction };
            if marker.side_m() < MIN_SIDE_M || marker.normal() == Vector3::zeros() {
                return Err(format!("marker {}: corners do not form a marker of at least 1 mm", m.id));
            }
            markers.push(marker);
        }
        Ok(Self { name: file.name, dictionary: file.dictionary, markers })
    }

    /// The `target.toml` text.
    pub fn to_toml(&self) -> String {
        let file = TargetFile {
            name: self.name.clone(),
            dictionary: self.dictionary.clone(),
            markers: self
                .markers
                .iter()
                .map(|m| MarkerFile {
                    id: m.id,
                    corners_mm: m.corners_m.map(|c| (c.coords * MM_PER_M).into()),
                    junction: m.junction,
                })
                .collect(),
        };
        let body = toml::to_string(&file).unwrap_or_default();
        format!(
            "# millpose marker target: corners in mm in the target frame, OpenCV's order (top-left, top-right,\n\
             # bottom-right, bottom-left of the marker image seen from outside).\n{body}"
        )
    }

    /// Writes `target.toml`.
    pub fn save(&self, path: &Path) -> Result<()> {
        std::fs::write(path, self.to_toml()).map_err(|e| Error::io(path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_shared_cube_target() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../shared/reference/marker_cases/cube/target.toml");
        let Ok(target) = Target::load(&path) else {
            eprintln!("skipped: {} not present", path.display());
            return;
        };
        let m0 = target.marker(0).unwrap();
        assert!((m0.normal() - Vector3::z()).norm() < 1e-12, "marker 0 faces +z");
        assert!((m0.side_m() - 0.06).abs() < 1e-12);
    }

    #[test]
    fn round_trip_and_bad_files() {
        let target = five_face::FiveFaceConfig::default().build();
        let back = Target::parse(&target.to_toml()).unwrap();
        assert_eq!(back.markers.len(), 40);
        for (a, b) in back.markers.iter().zip(&target.markers) {
            for (p, q) in a.corners_m.iter().zip(&b.corners_m) {
                assert!((p - q).norm() < 1e-15);
            }
        }
        let text = target.to_toml();
        for (edit, needle) in [
            (text.replace("DICT_4X4_100", "DICT_5X5_50"), "not supported"),
            (text.replacen("id = 1\n", "id = 0\n", 1), "appears twice"),
            (text.replacen("id = 1\n", "id = 100\n", 1), "outside"),
            ("name = \"x\"\ndictionary = \"DICT_4X4_100\"\nmarkers = []\n".to_string(), "no [[markers]]"),
        ] {
            let err = Target::parse(&edit).unwrap_err();
            assert!(err.contains(needle), "{needle}: {err}");
        }
    }
}
