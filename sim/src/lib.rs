//! millpose-sim: the simulated robot cell that feeds the production core.
//!
//! It implements the core's sources (camera images, joint torques, tracker poses) from a model of the
//! KUKA KR240 R2900 ultra cell. The robot, process, camera and tracker models land with their own issues;
//! until then this crate only fixes its place in the workspace (it depends on the core, never the reverse).

pub use millpose_core as core;
