//! Reading recordings: messages in file order (to the last whole chunk of a file cut short), one pass shared
//! by the streams read from a file, and the `mcap:` camera, robot and tracker sources.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufReader;
use std::path::Path;
use std::sync::Arc;

use base64::Engine;

use super::messages::{CalibrationMessage, ImageMessage, LmMessage, RobotMessage, TrackerMessage};
use super::{CALIBRATION_TOPIC, IMAGE_TOPIC, LM_TOPIC, ROBOT_TOPIC, TRACKER_TOPIC};
use crate::image::GrayImage;
use crate::pipeline::Calibration;
use crate::sources::{
    CameraFrame, CameraSource, RobotState, RobotStream, TrackerMeasurement, TrackerStatus, TrackerStream,
    check_order, pose_from_mm_quaternion, seconds,
};
use crate::{Error, Result};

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
        super::guard::check_records(path).map_err(|e| {
            Error::source(name, format!("{} is not a readable MCAP file: {e}", path.display()))
        })?;
        let options = ::mcap::sans_io::LinearReaderOptions::default()
            .with_skip_end_magic(true)
            // A chunk's CRC is checked before any record in it is parsed: the mcap crate allocates what a
            // string's length field says, so a corrupted chunk must not reach its parser.
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(crate::limits::MAX_MCAP_RECORD_BYTES);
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
    let calibration = crate::io::calibration::parse(&message.toml, Path::new("."))
        .map_err(|e| Error::source(name, format!("its calibration: {e}")))?;
    Ok((calibration, message.toml))
}

/// One pass over a recording shared by the streams read from it (the camera, the robot, the tracker):
/// each chunk is decompressed once, and what one stream reads past is kept for the others (a few messages:
/// the streams are interleaved in time).
pub struct SharedRecording {
    name: String,
    /// The file: held while a stream reads on (decompressing a chunk takes a millisecond or more)...
    reader: std::sync::Mutex<McapReader>,
    /// ... and the messages read for the other streams, held only to push or pop one: a stream whose
    /// message is already read does not wait for another's decompression.
    queues: std::sync::Mutex<Demux>,
}

struct Demux {
    queues: BTreeMap<&'static str, std::collections::VecDeque<Vec<u8>>>,
    buffered_bytes: usize,
}

impl Demux {
    /// The next message queued for `topic`.
    fn pop(&mut self, topic: &str) -> Option<Vec<u8>> {
        let data = self.queues.get_mut(topic).and_then(std::collections::VecDeque::pop_front)?;
        self.buffered_bytes -= data.len();
        Some(data)
    }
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
            reader: std::sync::Mutex::new(reader),
            queues: std::sync::Mutex::new(Demux { queues, buffered_bytes: 0 }),
        }))
    }

    /// The name (URI) it was opened with.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Why the file ended early, if it did (known once the reader got there).
    pub fn truncated(&self) -> Option<String> {
        self.reader().truncated().map(str::to_string)
    }

    fn reader(&self) -> std::sync::MutexGuard<'_, McapReader> {
        self.reader.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn queues(&self) -> std::sync::MutexGuard<'_, Demux> {
        self.queues.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The next message on `topic`.
    pub fn next(&self, topic: &'static str) -> Result<Option<Vec<u8>>> {
        if let Some(data) = self.queues().pop(topic) {
            return Ok(Some(data));
        }
        // Locks are taken reader first, then queues, never the other way round.
        let mut reader = self.reader();
        // Another stream may have read this one's message while it waited for the reader.
        if let Some(data) = self.queues().pop(topic) {
            return Ok(Some(data));
        }
        while let Some((found, data)) = reader.next_message()? {
            if &*found == topic {
                return Ok(Some(data));
            }
            let mut guard = self.queues();
            let state = &mut *guard;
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
    let values =
        m.torques_nm.iter().chain(m.joints_deg.iter().flatten()).chain(m.flange_mm_deg.iter().flatten());
    if let Some(v) = values.clone().find(|v| !v.is_finite()) {
        return Err(Error::source(name, format!("robot message {}: value {v}", m.seq)));
    }
    Ok(RobotState {
        seq: m.seq,
        time_s: seconds(m.host_ts_ns),
        device_time_s: seconds(m.device_ts_ns),
        torques_nm: m.torques_nm,
        joints_rad: m.joints_deg.map(|j| j.map(f64::to_radians)),
        flange_mm_deg: m.flange_mm_deg,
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
    let fb_from_tool =
        pose_from_mm_quaternion([m.x_mm, m.y_mm, m.z_mm], [m.qw, m.qx, m.qy, m.qz]).map_err(bad)?;
    let status = [TrackerStatus::Ok, TrackerStatus::Invalid]
        .into_iter()
        .find(|s| s.name() == m.status)
        .ok_or_else(|| bad(format!("status {}", crate::limits::shown(&m.status))))?;
    Ok(TrackerMeasurement {
        meas_id: m.meas_id,
        time_s: seconds(m.host_ts_ns),
        device_time_s: seconds(m.device_ts_ns),
        fb_from_tool,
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
