//! The live scene of `pedcast stream --record` / `--connect`: the agents as they come,
//! each with its latest forecast, on the `time` timeline (the stream's own seconds).
//!
//! | entity | archetype | what |
//! |---|---|---|
//! | `scene` | Transform3D (static) | the y-up mirror of the ground plane, as in the forecast recordings |
//! | `scene/frame`, `scene/frame/ticks` | LineStrips2D, Points2D (static) | the bounds seen so far, with ticks in metres (logged anew as they grow) |
//! | `scene/pedestrians/{id}/…` | LineStrips2D, Points2D | each agent with a forecast: its 8 resampled observed positions, its position, its mean forecast and its regions at the drawn steps, as in the forecast recordings; cleared once it has had no forecast for 0.5 s |
//! | `key/{name}` | LineStrips2D (static) | the colour key |
//! | `metrics/latency_ms` | Scalars | the time to forecast each input frame that had forecasts due (ms) |
//! | `summary` | TextDocument (static) | model, R level, scene, pedcast version |

use super::forecast::{log_frame, log_key, log_pedestrian, pedestrian_path, with_collapsed_panels, y_up, Bounds};
use super::Recording;
use crate::data::Window;
use crate::error::Result;
use crate::forecast::{drawn_steps, Forecast};
use rerun::blueprint::{Blueprint, Horizontal, Spatial2DView, TextDocumentView, TimeSeriesView, Vertical};
use rerun::{Clear, EntityPath, Scalars, TextDocument};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// An agent without a forecast for longer than this (s) has left the scene.
const GONE_S: f64 = 0.5;

/// The layout: the scene with the key beside it, the latency and the summary under it.
fn blueprint() -> Blueprint {
    let layout = Blueprint::new(
        Vertical::new([
            Horizontal::new([
                Spatial2DView::new("scene (m, y up)").with_origin("/").with_contents(["/scene/**"]).into(),
                Spatial2DView::new("key (1 sigma)").with_origin("/key").into(),
            ])
            .with_column_shares([6.0, 1.0])
            .into(),
            Horizontal::new([
                TimeSeriesView::new("latency per input frame (ms)").with_origin("/metrics").into(),
                TextDocumentView::new("summary").with_origin("/summary").into(),
            ])
            .into(),
        ])
        .with_row_shares([4.0, 1.0]),
    )
    .with_auto_views(false);
    with_collapsed_panels(layout, "time")
}

/// The live scene being recorded.
pub struct LiveScene {
    rec: Recording,
    /// Per agent drawn: its entity and the time of its latest forecast.
    drawn: HashMap<String, (EntityPath, f64)>,
    seen: Bounds,
    /// The bounds the frame was last logged for.
    framed: Bounds,
    steps: Vec<usize>,
}

impl LiveScene {
    /// Starts the recording `path` (streaming it to the viewer at `connect` too), its
    /// summary naming the model `label`, the R level and the scene.
    pub fn create(path: &Path, connect: Option<&str>, label: &str, r_level: &str, scene: &str) -> Result<Self> {
        let rec = Recording::create_live(path, &format!("pedcast stream {scene}"), Some(&blueprint), connect)?;
        let md = format!(
            "# pedcast stream\n\n| | |\n|---|---|\n| model | {label} |\n| R level | {r_level} |\n| scene | {scene} |\n\
             | pedcast | {} |\n\n\
             Timeline `time`: the stream's seconds; each agent with its latest forecast, its regions (1 sigma) at \
             1.2, 2.4, 3.6 and 4.8 s. The ground plane is drawn y up.\n",
            env!("CARGO_PKG_VERSION")
        );
        rec.log_static("summary", &TextDocument::from_markdown(md))?;
        log_key(&rec)?;
        rec.log_static("scene", &y_up())?;
        Ok(LiveScene {
            rec,
            drawn: HashMap::new(),
            seen: Bounds::EMPTY,
            framed: Bounds::EMPTY,
            steps: drawn_steps(false),
        })
    }

    /// Logs the input frame at `t` (s): the forecasts that fell due, the time they took,
    /// and the agents that have left.
    pub fn frame(&mut self, t: f64, due: &[(Window, Forecast)], latency_ms: f64) -> Result<()> {
        self.rec.set_scene_time(t);
        for (w, f) in due {
            let path = pedestrian_path(w, false);
            log_pedestrian(&self.rec, &path, w, f, &self.steps)?;
            self.drawn.insert(w.ped_id.clone(), (path, t));
            for p in w.observed().iter().chain(f.steps.iter().map(|s| &s.mean)) {
                self.seen.add(*p);
            }
        }
        let gone: Vec<String> =
            self.drawn.iter().filter(|(_, (_, last))| t - last > GONE_S + 1e-9).map(|(id, _)| id.clone()).collect();
        for id in gone {
            if let Some((path, _)) = self.drawn.remove(&id) {
                self.rec.log(path, &Clear::recursive())?;
            }
        }
        if !due.is_empty() {
            self.rec.log("metrics/latency_ms", &Scalars::single(latency_ms))?;
        }
        if !self.seen.is_empty() && !self.framed.contains(&self.seen) {
            // A frame a little larger than what was seen, so that it is not logged anew
            // at every step of a walk.
            self.framed = self.seen.grown(1.0);
            log_frame(&self.rec, &self.framed)?;
        }
        Ok(())
    }

    /// Finishes the file (its footer written); returns its path.
    pub fn finish(self) -> Result<PathBuf> {
        self.rec.finish()
    }
}
