//! The simulator's one error type.

use std::path::PathBuf;

/// Result with the simulator's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in the simulator.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said (part of the message, not a separate cause: said once).
        error: std::io::Error,
    },

    /// The robot description is unusable.
    #[error("robot description{}: {reason}", path.as_ref().map(|p| format!(" {}", p.display())).unwrap_or_default())]
    BadRobot {
        /// The URDF file, when it came from one.
        path: Option<PathBuf>,
        /// What was wrong.
        reason: String,
    },

    /// A configuration value that cannot be used.
    #[error("invalid {field}: {reason}")]
    InvalidConfig {
        /// The field (with its section, like `process.feed_mm_per_min`).
        field: String,
        /// Why.
        reason: String,
    },

    /// A tool pose the robot cannot reach (inverse kinematics found no solution).
    #[error("unreachable tool pose at t = {time_secs:.3} s ({what}): {reason}")]
    Unreachable {
        /// Path time.
        time_secs: f64,
        /// Which point of the path.
        what: String,
        /// Why.
        reason: String,
    },

    /// A joint would leave its limits.
    #[error(
        "joint A{joint} at {angle_deg:.2} deg leaves its limits [{lower_deg:.1}, {upper_deg:.1}] deg at t = {time_secs:.3} s"
    )]
    JointLimit {
        /// Axis number, 1-based (KUKA's A1..A6).
        joint: usize,
        /// The angle it would take.
        angle_deg: f64,
        /// Lower limit.
        lower_deg: f64,
        /// Upper limit.
        upper_deg: f64,
        /// Path time.
        time_secs: f64,
    },

    /// The path passes through or too near a kinematic singularity.
    #[error("singular pose at t = {time_secs:.3} s: {reason}")]
    Singular {
        /// Path time.
        time_secs: f64,
        /// Which singularity.
        reason: String,
    },

    /// The physics diverged (a non-finite state).
    #[error("simulation diverged at t = {time_secs:.3} s: {reason}")]
    Diverged {
        /// Simulation time.
        time_secs: f64,
        /// What went non-finite.
        reason: String,
    },

    /// The renderer could not run (no adapter, a device error).
    #[error("renderer: {reason}")]
    Render {
        /// What went wrong, and what to do about it.
        reason: String,
    },

    /// An error of the production core (writing the dataset layout, for example).
    #[error(transparent)]
    Core(#[from] millpose_core::Error),
}

impl Error {
    /// An invalid configuration field.
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidConfig { field: field.into(), reason: reason.into() }
    }
}
