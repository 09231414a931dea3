//! The recording's messages: one serde type per topic (JSON, with the JSON schema each channel declares),
//! and how a frame, a robot state, a tracker measurement and an LM pose become one.

use serde::{Deserialize, Serialize};

use super::{CALIBRATION_TOPIC, IMAGE_TOPIC, LM_TOPIC, ROBOT_TOPIC, TRACKER_TOPIC};
use crate::pipeline::FrameEstimate;
use crate::pose::XyzRpy;
use crate::sources::{CameraFrame, RobotState, TrackerMeasurement, mm_quaternion, nanoseconds};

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
    pub(super) fn of(ns: i64) -> Self {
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
    /// The flange's pose as the controller reports it (X, Y, Z mm, A, B, C deg), where the source has it
    /// (absent from recordings made before it existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flange_mm_deg: Option<[f64; 6]>,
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

pub(super) fn schemas() -> [(&'static str, &'static str, String); 5] {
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
                    r#""seq":{INT},{stamps},"torques_nm":{six},"joints_deg":{{"type":["array","null"],"items":{{"type":"number"}}}},"flange_mm_deg":{{"type":["array","null"],"items":{{"type":"number"}}}}"#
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

/// The message of a robot state.
pub fn robot_message(state: &RobotState) -> RobotMessage {
    RobotMessage {
        seq: state.seq,
        device_ts_ns: nanoseconds(state.device_time_s),
        host_ts_ns: nanoseconds(state.time_s),
        torques_nm: state.torques_nm,
        joints_deg: state.joints_rad.map(|j| j.map(f64::to_degrees)),
        flange_mm_deg: state.flange_mm_deg,
    }
}

/// The message of a tracker measurement.
pub fn tracker_message(m: &TrackerMeasurement) -> TrackerMessage {
    let (p, q) = mm_quaternion(&m.fb_from_tool);
    TrackerMessage {
        meas_id: m.meas_id,
        device_ts_ns: nanoseconds(m.device_time_s),
        host_ts_ns: nanoseconds(m.time_s),
        x_mm: p[0],
        y_mm: p[1],
        z_mm: p[2],
        qw: q[0],
        qx: q[1],
        qy: q[2],
        qz: q[3],
        status: m.status.name().to_string(),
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
