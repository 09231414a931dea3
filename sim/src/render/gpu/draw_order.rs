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
    item_hulls(scene).into_iter().flatten().collect()
}

/// [`scene_hull`] item by item (faces, then cylinders): each item lies inside the convex hull of its
/// points.
pub fn item_hulls(scene: &SceneGeometry) -> Vec<Vec<Point3<f64>>> {
    let mut hulls = Vec::new();
    for f in &scene.faces {
        let [u0, u1, v0, v1] = f.rect;
        hulls.push(
            [(u0, v0), (u1, v0), (u1, v1), (u0, v1)].map(|(a, b)| f.origin + a * f.u + b * f.v).to_vec(),
        );
    }
    const SIDES: usize = 24;
    for c in &scene.cylinders {
        let mut points = Vec::with_capacity(2 * SIDES);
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
        hulls.push(points);
    }
    hulls
}

/// Normalised image units an item's bounds are widened by, so that rounding never leaves out a ray that
/// grazes its edge (about 1e-3 px at the cameras here).
const BOUNDS_MARGIN: f64 = 1e-6;

/// The bounds in the normalised image plane (x0, y0, x1, y1) of each item's hull seen at
/// `camera_from_target`; unbounded where a hull point is not in front of the camera. A convex solid in
/// front of the camera projects inside the convex hull of its vertices' projections, so a ray outside an
/// item's bounds cannot meet it.
fn item_bounds(hulls: &[Vec<Point3<f64>>], camera_from_target: &Isometry3<f64>) -> Vec<[f64; 4]> {
    const UNBOUNDED: [f64; 4] = [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::INFINITY];
    hulls
        .iter()
        .map(|hull| {
            let mut b = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
            for p in hull {
                let q = camera_from_target * p;
                if q.z <= 1e-9 {
                    return UNBOUNDED;
                }
                let (x, y) = (q.x / q.z, q.y / q.z);
                b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
            }
            [b[0] - BOUNDS_MARGIN, b[1] - BOUNDS_MARGIN, b[2] + BOUNDS_MARGIN, b[3] + BOUNDS_MARGIN]
        })
        .collect()
}

/// Whether `bounds` ([`item_bounds`]) hold the ray `ray` (camera frame); every bound holds a ray that does
/// not point ahead of the camera.
fn holds(bounds: &[f64; 4], ray: &Vector3<f64>) -> bool {
    if ray.z <= 0.0 {
        return true;
    }
    let (x, y) = (ray.x / ray.z, ray.y / ray.z);
    x >= bounds[0] && x <= bounds[2] && y >= bounds[1] && y <= bounds[3]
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
    /// items can overlap) list what they pass through (testing only the items whose bounds in the image
    /// hold the ray, and no ray that fewer than two items' bounds hold: those add no constraint); each pair
    /// of consecutive hits along a ray says which of the two comes first; a topological sort of those
    /// constraints (ties and any cycle broken far to near by the items' centres) gives the order.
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
        let bounds = item_bounds(&self.item_hulls, camera_from_target);
        let mut hits = Vec::new();
        for (pixel, ray) in &self.grid_rays {
            if !(pixel.x >= x0 && pixel.x <= x1 && pixel.y >= y0 && pixel.y <= y1) {
                continue;
            }
            let mut among = 0u128;
            for (i, b) in bounds.iter().enumerate() {
                if holds(b, ray) {
                    among |= 1u128 << i;
                }
            }
            if among.count_ones() < 2 {
                continue;
            }
            let d = target_from_camera.rotation * ray;
            self.scene.hits_along(&camera_in_target, &d, |i| i < 128 && among & (1u128 << i) != 0, &mut hits);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::geometry::{BodyConfig, Cylinder};
    use millpose_core::target::five_face::FiveFaceConfig;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn every_item_a_ray_meets_holds_the_ray_in_its_bounds() {
        let target = FiveFaceConfig::default().build();
        let mut scene = SceneGeometry::from_target(&target, &BodyConfig::default()).unwrap();
        // A spindle standing on the top face, as the cell mounts one.
        scene.cylinders.push(Cylinder {
            base: Point3::new(0.0, 0.0, 0.2),
            axis: Vector3::z(),
            length_m: 0.3,
            radius_m: 0.06,
            albedo: 0.5,
        });
        let hulls = item_hulls(&scene);
        assert_eq!(hulls.len(), scene.faces.len() + scene.cylinders.len());
        let (mut rays, mut met) = (0, 0);
        for k in 0..24 {
            // The camera 0.8 m from the target's centre, around and above it, looking at it.
            let a = std::f64::consts::TAU * k as f64 / 24.0;
            let eye = Point3::new(0.8 * a.cos(), 0.8 * a.sin(), 0.1 + 0.05 * k as f64);
            let look = UnitQuaternion::face_towards(&(Point3::new(0.0, 0.0, 0.1) - eye), &Vector3::z());
            let target_from_camera = Isometry3::from_parts(Translation3::from(eye.coords), look);
            let bounds = item_bounds(&hulls, &target_from_camera.inverse());
            let mut hits = Vec::new();
            for i in -40..=40 {
                for j in -40..=40 {
                    let ray = Vector3::new(f64::from(i) * 0.006, f64::from(j) * 0.006, 1.0);
                    let d = target_from_camera.rotation * ray;
                    scene.hits_along(&eye, &d, |_| true, &mut hits);
                    rays += 1;
                    for &(_, item) in &hits {
                        met += 1;
                        assert!(bounds[item][2].is_finite(), "the whole scene is in front of the camera");
                        assert!(holds(&bounds[item], &ray), "{k} {i} {j}");
                    }
                }
            }
        }
        // The rays met items often enough for the check to mean something.
        assert!(met > rays / 4, "{met} hits of {rays} rays");
    }
}
