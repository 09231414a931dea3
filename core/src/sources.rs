//! Where the core's inputs come from: camera frames, joint torques and tracker poses. The simulator, files
//! and hardware adapters implement these; nothing downstream knows which one it is talking to.

use nalgebra::Isometry3;

use crate::Result;
use crate::image::GrayImage;
use crate::recording::JOINTS;

/// One image from the camera.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraFrame {
    /// The camera's frame counter (dropped frames leave gaps).
    pub index: usize,
    /// Timestamp of the middle of the exposure, s, on the cell's clock.
    pub time_s: f64,
    /// The image.
    pub image: GrayImage,
}

/// A stream of camera frames in time order.
pub trait CameraSource {
    /// The next delivered frame, `None` at the end of the stream.
    fn next_frame(&mut self) -> Result<Option<CameraFrame>>;
}

/// The robot controller's joint torques.
pub trait TorqueSource {
    /// Torques tau1..tau6 (N m) at `time_s`.
    fn torques_at(&mut self, time_s: f64) -> Result<[f64; JOINTS]>;
}

/// The laser tracker's measurement of the tool, expressed in the fixed base frame.
pub trait TrackerSource {
    /// `fb_from_tool` measured at `time_s`.
    fn fb_from_tool_at(&mut self, time_s: f64) -> Result<Isometry3<f64>>;
}
