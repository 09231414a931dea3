//! `[errors]`: the construction and calibration errors of the cell.

use serde::{Deserialize, Serialize};

/// `[errors]`: standard deviations of the construction and calibration errors that make the camera's pose
/// wrong in the real cell. Each is drawn once per scenario from the seed: the renderer sees the true cell,
/// the pipeline the calibrated one. Zero everything for a perfectly calibrated cell.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ErrorsSection {
    /// Seed of these draws (default: the scenario's `seed`): scenarios that give the same one share one
    /// physical cell, whatever their other random streams.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Position of each printed face of the target (its markers move together; a wedge's marker is a face of
    /// its own), per axis, mm. A wedge glued onto a face rests on it: where the draw would sink its low edge
    /// into the face, it is lifted until it touches.
    pub target_face_position_mm: f64,
    /// Orientation of each face about its centre, per axis, degrees.
    pub target_face_rotation_deg: f64,
    /// Where each flat marker's print lies on its face: every corner moved within the face by this, per
    /// axis, mm (the print shifted, turned and stretched along its sides, a rectangle still; a tilted
    /// marker's print ends at its wedge's low edge, so it only moves with its face).
    pub target_print_mm: f64,
    /// Relative error of the calibrated focal lengths.
    pub focal_length_rel: f64,
    /// Error of the calibrated principal point, per axis, pixels.
    pub principal_point_px: f64,
    /// Error of the calibrated first radial distortion coefficient.
    pub distortion_k1: f64,
    /// The lens's focal length, mm: with `intrinsics_calibrated_at_mm`, how much its focal length breathes
    /// between focus at the calibration and at the camera's working distance (thin-lens law).
    pub lens_focal_length_mm: f64,
    /// The distance the lens's intrinsics were calibrated at (a checkerboard near the lens), mm; the lens
    /// then focused on the working distance images with a shorter focal length than calibrated (0: calibrated
    /// where it works).
    pub intrinsics_calibrated_at_mm: f64,
    /// Whether the camera's pose in FB is registered to the tracker's poses of the built target along the
    /// machining path ([`crate::twin::hand_eye`]), absorbing there what the lens and the target get wrong;
    /// false: it is the true pose with the drawn `camera_to_base` error on the camera (the lens's breathing
    /// still applies, unabsorbed: set `intrinsics_calibrated_at_mm = 0` for an exact camera).
    pub hand_eye_registration: bool,
    /// Camera-to-base (hand-eye) calibration, position per axis, mm: the registration's error where the
    /// target was during it (the centre of the machining path's poses). The default, 0.2 mm and 0.01 deg,
    /// is the image noise's share as measured: registered on frames with the sensor's noise instead of
    /// noise-free ones, the hole-milling replay's camera moved 0.38 mm and 0.0045 deg (seed 1 draws 0.38 mm
    /// and 0.017 deg from these). The former 1 mm and 0.05 deg drew 1.9 mm, a constant offset that made
    /// 35 % of hole-milling's mean-square error, where the real recordings' is 0-1 % (`bias_share`).
    pub camera_to_base_mm: f64,
    /// Camera-to-base calibration, rotation per axis about that centre, degrees.
    pub camera_to_base_deg: f64,
    /// Target-to-tool calibration, position per axis, mm.
    pub target_to_tool_mm: f64,
    /// Target-to-tool calibration, rotation per axis, degrees.
    pub target_to_tool_deg: f64,
}

impl Default for ErrorsSection {
    /// The paper's cell: a 3D-printed body with markers glued on by hand, each face 1 mm and 1 deg off its
    /// design (sized from the real LM pose's rotation error, raw E_R 0.67 deg on milling-1, which the
    /// faces' errors dominate: with 0.3 mm and 0.3 deg the twin's was 0.21 deg); a checkerboard calibration
    /// of the lens close to it (300 mm, so the lens breathes at the working distance); a hand-eye
    /// registration against the tracker along the machining path.
    fn default() -> Self {
        Self {
            seed: None,
            target_face_position_mm: 1.0,
            target_face_rotation_deg: 1.0,
            target_print_mm: 0.0,
            focal_length_rel: 0.002,
            principal_point_px: 1.0,
            distortion_k1: 0.005,
            lens_focal_length_mm: 8.5,
            intrinsics_calibrated_at_mm: 300.0,
            hand_eye_registration: true,
            camera_to_base_mm: 0.2,
            camera_to_base_deg: 0.01,
            target_to_tool_mm: 0.5,
            target_to_tool_deg: 0.1,
        }
    }
}

impl ErrorsSection {
    /// No error at all.
    pub fn none() -> Self {
        Self {
            seed: None,
            target_face_position_mm: 0.0,
            target_face_rotation_deg: 0.0,
            target_print_mm: 0.0,
            focal_length_rel: 0.0,
            principal_point_px: 0.0,
            distortion_k1: 0.0,
            lens_focal_length_mm: 8.5,
            intrinsics_calibrated_at_mm: 0.0,
            hand_eye_registration: false,
            camera_to_base_mm: 0.0,
            camera_to_base_deg: 0.0,
            target_to_tool_mm: 0.0,
            target_to_tool_deg: 0.0,
        }
    }

    pub(crate) fn validate(&self) -> Result<(), String> {
        let fields = [
            ("target_face_position_mm", self.target_face_position_mm, 10.0),
            ("target_face_rotation_deg", self.target_face_rotation_deg, 10.0),
            ("target_print_mm", self.target_print_mm, 1.0),
            ("focal_length_rel", self.focal_length_rel, 0.2),
            ("principal_point_px", self.principal_point_px, 100.0),
            ("distortion_k1", self.distortion_k1, 0.5),
            ("lens_focal_length_mm", self.lens_focal_length_mm, 1000.0),
            ("intrinsics_calibrated_at_mm", self.intrinsics_calibrated_at_mm, 1.0e5),
            ("camera_to_base_mm", self.camera_to_base_mm, 100.0),
            ("camera_to_base_deg", self.camera_to_base_deg, 10.0),
            ("target_to_tool_mm", self.target_to_tool_mm, 100.0),
            ("target_to_tool_deg", self.target_to_tool_deg, 10.0),
        ];
        for (name, value, max) in fields {
            if !(value.is_finite() && (0.0..=max).contains(&value)) {
                return Err(format!("[errors] {name} = {value} is not in [0, {max}]"));
            }
        }
        let at = self.intrinsics_calibrated_at_mm;
        if at > 0.0 && at <= self.lens_focal_length_mm {
            return Err(format!(
                "[errors] intrinsics_calibrated_at_mm = {at} is not beyond the lens's focal length ({} mm): \
                 give 0 for a lens calibrated where it works",
                self.lens_focal_length_mm
            ));
        }
        Ok(())
    }
}
