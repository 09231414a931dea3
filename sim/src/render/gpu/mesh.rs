//! The scene's meshes: vertex bytes (position, normal, material) and triangles, grouped into the items
//! painter's order draws.

use nalgebra::{Point3, Vector3};

use super::draw_order::DrawItem;
use crate::render::geometry::{MARKER_CELLS, SceneGeometry};

/// The longest mesh edge on a face, m: distortion bends a straight 50 mm edge by about 0.01 px at the
/// cameras here (the sag of a segment of L normalised units at height y is about |k1| y L^2 / 4).
const FACE_SEGMENT_M: f64 = 0.05;
/// Segments around a cylinder.
const CYLINDER_SEGMENTS: usize = 64;
/// The face index of what is not a face (the shader gives it the last gain slot).
const NOT_A_FACE: u32 = 0xffff;

/// Bytes of one vertex.
pub const VERTEX_BYTES: usize = 40;

/// Vertices and triangles under construction.
#[derive(Default)]
struct Mesh {
    bytes: Vec<u8>,
    count: u32,
}

impl Mesh {
    fn vertex(&mut self, p: &Point3<f64>, n: &Vector3<f64>, albedo: f64, face: u32) -> u32 {
        for v in [p.x, p.y, p.z, n.x, n.y, n.z, albedo] {
            self.bytes.extend_from_slice(&(v as f32).to_le_bytes());
        }
        self.bytes.extend_from_slice(&face.to_le_bytes());
        self.bytes.extend_from_slice(&[0u8; 8]);
        self.count += 1;
        self.count - 1
    }

    /// A flat quad from corner `o` along `a` and `b`, split into `na` x `nb` cells of two triangles.
    #[allow(clippy::too_many_arguments, reason = "a quad's geometry and material, named at the call")]
    fn grid(
        &mut self,
        out: &mut Vec<u32>,
        o: Point3<f64>,
        a: Vector3<f64>,
        b: Vector3<f64>,
        (na, nb): (usize, usize),
        n: &Vector3<f64>,
        albedo: f64,
        face: u32,
    ) {
        let first = self.count;
        for j in 0..=nb {
            for i in 0..=na {
                let p = o + a * (i as f64 / na as f64) + b * (j as f64 / nb as f64);
                self.vertex(&p, n, albedo, face);
            }
        }
        let at = |i: usize, j: usize| first + (j * (na + 1) + i) as u32;
        for j in 0..nb {
            for i in 0..na {
                out.extend_from_slice(&[
                    at(i, j),
                    at(i + 1, j),
                    at(i + 1, j + 1),
                    at(i, j),
                    at(i + 1, j + 1),
                    at(i, j + 1),
                ]);
            }
        }
    }
}

/// The scene's meshes: vertex bytes (position, normal, material), indices, and the draw items (a face's
/// white print then its markers' black cells; a cylinder's side and caps).
pub fn build_mesh(scene: &SceneGeometry) -> (Vec<u8>, Vec<u32>, Vec<DrawItem>) {
    let mut mesh = Mesh::default();
    let mut indices = Vec::new();
    let mut items = Vec::new();
    for (fi, f) in scene.faces.iter().enumerate() {
        let [u0, u1, v0, v1] = f.rect;
        let o = f.origin + u0 * f.u + v0 * f.v;
        let split = |len: f64| ((len / FACE_SEGMENT_M).ceil() as usize).max(1);
        let n = f.normal();
        let cells = (split(u1 - u0), split(v1 - v0));
        let start = indices.len() as u32;
        mesh.grid(&mut indices, o, (u1 - u0) * f.u, (v1 - v0) * f.v, cells, &n, f.white, fi as u32);
        for &mi in &f.markers {
            let m = &scene.markers[mi];
            // Face (u, v) of marker-local (x, y) in 0..1.
            let Some(inv) = nalgebra::Matrix2::new(m.ax.x, m.ax.y, m.ay.x, m.ay.y).try_inverse() else {
                continue;
            };
            let local = |x: f64, y: f64| {
                let uv = m.c0 + inv * nalgebra::Vector2::new(x, y);
                f.origin + uv.x * f.u + uv.y * f.v
            };
            // Black cells merged into runs along each row (the border rows are one run each).
            let cell = 1.0 / MARKER_CELLS as f64;
            for cy in 0..MARKER_CELLS {
                let mut cx = 0;
                while cx < MARKER_CELLS {
                    if m.cell_is_white(cx, cy) {
                        cx += 1;
                        continue;
                    }
                    let first = cx;
                    while cx < MARKER_CELLS && !m.cell_is_white(cx, cy) {
                        cx += 1;
                    }
                    let o = local(first as f64 * cell, cy as f64 * cell);
                    let a = local(cx as f64 * cell, cy as f64 * cell) - o;
                    let b = local(first as f64 * cell, (cy + 1) as f64 * cell) - o;
                    mesh.grid(&mut indices, o, a, b, (1, 1), &n, f.black, fi as u32);
                }
            }
        }
        let centre = f.origin + 0.5 * (u0 + u1) * f.u + 0.5 * (v0 + v1) * f.v;
        items.push(DrawItem { centre, face: Some(fi), range: start..indices.len() as u32 });
    }
    for c in &scene.cylinders {
        let helper = if c.axis.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        let e1 = c.axis.cross(&helper).normalize();
        let e2 = c.axis.cross(&e1);
        let rings = ((c.length_m / 0.05).ceil() as usize).max(1);
        let radial = |k: usize| {
            let a = std::f64::consts::TAU * k as f64 / CYLINDER_SEGMENTS as f64;
            a.cos() * e1 + a.sin() * e2
        };
        // Flat facets: the vertex shader culls them by their normals, and the front facets of a convex
        // solid never overlap, so no order is needed within it.
        let start = indices.len() as u32;
        for k in 0..CYLINDER_SEGMENTS {
            let (a, b) = (radial(k), radial(k + 1));
            let n = (a + b).normalize();
            let o = c.base + c.radius_m * a;
            let across = c.radius_m * (b - a);
            mesh.grid(&mut indices, o, across, c.length_m * c.axis, (1, rings), &n, c.albedo, NOT_A_FACE);
        }
        for (h, n) in [(0.0, -c.axis), (c.length_m, c.axis)] {
            let centre = mesh.vertex(&(c.base + h * c.axis), &n, c.albedo, NOT_A_FACE);
            let ring = mesh.count;
            for k in 0..CYLINDER_SEGMENTS {
                mesh.vertex(&(c.base + h * c.axis + c.radius_m * radial(k)), &n, c.albedo, NOT_A_FACE);
            }
            for k in 0..CYLINDER_SEGMENTS {
                indices.extend_from_slice(&[
                    centre,
                    ring + k as u32,
                    ring + ((k + 1) % CYLINDER_SEGMENTS) as u32,
                ]);
            }
        }
        let centre = c.base + 0.5 * c.length_m * c.axis;
        items.push(DrawItem { centre, face: None, range: start..indices.len() as u32 });
    }
    (mesh.bytes, indices, items)
}
