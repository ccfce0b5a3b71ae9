//! The default layout of a forecast recording, and the y-up mirror of its planes.

use super::*;

/// The y-up mirror of the ground plane and the calibration panel.
pub(in crate::record) fn y_up() -> Transform3D {
    Transform3D::from_scale([1.0, -1.0, 1.0])
}

/// The default layout. The blueprint, selection and time panels start collapsed so
/// that the views have the room (each opens with a click; the collapsed time panel
/// keeps its play button and scrubber, on `timeline`).
pub fn blueprint(timeline: &str) -> Blueprint {
    // Short titles, so that they read in views 170 px wide (a 1280 x 800 window).
    let scene = Horizontal::new([
        // The origin is the root so that the transform at `scene` (y up) applies.
        Spatial2DView::new("scene (m, y up)").with_origin("/").with_contents(["/scene/**"]).into(),
        Spatial2DView::new("key").with_origin("/key").into(),
    ])
    .with_column_shares([5.0, 1.0]);
    // On `horizon` (one window played out) the per-window series are one point each:
    // the window's error and region size per step of the playout instead.
    let series: ContainerLike = if timeline == "horizon" {
        Horizontal::new([
            TimeSeriesView::new("error at the step (m)").with_origin("/horizon_metrics/error").into(),
            TimeSeriesView::new("1-sigma total (m)").with_origin("/horizon_metrics/sigma").into(),
        ])
        .into()
    } else {
        Horizontal::new([
            TimeSeriesView::new("error (m)").with_origin("/metrics/error").into(),
            TimeSeriesView::new("NLL").with_origin("/metrics/nll").into(),
            TimeSeriesView::new("PICP").with_origin("/metrics/coverage").into(),
        ])
        .into()
    };
    let layout = Blueprint::new(
        Horizontal::new([
            scene.into(),
            Vertical::new([
                series,
                Horizontal::new([
                    Spatial2DView::new("calibration").with_origin("/").with_contents(["/calibration/**"]).into(),
                    BarChartView::new("error/step (m)").with_origin("/horizon/error").into(),
                    Spatial2DView::new("var shares").with_origin("/").with_contents(["/shares/**"]).into(),
                ])
                .into(),
                // One at a time, each the column's whole width (the summary's table and
                // the window's lines are wide).
                Tabs::new([
                    TextDocumentView::new("window").with_origin("/window_info").into(),
                    TextDocumentView::new("summary").with_origin("/summary").into(),
                ])
                .into(),
            ])
            .with_row_shares([2.0, 2.5, 3.5])
            .into(),
        ])
        // The scene is about square: half the width holds it, and the other half gives
        // three views side by side room for their titles at 1280 x 800.
        .with_column_shares([1.1, 1.0]),
    )
    .with_auto_views(false);
    with_collapsed_panels(layout, timeline)
}

/// The blueprint with the blueprint, selection and time panels collapsed (each opens
/// with a click; the collapsed time panel keeps its play button and scrubber, on
/// `timeline`), so that the views have the room.
pub(in crate::record) fn with_collapsed_panels(b: Blueprint, timeline: &str) -> Blueprint {
    let collapsed = || rerun::blueprint::components::PanelState::Collapsed;
    b.with_blueprint_panel(BlueprintPanel::new().with_state(collapsed()))
        .with_selection_panel(SelectionPanel::new().with_state(collapsed()))
        .with_time_panel(TimePanel::new().with_state(collapsed()).with_timeline(timeline))
}
