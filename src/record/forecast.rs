//! Forecast recordings (SPEC 6). Three timelines:
//!
//! - `time`, the scene as it plays: each window at its last observed second, logged
//!   under its pedestrian's own entity, so that at any second every pedestrian present
//!   shows with the latest forecast made for it (a pedestrian is cleared once it has no
//!   window 0.4 s later). The window picked last (the highlighted one) also shows its
//!   truth and measurements.
//! - `window`, one window per step in the order of their last observed second (the
//!   crowd's entities show the scene at that window's second, the window highlighted).
//! - `horizon`, the recording's first window played out step by step from 0 s (the
//!   present) to 4.8 s: its observed track, the truth and the mean up to that step and
//!   its regions up to that step, in the fixed frame of the scene.
//!
//! The ground plane is drawn y-up (x right, y up, as on a map and in the terminal app):
//! the `scene` and `calibration` entities carry a static transform that mirrors y, the
//! one mechanism for every spatial view (Rerun's 2D views draw +y downward). A static
//! frame with metre ticks (`scene/frame`) fixes the scene view's bounds and gives it a
//! scale.
//!
//! Entity layout (all positions in metres, world frame of the scene):
//!
//! | entity | archetype | what |
//! |---|---|---|
//! | `scene` | Transform3D (static) | the y-up mirror of the ground plane |
//! | `scene/frame`, `scene/frame/ticks` | LineStrips2D, Points2D (static) | the view's bounds with ticks and labels in metres |
//! | `scene/pedestrians/{id}/track` | LineStrips2D, Points2D | its 8 observed clean positions (green) |
//! | `scene/pedestrians/{id}/position` | Points2D | where it is at its last observed second, labelled by id |
//! | `scene/pedestrians/{id}/forecast` | LineStrips2D | its mean forecast from the last observed position (white) |
//! | `scene/pedestrians/{id}/regions/{aleatoric,epistemic,sensing,total}` | LineStrips2D | 1-sigma regions at the drawn steps (1.2, 2.4, 3.6, 4.8 s; all 12 with `--all-steps`): ellipses of A, E, S and the exact Minkowski boundary of S + Sigma* |
//! | `scene/pedestrians/{id}/forecast/modes`, `.../regions/modes` | LineStrips2D | a network of several modes only: each drawn mode's path (at most 8, the heaviest, labelled with its weight, more opaque for a heavier mode) and its own region at the drawn steps (its covariance's Minkowski sum with the sensing ellipse) |
//! | `scene/window/{truth,truth/line,measured,marker}` | Points2D, LineStrips2D | the highlighted window: its 12 future positions (red), the 8 measured positions the model saw (grey), a ring around its pedestrian |
//! | `scene/crowd/tracks`, `scene/crowd/positions` | LineStrips2D, Points2D | every other pedestrian present at the window's last observed frame, also those without a window of their own (faint) |
//! | `scene/playout/{observed,truth,mean,modes}`, `scene/playout/regions/{kind,modes}` | LineStrips2D, Points2D | on `horizon` only: the first window's track, truth and mean (and modes) up to the step, its regions up to the step |
//! | `key/{name}` | LineStrips2D (static) | the colour key beside the scene, one labelled line per colour |
//! | `window_info/playout` | TextDocument | on `horizon`: which window plays out |
//! | `horizon_metrics/{error,sigma}` | Scalars | on `horizon`: the played-out window's displacement error at the step and its total region's 1-sigma size (m) |
//! | `metrics/error/{ade,fde}` | Scalars | the window's displacement errors (m) |
//! | `metrics/nll` | Scalars | its negative log-likelihood (nats per point) |
//! | `metrics/coverage/{picp_pred,picp_total}` | Scalars | its coverage of the truth (the share of its 12 true positions inside the 1-sigma regions) |
//! | `identity/{scene,pedestrian}` | TextDocument | which scene and pedestrian the window is (a query can group by them) |
//! | `identity/{start_frame,observed_speed}` | Scalars | its first observed frame and its observed speed (m/s, first to last observed position) |
//! | `calibration` | Transform3D (static) | the same y-up mirror |
//! | `calibration/{ideal,before,after}` | LineStrips2D, Points2D (static) | coverage against nominal level over the logged windows: the ideal diagonal, as forecast, and under online recalibration (ACI, gamma 0.03), labelled with their MACE |
//! | `horizon/error` | BarChart (static) | mean displacement error (m) per future step, against its horizon in seconds (0.4 to 4.8) |
//! | `shares` | Transform3D (static) | the same y-up mirror |
//! | `shares/{aleatoric,epistemic,sensing}`, `shares/ticks` | LineStrips2D, Points2D (static) | each kind's share of the total variance (trace) at the drawn steps over the logged windows, stacked into one bar of height 1 per step (aleatoric at the bottom); the summary lists the same shares in % |
//! | `summary` | TextDocument (static) | model (its provenance label), R level, seed, scene, pedcast version |
//! | `window_info` | TextDocument | the current window's id and metrics |
//!
//! The default blueprint shows the scene (three fifths of the width) with the colour
//! key under it; on the right the metrics (one view per unit), the calibration curve
//! beside the error per horizon step, the summary and the current window.

use super::Recording;
use crate::data::crowd::{Crowd, Neighbour};
use crate::data::{Window, OBS_LEN};
use crate::error::Result;
use crate::filter::DT_S;
use crate::forecast::{drawn_steps, Forecast, Forecaster, Observation, Pipeline, Region, Sensing};
use crate::job::Control;
use crate::metrics::{calibration_curve, mace, online_window_coverage, Metrics, MetricsAccumulator};
use crate::request::Provenance;
use rerun::blueprint::{
    BarChartView, Blueprint, BlueprintPanel, ContainerLike, Horizontal, SelectionPanel, Spatial2DView, Tabs,
    TextDocumentView, TimePanel, TimeSeriesView, Vertical,
};
use rerun::{
    BarChart, Clear, Color, EntityPath, EntityPathPart, LineStrips2D, Points2D, Scalars, TextDocument, Transform3D,
};
use std::collections::HashMap;
use std::path::Path;

/// Colours that read on the viewer's light and dark themes alike: observed green,
/// truth red, mean blue (the paper's); the four kinds orange, violet, teal and magenta.
pub const OBSERVED: [u8; 3] = [40, 170, 60];
pub const TRUTH: [u8; 3] = [220, 40, 40];
pub const FORECAST: [u8; 3] = [30, 100, 235];
pub const MEASURED: [u8; 3] = [130, 130, 130];
pub const ALEATORIC: [u8; 3] = [235, 140, 0];
pub const EPISTEMIC: [u8; 3] = [140, 60, 230];
pub const SENSING: [u8; 3] = [0, 180, 195];
pub const TOTAL: [u8; 3] = [225, 0, 170];
/// A mode's path (blue as the mean, its opacity its weight) and its own region.
pub const MODE: [u8; 3] = [60, 150, 255];
pub const MODE_REGION: [u8; 3] = [245, 120, 215];
/// The other pedestrians: faint grey.
pub const CROWD: [u8; 4] = [160, 160, 160, 110];
/// The scene's frame and its ticks.
pub const FRAME: [u8; 4] = [120, 120, 120, 160];
/// The calibration curve before and after recalibration, and the ideal diagonal.
pub const BEFORE: [u8; 3] = [240, 130, 30];
pub const AFTER: [u8; 3] = [80, 150, 255];
pub const IDEAL: [u8; 3] = [150, 150, 150];

/// The colour of each region kind, in the order of [`Region::ALL`].
pub const REGION_COLORS: [[u8; 3]; 4] = [ALEATORIC, EPISTEMIC, SENSING, TOTAL];

/// Draw order of each region kind (higher on top): the total, the largest, at the
/// bottom, then aleatoric, epistemic and sensing (usually the smallest) on top, so
/// that every kind shows.
const REGION_DRAW_ORDER: [f32; 4] = [11.0, 12.0, 13.0, 10.0];

/// Line widths of each region kind, in UI points (the same on screen at any zoom): the
/// total widest.
const REGION_RADII: [f32; 4] = [0.9, 0.9, 0.9, 1.4];

/// Vertices per ellipse.
const ELLIPSE_POINTS: usize = 24;

/// The y-up mirror of the ground plane and the calibration panel.
pub(super) fn y_up() -> Transform3D {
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
pub(super) fn with_collapsed_panels(b: Blueprint, timeline: &str) -> Blueprint {
    let collapsed = || rerun::blueprint::components::PanelState::Collapsed;
    b.with_blueprint_panel(BlueprintPanel::new().with_state(collapsed()))
        .with_selection_panel(SelectionPanel::new().with_state(collapsed()))
        .with_time_panel(TimePanel::new().with_state(collapsed()).with_timeline(timeline))
}

fn color(c: [u8; 3]) -> Color {
    Color::from_rgb(c[0], c[1], c[2])
}

fn rgba(c: [u8; 4]) -> Color {
    Color::from_unmultiplied_rgba(c[0], c[1], c[2], c[3])
}

fn pts(v: &[[f64; 2]]) -> Vec<[f32; 2]> {
    v.iter().map(|p| [p[0] as f32, p[1] as f32]).collect()
}

/// Logs the summary (static).
pub fn log_summary(rec: &Recording, p: &Provenance) -> Result<()> {
    log_summary_with(rec, p, "")
}

/// The summary with `extra` markdown after it (the calibration of the windows written,
/// once they are).
fn log_summary_with(rec: &Recording, p: &Provenance, extra: &str) -> Result<()> {
    let steps = if p.all_steps { "all 12 steps" } else { "1.2, 2.4, 3.6 and 4.8 s (--all-steps: all 12)" };
    let md = format!(
        "# pedcast forecasts\n\n\
         | | |\n|---|---|\n| model | {} |\n| R level | {} |\n{}| source / scene | {} / {} |\n\
         | windows | {} |\n| pedcast | {} |\n\n\
         Timelines: `time`, the scene as it plays, every pedestrian with its latest forecast; `window`, one \
         forecast per step, highlighted; `horizon`, the first window played out step by step (0 to 4.8 s). \
         Regions (1 sigma) at {steps}; the key is under the scene. The ground plane is drawn y up.\n{extra}",
        p.model,
        p.r_level,
        p.seed.map_or(String::new(), |s| format!("| noise seed | {s} (simulated noise) |\n")),
        p.source,
        p.scene,
        p.windows,
        env!("CARGO_PKG_VERSION")
    );
    rec.log_static("summary", &TextDocument::from_markdown(md))
}

/// The entity of a pedestrian: `scene/pedestrians/{id}` (with its file when a scene
/// has several, `{file}:{id}`).
pub fn pedestrian_path(w: &Window, with_file: bool) -> EntityPath {
    let id = if with_file { format!("{}:{}", w.file, w.ped_id) } else { w.ped_id.clone() };
    EntityPath::new(vec![EntityPathPart::new("scene"), EntityPathPart::new("pedestrians"), EntityPathPart::new(id)])
}

fn child(path: &EntityPath, parts: &[&str]) -> EntityPath {
    let mut p = path.clone();
    for part in parts {
        p = p.join(&EntityPath::new(vec![EntityPathPart::new(*part)]));
    }
    p
}

/// The 1-sigma boundaries of `region` at `steps` of `f`.
fn rings(f: &Forecast, region: Region, steps: &[usize]) -> Vec<Vec<[f32; 2]>> {
    steps.iter().map(|&k| pts(&f.steps[k].region_boundary(region, ELLIPSE_POINTS))).collect()
}

/// Logs the region rings of `f` at `steps` under `base/{kind}`.
fn log_regions(rec: &Recording, base: &EntityPath, f: &Forecast, steps: &[usize]) -> Result<()> {
    if !f.has_uncertainty {
        return Ok(());
    }
    for (i, region) in Region::ALL.into_iter().enumerate() {
        let mut rings = rings(f, region, steps);
        if region == Region::Total {
            // Where the total lies on the aleatoric ring (sensing and epistemic add
            // almost nothing), dashed, so that the two read apart.
            rings = steps
                .iter()
                .zip(rings)
                .flat_map(|(&k, ring)| {
                    if f.steps[k].total_on_aleatoric() {
                        let as_f64: Vec<[f64; 2]> = ring.iter().map(|p| [p[0] as f64, p[1] as f64]).collect();
                        crate::uncertainty::dashes(&as_f64).into_iter().map(|d| pts(&d)).collect()
                    } else {
                        vec![ring]
                    }
                })
                .collect();
        }
        let strips = LineStrips2D::new(rings)
            .with_colors([color(REGION_COLORS[i])])
            .with_radii([rerun::Radius::new_ui_points(REGION_RADII[i])])
            .with_draw_order(REGION_DRAW_ORDER[i]);
        rec.log(child(base, &[region.name()]), &strips)?;
    }
    Ok(())
}

/// Logs the drawn modes of a forecast of several modes under `path` (one strip each,
/// labelled with its weight, more opaque for a heavier mode, up to step `upto`) and
/// their regions at `steps` under `regions`; nothing for one mode.
fn log_modes(
    rec: &Recording,
    (path, regions): (EntityPath, EntityPath),
    w: &Window,
    f: &Forecast,
    steps: &[usize],
    upto: usize,
) -> Result<()> {
    if !f.is_multimodal() {
        return Ok(());
    }
    let modes = crate::modes::drawn_modes(&f.components);
    let last = w.observed()[OBS_LEN - 1];
    let strips: Vec<Vec<[f32; 2]>> = modes
        .iter()
        .map(|c| pts(&std::iter::once(last).chain(c.steps[..upto].iter().map(|s| s.0)).collect::<Vec<_>>()))
        .collect();
    let alpha = |weight: f64| (90.0 + 165.0 * weight.clamp(0.0, 1.0).sqrt()) as u8;
    rec.log(
        path,
        &LineStrips2D::new(strips)
            .with_colors(modes.iter().map(|c| rgba([MODE[0], MODE[1], MODE[2], alpha(c.weight)])))
            .with_labels(modes.iter().map(|c| format!("{:.2}", c.weight)))
            .with_draw_order(19.0),
    )?;
    let rings: Vec<Vec<[f32; 2]>> = modes
        .iter()
        .flat_map(|c| {
            steps.iter().map(move |&k| {
                let (mean, cov) = c.steps[k];
                pts(&crate::uncertainty::minkowski_boundary(f.steps[k].sensing, cov, mean, ELLIPSE_POINTS))
            })
        })
        .collect();
    rec.log(
        regions,
        &LineStrips2D::new(rings)
            .with_colors([color(MODE_REGION)])
            .with_radii([rerun::Radius::new_ui_points(0.8)])
            .with_draw_order(9.0),
    )?;
    Ok(())
}

/// The mean forecast as a line from the last observed position.
fn mean_line(w: &Window, f: &Forecast, upto: usize) -> Vec<[f32; 2]> {
    let last = w.observed()[OBS_LEN - 1];
    pts(&std::iter::once(last).chain(f.steps[..upto].iter().map(|st| st.mean)).collect::<Vec<_>>())
}

/// The truth as a line from the last observed position.
fn truth_line(w: &Window, upto: usize) -> Vec<[f32; 2]> {
    let last = w.observed()[OBS_LEN - 1];
    let upto = upto.min(w.future().len());
    pts(&std::iter::once(last).chain(w.future()[..upto].iter().copied()).collect::<Vec<_>>())
}

/// Logs a pedestrian's own entity `ped` with one window's forecast: its observed track,
/// its position (labelled by id), the mean forecast and the regions at `steps`.
pub fn log_pedestrian(rec: &Recording, ped: &EntityPath, w: &Window, f: &Forecast, steps: &[usize]) -> Result<()> {
    let observed = pts(w.observed());
    let last = observed[OBS_LEN - 1];
    rec.log(child(ped, &["track"]), &LineStrips2D::new([observed.clone()]).with_colors([color(OBSERVED)]))?;
    rec.log(
        child(ped, &["track", "points"]),
        &Points2D::new(observed).with_colors([color(OBSERVED)]).with_radii([0.035]),
    )?;
    rec.log(
        child(ped, &["position"]),
        &Points2D::new([last])
            .with_colors([color(OBSERVED)])
            .with_radii([0.07])
            .with_labels([w.ped_id.clone()])
            .with_show_labels(false),
    )?;
    rec.log(
        child(ped, &["forecast"]),
        &LineStrips2D::new([mean_line(w, f, f.steps.len())]).with_colors([color(FORECAST)]).with_draw_order(20.0),
    )?;
    let modes = (child(ped, &["forecast", "modes"]), child(ped, &["regions", "modes"]));
    log_modes(rec, modes, w, f, steps, f.steps.len())?;
    log_regions(rec, &child(ped, &["regions"]), f, steps)
}

/// How one window is drawn.
pub struct WindowDraw<'a> {
    /// Its pedestrian's entity, `scene/pedestrians/{id}`.
    pub pedestrian: EntityPath,
    /// The steps whose regions are drawn.
    pub steps: &'a [usize],
}

/// Logs one window's forecast at step `index` of the `window` timeline and at its last
/// observed second on `time`: under its pedestrian's entity, as the highlighted
/// window, with its metrics `m` and the pedestrians around it.
#[allow(clippy::too_many_arguments)]
pub fn log_window(
    rec: &Recording,
    index: i64,
    w: &Window,
    obs: &Observation,
    f: &Forecast,
    m: &Metrics,
    crowd: &[Neighbour],
    draw: &WindowDraw,
) -> Result<()> {
    let t = w.last_observed_seconds();
    rec.set_time_sequence("window", index);
    rec.set_duration_secs("time", t);
    let log = |path: &str, a: &dyn rerun::AsComponents| rec.log(path, a);
    let last = pts(&w.observed()[OBS_LEN - 1..])[0];
    // The pedestrian's own entity: what the crowd shows as the scene plays.
    log_pedestrian(rec, &draw.pedestrian, w, f, draw.steps)?;
    // The highlighted window: its truth, its measurements and a ring around it.
    log("scene/window/truth", &Points2D::new(pts(w.future())).with_colors([color(TRUTH)]).with_radii([0.04]))?;
    log("scene/window/truth/line", &LineStrips2D::new([truth_line(w, w.future().len())]).with_colors([color(TRUTH)]))?;
    log("scene/window/measured", &Points2D::new(pts(&obs.measured)).with_colors([color(MEASURED)]).with_radii([0.03]))?;
    let ring: Vec<[f32; 2]> = (0..=32)
        .map(|i| {
            let a = i as f32 / 32.0 * std::f32::consts::TAU;
            [last[0] + 0.3 * a.cos(), last[1] + 0.3 * a.sin()]
        })
        .collect();
    log(
        "scene/window/marker",
        &LineStrips2D::new([ring])
            .with_colors([color(FORECAST)])
            .with_radii([rerun::Radius::new_ui_points(1.5)])
            .with_labels([w.ped_id.clone()]),
    )?;
    let crowd_color = rgba(CROWD);
    let strips: Vec<Vec<[f32; 2]>> = crowd.iter().map(|n| pts(&n.track)).collect();
    log("scene/crowd/tracks", &LineStrips2D::new(strips).with_colors([crowd_color]).with_draw_order(1.0))?;
    let (at, ids): (Vec<[f32; 2]>, Vec<String>) =
        crowd.iter().filter_map(|n| Some((pts(&[*n.track.last()?])[0], n.ped_id.clone()))).unzip();
    log(
        "scene/crowd/positions",
        &Points2D::new(at)
            .with_colors([crowd_color])
            .with_radii([0.05])
            .with_labels(ids)
            .with_show_labels(false)
            .with_draw_order(1.0),
    )?;
    log("identity/scene", &TextDocument::new(w.scene.clone()))?;
    log("identity/pedestrian", &TextDocument::new(w.ped_id.clone()))?;
    log("identity/start_frame", &Scalars::single(w.start_frame as f64))?;
    log("identity/observed_speed", &Scalars::single(w.observed_speed()))?;
    let mut lines =
        vec![format!("**window {index}**: `{}`\n", w.id()), format!("- ADE {:.3} m, FDE {:.3} m", m.ade, m.fde)];
    for (path, name, v) in [
        ("metrics/error/ade", "ade", Some(m.ade)),
        ("metrics/error/fde", "fde", Some(m.fde)),
        ("metrics/nll", "nll", m.nll),
        ("metrics/coverage/picp_pred", "picp_pred", m.picp_pred),
        ("metrics/coverage/picp_total", "picp_total", m.picp_total),
    ] {
        if let Some(v) = v.filter(|v| v.is_finite()) {
            log(path, &Scalars::single(v))?;
            if name != "ade" && name != "fde" {
                lines.push(format!("- {name} {v:.3}"));
            }
        }
    }
    log("window_info", &TextDocument::from_markdown(lines.join("\n")))?;
    Ok(())
}

/// Logs `w`'s forecast played out on the `horizon` timeline alone: at 0 s its observed
/// track, then at each step the truth and the mean up to it and the regions of the
/// drawn steps up to it (and of the step itself).
pub fn log_playout(rec: &Recording, w: &Window, f: &Forecast, steps: &[usize]) -> Result<()> {
    rec.disable_timeline("window");
    rec.disable_timeline("time");
    rec.set_duration_secs("horizon", 0.0);
    rec.log("window_info/playout", &TextDocument::from_markdown(format!("**played out on `horizon`**: `{}`", w.id())))?;
    let observed = pts(w.observed());
    rec.log("scene/playout/observed", &LineStrips2D::new([observed.clone()]).with_colors([color(OBSERVED)]))?;
    rec.log(
        "scene/playout/observed/points",
        &Points2D::new(observed).with_colors([color(OBSERVED)]).with_radii([0.035]),
    )?;
    for k in 0..f.steps.len() {
        rec.set_duration_secs("horizon", (k + 1) as f64 * DT_S);
        // The playout's own series: the error at the step (where the truth is
        // recorded) and the size of the total region.
        if let Some(t) = w.future().get(k) {
            let m = f.steps[k].mean;
            rec.log("horizon_metrics/error", &Scalars::single((t[0] - m[0]).hypot(t[1] - m[1])))?;
        }
        if f.has_uncertainty {
            rec.log("horizon_metrics/sigma", &Scalars::single(f.steps[k].region_sigma(Region::Total)))?;
        }
        rec.log("scene/playout/truth", &LineStrips2D::new([truth_line(w, k + 1)]).with_colors([color(TRUTH)]))?;
        rec.log(
            "scene/playout/truth/points",
            &Points2D::new(pts(&w.future()[..(k + 1).min(w.future().len())]))
                .with_colors([color(TRUTH)])
                .with_radii([0.04]),
        )?;
        rec.log(
            "scene/playout/mean",
            &LineStrips2D::new([mean_line(w, f, k + 1)]).with_colors([color(FORECAST)]).with_draw_order(20.0),
        )?;
        let upto: Vec<usize> = steps.iter().copied().filter(|&s| s < k).chain([k]).collect();
        log_regions(rec, &"scene/playout/regions".into(), f, &upto)?;
        log_modes(rec, ("scene/playout/modes".into(), "scene/playout/regions/modes".into()), w, f, &upto, k + 1)?;
    }
    rec.disable_timeline("horizon");
    Ok(())
}

/// "1 window", "5 windows".
pub fn windows_text(n: usize) -> String {
    if n == 1 {
        "1 window".into()
    } else {
        format!("{n} windows")
    }
}

/// Windows forecast and logged per batch by [`write_windows`].
pub const BATCH: usize = 64;

/// Windows between two flushes of the recording's batcher. Rerun's batcher flushes an
/// entity by size or on a periodic tick, but skips the tick whenever another entity
/// flushed by size: with an entity per pedestrian, the pedestrians' rows would then wait
/// in memory until the end (a 1 GB peak for univ). A flush every 1024 windows keeps
/// memory bounded and the chunks large.
const FLUSH_WINDOWS: usize = 1024;

/// A bounding box of the ground plane (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

impl Bounds {
    pub const EMPTY: Bounds = Bounds { min: [f64::INFINITY; 2], max: [f64::NEG_INFINITY; 2] };

    pub fn add(&mut self, p: [f64; 2]) {
        if p[0].is_finite() && p[1].is_finite() {
            for ((lo, hi), v) in self.min.iter_mut().zip(self.max.iter_mut()).zip(p) {
                *lo = lo.min(v);
                *hi = hi.max(v);
            }
        }
    }

    pub fn is_empty(&self) -> bool {
        !(self.min[0] <= self.max[0] && self.min[1] <= self.max[1])
    }

    /// Whether `o` lies inside (an empty box lies inside every box).
    pub fn contains(&self, o: &Bounds) -> bool {
        o.is_empty() || (0..2).all(|i| self.min[i] <= o.min[i] && o.max[i] <= self.max[i])
    }

    /// The box with `margin` (m) added on every side.
    pub fn grown(&self, margin: f64) -> Bounds {
        Bounds { min: self.min.map(|v| v - margin), max: self.max.map(|v| v + margin) }
    }
}

/// A round tick step (1, 2 or 5 times a power of ten) giving about five ticks over `span`.
pub fn tick_step(span: f64) -> f64 {
    let raw = (span / 5.0).max(1e-3);
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0].into_iter().map(|m| m * p).find(|s| *s >= raw).unwrap_or(10.0 * p)
}

/// Logs the static frame of the scene view: `b` with a margin, ticks every round number
/// of metres along the bottom and left edges, labelled. Being static, it is in view on
/// every timeline, so the view's bounds stay fixed while the data inside it changes.
pub(super) fn log_frame(rec: &Recording, b: &Bounds) -> Result<()> {
    if b.is_empty() {
        return Ok(());
    }
    let margin = 0.5;
    let (x0, y0, x1, y1) = (b.min[0] - margin, b.min[1] - margin, b.max[0] + margin, b.max[1] + margin);
    // Ticks along each edge at a round step of its own span (hotel is 4 m wide, 14 m tall).
    let (sx, sy) = (tick_step(x1 - x0), tick_step(y1 - y0));
    let len = 0.15 * sx.min(sy);
    let mut strips: Vec<Vec<[f32; 2]>> = vec![pts(&[[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]])];
    let (mut at, mut labels) = (Vec::new(), Vec::new());
    let fmt = |v: f64, step: f64| if step >= 1.0 { format!("{v:.0} m") } else { format!("{v:.1} m") };
    // Whole multiples of the step (so that 0 is 0, not -0.000...1).
    for i in (x0 / sx).ceil() as i64..=(x1 / sx).floor() as i64 {
        let x = i as f64 * sx;
        strips.push(pts(&[[x, y0], [x, y0 + len]]));
        at.push([x as f32, y0 as f32]);
        labels.push(fmt(x, sx));
    }
    for i in (y0 / sy).ceil() as i64..=(y1 / sy).floor() as i64 {
        let y = i as f64 * sy;
        strips.push(pts(&[[x0, y], [x0 + len, y]]));
        at.push([x0 as f32, y as f32]);
        labels.push(fmt(y, sy));
    }
    rec.log_static("scene/frame", &LineStrips2D::new(strips).with_colors([rgba(FRAME)]).with_draw_order(0.0))?;
    rec.log_static(
        "scene/frame/ticks",
        &Points2D::new(at).with_colors([rgba(FRAME)]).with_radii([0.01]).with_labels(labels).with_show_labels(true),
    )
}

/// The colour key (static), drawn in its own small view beside the scene.
pub(super) fn log_key(rec: &Recording) -> Result<()> {
    let entries: [(&str, &str, [u8; 3]); 11] = [
        ("observed", "observed", OBSERVED),
        ("truth", "truth", TRUTH),
        ("measured", "measured", MEASURED),
        ("mean", "mean", FORECAST),
        ("crowd", "others", [CROWD[0], CROWD[1], CROWD[2]]),
        ("aleatoric", "aleatoric", ALEATORIC),
        ("epistemic", "epistemic", EPISTEMIC),
        ("sensing", "sensing", SENSING),
        ("total", "total", TOTAL),
        ("modes", "modes", MODE),
        ("mode_regions", "mode total", MODE_REGION),
    ];
    // A margin of zero width (invisible), so that the view, fitted to its content, has
    // room for the last label.
    rec.log_static(
        "key/margin",
        &LineStrips2D::new([[[-0.3, -0.6], [1.3, 10.9]]])
            .with_colors([color(MEASURED)])
            .with_radii([rerun::Radius::new_ui_points(0.0)]),
    )?;
    // One entry per row, top to bottom (the key's view has no y-up transform), the
    // label under its line.
    for (i, (name, label, c)) in entries.iter().enumerate() {
        let y = i as f32;
        rec.log_static(
            format!("key/{name}"),
            &LineStrips2D::new([[[0.0, y], [1.0, y]]])
                .with_colors([color(*c)])
                .with_radii([0.08])
                .with_labels([*label])
                .with_show_labels(true),
        )?;
    }
    Ok(())
}

/// What a recording's windows add up to, for its calibration panel.
struct Totals {
    metrics: MetricsAccumulator,
    radii2: Vec<Option<Vec<f64>>>,
}

/// Logs the calibration panel and the error per horizon step (static): coverage of the
/// logged windows against nominal level as forecast and under online recalibration.
fn log_calibration(rec: &Recording, provenance: &Provenance, windows: &[Window], t: &Totals) -> Result<()> {
    let m = t.metrics.finish();
    let seconds: Vec<f64> = (1..=m.step_error.len()).map(|k| k as f64 * DT_S).collect();
    rec.log_static("horizon/error", &BarChart::new(m.step_error.clone()).with_abscissa(seconds))?;
    let Some(before) = m.calibration else { return Ok(()) };
    let after = online_window_coverage(windows, &t.radii2, crate::metrics::DEFAULT_ACI_GAMMA);
    let mut extra = format!(
        "\n**Calibration of the {} windows** (the calibration panel): MACE {:.3} as forecast (orange)",
        windows.len(),
        mace(&before)
    );
    if let Some(a) = &after {
        extra.push_str(&format!(", {:.3} under online recalibration (blue)", mace(a)));
    }
    extra.push_str(".\n");
    if let Some(line) = log_shares(rec, &m)? {
        extra.push_str(&line);
    }
    log_summary_with(rec, provenance, &extra)?;
    // y upward, by the transform at `calibration`.
    rec.log_static("calibration", &y_up())?;
    let curve = |cov: &[f64; 9]| -> Vec<[f32; 2]> {
        calibration_curve(cov).into_iter().map(|(l, c)| [l as f32, c as f32]).collect()
    };
    rec.log_static(
        "calibration/ideal",
        &LineStrips2D::new([
            vec![[0.0, 0.0], [1.0, 1.0]],
            vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]],
        ])
        .with_colors([color(IDEAL)]),
    )?;
    rec.log_static(
        "calibration/ideal/ticks",
        &Points2D::new([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
            .with_colors([color(IDEAL)])
            .with_radii([0.01])
            .with_labels(["0", "1 (nominal)", "1 (coverage)"]),
    )?;
    for (name, cov, c) in [("before", Some(before), BEFORE), ("after", after, AFTER)] {
        let Some(cov) = cov else { continue };
        let label = match name {
            "before" => format!("as forecast: MACE {:.3}", mace(&cov)),
            _ => format!("online recalibration: MACE {:.3}", mace(&cov)),
        };
        let points = curve(&cov);
        rec.log_static(format!("calibration/{name}"), &LineStrips2D::new([points.clone()]).with_colors([color(c)]))?;
        // Labels apart: the raw curve's at level 0.2, the recalibrated one's at 0.8.
        let mid = if name == "before" { points[2] } else { points[8] };
        rec.log_static(
            format!("calibration/{name}/label"),
            &Points2D::new([mid])
                .with_colors([color(c)])
                .with_radii([0.015])
                .with_labels([label])
                .with_show_labels(false),
        )?;
    }
    Ok(())
}

/// Logs the shares of the total variance per drawn step as a stacked bar chart
/// (static, `shares`, y up): per step a bar of height 1 made of the aleatoric (bottom),
/// epistemic and sensing shares in their colours, with the horizon's ticks; returns
/// the summary's line of the same numbers (a share too thin to see still reads there).
fn log_shares(rec: &Recording, m: &Metrics) -> Result<Option<String>> {
    let (Some(a), Some(e), Some(s)) = (m.share_aleatoric, m.share_epistemic, m.share_sensing) else {
        return Ok(None);
    };
    rec.log_static("shares", &y_up())?;
    // Bars 0.15 wide on a unit square, filled with horizontal lines SHARE_FILL apart
    // (a share under that shows no line: it reads in the summary instead).
    let x = |i: usize| 0.15 + 0.25 * i as f32;
    let seconds = |i: usize| (crate::forecast::DRAWN_STEPS[i] + 1) as f64 * DT_S;
    const SHARE_FILL: f32 = 0.004;
    let mut bottom = [0.0f32; 4];
    for (name, share, c) in [("aleatoric", a, ALEATORIC), ("epistemic", e, EPISTEMIC), ("sensing", s, SENSING)] {
        let mut lines: Vec<Vec<[f32; 2]>> = Vec::new();
        for i in 0..4 {
            let (lo, hi) = (bottom[i], bottom[i] + share[i] as f32);
            bottom[i] = hi;
            let mut y = (lo / SHARE_FILL).ceil() * SHARE_FILL;
            while y <= hi {
                lines.push(vec![[x(i) - 0.075, y], [x(i) + 0.075, y]]);
                y += SHARE_FILL;
            }
        }
        rec.log_static(
            format!("shares/{name}"),
            &LineStrips2D::new(lines).with_colors([color(c)]).with_radii([rerun::Radius::new_ui_points(1.0)]),
        )?;
    }
    let mut ticks: Vec<[f32; 2]> = (0..4).map(|i| [x(i), -0.05]).collect();
    let mut labels: Vec<String> = (0..4).map(|i| format!("{:.1} s", seconds(i))).collect();
    ticks.extend([[0.0, 0.0], [0.0, 1.0]]);
    labels.extend(["0".to_string(), "1".to_string()]);
    rec.log_static(
        "shares/ticks",
        &Points2D::new(ticks).with_colors([color(IDEAL)]).with_radii([0.01]).with_labels(labels),
    )?;
    let pct = |v: &[f64; 4]| v.iter().map(|x| format!("{:.2}", 100.0 * x)).collect::<Vec<_>>().join(" / ");
    Ok(Some(format!(
        "\n**Shares of the total variance** at 1.2 / 2.4 / 3.6 / 4.8 s (%): aleatoric {}, epistemic {}, sensing {}.\n",
        pct(&a),
        pct(&e),
        pct(&s)
    )))
}

/// The order windows are recorded in: by their last observed second, then file and
/// pedestrian (so that on `window` the crowd's entities show the scene at the
/// window's second).
pub fn recording_order(windows: &[Window]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..windows.len()).collect();
    order.sort_by(|&a, &b| {
        let (wa, wb) = (&windows[a], &windows[b]);
        wa.last_observed_seconds()
            .total_cmp(&wb.last_observed_seconds())
            .then_with(|| wa.file.cmp(&wb.file))
            .then_with(|| wa.ped_id.cmp(&wb.ped_id))
    });
    order
}

/// When each pedestrian leaves the scene as the recording plays: for each window
/// (in recording order) whose pedestrian has no window 0.4 s later, a clear of its
/// entity at that second, logged before the first window at or after it (`Some(index)`)
/// or at the end (`None`).
fn departures(windows: &[Window], paths: &[EntityPath]) -> Vec<(Option<usize>, f64, EntityPath)> {
    let eps = 1e-6;
    let times: Vec<f64> = windows.iter().map(Window::last_observed_seconds).collect();
    let mut next: HashMap<&EntityPath, f64> = HashMap::new();
    let mut out = Vec::new();
    for i in (0..windows.len()).rev() {
        let t = times[i];
        let gone = next.get(&paths[i]).is_none_or(|&tn| tn > t + DT_S + eps);
        if gone {
            let at = t + DT_S;
            let index = times.partition_point(|&x| x < at - eps);
            out.push(((index < windows.len()).then_some(index), at, paths[i].clone()));
        }
        next.insert(&paths[i], t);
    }
    out.sort_by(|a, b| a.0.unwrap_or(usize::MAX).cmp(&b.0.unwrap_or(usize::MAX)).then(a.1.total_cmp(&b.1)));
    out
}

/// Forecasts `windows` through the [`Pipeline`] and writes them to the recording
/// `path` (streaming them to the viewer at `connect` too, when given), in recording
/// order ([`recording_order`]), batch by batch (memory stays bounded), with the
/// pedestrians of `crowd` around each, counting the windows done on `control`. Stops
/// early when `control` is cancelled; the file is whole either way, its calibration
/// panel over the windows written. Returns the number of windows written.
#[allow(clippy::too_many_arguments)]
pub fn write_windows(
    path: &Path,
    connect: Option<&str>,
    provenance: &Provenance,
    windows: &[Window],
    crowd: &Crowd,
    forecaster: &dyn Forecaster,
    sensing: &Sensing,
    control: &Control,
) -> Result<usize> {
    let name = format!("pedcast {} {}", provenance.model, provenance.scene);
    let timeline = if windows.len() == 1 { "horizon" } else { "time" };
    let rec = Recording::create_live(path, &name, Some(&|| blueprint(timeline)), connect)?;
    log_summary(&rec, provenance)?;
    log_key(&rec)?;
    rec.log_static("scene", &y_up())?;
    let windows: Vec<Window> = recording_order(windows).into_iter().map(|i| windows[i].clone()).collect();
    let several_files = windows.iter().any(|w| w.file != windows[0].file);
    let paths: Vec<EntityPath> = windows.iter().map(|w| pedestrian_path(w, several_files)).collect();
    let mut leaving = departures(&windows, &paths).into_iter().peekable();
    let steps = drawn_steps(provenance.all_steps);
    let mut bounds = Bounds::EMPTY;
    let mut totals = Totals { metrics: MetricsAccumulator::new(), radii2: Vec::new() };
    let pipeline = Pipeline::new(forecaster, sensing).batch(BATCH).control(control);
    let done = pipeline.for_each(&windows, |i, w, o, f| {
        while let Some((_, at, p)) = leaving.next_if(|(k, _, _)| k.is_some_and(|k| k <= i)) {
            rec.set_time_sequence("window", i as i64);
            rec.set_duration_secs("time", at);
            rec.log(p, &Clear::recursive())?;
        }
        // Scored only where the whole 4.8 s truth is recorded (a track's last windows
        // are drawn with the truth they have).
        let mut one = MetricsAccumulator::new();
        let full = w.has_full_truth();
        let radii2 = if full { one.add_with_id(f, w.future(), o.id) } else { Vec::new() };
        let draw = WindowDraw { pedestrian: paths[i].clone(), steps: &steps };
        log_window(&rec, i as i64, w, o, f, &one.finish(), &crowd.around(w), &draw)?;
        for p in w.xy.iter().chain(f.steps.iter().map(|s| &s.mean)) {
            bounds.add(*p);
        }
        if i == 0 {
            // The first window's whole forecast is in the frame: its playout fits.
            if f.has_uncertainty {
                for st in &f.steps {
                    st.region_boundary(Region::Total, ELLIPSE_POINTS).into_iter().for_each(|p| bounds.add(p));
                }
            }
            log_playout(&rec, w, f, &steps)?;
        }
        totals.metrics.merge(&one);
        totals.radii2.push((full && f.has_uncertainty).then_some(radii2));
        if (i + 1) % FLUSH_WINDOWS == 0 {
            rec.checkpoint()?;
        }
        Ok::<(), crate::error::Error>(())
    })?;
    // The pedestrians still present when the windows end leave 0.4 s after their last.
    rec.disable_timeline("window");
    for (_, at, p) in leaving.filter(|(k, _, _)| k.is_none_or(|k| k >= done)) {
        rec.set_duration_secs("time", at);
        rec.log(p, &Clear::recursive())?;
    }
    log_frame(&rec, &bounds)?;
    log_calibration(&rec, provenance, &windows[..done], &totals)?;
    rec.finish()?;
    Ok(done)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_numbers() {
        assert_eq!(tick_step(10.0), 2.0);
        assert_eq!(tick_step(3.0), 1.0);
        assert_eq!(tick_step(30.0), 10.0);
        assert!((tick_step(1.2) - 0.5).abs() < 1e-12);
    }
}
