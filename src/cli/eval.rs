//! `pedcast eval` and `pedcast fit-q`.

use super::output::{cell, print_rows, Format, Row};
use super::SourceArg;
use crate::calibration::{fit_calibration, Calibration};
use crate::data::scenarios::Scenario;
use crate::data::{Behaviour, DataDir, Protocol, Scene, Split, Track, Window};
use crate::error::{Check, Checked, Error, ParamError};
use crate::filter::{RLevel, RLevelChoice};
use crate::forecast::{estimate_noise, fit_q_on_tracks, Forecaster, ModelKind, Pipeline, Sensing, DEFAULT_NOISE_SEED};
use crate::metrics::{add_forecast, mace, online_window_coverage, Metrics, MetricsAccumulator};
use crate::model::forecaster::{Method, NetworkForecaster};
use crate::model::store::{check_kind, describe, load_network, ModelScope, Origin};
use crate::source::{csv_scenes, Source};
use clap::Args;
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CalibrationArg {
    /// The model's regions as they are.
    None,
    /// Fitted on the validation split of the model's training data.
    Offline,
    /// Adaptive conformal inference along the test stream.
    Online,
    /// Offline and online.
    Both,
}

impl CalibrationArg {
    fn offline(self) -> bool {
        matches!(self, CalibrationArg::Offline | CalibrationArg::Both)
    }
    fn online(self) -> bool {
        matches!(self, CalibrationArg::Online | CalibrationArg::Both)
    }
}

/// `--combine`: the network alone, or weighted online with the filter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CombineArg {
    None,
    Online,
}

/// What one row of `pedcast eval` covers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Default)]
pub enum Per {
    /// One row per scene (per CSV file with --csv).
    #[default]
    Scene,
    /// One row per track: a pedestrian of a scene (keys scene, pedestrian).
    Track,
    /// One row per window (keys scene, pedestrian, start_frame).
    Window,
}

#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct EvalArgs {
    /// The forecaster: ensemble, dropout (trained models: DATA_DIR/models/ or shipped), kf or cv.
    #[arg(long)]
    pub model: ModelKind,
    /// Use this model file (NAME.json with NAME.safetensors) for every scene instead of
    /// the scene's own model.
    #[arg(long)]
    pub model_file: Option<PathBuf>,
    /// Use only the first K members of the ensemble.
    #[arg(long)]
    pub members: Option<usize>,
    /// MC-dropout passes (default: the model's, 30).
    #[arg(long)]
    pub passes: Option<usize>,
    /// Same as --calibration offline.
    #[arg(long)]
    pub recalibrate: bool,
    /// Recalibration of the regions: none; offline (fitted on the validation split of
    /// the model's training data under matched and mismatched noise at the same told R
    /// level: a covariance scale per horizon step, which the PICP, MPIW and NLL then
    /// use, and split-conformal radii per step and level for `mace_recal`); online
    /// (adaptive conformal inference along the test stream, `mace_online`); both.
    #[arg(long, value_enum, default_value_t = CalibrationArg::None)]
    pub calibration: CalibrationArg,
    /// Step size gamma of the online recalibration (default 0.02; with --calibration
    /// online or both).
    #[arg(long)]
    pub aci_gamma: Option<f64>,
    /// Forecast with the network as trained, without its fitted shrink toward the filter.
    #[arg(long)]
    pub no_shrink: bool,
    /// Combine the network with the filter: none; online (per horizon step, a weight
    /// on each, the forecast their mixture, the weight updated by exponentiated gradient
    /// on the squared error as each step's truth arrives, along the test stream in time
    /// order per scene).
    #[arg(long, value_enum, default_value_t = CombineArg::None)]
    pub combine: CombineArg,
    /// Learning rate eta of --combine online (of the gradient over the mean squared
    /// distance of the two forecasts; default 0.1).
    #[arg(long)]
    pub combine_eta: Option<f64>,
    /// Scenes (comma-separated or all): ETH/UCY scenes, VRU behaviours or scenario names.
    #[arg(long, default_value = "all")]
    pub scene: String,
    #[arg(long, value_enum, default_value_t = SourceArg::EthUcy)]
    pub source: SourceArg,
    /// Evaluate the user's own CSV tracks (a file or a folder) instead of --source.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Sensor noise level the filter is told, in percent (0 to 20), or auto: estimated
    /// with q by maximum likelihood on the observed samples of the test windows.
    #[arg(long, default_value_t = RLevelChoice::Fixed(RLevel::DEFAULT))]
    pub r_level: RLevelChoice,
    /// Level (percent) of the simulated noise of ETH/UCY and scenario windows, when it
    /// is not the told level (a mismatched sensor; 0: the clean tracks). Default: the
    /// told level, or 5 with --r-level auto.
    #[arg(long)]
    pub sim_r_level: Option<RLevel>,
    #[arg(long, default_value = "loo")]
    pub protocol: Protocol,
    #[arg(long, value_enum, default_value_t = Format::Table)]
    pub format: Format,
    /// One row per scene, per track (pedestrian) or per window: find the tracks where
    /// a model fails. The sensing (and `--r-level auto`'s estimate) stays the scene's.
    #[arg(long, value_enum, default_value_t = Per::Scene)]
    pub per: Per,
    /// Base seed of the simulated measurement noise.
    #[arg(long, default_value_t = DEFAULT_NOISE_SEED)]
    pub seed: u64,
    /// Use this process noise q instead of the maximum-likelihood fit.
    #[arg(long)]
    pub q: Option<f64>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// The default step size of the online recalibration.
pub const DEFAULT_ACI_GAMMA: f64 = 0.02;

/// The most worker threads a command takes (as `pedcast bench`).
pub const MAX_THREADS: usize = 256;

/// At most this many validation windows (evenly spaced) fit the offline recalibration,
/// as many as early stopping uses.
pub const CALIBRATION_WINDOWS: usize = 2000;

/// One row of `pedcast eval`.
#[derive(Clone, Debug, Serialize)]
pub struct EvalRow {
    pub model: String,
    pub scene: String,
    /// The pedestrian (with `--per track` or `--per window`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pedestrian: Option<String>,
    /// The window's first observed frame (with `--per window`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub start_frame: Option<i64>,
    pub protocol: String,
    pub r_level: f64,
    /// `windows`, `ade`, `fde`, `mse`, the coverage, widths, NLLs, MACEs, perception
    /// errors and calibration curves, and per step the error and region size: the JSON
    /// holds its fields beside the others.
    #[serde(flatten)]
    pub metrics: Metrics,
    /// MACE and coverage under online recalibration (adaptive conformal inference).
    pub mace_online: Option<f64>,
    pub calibration_online: Option<[f64; 9]>,
    /// The filter's q for this scene (m^2/s^3): fitted on training tracks, or
    /// estimated with the R level under --r-level auto.
    pub q: f64,
    /// Whether `r_level` and `q` were estimated from the test windows.
    pub r_level_estimated: bool,
}

impl EvalRow {
    fn new(model: &str, scene: &str, protocol: &str, r_level: RLevel, m: &Metrics) -> Self {
        EvalRow {
            model: model.into(),
            scene: scene.into(),
            pedestrian: None,
            start_frame: None,
            protocol: protocol.into(),
            r_level: r_level.percent(),
            metrics: m.clone(),
            mace_online: None,
            calibration_online: None,
            q: f64::NAN,
            r_level_estimated: false,
        }
    }

    fn values(&self) -> [Option<f64>; 13] {
        let m = &self.metrics;
        [
            Some(m.ade),
            Some(m.fde),
            Some(m.mse),
            m.picp_pred,
            m.picp_total,
            m.mpiw_x,
            m.mpiw_y,
            m.mpiw,
            m.nll,
            m.mace,
            m.mace_recal,
            self.mace_online,
            m.sensing_mse.map(|v| v.sqrt() * 1e4),
        ]
    }
}

impl Row for EvalRow {
    fn headers(rows: &[Self]) -> Vec<&'static str> {
        let mut keys = vec!["model", "scene"];
        if rows.iter().any(|r| r.pedestrian.is_some()) {
            keys.push("pedestrian");
        }
        if rows.iter().any(|r| r.start_frame.is_some()) {
            keys.push("start_frame");
        }
        keys.extend([
            "protocol",
            "r_level",
            "windows",
            "ade",
            "fde",
            "mse",
            "picp_pred",
            "picp_total",
            "mpiw_x",
            "mpiw_y",
            "mpiw",
            "nll",
            "mace",
            "mace_recal",
            "mace_online",
            "sens_rmse_cm2",
        ]);
        keys
    }
    fn cells(&self) -> Vec<String> {
        let mut c = vec![self.model.clone(), self.scene.clone()];
        c.extend(self.pedestrian.clone());
        c.extend(self.start_frame.map(|f| f.to_string()));
        c.extend([
            self.protocol.clone(),
            if self.r_level_estimated { format!("auto {:.2}%", self.r_level) } else { format!("{}%", self.r_level) },
            self.metrics.windows.to_string(),
        ]);
        c.extend(self.values().iter().map(|v| cell(*v, 3)));
        c
    }
}

/// A named group of test windows with the filter's q for it.
pub(super) struct Group {
    pub scene: String,
    pub scope: ModelScope,
    /// The test tracks. Their windows are made a block at a time, so that memory is
    /// bounded by the block, not by the input (a CSV of a million windows).
    pub tracks: Vec<Track>,
    /// `starts[i]`: the index of track `i`'s first window; the last entry is the count.
    starts: Vec<usize>,
    /// Validation windows for recalibration (empty unless asked for).
    pub val: Vec<Window>,
    pub q: f64,
}

/// Windows made and forecast at a time by `pedcast eval` (whole tracks, so a block can
/// hold more): about 30 MB of windows.
pub const BLOCK_WINDOWS: usize = 65_536;

impl Group {
    fn new(scene: String, scope: ModelScope, tracks: Vec<Track>, val: Vec<Window>, q: f64) -> Self {
        let mut starts = Vec::with_capacity(tracks.len() + 1);
        let mut n = 0;
        for t in &tracks {
            starts.push(n);
            n += t.window_count();
        }
        starts.push(n);
        Group { scene, scope, tracks, starts, val, q }
    }

    /// How many windows the tracks give.
    pub fn len(&self) -> usize {
        self.starts.last().copied().unwrap_or(0)
    }

    /// Every window, in order (for a recording, which holds them anyway).
    pub fn windows(&self) -> Vec<Window> {
        crate::data::windows_of(&self.tracks)
    }

    /// The windows at the increasing global `indices`.
    fn windows_at(&self, indices: impl Iterator<Item = usize>) -> Vec<Window> {
        let mut out = Vec::new();
        let mut t = 0;
        let mut current: Option<Vec<Window>> = None;
        for i in indices {
            while self.starts[t + 1] <= i {
                t += 1;
                current = None;
            }
            let ws = current.get_or_insert_with(|| self.tracks[t].windows().collect());
            out.push(ws[i - self.starts[t]].clone());
        }
        out
    }

    /// The windows in blocks of whole tracks, about [`BLOCK_WINDOWS`] each: (the global
    /// index of the block's first window, its windows).
    pub(super) fn blocks(&self) -> impl Iterator<Item = (usize, Vec<Window>)> + '_ {
        let mut t = 0;
        std::iter::from_fn(move || {
            if t >= self.tracks.len() {
                return None;
            }
            let first = self.starts[t];
            let mut end = t + 1;
            while end < self.tracks.len() && self.starts[end + 1] - first <= BLOCK_WINDOWS {
                end += 1;
            }
            let windows = crate::data::windows_of(&self.tracks[t..end]);
            t = end;
            Some((first, windows))
        })
    }
}

/// The sources that `--csv`, `--source` and `--scene` name.
fn sources(args: &EvalArgs) -> Result<Vec<Source>, Error> {
    if let Some(csv) = &args.csv {
        return Ok(csv_scenes(csv)?.into_iter().map(|scene| Source::Csv { path: csv.clone(), scene }).collect());
    }
    Ok(match args.source {
        SourceArg::EthUcy => Scene::parse_list(&args.scene)?
            .into_iter()
            .map(|scene| Source::Split { scene, protocol: args.protocol })
            .collect(),
        SourceArg::Vru => vru_sources(&args.scene)?,
        SourceArg::Scenarios => Scenario::parse_list(&args.scene)?.into_iter().map(Source::Scenario).collect(),
    })
}

/// The VRU sources of `--scene`: behaviours, `all` of them, and `standing` (the
/// standing pedestrians pooled).
fn vru_sources(scenes: &str) -> Result<Vec<Source>, ParamError> {
    let mut out = Vec::new();
    let mut rest = Vec::new();
    for name in scenes.split(',').map(str::trim) {
        if name == Behaviour::STANDING_NAME {
            out.push(Source::VruStanding);
        } else {
            rest.push(name);
        }
    }
    if out.len() > 1 {
        return Err(ParamError::Invalid(format!("--scene {scenes}: {} is named twice", Behaviour::STANDING_NAME)));
    }
    if !rest.is_empty() {
        let behaviours = Behaviour::parse_list(&rest.join(","))?;
        out.splice(0..0, behaviours.into_iter().map(Source::Vru));
    }
    Ok(out)
}

pub(super) fn groups(dir: &DataDir, args: &EvalArgs) -> Result<Vec<Group>, Error> {
    let mut external = None;
    let mut out = Vec::new();
    for src in sources(args)? {
        let loaded = src.load_tracks(dir)?;
        let q = match args.q {
            Some(q) => q,
            None => src.q(dir, &mut external)?,
        };
        let val = if args.recalibrate || args.calibration.offline() {
            crate::data::thin(src.validation(dir)?, CALIBRATION_WINDOWS)
        } else {
            Vec::new()
        };
        out.push(Group::new(loaded.scene, loaded.scope, loaded.tracks, val, q));
    }
    Ok(out)
}

/// The network for a group (`--model-file`, or the group's own model by name) with its
/// provenance label, as the terminal app shows it: `loo-zara2-ensemble (M = 3, shipped)`.
pub(super) fn labelled_network(
    args: &EvalArgs,
    models_dir: &Path,
    g: &Group,
) -> Result<(NetworkForecaster, String), Error> {
    let Some(kind) = args.model.net() else {
        return Err(ParamError::Invalid(format!("--model {}: a baseline has no trained network", args.model)).into());
    };
    let (mut f, settings, name, from) = match &args.model_file {
        Some(p) => {
            let (f, s) = crate::model::file::load(p)?;
            let origin = p.with_extension("json");
            check_kind(&f, &s, kind, &origin.display().to_string())?;
            let name = p.file_stem().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned());
            (f, s, name, Origin::File(origin))
        }
        None => {
            let (f, s, origin) = load_network(models_dir, g.scope, kind)?;
            (f, s, g.scope.model_name(kind), origin)
        }
    };
    let is_ensemble = matches!(settings.train.method, Method::Ensemble);
    if let Some(k) = args.members {
        let m = f.params.config().members;
        if !is_ensemble || k > m {
            return Err(ParamError::Invalid(format!("--members {k}: the model has {m} member(s)")).into());
        }
        f.params = f.params.members(0..k);
        f.name = format!("ensemble-m{k}");
    }
    if let (Some(b), Method::Dropout { p, .. }) = (args.passes, f.method) {
        f.method = Method::Dropout { p, passes: b };
    }
    if args.no_shrink {
        f.shrink = None;
    }
    let label = describe(&name, &f, &from);
    Ok((f, label))
}

/// The forecaster of a group with its provenance label: the baseline (labelled by its
/// name) or [`labelled_network`].
pub(super) fn labelled_forecaster(
    args: &EvalArgs,
    models_dir: &Path,
    g: &Group,
) -> Result<(Box<dyn Forecaster>, String), Error> {
    match args.model.baseline() {
        Some(f) => {
            let name = f.name().to_string();
            Ok((f, name))
        }
        None => {
            let (f, label) = labelled_network(args, models_dir, g)?;
            Ok((Box::new(f), label))
        }
    }
}

/// The sensing of a group: the told R level and q (estimated under `auto`) and the
/// simulated noise level.
pub(super) fn group_sensing(args: &EvalArgs, g: &Group) -> Result<(Sensing, bool), Error> {
    let sim = args.sim_r_level;
    match args.r_level {
        RLevelChoice::Fixed(r) => {
            let s = Sensing::new(g.q, r, args.seed)?;
            Ok((sim.map_or(s, |l| s.with_sim_level(l)), false))
        }
        RLevelChoice::Auto => {
            let level = sim.unwrap_or(RLevel::DEFAULT);
            let probe = Sensing::new(g.q, level, args.seed)?;
            // The evenly spaced windows the estimate reads, made from the tracks.
            let est = estimate_noise(&g.windows_at(crate::forecast::noise_fit_sample(g.len())), &probe)?;
            eprintln!("{}: sensor noise {est}", g.scene);
            Ok((Sensing::new(est.q, est.r_level(), args.seed)?.with_sim_level(level), true))
        }
    }
}

/// One row's key (pedestrian, first frame), metrics and online coverage.
type RowMetrics = ((String, i64), Metrics, Option<[f64; 9]>);

/// Which row of `per` each window goes to, assigned in window order (a pedestrian's
/// row at its first window), across the blocks of a group.
struct Buckets {
    per: Per,
    tracks: std::collections::HashMap<(String, String), usize>,
    /// Per row, the pedestrian and first frame of its first window.
    keys: Vec<(String, i64)>,
}

impl Buckets {
    fn new(per: Per) -> Self {
        Buckets { per, tracks: Default::default(), keys: Vec::new() }
    }

    /// The rows of a block's windows, the first at global index `first`.
    fn of(&mut self, first: usize, windows: &[Window]) -> Vec<usize> {
        windows
            .iter()
            .enumerate()
            .map(|(j, w)| {
                let b = match self.per {
                    Per::Scene => 0,
                    Per::Window => first + j,
                    Per::Track => {
                        let next = self.keys.len();
                        *self.tracks.entry((w.file.clone(), w.ped_id.clone())).or_insert(next)
                    }
                };
                if b == self.keys.len() {
                    self.keys.push((w.ped_id.clone(), w.start_frame));
                }
                b
            })
            .collect()
    }
}

/// The forecaster of a group and its provenance label: [`labelled_forecaster`]'s, or,
/// with `--combine online`, it weighted online with the filter.
pub(super) fn group_forecaster(
    args: &EvalArgs,
    models_dir: &Path,
    g: &Group,
    sensing: &Sensing,
    threads: usize,
) -> Result<(Box<dyn Forecaster>, String), Error> {
    let (forecaster, label) = labelled_forecaster(args, models_dir, g)?;
    Ok(match args.combine {
        CombineArg::None => (forecaster, label),
        CombineArg::Online => {
            let eta = args.combine_eta.unwrap_or(crate::combine::DEFAULT_ETA);
            let label = format!("{label} with kf, weighted online (eta {eta})");
            (Box::new(combined_online(forecaster.as_ref(), g, sensing, eta, threads)), label)
        }
    })
}

/// The network's forecasts of a group's windows weighted online with the filter's
/// ([`crate::combine`]), made block by block along the group, as a forecaster that
/// serves each window its combined forecast (by the window's identity).
fn combined_online(net: &dyn Forecaster, g: &Group, sensing: &Sensing, eta: f64, threads: usize) -> Precomputed {
    let mut online = crate::combine::OnlineCombination::new(eta, crate::data::PRED_LEN);
    let mut by_id = std::collections::HashMap::new();
    let kf = crate::forecast::KalmanBaseline;
    for (_, windows) in g.blocks() {
        let of = |f: &dyn Forecaster| Pipeline::new(f, sensing).threads(threads).map(&windows, |_, _, f| f.clone());
        let combined = online.run(&windows, &of(&kf), &of(net));
        by_id.extend(windows.iter().map(|w| w.noise_seed(0)).zip(combined));
    }
    Precomputed { name: format!("{}+kf", net.name()), by_id }
}

/// Forecasts made beforehand, served by window identity ([`crate::forecast::Observation::id`]).
struct Precomputed {
    name: String,
    by_id: std::collections::HashMap<u64, crate::forecast::Forecast>,
}

impl Forecaster for Precomputed {
    fn name(&self) -> &str {
        &self.name
    }

    fn forecast(&self, obs: &crate::forecast::Observation) -> crate::forecast::Forecast {
        self.by_id.get(&obs.id).cloned().expect("a window of the group it was made for")
    }
}

/// A group's metrics per row of `per` (raw, and with the offline recalibration when
/// given) and the coverage under online recalibration (when asked for), from one
/// forecast per window, block by block; with each row's pedestrian and first frame.
/// Counts the windows done on `control`.
#[allow(clippy::too_many_arguments)]
fn group_metrics(
    forecaster: &dyn Forecaster,
    g: &Group,
    sensing: &Sensing,
    calibration: Option<&Calibration>,
    online_gamma: Option<f64>,
    threads: usize,
    per: Per,
    control: &crate::job::Control,
) -> Vec<RowMetrics> {
    /// A row's sums.
    struct Sums {
        raw: MetricsAccumulator,
        calibrated: Option<MetricsAccumulator>,
    }
    let new_sums = || Sums { raw: MetricsAccumulator::new(), calibrated: calibration.map(|c| c.accumulator()) };
    /// One chunk's sums by row, and per window its squared radii for online
    /// recalibration.
    struct Part {
        sums: std::collections::BTreeMap<usize, Sums>,
        radii2: Vec<Option<Vec<f64>>>,
    }
    let mut buckets = Buckets::new(per);
    let mut sums: Vec<Sums> = Vec::new();
    // Online recalibration runs along every window in stream order: it keeps each
    // window (and its radii) until the end.
    let mut stream: Vec<(usize, Window, Option<Vec<f64>>)> = Vec::new();
    let pipeline = Pipeline::new(forecaster, sensing).threads(threads).control(control);
    for (first, windows) in g.blocks() {
        let bucket_of = buckets.of(first, &windows);
        while sums.len() < buckets.keys.len() {
            sums.push(new_sums());
        }
        let init = || Part { sums: Default::default(), radii2: Vec::new() };
        let parts = pipeline.fold(&windows, init, |p, i, w, o, f| {
            let s = p.sums.entry(bucket_of[i]).or_insert_with(new_sums);
            add_forecast(&mut s.raw, w, o, f);
            if let (Some(c), Some(acc)) = (calibration, s.calibrated.as_mut()) {
                add_forecast(acc, w, o, &c.apply(o, f.clone()));
            }
            p.radii2.push((online_gamma.is_some() && f.has_uncertainty).then(|| f.radii2(w.future())));
        });
        let mut radii2 = Vec::with_capacity(windows.len());
        for p in parts {
            for (b, s) in p.sums {
                sums[b].raw.merge(&s.raw);
                if let (Some(a), Some(c)) = (sums[b].calibrated.as_mut(), s.calibrated.as_ref()) {
                    a.merge(c);
                }
            }
            radii2.extend(p.radii2);
        }
        if online_gamma.is_some() {
            stream.extend(windows.into_iter().zip(radii2).zip(&bucket_of).map(|((w, r), &b)| (b, w, r)));
        }
    }
    // Each row's windows in the stream, found once (a filter per row would be
    // quadratic with a row per window).
    let mut by_row: Vec<Vec<usize>> = vec![Vec::new(); sums.len()];
    for (k, (row, _, _)) in stream.iter().enumerate() {
        by_row[*row].push(k);
    }
    sums.into_iter()
        .enumerate()
        .map(|(b, s)| {
            let raw = s.raw.finish();
            let metrics = match s.calibrated {
                // The raw curve and MACE are the model's own, before recalibration.
                Some(c) => Metrics { calibration: raw.calibration, mace: raw.mace, ..c.finish() },
                None => raw,
            };
            let online = online_gamma.and_then(|gamma| {
                let (ws, rs): (Vec<Window>, Vec<Option<Vec<f64>>>) =
                    by_row[b].iter().map(|&k| (stream[k].1.clone(), stream[k].2.clone())).unzip();
                online_window_coverage(&ws, &rs, gamma)
            });
            (buckets.keys[b].clone(), metrics, online)
        })
        .collect()
}

impl Check for EvalArgs {
    fn problems(&self) -> Result<(), ParamError> {
        if let Some(q) = self.q {
            if !(q.is_finite() && q >= 0.0) {
                return Err(ParamError::Filter(format!("--q must be a number >= 0, got {q}")));
            }
        }
        for (flag, v) in [("--members", self.members), ("--passes", self.passes)] {
            if v == Some(0) {
                return Err(ParamError::Invalid(format!("{flag} must be at least 1")));
            }
        }
        if let Some(g) = self.aci_gamma {
            if !(g > 0.0 && g <= 1.0) {
                return Err(ParamError::Invalid(format!("--aci-gamma must be in (0, 1], got {g}")));
            }
        }
        if let Some(t) = self.threads {
            if !(1..=MAX_THREADS).contains(&t) {
                return Err(ParamError::Invalid(format!("--threads must be 1 to {MAX_THREADS}, got {t}")));
            }
        }
        // A flag that does nothing in this combination is refused, never ignored.
        let ignored = |flag: &str, why: &str| Err(ParamError::Invalid(format!("{flag} has no effect {why}: drop it")));
        if self.aci_gamma.is_some() && !self.calibration.online() {
            return ignored("--aci-gamma", "without --calibration online or both");
        }
        if self.combine_eta.is_some() && self.combine != CombineArg::Online {
            return ignored("--combine-eta", "without --combine online");
        }
        if let Some(eta) = self.combine_eta {
            if !(eta > 0.0 && eta.is_finite()) {
                return Err(ParamError::Invalid(format!("--combine-eta must be a number > 0, got {eta}")));
            }
        }
        if self.q.is_some() && self.r_level == RLevelChoice::Auto {
            return ignored("--q", "with --r-level auto, which estimates q with the noise");
        }
        if self.model.baseline().is_some() {
            for (flag, given) in [
                ("--model-file", self.model_file.is_some()),
                ("--combine", self.combine != CombineArg::None),
                ("--members", self.members.is_some()),
                ("--passes", self.passes.is_some()),
                ("--no-shrink", self.no_shrink),
            ] {
                if given {
                    return ignored(flag, &format!("with --model {}, which has no network", self.model));
                }
            }
        }
        if self.model == ModelKind::Ensemble && self.passes.is_some() {
            return ignored("--passes", "with --model ensemble (dropout's passes)");
        }
        if self.model == ModelKind::Dropout && self.members.is_some() {
            return ignored("--members", "with --model dropout (an ensemble's members)");
        }
        if self.csv.is_some() && self.scene != "all" {
            return ignored("--scene", "with --csv, whose files are the scenes");
        }
        Ok(())
    }
}

pub fn eval(dir: &DataDir, args: EvalArgs) -> Result<(), Error> {
    let args = &args.check()?;
    let rows = eval_rows(dir, args)?;
    let mut footer = Vec::new();
    if rows.len() > 1 && args.per == Per::Scene {
        let level = if rows.iter().all(|r| r.r_level == rows[0].r_level) {
            format!("{}%", rows[0].r_level)
        } else {
            "-".into()
        };
        let mut mean = vec![rows[0].model.clone(), "mean".into(), rows[0].protocol.clone(), level];
        mean.push(rows.iter().map(|r| r.metrics.windows).sum::<usize>().to_string());
        for i in 0..13 {
            let vals: Option<Vec<f64>> = rows.iter().map(|r| r.values()[i]).collect();
            mean.push(cell(vals.map(|v| v.iter().sum::<f64>() / v.len() as f64), 3));
        }
        footer.push(mean);
    }
    print_rows(&rows, &footer, args.format)
}

/// The rows of `pedcast eval`: one per group of test windows (scene), as the JSON has
/// them; what `pedcast report` draws.
pub fn eval_rows(dir: &DataDir, args: &Checked<EvalArgs>) -> Result<Vec<EvalRow>, Error> {
    let offline = args.recalibrate || args.calibration.offline();
    let models_dir = dir.root.join("models");
    let mut rows = Vec::new();
    let threads = crate::job::workers(args.threads);
    for g in groups(dir, args)? {
        let (sensing, estimated) = group_sensing(args, &g)?;
        let (forecaster, _) = group_forecaster(args, &models_dir, &g, &sensing, threads)?;
        let calibration = if offline && !g.val.is_empty() {
            fit_calibration(forecaster.as_ref(), &g.val, &sensing, threads)
        } else {
            None
        };
        let gamma = args.calibration.online().then_some(args.aci_gamma.unwrap_or(DEFAULT_ACI_GAMMA));
        // Progress on stderr for a terminal, as the other long commands show it.
        let bar = crate::job::progress_bar(g.len() as u64, "{msg} {bar:30} {pos}/{len} windows [{eta} left]");
        bar.set_message(format!("{} {}", forecaster.name(), g.scene));
        let b = bar.clone();
        let control =
            crate::job::Control::new(crate::job::Cancel::default()).with_progress(move |d| b.set_position(d as u64));
        let per =
            group_metrics(forecaster.as_ref(), &g, &sensing, calibration.as_ref(), gamma, threads, args.per, &control);
        bar.finish_and_clear();
        for ((ped, start_frame), metrics, online) in per {
            let mut row = EvalRow::new(forecaster.name(), &g.scene, g.scope.protocol_name(), sensing.r_level, &metrics);
            if args.per != Per::Scene {
                row.pedestrian = Some(ped);
            }
            if args.per == Per::Window {
                row.start_frame = Some(start_frame);
            }

            row.q = sensing.q;
            row.r_level_estimated = estimated;
            row.calibration_online = online;
            row.mace_online = online.map(|c| mace(&c));
            rows.push(row);
        }
    }
    Ok(rows)
}

#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct FitQArgs {
    /// ETH/UCY scenes (comma-separated or all), or all-recordings for the whole
    /// recordings in all_data/.
    #[arg(long, default_value = "all")]
    pub scene: String,
    #[arg(long, default_value = "loo")]
    pub protocol: Protocol,
    #[arg(long, value_enum, default_value_t = Format::Table)]
    pub format: Format,
}

#[derive(Serialize)]
struct QRow {
    scene: String,
    protocol: String,
    tracks: usize,
    q: f64,
}

impl Row for QRow {
    fn headers(_: &[Self]) -> Vec<&'static str> {
        vec!["scene", "protocol", "train tracks", "q (m^2/s^3)"]
    }
    fn cells(&self) -> Vec<String> {
        vec![self.scene.clone(), self.protocol.clone(), self.tracks.to_string(), format!("{:.4}", self.q)]
    }
}

pub fn fit_q(dir: &DataDir, args: &FitQArgs) -> Result<(), Error> {
    let mut rows = Vec::new();
    if args.scene == "all-recordings" {
        let tracks = dir.load_all_recordings()?;
        rows.push(QRow {
            scene: "all-recordings".into(),
            protocol: "-".into(),
            tracks: tracks.len(),
            q: fit_q_on_tracks(&tracks)?,
        });
    } else {
        for scene in Scene::parse_list(&args.scene)? {
            let tracks = dir.load_split(scene, Split::Train, args.protocol)?;
            rows.push(QRow {
                scene: scene.name().into(),
                protocol: args.protocol.name().into(),
                tracks: tracks.len(),
                q: fit_q_on_tracks(&tracks)?,
            });
        }
    }
    print_rows(&rows, &[], args.format)
}
