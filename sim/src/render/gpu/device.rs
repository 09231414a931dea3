//! The graphics device: an adapter of the backends available (CPU drivers in CI), and errors that become
//! the renderer's instead of panics.

use std::sync::{Arc, Mutex};

use crate::{Error, Result};

/// What to install when no adapter is found.
const NO_ADAPTER_HELP: &str = "no graphics adapter found for offscreen rendering. On a machine without a GPU install \
     Mesa's CPU drivers: `apt-get install -y mesa-vulkan-drivers libvulkan1` (Vulkan lavapipe) or `apt-get \
     install -y libegl1 libgl1-mesa-dri` (OpenGL llvmpipe); choose one with WGPU_BACKEND=vulkan or \
     WGPU_BACKEND=gl";

/// A renderer error.
pub fn render_error(reason: impl Into<String>) -> Error {
    Error::Render { reason: reason.into() }
}

/// An adapter: of the backends in `WGPU_BACKEND` if it is set, otherwise Vulkan first and OpenGL only when
/// there is no Vulkan adapter (so a machine with lavapipe never starts EGL).
pub fn request_adapter() -> Result<wgpu::Adapter> {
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

/// An open device with its queue, the adapter's name, and the validation errors reported outside an
/// error scope.
pub struct Gpu {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The adapter (name, backend, driver).
    pub adapter: String,
    /// Errors the device reported outside an error scope (drained after each frame).
    pub errors: Arc<Mutex<Vec<String>>>,
}

impl Gpu {
    /// A device on an adapter of the machine's, for `width x height` images (checked against the
    /// adapter's texture limit).
    pub fn open(width: u32, height: u32) -> Result<Self> {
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
        // Validation errors become the renderer's error, never a panic of wgpu's default handler.
        let errors: Arc<Mutex<Vec<String>>> = Arc::default();
        let sink = Arc::clone(&errors);
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut list) = sink.lock() {
                list.push(e.to_string());
            }
        }));
        Ok(Self { device, queue, adapter: adapter_name, errors })
    }
}
