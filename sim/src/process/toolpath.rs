//! Toolpaths: tool poses in the workpiece frame, timed like a robot controller times them.
//!
//! A path is a list of vertices (tool pose, cutting or not). Between vertices the tool moves in a straight
//! line with its orientation interpolated (slerp). The timing: the tool runs at the feed rate while cutting
//! and at the rapid rate otherwise, with trapezoidal speed profiles (bounded acceleration) that come to an
//! exact stop at sharp corners (more than [`CORNER_STOP_DEG`]) and where cutting starts or ends, and keep
//! the speed through the gentle bends of discretised arcs. The path is then C1 in position with bounded
//! acceleration, so joint accelerations from it stay physical.
//!
//! Workpiece frame: origin at the centre of the part's top face, z up. Tool frame: origin at the tool tip,
//! z along the tool axis from the spindle towards the tip (down into the part when milling vertically).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// Corners sharper than this stop the tool.
pub const CORNER_STOP_DEG: f64 = 10.0;
/// Rotation counts as this much path length per radian (so pure re-orientations take time), m/rad.
const ROTATION_LENGTH_M_PER_RAD: f64 = 0.1;

/// A vertex of a toolpath.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Vertex {
    /// The tool pose in the workpiece frame.
    pub workpiece_from_tool: Isometry3<f64>,
    /// Whether the tool cuts on the way to this vertex.
    pub cutting: bool,
}

/// Speeds of the timing law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Timing {
    /// Feed rate while cutting, m/s.
    pub feed_m_s: f64,
    /// Speed of the other moves, m/s.
    pub rapid_m_s: f64,
    /// Acceleration limit, m/s^2.
    pub acceleration_m_s2: f64,
}

/// A continuous stretch between two stops, with its trapezoidal speed profile.
#[derive(Clone, Debug)]
struct Run {
    /// Index of the run's first vertex.
    first: usize,
    /// Path length at each vertex of the run from its start, m.
    lengths: Vec<f64>,
    start_time: f64,
    duration: f64,
    speed: f64,
    acceleration: f64,
    cutting: bool,
}

impl Run {
    /// Path length covered `t` seconds into the run.
    fn length_at(&self, t: f64) -> f64 {
        let total = *self.lengths.last().unwrap_or(&0.0);
        let (v, a) = (self.speed, self.acceleration);
        let ramp = v / a;
        if 2.0 * ramp >= self.duration {
            // Triangular profile: never reaches full speed (total = a (duration / 2)^2 by construction).
            let half = self.duration / 2.0;
            return if t <= half { 0.5 * a * t * t } else { total - 0.5 * a * (self.duration - t).powi(2) };
        }
        if t <= ramp {
            0.5 * a * t * t
        } else if t >= self.duration - ramp {
            total - 0.5 * a * (self.duration - t).powi(2)
        } else {
            0.5 * a * ramp * ramp + v * (t - ramp)
        }
    }
}

/// A timed toolpath.
#[derive(Clone, Debug)]
pub struct Toolpath {
    vertices: Vec<Vertex>,
    runs: Vec<Run>,
}

/// A sample of a toolpath.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathSample {
    /// The tool pose in the workpiece frame.
    pub workpiece_from_tool: Isometry3<f64>,
    /// Whether the tool is cutting.
    pub cutting: bool,
    /// Unit direction of motion in the workpiece frame (zero at a stop).
    pub direction: Vector3<f64>,
    /// Speed along the path, m/s.
    pub speed_m_s: f64,
}

fn segment_length(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    let translation = (b.translation.vector - a.translation.vector).norm();
    let rotation = a.rotation.angle_to(&b.rotation) * ROTATION_LENGTH_M_PER_RAD;
    translation.max(rotation)
}

impl Toolpath {
    /// Times `vertices` (the tool starts at rest at the first one).
    pub fn new(vertices: Vec<Vertex>, timing: &Timing) -> Self {
        let n = vertices.len();
        let mut runs = Vec::new();
        let mut start_time = 0.0;
        let mut first = 0;
        for i in 1..n {
            let end_here = i == n - 1 || {
                let d0 = vertices[i].workpiece_from_tool.translation.vector
                    - vertices[i - 1].workpiece_from_tool.translation.vector;
                let d1 = vertices[i + 1].workpiece_from_tool.translation.vector
                    - vertices[i].workpiece_from_tool.translation.vector;
                let sharp = match (d0.try_normalize(1e-12), d1.try_normalize(1e-12)) {
                    (Some(a), Some(b)) => a.dot(&b) < CORNER_STOP_DEG.to_radians().cos(),
                    _ => true,
                };
                sharp || vertices[i + 1].cutting != vertices[i].cutting
            };
            if end_here {
                let cutting = vertices[i].cutting;
                let mut lengths = vec![0.0];
                for k in first + 1..=i {
                    let step = segment_length(
                        &vertices[k - 1].workpiece_from_tool,
                        &vertices[k].workpiece_from_tool,
                    );
                    lengths.push(lengths[k - first - 1] + step);
                }
                let total = *lengths.last().unwrap_or(&0.0);
                let speed = if cutting { timing.feed_m_s } else { timing.rapid_m_s };
                let a = timing.acceleration_m_s2;
                let ramp = speed / a;
                let duration =
                    if total <= speed * ramp { 2.0 * (total / a).sqrt() } else { total / speed + ramp };
                runs.push(Run { first, lengths, start_time, duration, speed, acceleration: a, cutting });
                start_time += duration;
                first = i;
            }
        }
        Self { vertices, runs }
    }

    /// Total duration, s.
    pub fn duration_secs(&self) -> f64 {
        self.runs.last().map_or(0.0, |r| r.start_time + r.duration)
    }

    /// The vertices.
    pub fn vertices(&self) -> &[Vertex] {
        &self.vertices
    }

    /// The path at time `t` (clamped to the path's span).
    pub fn sample(&self, t: f64) -> PathSample {
        // The last run starting at or before `t` (start times only grow), else the first.
        let started = self.runs.partition_point(|r| r.start_time <= t);
        let Some(index) = started.checked_sub(1).or(if self.runs.is_empty() { None } else { Some(0) }) else {
            let pose = self.vertices.first().map_or_else(Isometry3::identity, |v| v.workpiece_from_tool);
            return PathSample {
                workpiece_from_tool: pose,
                cutting: false,
                direction: Vector3::zeros(),
                speed_m_s: 0.0,
            };
        };
        let run = &self.runs[index];
        let local = (t - run.start_time).clamp(0.0, run.duration);
        let s = run.length_at(local);
        let h = 1e-4;
        let speed = ((run.length_at((local + h).min(run.duration)) - run.length_at((local - h).max(0.0)))
            / (2.0 * h))
            .max(0.0);
        let k = run.lengths.partition_point(|&l| l <= s).clamp(1, run.lengths.len() - 1);
        let (l0, l1) = (run.lengths[k - 1], run.lengths[k]);
        let f = if l1 > l0 { ((s - l0) / (l1 - l0)).clamp(0.0, 1.0) } else { 1.0 };
        let (a, b) = (&self.vertices[run.first + k - 1], &self.vertices[run.first + k]);
        let (pa, pb) = (a.workpiece_from_tool, b.workpiece_from_tool);
        let translation = pa.translation.vector.lerp(&pb.translation.vector, f);
        let rotation = pa.rotation.slerp(&pb.rotation, f);
        let direction = (pb.translation.vector - pa.translation.vector)
            .try_normalize(1e-12)
            .unwrap_or_else(Vector3::zeros);
        PathSample {
            workpiece_from_tool: Isometry3::from_parts(Translation3::from(translation), rotation),
            cutting: run.cutting && b.cutting,
            direction,
            speed_m_s: speed,
        }
    }
}

/// Tool pointing straight down (tool z along the workpiece's -z), turned `yaw` about the tool axis.
pub fn vertical_tool(yaw_rad: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vertex(x: f64, y: f64, cutting: bool) -> Vertex {
        Vertex {
            workpiece_from_tool: Isometry3::from_parts(Translation3::new(x, y, 0.0), vertical_tool(0.0)),
            cutting,
        }
    }

    #[test]
    fn straight_run_follows_a_trapezoid() {
        let timing = Timing { feed_m_s: 0.02, rapid_m_s: 0.2, acceleration_m_s2: 0.5 };
        let path = Toolpath::new(vec![vertex(0.0, 0.0, true), vertex(0.1, 0.0, true)], &timing);
        // 0.1 m at 0.02 m/s plus one ramp time (0.04 s).
        assert!((path.duration_secs() - (5.0 + 0.04)).abs() < 1e-9);
        let mid = path.sample(2.5);
        assert!((mid.speed_m_s - 0.02).abs() < 1e-6 && mid.cutting);
        assert!((path.sample(path.duration_secs()).workpiece_from_tool.translation.x - 0.1).abs() < 1e-9);
        assert!(path.sample(0.0).speed_m_s < 1e-3);
    }

    #[test]
    fn sharp_corners_stop_and_gentle_bends_do_not() {
        let timing = Timing { feed_m_s: 0.02, rapid_m_s: 0.2, acceleration_m_s2: 0.5 };
        let square = Toolpath::new(
            vec![vertex(0.0, 0.0, true), vertex(0.05, 0.0, true), vertex(0.05, 0.05, true)],
            &timing,
        );
        assert_eq!(square.runs.len(), 2);
        let arc: Vec<Vertex> = (0..=36)
            .map(|k| f64::from(k) * 5f64.to_radians())
            .map(|a| vertex(0.05 * a.cos(), 0.05 * a.sin(), true))
            .collect();
        assert_eq!(Toolpath::new(arc, &timing).runs.len(), 1);
    }
}
