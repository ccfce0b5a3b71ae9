//! Forecast recordings (SPEC 6): one window per step of the `window` timeline, and at
//! its last observed second on the `time` timeline (the recording's own clock: scrub a
//! scene in real time); each forecast also played out step by step on the `horizon`
//! timeline (0.4 to 4.8 s) and at each step's own second on `time`.
//!
//! Entity layout (all positions in metres, world frame of the scene):
//!
//! | entity | archetype | what |
//! |---|---|---|
//! | `scene/observed/points`, `scene/observed/line` | Points2D, LineStrips2D | the 8 observed clean positions (green) |
//! | `scene/measured` | Points2D | the 8 measured (noisy) positions the model saw (grey) |
//! | `scene/truth/points`, `scene/truth/line` | Points2D, LineStrips2D | the 12 future positions (red), the line joined to the last observed |
//! | `scene/forecast/points`, `scene/forecast/line` | Points2D, LineStrips2D | the mean forecast (blue) |
//! | `scene/ellipses/aleatoric` | LineStrips2D | 12 closed 1-sigma ellipses of A (olive) |
//! | `scene/ellipses/epistemic` | LineStrips2D | 12 closed 1-sigma ellipses of E (yellow) |
//! | `scene/ellipses/sensing` | LineStrips2D | 12 closed 1-sigma ellipses of S (light blue) |
//! | `scene/ellipses/total` | LineStrips2D | 12 exact Minkowski boundaries of S + Sigma* (magenta) |
//! | `scene/horizon/mean`, `scene/horizon/total` | Points2D, LineStrips2D | the forecast step by step: its mean and total region at each `horizon` step (and at that step's second on `time`; on `window`, the 4.8 s step) |
//! | `scene/crowd/tracks`, `scene/crowd/positions` | LineStrips2D, Points2D | the other pedestrians present at the window's last observed frame: their observed tracks and where they are then, labelled by id (faint) |
//! | `metrics/{ade,fde,nll,picp_pred,picp_total}` | Scalars | the window's metrics |
//! | `identity/{scene,pedestrian}` | TextDocument | which scene and pedestrian the window is (a query can group by them) |
//! | `identity/{start_frame,observed_speed}` | Scalars | its first observed frame and its observed speed (m/s, first to last observed position) |
//! | `calibration/{ideal,before,after}` | LineStrips2D, Points2D (static) | coverage against nominal level over the logged windows: the ideal diagonal, as forecast, and under online recalibration (ACI, gamma 0.02), labelled with their MACE; y is drawn upward as -coverage |
//! | `horizon/error` | BarChart (static) | mean displacement error (m) per future step, 0.4 to 4.8 s |
//! | `summary` | TextDocument (static) | model, M or p and B, R level, seed, scene, pedcast version, colours |
//! | `window_info` | TextDocument | the current window's id and metrics |
//!
//! The default blueprint shows the 2D scene on the left; on the right the metrics in one
//! time series view, the calibration curve beside the error per horizon step, the
//! summary and the current window.

use super::Recording;
use crate::data::crowd::{Crowd, Neighbour};
use crate::data::{Window, FRAME_S, FRAME_STEP, OBS_LEN};
use crate::error::Result;
use crate::filter::DT_S;
use crate::forecast::{Forecast, Forecaster, Observation, Pipeline, Region, Sensing};
use crate::job::Control;
use crate::metrics::{calibration_curve, mace, online_window_coverage, Metrics, MetricsAccumulator};
use rerun::blueprint::{
    BarChartView, Blueprint, BlueprintPanel, Horizontal, SelectionPanel, Spatial2DView, TextDocumentView, TimePanel,
    TimeSeriesView, Vertical,
};
use rerun::{BarChart, Color, LineStrips2D, Points2D, Scalars, TextDocument};
use std::path::Path;

/// Colours after the paper's figures.
pub const OBSERVED: [u8; 3] = [40, 160, 60];
pub const TRUTH: [u8; 3] = [210, 40, 40];
pub const FORECAST: [u8; 3] = [40, 90, 220];
pub const MEASURED: [u8; 3] = [130, 130, 130];
pub const ALEATORIC: [u8; 3] = [128, 128, 0];
pub const EPISTEMIC: [u8; 3] = [230, 200, 0];
pub const SENSING: [u8; 3] = [90, 170, 255];
pub const TOTAL: [u8; 3] = [200, 0, 200];
/// The other pedestrians: faint grey.
pub const CROWD: [u8; 4] = [160, 160, 160, 110];
/// The calibration curve before and after recalibration, and the ideal diagonal.
pub const BEFORE: [u8; 3] = [230, 120, 30];
pub const AFTER: [u8; 3] = [40, 90, 220];
pub const IDEAL: [u8; 3] = [150, 150, 150];

/// The colour of each region kind, in the order of [`Region::ALL`].
pub const REGION_COLORS: [[u8; 3]; 4] = [ALEATORIC, EPISTEMIC, SENSING, TOTAL];

/// Vertices per ellipse.
const ELLIPSE_POINTS: usize = 48;

/// The default layout: the scene on the left (three fifths of the width); on the right
/// the metrics, the calibration beside the error per horizon step (the largest row),
/// the summary and the current window. The blueprint, selection and time panels start
/// collapsed so that the views have the room (each opens with a click; the collapsed
/// time panel keeps its play button and scrubber, on the `window` timeline).
pub fn blueprint() -> Blueprint {
    let collapsed = || rerun::blueprint::components::PanelState::Collapsed;
    Blueprint::new(
        Horizontal::new([
            Spatial2DView::new("scene (m)").with_origin("/scene").into(),
            Vertical::new([
                TimeSeriesView::new("window metrics").with_origin("/metrics").into(),
                Horizontal::new([
                    Spatial2DView::new("calibration: coverage against nominal level")
                        .with_origin("/calibration")
                        .into(),
                    BarChartView::new("error per horizon step (m)").with_origin("/horizon/error").into(),
                ])
                .into(),
                TextDocumentView::new("summary").with_origin("/summary").into(),
                TextDocumentView::new("window").with_origin("/window_info").into(),
            ])
            .with_row_shares([2.0, 3.0, 2.0, 2.0])
            .into(),
        ])
        .with_column_shares([3.0, 2.0]),
    )
    .with_auto_views(false)
    .with_blueprint_panel(BlueprintPanel::new().with_state(collapsed()))
    .with_selection_panel(SelectionPanel::new().with_state(collapsed()))
    .with_time_panel(TimePanel::new().with_state(collapsed()).with_timeline("window"))
}

fn color(c: [u8; 3]) -> Color {
    Color::from_rgb(c[0], c[1], c[2])
}

fn pts(v: &[[f64; 2]]) -> Vec<[f32; 2]> {
    v.iter().map(|p| [p[0] as f32, p[1] as f32]).collect()
}

/// What produced a recording, for its summary.
pub struct Provenance {
    pub model: String,
    /// "M = 3" or "p = 0.5, B = 30" or "-".
    pub model_detail: String,
    pub r_level_percent: f64,
    pub seed: u64,
    pub scene: String,
    pub source: String,
    pub windows: usize,
}

/// Logs the summary (static).
pub fn log_summary(rec: &Recording, p: &Provenance) -> Result<()> {
    log_summary_with(rec, p, "")
}

/// The summary with `extra` markdown after it (the calibration of the windows written,
/// once they are).
fn log_summary_with(rec: &Recording, p: &Provenance, extra: &str) -> Result<()> {
    let md = format!(
        "# pedcast forecasts\n\n\
         | | |\n|---|---|\n| model | {} ({}) |\n| R level | {} % |\n| noise seed | {} |\n| source / scene | {} / {} |\n\
         | windows | {} |\n| pedcast | {} |\n\n\
         Timelines: `window`, one forecast per step; `time`, each window at its last observed second; \
         `horizon`, each forecast step by step (0.4 to 4.8 s). Colours: observed green, ground truth red, \
         mean forecast blue, measured grey, other pedestrians faint grey; ellipses (1 sigma, one per future \
         step): aleatoric olive, epistemic yellow, sensing light blue, total (exact Minkowski sum of sensing \
         and predictive) magenta.\n{extra}",
        p.model,
        p.model_detail,
        p.r_level_percent,
        p.seed,
        p.source,
        p.scene,
        p.windows,
        env!("CARGO_PKG_VERSION")
    );
    rec.log_static("summary", &TextDocument::from_markdown(md))
}

/// The window's last observed frame in seconds (the recording's `time`).
pub fn last_observed_seconds(w: &Window) -> f64 {
    (w.start_frame + (OBS_LEN as i64 - 1) * FRAME_STEP) as f64 * FRAME_S
}

/// Logs one window's forecast at step `index` of the `window` timeline (and its last
/// observed second on `time`), with its metrics `m` and the pedestrians around it.
#[allow(clippy::too_many_arguments)]
pub fn log_window(
    rec: &Recording,
    index: i64,
    w: &Window,
    obs: &Observation,
    f: &Forecast,
    m: &Metrics,
    crowd: &[Neighbour],
) -> Result<()> {
    let t = last_observed_seconds(w);
    rec.stream.set_time_sequence("window", index);
    rec.stream.set_duration_secs("time", t);
    let log = |path: &str, a: &dyn rerun::AsComponents| rec.log(path, a);
    let observed = pts(w.observed());
    let truth = pts(w.future());
    let mean: Vec<[f64; 2]> = f.steps.iter().map(|st| st.mean).collect();
    let forecast = pts(&mean);
    let last = observed[observed.len() - 1];
    log("scene/observed/points", &Points2D::new(observed.clone()).with_colors([color(OBSERVED)]).with_radii([0.04]))?;
    log("scene/observed/line", &LineStrips2D::new([observed]).with_colors([color(OBSERVED)]))?;
    log("scene/measured", &Points2D::new(pts(&obs.measured)).with_colors([color(MEASURED)]).with_radii([0.03]))?;
    log("scene/truth/points", &Points2D::new(truth.clone()).with_colors([color(TRUTH)]).with_radii([0.04]))?;
    let truth_line: Vec<[f32; 2]> = std::iter::once(last).chain(truth).collect();
    log("scene/truth/line", &LineStrips2D::new([truth_line]).with_colors([color(TRUTH)]))?;
    log("scene/forecast/points", &Points2D::new(forecast.clone()).with_colors([color(FORECAST)]).with_radii([0.04]))?;
    let fc_line: Vec<[f32; 2]> = std::iter::once(last).chain(forecast).collect();
    log("scene/forecast/line", &LineStrips2D::new([fc_line]).with_colors([color(FORECAST)]))?;
    if f.has_uncertainty {
        for (region, c) in Region::ALL.into_iter().zip(REGION_COLORS) {
            let strips: Vec<Vec<[f32; 2]>> =
                f.steps.iter().map(|st| pts(&st.region_boundary(region, ELLIPSE_POINTS))).collect();
            log(&format!("scene/ellipses/{}", region.name()), &LineStrips2D::new(strips).with_colors([color(c)]))?;
        }
    }
    let crowd_color = Color::from_unmultiplied_rgba(CROWD[0], CROWD[1], CROWD[2], CROWD[3]);
    let strips: Vec<Vec<[f32; 2]>> = crowd.iter().map(|n| pts(&n.track)).collect();
    log("scene/crowd/tracks", &LineStrips2D::new(strips).with_colors([crowd_color]))?;
    let (at, ids): (Vec<[f32; 2]>, Vec<String>) =
        crowd.iter().filter_map(|n| Some((pts(&[*n.track.last()?])[0], n.ped_id.clone()))).unzip();
    log(
        "scene/crowd/positions",
        &Points2D::new(at).with_colors([crowd_color]).with_radii([0.05]).with_labels(ids).with_show_labels(false),
    )?;
    log("identity/scene", &TextDocument::new(w.scene.clone()))?;
    log("identity/pedestrian", &TextDocument::new(w.ped_id.clone()))?;
    log("identity/start_frame", &Scalars::single(w.start_frame as f64))?;
    log("identity/observed_speed", &Scalars::single(w.observed_speed()))?;
    let mut lines =
        vec![format!("**window {index}**: `{}`\n", w.id()), format!("- ADE {:.3} m, FDE {:.3} m", m.ade, m.fde)];
    for (name, v) in [
        ("ade", Some(m.ade)),
        ("fde", Some(m.fde)),
        ("nll", m.nll),
        ("picp_pred", m.picp_pred),
        ("picp_total", m.picp_total),
    ] {
        if let Some(v) = v.filter(|v| v.is_finite()) {
            log(&format!("metrics/{name}"), &Scalars::single(v))?;
            if name != "ade" && name != "fde" {
                lines.push(format!("- {name} {v:.3}"));
            }
        }
    }
    log("window_info", &TextDocument::from_markdown(lines.join("\n")))?;
    // The forecast played out step by step: on `horizon` (0.4 to 4.8 s) and at each
    // step's own second on `time`; on `window` the last step (4.8 s) stays.
    for (k, st) in f.steps.iter().enumerate() {
        let h = (k + 1) as f64 * DT_S;
        rec.stream.set_duration_secs("horizon", h);
        rec.stream.set_duration_secs("time", t + h);
        log("scene/horizon/mean", &Points2D::new(pts(&[st.mean])).with_colors([color(FORECAST)]).with_radii([0.08]))?;
        if f.has_uncertainty {
            let ring = pts(&st.region_boundary(Region::Total, ELLIPSE_POINTS));
            log("scene/horizon/total", &LineStrips2D::new([ring]).with_colors([color(TOTAL)]))?;
        }
    }
    rec.stream.disable_timeline("horizon");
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

/// What a recording's windows add up to, for its calibration panel.
struct Totals {
    metrics: MetricsAccumulator,
    radii2: Vec<Option<Vec<f64>>>,
}

/// Logs the calibration panel and the error per horizon step (static): coverage of the
/// logged windows against nominal level as forecast and under online recalibration.
fn log_calibration(rec: &Recording, provenance: &Provenance, windows: &[Window], t: &Totals) -> Result<()> {
    let m = t.metrics.finish();
    rec.log_static("horizon/error", &BarChart::new(m.step_error.clone()))?;
    let Some(before) = m.calibration else { return Ok(()) };
    let after = online_window_coverage(windows, &t.radii2, 0.02);
    let mut extra = format!(
        "\n**Calibration of the {} windows** (the calibration panel): MACE {:.3} as forecast (orange)",
        windows.len(),
        mace(&before)
    );
    if let Some(a) = &after {
        extra.push_str(&format!(", {:.3} under online recalibration (blue)", mace(a)));
    }
    extra.push_str(".\n");
    log_summary_with(rec, provenance, &extra)?;
    // y upward: the 2D view draws +y down.
    let curve = |cov: &[f64; 9]| -> Vec<[f32; 2]> {
        calibration_curve(cov).into_iter().map(|(l, c)| [l as f32, -(c as f32)]).collect()
    };
    rec.log_static(
        "calibration/ideal",
        &LineStrips2D::new([
            vec![[0.0, 0.0], [1.0, -1.0]],
            vec![[0.0, 0.0], [1.0, 0.0], [1.0, -1.0], [0.0, -1.0], [0.0, 0.0]],
        ])
        .with_colors([color(IDEAL)]),
    )?;
    rec.log_static(
        "calibration/ideal/ticks",
        &Points2D::new([[0.0, 0.0], [1.0, 0.0], [0.0, -1.0]])
            .with_colors([color(IDEAL)])
            .with_radii([0.01])
            .with_labels(["0", "1 (nominal)", "1"]),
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

/// Forecasts `windows` through the [`Pipeline`] and writes them to the recording
/// `path` (streaming them to the viewer at `connect` too, when given), batch by batch
/// (memory stays bounded), with the pedestrians of `crowd` around each, counting the
/// windows done on `control`. Stops early when `control` is cancelled; the file is
/// whole either way, its calibration panel over the windows written. Returns the
/// number of windows written.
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
    let rec = Recording::create_live(path, &name, Some(blueprint()), connect)?;
    log_summary(&rec, provenance)?;
    let mut totals = Totals { metrics: MetricsAccumulator::new(), radii2: Vec::new() };
    let pipeline = Pipeline::new(forecaster, sensing).batch(BATCH).control(control);
    let done = pipeline.for_each(windows, |i, w, o, f| {
        let mut one = MetricsAccumulator::new();
        one.add(f, w.future());
        log_window(&rec, i as i64, w, o, f, &one.finish(), &crowd.around(w))?;
        totals.metrics.merge(&one);
        totals.radii2.push(f.has_uncertainty.then(|| f.radii2(w.future())));
        Ok::<(), crate::error::Error>(())
    })?;
    log_calibration(&rec, provenance, &windows[..done], &totals)?;
    rec.finish()?;
    Ok(done)
}
