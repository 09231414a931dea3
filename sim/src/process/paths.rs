//! The paper's six processes as toolpaths (its Tables 1 and 2: tools, speeds, feeds, depths).
//!
//! - milling-1, milling-2: a NAS 979-style part (square, diamond and circle contours of the "circle-
//!   diamond-square" test) milled layer by layer, tool vertical; milling-2 takes the shapes in another
//!   order and direction.
//! - hole-milling: helical interpolation of four holes, tool vertical.
//! - milling-roll, -yaw, -pitch: raster passes over a free-form (double-cosine) surface with a ball mill,
//!   the tool orientation varying about the workpiece's x (roll), z (yaw) or y (pitch) axis along the path.
//!
//! Each layer is 1 ap deeper; layers repeat until the requested duration is filled.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use super::cutting::{Cut, CuttingCoefficients};
use super::toolpath::{Timing, Toolpath, Vertex, vertical_tool};
use millpose_core::dataset::Process;

/// Rapid speed of the non-cutting moves, m/s.
const RAPID_M_S: f64 = 0.15;
/// Acceleration limit of the path, m/s^2.
const ACCELERATION_M_S2: f64 = 0.6;
/// Clearance above the part for repositioning, m.
const CLEARANCE_M: f64 = 0.01;

/// How the tool is held along a process.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Orientation {
    /// Vertical throughout.
    Fixed,
    /// Tilting about the workpiece's x axis.
    Roll,
    /// Turning about the workpiece's z axis.
    Yaw,
    /// Tilting about the workpiece's y axis.
    Pitch,
}

/// A process: its cut and how its tool is held.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProcessSpec {
    /// Which of the paper's processes.
    pub process: Process,
    /// The cut.
    pub cut: Cut,
    /// The tool orientation law.
    pub orientation: Orientation,
    /// Amplitude of the orientation change, degrees.
    pub orientation_amplitude_deg: f64,
    /// Ball-nose tool (free-form) rather than flat end mill.
    pub ball_nose: bool,
}

impl ProcessSpec {
    /// The paper's parameters for `process`.
    pub fn of(process: Process) -> Self {
        let flat = Cut {
            diameter_mm: 16.0,
            flutes: 2,
            spindle_rpm: 5968.0,
            feed_mm_per_min: 1193.6,
            ap_mm: 1.0,
            ae_mm: 12.0,
            coefficients: CuttingCoefficients::aluminium(),
        };
        let ball = Cut {
            diameter_mm: 12.0,
            spindle_rpm: 6000.0,
            feed_mm_per_min: 1800.0,
            ap_mm: 0.5,
            ae_mm: 9.0,
            ..flat
        };
        let (cut, orientation, ball_nose) = match process {
            Process::Milling1 | Process::Milling2 | Process::HoleMilling => (flat, Orientation::Fixed, false),
            Process::MillingRoll => (ball, Orientation::Roll, true),
            Process::MillingYaw => (ball, Orientation::Yaw, true),
            Process::MillingPitch => (ball, Orientation::Pitch, true),
        };
        let orientation_amplitude_deg = match orientation {
            Orientation::Fixed => 0.0,
            Orientation::Yaw => 30.0,
            _ => 15.0,
        };
        Self { process, cut, orientation, orientation_amplitude_deg, ball_nose }
    }

    /// The timing law of the process.
    pub fn timing(&self) -> Timing {
        Timing {
            feed_m_s: self.cut.feed_mm_per_min / 60_000.0,
            rapid_m_s: RAPID_M_S,
            acceleration_m_s2: ACCELERATION_M_S2,
        }
    }

    /// The rates and depth a replay of this process's recording needs.
    pub fn replay_cut(&self) -> super::replay::ReplayCut {
        super::replay::ReplayCut {
            feed_m_s: self.cut.feed_mm_per_min / 60_000.0,
            rapid_m_s: RAPID_M_S,
            ap_m: self.cut.ap_mm / 1000.0,
        }
    }

    /// A toolpath at least `duration_secs` long (whole layers).
    pub fn toolpath(&self, duration_secs: f64) -> Toolpath {
        let timing = self.timing();
        let one_layer = Toolpath::new(self.layer(0), &timing).duration_secs().max(1.0);
        let layers = ((duration_secs / one_layer).ceil() as usize).clamp(1, 10_000);
        let mut vertices = Vec::new();
        for layer in 0..layers {
            vertices.extend(self.layer(layer));
        }
        Toolpath::new(vertices, &timing)
    }

    /// The vertices of one layer (starting and ending at clearance height).
    pub fn layer(&self, layer: usize) -> Vec<Vertex> {
        let depth = -(layer as f64 + 1.0) * self.cut.ap_mm / 1000.0;
        let radius = self.cut.diameter_mm / 2000.0;
        match self.process {
            Process::Milling1 => {
                let mut v = Vec::new();
                contour(&mut v, &square(0.06 + radius), depth, false);
                contour(&mut v, &diamond(0.06 + radius * std::f64::consts::SQRT_2), depth, false);
                contour(&mut v, &circle(0.045 + radius, 120), depth, false);
                v
            }
            Process::Milling2 => {
                let mut v = Vec::new();
                contour(&mut v, &circle(0.045 + radius, 120), depth, true);
                contour(&mut v, &square(0.06 + radius), depth, true);
                contour(&mut v, &diamond(0.06 + radius * std::f64::consts::SQRT_2), depth, true);
                v
            }
            Process::HoleMilling => {
                let mut v = Vec::new();
                let helix_radius = 0.015 - radius;
                for (cx, cy) in [(-0.04, -0.04), (0.04, -0.04), (0.04, 0.04), (-0.04, 0.04)] {
                    helix(
                        &mut v,
                        cx,
                        cy,
                        helix_radius,
                        (layer as f64) * -0.01,
                        0.01,
                        self.cut.ap_mm / 1000.0,
                    );
                }
                v
            }
            Process::MillingRoll | Process::MillingYaw | Process::MillingPitch => self.free_form(depth),
        }
    }

    fn free_form(&self, depth: f64) -> Vec<Vertex> {
        let (half_x, half_y) = (0.075, 0.05);
        let stepover = self.cut.ae_mm / 1000.0;
        let lines = (2.0 * half_y / stepover).floor() as usize + 1;
        let amplitude = self.orientation_amplitude_deg.to_radians();
        let surface = |x: f64, y: f64| {
            0.008
                * (std::f64::consts::PI * x / (2.0 * half_x)).cos()
                * (std::f64::consts::PI * y / (2.0 * half_y)).cos()
                + depth
        };
        let mut v = Vec::new();
        for line in 0..lines {
            let y = -half_y + line as f64 * stepover;
            let forward = line % 2 == 0;
            let points = 76;
            for k in 0..points {
                let u = k as f64 / (points - 1) as f64;
                let x = if forward { -half_x + 2.0 * half_x * u } else { half_x - 2.0 * half_x * u };
                let phase = std::f64::consts::TAU * (x / (2.0 * half_x) + 0.25 * line as f64);
                let angle = amplitude * phase.sin();
                let turn = match self.orientation {
                    Orientation::Roll => UnitQuaternion::from_axis_angle(&Vector3::x_axis(), angle),
                    Orientation::Pitch => UnitQuaternion::from_axis_angle(&Vector3::y_axis(), angle),
                    Orientation::Yaw => UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle),
                    Orientation::Fixed => UnitQuaternion::identity(),
                };
                let pose =
                    Isometry3::from_parts(Translation3::new(x, y, surface(x, y)), turn * vertical_tool(0.0));
                if k == 0 {
                    // Reposition above the line's start, then plunge.
                    let above = Isometry3::from_parts(Translation3::new(x, y, CLEARANCE_M), pose.rotation);
                    v.push(Vertex { workpiece_from_tool: above, cutting: false });
                }
                v.push(Vertex { workpiece_from_tool: pose, cutting: true });
            }
            let last = v.last().map_or_else(Isometry3::identity, |p| p.workpiece_from_tool);
            let mut up = last;
            up.translation.vector.z = CLEARANCE_M;
            v.push(Vertex { workpiece_from_tool: up, cutting: false });
        }
        v
    }
}

fn at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(x, y, z), vertical_tool(0.0))
}

/// A closed contour at `depth`: approach from above, plunge, go round (reversed if `reverse`), retract.
fn contour(v: &mut Vec<Vertex>, points: &[(f64, f64)], depth: f64, reverse: bool) {
    let mut points = points.to_vec();
    if reverse {
        points.reverse();
    }
    let Some(&(x0, y0)) = points.first() else { return };
    v.push(Vertex { workpiece_from_tool: at(x0, y0, CLEARANCE_M), cutting: false });
    v.push(Vertex { workpiece_from_tool: at(x0, y0, depth), cutting: true });
    for &(x, y) in points.iter().skip(1).chain(std::iter::once(&(x0, y0))) {
        v.push(Vertex { workpiece_from_tool: at(x, y, depth), cutting: true });
    }
    v.push(Vertex { workpiece_from_tool: at(x0, y0, CLEARANCE_M), cutting: false });
}

fn square(half: f64) -> Vec<(f64, f64)> {
    vec![(-half, -half), (-half, half), (half, half), (half, -half)]
}

fn diamond(half: f64) -> Vec<(f64, f64)> {
    vec![(0.0, -half), (-half, 0.0), (0.0, half), (half, 0.0)]
}

fn circle(radius: f64, segments: usize) -> Vec<(f64, f64)> {
    (0..segments)
        .map(|k| std::f64::consts::TAU * k as f64 / segments as f64)
        .map(|a| (radius * a.cos(), -radius * a.sin()))
        .collect()
}

/// A helical hole: down from `top` by `depth` at `pitch` per turn, a finishing turn at the bottom, retract.
fn helix(v: &mut Vec<Vertex>, cx: f64, cy: f64, radius: f64, top: f64, depth: f64, pitch: f64) {
    let per_turn = 36;
    let turns = (depth / pitch).ceil().max(1.0) as usize;
    v.push(Vertex { workpiece_from_tool: at(cx + radius, cy, CLEARANCE_M), cutting: false });
    v.push(Vertex { workpiece_from_tool: at(cx + radius, cy, top), cutting: false });
    for k in 1..=(turns + 1) * per_turn {
        let a = std::f64::consts::TAU * k as f64 / per_turn as f64;
        let z = (top - pitch * k as f64 / per_turn as f64).max(top - depth);
        v.push(Vertex {
            workpiece_from_tool: at(cx + radius * a.cos(), cy - radius * a.sin(), z),
            cutting: true,
        });
    }
    v.push(Vertex { workpiece_from_tool: at(cx, cy, top - depth), cutting: true });
    v.push(Vertex { workpiece_from_tool: at(cx, cy, CLEARANCE_M), cutting: false });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_process_has_a_path_of_the_requested_length() {
        for &process in Process::ALL {
            let spec = ProcessSpec::of(process);
            let path = spec.toolpath(120.0);
            assert!(path.duration_secs() >= 120.0, "{}: {}", process.name(), path.duration_secs());
            let cutting = (0..1200).filter(|k| path.sample(f64::from(*k) * 0.1).cutting).count();
            assert!(cutting > 300, "{} cuts only {cutting} of 1200 samples", process.name());
        }
    }

    #[test]
    fn free_form_orientation_varies_about_its_axis() {
        for (process, axis) in [
            (Process::MillingRoll, Vector3::x()),
            (Process::MillingYaw, Vector3::z()),
            (Process::MillingPitch, Vector3::y()),
        ] {
            let path = ProcessSpec::of(process).toolpath(60.0);
            let reference = vertical_tool(0.0);
            let mut max_angle: f64 = 0.0;
            for k in 0..600 {
                let r = path.sample(f64::from(k) * 0.1).workpiece_from_tool.rotation * reference.inverse();
                let angle = r.angle();
                if angle > 1e-6 {
                    let along = r.axis().map_or(0.0, |a| a.dot(&axis).abs());
                    assert!(along > 0.999, "{}: turn about {:?}", process.name(), r.axis());
                }
                max_angle = max_angle.max(angle);
            }
            assert!(max_angle.to_degrees() > 10.0, "{}: {max_angle}", process.name());
        }
    }
}
