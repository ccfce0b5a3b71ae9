//! `pedcast forecast`: forecasts as data. The same sources, model, R level and seed as
//! `pedcast eval`, one record per window: JSON lines, or CSV with the same fields
//! flattened. The metrics of these forecasts are eval's for the same arguments.

use super::eval::CombineArg;
use super::SourceArg;
use crate::data::{DataDir, Protocol, Window, PRED_LEN};
use crate::error::{Check, Error};
use crate::filter::{RLevel, RLevelChoice};
use crate::forecast::{Forecast, ModelKind, Pipeline, DEFAULT_NOISE_SEED};
pub use crate::imported::ModeRecord;
use crate::request::ForecastRequest;
use crate::uncertainty::Cov2;
use clap::Args;
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;

/// How `pedcast forecast` writes its records.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RecordFormat {
    /// One JSON object per line.
    Jsonl,
    /// A header and one row per window, the arrays flattened (`mean_1_x`, ...).
    Csv,
}

#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct ForecastArgs {
    /// The forecaster: ensemble, dropout (trained models: DATA_DIR/models/ or shipped), kf or cv.
    #[arg(long)]
    pub model: ModelKind,
    /// Use this model file (NAME.json with NAME.safetensors) instead of the scene's own model.
    #[arg(long)]
    pub model_file: Option<PathBuf>,
    /// Scenes (comma-separated or all): ETH/UCY scenes, VRU behaviours or scenario names.
    #[arg(long, default_value = "all")]
    pub scene: String,
    #[arg(long, value_enum, default_value_t = SourceArg::EthUcy)]
    pub source: SourceArg,
    /// The user's own CSV tracks (a file or a folder) instead of --source.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Sensor noise level the filter is told, in percent (0 to 20), or auto.
    #[arg(long, default_value_t = RLevelChoice::Fixed(RLevel::DEFAULT))]
    pub r_level: RLevelChoice,
    /// Level (percent) of the simulated noise when it is not the told level.
    #[arg(long)]
    pub sim_r_level: Option<RLevel>,
    #[arg(long, default_value = "loo")]
    pub protocol: Protocol,
    /// Windows by index in each scene's test windows: `0..50`, `3,7,10..20` (default all).
    #[arg(long)]
    pub windows: Option<String>,
    /// Only the windows of these pedestrian ids (comma-separated).
    #[arg(long)]
    pub tracks: Option<String>,
    /// Only the windows whose last observed second of the scene is in A..B (half-open;
    /// `60..120`, `60..`, `..30`): a stretch of the scene with every pedestrian in it.
    #[arg(long, value_name = "A..B")]
    pub time: Option<String>,
    /// Base seed of the simulated measurement noise.
    #[arg(long, default_value_t = DEFAULT_NOISE_SEED)]
    pub seed: u64,
    /// Use this process noise q instead of the maximum-likelihood fit.
    #[arg(long)]
    pub q: Option<f64>,
    #[arg(long, value_enum, default_value_t = RecordFormat::Jsonl)]
    pub format: RecordFormat,
    /// Combine the network with the filter: none, or online (as `pedcast eval --combine`).
    #[arg(long, value_enum, default_value_t = CombineArg::None)]
    pub combine: CombineArg,
    /// Learning rate of --combine online (default 0.1).
    #[arg(long)]
    pub combine_eta: Option<f64>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Add N paths drawn from each forecast's mixture to its record (`samples`, seeded
    /// by the window, as `pedcast eval --samples` draws them).
    #[arg(long, default_value_t = 0)]
    pub samples: usize,
}

/// One window's forecast, as `pedcast forecast` (and later `pedcast stream`) writes it.
#[derive(Debug, Serialize)]
pub struct ForecastRecord {
    pub scene: String,
    pub pedestrian: String,
    pub start_frame: i64,
    /// Seconds at the last observed sample.
    pub t: f64,
    /// The model's provenance label (`loo-hotel-ensemble (M = 3, shipped)`, `kf`).
    pub model: String,
    /// The 12 mean positions (m).
    pub mean: Vec<[f64; 2]>,
    /// Per step `[xx, xy, yy]` (m^2).
    pub aleatoric: Vec<[f64; 3]>,
    pub epistemic: Vec<[f64; 3]>,
    pub predictive: Vec<[f64; 3]>,
    pub sensing: Vec<[f64; 3]>,
    /// The tight outer ellipse of the exact total region (sensing + predictive).
    pub total_outer: Vec<[f64; 3]>,
    /// The true future positions recorded: all 12, fewer for a track's last windows,
    /// `null` where none is (the latest window of a track); absent where the source
    /// has no truth at all (a live stream).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth: Option<Option<Vec<[f64; 2]>>>,
    /// How many future positions `truth` holds (12 but at a track's end).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth_steps: Option<usize>,
    /// The forecast's mixture: every member's (or pass's) modes pooled, each with its
    /// weight over the whole forecast, its mean (12 points) and covariance (12
    /// `[xx, xy, yy]`); the filter's one Gaussian; empty for constant velocity.
    pub modes: Vec<ModeRecord>,
    /// Modes per member (K): where 1, the regions and calibration are the moment
    /// Gaussian's even when `modes` holds several (an ensemble's members).
    pub modes_per_member: usize,
    /// `--samples N`: N paths of 12 points drawn from the mixture, seeded by the window.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub samples: Option<Vec<Vec<[f64; 2]>>>,
}

fn entries(c: Cov2) -> [f64; 3] {
    [c.xx, c.xy, c.yy]
}

impl ForecastRecord {
    pub fn new(w: &Window, f: &Forecast, model: &str) -> Self {
        let per = |get: fn(&crate::forecast::StepForecast) -> Cov2| f.steps.iter().map(|s| entries(get(s))).collect();
        ForecastRecord {
            scene: w.scene.clone(),
            pedestrian: w.ped_id.clone(),
            start_frame: w.start_frame,
            // To the microsecond: frame times are whole multiples of 40 ms.
            t: (w.last_observed_seconds() * 1e6).round() / 1e6,
            model: model.to_string(),
            mean: f.steps.iter().map(|s| s.mean).collect(),
            aleatoric: per(|s| s.aleatoric),
            epistemic: per(|s| s.epistemic),
            predictive: per(|s| s.predictive),
            sensing: per(|s| s.sensing),
            total_outer: per(|s| s.total_outer()),
            truth: Some((w.known > 0).then(|| w.future().to_vec())),
            truth_steps: Some(w.known),
            modes: f
                .mixture()
                .iter()
                .map(|c| ModeRecord {
                    weight: c.weight,
                    mean: c.steps.iter().map(|s| s.0).collect(),
                    cov: c.steps.iter().map(|s| entries(s.1)).collect(),
                })
                .collect(),
            modes_per_member: f.modes,
            samples: None,
        }
    }

    /// The record with `n` paths drawn from its forecast's mixture (seeded by the
    /// window's identity `id`; none for 0 or a forecast without uncertainty).
    pub fn with_samples(self, f: &Forecast, n: usize, id: u64) -> Self {
        let samples = (n > 0 && f.has_uncertainty).then(|| crate::modes::sample_paths(&f.mixture(), n, id));
        ForecastRecord { samples, ..self }
    }

    /// The CSV header of the flattened fields.
    pub fn csv_header() -> Vec<String> {
        let mut h: Vec<String> = ["scene", "pedestrian", "start_frame", "t", "model"].map(String::from).to_vec();
        for k in 1..=PRED_LEN {
            h.extend([format!("mean_{k}_x"), format!("mean_{k}_y")]);
        }
        for kind in ["aleatoric", "epistemic", "predictive", "sensing", "total_outer"] {
            for k in 1..=PRED_LEN {
                h.extend(["xx", "xy", "yy"].map(|e| format!("{kind}_{k}_{e}")));
            }
        }
        for k in 1..=PRED_LEN {
            h.extend([format!("truth_{k}_x"), format!("truth_{k}_y")]);
        }
        h.push("truth_steps".into());
        // Of a length that varies from model to model: one field each, as JSON.
        h.extend(["modes", "modes_per_member", "samples"].map(String::from));
        h
    }

    /// The record's flattened fields, in the order of [`ForecastRecord::csv_header`].
    pub fn csv_row(&self) -> Vec<String> {
        let mut r = vec![
            self.scene.clone(),
            self.pedestrian.clone(),
            self.start_frame.to_string(),
            self.t.to_string(),
            self.model.clone(),
        ];
        r.extend(self.mean.iter().flat_map(|p| p.map(|v| v.to_string())));
        for kind in [&self.aleatoric, &self.epistemic, &self.predictive, &self.sensing, &self.total_outer] {
            r.extend(kind.iter().flat_map(|c| c.map(|v| v.to_string())));
        }
        // The recorded part; empty fields for the steps not recorded.
        let truth = self.truth.as_ref().and_then(|t| t.as_deref()).unwrap_or(&[]);
        r.extend(truth.iter().flat_map(|p| p.map(|v| v.to_string())));
        r.extend(std::iter::repeat_n(String::new(), 2 * (PRED_LEN - truth.len().min(PRED_LEN))));
        r.push(self.truth_steps.map_or(String::new(), |n| n.to_string()));
        r.push(serde_json::to_string(&self.modes).unwrap_or_default());
        r.push(self.modes_per_member.to_string());
        r.push(self.samples.as_ref().map_or(String::new(), |s| serde_json::to_string(s).unwrap_or_default()));
        r
    }
}

fn stdout_error(e: impl std::fmt::Display) -> Error {
    Error::io("<stdout>", std::io::Error::other(e.to_string()))
}

pub fn run(dir: &DataDir, args: &ForecastArgs) -> Result<(), Error> {
    let request = ForecastRequest {
        source: args.source.into(),
        scene: args.scene.clone(),
        csv: args.csv.clone(),
        protocol: args.protocol,
        model_file: args.model_file.clone(),
        combine: args.combine.into(),
        combine_eta: args.combine_eta,
        r_level: args.r_level,
        sim_r_level: args.sim_r_level,
        seed: args.seed,
        q: args.q,
        windows: args.windows.clone(),
        tracks: args.tracks.clone(),
        time: args.time.clone(),
        // A user's tracks to their ends: the latest window is the one wanted most.
        to_end: true,
        ..ForecastRequest::new(args.model)
    }
    .check()?;
    super::eval::check_threads(args.threads)?;
    crate::modes::check_samples(args.samples)?;
    let threads = crate::job::workers(args.threads);
    let models_dir = dir.root.join("models");
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let csv = match args.format {
        RecordFormat::Csv => {
            let mut w = csv::Writer::from_writer(Vec::new());
            w.write_record(ForecastRecord::csv_header()).map_err(stdout_error)?;
            out.write_all(&w.into_inner().map_err(stdout_error)?).map_err(stdout_error)?;
            true
        }
        RecordFormat::Jsonl => false,
    };
    for g in request.groups(dir, false)? {
        let sensing = super::sensing_of(&request, &g)?;
        let (forecaster, label) = request.forecaster(&models_dir, &g, &sensing, threads)?;
        // Block by block, as eval: memory is bounded by the block, not by the input.
        let selection = request.selection(g.len())?;
        for (first, windows) in g.blocks() {
            let chosen: Vec<Window> = windows
                .into_iter()
                .enumerate()
                .filter(|(j, w)| selection.keeps(first + j, w))
                .map(|(_, w)| w)
                .collect();
            Pipeline::new(forecaster.as_ref(), &sensing).threads(threads).for_each(&chosen, |_, w, o, f| {
                let record = ForecastRecord::new(w, f, &label).with_samples(f, args.samples, o.id);
                if csv {
                    let mut line = csv::Writer::from_writer(Vec::new());
                    line.write_record(record.csv_row()).map_err(stdout_error)?;
                    out.write_all(&line.into_inner().map_err(stdout_error)?).map_err(stdout_error)
                } else {
                    serde_json::to_writer(&mut out, &record).map_err(stdout_error)?;
                    out.write_all(b"\n").map_err(stdout_error)
                }
            })?;
        }
    }
    out.flush().map_err(stdout_error)
}
