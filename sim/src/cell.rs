//! The robot cell's layout: where the robot, the part, the tracker and the end effector's tool, probe and
//! camera target are. Frames follow the paper (Eqs. 11-12): FB the fixed base of the cell (here the centre
//! of the part's top face, x away from the robot, z up), the robot's base on the floor, the tracker L, and
//! on the flange the tool tip S, the tracker's probe LT and the camera target CT.
//!
//! The end effector is built upright (the spindle along A6) and then turned on the flange by the spindle
//! mount's tilt ([`Cell::with_spindle_tilt`]), tool, probe, target, payload and shapes together.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

use crate::robot::model::Inertial;

/// The payload's centre of mass with the spindle upright, flange frame, m: 0.15 m out along the spindle,
/// and the end effector's first moment about the wrist that the real drives show (its sizing, from the
/// real tau3 to tau6, is in docs/fidelity.md, session 13).
pub const PAYLOAD_COM_M: [f64; 3] = [0.70, 0.13, 0.15];
/// The default wrist configuration: A5 below 0.
pub const A5_NEGATIVE: bool = true;
/// The spindle mount's default tilt from A6, degrees (see [`Cell::with_spindle_tilt`]).
pub const SPINDLE_TILT_DEG: f64 = -20.0;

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
    /// The robot program's wrist configuration: A5 below 0 (KUKA's Status bit 2), or at or above it.
    pub a5_negative: bool,
}

/// A cylinder on the flange.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlangeCylinder {
    /// What it is.
    pub name: &'static str,
    /// Centre of its first cap, flange frame (m).
    pub start_m: Vector3<f64>,
    /// Its axis, a unit vector in the flange frame (the flange's z while the spindle is upright).
    pub axis: Vector3<f64>,
    /// Length along its axis, m.
    pub length_m: f64,
    /// Radius, m.
    pub radius_m: f64,
    /// Reflectance (0..1).
    pub albedo: f64,
}

impl Default for Cell {
    /// [`Cell::upright`] with the spindle mount's tilt of [`SPINDLE_TILT_DEG`].
    fn default() -> Self {
        Self::upright().with_spindle_tilt(SPINDLE_TILT_DEG.to_radians())
    }
}

impl Cell {
    /// The part 1.55 m in front of the robot with its top 0.8 m above the floor, a 35 kg payload (centre of
    /// mass [`PAYLOAD_COM_M`]) with the spindle along A6 putting the tool tip 320 mm beyond the flange, the
    /// probe on the spindle's far side (away from the robot) and the target on its left (facing +y of FB
    /// while the tool points down, towards the camera's side of the cell), the tracker 2.6 m away to the
    /// robot's right.
    pub fn upright() -> Self {
        let z = Vector3::z();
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
                com_m: Vector3::from(PAYLOAD_COM_M),
                inertia: Matrix3::from_diagonal(&Vector3::new(0.45, 0.45, 0.2)),
            },
            flange_shapes: vec![
                FlangeCylinder {
                    name: "flange plate",
                    start_m: Vector3::zeros(),
                    axis: z,
                    length_m: 0.03,
                    radius_m: 0.125,
                    albedo: 0.35,
                },
                FlangeCylinder {
                    name: "spindle",
                    start_m: Vector3::new(0.0, 0.0, 0.03),
                    axis: z,
                    length_m: 0.22,
                    radius_m: 0.075,
                    albedo: 0.5,
                },
                FlangeCylinder {
                    name: "tool",
                    start_m: Vector3::new(0.0, 0.0, 0.25),
                    axis: z,
                    length_m: 0.07,
                    radius_m: 0.008,
                    albedo: 0.6,
                },
            ],
            a5_negative: A5_NEGATIVE,
        }
    }

    /// The end effector turned by `tilt_rad` about the flange's y axis (right-handed) at the flange's
    /// centre: tool, probe, target, payload and shapes move together, so the target sees the tool as before
    /// while A6 leans away from the tool's axis. The flange plate turns too (a bracket's face: round, on
    /// the axis, so it looks the same).
    pub fn with_spindle_tilt(mut self, tilt_rad: f64) -> Self {
        let turn = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), tilt_rad);
        let turn_iso = Isometry3::from_parts(Translation3::identity(), turn);
        for frame in [&mut self.flange_from_tool, &mut self.flange_from_probe, &mut self.flange_from_target] {
            *frame = turn_iso * *frame;
        }
        let r = turn.to_rotation_matrix();
        self.payload.com_m = r * self.payload.com_m;
        self.payload.inertia = r.matrix() * self.payload.inertia * r.matrix().transpose();
        for shape in &mut self.flange_shapes {
            shape.start_m = r * shape.start_m;
            shape.axis = r * shape.axis;
        }
        self
    }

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spindles_tilt_turns_the_whole_end_effector_on_the_flange() {
        let (upright, tilted) = (Cell::upright(), Cell::upright().with_spindle_tilt(0.5));
        // What the target sees of the tool, and the probe of it, are as before.
        let tool_from_target = |c: &Cell| c.flange_from_tool.inverse() * c.flange_from_target;
        let (a, b) = (tool_from_target(&upright), tool_from_target(&tilted));
        assert!((a.translation.vector - b.translation.vector).norm() < 1e-12);
        assert!(a.rotation.angle_to(&b.rotation) < 1e-12);
        let (a, b) = (upright.probe_from_tool(), tilted.probe_from_tool());
        assert!((a.translation.vector - b.translation.vector).norm() < 1e-12);
        // The tool's axis leans 0.5 rad from A6 towards the flange's +x, and its tip stays 320 mm out.
        let axis = tilted.flange_from_tool.rotation * Vector3::z();
        assert!((axis - Vector3::new(0.5f64.sin(), 0.0, 0.5f64.cos())).norm() < 1e-12);
        assert!((tilted.flange_from_tool.translation.vector - 0.32 * axis).norm() < 1e-12);
        // The payload's centre of mass and the shapes go with it; the inertia keeps its eigenvalues.
        let turn = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.5);
        assert!((tilted.payload.com_m - turn * upright.payload.com_m).norm() < 1e-12);
        assert!((tilted.payload.com_m.dot(&axis) - 0.15).abs() < 1e-12);
        assert!((tilted.payload.inertia.trace() - upright.payload.inertia.trace()).abs() < 1e-12);
        assert!((tilted.payload.inertia * axis - 0.2 * axis).norm() < 1e-12);
        for (u, t) in upright.flange_shapes.iter().zip(&tilted.flange_shapes) {
            assert!((t.axis - axis).norm() < 1e-12, "{}", t.name);
            assert!((t.start_m - u.start_m.norm() * axis).norm() < 1e-12, "{}", t.name);
        }
        assert_eq!(Cell::default(), Cell::upright().with_spindle_tilt(SPINDLE_TILT_DEG.to_radians()));
    }
}
