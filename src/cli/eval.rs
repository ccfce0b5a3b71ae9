//! `pedcast eval` and `pedcast fit-q`.

use super::output::{cell, print_rows, Format, Row};
use super::SourceArg;
use crate::calibration::{fit_calibration, Calibration};
use crate::data::{DataDir, Protocol, Scene, Split, Window};
use crate::error::{Check, Checked, Error, ParamError};
use crate::filter::{RLevel, RLevelChoice};
use crate::forecast::{fit_q_on_tracks, Forecaster, ModelKind, Pipeline, Sensing, DEFAULT_NOISE_SEED};
use crate::metrics::{add_forecast, auroc, mace, online_window_coverage, Metrics, MetricsAccumulator, WindowScore};
use crate::request::{Combine, ForecastRequest, Group};
use clap::Args;
use serde::Serialize;
use std::path::PathBuf;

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
    pub fn offline(self) -> bool {
        matches!(self, CalibrationArg::Offline | CalibrationArg::Both)
    }
    pub fn online(self) -> bool {
        matches!(self, CalibrationArg::Online | CalibrationArg::Both)
    }
}

/// `--combine`: the network alone, or weighted online with the filter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CombineArg {
    None,
    Online,
}

impl From<CombineArg> for Combine {
    fn from(c: CombineArg) -> Self {
        match c {
            CombineArg::None => Combine::None,
            CombineArg::Online => Combine::Online,
        }
    }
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
    /// Optional with --forecasts (its rows then come first).
    #[arg(long, required_unless_present = "forecasts")]
    pub model: Option<ModelKind>,
    /// Forecasts from another model: a file of JSON lines or CSV as `pedcast forecast`
    /// writes them (at least scene, pedestrian, start_frame and mean per line), matched
    /// to the windows by scene, pedestrian and start_frame; its rows sit beside
    /// --model's. May be given more than once. Every row is then of the windows that
    /// each file has a forecast for.
    #[arg(long, value_name = "FILE")]
    pub forecasts: Vec<PathBuf>,
    /// Use this model file (NAME.json with NAME.safetensors) for every scene instead of
    /// the scene's own model.
    #[arg(long)]
    pub model_file: Option<PathBuf>,
    /// Use only the first K members of the ensemble.
    #[arg(long)]
    pub members: Option<usize>,
    /// With --members K: the K members from member I on (0-based) instead of the first K.
    #[arg(long, value_name = "I")]
    pub first_member: Option<usize>,
    /// MC-dropout passes (default: the model's own).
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
    /// Step size gamma of the online recalibration (with --calibration online or both).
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
    /// distance of the two forecasts).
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
    #[command(flatten)]
    pub bag: super::BagArgs,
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
    /// Paths drawn per window from the forecast's mixture for the best-of-N keys
    /// (`min_ade`, `min_fde`, `miss_rate`, `brier_min_fde`, `nll_kde`), seeded by the
    /// window; 0 draws none.
    #[arg(long, default_value_t = crate::modes::DEFAULT_SAMPLES)]
    pub samples: usize,
    /// Another source's windows, forecast by each row's model, to tell from the row's
    /// own by each window's variance at 4.8 s (`epistemic_auroc`, `total_auroc`):
    /// `vru`, `scenarios`, `SOURCE:SCENES` (`scenarios:walk_fast,turn_left`), or a CSV
    /// file or folder of the user's tracks.
    #[arg(long, value_name = "SOURCE")]
    pub ood_against: Option<String>,
}

pub use crate::metrics::DEFAULT_ACI_GAMMA;

/// The most worker threads a command takes (as `pedcast bench`).
pub const MAX_THREADS: usize = 256;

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
    /// With `--ood-against`: how well each window's epistemic variance (trace at 4.8 s)
    /// tells the other source's windows (higher) from this row's, as the area under
    /// the ROC curve (0.5: no better than chance); the same for the total variance;
    /// and how many of the other source's windows there were.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub epistemic_auroc: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub total_auroc: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ood_windows: Option<usize>,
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
            epistemic_auroc: None,
            total_auroc: None,
            ood_windows: None,
        }
    }

    fn values(&self) -> [Option<f64>; 25] {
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
            m.nll_mixture,
            m.min_ade,
            m.min_fde,
            m.miss_rate,
            m.brier_min_fde,
            m.nll_kde,
            m.share_aleatoric.map(|s| mean4(&s)),
            m.share_epistemic.map(|s| mean4(&s)),
            m.share_sensing.map(|s| mean4(&s)),
            m.sigma_error_spearman,
            self.epistemic_auroc,
            self.total_auroc,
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
            "nll_mixture",
            "min_ade",
            "min_fde",
            "miss_rate",
            "brier_min_fde",
            "nll_kde",
            "share_aleatoric",
            "share_epistemic",
            "share_sensing",
            "sigma_error_spearman",
            "epistemic_auroc",
            "total_auroc",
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

/// The mean of the four drawn steps' shares (the table's column).
fn mean4(s: &[f64; 4]) -> f64 {
    s.iter().sum::<f64>() / 4.0
}

/// One row's key (pedestrian, first frame), metrics, online coverage and its windows'
/// scores at 4.8 s.
type RowMetrics = ((String, i64), Metrics, Option<[f64; 9]>, Vec<WindowScore>);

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

    /// The rows of a block's windows (the blocks in order).
    fn of(&mut self, windows: &[Window]) -> Vec<usize> {
        windows
            .iter()
            .map(|w| {
                let b = match self.per {
                    Per::Scene => 0,
                    Per::Window => self.keys.len(),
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

/// A group's metrics per row of `per` (raw, and with the offline recalibration when
/// given) and the coverage under online recalibration (when asked for), from one
/// forecast per window, block by block; with each row's pedestrian and first frame.
/// Counts the windows done on `control`.
#[allow(clippy::too_many_arguments)]
fn group_metrics(
    forecaster: &dyn Forecaster,
    g: &Group,
    keep: Option<&std::collections::HashSet<u64>>,
    sensing: &Sensing,
    calibration: Option<&Calibration>,
    online_gamma: Option<f64>,
    options: &EvalOptions,
    threads: usize,
    control: &crate::job::Control,
) -> Vec<RowMetrics> {
    let (per, samples) = (options.per, options.samples);
    /// A row's sums.
    struct Sums {
        raw: MetricsAccumulator,
        calibrated: Option<MetricsAccumulator>,
    }
    let new_sums = || Sums {
        raw: MetricsAccumulator::new().with_samples(samples),
        calibrated: calibration.map(|c| c.accumulator().with_samples(samples)),
    };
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
    for (_, mut windows) in g.blocks() {
        if let Some(keep) = keep {
            windows.retain(|w| keep.contains(&w.noise_seed(0)));
        }
        let bucket_of = buckets.of(&windows);
        while sums.len() < buckets.keys.len() {
            sums.push(new_sums());
        }
        let init = || Part { sums: Default::default(), radii2: Vec::new() };
        let parts = pipeline.fold(&windows, init, |p, i, w, o, f| {
            let s = p.sums.entry(bucket_of[i]).or_insert_with(new_sums);
            let radii2 = add_forecast(&mut s.raw, w, o, f);
            if let (Some(c), Some(acc)) = (calibration, s.calibrated.as_mut()) {
                add_forecast(acc, w, o, &c.apply(o, f.clone()));
            }
            p.radii2.push((online_gamma.is_some() && f.has_uncertainty).then_some(radii2));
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
            let scores = s.raw.scores().to_vec();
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
            (buckets.keys[b].clone(), metrics, online, scores)
        })
        .collect()
}

impl Check for EvalArgs {
    fn problems(&self) -> Result<(), ParamError> {
        if self.model.is_none() {
            if let Some((flag, _)) = self.request().network_settings().into_iter().find(|(_, given)| *given) {
                return Err(ParamError::Invalid(format!(
                    "{flag} has no effect without `model` (a forecasts file's forecasts have no network): \
                     drop it, or give `model`"
                )));
            }
        }
        self.request().problems()?;
        if let Some(g) = self.aci_gamma {
            if !(g > 0.0 && g <= 1.0) {
                return Err(ParamError::Invalid(format!("--aci-gamma must be in (0, 1], got {g}")));
            }
        }
        check_threads(self.threads)?;
        crate::modes::check_samples(self.samples)?;
        if self.aci_gamma.is_some() && !self.calibration().online() {
            return Err(ParamError::Invalid(
                "--aci-gamma has no effect without --calibration online or both: drop it".into(),
            ));
        }
        Ok(())
    }
}

/// `--threads`, when given, is 1 to [`MAX_THREADS`].
pub fn check_threads(threads: Option<usize>) -> Result<(), ParamError> {
    match threads {
        Some(t) if !(1..=MAX_THREADS).contains(&t) => {
            Err(ParamError::Invalid(format!("--threads must be 1 to {MAX_THREADS}, got {t}")))
        }
        _ => Ok(()),
    }
}

impl EvalArgs {
    /// The forecast request of `--model` the flags make (of kf's windows where only
    /// `--forecasts` is given).
    pub fn request(&self) -> ForecastRequest {
        ForecastRequest {
            source: self.source.into(),
            scene: self.scene.clone(),
            csv: self.csv.clone(),
            mcap: self.bag.mcap.clone(),
            topic: self.bag.topic.clone(),
            protocol: self.protocol,
            model_file: self.model_file.clone(),
            members: self.members,
            first_member: self.first_member,
            passes: self.passes,
            no_shrink: self.no_shrink,
            combine: self.combine.into(),
            combine_eta: self.combine_eta,
            r_level: self.r_level,
            sim_r_level: self.sim_r_level,
            seed: self.seed,
            q: self.q,
            // Every window of each scene, from pedcast's own model.
            ..ForecastRequest::new(self.model.unwrap_or(ModelKind::Kf))
        }
    }

    /// The requests to evaluate side by side: `--model`'s, then each `--forecasts`
    /// file's (read now).
    pub fn requests(&self) -> Result<Vec<Checked<ForecastRequest>>, Error> {
        let base = self.request();
        let mut out = Vec::new();
        if self.model.is_some() {
            out.push(base.clone().check()?);
        }
        for path in &self.forecasts {
            out.push(base.of_forecasts(path)?.check()?);
        }
        Ok(out)
    }

    /// The recalibration asked for (`--recalibrate` is `--calibration offline`).
    fn calibration(&self) -> CalibrationArg {
        match (self.recalibrate, self.calibration) {
            (true, CalibrationArg::None) => CalibrationArg::Offline,
            (true, CalibrationArg::Online) => CalibrationArg::Both,
            (_, c) => c,
        }
    }

    /// How the forecasts are scored.
    pub fn options(&self) -> EvalOptions {
        EvalOptions {
            calibration: self.calibration(),
            aci_gamma: self.aci_gamma,
            per: self.per,
            threads: self.threads,
            samples: self.samples,
            ood_against: self.ood_against.clone(),
        }
    }
}

/// How `pedcast eval` scores a request's forecasts.
#[derive(Clone, Debug)]
pub struct EvalOptions {
    pub calibration: CalibrationArg,
    /// The step size of online recalibration (default [`DEFAULT_ACI_GAMMA`]).
    pub aci_gamma: Option<f64>,
    pub per: Per,
    pub threads: Option<usize>,
    /// Paths drawn per window for the best-of-N keys (0: none).
    pub samples: usize,
    /// The other source whose windows the AUROC keys tell from each row's.
    pub ood_against: Option<String>,
}

impl EvalOptions {
    /// Scenes, raw regions, all cores, [`crate::modes::DEFAULT_SAMPLES`] paths.
    pub fn new(calibration: CalibrationArg) -> Self {
        EvalOptions {
            calibration,
            aci_gamma: None,
            per: Per::Scene,
            threads: None,
            samples: crate::modes::DEFAULT_SAMPLES,
            ood_against: None,
        }
    }
}

pub fn eval(dir: &DataDir, args: EvalArgs) -> Result<(), Error> {
    let args = args.check()?;
    let options = args.options();
    let requests = args.requests()?;
    let by_model = eval_rows_side_by_side(dir, &requests, &options)?;
    let mut footer = Vec::new();
    if args.per == Per::Scene {
        for rows in by_model.iter().filter(|rows| rows.len() > 1) {
            footer.push(mean_row(rows));
        }
    }
    let rows: Vec<EvalRow> = by_model.into_iter().flatten().collect();
    print_rows(&rows, &footer, args.format)
}

/// The table's footer row of one model's rows: the means over its scenes.
fn mean_row(rows: &[EvalRow]) -> Vec<String> {
    let level =
        if rows.iter().all(|r| r.r_level == rows[0].r_level) { format!("{}%", rows[0].r_level) } else { "-".into() };
    let mut mean = vec![rows[0].model.clone(), "mean".into(), rows[0].protocol.clone(), level];
    mean.push(rows.iter().map(|r| r.metrics.windows).sum::<usize>().to_string());
    for i in 0..rows[0].values().len() {
        let vals: Option<Vec<f64>> = rows.iter().map(|r| r.values()[i]).collect();
        mean.push(cell(vals.map(|v| v.iter().sum::<f64>() / v.len() as f64), 3));
    }
    mean
}

/// The rows of `pedcast eval`: one per group of test windows (scene), as the JSON has
/// them; what `pedcast report` draws.
pub fn eval_rows(
    dir: &DataDir,
    request: &Checked<ForecastRequest>,
    options: &EvalOptions,
) -> Result<Vec<EvalRow>, Error> {
    let mut by_model = eval_rows_side_by_side(dir, std::slice::from_ref(request), options)?;
    Ok(by_model.pop().unwrap_or_default())
}

/// The rows of each request (of the same windows: they differ in the model alone),
/// evaluated side by side. Where some are forecasts files, each file's matching is
/// reported on stderr on one line, and every request's rows are of the windows that
/// every file has a forecast for.
pub fn eval_rows_side_by_side(
    dir: &DataDir,
    requests: &[Checked<ForecastRequest>],
    options: &EvalOptions,
) -> Result<Vec<Vec<EvalRow>>, Error> {
    let Some(first) = requests.first() else {
        return Ok(Vec::new());
    };
    let args = options;
    let offline = args.calibration.offline();
    let models_dir = dir.root.join("models");
    let threads = crate::job::workers(args.threads);
    let groups = first.groups(dir, offline)?;
    // A user's tracks: the windows at their ends have no whole truth to score.
    for g in groups
        .iter()
        .filter(|g| matches!(g.source, crate::source::Source::Csv { .. } | crate::source::Source::Bag { .. }))
    {
        let partial = g.tracks.iter().map(|t| t.window_count_to_end() - t.window_count()).sum::<usize>();
        if partial > 0 {
            eprintln!(
                "{}: {} windows with a whole 4.8 s truth scored; the {partial} at the ends of tracks (less than \
                 4.8 s recorded after them) left out (`pedcast forecast` forecasts them)",
                g.scene,
                g.full_truth_len()
            );
        }
    }
    let ood = match &args.ood_against {
        Some(against) => first.against(against)?.groups(dir, false)?,
        None => Vec::new(),
    };
    // Each file's lines matched to every group's windows, before anything is evaluated.
    let files: Vec<_> = requests.iter().filter_map(|r| r.forecasts_file().transpose()).collect::<Result<_, _>>()?;
    let mut keep: Vec<Option<std::collections::HashSet<u64>>> = vec![None; groups.len()];
    if !files.is_empty() {
        let windows: usize = groups.iter().map(Group::len).sum();
        let mut matched = vec![0; files.len()];
        for (gi, g) in groups.iter().enumerate() {
            let ids: Vec<u64> = g.blocks().flat_map(|(_, ws)| ws).map(|w| w.noise_seed(0)).collect();
            let per_file: Vec<_> = files.iter().map(|f| f.matched(g.blocks().flat_map(|(_, ws)| ws))).collect();
            for (n, m) in matched.iter_mut().zip(&per_file) {
                *n += m.len();
            }
            keep[gi] = Some(ids.into_iter().filter(|id| per_file.iter().all(|m| m.has(*id))).collect());
        }
        for (f, n) in files.iter().zip(matched) {
            eprintln!("{}", f.summary(n, windows));
        }
        let kept: usize = keep.iter().flatten().map(|k| k.len()).sum();
        if files.len() > 1 || requests.len() > files.len() {
            eprintln!("every row is of the {kept} windows (of {windows}) that each forecasts file has");
        }
    }
    let mut out = Vec::new();
    for request in requests {
        let rows = request_rows(&models_dir, request, &groups, &keep, &ood, args, threads)?;
        out.push(rows);
    }
    Ok(out)
}

/// One request's rows on `groups`, each group's windows those of `keep` where given.
fn request_rows(
    models_dir: &std::path::Path,
    request: &Checked<ForecastRequest>,
    groups: &[Group],
    keep: &[Option<std::collections::HashSet<u64>>],
    ood: &[Group],
    args: &EvalOptions,
    threads: usize,
) -> Result<Vec<EvalRow>, Error> {
    let offline = args.calibration.offline();
    let mut rows = Vec::new();
    for (g, keep) in groups.iter().zip(keep) {
        let sensing = super::sensing_of(request, g)?;
        let estimated = request.r_level == RLevelChoice::Auto;
        let (forecaster, _) = request.forecaster(models_dir, g, &sensing, threads)?;
        // A forecasts file has no forecasts of the models' validation windows.
        let calibration = if offline && !g.val.is_empty() && request.forecasts.is_none() {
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
        let per = group_metrics(
            forecaster.as_ref(),
            g,
            keep.as_ref(),
            &sensing,
            calibration.as_ref(),
            gamma,
            args,
            threads,
            &control,
        );
        bar.finish_and_clear();
        // The other source's windows, by the same forecaster (a file's lines matched
        // to them), their scores at 4.8 s.
        let ood = if ood.is_empty() {
            None
        } else {
            let mut scores = Vec::new();
            for o in ood {
                let of = request.forecasts.is_some().then(|| request.model(models_dir, o)).transpose()?;
                let f = of.as_ref().map_or(forecaster.as_ref(), |(f, _)| f.as_ref());
                for (_, windows) in o.blocks() {
                    let part = Pipeline::new(f, &sensing)
                        .threads(threads)
                        .map(&windows, |w, _, f| WindowScore::of(f, w.future()));
                    scores.extend(part.into_iter().flatten());
                }
            }
            Some(scores)
        };
        for ((ped, start_frame), metrics, online, scores) in per {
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
            if let Some(ood) = &ood {
                let by = |f: fn(&WindowScore) -> f64, s: &[WindowScore]| s.iter().map(f).collect::<Vec<f64>>();
                row.epistemic_auroc = auroc(&by(|s| s.epistemic, &scores), &by(|s| s.epistemic, ood));
                row.total_auroc = auroc(&by(|s| s.total, &scores), &by(|s| s.total, ood));
                row.ood_windows = Some(ood.len());
            }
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
