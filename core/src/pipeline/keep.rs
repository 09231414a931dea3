//! Markers kept from frame to frame: a marker the last frame used and this one's search missed is looked for
//! again where this frame's pose puts it ([`Detector::refind`]), and kept when its bits read its id there.
//!
//! The search finds a marker only where its thresholded blob is a quadrilateral. An oblique marker's narrow
//! border breaks up in some frames and not in others, with the noise and the pixel grid's phase: found in
//! one frame and missed in the next, it moves the pose by what its corners disagree with the others (the
//! target's build errors), frame after frame. A tracker that keeps what it has found holds the marker
//! set until a marker truly cannot be read, and takes in a new one only when the search finds it: the set
//! then changes at moments of its own, and holds in between. The real camera's LM rotation error holds
//! plateaus for 0.3-1.5 s and jumps between them about once a second (`rot_jump_rate`, docs/fidelity.md);
//! on the twin's replays, the pose's rotation error jumped so 2.2-2.7 times a second without keeping, and
//! 0.45-1.1 times with it (milling-1, milling-2, hole-milling).

use nalgebra::{Isometry3, Point2, Point3};

use super::Calibration;
use crate::aruco::{Detection, Detector};
use crate::image::GrayView;

/// A kept marker's refined corners lie at most this far from where the pose projects them, pixels. The bits
/// read from the refined corners already tell a quad a cell off; this keeps the refinement from taking
/// another marker's edges. The pose is solved from the other markers, and the target's build errors put a
/// marker a few pixels off where they project it (on the first 300 s of the twin's milling-1 replay, a bound
/// of 3 px kept 1.4 markers a frame where none kept 1.8, and the camera's pose was 1.4 mm farther from the
/// truth, 30.4 against 29.0 mm on average; the markers seen there are 14-40 px wide).
pub const MAX_SHIFT_PX: f64 = 8.0;

/// Every projected corner lies this far inside the image, pixels (the edge profiles reach beyond the
/// corners).
const MARGIN_PX: f64 = 4.0;

/// The ids the last frame used, to look for again.
#[derive(Debug, Default)]
pub(super) struct KeptMarkers {
    last: Vec<u32>,
    looking: Vec<u32>,
}

impl KeptMarkers {
    /// Looks for the markers of the last frame that `detections` lacks where `camera_from_target` projects
    /// them (those facing the camera and inside the image), and adds those found; returns how many.
    pub fn look_again(
        &mut self,
        detector: &mut Detector,
        image: &GrayView<'_>,
        calibration: &Calibration,
        camera_from_target: &Isometry3<f64>,
        detections: &mut Vec<Detection>,
    ) -> usize {
        let (camera, target) = (&calibration.camera, &calibration.target);
        let (w, h) = (image.width() as f64, image.height() as f64);
        let eye = camera_from_target.inverse() * Point3::origin();
        self.looking.clear();
        self.looking.extend(self.last.iter().filter(|id| detections.iter().all(|d| d.id != **id)));
        let mut kept = 0;
        for &id in &self.looking {
            let Some(marker) = target.marker(id) else { continue };
            if marker.normal().dot(&(eye - marker.centre())) <= 0.0 {
                continue;
            }
            let mut quad = [Point2::origin(); 4];
            let mut inside = true;
            for (q, corner) in quad.iter_mut().zip(&marker.corners_m) {
                match camera.project(&(camera_from_target * corner)) {
                    Some(uv)
                        if uv.x >= MARGIN_PX
                            && uv.y >= MARGIN_PX
                            && uv.x < w - MARGIN_PX
                            && uv.y < h - MARGIN_PX =>
                    {
                        *q = uv
                    }
                    _ => inside = false,
                }
            }
            if !inside {
                continue;
            }
            let Some(found) = detector.refind(image, &quad, id, Some(camera)) else { continue };
            if found.corners_px.iter().zip(&quad).all(|(a, b)| (a - b).norm() <= MAX_SHIFT_PX) {
                detections.push(found);
                kept += 1;
            }
        }
        kept
    }

    /// Remembers the markers `detections` holds for the next frame.
    pub fn remember(&mut self, detections: &[Detection]) {
        self.last.clear();
        self.last.extend(detections.iter().map(|d| d.id));
    }
}
