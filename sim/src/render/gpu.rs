//! The wgpu offscreen renderer: no window, no surface. The scene's meshes are uploaded once; a frame is a
//! few jittered render passes in painter's order (see `scene.wgsl`), each copied out, and averaged on the
//! CPU with the static background where nothing covers a sample.
//!
//! Why this shape: in CI it runs on Mesa's CPU rasterisers (lavapipe, llvmpipe), where multisampled and
//! depth attachments and half-float targets cost several milliseconds a frame each, while single-sample
//! 16-bit integer targets and their copies are fast. Painter's order is exact for the target's convex faces
//! and the wedges standing on them; the CPU ray caster in `geometry` is the reference it is tested against.

use std::borrow::Cow;
use std::sync::{Arc, Mutex, mpsc};

use nalgebra::{Isometry3, Point2, Point3, Vector3};

use millpose_core::camera::Camera;

use super::geometry::{MARKER_CELLS, SceneGeometry};
use crate::{Error, Result};

/// Passes (jitter positions and times in the exposure) per frame at most.
pub const MAX_PASSES: usize = 32;
/// Poses over the exposure a frame takes at most.
pub const MAX_POSES: usize = 8;
/// Faces the shader's gain table holds (the last slot is the gain of everything that is not a face).
const MAX_FACES: usize = 63;
const PASS_BYTES: usize = 64 + 5 * 16 + 16 * 16;
const PASS_STRIDE: usize = 512;
/// Nearest depth rendered, m.
const NEAR_M: f64 = 0.02;
/// The longest mesh edge on a face, m: distortion bends a straight 50 mm edge by about 0.01 px at the
/// cameras here (the sag of a segment of L normalised units at height y is about |k1| y L^2 / 4).
const FACE_SEGMENT_M: f64 = 0.05;
/// Segments around a cylinder.
const CYLINDER_SEGMENTS: usize = 64;
const NOT_A_FACE: u32 = 0xffff;
const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R16Uint;
/// Fixed-point scale of the radiance in the target.
const RADIANCE_SCALE: f32 = 32768.0;
/// The clear value: no surface at this sample.
const UNCOVERED: u16 = 65535;

/// What to install when no adapter is found.
const NO_ADAPTER_HELP: &str = "no graphics adapter found for offscreen rendering. On a machine without a GPU install \
     Mesa's CPU drivers: `apt-get install -y mesa-vulkan-drivers libvulkan1` (Vulkan lavapipe) or `apt-get \
     install -y libegl1 libgl1-mesa-dri` (OpenGL llvmpipe); choose one with WGPU_BACKEND=vulkan or \
     WGPU_BACKEND=gl";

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
    pipeline: wgpu::RenderPipeline,
    /// Fills the region with the clear value before each pass.
    cover: wgpu::RenderPipeline,
    group: wgpu::BindGroup,
    passes_buffer: wgpu::Buffer,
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
    errors: Arc<Mutex<Vec<String>>>,
    /// Points whose images bound the scene's (target frame): face corners, cylinder rims.
    hull: Vec<Point3<f64>>,
    /// The region the last frame rendered (outside it the radiance is the background).
    last_region: Option<Region>,
}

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
fn scene_hull(scene: &SceneGeometry) -> Vec<Point3<f64>> {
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
struct DrawItem {
    /// Where its distance to the camera is measured from (target frame).
    centre: Point3<f64>,
    /// The face, for back-face culling.
    face: Option<usize>,
    /// Its indices.
    range: std::ops::Range<u32>,
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer").field("adapter", &self.adapter).field("camera", &self.camera).finish()
    }
}

fn render_error(reason: impl Into<String>) -> Error {
    Error::Render { reason: reason.into() }
}

/// An adapter: of the backends in `WGPU_BACKEND` if it is set, otherwise Vulkan first and OpenGL only when
/// there is no Vulkan adapter (so a machine with lavapipe never starts EGL).
fn request_adapter() -> Result<wgpu::Adapter> {
    let request = |backends: Option<wgpu::Backends>| {
        let mut descriptor = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        if let Some(b) = backends {
            descriptor.backends = b;
        }
        let instance = wgpu::Instance::new(descriptor);
        pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::from_env().unwrap_or_default(),
            force_fallback_adapter: false,
            compatible_surface: None,
            apply_limit_buckets: false,
        }))
    };
    let result = if std::env::var_os("WGPU_BACKEND").is_some() {
        request(None)
    } else {
        request(Some(wgpu::Backends::VULKAN)).or_else(|_| request(Some(wgpu::Backends::all())))
    };
    result.map_err(|e| render_error(format!("{NO_ADAPTER_HELP} ({e})")))
}

/// Names of the adapters this machine offers.
pub fn available_adapters() -> Vec<String> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()))
        .iter()
        .map(|a| {
            let info = a.get_info();
            format!("{} ({:?})", info.name, info.backend)
        })
        .collect()
}

impl Renderer {
    /// Sets up the device (the backend from `WGPU_BACKEND` if set), the pipelines, the scene's meshes and
    /// the background for `camera`.
    pub fn new(camera: &Camera, scene: &SceneGeometry, settings: &RenderSettings) -> Result<Self> {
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
        let (width, height) = (camera.width, camera.height);
        let background = background_image(camera, scene)?;
        let (vertex_bytes, indices, items) = build_mesh(scene);
        if items.len() > 128 {
            return Err(Error::config(
                "target",
                format!("{} faces and cylinders; the renderer orders at most 128", items.len()),
            ));
        }
        let grid_rays = grid_rays(camera);

        let adapter = request_adapter()?;
        let info = adapter.get_info();
        let adapter_name = format!("{} ({:?}, {})", info.name, info.backend, info.driver_info);
        let limits = wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits());
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("millpose renderer"),
            required_features: wgpu::Features::empty(),
            required_limits: limits,
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| render_error(format!("adapter {adapter_name} refused a device: {e}")))?;
        let max_side = device.limits().max_texture_dimension_2d;
        if width > max_side || height > max_side {
            return Err(render_error(format!(
                "{width} x {height} images exceed the adapter's texture limit of {max_side}"
            )));
        }

        // Validation errors become this function's error, never a panic of wgpu's default handler.
        let errors: Arc<Mutex<Vec<String>>> = Arc::default();
        let sink = Arc::clone(&errors);
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut list) = sink.lock() {
                list.push(e.to_string());
            }
        }));
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("scene.wgsl"),
            source: wgpu::ShaderSource::Wgsl(Cow::Borrowed(include_str!("scene.wgsl"))),
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("pass"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: true,
                    min_binding_size: wgpu::BufferSize::new(PASS_BYTES as u64),
                },
                count: None,
            }],
        });
        let passes_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("passes"),
            size: (PASS_STRIDE * MAX_PASSES) as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("pass"),
            layout: &layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &passes_buffer,
                    offset: 0,
                    size: wgpu::BufferSize::new(PASS_BYTES as u64),
                }),
            }],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("scene"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x4];
        let vertex_layout = Some(wgpu::VertexBufferLayout {
            array_stride: VERTEX_BYTES as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &attributes,
        });
        // Two pipelines of the same module into the same target: the scene's, and the triangle that fills
        // the region with the clear value.
        let make_pipeline = |label: &str,
                             layout: &wgpu::PipelineLayout,
                             (vertex, fragment): (&str, &str),
                             buffers: &[Option<wgpu::VertexBufferLayout<'_>>]| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(layout),
                vertex: wgpu::VertexState {
                    module: &module,
                    entry_point: Some(vertex),
                    compilation_options: wgpu::PipelineCompilationOptions::default(),
                    buffers,
                },
                primitive: wgpu::PrimitiveState::default(),
                depth_stencil: None,
                multisample: wgpu::MultisampleState::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &module,
                    entry_point: Some(fragment),
                    compilation_options: wgpu::PipelineCompilationOptions::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: COLOR_FORMAT,
                        blend: None,
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let pipeline = make_pipeline(
            "radiance",
            &pipeline_layout,
            ("project", "radiance"),
            std::slice::from_ref(&vertex_layout),
        );
        let empty_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("cover"),
            bind_group_layouts: &[],
            immediate_size: 0,
        });
        let cover = make_pipeline("cover", &empty_layout, ("cover", "uncovered"), &[]);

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
        let padded_row_bytes =
            (width * 2).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: u64::from(padded_row_bytes) * u64::from(height) * settings.passes as u64,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(render_error(format!("adapter {adapter_name} rejected the renderer's setup: {e}")));
        }
        Ok(Self {
            color_view: color.create_view(&wgpu::TextureViewDescriptor::default()),
            color,
            device,
            queue,
            adapter: adapter_name,
            camera: *camera,
            scene: scene.clone(),
            settings: *settings,
            pipeline,
            cover,
            group,
            passes_buffer,
            vertices,
            indices: index_buffer,
            items,
            grid_rays,
            readback,
            background,
            sums: Vec::new(),
            uncovered: Vec::new(),
            errors,
            hull: scene_hull(scene),
            last_region: None,
        })
    }

    /// The part of the image the scene can cover in any of `poses`: the projected hull with a margin,
    /// clamped to the image; the whole image when a hull point is behind the camera or projects outside
    /// the image (where the lens model may fold back); `None` when nothing can be seen.
    fn region(&self, poses: &[Isometry3<f64>]) -> Option<Region> {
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
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        radiance.clear();
        radiance.extend_from_slice(&self.background);
        self.last_region = self.region(&passes);
        let Some(region) = self.last_region else {
            return Ok(());
        };
        // Only the region the scene can cover is copied back and averaged; the rest is background.
        let row_bytes = (region.width() * 2).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
            * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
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
                pass.set_pipeline(&self.cover);
                pass.draw(0..3, 0..1);
                pass.set_pipeline(&self.pipeline);
                pass.set_bind_group(0, &self.group, &[(k * PASS_STRIDE) as u32]);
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

        let used = passes.len() as u64 * pass_bytes;
        let (sender, receiver) = mpsc::channel();
        self.readback.map_async(wgpu::MapMode::Read, ..used, move |result| {
            // The receiver lives until the poll below returns; a failed send changes nothing.
            let _ = sender.send(result);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| render_error(format!("the device did not finish the frame: {e}")))?;
        receiver
            .recv()
            .map_err(|_| render_error("the readback was never answered"))?
            .map_err(|e| render_error(format!("readback failed: {e}")))?;
        {
            let view = self
                .readback
                .get_mapped_range(..used)
                .map_err(|e| render_error(format!("readback is not mapped: {e}")))?;
            let (rw, rh) = (region.width() as usize, region.height() as usize);
            // Per pixel of the region: the sum of the covered samples' radiance, and how many samples
            // nothing covered.
            self.sums.clear();
            self.sums.resize(rw * rh, 0.0);
            self.uncovered.clear();
            self.uncovered.resize(rw * rh, 0);
            let inv = 1.0 / RADIANCE_SCALE;
            for image in view.chunks_exact(pass_bytes as usize) {
                let rows = image.chunks_exact(row_bytes as usize);
                for ((row, sums), misses) in
                    rows.zip(self.sums.chunks_exact_mut(rw)).zip(self.uncovered.chunks_exact_mut(rw))
                {
                    for ((texel, sum), miss) in
                        row[..2 * rw].chunks_exact(2).zip(sums.iter_mut()).zip(misses.iter_mut())
                    {
                        let v = u16::from_le_bytes([texel[0], texel[1]]);
                        if v == UNCOVERED {
                            *miss += 1;
                        } else {
                            *sum += f32::from(v) * inv;
                        }
                    }
                }
            }
            let n = passes.len() as f32;
            let (x0, y0) = (region.x0 as usize, region.y0 as usize);
            for (j, (sums, misses)) in
                self.sums.chunks_exact(rw).zip(self.uncovered.chunks_exact(rw)).enumerate()
            {
                let start = (y0 + j) * w + x0;
                let out = &mut radiance[start..start + rw];
                let bg = &self.background[start..start + rw];
                for (((o, &sum), &miss), &b) in out.iter_mut().zip(sums).zip(misses).zip(bg) {
                    *o = (sum + f32::from(miss) * b) / n;
                }
            }
            debug_assert_eq!(radiance.len(), w * h);
        }
        self.readback.unmap();
        if let Some(e) = self.errors.lock().ok().and_then(|mut list| list.drain(..).next()) {
            return Err(render_error(format!("the device reported an error: {e}")));
        }
        Ok(())
    }

    /// Painter's order for `camera_from_target`: every item that can be seen, each after everything it
    /// covers. Rays on a 6-pixel grid over `region` (where the scene's hull projects, so the only place two
    /// items can overlap) list what they pass through; each pair of consecutive hits along a ray says which
    /// of the two comes first; a topological sort of those constraints (ties and any cycle broken far to
    /// near by the items' centres) gives the order.
    fn draw_order(&self, camera_from_target: &Isometry3<f64>, region: &Region) -> Vec<usize> {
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

    /// Writes the per-pass uniforms; returns each pass's pose.
    fn upload(&mut self, frame: &FrameScene<'_>) -> Result<Vec<Isometry3<f64>>> {
        let poses = frame.camera_from_target;
        if poses.is_empty() || poses.len() > MAX_POSES {
            return Err(Error::config(
                "frame",
                format!("{} poses over the exposure (1..={MAX_POSES} expected)", poses.len()),
            ));
        }
        if !frame.face_gain.is_empty() && frame.face_gain.len() != self.scene.faces.len() {
            return Err(Error::config(
                "frame.face_gain",
                format!("{} gains for {} faces", frame.face_gain.len(), self.scene.faces.len()),
            ));
        }
        if poses
            .iter()
            .any(|p| !p.translation.vector.iter().chain(p.rotation.coords.iter()).all(|v| v.is_finite()))
        {
            return Err(Error::config("frame", "a pose is not finite"));
        }
        if frame.face_gain.iter().any(|g| !(g.is_finite() && *g >= 0.0)) {
            return Err(Error::config("frame.face_gain", "gains must be finite and not negative"));
        }
        let s = self.settings;
        let light_in_camera = s.light_in_camera.try_normalize(0.0).unwrap_or_else(|| -Vector3::z());
        let passes = s.passes as usize;
        let c = &self.camera;
        let d = c.distortion.to_array();
        let mut bytes = vec![0u8; PASS_STRIDE * passes];
        let mut pass_poses = Vec::with_capacity(passes);
        let time_step = coprime_near(passes, 0.382);
        for k in 0..passes {
            // Times decorrelated from the jitter (another stride through the passes).
            let pose = poses[(k * time_step % passes) * poses.len() / passes];
            pass_poses.push(pose);
            let light = pose.inverse().rotation * light_in_camera;
            let (jx, jy) = jitter(k, passes);
            let mut w = Std140::default();
            let m = pose.to_homogeneous();
            for col in 0..4 {
                w.f32x4([m[(0, col)], m[(1, col)], m[(2, col)], m[(3, col)]]);
            }
            w.f32x4([c.fx, c.fy, c.cx, c.cy]);
            w.f32x4([c.skew, d[0], d[1], d[2]]);
            w.f32x4([d[3], d[4], f64::from(c.width), f64::from(c.height)]);
            w.f32x4([jx, jy, NEAR_M, 0.0]);
            w.f32x4([light.x, light.y, light.z, s.ambient]);
            let mut gains = [s.exposure_gain; 64];
            for (fi, g) in gains.iter_mut().take(self.scene.faces.len()).enumerate() {
                *g *= frame.face_gain.get(fi).copied().unwrap_or(1.0);
            }
            for chunk in gains.chunks_exact(4) {
                w.f32x4([chunk[0], chunk[1], chunk[2], chunk[3]]);
            }
            bytes[k * PASS_STRIDE..k * PASS_STRIDE + w.bytes.len()].copy_from_slice(&w.bytes);
        }
        self.queue.write_buffer(&self.passes_buffer, 0, &bytes);
        Ok(pass_poses)
    }
}

/// The integer in `1..n` nearest `fraction * n` that is coprime with `n` (1 for `n <= 2`).
fn coprime_near(n: usize, fraction: f64) -> usize {
    if n <= 2 {
        return 1;
    }
    let gcd = |mut a: usize, mut b: usize| {
        while b != 0 {
            (a, b) = (b, a % b);
        }
        a
    };
    let target = (fraction * n as f64).round() as usize;
    (0..n)
        .flat_map(|d| [target + d, target.saturating_sub(d)])
        .find(|&s| s >= 1 && s < n && gcd(s, n) == 1)
        .unwrap_or(1)
}

/// Sub-pixel jitter of pass `k` of `n` (pixels, about the pixel centre): a rook pattern, `n` distinct
/// evenly spaced offsets along x and along y, the y order a stride of about 0.618 n through them (a
/// lattice close to the Fibonacci one), so edges of any direction are area-sampled in steps of `1 / n`.
pub fn jitter(k: usize, n: usize) -> (f64, f64) {
    let stride = coprime_near(n, 0.618);
    let x = (k as f64 + 0.5) / n as f64 - 0.5;
    let y = ((k * stride) % n) as f64 + 0.5;
    (x, y / n as f64 - 0.5)
}

/// Spacing of the rays that order the draws, pixels.
const ORDER_GRID_PX: u32 = 6;

/// Rays (camera frame) through a grid of the image, for ordering the draws.
fn grid_rays(camera: &Camera) -> Vec<(Point2<f64>, Vector3<f64>)> {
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

const VERTEX_BYTES: usize = 40;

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
fn build_mesh(scene: &SceneGeometry) -> (Vec<u8>, Vec<u32>, Vec<DrawItem>) {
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

/// Packs values in WGSL's uniform layout (everything here is 16-byte vectors).
#[derive(Default)]
struct Std140 {
    bytes: Vec<u8>,
}

impl Std140 {
    fn f32x4(&mut self, v: [f64; 4]) {
        for x in v {
            self.bytes.extend_from_slice(&(x as f32).to_le_bytes());
        }
    }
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
