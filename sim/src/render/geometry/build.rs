//! The scene built from a target: one printed face per plane of coplanar markers (the paper's body faces
//! around them), each marker with its dictionary bits; as designed, or as built (faces moved rigidly, each
//! keeping its designed print outline).

use nalgebra::{Isometry3, Point3, Vector2, Vector3};

use millpose_core::aruco::dictionary::Dictionary;
use millpose_core::target::{COPLANAR_DISTANCE_M, Target};

use super::{Background, BodyConfig, Face, FaceMarker, MARKER_CELLS, SceneGeometry};
use crate::{Error, Result};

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
}
