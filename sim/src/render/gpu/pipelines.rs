//! The render pipelines: the scene's, which shades every surface into the 16-bit radiance target, and the
//! cover that fills a frame's region with the clear value first; their shared uniforms.

use std::borrow::Cow;

use super::mesh::VERTEX_BYTES;
use super::{COLOR_FORMAT, MAX_PASSES, PASS_BYTES, PASS_STRIDE};

/// The pipelines and their per-pass uniform buffer.
pub struct Pipelines {
    /// Draws the scene's meshes.
    pub scene: wgpu::RenderPipeline,
    /// Fills the region with the clear value before each pass.
    pub cover: wgpu::RenderPipeline,
    /// Binds the per-pass uniforms (a dynamic offset per pass).
    pub group: wgpu::BindGroup,
    /// The per-pass uniforms, one stride of the dynamic offset apart.
    pub passes: wgpu::Buffer,
}

impl Pipelines {
    /// Both pipelines of `scene.wgsl` on `device`.
    pub fn new(device: &wgpu::Device) -> Self {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("scene.wgsl"),
            source: wgpu::ShaderSource::Wgsl(Cow::Borrowed(include_str!("../scene.wgsl"))),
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
        Self { scene: pipeline, cover, group, passes: passes_buffer }
    }
}
