//! The robot cell's layout: where the robot, the part, the tracker and the end effector's tool, probe and
//! camera target are. Frames follow the paper (Eqs. 11-12): FB the fixed base of the cell (here the centre
//! of the part's top face, x away from the robot, z up), the robot's base on the floor, the tracker L, and
//! on the flange the tool tip S, the tracker's probe LT and the camera target CT.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

use crate::robot::model::Inertial;

/// The cell.
#[derive(Clone, Debug, PartialEq)]
pub struct Cell {
    /// The robot base (floor plate) in FB.
    pub fb_from_base: Isometry3<f64>,
    /// The workpiece frame in FB.
    pub fb_from_workpiece: Isometry3<f64>,
    /// The tool tip on the flange (z along the tool axis towards the tip).
    pub flange_from_tool: Isometry3<f64>,
    /// The tracker's probe (T-MAC) on the flange.
    pub flange_from_probe: Isometry3<f64>,
    /// The camera target on the flange.
    pub flange_from_target: Isometry3<f64>,
    /// The laser tracker in FB.
    pub fb_from_tracker: Isometry3<f64>,
    /// What the flange carries (spindle, tool holder, probe, target), in the last link's frame.
    pub payload: Inertial,
    /// The end effector's solid shapes on the flange (flange plate, spindle, tool), for the camera: they
    /// can hide parts of the target.
    pub flange_shapes: Vec<FlangeCylinder>,
}

/// A cylinder on the flange, along the flange's z axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlangeCylinder {
    /// What it is.
    pub name: &'static str,
    /// Centre of its first cap on the flange axis, flange frame (m).
    pub start_m: Vector3<f64>,
    /// Length along the flange's z axis, m.
    pub length_m: f64,
    /// Radius, m.
    pub radius_m: f64,
    /// Reflectance (0..1).
    pub albedo: f64,
}

impl Default for Cell {
    /// The part 1.55 m in front of the robot with its top 0.8 m above the floor, a 35 kg spindle putting the
    /// tool tip 320 mm beyond the flange, the probe on the spindle's far side (away from the robot) and the
    /// target on its left (facing +y of FB while the tool points down, towards the camera's side of the
    /// cell), the tracker 2.6 m away to the robot's right.
    fn default() -> Self {
        Self {
            fb_from_base: Isometry3::translation(-1.55, 0.1, -0.8),
            fb_from_workpiece: Isometry3::identity(),
            flange_from_tool: Isometry3::translation(0.0, 0.0, 0.32),
            flange_from_probe: Isometry3::from_parts(
                Translation3::new(0.16, 0.0, 0.12),
                UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2),
            ),
            flange_from_target: Isometry3::from_parts(
                Translation3::new(0.0, -0.17, 0.12),
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
            ),
            fb_from_tracker: Isometry3::from_parts(
                Translation3::new(0.8, -2.5, 0.3),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
            ),
            payload: Inertial {
                mass_kg: 35.0,
                com_m: Vector3::new(0.0, 0.0, 0.15),
                inertia: Matrix3::from_diagonal(&Vector3::new(0.45, 0.45, 0.2)),
            },
            flange_shapes: vec![
                FlangeCylinder {
                    name: "flange plate",
                    start_m: Vector3::zeros(),
                    length_m: 0.03,
                    radius_m: 0.125,
                    albedo: 0.35,
                },
                FlangeCylinder {
                    name: "spindle",
                    start_m: Vector3::new(0.0, 0.0, 0.03),
                    length_m: 0.22,
                    radius_m: 0.075,
                    albedo: 0.5,
                },
                FlangeCylinder {
                    name: "tool",
                    start_m: Vector3::new(0.0, 0.0, 0.25),
                    length_m: 0.07,
                    radius_m: 0.008,
                    albedo: 0.6,
                },
            ],
        }
    }
}

impl Cell {
    /// The tool's pose on the probe (the chain's `probe_from_tool`).
    pub fn probe_from_tool(&self) -> Isometry3<f64> {
        self.flange_from_probe.inverse() * self.flange_from_tool
    }

    /// Where the target nominally is in FB (the arm rigid) while the tool is at `workpiece_from_tool`.
    pub fn fb_from_target_nominal(&self, workpiece_from_tool: &Isometry3<f64>) -> Isometry3<f64> {
        let tool_from_target = self.flange_from_tool.inverse() * self.flange_from_target;
        self.fb_from_workpiece * workpiece_from_tool * tool_from_target
    }
}
