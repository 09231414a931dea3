//! Rays through the scene: what a ray hits first, what it passes through, and whether a marker (and its
//! quiet zone) is in sight from a camera position. The CPU reference of the shader.

use nalgebra::{Point3, Vector2, Vector3};

use millpose_core::target::Target;

use super::{CORNER_INSET, Hit, HitKind, MARKER_CELLS, SceneGeometry};

impl SceneGeometry {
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
    /// first, then cylinders (`faces.len() + i`); faces only from their front side; only the items
    /// `among` names (the others are not tested). Unsorted.
    pub fn hits_along(
        &self,
        o: &Point3<f64>,
        d: &Vector3<f64>,
        among: impl Fn(usize) -> bool,
        out: &mut Vec<(f64, usize)>,
    ) {
        out.clear();
        for (fi, f) in self.faces.iter().enumerate() {
            if among(fi)
                && let Some((t, _)) = f.hit(o, d)
            {
                out.push((t, fi));
            }
        }
        for (ci, c) in self.cylinders.iter().enumerate() {
            let item = self.faces.len() + ci;
            if among(item)
                && let Some(t) = c.intersect(o, d)
            {
                out.push((t, item));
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
