//! millpose-core: the production core of millpose.
//!
//! From camera images of a marker target, joint torques and laser-tracker poses (whoever supplies them:
//! hardware adapters, recorded files or the simulator) to corrected tool poses and their errors. It knows
//! nothing of the simulator, the renderer, the viewer or the command line.
//!
//! Conventions: SI units inside (metres, radians, seconds, newton metres), conversions to the dataset's
//! millimetres and degrees once at the edge ([`pose::XyzRpy`]); frames named in variables
//! (`camera_from_target` maps target coordinates into the camera frame).

pub mod aruco;
pub mod camera;
pub mod clock;
pub mod correct;
pub mod dataset;
pub mod error;
pub mod eval;
pub mod fidelity;
pub mod image;
pub mod io;
pub mod limits;
pub mod linalg;
pub mod live;
pub mod lsq;
pub mod names;
pub mod pipeline;
pub mod pnp;
pub mod pose;
pub mod progress;
pub mod random;
pub mod recording;
pub mod refine_target;
pub mod sources;
pub mod stats;
pub mod target;
pub mod wire;

pub use error::{Error, Result};
