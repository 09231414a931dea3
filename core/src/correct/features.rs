//! The inputs and outputs of the correction methods, in the paper's units.
//!
//! The correction methods regress in the units the paper used, because the paper's SNFIR threshold
//! (lambda = 1e-4 on raw coefficients) only means what it meant in those units: inputs
//! `x = [Tx Ty Tz (mm), roll pitch yaw (deg), tau1..tau6 (N m)]` (LM pose, then torques), outputs the
//! pose `[Tx Ty Tz (mm), roll pitch yaw (deg)]`.

use crate::pose::XyzRpy;
use crate::recording::Measurement;

/// Inputs per time step: the LM pose (6) and the joint torques (6).
pub const INPUTS: usize = 12;
/// Outputs: the corrected pose.
pub const OUTPUTS: usize = 6;
/// Names of the inputs, as the paper's coefficient tables write them.
pub const INPUT_NAMES: [&str; INPUTS] =
    ["Tx", "Ty", "Tz", "roll", "pitch", "yaw", "tau1", "tau2", "tau3", "tau4", "tau5", "tau6"];
/// Names of the outputs.
pub const OUTPUT_NAMES: [&str; OUTPUTS] = ["Tx", "Ty", "Tz", "roll", "pitch", "yaw"];

/// The inputs of one measurement in the paper's units.
pub fn paper_inputs(measurement: &Measurement) -> [f64; INPUTS] {
    let pose = measurement.camera_lm.to_dataset_row();
    let mut x = [0.0; INPUTS];
    x[..OUTPUTS].copy_from_slice(&pose);
    x[OUTPUTS..].copy_from_slice(&measurement.torques_nm);
    x
}

/// A pose in the paper's units as an output vector.
pub fn paper_outputs(pose: &XyzRpy) -> [f64; OUTPUTS] {
    pose.to_dataset_row()
}

/// The pose an output vector describes.
pub fn pose_from_paper_outputs(y: &[f64; OUTPUTS]) -> XyzRpy {
    XyzRpy::from_dataset_row(y)
}
