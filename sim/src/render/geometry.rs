//! What the camera sees, as data the renderer's shader and the CPU share: the target's printed faces (one
//! plane per group of coplanar markers, the paper's body faces around them), its markers with their
//! dictionary bits, cylinders for the flange, spindle and tool, and a static background.
//!
//! Everything is in the target frame (metres), because the target, its body and the end effector move
//! together; the camera's pose relative to the target is what changes from frame to frame. A CPU ray caster
//! ([`SceneGeometry::trace`]) in f64 mirrors the shader: it decides which markers are visible for the truth
//! files and is the reference the GPU image is tested against.

use nalgebra::{Point2, Point3, Vector2, Vector3};

mod build;
mod cylinder;
mod rays;

pub use cylinder::Cylinder;

/// Cells along a marker's side: the 4 x 4 bits and a one-cell black border.
pub const MARKER_CELLS: usize = 6;

/// A printed plane of the target: a rectangle in the plane with markers on it.
#[derive(Clone, Debug, PartialEq)]
pub struct Face {
    /// A point of the plane (target frame, m).
    pub origin: Point3<f64>,
    /// First in-plane axis (unit).
    pub u: Vector3<f64>,
    /// Second in-plane axis (unit); `u x v` is the outward normal.
    pub v: Vector3<f64>,
    /// The printed rectangle in (u, v): umin, umax, vmin, vmax (m).
    pub rect: [f64; 4],
    /// Reflectance of the white print (0..1).
    pub white: f64,
    /// Reflectance of the black print.
    pub black: f64,
    /// Indices into [`SceneGeometry::markers`] of the markers printed on this face.
    pub markers: Vec<usize>,
}

impl Face {
    /// Outward unit normal.
    pub fn normal(&self) -> Vector3<f64> {
        self.u.cross(&self.v)
    }

    /// Where a ray (origin, direction) meets the printed rectangle from the front: its parameter and the
    /// in-plane coordinates.
    #[inline]
    pub fn hit(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<(f64, Vector2<f64>)> {
        let n = self.normal();
        let denom = n.dot(d);
        if denom >= 0.0 {
            return None;
        }
        let t = n.dot(&(self.origin - o)) / denom;
        if t <= 0.0 {
            return None;
        }
        let uv = self.uv(&(o + t * d));
        let [u0, u1, v0, v1] = self.rect;
        (uv.x >= u0 && uv.x <= u1 && uv.y >= v0 && uv.y <= v1).then_some((t, uv))
    }

    /// In-plane coordinates of a point of the plane.
    pub fn uv(&self, p: &Point3<f64>) -> Vector2<f64> {
        let d = p - self.origin;
        Vector2::new(d.dot(&self.u), d.dot(&self.v))
    }
}

/// A marker on a face.
#[derive(Clone, Debug, PartialEq)]
pub struct FaceMarker {
    /// Dictionary id.
    pub id: u32,
    /// Index of the marker in the core's [`Target::markers`](millpose_core::target::Target::markers).
    pub target_index: usize,
    /// The face it is printed on.
    pub face: usize,
    /// Top-left corner in the face's (u, v).
    pub c0: Vector2<f64>,
    /// Marker x axis in (u, v), scaled so that the top-right corner is at 1.
    pub ax: Vector2<f64>,
    /// Marker y axis, scaled so that the bottom-left corner is at 1.
    pub ay: Vector2<f64>,
    /// Bits, row-major from the top-left, bit 15 first (1 = white).
    pub bits: u16,
}

impl FaceMarker {
    /// The marker's local coordinates (0..1 over the black square) of a face point.
    pub fn local(&self, uv: &Vector2<f64>) -> Vector2<f64> {
        let d = uv - self.c0;
        Vector2::new(d.dot(&self.ax), d.dot(&self.ay))
    }

    /// Whether the cell at (column, row) is white.
    pub fn cell_is_white(&self, cx: usize, cy: usize) -> bool {
        if cx == 0 || cy == 0 || cx + 1 >= MARKER_CELLS || cy + 1 >= MARKER_CELLS {
            return false;
        }
        let bit = 15 - ((cy - 1) * 4 + (cx - 1));
        (self.bits >> bit) & 1 == 1
    }
}

/// The static background behind the cell (fixed in the camera frame, like the wall behind the robot).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Background {
    /// Mean radiance (relative to saturation).
    pub mean: f64,
    /// Relative contrast of its smooth pattern (0: flat).
    pub contrast: f64,
    /// Spatial frequency of the pattern, per radian of view angle.
    pub frequency: f64,
}

impl Background {
    /// Radiance seen along the ray with normalised image coordinates `(x, y)`.
    pub fn radiance(&self, x: f64, y: f64) -> f64 {
        let f = self.frequency;
        let pattern = (f * x).sin() * (1.37 * f * y + 0.5).sin() + 0.5 * (2.3 * f * (x + y)).sin();
        self.mean * (1.0 + self.contrast * pattern / 1.5)
    }
}

impl Default for Background {
    fn default() -> Self {
        Self { mean: 0.25, contrast: 0.3, frequency: 9.0 }
    }
}

/// How the target's printed body is built from its markers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyConfig {
    /// White margin around the markers, in marker cells (a quiet zone; 1 is the usual print).
    pub quiet_zone_cells: f64,
    /// Reflectance of the white print.
    pub white: f64,
    /// Reflectance of the black print.
    pub black: f64,
}

impl Default for BodyConfig {
    fn default() -> Self {
        Self { quiet_zone_cells: 1.0, white: 0.85, black: 0.04 }
    }
}

/// What a ray hits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HitKind {
    /// Nothing of the target, the end effector or the tool.
    Background,
    /// A face, outside its markers.
    Face(usize),
    /// A marker cell: marker index, column, row.
    Marker(usize, usize, usize),
    /// A cylinder.
    Cylinder(usize),
}

/// The first hit of a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// What was hit.
    pub kind: HitKind,
    /// Ray parameter (distance for a unit direction).
    pub t: f64,
}

/// The scene in the target frame.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneGeometry {
    /// Printed faces.
    pub faces: Vec<Face>,
    /// Markers.
    pub markers: Vec<FaceMarker>,
    /// Flange, spindle and tool.
    pub cylinders: Vec<Cylinder>,
    /// Background.
    pub background: Background,
}

/// How far inside a corner (a fraction of the way to the marker's centre) its visibility is probed: 0.03 mm
/// on a 40 mm marker, a few hundredths of a pixel at the cell's distances.
pub const CORNER_INSET: f64 = 1e-3;

/// The normalised image coordinates of a direction in the camera frame (z forward).
pub fn normalised(d: &Vector3<f64>) -> Option<Point2<f64>> {
    (d.z > 0.0).then(|| Point2::new(d.x / d.z, d.y / d.z))
}

#[cfg(test)]
mod tests {
    use super::*;
    use millpose_core::target::five_face::FiveFaceConfig;

    #[test]
    fn five_face_target_groups_into_face_planes_and_wedges() {
        let target = FiveFaceConfig::default().build();
        let scene = SceneGeometry::from_target(&target, &BodyConfig::default()).unwrap();
        // Five face planes with four flat markers each, twenty wedges with one.
        let mut counts: Vec<usize> = scene.faces.iter().map(|f| f.markers.len()).collect();
        counts.sort_unstable();
        assert_eq!(counts.iter().filter(|&&c| c == 4).count(), 5);
        assert_eq!(counts.iter().filter(|&&c| c == 1).count(), 20);
        assert_eq!(scene.markers.len(), 40);
    }

    #[test]
    fn a_ray_down_the_top_face_hits_the_right_cells() {
        let target = FiveFaceConfig::default().build();
        let scene = SceneGeometry::from_target(&target, &BodyConfig::default()).unwrap();
        // Marker 0 spans x -45..-5, y 5..45 on the top face (z = 215.36 mm); its top-left cell is black.
        let o = Point3::new(-0.044, 0.044, 1.0);
        let hit = scene.trace(&o, &Vector3::new(0.0, 0.0, -1.0));
        match hit.kind {
            HitKind::Marker(mi, 0, 0) => assert_eq!(scene.markers[mi].id, 0),
            other => panic!("{other:?}"),
        }
        // Between the markers: the white face.
        let hit = scene.trace(&Point3::new(0.0, 0.0, 1.0), &Vector3::new(0.0, 0.0, -1.0));
        assert!(matches!(hit.kind, HitKind::Face(_)), "{hit:?}");
        assert!((hit.t - (1.0 - 0.21535898384862247)).abs() < 1e-9);
        // From below (behind every face): nothing.
        let hit = scene.trace(&Point3::new(0.0, 0.0, 0.1), &Vector3::new(0.0, 0.0, -1.0));
        assert_eq!(hit.kind, HitKind::Background);
    }

    #[test]
    fn built_faces_keep_the_design_outline() {
        let design = FiveFaceConfig::default().build();
        // Move one wedge (marker 13's plane) 0.4 mm along its normal: its low edge leaves the face below.
        let mut built = design.clone();
        let index = built.markers.iter().position(|m| m.id == 13).unwrap();
        let shift = built.markers[index].normal() * 0.4e-3;
        for c in &mut built.markers[index].corners_m {
            *c += shift;
        }
        let body = BodyConfig::default();
        let outline = SceneGeometry::from_target(&design, &body).unwrap();
        let naive = SceneGeometry::from_target(&built, &body).unwrap();
        let scene = SceneGeometry::from_built(&design, &built, &body).unwrap();
        let face = scene.markers.iter().find(|m| m.id == 13).unwrap().face;
        // Derived from the built corners, the wedge's print would grow a margin on its junction side.
        assert_ne!(naive.faces[face].rect, outline.faces[face].rect);
        assert_eq!(scene.faces[face].rect, outline.faces[face].rect);
        // (to rounding: the face's motion is fitted to its corners)
        assert!((scene.faces[face].origin - (outline.faces[face].origin + shift)).norm() < 1e-12);
        // A target that is not the design moved face by face is refused.
        let mut other = design.clone();
        other.markers.swap(0, 1);
        let error = SceneGeometry::from_built(&design, &other, &body).unwrap_err().to_string();
        assert!(error.contains("moved face by face"), "{error}");
    }

    #[test]
    fn a_wedge_sunk_into_its_face_is_occluded() {
        let design = FiveFaceConfig::default().build();
        let index = design.markers.iter().position(|m| m.id == 13).unwrap();
        let body = BodyConfig::default();
        // Marker 13's wedge stands on the +x face; moved along x its low edge floats above that face or
        // sinks into it, where the face hides a strip of its border 0.2 mm / sin 60 deg wide.
        let seen = |dx: f64| {
            let mut built = design.clone();
            for c in &mut built.markers[index].corners_m {
                c.x += dx;
            }
            let scene = SceneGeometry::from_built(&design, &built, &body).unwrap();
            let m = &built.markers[index];
            let eye = m.centre() + (m.normal() * 2.0 + Vector3::x()).normalize();
            scene.marker_visibility(&built, index, &eye)
        };
        assert_eq!(seen(0.0), Some(true));
        assert_eq!(seen(0.2e-3), Some(true));
        assert_eq!(seen(-0.2e-3), Some(false));
    }

    #[test]
    fn cylinder_intersections() {
        let c = Cylinder {
            base: Point3::origin(),
            axis: Vector3::z(),
            length_m: 1.0,
            radius_m: 0.1,
            albedo: 0.5,
        };
        let t = c.intersect(&Point3::new(-1.0, 0.0, 0.5), &Vector3::x()).unwrap();
        assert!((t - 0.9).abs() < 1e-12);
        let t = c.intersect(&Point3::new(0.05, 0.0, 2.0), &-Vector3::z()).unwrap();
        assert!((t - 1.0).abs() < 1e-12);
        assert!(c.intersect(&Point3::new(-1.0, 0.2, 0.5), &Vector3::x()).is_none());
        assert!(c.intersect(&Point3::new(-1.0, 0.0, 1.5), &Vector3::x()).is_none());
    }
}
