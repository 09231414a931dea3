//! The twin's camera: the wgpu offscreen renderer of the camera target on the end effector
//! ([`gpu::Renderer`]), the scene it draws ([`geometry::SceneGeometry`]), and the sensor and lens defects
//! applied to its radiance ([`sensor::Sensor`]). The images it delivers go to the production core exactly
//! like a real camera's.

pub mod geometry;
pub mod gpu;
pub mod rig;
pub mod sensor;

pub use geometry::{Background, BodyConfig, Cylinder, SceneGeometry};
pub use gpu::{FrameScene, RenderSettings, Renderer};
pub use sensor::{Defocus, Sensor, SensorConfig, SensorImage};
