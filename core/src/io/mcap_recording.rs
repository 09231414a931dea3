//! The live loop's recordings: MCAP files (zstd chunks, JSON messages with JSON schemas, so Foxglove and
//! the PyPI `mcap` reader open them) written by `record` and `track --record`, read by `export` and by
//! the `mcap:` sources.
//!
//! | topic | schema | one message per |
//! |---|---|---|
//! | `/calibration` | `millpose.Calibration` | recording (first): the calibration.toml text |
//! | `/camera/image` | `foxglove.RawImage` (+ `index`, `device_ts_ns`, `host_ts_ns`, `exposure_us`) | frame, `mono8`, `data` base64 |
//! | `/robot/state` | `millpose.RobotState` | controller message: torques (N m), joint angles (deg) |
//! | `/tracker/pose` | `millpose.TrackerPose` | tracker measurement: `fb_from_tool`, mm and quaternion |
//! | `/pose/lm` | `millpose.LmPose` | frame: the LM `fb_from_tool` (mm, deg) computed live |
//!
//! Every message carries its device sequence number, the device's timestamp and the host's receive time
//! (ns); the MCAP log time is the host time, the publish time the device's. A file cut short (a crash, a
//! kill) is read up to its last whole chunk.

mod guard;
mod messages;
mod replay;

pub use messages::{
    CalibrationMessage, FoxgloveTime, ImageMessage, LmMessage, PoseRow, RobotMessage, TrackerMessage,
    lm_message, robot_message, tracker_message,
};
pub use replay::{
    McapCamera, McapReader, McapRobot, McapTracker, RawMessage, RecordedStreams, SharedRecording,
    measurement, read_calibration, read_streams,
};

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use base64::Engine;
use serde::{Deserialize, Serialize};

use messages::schemas;

use crate::pipeline::FrameEstimate;
use crate::sources::{CameraFrame, RobotState, TrackerMeasurement, nanoseconds};
use crate::{Error, Result};

/// The calibration topic.
pub const CALIBRATION_TOPIC: &str = "/calibration";
/// The camera's images.
pub const IMAGE_TOPIC: &str = "/camera/image";
/// The robot controller's messages.
pub const ROBOT_TOPIC: &str = "/robot/state";
/// The tracker's measurements.
pub const TRACKER_TOPIC: &str = "/tracker/pose";
/// The LM poses computed live.
pub const LM_TOPIC: &str = "/pose/lm";

/// Chunk size: a kill loses at most about this much (a few frames).
const CHUNK_BYTES: u64 = 1 << 20;

/// Messages written per topic.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TopicCounts {
    /// Camera frames.
    pub images: u64,
    /// Robot messages.
    pub robot: u64,
    /// Tracker measurements.
    pub tracker: u64,
    /// LM poses.
    pub lm: u64,
}

/// Writes a recording.
pub struct McapRecorder {
    path: PathBuf,
    writer: ::mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<&'static str, u16>,
    /// Messages written so far.
    pub counts: TopicCounts,
}

impl std::fmt::Debug for McapRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapRecorder").field("path", &self.path).field("counts", &self.counts).finish()
    }
}

fn mcap_error(path: &Path, e: ::mcap::McapError) -> Error {
    Error::config(format!("recording {}", path.display()), e.to_string())
}

impl McapRecorder {
    /// Creates `path` and writes the calibration (a calibration.toml's text, checked here) as its first
    /// message.
    pub fn create(path: &Path, calibration_toml: &str) -> Result<Self> {
        crate::io::calibration::parse(calibration_toml, Path::new("."))
            .map_err(|e| Error::config("the recording's calibration", e))?;
        let file = File::create(path).map_err(|e| Error::io(path, e))?;
        let options = ::mcap::WriteOptions::new()
            .compression(Some(::mcap::Compression::Zstd))
            .chunk_size(Some(CHUNK_BYTES))
            .profile("")
            .library(format!("millpose {}", env!("CARGO_PKG_VERSION")));
        let mut writer = options.create(BufWriter::new(file)).map_err(|e| mcap_error(path, e))?;
        let mut channels = BTreeMap::new();
        for (topic, name, text) in schemas() {
            let schema =
                writer.add_schema(name, "jsonschema", text.as_bytes()).map_err(|e| mcap_error(path, e))?;
            let id = writer
                .add_channel(schema, topic, "json", &BTreeMap::new())
                .map_err(|e| mcap_error(path, e))?;
            channels.insert(topic, id);
        }
        let mut recorder =
            Self { path: path.to_path_buf(), writer, channels, counts: TopicCounts::default() };
        let message = CalibrationMessage {
            format: crate::io::calibration::CALIBRATION_FORMAT.to_string(),
            toml: calibration_toml.to_string(),
        };
        recorder.write(CALIBRATION_TOPIC, 0, 0, 0, &message)?;
        Ok(recorder)
    }

    fn write(
        &mut self,
        topic: &'static str,
        seq: u64,
        host_ns: i64,
        device_ns: i64,
        value: &impl Serialize,
    ) -> Result<()> {
        let data = serde_json::to_vec(value).map_err(|e| Error::config(topic, e.to_string()))?;
        let header = ::mcap::records::MessageHeader {
            channel_id: self.channels[topic],
            sequence: seq as u32,
            log_time: host_ns.max(0) as u64,
            publish_time: device_ns.max(0) as u64,
        };
        self.writer.write_to_known_channel(&header, &data).map_err(|e| mcap_error(&self.path, e))
    }

    /// Writes a camera frame.
    pub fn frame(&mut self, frame: &CameraFrame) -> Result<()> {
        let (host, device) = (nanoseconds(frame.time_s), nanoseconds(frame.device_time_s));
        let view = frame.image.view();
        let mut pixels = Vec::with_capacity(view.width() * view.height());
        for y in 0..view.height() {
            pixels.extend_from_slice(view.row(y));
        }
        let message = ImageMessage {
            timestamp: FoxgloveTime::of(device),
            frame_id: "camera".to_string(),
            width: view.width() as u32,
            height: view.height() as u32,
            encoding: "mono8".to_string(),
            step: view.width() as u32,
            data: base64::engine::general_purpose::STANDARD.encode(&pixels),
            index: frame.index as u64,
            device_ts_ns: device,
            host_ts_ns: host,
            exposure_us: frame.exposure_us,
        };
        self.counts.images += 1;
        self.write(IMAGE_TOPIC, frame.index as u64, host, device, &message)
    }

    /// Writes a robot message.
    pub fn robot(&mut self, state: &RobotState) -> Result<()> {
        let message = robot_message(state);
        self.counts.robot += 1;
        self.write(ROBOT_TOPIC, state.seq, message.host_ts_ns, message.device_ts_ns, &message)
    }

    /// Writes a tracker measurement.
    pub fn tracker(&mut self, m: &TrackerMeasurement) -> Result<()> {
        let message = tracker_message(m);
        self.counts.tracker += 1;
        self.write(TRACKER_TOPIC, m.meas_id, message.host_ts_ns, message.device_ts_ns, &message)
    }

    /// Writes the LM pose of a frame.
    pub fn lm(&mut self, frame: &CameraFrame, estimate: &FrameEstimate) -> Result<()> {
        let message = lm_message(frame, estimate);
        self.counts.lm += 1;
        self.write(LM_TOPIC, frame.index as u64, message.host_ts_ns, message.device_ts_ns, &message)
    }

    /// Ends the recording (its index and summary); returns the counts.
    pub fn finish(mut self) -> Result<TopicCounts> {
        self.writer.finish().map_err(|e| mcap_error(&self.path, e))?;
        Ok(self.counts)
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Isometry3;

    use super::*;
    use crate::image::GrayImage;
    use crate::pipeline::Calibration;
    use crate::sources::{CameraSource, RobotStream};

    #[test]
    fn a_recording_round_trips_and_a_cut_one_reads_to_its_last_chunk() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.mcap");
        let calibration = Calibration {
            camera: crate::camera::Camera::from(&crate::camera::CameraFile {
                width: 320,
                height: 240,
                fx: 100.0,
                fy: 100.0,
                cx: 159.5,
                cy: 119.5,
                skew: 0.0,
                distortion: [0.0; 5],
            }),
            target: crate::target::five_face::FiveFaceConfig::default().build(),
            fb_from_camera: Isometry3::identity(),
            target_from_tool: Isometry3::identity(),
        };
        let text = crate::io::calibration::to_toml(&calibration).unwrap();
        let mut recorder = McapRecorder::create(&path, &text).unwrap();
        let frames = 40;
        for i in 0..frames {
            let mut image = GrayImage::new(320, 240);
            image.data.iter_mut().enumerate().for_each(|(k, p)| *p = ((k * 31 + i * 7) % 251) as u8);
            let frame = CameraFrame {
                index: i,
                time_s: i as f64 * 0.1 + 0.09,
                device_time_s: i as f64 * 0.1,
                exposure_us: 500.0,
                image,
            };
            recorder.frame(&frame).unwrap();
            let state = RobotState {
                seq: i as u64,
                time_s: i as f64 * 0.1,
                device_time_s: 0.0,
                torques_nm: [i as f64; 6],
                joints_rad: None,
                flange_mm_deg: Some([1200.0, 0.0, 1500.0, 0.0, 90.0, 0.0]),
            };
            recorder.robot(&state).unwrap();
        }
        recorder.finish().unwrap();
        let mut camera = McapCamera::open(&path, "mcap:r").unwrap();
        let mut n = 0;
        while let Some(f) = camera.next_frame().unwrap() {
            assert_eq!(f.image.data[5], ((5 * 31 + n * 7) % 251) as u8);
            assert_eq!(f.exposure_us, 500.0);
            n += 1;
        }
        assert_eq!((n, camera.truncated()), (frames, None));
        assert_eq!(read_calibration(&path, "r").unwrap().0.camera, calibration.camera);
        let mut robot = McapRobot::open(&path, "r").unwrap();
        let first = robot.next_state().unwrap().unwrap();
        assert_eq!((first.torques_nm[0], first.flange_mm_deg.map(|f| f[4])), (0.0, Some(90.0)));

        // Cut in the middle: what was before the cut still reads.
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
        let mut camera = McapCamera::open(&cut, "cut").unwrap();
        let mut n = 0;
        while camera.next_frame().unwrap().is_some() {
            n += 1;
        }
        assert!(n < frames, "{n}");
        std::fs::write(&cut, b"not a recording at all").unwrap();
        assert!(McapCamera::open(&cut, "cut").unwrap().next_frame().is_err());
    }
}
