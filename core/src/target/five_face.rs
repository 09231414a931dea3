//! The paper's camera target, generated from a parametric description: a body of 250 x 234 x 250 mm with
//! five marker faces (no bottom: that side mounts on the flange), eight DICT_4X4_100 markers per face, four
//! in the face plane and four tilted 60 degrees to it, 40 markers and 160 corners in all.
//!
//! Target frame: origin at the centre of the mounting (bottom) plane, z away from the flange, x and y along
//! the body's sides; the body spans x in [-125, 125], y in [-117, 117], z in [0, 250] mm. Each face is a plane
//! inset from the envelope by the height of the tilted markers' wedges; on it a 2 x 2 grid of flat markers
//! sits around the face centre, and near the middle of each of the face's four edges a wedge carries a marker
//! whose normal is tilted 60 degrees from the face normal towards that edge, its low edge on the face plane
//! and its high edge reaching the envelope. Marker ids: face f (0 top, 1 +x, 2 -x, 3 +y, 4 -y) has ids
//! 8 f .. 8 f + 7, the flat ones first.

use nalgebra::{Point3, Unit, UnitQuaternion, Vector3};

use super::{Target, TargetMarker};
use crate::aruco::dictionary::DICTIONARY_NAME;
use crate::pose::MM_PER_M;

/// Parameters of the five-face target (millimetres and degrees, as a drawing gives them).
#[derive(Clone, Debug, PartialEq)]
pub struct FiveFaceConfig {
    /// Envelope along x, y, z, mm.
    pub envelope_mm: [f64; 3],
    /// Side of every marker (the black square), mm.
    pub marker_mm: f64,
    /// Centre-to-centre spacing of the flat 2 x 2 grid, mm.
    pub flat_pitch_mm: f64,
    /// Tilt of the wedge markers to their face, degrees.
    pub tilt_deg: f64,
    /// Gap between a wedge's low edge and the face's edge, mm.
    pub edge_margin_mm: f64,
}

impl Default for FiveFaceConfig {
    fn default() -> Self {
        Self {
            envelope_mm: [250.0, 234.0, 250.0],
            marker_mm: 40.0,
            flat_pitch_mm: 50.0,
            tilt_deg: 60.0,
            edge_margin_mm: 2.0,
        }
    }
}

/// One face: centre, outward normal and in-plane axes (`e1 x e2 = normal`) with half extents (mm).
struct Face {
    centre: Vector3<f64>,
    normal: Vector3<f64>,
    e1: Vector3<f64>,
    e2: Vector3<f64>,
    half: [f64; 2],
}

impl FiveFaceConfig {
    /// The height a wedge rises above its face plane, mm.
    pub fn wedge_height_mm(&self) -> f64 {
        self.marker_mm * self.tilt_deg.to_radians().sin()
    }

    fn faces(&self) -> [Face; 5] {
        let [ex, ey, ez] = self.envelope_mm;
        let h = self.wedge_height_mm();
        // Face planes inset by the wedge height so that the wedges reach the envelope.
        let (px, py, pz) = (ex / 2.0 - h, ey / 2.0 - h, ez - h);
        let (x, y, z) = (Vector3::x(), Vector3::y(), Vector3::z());
        [
            Face { centre: pz * z, normal: z, e1: x, e2: y, half: [px, py] },
            Face { centre: px * x + pz / 2.0 * z, normal: x, e1: y, e2: z, half: [py, pz / 2.0] },
            Face { centre: -px * x + pz / 2.0 * z, normal: -x, e1: -y, e2: z, half: [py, pz / 2.0] },
            Face { centre: py * y + pz / 2.0 * z, normal: y, e1: -x, e2: z, half: [px, pz / 2.0] },
            Face { centre: -py * y + pz / 2.0 * z, normal: -y, e1: x, e2: z, half: [px, pz / 2.0] },
        ]
    }

    /// Builds the target.
    pub fn build(&self) -> Target {
        let s = self.marker_mm;
        let tilt = self.tilt_deg.to_radians();
        let mut markers = Vec::with_capacity(40);
        for (f, face) in self.faces().iter().enumerate() {
            let base = 8 * f as u32;
            let d = self.flat_pitch_mm / 2.0;
            // Flat grid: marker image x along e1, up along e2.
            for (k, (a, b)) in [(-d, d), (d, d), (-d, -d), (d, -d)].into_iter().enumerate() {
                let centre = face.centre + a * face.e1 + b * face.e2;
                markers.push(square(base + k as u32, centre, face.e1, face.e2, s));
            }
            // Wedges towards +e1, +e2, -e1, -e2.
            let towards = [
                (face.e1, face.half[0]),
                (face.e2, face.half[1]),
                (-face.e1, face.half[0]),
                (-face.e2, face.half[1]),
            ];
            for (k, (edge, half)) in towards.into_iter().enumerate() {
                // The marker turns about the axis along the edge so that its normal leans towards the edge.
                let hinge = face.normal.cross(&edge);
                let normal = UnitQuaternion::from_axis_angle(&Unit::new_normalize(hinge), tilt) * face.normal;
                // Up the slope, towards the face centre; right x up = normal.
                let up = normal.cross(&hinge);
                let low_edge = half - self.edge_margin_mm;
                let centre = face.centre
                    + edge * (low_edge - s / 2.0 * tilt.cos())
                    + face.normal * (s / 2.0 * tilt.sin());
                markers.push(square(base + 4 + k as u32, centre, hinge, up, s));
            }
        }
        Target {
            name: "five-face camera target (Bilal et al. 2022), generated by millpose".to_string(),
            dictionary: DICTIONARY_NAME.to_string(),
            markers,
        }
    }
}

/// A square marker of side `s` mm at `centre` (mm) with image axes `right`, `up` (unit, `right x up` =
/// outward normal); corners in metres, OpenCV's order.
fn square(id: u32, centre: Vector3<f64>, right: Vector3<f64>, up: Vector3<f64>, s: f64) -> TargetMarker {
    let h = s / 2.0;
    let corner = |a: f64, b: f64| Point3::from((centre + a * h * right + b * h * up) / MM_PER_M);
    TargetMarker {
        id,
        corners_m: [corner(-1.0, 1.0), corner(1.0, 1.0), corner(1.0, -1.0), corner(-1.0, -1.0)],
        junction: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn target() -> Target {
        FiveFaceConfig::default().build()
    }

    #[test]
    fn forty_markers_within_the_envelope() {
        let t = target();
        assert_eq!(t.markers.len(), 40);
        let ids: std::collections::BTreeSet<u32> = t.markers.iter().map(|m| m.id).collect();
        assert_eq!(ids.len(), 40);
        let (mut lo, mut hi) = (Vector3::repeat(f64::INFINITY), Vector3::repeat(f64::NEG_INFINITY));
        for c in t.markers.iter().flat_map(|m| m.corners_m) {
            lo = lo.inf(&c.coords);
            hi = hi.sup(&c.coords);
        }
        let size_mm = (hi - lo) * 1000.0;
        // The corners span the envelope up to the wedges' edge margins.
        for (got, want) in size_mm.iter().zip([250.0, 234.0, 250.0]) {
            assert!(*got <= want + 1e-9 && *got >= want - 5.0, "{size_mm}");
        }
        assert!(lo.z >= 0.0 && hi.z <= 0.25 + 1e-12);
    }

    #[test]
    fn four_flat_and_four_tilted_markers_per_face() {
        let t = target();
        for f in 0..5 {
            let face = &t.markers[8 * f..8 * f + 8];
            let n = face[0].normal();
            for m in &face[..4] {
                assert!((m.normal() - n).norm() < 1e-12, "flat marker {} parallel to its face", m.id);
            }
            let face_centre = face[..4].iter().fold(Vector3::zeros(), |acc, m| acc + m.centre().coords) / 4.0;
            for m in &face[4..] {
                let angle = m.normal().dot(&n).clamp(-1.0, 1.0).acos().to_degrees();
                assert!((angle - 60.0).abs() < 1e-9, "marker {} tilted {angle}", m.id);
                // Leaning outwards, towards its edge.
                assert!(m.normal().dot(&(m.centre().coords - face_centre)) > 0.0, "marker {}", m.id);
            }
            for m in face {
                assert!((m.side_m() - 0.04).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn no_two_markers_overlap() {
        let t = target();
        for (i, a) in t.markers.iter().enumerate() {
            for b in &t.markers[i + 1..] {
                // Centres at least a marker side apart.
                assert!((a.centre() - b.centre()).norm() > 0.04, "{} and {}", a.id, b.id);
            }
        }
    }

    /// The paper's design claim: from every viewing direction within 90 degrees of the front (top) face and
    /// of each side face, markers of at least two non-parallel planes face the camera (at most 75 degrees
    /// between a marker's normal and the direction to the camera, where a marker still spans a quarter of
    /// its width in the image).
    #[test]
    fn every_view_sees_two_non_parallel_marker_planes() {
        let t = target();
        let min_cos = 75f64.to_radians().cos();
        let normals: Vec<Vector3<f64>> = t.markers.iter().map(TargetMarker::normal).collect();
        let axes = [Vector3::z(), Vector3::x(), -Vector3::x(), Vector3::y(), -Vector3::y()];
        let mut checked = 0;
        for axis in axes {
            // Directions on a 1 x 2 degree grid over the closed hemisphere around the face normal.
            let (a, b) = orthonormal_pair(&axis);
            for polar in 0..=90 {
                for azimuth in (0..360).step_by(2) {
                    let (p, q) = (f64::from(polar).to_radians(), f64::from(azimuth).to_radians());
                    let d = axis * p.cos() + (a * q.cos() + b * q.sin()) * p.sin();
                    let facing: Vec<&Vector3<f64>> =
                        normals.iter().filter(|n| n.dot(&d) >= min_cos).collect();
                    let non_parallel = facing.iter().any(|n| facing.iter().any(|m| n.cross(m).norm() > 1e-6));
                    assert!(non_parallel, "direction {d:?} sees {} markers, all parallel", facing.len());
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 5 * 91 * 180);
    }

    fn orthonormal_pair(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let helper = if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        let a = n.cross(&helper).normalize();
        (a, n.cross(&a))
    }
}
