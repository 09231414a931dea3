//! Where the core's inputs come from: camera frames, joint torques and tracker poses. The simulator, files
//! and hardware adapters implement these; nothing downstream knows which one it is talking to.
//!
//! Two kinds of source: the streams ([`CameraSource`], [`RobotStream`], [`TrackerStream`]) deliver what a
//! device sent, message by message, each with its device sequence number, the device's timestamp and the
//! host's receive time; the samplers ([`TorqueSource`], [`TrackerSource`]) answer for a given time, which
//! is what the twin's run and the synchronised recordings need. A source is named by a URI
//! ([`uri::SourceUri`]): `folder:DIR`, `csv:FILE`, `mat:DIR`, `mcap:FILE`, `twin:SCENARIO.toml`.
//!
//! Times: `time_s` is the host's receive time (the clock every stream shares, on which samples are taken);
//! `device_time_s` is the device's own stamp (mid-exposure for a camera), on its own clock.

pub mod dataset_torques;
pub mod folder;
pub mod tracker_csv;
pub mod uri;

use nalgebra::Isometry3;

use crate::Result;
use crate::image::GrayImage;
use crate::recording::JOINTS;

/// One image from the camera.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraFrame {
    /// The camera's frame counter (dropped frames leave gaps).
    pub index: usize,
    /// When the frame reached the host, s (the sampler's clock).
    pub time_s: f64,
    /// The camera's timestamp of the middle of the exposure, s, on its own clock.
    pub device_time_s: f64,
    /// The exposure, microseconds (0 where unknown).
    pub exposure_us: f64,
    /// The image.
    pub image: GrayImage,
}

/// A stream of camera frames in time order.
pub trait CameraSource {
    /// The next delivered frame, `None` at the end of the stream.
    fn next_frame(&mut self) -> Result<Option<CameraFrame>>;

    /// What the link to the device counted so far (drops, reconnects, faults), where the source has a link.
    fn link_report(&self) -> Option<LinkReport> {
        None
    }
}

/// The robot controller's joint torques, sampled at any time (the twin's run, synchronised recordings).
pub trait TorqueSource {
    /// Torques tau1..tau6 (N m) at `time_s`.
    fn torques_at(&mut self, time_s: f64) -> Result<[f64; JOINTS]>;
}

/// The laser tracker's measurement of the tool, expressed in the fixed base frame, at any time.
pub trait TrackerSource {
    /// `fb_from_tool` measured at `time_s`.
    fn fb_from_tool_at(&mut self, time_s: f64) -> Result<Isometry3<f64>>;
}

/// One message of the robot controller: joint torques, and joint angles where it sends them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotState {
    /// The controller's sequence number (gaps are lost messages).
    pub seq: u64,
    /// When it reached the host, s.
    pub time_s: f64,
    /// The controller's timestamp, s, on its own clock.
    pub device_time_s: f64,
    /// Torques tau1..tau6, N m.
    pub torques_nm: [f64; JOINTS],
    /// Joint angles a1..a6, rad, where the source has them.
    pub joints_rad: Option<[f64; JOINTS]>,
    /// The flange's pose as the controller reports it, where the source has it (RSI's `RIst`,
    /// KukaVarProxy's `$POS_ACT`): X, Y, Z in mm and KUKA's A, B, C in deg, in the robot's base frame.
    pub flange_mm_deg: Option<[f64; 6]>,
}

/// The robot controller's messages in time order.
pub trait RobotStream {
    /// The next message, `None` at the end of the stream.
    fn next_state(&mut self) -> Result<Option<RobotState>>;

    /// What the link to the controller counted so far, where the source has a link.
    fn link_report(&self) -> Option<LinkReport> {
        None
    }
}

/// The tracker's verdict on a measurement.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrackerStatus {
    /// A valid measurement.
    Ok,
    /// The beam was lost or the probe not seen: the pose is not to be used.
    Invalid,
}

impl TrackerStatus {
    /// The name files carry: `ok` or `invalid`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::Invalid => "invalid",
        }
    }
}

/// A tool pose as the tracker's files carry it: position in mm and the quaternion `[w, x, y, z]`, which must
/// be of unit length to 1e-3 (it is normalised).
pub fn pose_from_mm_quaternion(
    position_mm: [f64; 3],
    wxyz: [f64; 4],
) -> std::result::Result<Isometry3<f64>, String> {
    if let Some(v) = position_mm.iter().chain(&wxyz).find(|v| !v.is_finite()) {
        return Err(format!("value {v} is not a finite number"));
    }
    let q = nalgebra::Quaternion::new(wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
    if (q.norm() - 1.0).abs() > 1e-3 {
        return Err(format!("the quaternion's length is {:.6}, not 1", q.norm()));
    }
    let t = nalgebra::Translation3::new(position_mm[0] * 1e-3, position_mm[1] * 1e-3, position_mm[2] * 1e-3);
    Ok(Isometry3::from_parts(t, nalgebra::UnitQuaternion::from_quaternion(q)))
}

/// The position (mm) and quaternion `[w, x, y, z]` of a pose, as [`pose_from_mm_quaternion`] reads them.
pub fn mm_quaternion(pose: &Isometry3<f64>) -> ([f64; 3], [f64; 4]) {
    let t = pose.translation.vector * 1e3;
    let q = pose.rotation.quaternion();
    ([t.x, t.y, t.z], [q.w, q.i, q.j, q.k])
}

/// One measurement of the laser tracker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerMeasurement {
    /// The tracker's measurement id (gaps are lost measurements).
    pub meas_id: u64,
    /// When it reached the host, s.
    pub time_s: f64,
    /// The tracker's timestamp, s, on its own clock.
    pub device_time_s: f64,
    /// The tool in the fixed base frame (m).
    pub fb_from_tool: Isometry3<f64>,
    /// Whether it is valid.
    pub status: TrackerStatus,
}

/// The tracker's measurements in time order.
pub trait TrackerStream {
    /// The next measurement, `None` at the end of the stream.
    fn next_measurement(&mut self) -> Result<Option<TrackerMeasurement>>;

    /// What the link to the tracker counted so far, where the source has a link.
    fn link_report(&self) -> Option<LinkReport> {
        None
    }
}

/// What a source's link to its device counted: messages, drops, reconnects, faults, and what the device
/// would make of them. `record` and `track` print one per source in their summaries.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct LinkReport {
    /// The source's URI.
    pub source: String,
    /// Counters by name (`telegrams`, `lost`, `late_replies`, `reconnects`, ...): see each source's docs.
    pub counts: std::collections::BTreeMap<String, u64>,
    /// Times in ms by name (e.g. the RSI reply time's `reply_p50_ms`, `reply_p99_ms`, `reply_max_ms`).
    pub times_ms: std::collections::BTreeMap<String, f64>,
    /// What happened, in words (the first malformed message, why the stream ended, what the controller
    /// would do).
    pub notes: Vec<String>,
}

/// Seconds from integer nanoseconds, as files carry them.
pub fn seconds(ns: i64) -> f64 {
    ns as f64 * 1e-9
}

/// Integer nanoseconds from seconds (rounded), as files carry them.
pub fn nanoseconds(s: f64) -> i64 {
    (s * 1e9).round() as i64
}

/// Checks that a stream's host times never go backwards: `previous` is the last time seen.
pub(crate) fn check_order(source: &str, what: &str, previous: &mut Option<f64>, time_s: f64) -> Result<()> {
    if !time_s.is_finite() {
        return Err(crate::Error::source(source, format!("{what}: time {time_s} is not a number")));
    }
    if let Some(p) = *previous
        && time_s < p
    {
        return Err(crate::Error::source(
            source,
            format!("{what}: host time {time_s:.9} s goes backwards (the one before was {p:.9} s)"),
        ));
    }
    *previous = Some(time_s);
    Ok(())
}
