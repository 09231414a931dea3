//! `track`'s live view in rerun: the camera image with the detected corners, the LM and corrected tool in
//! 3D (fixed base frame, metres), their positions and the latency as time series on the `time` timeline
//! (the frames' host time), laid out by its own blueprint.
//!
//! Entities: `world/camera` (the calibrated camera pose) with `world/camera/image` (pinhole, images every
//! `image_every` frames, `world/camera/image/corners`); `world/tool/lm`, `world/tool/corrected`;
//! `track/position_mm/<axis>/{lm,corrected}`; `track/latency_ms/total`; `track/markers`.

use std::path::Path;

use anyhow::{Context, Result};

use millpose_core::aruco::Detection;
use millpose_core::live::track::TrackLine;
use millpose_core::pipeline::Calibration;
use millpose_core::sources::CameraFrame;

use super::{APPLICATION, colour, encode_jpeg, pinhole, transform};

/// The live view being written or streamed.
pub struct TrackLog {
    rec: rerun::RecordingStream,
    image_every: usize,
}

fn blueprint() -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{
        Blueprint, BlueprintPanel, Horizontal, SelectionPanel, Spatial2DView, Spatial3DView, TimePanel,
        TimeSeriesView, Vertical, components::PanelState,
    };
    let camera = Spatial2DView::new("Camera: detected corners").with_origin("world/camera/image");
    let tool = Spatial3DView::new("Tool: LM and corrected (fixed base frame)").with_origin("world");
    let left = Vertical::new([camera.into(), tool.into()]);
    let right = Vertical::new([
        TimeSeriesView::new("x (mm): LM and corrected").with_origin("track/position_mm/x").into(),
        TimeSeriesView::new("y (mm)").with_origin("track/position_mm/y").into(),
        TimeSeriesView::new("z (mm)").with_origin("track/position_mm/z").into(),
        TimeSeriesView::new("Latency from arrival (ms)").with_origin("track/latency_ms").into(),
        TimeSeriesView::new("Markers detected").with_origin("track/markers").into(),
    ]);
    Blueprint::new(Horizontal::new([left.into(), right.into()]).with_column_shares([2.0, 3.0]))
        .with_auto_views(false)
        .with_blueprint_panel(BlueprintPanel::from_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::from_state(PanelState::Collapsed))
        .with_time_panel(TimePanel::new().with_state(PanelState::Collapsed).with_timeline("time"))
}

impl TrackLog {
    /// Writes to `save` and/or streams to the viewer at `connect`; logs the camera and the series' styles.
    pub fn create(
        save: Option<&Path>,
        connect: Option<&str>,
        calibration: &Calibration,
        image_every: usize,
    ) -> Result<Self> {
        let builder = rerun::RecordingStreamBuilder::new(APPLICATION);
        let creating = || "creating the rerun recording".to_string();
        let rec = match (save, connect) {
            (Some(path), None) => {
                builder.save(path).with_context(|| format!("creating {}", path.display()))?
            }
            (None, Some(url)) => {
                let uri: rerun::external::re_uri::ProxyUri =
                    url.parse().map_err(|e| anyhow::anyhow!("{url}: {e}"))?;
                builder.set_sinks((rerun::sink::GrpcSink::new(uri),)).with_context(creating)?
            }
            (Some(path), Some(url)) => {
                let uri: rerun::external::re_uri::ProxyUri =
                    url.parse().map_err(|e| anyhow::anyhow!("{url}: {e}"))?;
                let file = rerun::sink::FileSink::new(path).with_context(creating)?;
                builder.set_sinks((file, rerun::sink::GrpcSink::new(uri))).with_context(creating)?
            }
            (None, None) => anyhow::bail!("a rerun view needs --rerun-save or --rerun-connect"),
        };
        blueprint().send(&rec, rerun::blueprint::BlueprintActivation::default())?;
        rec.log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
        rec.log_static("world/camera", &transform(&calibration.fb_from_camera))?;
        rec.log_static("world/camera/image", &pinhole(&calibration.camera))?;
        for (name, who) in [("lm", "lm"), ("corrected", "snfir")] {
            rec.log_static(
                format!("world/tool/{name}"),
                &rerun::Points3D::update_fields().with_radii([0.003]).with_colors([colour(who)]),
            )?;
            for axis in ["x", "y", "z"] {
                rec.log_static(
                    format!("track/position_mm/{axis}/{name}"),
                    &rerun::SeriesLines::new().with_colors([colour(who)]).with_names([name]),
                )?;
            }
        }
        Ok(Self { rec, image_every: image_every.max(1) })
    }

    /// One frame's line (and, every `image_every` frames, its image with the corners).
    pub fn frame(&self, frame: &CameraFrame, line: &TrackLine, detections: &[Detection]) -> Result<()> {
        // The viewer's timeline starts at zero: a clock from before it (negative stamps) is shown at zero.
        self.rec.set_duration_secs("time", frame.time_s.max(0.0));
        if frame.index.is_multiple_of(self.image_every) {
            let jpeg = encode_jpeg(&frame.image)?;
            self.rec.log(
                "world/camera/image",
                &rerun::EncodedImage::from_file_contents(jpeg).with_media_type(rerun::MediaType::JPEG),
            )?;
            let corners: Vec<[f32; 2]> = detections
                .iter()
                .flat_map(|d| d.corners_px.iter().map(|c| [c.x as f32, c.y as f32]))
                .collect();
            self.rec.log("world/camera/image/corners", &rerun::Points2D::new(corners).with_radii([2.0]))?;
        }
        for (name, pose) in [("lm", &line.lm), ("corrected", &line.corrected)] {
            let Some(p) = pose else { continue };
            let m = [(p.x_mm * 1e-3) as f32, (p.y_mm * 1e-3) as f32, (p.z_mm * 1e-3) as f32];
            self.rec
                .log(format!("world/tool/{name}"), &rerun::Points3D::update_fields().with_positions([m]))?;
            for (axis, v) in [("x", p.x_mm), ("y", p.y_mm), ("z", p.z_mm)] {
                self.rec.log(format!("track/position_mm/{axis}/{name}"), &rerun::Scalars::single(v))?;
            }
        }
        self.rec.log("track/latency_ms/total", &rerun::Scalars::single(line.latency_ms.total))?;
        self.rec.log("track/markers", &rerun::Scalars::single(line.markers.len() as f64))?;
        Ok(())
    }

    /// Flushes the recording.
    pub fn finish(self) -> Result<()> {
        self.rec.flush_blocking()?;
        Ok(())
    }
}
