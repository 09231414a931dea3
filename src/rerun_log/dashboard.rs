//! The dashboard the recording opens with: the blueprint of its views, and how it is written into a
//! recording or a viewer's stream.

use anyhow::{Context, Result};

/// The views' names, as the viewer shows them.
pub mod views {
    /// The whole cell in 3D.
    pub const CELL: &str = "Cell: robot, target, camera, tool paths";
    /// The tool paths alone in 3D.
    pub const TOOL_PATHS: &str = "Tool paths: truth, LM and each method";
    /// The camera image.
    pub const CAMERA: &str = "Camera: detected (cyan) and true (yellow) corners";
    /// Position errors.
    pub const POSITION: &str = "Position error against the tracker (mm)";
    /// Rotation errors.
    pub const ROTATION: &str = "Rotation error against the tracker (deg)";
    /// Markers per frame.
    pub const MARKERS: &str = "Markers detected per frame";
    /// Reprojection RMS.
    pub const REPROJECTION: &str = "Reprojection RMS of the LM pose (px)";
    /// The run's table.
    pub const TABLE: &str = "Results";
}

/// The layout the recording opens with: the cell large on the left with the tool paths and the camera
/// image under it; on the right the position and rotation errors of every method overlaid (one colour a
/// method, as in the PNG plots), the detection statistics and the run's table. Each view shows a whole
/// entity group, so a method that was not run leaves no empty panel. Returns the blueprint and the
/// blueprint paths of its time-series views (which [`send_dashboard`] makes show the whole run).
pub fn dashboard() -> (rerun::blueprint::Blueprint, Vec<String>) {
    use rerun::blueprint::{
        Blueprint, BlueprintPanel, ContainerLike, Horizontal, SelectionPanel, Spatial2DView, Spatial3DView,
        TextDocumentView, TimePanel, TimeSeriesView, Vertical,
        components::{PanelState, PlayState},
    };
    let mut series = Vec::new();
    let mut plot = |name: &str, origin: &str| -> ContainerLike {
        let view = ContainerLike::from(TimeSeriesView::new(name).with_origin(origin));
        if let ContainerLike::View(v) = &view {
            series.push(v.blueprint_path().to_string());
        }
        view
    };
    let cell = Spatial3DView::new(views::CELL).with_origin("world");
    let paths = Spatial3DView::new(views::TOOL_PATHS)
        .with_origin("world")
        .with_contents(["+ world/trajectories/**", "+ world/tool/**"]);
    let camera = Spatial2DView::new(views::CAMERA).with_origin("world/camera/image");
    let left = Vertical::new([cell.into(), Horizontal::new([paths.into(), camera.into()]).into()])
        .with_row_shares([3.0, 2.0]);
    let right = Vertical::new([
        plot(views::POSITION, "errors/position_mm"),
        plot(views::ROTATION, "errors/rotation_deg"),
        plot(views::MARKERS, "detection/markers"),
        plot(views::REPROJECTION, "detection/reprojection_rms_px"),
        TextDocumentView::new(views::TABLE).with_origin("report/table").into(),
    ])
    .with_row_shares([3.0, 3.0, 2.0, 2.0, 3.0]);
    let blueprint =
        Blueprint::new(Horizontal::new([left.into(), right.into()]).with_column_shares([3.0, 2.0]))
            .with_auto_views(false)
            .with_blueprint_panel(BlueprintPanel::from_state(PanelState::Collapsed))
            .with_selection_panel(SelectionPanel::from_state(PanelState::Collapsed))
            .with_time_panel(
                TimePanel::new()
                    .with_state(PanelState::Collapsed)
                    .with_timeline("time")
                    .with_play_state(PlayState::Paused),
            );
    (blueprint, series)
}

/// Writes the dashboard into `rec`, with each plot's time axis over the whole run (the SDK's views take no
/// axis settings: the blueprint is staged in memory and the axes added to its store before it is sent).
pub fn send_dashboard(rec: &rerun::RecordingStream) -> Result<()> {
    use rerun::external::re_sdk_types::blueprint::archetypes::TimeAxis;
    use rerun::external::re_sdk_types::blueprint::components::TimeRange;
    use rerun::external::re_sdk_types::datatypes::TimeRange as Range;
    use rerun::log::LogMsg;

    let (blueprint, series) = dashboard();
    let (staging, storage) = rerun::RecordingStreamBuilder::new(super::APPLICATION).memory()?;
    blueprint.send(&staging, rerun::blueprint::BlueprintActivation::default())?;
    staging.flush_blocking()?;
    let (mut messages, mut activation) = (Vec::new(), None);
    for message in storage.take() {
        match message {
            LogMsg::BlueprintActivationCommand(command) => activation = Some(command),
            m if m.store_id().kind() == rerun::StoreKind::Blueprint => messages.push(m),
            _ => {}
        }
    }
    let activation = activation.context("the blueprint was staged without its activation")?;
    let (axes, axes_storage) = rerun::RecordingStreamBuilder::new(super::APPLICATION)
        .recording_id(activation.blueprint_id.recording_id().clone())
        .blueprint()
        .memory()?;
    axes.set_time_sequence("blueprint", 0);
    for view in &series {
        axes.log(format!("{view}/TimeAxis"), &TimeAxis::new().with_view_range(TimeRange(Range::EVERYTHING)))?;
    }
    axes.flush_blocking()?;
    messages.extend(axes_storage.take().into_iter().filter(|m| matches!(m, LogMsg::ArrowMsg(..))));
    rec.send_blueprint(messages, activation);
    Ok(())
}

/// Where a viewer started with `rerun` listens.
pub const DEFAULT_VIEWER_URL: &str = "rerun+http://127.0.0.1:9876/proxy";

/// A clap parser for a viewer's address (`rerun+http://HOST:PORT/proxy`).
pub fn viewer_url(text: &str) -> std::result::Result<String, String> {
    text.parse::<rerun::external::re_uri::ProxyUri>().map(|_| text.to_string()).map_err(|e| {
        format!("not a viewer's address ({e}); a running `rerun` listens on {DEFAULT_VIEWER_URL}")
    })
}
