//! The wgpu offscreen renderer: no window, no surface. The scene's meshes are uploaded once; a frame is a
//! few jittered render passes in painter's order (see `scene.wgsl`), each copied out, and averaged on the
//! CPU with the static background where nothing covers a sample.
//!
//! Why this shape: in CI it runs on Mesa's CPU rasterisers (lavapipe, llvmpipe), where multisampled and
//! depth attachments and half-float targets cost several milliseconds a frame each, while single-sample
//! 16-bit integer targets and their copies are fast. Painter's order is exact for the target's convex faces
//! and the wedges standing on them; the CPU ray caster in `geometry` is the reference it is tested against.
//!
//! Parts: the device (`device`), the pipelines (`pipelines`), the meshes (`mesh`), the frame's region and
//! draw order (`draw_order`), the per-pass uniforms (`uniforms`), the readback (`readback`).

mod device;
mod draw_order;
mod mesh;
mod pipelines;
mod readback;
mod uniforms;

use std::sync::{Arc, Mutex};

use nalgebra::{Isometry3, Point2, Point3, Vector3};

use millpose_core::camera::Camera;

use super::geometry::SceneGeometry;
use crate::{Error, Result};
use device::{Gpu, render_error};
use draw_order::{DrawItem, grid_rays, item_hulls, scene_hull};
use mesh::{VERTEX_BYTES, build_mesh};
use pipelines::Pipelines;

pub use device::available_adapters;
pub use draw_order::Region;
pub use uniforms::jitter;

/// Passes (jitter positions and times in the exposure) per frame at most.
pub const MAX_PASSES: usize = 32;
/// Poses over the exposure a frame takes at most.
pub const MAX_POSES: usize = 8;
/// Faces the shader's gain table holds (the last slot is the gain of everything that is not a face).
const MAX_FACES: usize = 63;
/// Items painter's order can sort (a bit each in a u128).
const MAX_ITEMS: usize = 128;
/// Bytes of one pass's uniforms, and their stride in the buffer (the dynamic-offset alignment).
const PASS_BYTES: usize = 64 + 5 * 16 + 16 * 16;
const PASS_STRIDE: usize = 512;
/// Nearest depth rendered, m.
const NEAR_M: f64 = 0.02;
const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R16Uint;
/// Fixed-point scale of the radiance in the target.
const RADIANCE_SCALE: f32 = 32768.0;
/// The clear value: no surface at this sample.
const UNCOVERED: u16 = 65535;

/// How the renderer samples and lights the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderSettings {
    /// Passes per frame (1..=32): each has its own sub-pixel jitter and time in the exposure, so a pixel is
    /// area-sampled at `passes` positions (a rook pattern: `passes` distinct offsets along x and along y).
    pub passes: u32,
    /// Direction towards the light in the camera frame (a ring light around the lens: about -z).
    pub light_in_camera: Vector3<f64>,
    /// Share of the light that is ambient (0..1); the rest is Lambertian from `light_in_camera`.
    pub ambient: f64,
    /// Radiance scale of the whole scene (exposure and aperture); 1 saturates white print facing the light at
    /// 0.85 of full scale.
    pub exposure_gain: f64,
}

impl Default for RenderSettings {
    fn default() -> Self {
        Self { passes: 16, light_in_camera: Vector3::new(0.0, 0.0, -1.0), ambient: 0.35, exposure_gain: 1.0 }
    }
}

/// One frame to render: the target's pose over the exposure, and a lighting factor per face.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameScene<'a> {
    /// `camera_from_target` at evenly spaced times over the exposure (1 = no motion blur; at most
    /// [`MAX_POSES`]); the passes spread over them evenly.
    pub camera_from_target: &'a [Isometry3<f64>],
    /// Extra gain per face of the scene (lighting differences between faces; empty = 1 for all).
    pub face_gain: &'a [f64],
}

/// The renderer: owns the device, the pipelines, the meshes and the targets for one camera and one scene.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    adapter: String,
    camera: Camera,
    scene: SceneGeometry,
    settings: RenderSettings,
    pipelines: Pipelines,
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    items: Vec<DrawItem>,
    grid_rays: Vec<(Point2<f64>, Vector3<f64>)>,
    color: wgpu::Texture,
    color_view: wgpu::TextureView,
    readback: wgpu::Buffer,
    background: Vec<f32>,
    sums: Vec<f32>,
    uncovered: Vec<u8>,
    /// One row of a pass's texels, decoded (the readback's scratch).
    texels: Vec<u16>,
    errors: Arc<Mutex<Vec<String>>>,
    /// Points whose images bound the scene's (target frame): face corners, cylinder rims.
    hull: Vec<Point3<f64>>,
    /// The same points item by item, for the draw order's bounds.
    item_hulls: Vec<Vec<Point3<f64>>>,
    /// The region the last frame rendered (outside it the radiance is the background).
    last_region: Option<Region>,
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer").field("adapter", &self.adapter).field("camera", &self.camera).finish()
    }
}

impl Renderer {
    /// Sets up the device (the backend from `WGPU_BACKEND` if set), the pipelines, the scene's meshes and
    /// the background for `camera`.
    pub fn new(camera: &Camera, scene: &SceneGeometry, settings: &RenderSettings) -> Result<Self> {
        validate(camera, scene, settings)?;
        let (width, height) = (camera.width, camera.height);
        // The adapter's limits first, before anything of the image's size is allocated.
        let Gpu { device, queue, adapter, errors } = Gpu::open(width, height)?;
        let readback_bytes =
            u64::from(padded_row_bytes(width)) * u64::from(height) * u64::from(settings.passes);
        let max_buffer = device.limits().max_buffer_size;
        if readback_bytes > max_buffer {
            return Err(Error::config(
                "camera",
                format!(
                    "a {width} x {height} camera rendered with {} passes needs a {readback_bytes}-byte readback \
                     buffer; adapter {adapter} allows {max_buffer} (use fewer [render] passes or a smaller image)",
                    settings.passes
                ),
            ));
        }
        let background = background_image(camera, scene)?;
        let (vertex_bytes, indices, items) = build_mesh(scene);
        if items.len() > MAX_ITEMS {
            return Err(Error::config(
                "target",
                format!("{} faces and cylinders; the renderer orders at most {MAX_ITEMS}", items.len()),
            ));
        }
        let grid_rays = grid_rays(camera);
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let pipelines = Pipelines::new(&device);
        let vertices = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("vertices"),
            size: vertex_bytes.len().max(VERTEX_BYTES) as u64,
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        queue.write_buffer(&vertices, 0, &vertex_bytes);
        let index_bytes: Vec<u8> = indices.iter().flat_map(|i| i.to_le_bytes()).collect();
        let index_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("indices"),
            size: (index_bytes.len().max(4) as u64).next_multiple_of(4),
            usage: wgpu::BufferUsages::INDEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        queue.write_buffer(&index_buffer, 0, &index_bytes);
        let color = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("radiance"),
            size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: COLOR_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: readback_bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(render_error(format!("adapter {adapter} rejected the renderer's setup: {e}")));
        }
        Ok(Self {
            color_view: color.create_view(&wgpu::TextureViewDescriptor::default()),
            color,
            device,
            queue,
            adapter,
            camera: *camera,
            scene: scene.clone(),
            settings: *settings,
            pipelines,
            vertices,
            indices: index_buffer,
            items,
            grid_rays,
            readback,
            background,
            sums: Vec::new(),
            texels: Vec::new(),
            uncovered: Vec::new(),
            errors,
            hull: scene_hull(scene),
            item_hulls: item_hulls(scene),
            last_region: None,
        })
    }

    /// The region of the last frame rendered: outside it the radiance is exactly the background (`None`:
    /// nothing of the scene was in view).
    pub fn last_region(&self) -> Option<Region> {
        self.last_region
    }

    /// The background radiance, row-major.
    pub fn background(&self) -> &[f32] {
        &self.background
    }

    /// The adapter in use (name, backend, driver).
    pub fn adapter(&self) -> &str {
        &self.adapter
    }

    /// The camera it renders for.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The scene it renders.
    pub fn scene(&self) -> &SceneGeometry {
        &self.scene
    }

    /// The settings.
    pub fn settings(&self) -> &RenderSettings {
        &self.settings
    }

    /// Renders one frame into `radiance` (row-major, `width * height` linear values; 1 = saturation).
    pub fn render(&mut self, frame: &FrameScene<'_>, radiance: &mut Vec<f32>) -> Result<()> {
        let passes = self.upload(frame)?;
        radiance.clear();
        radiance.extend_from_slice(&self.background);
        self.last_region = self.region(&passes);
        let Some(region) = self.last_region else {
            return Ok(());
        };
        // Only the region the scene can cover is copied back and averaged; the rest is background.
        let row_bytes = padded_row_bytes(region.width());
        let pass_bytes = u64::from(row_bytes) * u64::from(region.height());
        let mut encoder =
            self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("frame") });
        let order = self.draw_order(&passes[passes.len() / 2], &region);
        for (k, _) in passes.iter().enumerate() {
            {
                let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: None,
                    color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                        view: &self.color_view,
                        depth_slice: None,
                        resolve_target: None,
                        ops: wgpu::Operations {
                            // The region is filled by the cover triangle below; the rest is never read.
                            load: wgpu::LoadOp::Load,
                            store: wgpu::StoreOp::Store,
                        },
                    })],
                    depth_stencil_attachment: None,
                    timestamp_writes: None,
                    occlusion_query_set: None,
                    multiview_mask: None,
                });
                pass.set_scissor_rect(region.x0, region.y0, region.width(), region.height());
                pass.set_pipeline(&self.pipelines.cover);
                pass.draw(0..3, 0..1);
                pass.set_pipeline(&self.pipelines.scene);
                pass.set_bind_group(0, &self.pipelines.group, &[(k * PASS_STRIDE) as u32]);
                pass.set_vertex_buffer(0, self.vertices.slice(..));
                pass.set_index_buffer(self.indices.slice(..), wgpu::IndexFormat::Uint32);
                for &i in &order {
                    pass.draw_indexed(self.items[i].range.clone(), 0, 0..1);
                }
            }
            encoder.copy_texture_to_buffer(
                wgpu::TexelCopyTextureInfo {
                    texture: &self.color,
                    mip_level: 0,
                    origin: wgpu::Origin3d { x: region.x0, y: region.y0, z: 0 },
                    aspect: wgpu::TextureAspect::All,
                },
                wgpu::TexelCopyBufferInfo {
                    buffer: &self.readback,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: k as u64 * pass_bytes,
                        bytes_per_row: Some(row_bytes),
                        rows_per_image: Some(region.height()),
                    },
                },
                wgpu::Extent3d { width: region.width(), height: region.height(), depth_or_array_layers: 1 },
            );
        }
        self.queue.submit([encoder.finish()]);

        self.read_back(passes.len(), &region, row_bytes, pass_bytes, radiance)
    }
}

/// Bytes of a row of `width` 16-bit texels as a texture copy lays them out.
fn padded_row_bytes(width: u32) -> u32 {
    (width * 2).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT
}

/// Checks what the renderer is given, naming the field that is wrong.
fn validate(camera: &Camera, scene: &SceneGeometry, settings: &RenderSettings) -> Result<()> {
    camera.validate().map_err(|reason| Error::InvalidConfig { field: "camera".into(), reason })?;
    if !(1..=MAX_PASSES as u32).contains(&settings.passes) {
        return Err(Error::config(
            "render.passes",
            format!("{} is outside 1..={MAX_PASSES}", settings.passes),
        ));
    }
    if !(0.0..=1.0).contains(&settings.ambient) {
        return Err(Error::config("render.ambient", format!("{} is outside 0..=1", settings.ambient)));
    }
    if !(settings.exposure_gain.is_finite() && settings.exposure_gain > 0.0) {
        return Err(Error::config(
            "render.exposure_gain",
            format!("{} must be positive", settings.exposure_gain),
        ));
    }
    if scene.faces.len() > MAX_FACES {
        return Err(Error::config(
            "target",
            format!(
                "the renderer takes at most {MAX_FACES} marker planes (this target has {})",
                scene.faces.len()
            ),
        ));
    }
    Ok(())
}

/// The background radiance at every pixel centre (static: it is fixed in the camera frame).
fn background_image(camera: &Camera, scene: &SceneGeometry) -> Result<Vec<f32>> {
    let bg = scene.background;
    let mut out = Vec::with_capacity(camera.width as usize * camera.height as usize);
    for j in 0..camera.height {
        for i in 0..camera.width {
            let pixel = Point2::new(f64::from(i), f64::from(j));
            let ray = camera.unproject(&pixel).ok_or_else(|| {
                Error::config(
                    "camera.distortion",
                    format!("the distortion cannot be inverted at pixel ({i}, {j}): the coefficients fold the image"),
                )
            })?;
            out.push(bg.radiance(ray.x, ray.y) as f32);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jitter_is_a_rook_pattern_centred_on_the_pixel() {
        for n in 1..=MAX_PASSES {
            let points: Vec<_> = (0..n).map(|k| jitter(k, n)).collect();
            let (sx, sy) = points.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
            assert!(sx.abs() < 1e-12 && sy.abs() < 1e-12);
            for i in 0..n {
                for j in 0..i {
                    assert!((points[i].0 - points[j].0).abs() > 1e-9);
                    assert!((points[i].1 - points[j].1).abs() > 1e-9);
                }
            }
        }
    }
}
