//! What the camera sees, as data the renderer's shader and the CPU share: the target's printed faces (one
//! plane per group of coplanar markers, the paper's body faces around them), its markers with their
//! dictionary bits, cylinders for the flange, spindle and tool, and a static background.
//!
//! Everything is in the target frame (metres), because the target, its body and the end effector move
//! together; the camera's pose relative to the target is what changes from frame to frame. A CPU ray caster
//! ([`SceneGeometry::trace`]) in f64 mirrors the shader: it decides which markers are visible for the truth
//! files and is the reference the GPU image is tested against.

use nalgebra::{Isometry3, Point2, Point3, Vector2, Vector3};

use millpose_core::aruco::dictionary::Dictionary;
use millpose_core::target::{COPLANAR_DISTANCE_M, Target};

use crate::{Error, Result};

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
    /// Index of the marker in the core's [`Target::markers`].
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

/// A solid cylinder (flange, spindle, tool) with flat caps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cylinder {
    /// Centre of the first cap (target frame, m).
    pub base: Point3<f64>,
    /// Unit axis from the first cap to the second.
    pub axis: Vector3<f64>,
    /// Length, m.
    pub length_m: f64,
    /// Radius, m.
    pub radius_m: f64,
    /// Reflectance (0..1).
    pub albedo: f64,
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

/// The rigid motion that carries the points `from` onto `to` most closely (least squares, Kabsch); the
/// identity where the decomposition fails.
fn rigid_fit(from: &[Point3<f64>], to: &[Point3<f64>]) -> Isometry3<f64> {
    let n = from.len().max(1) as f64;
    let cf = from.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let ct = to.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let h = from
        .iter()
        .zip(to)
        .fold(nalgebra::Matrix3::zeros(), |h, (p, q)| h + (p.coords - cf) * (q.coords - ct).transpose());
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else { return Isometry3::identity() };
    // No reflection (coplanar points leave the third axis's sign free).
    let mut d = nalgebra::Matrix3::identity();
    d[(2, 2)] = (v_t.transpose() * u.transpose()).determinant().signum();
    let r = nalgebra::Rotation3::from_matrix_unchecked(v_t.transpose() * d * u.transpose());
    let rotation = nalgebra::UnitQuaternion::from_rotation_matrix(&r);
    Isometry3::from_parts(nalgebra::Translation3::from(ct - rotation * cf), rotation)
}

impl SceneGeometry {
    /// Builds the printed body of `target`: markers that share a plane share a face, whose rectangle covers
    /// them and any other marker corner lying in that plane (where a tilted marker's wedge meets the face),
    /// plus the quiet zone.
    pub fn from_target(target: &Target, body: &BodyConfig) -> Result<Self> {
        let dictionary = Dictionary::default();
        let mut faces: Vec<Face> = Vec::new();
        let mut markers = Vec::with_capacity(target.markers.len());
        let mut face_of = vec![0; target.markers.len()];
        for (g, group) in target.plane_groups().iter().enumerate() {
            for &i in group {
                face_of[i] = g;
            }
        }
        for (index, m) in target.markers.iter().enumerate() {
            let normal = m.normal();
            if normal.norm() < 0.5 {
                return Err(Error::InvalidConfig {
                    field: format!("target marker {}", m.id),
                    reason: "its corners are degenerate (no plane)".into(),
                });
            }
            let bits = dictionary.bits(m.id).ok_or_else(|| Error::InvalidConfig {
                field: format!("target marker {}", m.id),
                reason: format!("id is not in {}", millpose_core::aruco::dictionary::DICTIONARY_NAME),
            })?;
            let mut code = 0u16;
            for (r, row) in bits.iter().enumerate() {
                for (c, &b) in row.iter().enumerate() {
                    code |= u16::from(b) << (15 - (4 * r + c));
                }
            }
            let [tl, tr, _, bl] = m.corners_m;
            let face_index = face_of[index];
            if face_index == faces.len() {
                // The group's first marker: its face starts here.
                let u = (tr - tl).normalize();
                let v = normal.cross(&u);
                faces.push(Face {
                    origin: tl,
                    u,
                    v,
                    rect: [0.0; 4],
                    white: body.white,
                    black: body.black,
                    markers: Vec::new(),
                });
            }
            let face = &mut faces[face_index];
            let c0 = face.uv(&tl);
            let x = face.uv(&tr) - c0;
            let y = face.uv(&bl) - c0;
            face.markers.push(markers.len());
            markers.push(FaceMarker {
                id: m.id,
                target_index: index,
                face: face_index,
                c0,
                ax: x / x.norm_squared(),
                ay: y / y.norm_squared(),
                bits: code,
            });
        }
        // Rectangles: the face's own markers with their quiet zone, and the corners of other markers that
        // stand on the plane (a tilted marker's low edge) with a narrower margin (0.3 cell: the five-face
        // target's 2 mm between a wedge and the face's edge), so a face does not overhang its neighbours.
        // A side of a face whose extreme corners all stand on another face (the wedge's low edge) gets no
        // margin: the print ends where the wedge meets the face, and the two planes do not cross.
        let planes: Vec<(Point3<f64>, Vector3<f64>)> = faces.iter().map(|f| (f.origin, f.normal())).collect();
        for (fi, face) in faces.iter_mut().enumerate() {
            let mut lo = Vector2::repeat(f64::INFINITY);
            let mut hi = Vector2::repeat(f64::NEG_INFINITY);
            let mut own_points: Vec<(Vector2<f64>, bool)> = Vec::new();
            let mut margin_own = 0.0f64;
            for m in &target.markers {
                let own = markers.iter().any(|fm| fm.face == fi && fm.id == m.id);
                let cell = m.side_m() / MARKER_CELLS as f64;
                for c in &m.corners_m {
                    if (c - face.origin).dot(&face.normal()).abs() >= COPLANAR_DISTANCE_M {
                        continue;
                    }
                    let uv = face.uv(c);
                    if own {
                        let on_other = planes
                            .iter()
                            .enumerate()
                            .any(|(j, (o, n))| j != fi && (c - o).dot(n).abs() < COPLANAR_DISTANCE_M);
                        own_points.push((uv, on_other));
                        margin_own = margin_own.max(body.quiet_zone_cells.max(0.0) * cell);
                    } else {
                        let margin = (body.quiet_zone_cells.max(0.0) * cell).min(0.3 * cell);
                        lo = lo.inf(&uv.add_scalar(-margin));
                        hi = hi.sup(&uv.add_scalar(margin));
                    }
                }
            }
            if !own_points.is_empty() {
                let (mut olo, mut ohi) = (Vector2::repeat(f64::INFINITY), Vector2::repeat(f64::NEG_INFINITY));
                for (uv, _) in &own_points {
                    olo = olo.inf(uv);
                    ohi = ohi.sup(uv);
                }
                // Per side (u min, u max, v min, v max): no margin if every corner there stands on another face.
                let side_margin = |axis: usize, value: f64| {
                    let at_side: Vec<bool> = own_points
                        .iter()
                        .filter(|(uv, _)| (uv[axis] - value).abs() < 1e-9)
                        .map(|&(_, o)| o)
                        .collect();
                    if !at_side.is_empty() && at_side.iter().all(|&o| o) { 0.0 } else { margin_own }
                };
                lo = lo.inf(&Vector2::new(olo.x - side_margin(0, olo.x), olo.y - side_margin(1, olo.y)));
                hi = hi.sup(&Vector2::new(ohi.x + side_margin(0, ohi.x), ohi.y + side_margin(1, ohi.y)));
            }
            face.rect = [lo.x, hi.x, lo.y, hi.y];
        }
        Ok(Self { faces, markers, cylinders: Vec::new(), background: Background::default() })
    }

    /// The printed body of `built`, a target built from `design` by moving each of the design's faces (the
    /// markers of one plane, see [`Target::plane_groups`]) rigidly, its markers' prints perhaps moved within
    /// their face too (still rectangles): every face keeps the outline it has in the design, carried along
    /// with the face's motion (the rigid motion that fits its corners best), and each print is drawn where
    /// `built` has it. Where moved faces no longer meet (a wedge's low edge a fraction of a millimetre off
    /// the face below it), outlines derived from the built corners would change shape (a junction side
    /// would gain a quiet zone that pokes through the neighbouring face); a rigid outline does not. Errors
    /// when `built` does not have the design's faces (other ids, order or planes).
    pub fn from_built(design: &Target, built: &Target, body: &BodyConfig) -> Result<Self> {
        let outline = Self::from_target(design, body)?;
        if built == design {
            return Ok(outline);
        }
        let mut scene = Self::from_target(built, body)?;
        let same_ids = design.markers.len() == built.markers.len()
            && design.markers.iter().zip(&built.markers).all(|(a, b)| a.id == b.id);
        let same_faces = scene.faces.len() == outline.faces.len()
            && scene.faces.iter().zip(&outline.faces).all(|(a, b)| a.markers == b.markers);
        if !(same_ids && same_faces) {
            return Err(Error::InvalidConfig {
                field: "built target".into(),
                reason: format!(
                    "its {} markers on {} planes are not its design's {} markers on {} planes moved face by face",
                    built.markers.len(),
                    scene.faces.len(),
                    design.markers.len(),
                    outline.faces.len()
                ),
            });
        }
        for (members, (face, design_face)) in
            design.plane_groups().iter().zip(scene.faces.iter_mut().zip(&outline.faces))
        {
            let corners =
                |t: &Target| members.iter().flat_map(|&i| t.markers[i].corners_m).collect::<Vec<_>>();
            let motion = rigid_fit(&corners(design), &corners(built));
            face.origin = motion * design_face.origin;
            face.u = motion.rotation * design_face.u;
            face.v = motion.rotation * design_face.v;
            face.rect = design_face.rect;
        }
        for m in &mut scene.markers {
            let face = &scene.faces[m.face];
            let [tl, tr, _, bl] = built.markers[m.target_index].corners_m;
            m.c0 = face.uv(&tl);
            let (x, y) = (face.uv(&tr) - m.c0, face.uv(&bl) - m.c0);
            (m.ax, m.ay) = (x / x.norm_squared(), y / y.norm_squared());
        }
        Ok(scene)
    }

    /// The target's bounding sphere (centre and radius, target frame) over faces and cylinders.
    pub fn bounding_sphere(&self) -> (Point3<f64>, f64) {
        let mut points = Vec::new();
        for f in &self.faces {
            let [u0, u1, v0, v1] = f.rect;
            for (a, b) in [(u0, v0), (u1, v0), (u1, v1), (u0, v1)] {
                points.push(f.origin + a * f.u + b * f.v);
            }
        }
        let mut radii = Vec::new();
        for c in &self.cylinders {
            points.push(c.base);
            points.push(c.base + c.length_m * c.axis);
        }
        radii.extend(self.cylinders.iter().map(|c| c.radius_m));
        if points.is_empty() {
            return (Point3::origin(), 0.0);
        }
        let centre =
            Point3::from(points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / points.len() as f64);
        let mut radius = points.iter().map(|p| (p - centre).norm()).fold(0.0, f64::max);
        radius += radii.iter().copied().fold(0.0, f64::max);
        (centre, radius * 1.001 + 1e-4)
    }

    /// Every face and cylinder a ray passes through, as (ray parameter, item) with items numbered faces
    /// first, then cylinders (`faces.len() + i`); faces only from their front side. Unsorted.
    pub fn hits_along(&self, o: &Point3<f64>, d: &Vector3<f64>, out: &mut Vec<(f64, usize)>) {
        out.clear();
        for (fi, f) in self.faces.iter().enumerate() {
            if let Some((t, _)) = f.hit(o, d) {
                out.push((t, fi));
            }
        }
        for (ci, c) in self.cylinders.iter().enumerate() {
            if let Some(t) = c.intersect(o, d) {
                out.push((t, self.faces.len() + ci));
            }
        }
    }

    /// The first thing a ray (origin and direction in the target frame) hits.
    pub fn trace(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Hit {
        let mut best = Hit { kind: HitKind::Background, t: f64::INFINITY };
        for (fi, f) in self.faces.iter().enumerate() {
            let Some((t, uv)) = f.hit(o, d) else { continue };
            if t >= best.t {
                continue;
            }
            best = Hit { kind: HitKind::Face(fi), t };
            for &mi in &f.markers {
                let l = self.markers[mi].local(&uv);
                if (0.0..1.0).contains(&l.x) && (0.0..1.0).contains(&l.y) {
                    let cells = MARKER_CELLS as f64;
                    let cx = ((l.x * cells) as usize).min(MARKER_CELLS - 1);
                    let cy = ((l.y * cells) as usize).min(MARKER_CELLS - 1);
                    best.kind = HitKind::Marker(mi, cx, cy);
                    break;
                }
            }
        }
        for (ci, c) in self.cylinders.iter().enumerate() {
            if let Some(t) = c.intersect(o, d)
                && t < best.t
            {
                best = Hit { kind: HitKind::Cylinder(ci), t };
            }
        }
        best
    }

    /// What a camera at `camera_in_target` sees of target marker `target_index`: `None` if it faces away or
    /// its centre is hidden, otherwise whether all of it is in sight: rays to points just inside each corner
    /// ([`CORNER_INSET`] of the way to the centre) reach the marker first, so a corner that a face cuts by a
    /// few hundredths of a millimetre (a built wedge sunk into the face below it) makes the marker occluded.
    pub fn marker_visibility(
        &self,
        target: &Target,
        target_index: usize,
        camera_in_target: &Point3<f64>,
    ) -> Option<bool> {
        let mi = self.markers.iter().position(|m| m.target_index == target_index)?;
        let tm = &target.markers[target_index];
        let face = &self.faces[self.markers[mi].face];
        if face.normal().dot(&(camera_in_target - tm.centre())) <= 0.0 {
            return None;
        }
        let sees = |p: &Point3<f64>| {
            let d = p - camera_in_target;
            matches!(self.trace(camera_in_target, &d).kind, HitKind::Marker(hit, _, _) if hit == mi)
        };
        let centre = tm.centre();
        if !sees(&centre) {
            return None;
        }
        Some(tm.corners_m.iter().all(|c| sees(&(c + (centre - c) * CORNER_INSET))))
    }

    /// Whether target marker `target_index` faces the camera and is wholly in sight (see
    /// [`marker_visibility`](Self::marker_visibility)).
    pub fn marker_unoccluded(
        &self,
        target: &Target,
        target_index: usize,
        camera_in_target: &Point3<f64>,
    ) -> bool {
        self.marker_visibility(target, target_index, camera_in_target) == Some(true)
    }
}

impl SceneGeometry {
    /// Whether the marker is [unoccluded](Self::marker_unoccluded) and its quiet zone too: points half a
    /// cell outside its black border, all round, see its own face's white print (so no other marker,
    /// edge or occluder touches it in the image, which a detector needs for exact corners).
    pub fn marker_clear(&self, target: &Target, target_index: usize, camera_in_target: &Point3<f64>) -> bool {
        if !self.marker_unoccluded(target, target_index, camera_in_target) {
            return false;
        }
        let Some(mi) = self.markers.iter().position(|m| m.target_index == target_index) else {
            return false;
        };
        let m = &self.markers[mi];
        let face = &self.faces[m.face];
        let Some(inv) = nalgebra::Matrix2::new(m.ax.x, m.ax.y, m.ay.x, m.ay.y).try_inverse() else {
            return false;
        };
        let out = 0.5 / MARKER_CELLS as f64;
        let steps = 8;
        (0..4 * steps).all(|i| {
            let t = (i % steps) as f64 / steps as f64;
            let (x, y) = match i / steps {
                0 => (-out + t * (1.0 + 2.0 * out), -out),
                1 => (1.0 + out, -out + t * (1.0 + 2.0 * out)),
                2 => (1.0 + out - t * (1.0 + 2.0 * out), 1.0 + out),
                _ => (-out, 1.0 + out - t * (1.0 + 2.0 * out)),
            };
            let uv = m.c0 + inv * Vector2::new(x, y);
            let p = face.origin + uv.x * face.u + uv.y * face.v;
            let hit = self.trace(camera_in_target, &(p - camera_in_target));
            hit.kind == HitKind::Face(m.face) && (hit.t - 1.0).abs() < 1e-6
        })
    }
}

impl Cylinder {
    /// The nearest positive ray parameter where the ray enters the cylinder (side or caps).
    pub fn intersect(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let a = self.axis;
        let w = o - self.base;
        let dp = d - d.dot(&a) * a;
        let wp = w - w.dot(&a) * a;
        let mut best: Option<f64> = None;
        let mut consider = |t: f64| {
            if t > 0.0 && best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        };
        let qa = dp.dot(&dp);
        let qb = 2.0 * dp.dot(&wp);
        let qc = wp.dot(&wp) - self.radius_m * self.radius_m;
        let disc = qb * qb - 4.0 * qa * qc;
        if qa > 0.0 && disc >= 0.0 {
            let t = (-qb - disc.sqrt()) / (2.0 * qa);
            let h = (w + t * d).dot(&a);
            if (0.0..=self.length_m).contains(&h) {
                consider(t);
            }
        }
        let da = d.dot(&a);
        if da.abs() > 1e-12 {
            for h in [0.0, self.length_m] {
                let t = (h - w.dot(&a)) / da;
                let q = w + t * d - h * a;
                if q.norm_squared() <= self.radius_m * self.radius_m {
                    consider(t);
                }
            }
        }
        best
    }

    /// The cylinder moved by a rigid transform.
    pub fn transformed(&self, by: &Isometry3<f64>) -> Self {
        Self { base: by * self.base, axis: by * self.axis, ..*self }
    }
}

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
