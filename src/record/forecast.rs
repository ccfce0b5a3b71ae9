//! Forecast recordings (SPEC 6): one window per step of the `window` timeline.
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
//! | `metrics/{ade,fde,nll,picp_pred,picp_total}` | Scalars | the window's metrics |
//! | `summary` | TextDocument (static) | model, M or p and B, R level, seed, scene, pedcast version, colours |
//! | `window_info` | TextDocument | the current window's id and metrics |
//!
//! The default blueprint shows the 2D scene on the left, and the metrics in one time
//! series view above the summary on the right.

use super::Recording;
use crate::data::Window;
use crate::error::Result;
use crate::forecast::{Forecast, Forecaster, Observation, Region, Sensing};
use crate::metrics::window_metrics;
use rerun::blueprint::{Blueprint, Horizontal, Spatial2DView, TextDocumentView, TimeSeriesView, Vertical};
use rerun::{Color, LineStrips2D, Points2D, Scalars, TextDocument};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

/// Colours after the paper's figures.
pub const OBSERVED: [u8; 3] = [40, 160, 60];
pub const TRUTH: [u8; 3] = [210, 40, 40];
pub const FORECAST: [u8; 3] = [40, 90, 220];
pub const MEASURED: [u8; 3] = [130, 130, 130];
pub const ALEATORIC: [u8; 3] = [128, 128, 0];
pub const EPISTEMIC: [u8; 3] = [230, 200, 0];
pub const SENSING: [u8; 3] = [90, 170, 255];
pub const TOTAL: [u8; 3] = [200, 0, 200];

/// The colour of each region kind, in the order of [`Region::ALL`].
pub const REGION_COLORS: [[u8; 3]; 4] = [ALEATORIC, EPISTEMIC, SENSING, TOTAL];

/// Vertices per ellipse.
const ELLIPSE_POINTS: usize = 48;

/// The default layout.
pub fn blueprint() -> Blueprint {
    Blueprint::new(Horizontal::new([
        Spatial2DView::new("scene (m)").with_origin("/scene").into(),
        Vertical::new([
            TimeSeriesView::new("window metrics").with_origin("/metrics").into(),
            TextDocumentView::new("summary").with_origin("/summary").into(),
            TextDocumentView::new("window").with_origin("/window_info").into(),
        ])
        .into(),
    ]))
    .with_auto_views(false)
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
    let md = format!(
        "# pedcast forecasts\n\n\
         | | |\n|---|---|\n| model | {} ({}) |\n| R level | {} % |\n| noise seed | {} |\n| source / scene | {} / {} |\n\
         | windows | {} |\n| pedcast | {} |\n\n\
         Timeline `window`: one forecast per step. Colours: observed green, ground truth red, \
         mean forecast blue, measured grey; ellipses (1 sigma, one per future step): aleatoric olive, \
         epistemic yellow, sensing light blue, total (exact Minkowski sum of sensing and predictive) magenta.\n",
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

/// Logs one window's forecast at step `index` of the `window` timeline.
pub fn log_window(rec: &Recording, index: i64, w: &Window, obs: &Observation, f: &Forecast) -> Result<()> {
    rec.stream.set_time_sequence("window", index);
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
    let m = window_metrics(f, w.future());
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

/// Forecasts `windows` and writes them to the recording `path`, batch by batch (memory
/// stays bounded), calling `progress(done)` after each batch. Stops early when `stop`
/// is set; the file is whole either way. Returns the number of windows written.
pub fn write_windows(
    path: &Path,
    provenance: &Provenance,
    windows: &[Window],
    forecaster: &dyn Forecaster,
    sensing: &Sensing,
    stop: &AtomicBool,
    mut progress: impl FnMut(usize),
) -> Result<usize> {
    let rec =
        Recording::create(path, &format!("pedcast {} {}", provenance.model, provenance.scene), Some(blueprint()))?;
    log_summary(&rec, provenance)?;
    let mut done = 0;
    for batch in windows.chunks(BATCH) {
        if stop.load(Ordering::SeqCst) {
            break;
        }
        let obs: Vec<Observation> = batch.iter().map(|w| sensing.observe(w)).collect();
        for ((w, o), f) in batch.iter().zip(&obs).zip(forecaster.forecast_batch(&obs)) {
            log_window(&rec, done as i64, w, o, &f)?;
            done += 1;
        }
        progress(done);
    }
    rec.finish()?;
    Ok(done)
}
