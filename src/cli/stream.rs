//! `pedcast stream`: live tracks in, forecasts out. Each input line is one JSON object,
//! `{"t": 12.4, "agents": [{"id": "7", "x": 1.2, "y": 3.4}, ...]}` (seconds, metres).
//! Each agent's samples are resampled to 0.4 s from its first sample by linear
//! interpolation, as a user CSV is (a gap over 0.5 s ends a run of samples); once a run
//! has 8 samples, and at every 0.4 s grid point after, the agent's window is forecast.
//! The forecasts due at one input line are made in one batch and written at once, one
//! JSON object per forecast in `pedcast forecast`'s format (no `truth`) with
//! `latency_ms`. A malformed line gets one line on stderr and the stream goes on; a
//! sample going back in time or not finite is refused for its agent only.

use super::forecast::ForecastRecord;
use crate::data::{SourceKind, Window, FRAME_S, FRAME_STEP, OBS_LEN, WINDOW_LEN};
use crate::error::{Error, ParamError};
use crate::filter::RLevel;
use crate::forecast::{Forecast, Forecaster, ModelKind, Sensing, DEFAULT_NOISE_SEED};
use crate::model::store::{describe, load_network, ModelScope};
use clap::Args;
use serde::Deserialize;
use std::collections::HashMap;
use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Debug, Args)]
pub struct StreamArgs {
    /// ensemble, dropout (the all-scene models, as for user CSV tracks), kf or cv.
    #[arg(long)]
    pub model: ModelKind,
    /// Sensor noise level the filter is told, in percent (0 to 20).
    #[arg(long, default_value_t = RLevel::DEFAULT)]
    pub r_level: RLevel,
    /// The input, JSON lines (default: standard input).
    #[arg(long = "in", value_name = "FILE")]
    pub input: Option<PathBuf>,
    /// The output, JSON lines (default: standard output).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// The scene the agents' windows are named under (their file is SCENE.csv, so that a
    /// CSV replayed as a stream names its windows as `pedcast forecast --csv` does).
    #[arg(long, default_value = "stream")]
    pub scene: String,
}

/// The most a raw sample may follow the one before it and still be interpolated.
const MAX_GAP_S: f64 = 0.5;

#[derive(Deserialize)]
struct Frame {
    t: f64,
    agents: Vec<AgentSample>,
}

#[derive(Deserialize)]
struct AgentSample {
    id: AgentId,
    x: f64,
    y: f64,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum AgentId {
    Text(String),
    Number(serde_json::Number),
}

impl AgentId {
    fn text(&self) -> String {
        match self {
            AgentId::Text(s) => s.clone(),
            AgentId::Number(n) => n.to_string(),
        }
    }
}

/// One agent's resampling state.
struct Agent {
    /// The first sample's time: the grid is `t0 + k 0.4 s`.
    t0: f64,
    /// The last raw sample.
    last: (f64, [f64; 2]),
    /// The next grid index to fill.
    k: i64,
    /// The grid samples since the last gap, with their frames.
    run: Vec<(i64, [f64; 2])>,
}

impl Agent {
    fn new(t: f64, p: [f64; 2]) -> Self {
        Agent { t0: t, last: (t, p), k: 0, run: Vec::new() }
    }

    fn frame(&self, k: i64) -> i64 {
        k * FRAME_STEP + (self.t0 / FRAME_S).round() as i64
    }

    /// Takes a raw sample at `t` (after the last): fills the grid points up to it and
    /// returns, for each window that is due, the length of the run it ends at.
    fn push(&mut self, t: f64, p: [f64; 2]) -> Vec<usize> {
        let dt = FRAME_STEP as f64 * FRAME_S;
        // Only the last samples are ever read: memory stays bounded on a long stream.
        if self.run.len() > 4 * OBS_LEN {
            self.run.drain(..self.run.len() - OBS_LEN);
        }
        let mut due = Vec::new();
        let (ta, pa) = self.last;
        if self.run.is_empty() && self.k == 0 {
            // The first sample is the first grid point.
            self.run.push((self.frame(0), p));
            self.k = 1;
            self.last = (t, p);
            if self.run.len() >= OBS_LEN {
                due.push(self.run.len());
            }
            return due;
        }
        loop {
            let g = self.t0 + self.k as f64 * dt;
            if g > t + 1e-9 {
                break;
            }
            if t - ta <= MAX_GAP_S {
                let w = ((g - ta) / (t - ta)).clamp(0.0, 1.0);
                self.run.push((self.frame(self.k), [pa[0] + w * (p[0] - pa[0]), pa[1] + w * (p[1] - pa[1])]));
                if self.run.len() >= OBS_LEN {
                    due.push(self.run.len());
                }
            } else {
                // In a gap: the run ends; the grid goes on from the agent's first sample.
                self.run.clear();
            }
            self.k += 1;
        }
        self.last = (t, p);
        due
    }

    /// The window whose observed part is the run's `upto` samples' last 8 (its future
    /// the last observed position repeated: unknown).
    fn window(&self, id: &str, scene: &str, upto: usize) -> Window {
        let obs = &self.run[upto - OBS_LEN..upto];
        let mut xy = [[0.0; 2]; WINDOW_LEN];
        for (i, (_, p)) in obs.iter().enumerate() {
            xy[i] = *p;
        }
        for slot in xy.iter_mut().skip(OBS_LEN) {
            *slot = obs[OBS_LEN - 1].1;
        }
        Window {
            source: SourceKind::UserCsv,
            scene: scene.to_string(),
            file: format!("{scene}.csv"),
            ped_id: id.to_string(),
            start_frame: obs[0].0,
            xy,
        }
    }
}

/// The stream's state: each agent's resampling, and the forecaster that serves them.
pub struct Streamer {
    forecaster: Arc<dyn Forecaster>,
    sensing: Sensing,
    scene: String,
    agents: HashMap<String, Agent>,
}

impl Streamer {
    pub fn new(forecaster: Arc<dyn Forecaster>, sensing: Sensing, scene: &str) -> Self {
        Streamer { forecaster, sensing, scene: scene.to_string(), agents: HashMap::new() }
    }

    /// One input frame at `t` (s) with each agent's position: the windows that fall
    /// due, forecast in one batch, and a message for each sample refused.
    pub fn frame(&mut self, t: f64, samples: &[(String, [f64; 2])]) -> (Vec<(Window, Forecast)>, Vec<String>) {
        let mut windows = Vec::new();
        let mut refused = Vec::new();
        for (id, p) in samples {
            if !(t.is_finite() && p[0].is_finite() && p[1].is_finite()) {
                refused.push(format!("agent {id}: t, x and y must be finite numbers: sample refused"));
                continue;
            }
            let agent = self.agents.entry(id.clone()).or_insert_with(|| Agent::new(t, *p));
            if agent.k > 0 && t <= agent.last.0 {
                refused.push(format!("agent {id}: time {t} s does not come after {} s: sample refused", agent.last.0));
                continue;
            }
            for upto in agent.push(t, *p) {
                windows.push(agent.window(id, &self.scene, upto));
            }
        }
        if windows.is_empty() {
            return (Vec::new(), refused);
        }
        let obs: Vec<_> = windows.iter().map(|w| self.sensing.observe(w)).collect();
        let forecasts = self.forecaster.forecast_batch(&obs);
        (windows.into_iter().zip(forecasts).collect(), refused)
    }
}

pub fn run(dir: &crate::data::DataDir, args: &StreamArgs) -> Result<(), Error> {
    let (forecaster, label): (Arc<dyn Forecaster>, String) = match args.model.baseline() {
        Some(f) => {
            let name = f.name().to_string();
            (f.into(), name)
        }
        None => {
            let kind = args.model.net().ok_or_else(|| ParamError::Invalid("--model has no network".into()))?;
            let (f, _, origin) = load_network(&dir.root.join("models"), ModelScope::AllScenes, kind)?;
            let label = describe(&ModelScope::AllScenes.model_name(kind), &f, &origin);
            (Arc::new(f), label)
        }
    };
    let q = crate::source::external_q(dir)?;
    let sensing = Sensing::new(q, args.r_level, DEFAULT_NOISE_SEED)?;
    let input_name = args.input.as_ref().map_or("<stdin>".to_string(), |p| p.display().to_string());
    let reader: Box<dyn BufRead> = match &args.input {
        Some(p) => Box::new(std::io::BufReader::new(std::fs::File::open(p).map_err(|e| Error::io(p, e))?)),
        None => Box::new(std::io::BufReader::new(std::io::stdin())),
    };
    let out_name = args.out.clone().unwrap_or_else(|| PathBuf::from("<stdout>"));
    let mut out: Box<dyn Write> = match &args.out {
        Some(p) => Box::new(std::io::BufWriter::new(std::fs::File::create(p).map_err(|e| Error::io(p, e))?)),
        None => Box::new(std::io::BufWriter::new(std::io::stdout())),
    };
    let mut streamer = Streamer::new(forecaster, sensing, &args.scene);
    for (i, line) in reader.lines().enumerate() {
        let n = i + 1;
        let line = line.map_err(|e| Error::io(&input_name, e))?;
        if line.trim().is_empty() {
            continue;
        }
        let started = std::time::Instant::now();
        let frame: Frame = match serde_json::from_str(&line) {
            Ok(f) => f,
            Err(e) => {
                eprintln!("error: {input_name}:{n}: not a stream line ({e}): give {{\"t\": seconds, \"agents\": [{{\"id\": ..., \"x\": ..., \"y\": ...}}]}}");
                continue;
            }
        };
        let samples: Vec<(String, [f64; 2])> = frame.agents.iter().map(|a| (a.id.text(), [a.x, a.y])).collect();
        let (due, refused) = streamer.frame(frame.t, &samples);
        for why in refused {
            eprintln!("error: {input_name}:{n}: {why}");
        }
        if due.is_empty() {
            continue;
        }
        let latency_ms = started.elapsed().as_secs_f64() * 1e3;
        for (w, f) in &due {
            let mut record = ForecastRecord::new(w, f, &label);
            record.truth = None;
            let mut v = serde_json::to_value(&record).map_err(|e| Error::io(&out_name, e.into()))?;
            v["latency_ms"] = serde_json::json!((latency_ms * 1e3).round() / 1e3);
            serde_json::to_writer(&mut out, &v).map_err(|e| Error::io(&out_name, e.into()))?;
            out.write_all(b"\n").map_err(|e| Error::io(&out_name, e))?;
        }
        out.flush().map_err(|e| Error::io(&out_name, e))?;
    }
    out.flush().map_err(|e| Error::io(&out_name, e))
}
