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
//! | `scene/pedestrians/{id}/forecast/modes`, `.../regions/modes` | LineStrips2D | a network of several modes only: each drawn mode's path (at most 8 futures that stand for the mixture, each merged with the components nearest to it: `crate::modes::drawn_modes`; labelled with its weight, on hover but on the playout, more opaque for a heavier mode) and its own region at the drawn steps (its covariance's Minkowski sum with the sensing ellipse) |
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

mod axes;
mod blueprint;
mod calibration;
mod colors;
mod entities;

pub use axes::*;
pub use blueprint::*;
use calibration::*;
pub use colors::*;
pub use entities::*;

pub(super) fn pts(v: &[[f64; 2]]) -> Vec<[f32; 2]> {
    v.iter().map(|p| [p[0] as f32, p[1] as f32]).collect()
}

/// "1 window", "5 windows".
pub fn windows_text(n: usize) -> String {
    if n == 1 {
        "1 window".into()
    } else {
        format!("{n} windows")
    }
}

/// Whether the panels over all windows (the calibration curve, the error per step, the
/// shares, the frame) are logged, over the windows so far, after `done` windows: at
/// 256, 1,024, 4,096, ... (each four times the last), and at the end. Static, so each
/// replaces the one before; a long recording has them near its start.
fn early_panels(done: usize) -> bool {
    let mut at = EARLY_PANELS;
    while at < done {
        at *= 4;
    }
    at == done
}

/// The windows after which the panels are first logged ([`early_panels`]).
const EARLY_PANELS: usize = 256;

/// Windows forecast and logged per batch by [`write_windows`].
pub const BATCH: usize = 64;

/// Windows between two flushes of the recording's batcher. Rerun's batcher flushes an
/// entity by size or on a periodic tick, but skips the tick whenever another entity
/// flushed by size: with an entity per pedestrian, the pedestrians' rows would then wait
/// in memory until the end (a 1 GB peak for univ). A flush every 1024 windows keeps
/// memory bounded and the chunks large.
pub(super) const FLUSH_WINDOWS: usize = 1024;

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
pub(super) fn departures(windows: &[Window], paths: &[EntityPath]) -> Vec<(Option<usize>, f64, EntityPath)> {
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
    let pipeline = Pipeline::new(forecaster, sensing).batch(BATCH).control(control).threads(crate::job::cores());
    // Each window's metrics (scored only where the whole 4.8 s truth is recorded: a
    // track's last windows are drawn with the truth they have) on every core, seeded by
    // the window as eval's; the recording is written in window order.
    let score = |w: &Window, o: &Observation, f: &Forecast| {
        let mut one = MetricsAccumulator::new();
        let radii2 = if w.has_full_truth() { one.add_with_id(f, w.future(), o.id) } else { Vec::new() };
        (one, radii2)
    };
    let done = pipeline.for_each_prepared(&windows, score, |i, w, o, f, (one, radii2)| {
        while let Some((_, at, p)) = leaving.next_if(|(k, _, _)| k.is_some_and(|k| k <= i)) {
            rec.set_time_sequence("window", i as i64);
            rec.set_scene_time(at);
            rec.log(p, &Clear::recursive())?;
        }
        let full = w.has_full_truth();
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
        if early_panels(i + 1) && i + 1 < windows.len() {
            // The panels over the windows so far, early in the file, so that a viewer
            // loading a long recording draws them long before its end.
            log_frame(&rec, &bounds)?;
            log_calibration(&rec, provenance, &windows[..=i], &totals)?;
        }
        if (i + 1) % FLUSH_WINDOWS == 0 {
            rec.checkpoint()?;
        }
        Ok::<(), crate::error::Error>(())
    })?;
    // The pedestrians still present when the windows end leave 0.4 s after their last.
    rec.disable_timeline("window");
    for (_, at, p) in leaving.filter(|(k, _, _)| k.is_none_or(|k| k >= done)) {
        rec.set_scene_time(at);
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
    fn the_panels_come_early_and_four_times_as_far_each_time() {
        let at: Vec<usize> = (1..=20_000).filter(|&n| early_panels(n)).collect();
        assert_eq!(at, [256, 1024, 4096, 16384]);
    }

    #[test]
    fn ticks_are_round_numbers() {
        assert_eq!(tick_step(10.0), 2.0);
        assert_eq!(tick_step(3.0), 1.0);
        assert_eq!(tick_step(30.0), 10.0);
        assert!((tick_step(1.2) - 0.5).abs() < 1e-12);
    }
}
