//! ArUco marker detection (DICT_4X4_100) with subpixel corners: see [`detector`] for the pipeline.

pub mod components;
pub mod detector;
pub mod dictionary;
pub mod quad;
mod read;
pub mod refine;
pub mod sample;
pub mod threshold;

pub use detector::{DetectStats, Detection, Detector, DetectorConfig, Region};
