//! `genicam:NAME`: a GenICam camera (USB3 Vision or GigE Vision) through libaravis, the system's library
//! (Debian `libaravis-dev`), behind the `genicam` cargo feature. NAME is the device id aravis lists
//! (`arv-tool-0.8`; e.g. `Basler-21234567`, `Aravis-Fake-GV01`), or `first` for the first camera found.
//!
//! The camera is set up on the link's thread: the region (`width`, `height`, centred unless `x`, `y` say
//! where; from the calibration when `record` or `track` have one), the pixel format (`format=Mono8` or
//! `Mono12`, which is scaled to 8 bits), the frame rate (`fps`) and the exposure (`exposure_us`), where
//! given. Frames are delivered with the camera's frame id (its gaps are dropped frames, the 16-bit GigE
//! Vision block id unwrapped), its timestamp as the device time, and the host's monotonic time when the
//! buffer came out of the stream.
//!
//! Counters: `frames`, `dropped` (frame ids skipped), `incomplete` (buffers with missing packets or timed
//! out inside the camera's stream: not delivered), `timeouts` (no buffer within 1 s), and the stream's own
//! `stream_completed`, `stream_failures`, `stream_underruns` at the end. The stream ends when no frame has
//! come for `timeout_s` (5 s).

use aravis::prelude::*;

use super::GenicamOptions;
use super::pump::{Link, Pump};
use crate::clock::host_now_s;
use crate::image::GrayImage;
use crate::sources::{CameraFrame, CameraSource, LinkReport};

/// A GenICam camera's frames.
pub struct GenicamCamera {
    pump: Pump<CameraFrame>,
}

impl GenicamCamera {
    /// Opens the camera and starts acquiring; `uri` names it in messages. A camera that cannot be opened
    /// or set up is the first frame's error.
    pub fn open(options: GenicamOptions, uri: &str) -> crate::Result<Self> {
        // Few frames wait: a consumer that falls behind loses frames (counted), it does not queue them.
        Ok(Self { pump: Pump::spawn(uri, 16, move |link| acquire(link, &options))? })
    }
}

impl CameraSource for GenicamCamera {
    fn next_frame(&mut self) -> crate::Result<Option<CameraFrame>> {
        self.pump.next_message()
    }

    fn link_report(&self) -> Option<LinkReport> {
        Some(self.pump.report())
    }
}

/// aravis's device list: it may be initialised once per process, and a camera opened before the list was
/// made streams nothing (seen with the fake GigE Vision camera).
static ARAVIS: std::sync::Mutex<Option<aravis::Aravis>> = std::sync::Mutex::new(None);

/// The ids of the cameras aravis finds now.
fn device_ids() -> Result<Vec<String>, String> {
    let mut aravis = ARAVIS.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    if aravis.is_none() {
        *aravis =
            Some(aravis::Aravis::initialize().map_err(|_| "aravis was initialised elsewhere".to_string())?);
    }
    Ok(aravis
        .as_ref()
        .map(|a| a.get_device_list().into_iter().map(|d| d.id.to_string_lossy().into_owned()).collect())
        .unwrap_or_default())
}

fn acquire(link: &Link<CameraFrame>, o: &GenicamOptions) -> Result<(), String> {
    let which = o.name.clone().unwrap_or_else(|| "the first camera".to_string());
    let ids = device_ids()?;
    match &o.name {
        Some(name) if !ids.contains(name) => {
            return Err(format!(
                "cannot open {name}: aravis finds {} (arv-tool-0.8 lists them)",
                if ids.is_empty() { "no camera".to_string() } else { ids.join(", ") }
            ));
        }
        None if ids.is_empty() => return Err("cannot open a camera: aravis finds none".to_string()),
        _ => {}
    }
    let camera = aravis::Camera::new(o.name.as_deref()).map_err(|e| {
        format!("cannot open {which}: {e} (arv-tool-0.8 lists the cameras aravis sees, by id)")
    })?;
    let step =
        |what: &str, r: Result<(), aravis::glib::Error>| r.map_err(|e| format!("{which}: {what}: {e}"));
    step(
        "pixel format",
        camera.set_pixel_format(if o.mono12 {
            aravis::PixelFormat::MONO_12
        } else {
            aravis::PixelFormat::MONO_8
        }),
    )?;
    if let Some((w, h)) = o.size {
        let (sw, sh) = camera.sensor_size().map_err(|e| format!("{which}: the sensor's size: {e}"))?;
        let (sw, sh) = (usize::try_from(sw).unwrap_or(0), usize::try_from(sh).unwrap_or(0));
        if w > sw || h > sh {
            return Err(format!("{which}: a {w} x {h} region does not fit its {sw} x {sh} sensor"));
        }
        let (x, y) = o.offset.unwrap_or(((sw - w) / 2, (sh - h) / 2));
        let int = |v: usize| i32::try_from(v).unwrap_or(i32::MAX);
        step("region", camera.set_region(int(x), int(y), int(w), int(h)))?;
    }
    if let Some(fps) = o.fps {
        step("frame rate", camera.set_frame_rate(fps))?;
    }
    if let Some(us) = o.exposure_us {
        step("exposure", camera.set_exposure_time(us))?;
    }
    let exposure_us = camera.exposure_time().unwrap_or(0.0);
    let payload = camera.payload().map_err(|e| format!("{which}: the payload size: {e}"))?;
    let stream = camera.create_stream().map_err(|e| format!("{which}: cannot open its stream: {e}"))?;
    for _ in 0..8 {
        stream.push_buffer(aravis::Buffer::new_allocate(payload as usize));
    }
    step("start", camera.start_acquisition())?;
    let mut last_id: Option<u64> = None;
    let mut index: u64 = 0;
    let mut silent_since = std::time::Instant::now();
    let result = loop {
        if link.stopped() {
            break Ok(());
        }
        let Some(buffer) = stream.timeout_pop_buffer(1_000_000) else {
            link.count("timeouts", 1);
            if silent_since.elapsed().as_secs_f64() > o.timeout_s {
                link.note(format!("no frame for {} s: the stream ended", o.timeout_s));
                break Ok(());
            }
            continue;
        };
        let t_in = host_now_s();
        silent_since = std::time::Instant::now();
        if buffer.status() != aravis::BufferStatus::Success {
            link.count("incomplete", 1);
            stream.push_buffer(buffer);
            continue;
        }
        let id = buffer.frame_id();
        // GigE Vision's 16-bit block id wraps from 65535 to 1.
        let step = match last_id {
            None => 0,
            Some(l) if id > l => id - l,
            Some(l) if l > 60_000 && id < 5_000 => (65_535 - l) + id,
            Some(_) => 1,
        };
        if last_id.is_some() {
            link.count("dropped", step.saturating_sub(1));
            index += step.max(1);
        }
        last_id = Some(id);
        let (w, h) = (buffer.image_width(), buffer.image_height());
        let (w, h) = (usize::try_from(w).unwrap_or(0), usize::try_from(h).unwrap_or(0));
        let raw = buffer.image_data();
        let device_time_s = buffer.timestamp() as f64 * 1e-9;
        stream.push_buffer(buffer);
        let data: Vec<u8> = if o.mono12 {
            raw.chunks_exact(2).map(|p| (u16::from_le_bytes([p[0], p[1]]) >> 4) as u8).collect()
        } else {
            raw
        };
        if w == 0 || h == 0 || data.len() < w * h {
            link.count("incomplete", 1);
            continue;
        }
        let image = GrayImage { width: w, height: h, data: data[..w * h].to_vec() };
        link.count("frames", 1);
        let frame = CameraFrame {
            index: usize::try_from(index).unwrap_or(usize::MAX),
            time_s: t_in,
            device_time_s,
            exposure_us,
            image,
        };
        if !link.deliver(frame) {
            break Ok(());
        }
    };
    let _ = camera.stop_acquisition();
    let (completed, failures, underruns) = stream.statistics();
    let mut report = link.report();
    report.counts.insert("stream_completed".to_string(), completed);
    report.counts.insert("stream_failures".to_string(), failures);
    report.counts.insert("stream_underruns".to_string(), underruns);
    result
}
