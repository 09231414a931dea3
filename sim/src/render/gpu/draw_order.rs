//! Where a frame's scene can be in the image, and the order its items are drawn in (painter's order: exact
//! for the target's convex faces and the wedges standing on them).

use nalgebra::{Isometry3, Point2, Point3, Vector3};

use millpose_core::camera::Camera;

use super::Renderer;
use crate::render::geometry::SceneGeometry;

/// A rectangle of the image, pixels: columns `x0..x1`, rows `y0..y1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Region {
    /// First column.
    pub x0: u32,
    /// First row.
    pub y0: u32,
    /// One past the last column.
    pub x1: u32,
    /// One past the last row.
    pub y1: u32,
}

impl Region {
    /// Columns.
    pub fn width(&self) -> u32 {
        self.x1 - self.x0
    }
    /// Rows.
    pub fn height(&self) -> u32 {
        self.y1 - self.y0
    }
}

/// Pixels beyond the projected hull that a region keeps (jitter, the hull's chords, anti-aliasing).
const REGION_MARGIN_PX: f64 = 3.0;

/// Points bounding the scene: every face's corners and each cylinder's rims (on polygons circumscribing
/// the circles, so that the hull's image covers the cylinder's).
pub fn scene_hull(scene: &SceneGeometry) -> Vec<Point3<f64>> {
    let mut points = Vec::new();
    for f in &scene.faces {
        let [u0, u1, v0, v1] = f.rect;
        for (a, b) in [(u0, v0), (u1, v0), (u1, v1), (u0, v1)] {
            points.push(f.origin + a * f.u + b * f.v);
        }
    }
    const SIDES: usize = 24;
    for c in &scene.cylinders {
        let axis = c.axis.normalize();
        let helper = if axis.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        let e1 = axis.cross(&helper).normalize();
        let e2 = axis.cross(&e1);
        let r = c.radius_m / (std::f64::consts::PI / SIDES as f64).cos();
        for k in 0..SIDES {
            let a = std::f64::consts::TAU * k as f64 / SIDES as f64;
            let rim = r * (a.cos() * e1 + a.sin() * e2);
            points.push(c.base + rim);
            points.push(c.base + c.length_m * axis + rim);
        }
    }
    points
}

/// Something drawn as one unit in painter's order: a face (its white print, then its markers' black cells)
/// or a cylinder.
#[derive(Clone, Debug)]
pub struct DrawItem {
    /// Where its distance to the camera is measured from (target frame).
    pub centre: Point3<f64>,
    /// The face, for back-face culling.
    pub face: Option<usize>,
    /// Its indices.
    pub range: std::ops::Range<u32>,
}

impl Renderer {
    /// The part of the image the scene can cover in any of `poses`: the projected hull with a margin,
    /// clamped to the image; the whole image when a hull point is behind the camera or projects outside
    /// the image (where the lens model may fold back); `None` when nothing can be seen.
    pub(super) fn region(&self, poses: &[Isometry3<f64>]) -> Option<Region> {
        let (w, h) = (f64::from(self.camera.width), f64::from(self.camera.height));
        let whole = Region { x0: 0, y0: 0, x1: self.camera.width, y1: self.camera.height };
        let (mut lo, mut hi) =
            (Point2::new(f64::INFINITY, f64::INFINITY), Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY));
        for pose in poses {
            for p in &self.hull {
                let q = pose * p;
                if q.z <= 1e-6 {
                    return Some(whole);
                }
                let Some(uv) = self.camera.project(&q) else { return Some(whole) };
                if uv.x < -0.5 || uv.y < -0.5 || uv.x > w - 0.5 || uv.y > h - 0.5 {
                    return Some(whole);
                }
                lo = Point2::new(lo.x.min(uv.x), lo.y.min(uv.y));
                hi = Point2::new(hi.x.max(uv.x), hi.y.max(uv.y));
            }
        }
        if !(lo.x.is_finite() && hi.x.is_finite()) {
            return None;
        }
        let clamp = |v: f64, max: u32| v.clamp(0.0, f64::from(max)) as u32;
        let region = Region {
            x0: clamp((lo.x - REGION_MARGIN_PX).floor(), self.camera.width),
            y0: clamp((lo.y - REGION_MARGIN_PX).floor(), self.camera.height),
            x1: clamp((hi.x + REGION_MARGIN_PX).ceil() + 1.0, self.camera.width),
            y1: clamp((hi.y + REGION_MARGIN_PX).ceil() + 1.0, self.camera.height),
        };
        (region.x1 > region.x0 && region.y1 > region.y0).then_some(region)
    }

    /// Painter's order for `camera_from_target`: every item that can be seen, each after everything it
    /// covers. Rays on a 6-pixel grid over `region` (where the scene's hull projects, so the only place two
    /// items can overlap) list what they pass through; each pair of consecutive hits along a ray says which
    /// of the two comes first; a topological sort of those constraints (ties and any cycle broken far to
    /// near by the items' centres) gives the order.
    pub(super) fn draw_order(&self, camera_from_target: &Isometry3<f64>, region: &Region) -> Vec<usize> {
        let n = self.items.len();
        let target_from_camera = camera_from_target.inverse();
        let camera_in_target = target_from_camera * Point3::origin();
        let visible: Vec<bool> = self
            .items
            .iter()
            .map(|item| {
                item.face.is_none_or(|f| {
                    let face = &self.scene.faces[f];
                    face.normal().dot(&(camera_in_target - face.origin)) > 0.0
                })
            })
            .collect();
        let (x0, x1) = (f64::from(region.x0), f64::from(region.x1));
        let (y0, y1) = (f64::from(region.y0), f64::from(region.y1));
        let mut before = vec![0u128; n]; // before[j]: the items that must be drawn before j
        let mut hits = Vec::new();
        for (pixel, ray) in &self.grid_rays {
            if !(pixel.x >= x0 && pixel.x <= x1 && pixel.y >= y0 && pixel.y <= y1) {
                continue;
            }
            self.scene.hits_along(&camera_in_target, &(target_from_camera.rotation * ray), &mut hits);
            if hits.len() < 2 {
                continue;
            }
            hits.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
            for pair in hits.windows(2) {
                let (near, far) = (pair[0].1, pair[1].1);
                if near < n && far < n && near != far {
                    before[near] |= 1u128 << far;
                }
            }
        }
        let distance: Vec<f64> =
            self.items.iter().map(|item| (item.centre - camera_in_target).norm()).collect();
        let mut placed = 0u128;
        let mut order = Vec::with_capacity(n);
        let mut remaining: Vec<usize> = (0..n).filter(|&i| visible[i]).collect();
        let hidden: u128 = (0..n).filter(|&i| !visible[i]).fold(0, |m, i| m | (1u128 << i));
        while !remaining.is_empty() {
            let ready = remaining.iter().copied().filter(|&i| before[i] & !placed & !hidden == 0);
            let pick = ready
                .max_by(|&a, &b| distance[a].total_cmp(&distance[b]))
                .or_else(|| remaining.iter().copied().max_by(|&a, &b| distance[a].total_cmp(&distance[b])));
            let Some(pick) = pick else { break };
            order.push(pick);
            placed |= 1u128 << pick;
            remaining.retain(|&i| i != pick);
        }
        order
    }
}

/// Spacing of the rays that order the draws, pixels.
const ORDER_GRID_PX: u32 = 6;

/// Rays (camera frame) through a grid of the image, for ordering the draws.
pub fn grid_rays(camera: &Camera) -> Vec<(Point2<f64>, Vector3<f64>)> {
    let mut out = Vec::new();
    let half = f64::from(ORDER_GRID_PX - 1) / 2.0;
    for j in (0..camera.height).step_by(ORDER_GRID_PX as usize) {
        for i in (0..camera.width).step_by(ORDER_GRID_PX as usize) {
            let pixel = Point2::new(f64::from(i) + half, f64::from(j) + half);
            if let Some(ray) = camera.unproject(&pixel) {
                out.push((pixel, ray));
            }
        }
    }
    out
}
