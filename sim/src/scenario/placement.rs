//! Where a scenario puts things: the camera (explicit, or looking at the centre of the target's travel),
//! the cell's layout, and the camera rig's settings.

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};

use millpose_core::pose::MM_PER_M;

use super::Scenario;
use super::sections::default_camera_placement;
use crate::Result;
use crate::cell::{Cell, SPINDLE_TILT_DEG};
use crate::render::geometry::{Background, BodyConfig};
use crate::render::gpu::RenderSettings;
use crate::render::rig::{RigConfig, look_at};

impl Scenario {
    /// The camera's pose in FB: explicit, or looking at the centre of the target body's travel from the
    /// configured direction and distance. The travel is the nominal one of the scenario's whole toolpath
    /// (`duration_s`, sampled at 10 Hz, without the robot's deflections), so that a shortened run or a few
    /// rendered frames see the same cell as the full run.
    pub fn fb_from_camera(&self, cell: &Cell) -> Result<Isometry3<f64>> {
        let c = &self.file.camera;
        if let (Some(p), Some(l)) = (c.position_mm, c.look_at_mm) {
            let (p, l) = (Vector3::from(p) / MM_PER_M, Point3::from(Vector3::from(l) / MM_PER_M));
            let d = p - l.coords;
            return look_at(&l, &d, d.norm());
        }
        let centre_in_target = self.body_centre();
        let duration = self.file.duration_s;
        let path = self.toolpath(duration);
        let (mut lo, mut hi) = (Vector3::repeat(f64::INFINITY), Vector3::repeat(f64::NEG_INFINITY));
        let steps = (duration * 10.0).ceil() as usize;
        for k in 0..=steps {
            let t = (k as f64 / 10.0).min(duration);
            let fb_from_target = cell.fb_from_target_nominal(&path.sample(t).workpiece_from_tool);
            let p = (fb_from_target * centre_in_target).coords;
            lo = lo.inf(&p);
            hi = hi.sup(&p);
        }
        let centre = Point3::from((lo + hi) / 2.0);
        let (distance_mm, direction) = default_camera_placement();
        let direction = Vector3::from(c.direction.unwrap_or(direction));
        look_at(&centre, &direction, c.distance_mm.unwrap_or(distance_mm) / MM_PER_M)
    }

    /// The cell with `[cell]`'s changes to the default layout: the end effector's are made upright and then
    /// turned by the spindle's tilt.
    pub fn cell(&self) -> Cell {
        let mut cell = Cell::upright();
        let c = &self.file.cell;
        let mm = |v: [f64; 3]| Vector3::from(v) / MM_PER_M;
        let yaw = |deg: f64| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians());
        if let Some(p) = c.base_mm {
            cell.fb_from_base.translation.vector = mm(p);
        }
        if let Some(d) = c.base_yaw_deg {
            cell.fb_from_base.rotation = yaw(d);
        }
        if let Some(p) = c.tracker_mm {
            cell.fb_from_tracker.translation.vector = mm(p);
        }
        if let Some(d) = c.tracker_yaw_deg {
            cell.fb_from_tracker.rotation = yaw(d);
        }
        if let Some(p) = c.target_on_flange_mm {
            cell.flange_from_target.translation.vector = mm(p);
        }
        if let Some([r, p, y]) = c.target_on_flange_rpy_deg {
            cell.flange_from_target.rotation =
                UnitQuaternion::from_euler_angles(r.to_radians(), p.to_radians(), y.to_radians());
        }
        if let Some(l) = c.tool_length_mm {
            cell.flange_from_tool.translation.vector = Vector3::new(0.0, 0.0, l / MM_PER_M);
        }
        if let Some(a5_negative) = c.a5_negative {
            cell.a5_negative = a5_negative;
        }
        cell.with_spindle_tilt(c.spindle_tilt_deg.unwrap_or(SPINDLE_TILT_DEG).to_radians())
    }

    /// The centre of the target's markers (target frame).
    pub fn body_centre(&self) -> Point3<f64> {
        let n = self.target.markers.len().max(1) as f64;
        Point3::from(self.target.markers.iter().map(|m| m.centre().coords).sum::<Vector3<f64>>() / n)
    }

    /// The rig's settings.
    pub fn rig_config(&self) -> RigConfig {
        let r = &self.file.render;
        let mut body = BodyConfig::default();
        if let Some(q) = self.file.target.quiet_zone_cells {
            body.quiet_zone_cells = q;
        }
        RigConfig {
            render: RenderSettings {
                passes: r.passes,
                ambient: r.ambient,
                exposure_gain: r.exposure_gain,
                ..RenderSettings::default()
            },
            sensor: self.file.sensor,
            body,
            face_gain_spread: r.face_gain_spread,
            background: Background { mean: r.background, ..Background::default() },
            seed: self.file.seed,
        }
    }
}
