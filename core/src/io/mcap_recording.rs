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

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use base64::Engine;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

use crate::image::GrayImage;
use crate::pipeline::{Calibration, FrameEstimate};
use crate::pose::XyzRpy;
use crate::sources::{
    CameraFrame, CameraSource, RobotState, RobotStream, TrackerMeasurement, TrackerStatus, TrackerStream,
    check_order, nanoseconds, seconds,
};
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

/// `/calibration`'s message.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationMessage {
    /// `millpose-calibration/1`.
    pub format: String,
    /// The calibration.toml text.
    pub toml: String,
}

/// Foxglove's time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FoxgloveTime {
    /// Seconds.
    pub sec: i64,
    /// Nanoseconds.
    pub nsec: i64,
}

impl FoxgloveTime {
    fn of(ns: i64) -> Self {
        Self { sec: ns.div_euclid(1_000_000_000), nsec: ns.rem_euclid(1_000_000_000) }
    }
}

/// `/camera/image`'s message: Foxglove's RawImage with the frame's counters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImageMessage {
    /// The device timestamp (Foxglove's field).
    pub timestamp: FoxgloveTime,
    /// `camera`.
    pub frame_id: String,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `mono8`.
    pub encoding: String,
    /// Bytes per row.
    pub step: u32,
    /// The pixels, base64.
    pub data: String,
    /// The camera's frame counter.
    pub index: u64,
    /// The camera's timestamp (mid-exposure), ns.
    pub device_ts_ns: i64,
    /// The host's receive time, ns.
    pub host_ts_ns: i64,
    /// The exposure, us.
    pub exposure_us: f64,
}

/// `/robot/state`'s message.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotMessage {
    /// The controller's sequence number.
    pub seq: u64,
    /// The controller's timestamp, ns.
    pub device_ts_ns: i64,
    /// The host's receive time, ns.
    pub host_ts_ns: i64,
    /// Torques tau1..tau6, N m.
    pub torques_nm: [f64; 6],
    /// Joint angles a1..a6, deg, where the source has them.
    pub joints_deg: Option<[f64; 6]>,
}

/// `/tracker/pose`'s message.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackerMessage {
    /// The tracker's measurement id.
    pub meas_id: u64,
    /// The tracker's timestamp, ns.
    pub device_ts_ns: i64,
    /// The host's receive time, ns.
    pub host_ts_ns: i64,
    /// Position of the tool in the fixed base frame, mm.
    pub x_mm: f64,
    /// y, mm.
    pub y_mm: f64,
    /// z, mm.
    pub z_mm: f64,
    /// Orientation quaternion w.
    pub qw: f64,
    /// x.
    pub qx: f64,
    /// y.
    pub qy: f64,
    /// z.
    pub qz: f64,
    /// `ok` or `invalid`.
    pub status: String,
}

/// A pose in the dataset's units: mm and roll, pitch, yaw in degrees.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseRow {
    /// x, mm.
    pub x_mm: f64,
    /// y, mm.
    pub y_mm: f64,
    /// z, mm.
    pub z_mm: f64,
    /// Roll about X, deg.
    pub roll_deg: f64,
    /// Pitch about Y, deg.
    pub pitch_deg: f64,
    /// Yaw about Z, deg.
    pub yaw_deg: f64,
}

impl PoseRow {
    /// From a pose (the dataset's conversion, so rows compare bit for bit with the .mat files).
    pub fn of(pose: &XyzRpy) -> Self {
        let r = pose.to_dataset_row();
        Self { x_mm: r[0], y_mm: r[1], z_mm: r[2], roll_deg: r[3], pitch_deg: r[4], yaw_deg: r[5] }
    }

    /// The dataset row.
    pub fn row(&self) -> [f64; 6] {
        [self.x_mm, self.y_mm, self.z_mm, self.roll_deg, self.pitch_deg, self.yaw_deg]
    }
}

/// `/pose/lm`'s message.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LmMessage {
    /// The frame's counter.
    pub frame_index: u64,
    /// The frame's device timestamp, ns.
    pub device_ts_ns: i64,
    /// The frame's host receive time, ns.
    pub host_ts_ns: i64,
    /// Marker ids detected.
    pub markers: Vec<u32>,
    /// The LM `fb_from_tool`, absent when the frame gave no pose.
    pub fb_from_tool: Option<PoseRow>,
    /// RMS reprojection error, px.
    pub reprojection_rms_px: Option<f64>,
}

fn schema(title: &str, properties: &str) -> String {
    format!(
        r#"{{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"{title}","type":"object","properties":{{{properties}}}}}"#
    )
}

const NUM: &str = r#"{"type":"number"}"#;
const INT: &str = r#"{"type":"integer"}"#;

fn schemas() -> [(&'static str, &'static str, String); 5] {
    let six = r#"{"type":"array","items":{"type":"number"},"minItems":6,"maxItems":6}"#;
    let stamps = format!(r#""device_ts_ns":{INT},"host_ts_ns":{INT}"#);
    let pose = format!(
        r#"{{"type":["object","null"],"properties":{{"x_mm":{NUM},"y_mm":{NUM},"z_mm":{NUM},"roll_deg":{NUM},"pitch_deg":{NUM},"yaw_deg":{NUM}}}}}"#
    );
    [
        (
            CALIBRATION_TOPIC,
            "millpose.Calibration",
            schema("millpose.Calibration", r#""format":{"type":"string"},"toml":{"type":"string"}"#),
        ),
        (
            IMAGE_TOPIC,
            "foxglove.RawImage",
            schema(
                "foxglove.RawImage",
                &format!(
                    r#""timestamp":{{"type":"object","properties":{{"sec":{INT},"nsec":{INT}}}}},"frame_id":{{"type":"string"}},"width":{INT},"height":{INT},"encoding":{{"type":"string"}},"step":{INT},"data":{{"type":"string","contentEncoding":"base64"}},"index":{INT},{stamps},"exposure_us":{NUM}"#
                ),
            ),
        ),
        (
            ROBOT_TOPIC,
            "millpose.RobotState",
            schema(
                "millpose.RobotState",
                &format!(
                    r#""seq":{INT},{stamps},"torques_nm":{six},"joints_deg":{{"type":["array","null"],"items":{{"type":"number"}}}}"#
                ),
            ),
        ),
        (
            TRACKER_TOPIC,
            "millpose.TrackerPose",
            schema(
                "millpose.TrackerPose",
                &format!(
                    r#""meas_id":{INT},{stamps},"x_mm":{NUM},"y_mm":{NUM},"z_mm":{NUM},"qw":{NUM},"qx":{NUM},"qy":{NUM},"qz":{NUM},"status":{{"type":"string","enum":["ok","invalid"]}}"#
                ),
            ),
        ),
        (
            LM_TOPIC,
            "millpose.LmPose",
            schema(
                "millpose.LmPose",
                &format!(
                    r#""frame_index":{INT},{stamps},"markers":{{"type":"array","items":{INT}}},"fb_from_tool":{pose},"reprojection_rms_px":{{"type":["number","null"]}}"#
                ),
            ),
        ),
    ]
}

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
        super::calibration::parse(calibration_toml, Path::new("."))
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
            format: super::calibration::CALIBRATION_FORMAT.to_string(),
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

/// The message of a robot state.
pub fn robot_message(state: &RobotState) -> RobotMessage {
    RobotMessage {
        seq: state.seq,
        device_ts_ns: nanoseconds(state.device_time_s),
        host_ts_ns: nanoseconds(state.time_s),
        torques_nm: state.torques_nm,
        joints_deg: state.joints_rad.map(|j| j.map(f64::to_degrees)),
    }
}

/// The message of a tracker measurement.
pub fn tracker_message(m: &TrackerMeasurement) -> TrackerMessage {
    let t = m.fb_from_tool.translation.vector * 1e3;
    let q = m.fb_from_tool.rotation.quaternion();
    TrackerMessage {
        meas_id: m.meas_id,
        device_ts_ns: nanoseconds(m.device_time_s),
        host_ts_ns: nanoseconds(m.time_s),
        x_mm: t.x,
        y_mm: t.y,
        z_mm: t.z,
        qw: q.w,
        qx: q.i,
        qy: q.j,
        qz: q.k,
        status: match m.status {
            TrackerStatus::Ok => "ok".to_string(),
            TrackerStatus::Invalid => "invalid".to_string(),
        },
    }
}

/// The message of a frame's LM pose.
pub fn lm_message(frame: &CameraFrame, estimate: &FrameEstimate) -> LmMessage {
    LmMessage {
        frame_index: frame.index as u64,
        device_ts_ns: nanoseconds(frame.device_time_s),
        host_ts_ns: nanoseconds(frame.time_s),
        markers: estimate.detected_ids.clone(),
        fb_from_tool: estimate.fb_from_tool.as_ref().map(|p| PoseRow::of(&XyzRpy::from_isometry(p))),
        reprojection_rms_px: estimate.pose.as_ref().map(|p| p.reprojection_rms_px),
    }
}

/// Reads a recording's messages of some topics in file order, stopping quietly at the end of the last
/// whole chunk of a file cut short ([`McapReader::truncated`] says so).
pub struct McapReader {
    name: String,
    messages: ::mcap::io::MessageReader<BufReader<File>>,
    topics: &'static [&'static str],
    truncated: Option<String>,
    finished: bool,
    seen: bool,
}

impl std::fmt::Debug for McapReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapReader").field("name", &self.name).field("topics", &self.topics).finish()
    }
}

/// A message read: its topic and JSON bytes.
pub type RawMessage = (Arc<str>, Vec<u8>);

impl McapReader {
    /// Opens `path` for the messages on `topics`; `name` (the URI or path) names it in messages.
    pub fn open(path: &Path, name: &str, topics: &'static [&'static str]) -> Result<Self> {
        let file = File::open(path)
            .map_err(|e| Error::source(name, format!("cannot open {}: {e}", path.display())))?;
        let options = ::mcap::sans_io::LinearReaderOptions::default().with_skip_end_magic(true);
        let messages = ::mcap::io::MessageReader::new_with_options(BufReader::new(file), options);
        Ok(Self { name: name.to_string(), messages, topics, truncated: None, finished: false, seen: false })
    }

    /// Why the file ended early, if it did (a recording cut short by a crash or a kill).
    pub fn truncated(&self) -> Option<&str> {
        self.truncated.as_deref()
    }

    /// The next message on one of the topics.
    pub fn next_message(&mut self) -> Result<Option<RawMessage>> {
        while !self.finished {
            match self.messages.next() {
                None => self.finished = true,
                Some(Err(e)) => {
                    self.finished = true;
                    if !self.seen {
                        return Err(Error::source(&self.name, format!("not a readable MCAP recording: {e}")));
                    }
                    self.truncated = Some(e.to_string());
                }
                Some(Ok(m)) => {
                    self.seen = true;
                    if self.topics.contains(&m.channel.topic.as_str()) {
                        return Ok(Some((Arc::from(m.channel.topic.as_str()), m.data.into_owned())));
                    }
                }
            }
        }
        Ok(None)
    }
}

fn decode<T: serde::de::DeserializeOwned>(name: &str, topic: &str, data: &[u8]) -> Result<T> {
    serde_json::from_slice(data)
        .map_err(|e| Error::source(name, format!("a {topic} message that cannot be read: {e}")))
}

/// The calibration a recording was made with (its first `/calibration` message), with its text.
pub fn read_calibration(path: &Path, name: &str) -> Result<(Calibration, String)> {
    let mut reader = McapReader::open(path, name, &[CALIBRATION_TOPIC])?;
    let Some((_, data)) = reader.next_message()? else {
        return Err(Error::source(name, format!("no {CALIBRATION_TOPIC} message: not a millpose recording")));
    };
    let message: CalibrationMessage = decode(name, CALIBRATION_TOPIC, &data)?;
    let calibration = super::calibration::parse(&message.toml, Path::new("."))
        .map_err(|e| Error::source(name, format!("its calibration: {e}")))?;
    Ok((calibration, message.toml))
}

/// One pass over a recording shared by the streams read from it (the camera, the robot, the tracker):
/// each chunk is decompressed once, and what one stream reads past is kept for the others (a few messages:
/// the streams are interleaved in time).
pub struct SharedRecording {
    name: String,
    state: std::sync::Mutex<Demux>,
}

struct Demux {
    reader: McapReader,
    queues: BTreeMap<&'static str, std::collections::VecDeque<Vec<u8>>>,
    buffered_bytes: usize,
}

/// The most a shared recording holds for the streams that have not read it yet.
const MAX_BUFFERED_BYTES: usize = 256 << 20;

impl std::fmt::Debug for SharedRecording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SharedRecording").field("name", &self.name).finish()
    }
}

/// The topics a shared recording can serve.
const STREAM_TOPICS: &[&str] = &[IMAGE_TOPIC, ROBOT_TOPIC, TRACKER_TOPIC, LM_TOPIC];

impl SharedRecording {
    /// Opens `path` for the streams on `topics` (a subset of the image, robot, tracker and LM topics).
    pub fn open(path: &Path, name: &str, topics: &[&'static str]) -> Result<Arc<Self>> {
        let queues =
            topics.iter().filter(|t| STREAM_TOPICS.contains(t)).map(|t| (*t, Default::default())).collect();
        let reader = McapReader::open(path, name, STREAM_TOPICS)?;
        Ok(Arc::new(Self {
            name: name.to_string(),
            state: std::sync::Mutex::new(Demux { reader, queues, buffered_bytes: 0 }),
        }))
    }

    /// The name (URI) it was opened with.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Why the file ended early, if it did (known once the reader got there).
    pub fn truncated(&self) -> Option<String> {
        self.lock().reader.truncated().map(str::to_string)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Demux> {
        self.state.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The next message on `topic`.
    pub fn next(&self, topic: &'static str) -> Result<Option<Vec<u8>>> {
        let mut guard = self.lock();
        let state = &mut *guard;
        if let Some(data) = state.queues.get_mut(topic).and_then(std::collections::VecDeque::pop_front) {
            state.buffered_bytes -= data.len();
            return Ok(Some(data));
        }
        while let Some((found, data)) = state.reader.next_message()? {
            if &*found == topic {
                return Ok(Some(data));
            }
            if let Some(queue) = state.queues.get_mut(&*found) {
                state.buffered_bytes += data.len();
                queue.push_back(data);
                if state.buffered_bytes > MAX_BUFFERED_BYTES {
                    return Err(Error::source(
                        &self.name,
                        format!(
                            "no {topic} message within {} MB of the other streams: the recording's streams are not \
                             interleaved in time (or {topic} ended long before them)",
                            MAX_BUFFERED_BYTES >> 20
                        ),
                    ));
                }
            }
        }
        Ok(None)
    }
}

/// The `mcap:` camera: the recorded frames.
#[derive(Debug)]
pub struct McapCamera {
    shared: Arc<SharedRecording>,
    previous: Option<f64>,
}

impl McapCamera {
    /// Replays the frames of `path`.
    pub fn open(path: &Path, name: &str) -> Result<Self> {
        Ok(Self::shared(SharedRecording::open(path, name, &[IMAGE_TOPIC])?))
    }

    /// Replays its stream from a recording shared with other streams.
    pub fn shared(shared: Arc<SharedRecording>) -> Self {
        Self { shared, previous: None }
    }

    /// Why the file ended early, if it did.
    pub fn truncated(&self) -> Option<String> {
        self.shared.truncated()
    }
}

impl CameraSource for McapCamera {
    fn next_frame(&mut self) -> Result<Option<CameraFrame>> {
        let Some(data) = self.shared.next(IMAGE_TOPIC)? else { return Ok(None) };
        let name = self.shared.name();
        let m: ImageMessage = decode(name, IMAGE_TOPIC, &data)?;
        let bad = |reason: String| Error::source(name, format!("frame {}: {reason}", m.index));
        if m.encoding != "mono8" || m.step != m.width {
            return Err(bad(format!(
                "encoding {} with step {}, expected mono8 rows of the width",
                m.encoding, m.step
            )));
        }
        let pixels = base64::engine::general_purpose::STANDARD
            .decode(m.data.as_bytes())
            .map_err(|e| bad(format!("image data: {e}")))?;
        let (w, h) = (m.width as usize, m.height as usize);
        if pixels.len() != w * h {
            return Err(bad(format!("{} bytes of pixels for {w} x {h}", pixels.len())));
        }
        let mut image = GrayImage::new(w, h);
        image.data = pixels;
        let time_s = seconds(m.host_ts_ns);
        check_order(name, &format!("frame {}", m.index), &mut self.previous, time_s)?;
        Ok(Some(CameraFrame {
            index: m.index as usize,
            time_s,
            device_time_s: seconds(m.device_ts_ns),
            exposure_us: m.exposure_us,
            image,
        }))
    }
}

/// The `mcap:` robot: the recorded controller messages.
#[derive(Debug)]
pub struct McapRobot {
    shared: Arc<SharedRecording>,
    previous: Option<f64>,
}

impl McapRobot {
    /// Replays the robot messages of `path`.
    pub fn open(path: &Path, name: &str) -> Result<Self> {
        Ok(Self::shared(SharedRecording::open(path, name, &[ROBOT_TOPIC])?))
    }

    /// Replays its stream from a recording shared with other streams.
    pub fn shared(shared: Arc<SharedRecording>) -> Self {
        Self { shared, previous: None }
    }
}

impl RobotStream for McapRobot {
    fn next_state(&mut self) -> Result<Option<RobotState>> {
        let Some(data) = self.shared.next(ROBOT_TOPIC)? else { return Ok(None) };
        let state = robot_state(self.shared.name(), &data)?;
        check_order(
            self.shared.name(),
            &format!("robot message {}", state.seq),
            &mut self.previous,
            state.time_s,
        )?;
        Ok(Some(state))
    }
}

/// A `/robot/state` message's state (checked).
fn robot_state(name: &str, data: &[u8]) -> Result<RobotState> {
    let m: RobotMessage = decode(name, ROBOT_TOPIC, data)?;
    if let Some(v) = m.torques_nm.iter().chain(m.joints_deg.iter().flatten()).find(|v| !v.is_finite()) {
        return Err(Error::source(name, format!("robot message {}: value {v}", m.seq)));
    }
    Ok(RobotState {
        seq: m.seq,
        time_s: seconds(m.host_ts_ns),
        device_time_s: seconds(m.device_ts_ns),
        torques_nm: m.torques_nm,
        joints_rad: m.joints_deg.map(|j| j.map(f64::to_radians)),
    })
}

/// The `mcap:` tracker: the recorded measurements.
#[derive(Debug)]
pub struct McapTracker {
    shared: Arc<SharedRecording>,
    previous: Option<f64>,
}

impl McapTracker {
    /// Replays the tracker measurements of `path`.
    pub fn open(path: &Path, name: &str) -> Result<Self> {
        Ok(Self::shared(SharedRecording::open(path, name, &[TRACKER_TOPIC])?))
    }

    /// Replays its stream from a recording shared with other streams.
    pub fn shared(shared: Arc<SharedRecording>) -> Self {
        Self { shared, previous: None }
    }
}

/// A tracker message as a measurement (checked).
pub fn measurement(name: &str, m: &TrackerMessage) -> Result<TrackerMeasurement> {
    let bad = |reason: String| Error::source(name, format!("tracker measurement {}: {reason}", m.meas_id));
    let values = [m.x_mm, m.y_mm, m.z_mm, m.qw, m.qx, m.qy, m.qz];
    if let Some(v) = values.iter().find(|v| !v.is_finite()) {
        return Err(bad(format!("value {v}")));
    }
    let q = Quaternion::new(m.qw, m.qx, m.qy, m.qz);
    if (q.norm() - 1.0).abs() > 1e-3 {
        return Err(bad(format!("quaternion of length {:.6}", q.norm())));
    }
    let status = match m.status.as_str() {
        "ok" => TrackerStatus::Ok,
        "invalid" => TrackerStatus::Invalid,
        other => return Err(bad(format!("status {}", crate::limits::shown(other)))),
    };
    Ok(TrackerMeasurement {
        meas_id: m.meas_id,
        time_s: seconds(m.host_ts_ns),
        device_time_s: seconds(m.device_ts_ns),
        fb_from_tool: Isometry3::from_parts(
            Translation3::new(m.x_mm * 1e-3, m.y_mm * 1e-3, m.z_mm * 1e-3),
            UnitQuaternion::from_quaternion(q),
        ),
        status,
    })
}

impl TrackerStream for McapTracker {
    fn next_measurement(&mut self) -> Result<Option<TrackerMeasurement>> {
        let Some(data) = self.shared.next(TRACKER_TOPIC)? else { return Ok(None) };
        let name = self.shared.name();
        let m: TrackerMessage = decode(name, TRACKER_TOPIC, &data)?;
        let measurement = measurement(name, &m)?;
        check_order(
            name,
            &format!("tracker measurement {}", m.meas_id),
            &mut self.previous,
            measurement.time_s,
        )?;
        Ok(Some(measurement))
    }
}

/// What `export` needs of a recording, read in one pass: its LM poses, robot states and tracker measurements.
#[derive(Clone, Debug, Default)]
pub struct RecordedStreams {
    /// The LM poses.
    pub lm: Vec<LmMessage>,
    /// The robot's states.
    pub robot: Vec<RobotState>,
    /// The tracker's measurements.
    pub tracker: Vec<TrackerMeasurement>,
    /// Why the file ended early, if it did.
    pub truncated: Option<String>,
}

/// Reads a recording's LM poses, robot states and tracker measurements in one pass (each checked, host
/// times in order).
pub fn read_streams(path: &Path, name: &str) -> Result<RecordedStreams> {
    let mut reader = McapReader::open(path, name, &[LM_TOPIC, ROBOT_TOPIC, TRACKER_TOPIC])?;
    let mut out = RecordedStreams::default();
    let (mut robot_time, mut tracker_time, mut lm_time) = (None, None, None);
    while let Some((topic, data)) = reader.next_message()? {
        match &*topic {
            LM_TOPIC => {
                let m = decode::<LmMessage>(name, LM_TOPIC, &data)?;
                check_order(
                    name,
                    &format!("LM pose of frame {}", m.frame_index),
                    &mut lm_time,
                    seconds(m.host_ts_ns),
                )?;
                out.lm.push(m);
            }
            ROBOT_TOPIC => {
                let state = robot_state(name, &data)?;
                check_order(name, &format!("robot message {}", state.seq), &mut robot_time, state.time_s)?;
                out.robot.push(state);
            }
            _ => {
                let m = measurement(name, &decode::<TrackerMessage>(name, TRACKER_TOPIC, &data)?)?;
                check_order(
                    name,
                    &format!("tracker measurement {}", m.meas_id),
                    &mut tracker_time,
                    m.time_s,
                )?;
                out.tracker.push(m);
            }
        }
    }
    out.truncated = reader.truncated().map(str::to_string);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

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
        assert_eq!(robot.next_state().unwrap().map(|s| s.torques_nm[0]), Some(0.0));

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
