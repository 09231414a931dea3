//! millpose-sim: the simulated robot cell that feeds the production core.
//!
//! It implements the core's sources (joint torques, tracker poses; camera images with the renderer) from a
//! model of the KUKA KR240 R2900 ultra cell: the robot loaded from its URDF into a rapier3d multibody and
//! driven by a joint controller at 1 kHz, machining toolpaths with mechanistic cutting forces, and a Leica
//! AT960 laser-tracker emulator. It depends on the core, never the reverse.
//!
//! Units and frames follow the core: SI inside, frames named in variables (`base_from_flange`).

pub mod cell;
pub mod error;
pub mod machining;
pub mod process;
pub mod render;
pub mod robot;
pub mod scenario;
pub mod sweep;
pub mod tracker;
pub mod twin;

pub use error::{Error, Result};
pub use millpose_core as core;
