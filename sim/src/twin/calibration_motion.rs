//! The paper's calibration motion of the target (Fig. 9), for a target-calibration scenario.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use super::Twin;

impl Twin {
    /// The paper's calibration motion (Fig. 9) as `count` poses of the target in FB: from the run's first
    /// pose, turned about the target's own x, then y, then z axis through its markers' centre, each sweep
    /// going through `+-amplitude_deg` in one sine period; the sweeps repeated for each of `headings_deg`
    /// (the target first turned by that much about its z axis), the frames shared out in order.
    pub fn calibration_poses(
        &self,
        count: usize,
        amplitude_deg: f64,
        headings_deg: &[f64],
    ) -> Vec<Isometry3<f64>> {
        let Some(first) = self.run.samples.first() else { return Vec::new() };
        let start = first.fb_from_target;
        let centre = self.scenario.body_centre().coords;
        let about = Isometry3::from_parts(Translation3::from(centre), UnitQuaternion::identity());
        let headings = if headings_deg.is_empty() { &[0.0][..] } else { headings_deg };
        let per_heading = count.div_ceil(headings.len()).max(1);
        (0..count)
            .map(|k| {
                let heading = headings[(k / per_heading).min(headings.len() - 1)];
                let k = k % per_heading;
                let per_axis = per_heading.div_ceil(3).max(1);
                let axis = [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()][(k / per_axis).min(2)];
                let phase = (k % per_axis) as f64 / per_axis as f64;
                let angle = amplitude_deg.to_radians() * (std::f64::consts::TAU * phase).sin();
                let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading.to_radians())
                    * UnitQuaternion::from_axis_angle(&axis, angle);
                start * about * Isometry3::from_parts(Translation3::identity(), turn) * about.inverse()
            })
            .collect()
    }
}
