//! A synchronised recording: LM pose from the camera, ground truth from the tracker, joint torques.

use crate::pose::XyzRpy;
use crate::{Error, Result};

/// Number of robot joints (and torques per sample).
pub const JOINTS: usize = 6;

/// The paper's synchronised data rate (Table 19): 10 Hz.
pub const DATASET_SAMPLE_PERIOD_SECS: f64 = 0.1;

/// One synchronised sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Pose of the tool estimated from the camera (Levenberg-Marquardt on the markers), fixed base frame.
    pub camera_lm: XyzRpy,
    /// Ground-truth pose of the same point from the laser tracker, same frame.
    pub truth: XyzRpy,
    /// Joint torques tau1..tau6 in newton metres.
    pub torques_nm: [f64; JOINTS],
}

/// The inputs a correction method sees at one time step: what is known live, without the tracker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measurement {
    /// Pose from the camera.
    pub camera_lm: XyzRpy,
    /// Joint torques in newton metres.
    pub torques_nm: [f64; JOINTS],
}

impl Sample {
    /// The live part of this sample.
    pub fn measurement(&self) -> Measurement {
        Measurement { camera_lm: self.camera_lm, torques_nm: self.torques_nm }
    }
}

/// A named, time-ordered series of samples at a fixed rate.
#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    /// Name (the process or scenario).
    pub name: String,
    /// Time between samples in seconds.
    pub sample_period_secs: f64,
    /// The samples, oldest first.
    pub samples: Vec<Sample>,
}

impl Recording {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether the recording has no samples.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Fails with [`Error::TooFewRows`] unless there are at least `required` rows.
    pub fn require_rows(&self, required: usize, what: &str) -> Result<()> {
        if self.len() < required {
            return Err(Error::TooFewRows { what: what.to_string(), required, actual: self.len() });
        }
        Ok(())
    }
}
