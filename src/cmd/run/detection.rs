//! What `run` reports of the camera stream: its detections against the renderer's truth, and the
//! tracker's error.

use millpose_core::io::run::{DetectionReport, DetectionTruth, MarkersPerFrame, TrackerReport, WorstFrame};
use millpose_core::pipeline::StreamStats;
use millpose_core::pnp::PoseResult;
use millpose_core::pose::MM_PER_M;
use millpose_core::target::Target;
use millpose_sim::twin::{FrameTruth, Twin};

/// How many of the worst frames the report lists.
const WORST_FRAMES: usize = 5;

/// A marker counts as clearly visible (what a detector must find) with sides of at least this, pixels ...
const CLEAR_SIDE_PX: f64 = 20.0;
/// ... seen less than this far off its normal, degrees (beyond, grazing views fail in OpenCV too).
const CLEAR_VIEW_ANGLE_DEG: f64 = 70.0;

/// The frames' detections (`results`: per frame, the ids detected and the pose) against their truth.
pub fn detection_truth(
    target: &Target,
    truth: &[FrameTruth],
    results: &[(Vec<u32>, Option<PoseResult>)],
) -> DetectionTruth {
    let mut d = DetectionTruth::default();
    let (mut pos_sum, mut rot_sum, mut poses) = (0.0, 0.0, 0usize);
    for (frame, (ids, pose)) in truth.iter().zip(results) {
        for m in &frame.markers {
            let found = ids.contains(&m.id);
            d.visible += 1;
            d.detected += usize::from(found);
            if m.clear && m.side_px >= CLEAR_SIDE_PX && m.view_angle_deg < CLEAR_VIEW_ANGLE_DEG {
                d.clear += 1;
                d.clear_detected += usize::from(found);
            }
        }
        for id in ids {
            if target.marker(*id).is_none() {
                d.false_detections += 1;
            } else if !frame.markers.iter().any(|m| m.id == *id) {
                d.unlisted_detections += 1;
            }
        }
        if let Some(r) = pose {
            let p = &r.camera_from_target;
            let mm = (p.translation.vector - frame.camera_from_target.translation.vector).norm() * MM_PER_M;
            let deg = p.rotation.angle_to(&frame.camera_from_target.rotation).to_degrees();
            pos_sum += mm;
            rot_sum += deg;
            poses += 1;
            d.worst_frames.push(WorstFrame {
                frame: frame.index,
                time_s: frame.time_s,
                position_mm: mm,
                rotation_deg: deg,
                markers_used: r.markers_used,
                corners_rejected: r.corners_rejected,
                reprojection_rms_px: r.reprojection_rms_px,
                single_plane: r.single_plane,
            });
            d.worst_frames.sort_by(|a, b| b.position_mm.total_cmp(&a.position_mm));
            d.worst_frames.truncate(WORST_FRAMES);
        }
    }
    if poses > 0 {
        d.lm_camera_position_mm_mean = pos_sum / poses as f64;
        d.lm_camera_rotation_deg_mean = rot_sum / poses as f64;
    }
    d
}

fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 { 0.0 } else { a as f64 / b as f64 }
}

/// The stream's counts with the detections against the truth.
pub fn detection_report(stats: &StreamStats, truth: DetectionTruth) -> DetectionReport {
    DetectionReport {
        frames: stats.frames,
        frames_with_pose: stats.frames_with_pose,
        lm_failures: stats.lm_failures,
        frames_without_markers: stats.frames_without_markers,
        markers_per_frame: MarkersPerFrame {
            mean: stats.markers_per_frame_mean,
            min: stats.markers_per_frame_min,
            max: stats.markers_per_frame_max,
        },
        reprojection_rms_px_mean: stats.reprojection_rms_px_mean,
        samples: stats.samples,
        held_samples: stats.held_samples,
        detection_rate: ratio(truth.detected, truth.visible),
        clear_detection_rate: ratio(truth.clear_detected, truth.clear),
        truth,
        search: stats.search,
    }
}

/// The tracker's error against the true tool pose over the run.
pub fn tracker_report(twin: &Twin) -> TrackerReport {
    let samples = &twin.run.samples;
    let (mut sum, mut max, mut rot) = (0.0f64, 0.0f64, 0.0f64);
    for s in samples {
        let d = (s.fb_from_tool_tracker.translation.vector - s.fb_from_tool.translation.vector).norm() * 1e6;
        sum += d;
        max = max.max(d);
        rot += s.fb_from_tool_tracker.rotation.angle_to(&s.fb_from_tool.rotation).to_degrees();
    }
    let n = samples.len().max(1) as f64;
    TrackerReport { position_um_mean: sum / n, position_um_max: max, rotation_deg_mean: rot / n }
}

/// The detection lines of the text report.
pub fn detection_text(d: &DetectionReport) -> String {
    format!(
        "\ndetection: {} frames, {} with a pose, {} LM failures, {} without markers; markers per frame {:.1} \
         (min {}, max {}, {:.1} of them kept from the frame before); {:.1} % of visible markers found ({:.1} % \
         of clear ones), {} false; reprojection RMS {:.3} px; {} of {} samples held a pose\ncamera pose against \
         the truth: {:.3} mm, {:.4} deg mean\n",
        d.frames,
        d.frames_with_pose,
        d.lm_failures,
        d.frames_without_markers,
        d.markers_per_frame.mean,
        d.markers_per_frame.min,
        d.markers_per_frame.max,
        d.search.kept_markers as f64 / d.frames.max(1) as f64,
        100.0 * d.detection_rate,
        100.0 * d.clear_detection_rate,
        d.truth.false_detections,
        d.reprojection_rms_px_mean,
        d.held_samples,
        d.samples,
        d.truth.lm_camera_position_mm_mean,
        d.truth.lm_camera_rotation_deg_mean,
    )
}
