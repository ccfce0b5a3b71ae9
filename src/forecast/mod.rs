//! The one forecasting pipeline: a window and an R level give a noisy observation
//! (SPEC 2, "at evaluation"), a forecaster turns it into a [`Forecast`] (SPEC 4), and
//! the metrics compare it with the clean future (SPEC 5).
//!
//! The baselines live here too, behind the same [`Forecaster`] trait as the networks:
//! `cv` (constant velocity from the last measured displacement, no uncertainty) and
//! `kf` (the filter's own 12-step prediction, with the filter's covariance as sensing).

pub mod mcap_out;
pub mod record;

use crate::data::{SourceKind, Track, Window, OBS_LEN, PRED_LEN};
use crate::error::{ParamError, Result};
use crate::filter::{fit_q, simulate_measurements, CvFilter, FilterRun, MeasurementNoise, RLevel};
use crate::job::Control;
use crate::modes::Component;
use crate::uncertainty::{minkowski_boundary, outer_ellipse, Cov2};
use rand::SeedableRng;
use std::fmt;
use std::str::FromStr;

/// The forecast of one future step: mean (m) and the covariances of SPEC 4 (m^2).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StepForecast {
    pub mean: [f64; 2],
    pub aleatoric: Cov2,
    pub epistemic: Cov2,
    /// `aleatoric + epistemic`.
    pub predictive: Cov2,
    pub sensing: Cov2,
}

impl StepForecast {
    /// A single Gaussian forecast: all predictive uncertainty is aleatoric.
    pub fn gaussian(mean: [f64; 2], predictive: Cov2, sensing: Cov2) -> Self {
        StepForecast { mean, aleatoric: predictive, epistemic: Cov2::ZERO, predictive, sensing }
    }

    /// A point forecast without uncertainty.
    pub fn point(mean: [f64; 2]) -> Self {
        StepForecast::gaussian(mean, Cov2::ZERO, Cov2::ZERO)
    }

    /// The tight outer ellipse of the total region (for NLL-like uses and widths).
    pub fn total_outer(&self) -> Cov2 {
        outer_ellipse(self.sensing, self.predictive)
    }

    /// The exact total boundary as a closed polyline of `n` normals (m).
    pub fn total_boundary(&self, n: usize) -> Vec<[f64; 2]> {
        minkowski_boundary(self.sensing, self.predictive, self.mean, n)
    }

    /// One kind's 1-sigma size: the major semi-axis of its ellipse (the total's outer
    /// ellipse), m; 0 for a kind the forecast has none of.
    pub fn region_sigma(&self, region: Region) -> f64 {
        let c = self.region_cov(region);
        // The larger eigenvalue, at least the larger diagonal entry's (a matrix of
        // entries near 1e-8 m^2 must not round to none).
        c.axes().var_major.max(c.xx.max(c.yy)).max(0.0).sqrt()
    }

    /// One kind's covariance (the total's outer ellipse); zero where the forecast has
    /// none of that kind (the filter's epistemic part).
    pub fn region_cov(&self, region: Region) -> Cov2 {
        match region {
            Region::Aleatoric => self.aleatoric,
            Region::Epistemic => self.epistemic,
            Region::Sensing => self.sensing,
            Region::Total => self.total_outer(),
        }
    }

    /// Whether the total region is within 10 % of the aleatoric one in size (sensing
    /// and epistemic add almost nothing): the displays then draw it dashed, so that the
    /// two read apart.
    pub fn total_on_aleatoric(&self) -> bool {
        let (a, t) = (self.region_sigma(Region::Aleatoric), self.region_sigma(Region::Total));
        a > 0.0 && t < 1.1 * a
    }

    /// The 1-sigma boundary of one kind of region as a closed polyline of about `n`
    /// points (m): an ellipse, or the exact Minkowski boundary for the total.
    pub fn region_boundary(&self, region: Region, n: usize) -> Vec<[f64; 2]> {
        match region {
            Region::Aleatoric => self.aleatoric.ellipse_polyline(self.mean, 1.0, n),
            Region::Epistemic => self.epistemic.ellipse_polyline(self.mean, 1.0, n),
            Region::Sensing => self.sensing.ellipse_polyline(self.mean, 1.0, n),
            Region::Total => self.total_boundary(n),
        }
    }
}

/// The kinds of uncertainty region drawn per future step (SPEC 4 and 6).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Region {
    Aleatoric,
    Epistemic,
    Sensing,
    Total,
}

impl Region {
    pub const ALL: [Region; 4] = [Region::Aleatoric, Region::Epistemic, Region::Sensing, Region::Total];

    pub fn name(self) -> &'static str {
        match self {
            Region::Aleatoric => "aleatoric",
            Region::Epistemic => "epistemic",
            Region::Sensing => "sensing",
            Region::Total => "total",
        }
    }
}

/// The future steps (0-based) whose regions are drawn by default in the terminal app
/// and in recordings: 1.2, 2.4, 3.6 and 4.8 s ahead, so that the regions read as rings
/// that grow with the horizon.
pub const DRAWN_STEPS: [usize; 4] = [2, 5, 8, 11];

/// The steps to draw: [`DRAWN_STEPS`], or all 12 with `all`.
pub fn drawn_steps(all: bool) -> Vec<usize> {
    if all {
        (0..crate::data::PRED_LEN).collect()
    } else {
        DRAWN_STEPS.to_vec()
    }
}

/// A forecast of the 12 future steps of one window (serde: sent between processes as it
/// is, every field kept).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Forecast {
    pub steps: Vec<StepForecast>,
    /// False for point forecasters: their covariances are meaningless zeros.
    pub has_uncertainty: bool,
    /// An ensemble's members one by one, step by step: each network's own mean and
    /// predictive covariance, as the networks gave them (before any recalibration or
    /// weighting). Empty for every other forecaster, MC dropout included. What the
    /// paper's form of the NLL averages over ([`crate::metrics::Metrics::nll_paper`]).
    pub members: Vec<Vec<MemberStep>>,
    /// The predictive distribution as a mixture of paths: every member's (or dropout
    /// pass's) modes pooled, each with its weight over the whole forecast (a mode's
    /// weight over M), as the networks gave them (before any recalibration or
    /// weighting with the filter). Empty where the moment Gaussian is the whole
    /// distribution (the filter, a combination with it); see [`Forecast::mixture`].
    pub components: Vec<Component>,
    /// Modes per member (K): 1 for a network of one mode and for the baselines. Where K
    /// is 1 the regions and calibration use the moment Gaussian (each member's own
    /// distribution is one Gaussian); above 1 they use the mixture's highest-density
    /// regions ([`crate::modes`]).
    pub modes: usize,
    /// MC dropout's B where its components are B passes' copies of the same K modes
    /// (pass-major: mode k of every pass is the same head's output); 0 for every other
    /// forecaster, ensembles (whose members' modes are each their own) and forecasts
    /// files included. What [`Forecast::shown_components`] merges by.
    #[serde(default)]
    pub passes: usize,
    /// Paths given with the forecast (`[N][12]`, m): a forecasts file's `samples`
    /// ([`crate::imported`]). Where there are some, the best-of-N keys score these as
    /// given instead of drawing paths from the mixture.
    pub samples: Vec<Vec<[f64; 2]>>,
}

/// One ensemble member's forecast of one step: its mean (m) and predictive covariance (m^2).
pub type MemberStep = ([f64; 2], Cov2);

impl Forecast {
    /// A forecast of these steps, with no member or component kept.
    pub fn new(steps: Vec<StepForecast>, has_uncertainty: bool) -> Self {
        Forecast {
            steps,
            has_uncertainty,
            members: Vec::new(),
            components: Vec::new(),
            modes: 1,
            passes: 0,
            samples: Vec::new(),
        }
    }

    /// The forecast's predictive distribution as a mixture of paths: its components,
    /// or the moment Gaussian of each step as one component where it kept none; empty
    /// for a forecaster without uncertainty.
    pub fn mixture(&self) -> std::borrow::Cow<'_, [Component]> {
        if !self.components.is_empty() {
            std::borrow::Cow::Borrowed(&self.components)
        } else if self.has_uncertainty {
            let steps = self.steps.iter().map(|s| (s.mean, s.predictive)).collect();
            std::borrow::Cow::Owned(vec![Component { weight: 1.0, steps }])
        } else {
            std::borrow::Cow::Owned(Vec::new())
        }
    }

    /// The components the displays draw modes from (the app, recordings): the
    /// mixture's own ([`Forecast::mixture`]), except for MC dropout of several modes, whose B passes each give
    /// a copy of the same K modes (one network: mode k of every pass is the same head's
    /// output) and whose heaviest components would be copies of one mode. There each
    /// mode's copies are merged into one component: their summed weight, their
    /// weighted mean and the covariance about it (the passes' spread included). The
    /// distribution-level metrics (HDR levels, `nll_mixture`, the sampled paths) read
    /// [`Forecast::mixture`]; the mode-level ones (`min_ade_modes`, `brier_min_fde`)
    /// read this, so that a mode is the network's mode and its weight the network's
    /// confidence in it.
    pub fn shown_components(&self) -> std::borrow::Cow<'_, [Component]> {
        let (k, n) = (self.modes, self.components.len());
        if self.passes < 2 || k < 2 || n != self.passes * k {
            return self.mixture();
        }
        let merged = (0..k)
            .map(|mode| {
                let copies: Vec<&Component> = self.components.iter().skip(mode).step_by(k).collect();
                crate::modes::merge_components(&copies)
            })
            .collect();
        std::borrow::Cow::Owned(merged)
    }

    /// Whether the regions and calibration use the mixture's highest-density regions
    /// (a network of more than one mode) rather than the moment Gaussian.
    pub fn is_multimodal(&self) -> bool {
        self.modes > 1 && !self.components.is_empty()
    }

    /// Per step, the squared Mahalanobis radius of the truth under the predictive
    /// covariance (what calibration and recalibration count). For a multimodal
    /// forecast, the radius of the chi-square(2) region of the same mass as the truth's
    /// highest-density level ([`crate::modes::hdr_level`], drawn with seeds from the
    /// window's identity `id`): `-2 ln(1 - u)`, so that every level reads the same way.
    pub fn radii2(&self, future: &[[f64; 2]], id: u64) -> Vec<f64> {
        if self.is_multimodal() {
            return (0..self.steps.len().min(future.len()))
                .map(|k| crate::modes::level_radius2(crate::modes::hdr_level(&self.components, k, future[k], id)))
                .collect();
        }
        self.steps
            .iter()
            .zip(future)
            .map(|(s, t)| s.predictive.mahalanobis2([t[0] - s.mean[0], t[1] - s.mean[1]]))
            .collect()
    }

    /// Scales step `k`'s predictive distribution about its mean by `c` in variance
    /// (a recalibration): the moment covariances by `c`, and each component's mean
    /// offset by `sqrt c` and its covariance by `c`, the same map of the plane.
    pub fn scale_step(&mut self, k: usize, c: f64) {
        let s = &mut self.steps[k];
        s.aleatoric = s.aleatoric.scale(c);
        s.epistemic = s.epistemic.scale(c);
        s.predictive = s.predictive.scale(c);
        let (mean, root) = (s.mean, c.sqrt());
        for comp in &mut self.components {
            let (m, cov) = &mut comp.steps[k];
            *m = [mean[0] + root * (m[0] - mean[0]), mean[1] + root * (m[1] - mean[1])];
            *cov = cov.scale(c);
        }
    }
}

/// What a forecaster sees of a window: the measured observed positions and the
/// filter's run over them.
#[derive(Clone, Debug)]
pub struct Observation {
    /// The 8 measured positions (m): clean plus simulated noise, or as recorded.
    pub measured: Vec<[f64; 2]>,
    pub filter: CvFilter,
    /// The filter over the 8 measured samples.
    pub run: FilterRun,
    pub r_level: RLevel,
    /// The window's identity as a hash (seeds per-window randomness such as MC-dropout
    /// masks, so that a window's forecast does not depend on its batch).
    pub id: u64,
}

impl Observation {
    /// The filter's covariance at each of the next `n` steps had they been measured
    /// (from its state at the last observed sample): the sensing reference.
    pub fn future_sensing_cov(&self, n: usize) -> Vec<Cov2> {
        let last = self.run.posterior[self.run.posterior.len() - 1];
        self.filter.future_sensing_cov(&last, n)
    }

    /// The filter's consistency over the observed samples: the mean normalised
    /// innovation squared per axis, `|nu_k|^2 / (2 S_k)` over samples 2.. (sample 1's
    /// innovation is dominated by the velocity prior). About 1 when the measurements
    /// are as noisy as the filter is told, well below 1 when they are cleaner (a
    /// better sensor than the told R level, or tracks already smoothed).
    pub fn nis(&self) -> f64 {
        let all = crate::filter::normalised_innovations(&self.filter, &self.run, &self.measured);
        let terms = all.get(2..).unwrap_or(&[]);
        if terms.is_empty() {
            1.0
        } else {
            terms.iter().sum::<f64>() / terms.len() as f64
        }
    }
}

/// A forecaster: anything that turns an observation into a forecast.
pub trait Forecaster: Send + Sync {
    /// The model's name in tables (`cv`, `kf`, `ensemble`, ...).
    fn name(&self) -> &str;
    fn forecast(&self, obs: &Observation) -> Forecast;
    /// Forecasts many observations at once (networks batch them); by default one by one.
    fn forecast_batch(&self, obs: &[Observation]) -> Vec<Forecast> {
        obs.iter().map(|o| self.forecast(o)).collect()
    }
}

/// Constant velocity from the last measured displacement; no uncertainty.
#[derive(Clone, Copy, Debug, Default)]
pub struct ConstantVelocity;

impl Forecaster for ConstantVelocity {
    fn name(&self) -> &str {
        "cv"
    }

    fn forecast(&self, obs: &Observation) -> Forecast {
        let n = obs.measured.len();
        let last = obs.measured[n - 1];
        let prev = if n >= 2 { obs.measured[n - 2] } else { last };
        let v = [last[0] - prev[0], last[1] - prev[1]];
        let steps = (1..=PRED_LEN)
            .map(|k| StepForecast::point([last[0] + k as f64 * v[0], last[1] + k as f64 * v[1]]))
            .collect();
        Forecast::new(steps, false)
    }
}

/// The Kalman filter's own 12-step prediction and covariance; sensing is the
/// covariance the filter would reach if the future were measured.
#[derive(Clone, Copy, Debug, Default)]
pub struct KalmanBaseline;

impl Forecaster for KalmanBaseline {
    fn name(&self) -> &str {
        "kf"
    }

    fn forecast(&self, obs: &Observation) -> Forecast {
        let last = obs.run.posterior[obs.run.posterior.len() - 1];
        let predicted = obs.filter.predict_n(&last, PRED_LEN);
        let sensing = obs.future_sensing_cov(PRED_LEN);
        let steps = predicted
            .iter()
            .zip(sensing)
            .map(|(s, sens)| StepForecast::gaussian(s.position(), s.position_cov(), sens))
            .collect();
        Forecast::new(steps, true)
    }
}

/// The models that `pedcast eval` knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelKind {
    Cv,
    Kf,
    /// A deep ensemble (a trained model, found by scene: see `model::store`).
    Ensemble,
    /// An MC-dropout network (a trained model).
    Dropout,
}

impl ModelKind {
    /// Every model, in the order the app steps through them and the report draws them.
    pub const ALL: [ModelKind; 4] = [ModelKind::Ensemble, ModelKind::Dropout, ModelKind::Kf, ModelKind::Cv];

    /// The baselines, which need no trained model; `None` for the networks.
    pub fn baseline(self) -> Option<Box<dyn Forecaster>> {
        match self {
            ModelKind::Cv => Some(Box::new(ConstantVelocity)),
            ModelKind::Kf => Some(Box::new(KalmanBaseline)),
            ModelKind::Ensemble | ModelKind::Dropout => None,
        }
    }
}

impl FromStr for ModelKind {
    type Err = ParamError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "cv" => Ok(ModelKind::Cv),
            "kf" => Ok(ModelKind::Kf),
            "ensemble" => Ok(ModelKind::Ensemble),
            "dropout" => Ok(ModelKind::Dropout),
            other => {
                Err(ParamError::Unknown { what: "model", value: other.into(), expected: "ensemble, dropout, kf, cv" })
            }
        }
    }
}

impl fmt::Display for ModelKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ModelKind::Cv => "cv",
            ModelKind::Kf => "kf",
            ModelKind::Ensemble => "ensemble",
            ModelKind::Dropout => "dropout",
        })
    }
}

/// R level at which `q` is fitted: the training tracks get simulated noise at 5 %
/// (sigma_R = 0.15 m), which dominates the annotation noise of ETH/UCY.
pub const Q_FIT_R_PERCENT: f64 = 5.0;
/// `q` (m^2/s^3) for sources outside ETH/UCY when no ETH/UCY data is on disk: the
/// maximum-likelihood value on all eight ETH/UCY recordings, as printed by
/// `pedcast fit-q --scene all-recordings` (0.03612); a test checks it against a fresh fit.
pub const DEFAULT_Q: f64 = 0.0361;

/// Seed of the noise used for the q fit.
pub const Q_FIT_SEED: u64 = 1;

/// Fits the filter's `q` (m^2/s^3) by maximum likelihood on training tracks: every run
/// of consecutive samples, with simulated noise at [`Q_FIT_R_PERCENT`].
pub fn fit_q_on_tracks(tracks: &[Track]) -> Result<f64, ParamError> {
    let r = RLevel::from_percent(Q_FIT_R_PERCENT)?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(Q_FIT_SEED);
    let runs: Vec<Vec<[f64; 2]>> = tracks
        .iter()
        .flat_map(|t| t.contiguous_runs().into_iter().map(move |r| &t.xy[r]))
        .filter(|xy| xy.len() >= 2)
        .map(|xy| simulate_measurements(xy, r.simulated_sigma_m(), &mut rng))
        .collect();
    fit_q(&runs, r.sigma_r_m())
}

/// At most this many windows (evenly spaced) feed the sensor-noise estimate.
pub const NOISE_FIT_WINDOWS: usize = 3000;

/// The indices of the windows, of `n`, that feed the sensor-noise estimate: evenly
/// spaced, at most about [`NOISE_FIT_WINDOWS`].
pub fn noise_fit_sample(n: usize) -> std::iter::StepBy<std::ops::Range<usize>> {
    (0..n).step_by((n / NOISE_FIT_WINDOWS).max(1))
}

/// Estimates the sensor noise and q (SPEC 7, `--r-level auto`) from the observed
/// samples of windows as `sensing` measures them (as recorded for real tracks; with
/// its simulated noise otherwise): never from the future samples.
pub fn estimate_noise(windows: &[Window], sensing: &Sensing) -> Result<crate::filter::NoiseEstimate, ParamError> {
    let tracks: Vec<Vec<[f64; 2]>> = noise_fit_sample(windows.len())
        .map(|i| {
            let mut z = sensing.measure(&windows[i]);
            z.truncate(OBS_LEN);
            z
        })
        .collect();
    crate::filter::fit_noise(&tracks)
}

/// How test windows are measured: the filter's `q`, the R level it is told, the base
/// seed of the simulated noise (one draw per window, the same for every model), and
/// how the simulated noise relates to the told level (by default white noise at it).
#[derive(Clone, Copy, Debug)]
pub struct Sensing {
    pub q: f64,
    pub r_level: RLevel,
    pub noise_seed: u64,
    /// The kind of simulated noise, relative to `sim_level`.
    pub noise: MeasurementNoise,
    /// The level of the simulated noise (`None`: the told `r_level`).
    pub sim_level: Option<RLevel>,
}

/// Default base seed of the evaluation noise.
pub const DEFAULT_NOISE_SEED: u64 = 42;

impl Sensing {
    pub fn new(q: f64, r_level: RLevel, noise_seed: u64) -> Result<Self, ParamError> {
        CvFilter::for_r_level(q, r_level)?;
        Ok(Sensing { q, r_level, noise_seed, noise: MeasurementNoise::Matched, sim_level: None })
    }

    /// The same sensing with another kind of simulated noise.
    pub fn with_noise(self, noise: MeasurementNoise) -> Self {
        Sensing { noise, ..self }
    }

    /// The same sensing with the simulated noise at `level` while the filter is told
    /// `r_level` (a mismatched sensor).
    pub fn with_sim_level(self, level: RLevel) -> Self {
        Sensing { sim_level: Some(level), ..self }
    }

    pub fn filter(&self) -> CvFilter {
        CvFilter::for_r_level(self.q, self.r_level).expect("checked in Sensing::new")
    }

    /// All 20 samples as measured: clean plus seeded noise for simulated sources; as
    /// recorded for real-world and user tracks (their sensor noise is in the data).
    pub fn measure(&self, window: &Window) -> Vec<[f64; 2]> {
        match window.source {
            SourceKind::Vru | SourceKind::UserCsv | SourceKind::UserBag => window.xy.to_vec(),
            SourceKind::EthUcy | SourceKind::Scenario => {
                let mut rng = rand::rngs::StdRng::seed_from_u64(window.noise_seed(self.noise_seed));
                let level = self.sim_level.unwrap_or(self.r_level);
                self.noise.measure(&window.xy, level.simulated_sigma_m(), &mut rng)
            }
        }
    }

    /// The observation of a window: its first 8 measured samples and the filter
    /// over them.
    pub fn observe(&self, window: &Window) -> Observation {
        let mut measured = self.measure(window);
        measured.truncate(OBS_LEN);
        self.observation(measured, window.noise_seed(0))
    }

    /// The observation of 8 measured positions with identity `id`: the filter over them.
    pub fn observation(&self, measured: Vec<[f64; 2]>, id: u64) -> Observation {
        let filter = self.filter();
        let run = filter.run(&measured);
        Observation { measured, filter, run, r_level: self.r_level, id }
    }
}

/// Windows observed and forecast together by default.
pub const BATCH: usize = 256;

/// The one forecasting pipeline: windows are observed (`sensing`), batched, forecast
/// (`forecaster`) and handed on with their observation and forecast, to metrics
/// (`Pipeline::evaluate`, in [`crate::metrics`]), to a recording ([`Pipeline::for_each`], in window order)
/// or to any fold. `pedcast eval`, `pedcast log`, recalibration, training's
/// validation and the terminal app (its canvas, its summary, its recordings) all
/// forecast through it. With a [`Control`] it counts the windows done after each batch
/// and stops between batches when cancelled.
#[derive(Clone, Copy)]
pub struct Pipeline<'a> {
    forecaster: &'a dyn Forecaster,
    sensing: &'a Sensing,
    threads: usize,
    batch: usize,
    control: Option<&'a Control>,
}

impl<'a> Pipeline<'a> {
    /// On the caller's thread, in batches of [`BATCH`].
    pub fn new(forecaster: &'a dyn Forecaster, sensing: &'a Sensing) -> Self {
        Pipeline { forecaster, sensing, threads: 1, batch: BATCH, control: None }
    }

    /// On up to `threads` threads, one contiguous chunk of windows each.
    pub fn threads(self, threads: usize) -> Self {
        Pipeline { threads: threads.clamp(1, 64), ..self }
    }

    /// `batch` windows forecast together.
    pub fn batch(self, batch: usize) -> Self {
        Pipeline { batch: batch.max(1), ..self }
    }

    /// Counts the windows done on `control` and stops when it is cancelled.
    pub fn control(self, control: &'a Control) -> Self {
        Pipeline { control: Some(control), ..self }
    }

    fn cancelled(&self) -> bool {
        self.control.is_some_and(Control::is_cancelled)
    }

    fn observe_and_forecast(&self, batch: &[Window]) -> (Vec<Observation>, Vec<Forecast>) {
        let obs: Vec<Observation> = batch.iter().map(|w| self.sensing.observe(w)).collect();
        let forecasts = self.forecaster.forecast_batch(&obs);
        (obs, forecasts)
    }

    /// One window's observation and forecast.
    pub fn one(&self, window: &Window) -> (Observation, Forecast) {
        let obs = self.sensing.observe(window);
        let f = self.forecaster.forecast(&obs);
        (obs, f)
    }

    /// Folds each (index, window, observation, forecast) into a state made by `init`,
    /// one state per thread's chunk; the states come in window order. When cancelled,
    /// the states hold the batches done before.
    pub fn fold<A: Send>(
        &self,
        windows: &[Window],
        init: impl Fn() -> A + Sync,
        step: impl Fn(&mut A, usize, &Window, &Observation, &Forecast) + Sync,
    ) -> Vec<A> {
        let chunk = windows.len().div_ceil(self.threads).max(1);
        let (init, step) = (&init, &step);
        let run = move |ci: usize, part: &[Window]| {
            let mut state = init();
            for (bi, batch) in part.chunks(self.batch).enumerate() {
                if self.cancelled() {
                    break;
                }
                let (obs, forecasts) = self.observe_and_forecast(batch);
                let first = ci * chunk + bi * self.batch;
                for (j, ((f, w), o)) in forecasts.iter().zip(batch).zip(&obs).enumerate() {
                    step(&mut state, first + j, w, o, f);
                }
                if let Some(c) = self.control {
                    c.add_done(batch.len());
                }
            }
            state
        };
        if windows.len() <= chunk {
            // One chunk: on the caller's thread (a stream's frame, a small batch), with
            // no thread to start.
            return vec![run(0, windows)];
        }
        std::thread::scope(|s| {
            let handles: Vec<_> =
                windows.chunks(chunk).enumerate().map(|(ci, part)| s.spawn(move || run(ci, part))).collect();
            handles.into_iter().map(|h| h.join().expect("forecast thread panicked")).collect()
        })
    }

    /// Maps each (window, observation, forecast) through `per`, in window order.
    pub fn map<T: Send>(
        &self,
        windows: &[Window],
        per: impl Fn(&Window, &Observation, &Forecast) -> T + Sync,
    ) -> Vec<T> {
        self.fold(windows, Vec::new, |out, _, w, o, f| out.push(per(w, o, f))).into_iter().flatten().collect()
    }

    /// Hands each (index, window, observation, forecast) to `step` in window order on
    /// the caller's thread, batch by batch (a recording writes as it goes; the
    /// forecaster may still use many threads within a batch). Stops at `step`'s first
    /// error, or between batches when cancelled; returns the windows done.
    pub fn for_each<E>(
        &self,
        windows: &[Window],
        mut step: impl FnMut(usize, &Window, &Observation, &Forecast) -> Result<(), E>,
    ) -> Result<usize, E> {
        self.for_each_prepared(windows, |_, _, _| (), |i, w, o, f, ()| step(i, w, o, f))
    }

    /// [`Pipeline::for_each`] with `prepare` run first on each window of a batch, on up
    /// to `threads` threads (a contiguous part of the batch each), its result handed to
    /// `step` with the window: the work that depends on the window alone (a recording's
    /// per-window metrics, whose highest-density levels cost most) spread over the
    /// cores, while `step` still writes in window order on the caller's thread.
    pub fn for_each_prepared<P: Send, E>(
        &self,
        windows: &[Window],
        prepare: impl Fn(&Window, &Observation, &Forecast) -> P + Sync,
        mut step: impl FnMut(usize, &Window, &Observation, &Forecast, P) -> Result<(), E>,
    ) -> Result<usize, E> {
        let mut done = 0;
        for batch in windows.chunks(self.batch) {
            if self.cancelled() {
                break;
            }
            let (obs, forecasts) = self.observe_and_forecast(batch);
            let prepared = self.prepare_batch(batch, &obs, &forecasts, &prepare);
            for (((w, o), f), p) in batch.iter().zip(&obs).zip(&forecasts).zip(prepared) {
                step(done, w, o, f, p)?;
                done += 1;
            }
            if let Some(c) = self.control {
                c.add_done(batch.len());
            }
        }
        Ok(done)
    }

    /// `prepare` of each window of a batch, in order, on up to `threads` threads.
    fn prepare_batch<P: Send>(
        &self,
        batch: &[Window],
        obs: &[Observation],
        forecasts: &[Forecast],
        prepare: &(impl Fn(&Window, &Observation, &Forecast) -> P + Sync),
    ) -> Vec<P> {
        let part = batch.len().div_ceil(self.threads).max(1);
        let run = move |start: usize| {
            let end = (start + part).min(batch.len());
            (start..end).map(|i| prepare(&batch[i], &obs[i], &forecasts[i])).collect::<Vec<P>>()
        };
        if batch.len() <= part {
            return run(0);
        }
        std::thread::scope(|s| {
            let handles: Vec<_> = (0..batch.len()).step_by(part).map(|start| s.spawn(move || run(start))).collect();
            handles.into_iter().flat_map(|h| h.join().expect("prepare thread panicked")).collect()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Track;

    /// MC dropout's passes repeat its modes: the displays get one component per mode,
    /// the moments of its copies; an ensemble's members keep theirs.
    #[test]
    fn the_shown_modes_of_dropout_merge_each_mode_s_copies() {
        let comp = |w: f64, x: f64, v: f64| Component { weight: w, steps: vec![([x, 0.0], Cov2::isotropic(v.sqrt()))] };
        // Two passes of two modes: pass-major, mode 0 at x = 0 and 2, mode 1 at x = 10.
        let mut f = Forecast::new(vec![], true);
        (f.modes, f.passes) = (2, 2);
        f.components = vec![comp(0.3, 0.0, 1.0), comp(0.2, 10.0, 1.0), comp(0.1, 2.0, 3.0), comp(0.4, 10.0, 1.0)];
        let shown = f.shown_components();
        assert_eq!(shown.len(), 2);
        assert!((shown[0].weight - 0.4).abs() < 1e-12 && (shown[1].weight - 0.6).abs() < 1e-12);
        // Mode 0: mean 0.75 * 0 + 0.25 * 2 = 0.5; variance along x 0.75 * 1 + 0.25 * 3 plus
        // the spread 0.75 * 0.25 + 0.25 * 2.25 = 0.75; along y 1.5.
        let (mean, cov) = shown[0].steps[0];
        assert!((mean[0] - 0.5).abs() < 1e-12 && mean[1].abs() < 1e-12);
        assert!((cov.xx - 2.25).abs() < 1e-12 && (cov.yy - 1.5).abs() < 1e-12 && cov.xy.abs() < 1e-12);
        // An ensemble, or a forecasts file (whose passes are not known), shows its
        // components as they are.
        f.passes = 0;
        assert_eq!(f.shown_components().len(), 4);
    }

    fn line_window() -> Window {
        let t = Track {
            source: SourceKind::Scenario,
            scene: "line".into(),
            file: "line".into(),
            ped_id: "1".into(),
            frames: (0..20).map(|k| k * 10).collect(),
            xy: (0..20).map(|k| [0.5 * k as f64, 0.2 * k as f64]).collect(),
        };
        let w = t.windows().next().unwrap();
        w
    }

    #[test]
    fn the_pipeline_is_the_same_on_any_threads_and_batches_and_stops_when_cancelled() {
        let windows = crate::data::windows_of(&crate::data::scenarios::all_tracks(3));
        let s = Sensing::new(0.05, RLevel::from_percent(5.0).unwrap(), 1).unwrap();
        let one = Pipeline::new(&KalmanBaseline, &s).evaluate(&windows).finish();
        let many = Pipeline::new(&KalmanBaseline, &s).threads(3).batch(7).evaluate(&windows).finish();
        // The same forecasts; the sums differ only in their order.
        assert_eq!((one.windows, many.windows), (windows.len(), windows.len()));
        assert!((one.ade - many.ade).abs() < 1e-12 && (one.nll.unwrap() - many.nll.unwrap()).abs() < 1e-12);
        // fold hands over each window's own index; for_each keeps window order.
        let idx = Pipeline::new(&KalmanBaseline, &s)
            .threads(4)
            .batch(5)
            .fold(&windows, Vec::new, |v, i, w, _, _| v.push((i, w.id())));
        let flat: Vec<(usize, String)> = idx.into_iter().flatten().collect();
        assert!(flat.iter().enumerate().all(|(k, (i, id))| k == *i && *id == windows[k].id()));
        let control = Control::default();
        let mut seen = Vec::new();
        let done = Pipeline::new(&KalmanBaseline, &s)
            .batch(10)
            .control(&control)
            .for_each(&windows, |i, _, _, _| {
                seen.push(i);
                if i == 14 {
                    control.cancel();
                }
                Ok::<(), ()>(())
            })
            .unwrap();
        // Cancelled in the second batch: it finishes, the third never starts.
        assert_eq!((done, control.done()), (20, 20));
        assert_eq!(seen, (0..20).collect::<Vec<_>>());
        // Prepared on three threads per batch of 7 (parts of 3, 3 and 1), each window's
        // own result comes to `step` with it, in window order.
        let mut got = Vec::new();
        let done = Pipeline::new(&KalmanBaseline, &s)
            .threads(3)
            .batch(7)
            .for_each_prepared(
                &windows,
                |w, _, f| (w.id(), f.steps[11].mean),
                |i, w, _, f, (id, end)| {
                    assert!(id == w.id() && end == f.steps[11].mean, "window {i}");
                    got.push(i);
                    Ok::<(), ()>(())
                },
            )
            .unwrap();
        assert_eq!((done, got), (windows.len(), (0..windows.len()).collect::<Vec<_>>()));
    }

    #[test]
    fn cv_on_a_clean_line_is_exact() {
        let s = Sensing::new(0.5, RLevel::from_percent(0.0).unwrap(), 1).unwrap();
        let w = line_window();
        let f = ConstantVelocity.forecast(&s.observe(&w));
        for (step, truth) in f.steps.iter().zip(w.future()) {
            assert!((step.mean[0] - truth[0]).abs() < 1e-12 && (step.mean[1] - truth[1]).abs() < 1e-12);
        }
    }

    #[test]
    fn kf_covariance_grows_and_sensing_is_the_filter_s() {
        let s = Sensing::new(0.5, RLevel::from_percent(5.0).unwrap(), 1).unwrap();
        let w = line_window();
        let obs = s.observe(&w);
        let f = KalmanBaseline.forecast(&obs);
        for k in 1..PRED_LEN {
            assert!(f.steps[k].predictive.xx > f.steps[k - 1].predictive.xx);
        }
        // The sensing covariance equals that of the filter run over the full window.
        let full = s.filter().run(&s.measure(&w));
        for (k, step) in f.steps.iter().enumerate() {
            assert!((step.sensing.xx - full.posterior[OBS_LEN + k].position_cov().xx).abs() < 1e-15);
        }
    }
}
