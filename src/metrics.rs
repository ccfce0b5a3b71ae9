//! Forecast metrics (SPEC 5), in metres, accumulated over windows: ADE, FDE, PICP of
//! the predictive ellipse and of the total region at 1 sigma, MPIW, NLL, the
//! calibration curve at nominal levels 0.1 ... 0.9 and its mean absolute error (MACE).
//!
//! A calibrated 2-D Gaussian puts 39.3 % (`1 - e^-1/2`) of its mass inside its 1-sigma
//! ellipse: a PICP near 1 at 1 sigma means over-wide regions, not better ones.

use crate::data::{Window, PRED_LEN};
use crate::forecast::{Forecast, Observation, Pipeline};
use crate::modes::{
    hdr_level_total, mixture_nll, sample_paths, score_paths, PathScores, MISS_DISTANCE_M, ONE_SIGMA_MASS,
};
use crate::uncertainty::{minkowski_contains, Cov2};
use serde::{Deserialize, Serialize};

/// Nominal levels of the calibration curve.
pub const CALIBRATION_LEVELS: [f64; 9] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9];

/// Squared Mahalanobis radius of the chi-square(2) region of mass `level`.
pub fn chi2_2_radius2(level: f64) -> f64 {
    -2.0 * (1.0 - level).ln()
}

/// The squared Mahalanobis radius of the region adaptive conformal inference draws at
/// miscoverage `alpha`: the whole plane at or below 0, the empty region (-1: no truth
/// is inside it) at or above 1, else the chi-square(2) region of mass `1 - alpha`.
pub fn aci_radius2(alpha: f64) -> f64 {
    if alpha <= 0.0 {
        f64::INFINITY
    } else if alpha >= 1.0 {
        -1.0
    } else {
        chi2_2_radius2(1.0 - alpha)
    }
}

/// One update of adaptive conformal inference as a truth arrives: the miscoverage
/// `alpha` drawn at moves by `gamma (target - err)`, `err` 1 where the drawn region
/// missed the truth. Not clipped to [0, 1]: bursts of updates (a crowd's forecasts
/// share their frames) would lose what they overshoot by, and the long-run guarantee
/// needs it kept. The stream and [`online_coverage`] both step by it.
pub fn aci_step(alpha: f64, gamma: f64, target: f64, covered: bool) -> f64 {
    alpha + gamma * (target - if covered { 0.0 } else { 1.0 })
}

/// The default step size gamma of online recalibration (adaptive conformal inference),
/// in SPEC's range of 0.005 to 0.05. ACI's long-run gap to the nominal coverage shrinks
/// as `1 / (gamma T)` over a stream of `T` forecasts: 0.02 left MC dropout's VRU
/// `moving` stream (85 windows) at MACE 0.108, 0.03 brings every VRU stream under 0.1
/// (docs/evaluation.md shows 0.02, 0.03 and 0.05 side by side). A larger gamma makes
/// the regions' size follow the recent misses more closely, so it moves more.
pub const DEFAULT_ACI_GAMMA: f64 = 0.03;

/// The metrics of a set of forecasts. Uncertainty metrics are `None` for a forecaster
/// without uncertainty (constant velocity).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Metrics {
    pub windows: usize,
    pub ade: f64,
    pub fde: f64,
    /// Mean squared position error (m^2), the "MSE" of the paper's Table II.
    pub mse: f64,
    pub picp_pred: Option<f64>,
    pub picp_total: Option<f64>,
    pub mpiw_x: Option<f64>,
    pub mpiw_y: Option<f64>,
    pub mpiw: Option<f64>,
    pub nll: Option<f64>,
    /// The paper's form of the NLL (its training loss, Table II): per point,
    /// [`paper_nll`] of each ensemble member's own Gaussian, averaged over the members
    /// (not the mixture's, and with no `log 2 pi`). `None` unless the forecasts kept
    /// their members.
    pub nll_paper: Option<f64>,
    pub mace: Option<f64>,
    pub mace_recal: Option<f64>,
    /// Perception error (SPEC 5): the mean over future points of the squared
    /// differences of the three entries (xx, xy, yy) of the predicted sensing
    /// covariance against the filter's had the future been measured (m^4).
    pub sensing_mse: Option<f64>,
    /// The perception error relative to the reference: the RMS difference of the
    /// predicted and the reference sensing covariance over the RMS of the reference,
    /// over windows, future steps and the 4 entries (`sensing_rel_rmse`).
    pub sensing_rel_rmse: Option<f64>,
    /// Coverage at each of [`CALIBRATION_LEVELS`].
    pub calibration: Option<[f64; 9]>,
    /// Coverage at each level with the recalibrated radii, and its MACE (when the
    /// accumulator was given radii).
    pub calibration_recal: Option<[f64; 9]>,
    /// Per future step (0.4 to 4.8 s): the mean displacement error (m).
    pub step_error: Vec<f64>,
    /// Per future step: the mean 1-sigma major semi-axis of the total region (sensing
    /// plus predictive covariance, m), the size of what is drawn.
    pub step_sigma: Option<Vec<f64>>,
    /// The truth's NLL (nats per point) under the predictive mixture itself (every
    /// member's modes), not its moment Gaussian; `nll` for one Gaussian.
    pub nll_mixture: Option<f64>,
    /// Paths scored per window for the best-of-N keys: those drawn, or those a forecast
    /// came with (the most of any window); `None`: none.
    pub samples: Option<usize>,
    /// The best of the sampled paths: ADE and FDE, each minimised on its own (m).
    pub min_ade: Option<f64>,
    pub min_fde: Option<f64>,
    /// The best of at most N mode means that stand for the mixture (no noise added; m;
    /// [`crate::modes::representative_modes`]).
    pub min_ade_modes: Option<f64>,
    pub min_fde_modes: Option<f64>,
    /// The share of windows whose best sampled path ends more than 2 m from the truth.
    pub miss_rate: Option<f64>,
    /// The same of the mode means (`min_fde_modes`): Argoverse 2's miss rate, over at
    /// most N predicted paths with no noise added.
    pub miss_rate_modes: Option<f64>,
    /// The FDE of the mode that ends nearest the truth plus `(1 - p)^2`, `p` its weight.
    pub brier_min_fde: Option<f64>,
    /// The truth's negated log-density under a kernel density estimate of the sampled
    /// paths per step (clipped at -20; nats).
    pub nll_kde: Option<f64>,
    /// Each kind's share of the total variance at 1.2, 2.4, 3.6 and 4.8 s
    /// ([`crate::forecast::DRAWN_STEPS`]): the summed trace of its covariance over the
    /// windows, over the summed trace of aleatoric + epistemic + sensing. The three sum
    /// to 1 at each step.
    pub share_aleatoric: Option<[f64; 4]>,
    pub share_epistemic: Option<[f64; 4]>,
    pub share_sensing: Option<[f64; 4]>,
    /// Spearman's rank correlation over the windows between the predictive sigma at
    /// 4.8 s (`sqrt(trace / 2)`) and the displacement error at 4.8 s: does a wider
    /// forecast mean a worse one? `None` under 3 windows or where either is constant.
    pub sigma_error_spearman: Option<f64>,
}

/// Sums from which [`Metrics`] are computed; windows can be added in any order and
/// accumulators merged (for parallel evaluation, on one machine or many: counts and
/// sums, no means, so that merging shards gives the metrics of their union; serde for
/// sending one between machines).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MetricsAccumulator {
    windows: usize,
    points: usize,
    sum_dist: f64,
    sum_final: f64,
    uncertain_points: usize,
    inside_pred: usize,
    inside_total: usize,
    sum_width_major: f64,
    sum_width_minor: f64,
    sum_nll: f64,
    /// Over every member's point: the count and the summed [`paper_nll`].
    member_points: usize,
    sum_member_nll: f64,
    sum_sq: f64,
    sensing_points: usize,
    sum_sensing_sq: f64,
    /// Over the 4 entries (xy twice): the squared error and the squared reference.
    sum_sensing_sq4: f64,
    sum_reference_sq4: f64,
    calibration_hits: [usize; 9],
    /// Squared Mahalanobis radii per future step and level ([`conformal_radii2`]).
    recal_radii2: Option<Vec<[f64; 9]>>,
    recal_hits: [usize; 9],
    /// Per future step: points, summed displacement error, summed total-region sigma.
    step_points: [usize; PRED_LEN],
    step_dist: [f64; PRED_LEN],
    step_sigma: [f64; PRED_LEN],
    sum_nll_mixture: f64,
    /// Paths drawn per window (0: no best-of-N keys).
    samples: usize,
    paths: PathSums,
    /// At each drawn step, the summed traces of the aleatoric, epistemic and sensing
    /// covariances.
    share_sums: [[f64; 3]; 4],
    /// Per window with uncertainty, in the order added (merged in order).
    scores: Vec<WindowScore>,
}

/// What one window's forecast says of itself at the last step (4.8 s), for the rank
/// statistics over windows.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WindowScore {
    /// The predictive sigma, `sqrt(trace / 2)` (m).
    pub sigma: f64,
    /// The displacement error (m).
    pub error: f64,
    /// The trace of the epistemic covariance (m^2).
    pub epistemic: f64,
    /// The trace of the total (predictive + sensing) covariance (m^2).
    pub total: f64,
}

impl WindowScore {
    /// The score of a forecast with uncertainty, the error at its last step against
    /// `truth` (`None` for a forecast without uncertainty or steps).
    pub fn of(forecast: &Forecast, future: &[[f64; 2]]) -> Option<WindowScore> {
        let k = forecast.steps.len().min(future.len()).checked_sub(1)?;
        let s = forecast.steps[k];
        forecast.has_uncertainty.then(|| WindowScore {
            sigma: (s.predictive.trace() / 2.0).sqrt(),
            error: ((future[k][0] - s.mean[0]).powi(2) + (future[k][1] - s.mean[1]).powi(2)).sqrt(),
            epistemic: s.epistemic.trace(),
            total: s.predictive.trace() + s.sensing.trace(),
        })
    }
}

/// The sums of the best-of-N scores over the windows that drew paths.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
struct PathSums {
    windows: usize,
    /// The most paths scored in a window.
    paths: usize,
    min_ade: f64,
    min_fde: f64,
    min_ade_modes: f64,
    min_fde_modes: f64,
    misses: usize,
    /// Windows whose best mode mean ends over 2 m off (absent from older states: 0).
    #[serde(default)]
    misses_modes: usize,
    brier_min_fde: f64,
    nll_kde: f64,
}

impl PathSums {
    /// One window's scores.
    fn of(s: &PathScores) -> Self {
        PathSums {
            windows: 1,
            paths: 0,
            min_ade: s.min_ade,
            min_fde: s.min_fde,
            min_ade_modes: s.min_ade_modes,
            min_fde_modes: s.min_fde_modes,
            misses: (s.min_fde > MISS_DISTANCE_M) as usize,
            misses_modes: (s.min_fde_modes > MISS_DISTANCE_M) as usize,
            brier_min_fde: s.brier_min_fde,
            nll_kde: s.nll_kde,
        }
    }

    fn add(&mut self, o: &PathSums) {
        self.windows += o.windows;
        self.paths = self.paths.max(o.paths);
        self.min_ade += o.min_ade;
        self.min_fde += o.min_fde;
        self.min_ade_modes += o.min_ade_modes;
        self.min_fde_modes += o.min_fde_modes;
        self.misses += o.misses;
        self.misses_modes += o.misses_modes;
        self.brier_min_fde += o.brier_min_fde;
        self.nll_kde += o.nll_kde;
    }
}

impl MetricsAccumulator {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds the perception error of one window's forecast against the reference
    /// sensing covariances of its future steps (m^2).
    pub fn add_sensing_reference(&mut self, forecast: &Forecast, reference: &[Cov2]) {
        if !forecast.has_uncertainty {
            return;
        }
        for (step, r) in forecast.steps.iter().zip(reference) {
            let s = step.sensing;
            self.sum_sensing_sq += ((s.xx - r.xx).powi(2) + (s.xy - r.xy).powi(2) + (s.yy - r.yy).powi(2)) / 3.0;
            self.sum_sensing_sq4 += (s.xx - r.xx).powi(2) + 2.0 * (s.xy - r.xy).powi(2) + (s.yy - r.yy).powi(2);
            self.sum_reference_sq4 += r.xx.powi(2) + 2.0 * r.xy.powi(2) + r.yy.powi(2);
            self.sensing_points += 1;
        }
    }

    /// An accumulator that counts coverage with recalibrated squared radii per future
    /// step (Mondrian split conformal by horizon step).
    pub fn with_step_recalibration(radii2: Vec<[f64; 9]>) -> Self {
        MetricsAccumulator { recal_radii2: Some(radii2), ..Self::default() }
    }

    /// The same accumulator, drawing `n` paths per window for the best-of-N keys
    /// (0: none).
    pub fn with_samples(self, n: usize) -> Self {
        MetricsAccumulator { samples: n, ..self }
    }

    /// Adds one window's forecast against its clean future positions (m), the window's
    /// identity 0 (see [`Self::add_with_id`]).
    pub fn add(&mut self, forecast: &Forecast, future: &[[f64; 2]]) {
        self.add_with_id(forecast, future, 0);
    }

    /// Adds one window's forecast against its clean future positions (m); `id`, the
    /// window's identity, seeds its draws (sampled paths, a mixture's HDR levels).
    /// Returns the truth's squared radius per step ([`Forecast::radii2`], what online
    /// recalibration reads; empty for a forecast without uncertainty).
    pub fn add_with_id(&mut self, forecast: &Forecast, future: &[[f64; 2]], id: u64) -> Vec<f64> {
        let n = forecast.steps.len().min(future.len());
        if n == 0 {
            return Vec::new();
        }
        self.windows += 1;
        let mixture = forecast.mixture();
        let multimodal = forecast.is_multimodal();
        let radii2 = if forecast.has_uncertainty { forecast.radii2(future, id) } else { Vec::new() };
        for (k, (step, truth)) in forecast.steps.iter().zip(future).enumerate() {
            let d = [truth[0] - step.mean[0], truth[1] - step.mean[1]];
            let e = (d[0] * d[0] + d[1] * d[1]).sqrt();
            self.points += 1;
            self.sum_dist += e;
            self.sum_sq += e * e;
            if k + 1 == n {
                self.sum_final += e;
            }
            if k < PRED_LEN {
                self.step_points[k] += 1;
                self.step_dist[k] += e;
                self.step_sigma[k] += (step.predictive + step.sensing).axes().var_major.sqrt();
            }
            if forecast.has_uncertainty {
                // A mixture of modes: the truth's HDR level in the total mixture.
                let in_total = if multimodal {
                    hdr_level_total(&mixture, step.sensing, k, *truth, id) <= ONE_SIGMA_MASS
                } else {
                    minkowski_contains(step.sensing, step.predictive, d)
                };
                self.add_uncertain_point(k, step.predictive, d, radii2[k], in_total);
                self.sum_nll_mixture += mixture_nll(&mixture, k, *truth);
            }
        }
        if let Some(score) = WindowScore::of(forecast, future) {
            self.scores.push(score);
            for (sums, &k) in self.share_sums.iter_mut().zip(&crate::forecast::DRAWN_STEPS) {
                if let Some(s) = forecast.steps.get(k) {
                    sums[0] += s.aleatoric.trace();
                    sums[1] += s.epistemic.trace();
                    sums[2] += s.sensing.trace();
                }
            }
        }
        // Paths given with the forecast are scored as given; else `samples` are drawn.
        let drawn;
        let paths: &[Vec<[f64; 2]>] = if !forecast.samples.is_empty() {
            &forecast.samples
        } else if self.samples > 0 && !mixture.is_empty() {
            drawn = sample_paths(&mixture, self.samples, id);
            &drawn
        } else {
            &[]
        };
        if !paths.is_empty() {
            // The mode-level keys (mode means, brier) read the forecast's modes: for MC
            // dropout each mode merged over its passes, whose copies would otherwise
            // repeat one another and each weigh a pass's share.
            let scores = score_paths(&forecast.shown_components(), paths, &future[..n]);
            self.paths.add(&PathSums { paths: paths.len(), ..PathSums::of(&scores) });
        }
        for member in &forecast.members {
            for ((mean, cov), truth) in member.iter().zip(future) {
                self.member_points += 1;
                self.sum_member_nll += paper_nll(*cov, [truth[0] - mean[0], truth[1] - mean[1]]);
            }
        }
        radii2
    }

    /// One point with uncertainty: `m2` the truth's squared radius ([`Forecast::radii2`]:
    /// a mixture's HDR level read as one), `in_total` whether it lies in the total region.
    fn add_uncertain_point(&mut self, step: usize, predictive: Cov2, d: [f64; 2], m2: f64, in_total: bool) {
        self.uncertain_points += 1;
        self.inside_pred += (m2 <= 1.0) as usize;
        self.inside_total += in_total as usize;
        let axes = predictive.axes();
        self.sum_width_major += 2.0 * axes.var_major.sqrt();
        self.sum_width_minor += 2.0 * axes.var_minor.sqrt();
        self.sum_nll += predictive.nll(d);
        for (hits, level) in self.calibration_hits.iter_mut().zip(CALIBRATION_LEVELS) {
            *hits += (m2 <= chi2_2_radius2(level)) as usize;
        }
        if let Some(r) = &self.recal_radii2 {
            for (hits, r2) in self.recal_hits.iter_mut().zip(r[step.min(r.len() - 1)]) {
                *hits += (m2 <= r2) as usize;
            }
        }
    }

    pub fn merge(&mut self, o: &MetricsAccumulator) {
        self.windows += o.windows;
        self.points += o.points;
        self.sum_dist += o.sum_dist;
        self.sum_final += o.sum_final;
        self.uncertain_points += o.uncertain_points;
        self.inside_pred += o.inside_pred;
        self.inside_total += o.inside_total;
        self.sum_width_major += o.sum_width_major;
        self.sum_width_minor += o.sum_width_minor;
        self.sum_nll += o.sum_nll;
        self.member_points += o.member_points;
        self.sum_member_nll += o.sum_member_nll;
        self.sum_sq += o.sum_sq;
        self.sensing_points += o.sensing_points;
        self.sum_sensing_sq += o.sum_sensing_sq;
        self.sum_sensing_sq4 += o.sum_sensing_sq4;
        self.sum_reference_sq4 += o.sum_reference_sq4;
        for (a, b) in self.calibration_hits.iter_mut().zip(o.calibration_hits) {
            *a += b;
        }
        for (a, b) in self.recal_hits.iter_mut().zip(o.recal_hits) {
            *a += b;
        }
        for k in 0..PRED_LEN {
            self.step_points[k] += o.step_points[k];
            self.step_dist[k] += o.step_dist[k];
            self.step_sigma[k] += o.step_sigma[k];
        }
        self.sum_nll_mixture += o.sum_nll_mixture;
        self.paths.add(&o.paths);
        for (a, b) in self.share_sums.iter_mut().zip(&o.share_sums) {
            for (x, y) in a.iter_mut().zip(b) {
                *x += y;
            }
        }
        self.scores.extend_from_slice(&o.scores);
    }

    /// Per window with uncertainty, its score at 4.8 s, in the order added.
    pub fn scores(&self) -> &[WindowScore] {
        &self.scores
    }

    pub fn windows(&self) -> usize {
        self.windows
    }

    /// Means per future step of `sums`, over the steps that have points.
    fn per_step(&self, sums: &[f64; PRED_LEN]) -> Vec<f64> {
        sums.iter().zip(&self.step_points).take_while(|(_, &n)| n > 0).map(|(s, &n)| s / n as f64).collect()
    }

    pub fn finish(&self) -> Metrics {
        let per_point = |x: f64| if self.points > 0 { x / self.points as f64 } else { f64::NAN };
        let u = self.uncertain_points as f64;
        let unc = |x: f64| if self.uncertain_points > 0 { Some(x / u) } else { None };
        let calibration = (self.uncertain_points > 0).then(|| self.calibration_hits.map(|h| h as f64 / u));
        let (mpiw_x, mpiw_y) = (unc(self.sum_width_major), unc(self.sum_width_minor));
        let calibration_recal = self
            .recal_radii2
            .as_ref()
            .filter(|_| self.uncertain_points > 0)
            .map(|_| self.recal_hits.map(|h| h as f64 / u));
        let p = &self.paths;
        let paths = |x: f64| (p.windows > 0).then(|| x / p.windows as f64);
        Metrics {
            windows: self.windows,
            ade: per_point(self.sum_dist),
            fde: if self.windows > 0 { self.sum_final / self.windows as f64 } else { f64::NAN },
            picp_pred: unc(self.inside_pred as f64),
            picp_total: unc(self.inside_total as f64),
            mpiw_x,
            mpiw_y,
            mpiw: mpiw_x.zip(mpiw_y).map(|(x, y)| (x * x / 2.0 + y * y / 2.0).sqrt()),
            nll: unc(self.sum_nll),
            nll_paper: (self.member_points > 0).then(|| self.sum_member_nll / self.member_points as f64),
            calibration,
            mace: calibration.map(|c| mace(&c)),
            mse: per_point(self.sum_sq),
            calibration_recal,
            mace_recal: calibration_recal.map(|c| mace(&c)),
            sensing_mse: (self.sensing_points > 0).then(|| self.sum_sensing_sq / self.sensing_points as f64),
            sensing_rel_rmse: (self.sensing_points > 0 && self.sum_reference_sq4 > 0.0)
                .then(|| (self.sum_sensing_sq4 / self.sum_reference_sq4).sqrt()),
            step_error: self.per_step(&self.step_dist),
            step_sigma: (self.uncertain_points > 0).then(|| self.per_step(&self.step_sigma)),
            nll_mixture: unc(self.sum_nll_mixture),
            samples: (p.paths > 0).then_some(p.paths),
            min_ade: paths(p.min_ade),
            min_fde: paths(p.min_fde),
            min_ade_modes: paths(p.min_ade_modes),
            min_fde_modes: paths(p.min_fde_modes),
            miss_rate: paths(p.misses as f64),
            miss_rate_modes: paths(p.misses_modes as f64),
            brier_min_fde: paths(p.brier_min_fde),
            nll_kde: paths(p.nll_kde),
            share_aleatoric: self.share(0),
            share_epistemic: self.share(1),
            share_sensing: self.share(2),
            sigma_error_spearman: spearman(
                &self.scores.iter().map(|s| s.sigma).collect::<Vec<_>>(),
                &self.scores.iter().map(|s| s.error).collect::<Vec<_>>(),
            ),
        }
    }

    /// Kind `i`'s share of the total variance at each drawn step.
    fn share(&self, i: usize) -> Option<[f64; 4]> {
        let total = |s: &[f64; 3]| s.iter().sum::<f64>();
        (self.uncertain_points > 0 && self.share_sums.iter().all(|s| total(s) > 0.0))
            .then(|| self.share_sums.map(|s| s[i] / total(&s)))
    }
}

/// The ranks of `xs` (1-based), ties given their mean rank.
pub fn ranks(xs: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..xs.len()).collect();
    order.sort_by(|&a, &b| xs[a].total_cmp(&xs[b]));
    let mut out = vec![0.0; xs.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && xs[order[j + 1]] == xs[order[i]] {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0 + 1.0;
        for &o in &order[i..=j] {
            out[o] = rank;
        }
        i = j + 1;
    }
    out
}

/// Spearman's rank correlation: the Pearson correlation of the ranks (ties averaged).
/// `None` under 3 pairs or where either side is constant.
pub fn spearman(xs: &[f64], ys: &[f64]) -> Option<f64> {
    let n = xs.len().min(ys.len());
    if n < 3 {
        return None;
    }
    let (rx, ry) = (ranks(&xs[..n]), ranks(&ys[..n]));
    let mean = (n as f64 + 1.0) / 2.0;
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in rx.iter().zip(&ry) {
        sxy += (a - mean) * (b - mean);
        sxx += (a - mean).powi(2);
        syy += (b - mean).powi(2);
    }
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

/// The area under the ROC curve of a score that should be higher on `positives` than
/// on `negatives`: the probability that a positive scores above a negative, ties
/// counted half (the Mann-Whitney U over the product of the counts). `None` where
/// either side is empty.
pub fn auroc(negatives: &[f64], positives: &[f64]) -> Option<f64> {
    if negatives.is_empty() || positives.is_empty() {
        return None;
    }
    let all: Vec<f64> = negatives.iter().chain(positives).copied().collect();
    let r = ranks(&all);
    let (n0, n1) = (negatives.len() as f64, positives.len() as f64);
    let rank_sum: f64 = r[negatives.len()..].iter().sum();
    Some((rank_sum - n1 * (n1 + 1.0) / 2.0) / (n0 * n1))
}

/// The paper's loss at one point, its form of the NLL: `||y - mu||^2 / Sigma +
/// log(Sigma) / 2`, read with the 2x2 covariance as the squared Mahalanobis distance of
/// the error `d = y - mu` plus half the log-determinant. Unlike the Gaussian's NLL
/// ([`Cov2::nll`]) its distance term has no factor 1/2, and there is no `log 2 pi`.
pub fn paper_nll(cov: Cov2, d: [f64; 2]) -> f64 {
    cov.mahalanobis2(d) + 0.5 * cov.det().ln()
}

/// The metrics of one window's forecast against its clean future positions (m); `id`,
/// the window's identity ([`Observation::id`]), seeds its draws as eval's do, so that a
/// mixture's PICP here is the one eval and the recordings report for the window.
pub fn window_metrics(forecast: &Forecast, future: &[[f64; 2]], id: u64) -> Metrics {
    let mut acc = MetricsAccumulator::new();
    acc.add_with_id(forecast, future, id);
    acc.finish()
}

/// The calibration curve of a coverage vector: `(nominal level, coverage)` at each of
/// [`CALIBRATION_LEVELS`], from (0, 0) to (1, 1).
pub fn calibration_curve(coverage: &[f64]) -> Vec<(f64, f64)> {
    std::iter::once((0.0, 0.0))
        .chain(CALIBRATION_LEVELS.iter().zip(coverage).map(|(l, c)| (*l, *c)))
        .chain([(1.0, 1.0)])
        .collect()
}

/// Mean absolute gap between coverage and the nominal levels.
pub fn mace(coverage: &[f64; 9]) -> f64 {
    coverage.iter().zip(CALIBRATION_LEVELS).map(|(c, a)| (c - a).abs()).sum::<f64>() / 9.0
}

/// Split-conformal squared radii, one per nominal level: the `ceil((n + 1) a)`-th
/// smallest of the calibration points' squared Mahalanobis radii (SPEC 3: level by
/// level, because the errors are heavy-tailed). `None` without points.
pub fn conformal_radii2(radii2: &[f64]) -> Option<[f64; 9]> {
    if radii2.is_empty() {
        return None;
    }
    let mut v = radii2.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(CALIBRATION_LEVELS.map(|a| {
        let k = ((n as f64 + 1.0) * a).ceil() as usize;
        v[k.clamp(1, n) - 1]
    }))
}

/// One forecast in a stream for online recalibration: where and when it was made
/// (a stream, e.g. a recording, and its frame), and the squared Mahalanobis radius of
/// the truth at each future step.
#[derive(Clone, Debug, PartialEq)]
pub struct StreamPoint {
    pub stream: usize,
    pub frame: i64,
    pub radii2: Vec<f64>,
}

/// Coverage at the nominal levels under online recalibration by adaptive conformal
/// inference (SPEC 7), per horizon step `h` and level `a`: the region drawn is the
/// chi-square(2) ellipse of level `1 - alpha_t`; when the truth of a forecast made `h`
/// steps (`h * frame_step` frames) earlier arrives, `alpha_{t+1} = alpha_t + gamma
/// (alpha - err_t)` with `alpha = 1 - a`, not clipped: at or below 0 the region is the
/// whole plane, at or above 1 it is empty (clipping `alpha_t` to [0, 1] broke the
/// long-run guarantee where many forecasts share a frame: their updates come in bursts
/// that overshoot the bounds, and the clipped overshoot was lost). Points must come in
/// stream order and, within a stream, by frame; a stream's pending truths all arrive
/// before the next stream starts. Returns the coverage of the regions as drawn.
pub fn online_coverage(points: &[StreamPoint], frame_step: i64, gamma: f64) -> Option<[f64; 9]> {
    let steps = points.first()?.radii2.len();
    if steps == 0 {
        return None;
    }
    let mut hits = [0usize; 9];
    for (li, level) in CALIBRATION_LEVELS.iter().enumerate() {
        let target = 1.0 - level;
        for h in 0..steps {
            let mut alpha = target;
            // Forecasts whose step-h truth has not arrived: (arrival frame, radius^2 drawn, radius^2 of the truth).
            let mut pending: std::collections::VecDeque<(i64, f64, f64)> = std::collections::VecDeque::new();
            let mut stream = points[0].stream;
            let mut settle =
                |pending: &mut std::collections::VecDeque<(i64, f64, f64)>, upto: Option<i64>, alpha: &mut f64| {
                    while let Some(&(arrive, drawn, truth)) = pending.front() {
                        if upto.is_some_and(|f| arrive > f) {
                            break;
                        }
                        pending.pop_front();
                        let covered = truth <= drawn;
                        hits[li] += covered as usize;
                        *alpha = aci_step(*alpha, gamma, target, covered);
                    }
                };
            for p in points {
                if p.stream != stream {
                    settle(&mut pending, None, &mut alpha);
                    stream = p.stream;
                }
                settle(&mut pending, Some(p.frame), &mut alpha);
                let drawn = aci_radius2(alpha);
                pending.push_back((p.frame + (h as i64 + 1) * frame_step, drawn, p.radii2[h]));
            }
            settle(&mut pending, None, &mut alpha);
        }
    }
    let total = (points.len() * steps) as f64;
    Some(hits.map(|h| h as f64 / total))
}

/// The windows of a group as streams for online recalibration: ordered by recording
/// (file) and frame, each recording one stream.
pub fn stream_order(windows: &[Window]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..windows.len()).collect();
    idx.sort_by(|&a, &b| {
        let (wa, wb) = (&windows[a], &windows[b]);
        (wa.file.as_str(), wa.start_frame, wa.ped_id.as_str()).cmp(&(
            wb.file.as_str(),
            wb.start_frame,
            wb.ped_id.as_str(),
        ))
    });
    idx
}

/// Coverage under online recalibration over a group's test stream, from each window's
/// squared Mahalanobis radii per step (`None` for a forecaster without uncertainty).
pub fn online_window_coverage(windows: &[Window], radii2: &[Option<Vec<f64>>], gamma: f64) -> Option<[f64; 9]> {
    let mut files: Vec<&str> = Vec::new();
    let mut stream = Vec::with_capacity(windows.len());
    for i in stream_order(windows) {
        let w = &windows[i];
        let id = match files.iter().position(|f| *f == w.file) {
            Some(k) => k,
            None => {
                files.push(&w.file);
                files.len() - 1
            }
        };
        let frame = w.start_frame + (crate::data::OBS_LEN as i64 - 1) * crate::data::FRAME_STEP;
        stream.push(StreamPoint { stream: id, frame, radii2: radii2[i].clone()? });
    }
    online_coverage(&stream, crate::data::FRAME_STEP, gamma)
}

/// Adds one window's forecast to an accumulator: the metrics against its clean
/// future, and the perception error against the filter's covariance had the future
/// been measured. Returns the truth's squared radii ([`MetricsAccumulator::add_with_id`]).
pub fn add_forecast(acc: &mut MetricsAccumulator, w: &Window, o: &Observation, f: &Forecast) -> Vec<f64> {
    // Only a window whose whole 4.8 s truth is recorded is scored (not a track's last).
    if !w.has_full_truth() {
        return Vec::new();
    }
    let radii2 = acc.add_with_id(f, w.future(), o.id);
    add_perception(acc, w, o, f);
    radii2
}

/// Adds the perception error of one window's forecast: its sensing covariance against
/// the filter's had the future been measured.
fn add_perception(acc: &mut MetricsAccumulator, w: &Window, o: &Observation, f: &Forecast) {
    acc.add_sensing_reference(f, &o.future_sensing_cov(w.future().len()));
}

impl Pipeline<'_> {
    /// The perception error of every window alone (no other metric, and none of a
    /// mixture's draws): what the sensing head's check reads.
    pub fn evaluate_sensing(&self, windows: &[Window]) -> MetricsAccumulator {
        self.accumulate(windows, add_perception)
    }

    /// The metrics of every window, perception error included ([`add_forecast`]).
    pub fn evaluate(&self, windows: &[Window]) -> MetricsAccumulator {
        self.accumulate(windows, |acc, w, o, f| {
            add_forecast(acc, w, o, f);
        })
    }

    /// Every window added to an accumulator by `add`, the threads' parts merged.
    fn accumulate(
        &self,
        windows: &[Window],
        add: impl Fn(&mut MetricsAccumulator, &Window, &Observation, &Forecast) + Sync,
    ) -> MetricsAccumulator {
        let mut total = MetricsAccumulator::new();
        for p in self.fold(windows, MetricsAccumulator::new, |acc, _, w, o, f| add(acc, w, o, f)) {
            total.merge(&p);
        }
        total
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rank_statistics_in_closed_form() {
        // Ties take their mean rank.
        assert_eq!(ranks(&[3.0, 1.0, 3.0, 2.0]), vec![3.5, 1.0, 3.5, 2.0]);
        // A monotone relation is +1 or -1 whatever its shape; a constant side has none.
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert!((spearman(&x, &x.map(|v: f64| v.exp())).unwrap() - 1.0).abs() < 1e-12);
        assert!((spearman(&x, &x.map(|v| -v * v)).unwrap() + 1.0).abs() < 1e-12);
        assert_eq!(spearman(&x, &[2.0; 5]), None);
        // Rank differences d = (0, 0, 1, -1, 0): 1 - 6 sum d^2 / (n (n^2 - 1)) = 0.9.
        assert!((spearman(&x, &[1.0, 2.0, 4.0, 3.0, 5.0]).unwrap() - 0.9).abs() < 1e-12);
        // AUROC: separated 1, reversed 0, one tie of four pairs half counted.
        assert_eq!(auroc(&[1.0, 2.0], &[3.0, 4.0]), Some(1.0));
        assert_eq!(auroc(&[3.0, 4.0], &[1.0, 2.0]), Some(0.0));
        assert_eq!(auroc(&[1.0, 3.0], &[3.0, 4.0]), Some(0.875));
        assert_eq!(auroc(&[], &[1.0]), None);
    }

    /// The shares are of the summed traces at the drawn steps, and sum to 1; the
    /// sigma-error correlation follows the windows' order.
    #[test]
    fn variance_shares_and_sigma_error_correlation() {
        let step = |k: usize, scale: f64| crate::forecast::StepForecast {
            mean: [0.0, 0.0],
            aleatoric: Cov2::isotropic(0.3).scale(scale * (k + 1) as f64),
            epistemic: Cov2::isotropic(0.1).scale(scale),
            predictive: Cov2::isotropic(0.3).scale(scale * (k + 1) as f64) + Cov2::isotropic(0.1).scale(scale),
            sensing: Cov2::isotropic(0.2),
        };
        let mut acc = MetricsAccumulator::new();
        for (w, miss) in [(1.0, 0.5), (2.0, 1.5), (3.0, 1.0)] {
            let f = Forecast::new((0..PRED_LEN).map(|k| step(k, w)).collect(), true);
            acc.add(&f, &[[miss, 0.0]; PRED_LEN]);
        }
        let m = acc.finish();
        let (a, e, s) = (m.share_aleatoric.unwrap(), m.share_epistemic.unwrap(), m.share_sensing.unwrap());
        // At 4.8 s (step 12): aleatoric traces 0.09 2 12 (1 + 2 + 3), epistemic 0.01 2 (6),
        // sensing 0.04 2 3.
        let (ta, te, ts) = (0.09 * 12.0 * 6.0, 0.01 * 6.0, 0.04 * 3.0);
        assert!((a[3] - ta / (ta + te + ts)).abs() < 1e-12 && (s[3] - ts / (ta + te + ts)).abs() < 1e-12);
        for i in 0..4 {
            assert!((a[i] + e[i] + s[i] - 1.0).abs() < 1e-12 && a[i] < a[(i + 1).min(3)] + 1e-12);
        }
        // Sigma ranks 1, 2, 3 against error ranks 1, 3, 2: 1 - 6 2 / 24 = 0.5.
        assert!((m.sigma_error_spearman.unwrap() - 0.5).abs() < 1e-12);
        // Without uncertainty there is nothing to share.
        let mut cv = MetricsAccumulator::new();
        cv.add(
            &Forecast::new(vec![crate::forecast::StepForecast::point([0.0, 0.0]); PRED_LEN], false),
            &[[1.0, 0.0]; 12],
        );
        assert_eq!((cv.finish().share_aleatoric, cv.scores().len()), (None, 0));
    }

    /// MC dropout's mode-level keys read its modes merged over the passes: two passes of
    /// two modes whose mode 1 ends on the truth in both, at weights 0.2 and 0.4: brier
    /// takes the merged weight 0.6 (a pass's copy alone, 0.4, would give 0.36), and the
    /// mode means are the two merged ones.
    #[test]
    fn dropout_s_mode_keys_read_its_merged_modes() {
        let comp = |w: f64, x: f64| crate::modes::Component {
            weight: w,
            steps: vec![([x, 0.0], Cov2::isotropic(0.1)); PRED_LEN],
        };
        let mut f = Forecast::new(vec![crate::forecast::StepForecast::point([5.0, 0.0]); PRED_LEN], true);
        (f.modes, f.passes) = (2, 2);
        f.components = vec![comp(0.3, 0.0), comp(0.2, 10.0), comp(0.1, 4.0), comp(0.4, 10.0)];
        f.samples = vec![vec![[3.0, 0.0]; PRED_LEN]];
        let mut acc = MetricsAccumulator::new().with_samples(1);
        acc.add_with_id(&f, &[[10.0, 0.0]; PRED_LEN], 7);
        let m = acc.finish();
        assert!((m.brier_min_fde.unwrap() - 0.16).abs() < 1e-12, "{:?}", m.brier_min_fde);
        assert_eq!((m.min_ade_modes, m.min_fde_modes), (Some(0.0), Some(0.0)));
        // The given path ends 7 m off (a miss), the heaviest mode on the truth (none).
        assert_eq!((m.miss_rate, m.miss_rate_modes), (Some(1.0), Some(0.0)));
        // An ensemble's members keep their own components: the copy's weight, 0.4.
        f.passes = 0;
        let mut acc = MetricsAccumulator::new().with_samples(1);
        acc.add_with_id(&f, &[[10.0, 0.0]; PRED_LEN], 7);
        assert!((acc.finish().brier_min_fde.unwrap() - 0.36).abs() < 1e-12);
    }

    #[test]
    fn relative_perception_error_in_closed_form() {
        // Predicted sensing twice the reference: the RMS difference equals the RMS of
        // the reference, whatever its entries; half of it gives 0.5.
        let r = Cov2::new(0.04, 0.01, 0.09);
        let step = |s: Cov2| crate::forecast::StepForecast::gaussian([0.0, 0.0], Cov2::new(0.1, 0.0, 0.1), s);
        for (scale, want) in [(2.0, 1.0), (0.5, 0.5), (1.0, 0.0)] {
            let f = Forecast::new(vec![step(r.scale(scale)); 12], true);
            let mut acc = MetricsAccumulator::new();
            acc.add(&f, &[[0.0, 0.0]; 12]);
            acc.add_sensing_reference(&f, &[r; 12]);
            let got = acc.finish().sensing_rel_rmse.unwrap();
            assert!((got - want).abs() < 1e-12, "scale {scale}: {got}");
        }
    }

    #[test]
    fn per_step_error_and_region_size_are_means_over_windows() {
        // Two windows whose step k misses by (k + 1) 0.1 m and (k + 1) 0.3 m, with
        // isotropic predictive and sensing sigmas 0.04 and 0.01 m: the total sigma is
        // sqrt(0.04^2 + 0.01^2).
        let future: Vec<[f64; 2]> = (0..PRED_LEN).map(|k| [k as f64, 0.0]).collect();
        let forecast = |miss: f64| {
            let steps = future
                .iter()
                .enumerate()
                .map(|(k, t)| {
                    crate::forecast::StepForecast::gaussian(
                        [t[0], t[1] + miss * (k + 1) as f64],
                        Cov2::isotropic(0.04),
                        Cov2::isotropic(0.01),
                    )
                })
                .collect();
            Forecast::new(steps, true)
        };
        let mut acc = MetricsAccumulator::new();
        acc.add(&forecast(0.1), &future);
        let mut other = MetricsAccumulator::new();
        other.add(&forecast(0.3), &future);
        acc.merge(&other);
        let m = acc.finish();
        assert_eq!(m.step_error.len(), PRED_LEN);
        for (k, e) in m.step_error.iter().enumerate() {
            assert!((e - 0.2 * (k + 1) as f64).abs() < 1e-12, "step {k}: {e}");
        }
        for s in m.step_sigma.unwrap() {
            assert!((s - 0.0017f64.sqrt()).abs() < 1e-12, "{s}");
        }
    }
    use crate::forecast::{Forecast, StepForecast};
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    #[test]
    fn the_paper_s_nll_averages_the_members_own_gaussians() {
        // Two members at one step: member a at the truth with variance 0.25 in x and 1 in
        // y, member b 1 m off in x with variance 4 in both. The paper's loss is
        // d' S^-1 d + ln|S| / 2: a gives 0 + ln(0.25) / 2, b gives 1 / 4 + ln(16) / 2. The
        // mixture's NLL differs (it sees one Gaussian with the epistemic spread).
        let truth = [2.0, 3.0];
        let a = ([2.0, 3.0], Cov2::new(0.25, 0.0, 1.0));
        let b = ([1.0, 3.0], Cov2::new(4.0, 0.0, 4.0));
        let mut fc = Forecast::new(vec![StepForecast::gaussian([1.5, 3.0], Cov2::isotropic(1.0), Cov2::ZERO)], true);
        fc.members = vec![vec![a], vec![b]];
        let mut acc = MetricsAccumulator::new();
        acc.add(&fc, &[truth]);
        let expected = (0.5 * 0.25f64.ln() + (0.25 + 0.5 * 16f64.ln())) / 2.0;
        let m = acc.finish();
        assert!((m.nll_paper.unwrap() - expected).abs() < 1e-12, "{:?} against {expected}", m.nll_paper);
        assert!((m.nll.unwrap() - m.nll_paper.unwrap()).abs() > 0.1);
        // Without members there is no paper form.
        let mut plain = MetricsAccumulator::new();
        plain.add(&Forecast::new(fc.steps.clone(), true), &[truth]);
        assert_eq!(plain.finish().nll_paper, None);
    }

    /// One mode per member keeps the moment Gaussian's figures (the members kept as
    /// components change no coverage, NLL or MACE); two modes per member read the
    /// mixture's HDR levels. Truths drawn from a mixture of two far-apart modes: the
    /// moment Gaussian (one wide ellipse between them) misjudges the levels, the
    /// mixture's HDR is calibrated.
    #[test]
    fn one_mode_keeps_the_moment_figures_and_several_read_the_mixture() {
        use crate::modes::Component;
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        let (a, b) = ([-3.0, 0.0], [3.0, 0.0]);
        let comps = vec![
            Component { weight: 0.5, steps: vec![(a, Cov2::isotropic(0.5))] },
            Component { weight: 0.5, steps: vec![(b, Cov2::isotropic(0.5))] },
        ];
        let means: Vec<[f64; 2]> = comps.iter().map(|c| c.steps[0].0).collect();
        let covs: Vec<Cov2> = comps.iter().map(|c| c.steps[0].1).collect();
        let mm = crate::uncertainty::mixture_moments(&means, &covs);
        let step = StepForecast::gaussian(mm.mean, mm.predictive, Cov2::isotropic(0.01));
        let moment = Forecast::new(vec![step], true);
        let members = Forecast { components: comps.clone(), modes: 1, ..moment.clone() };
        let modes = Forecast { components: comps, modes: 2, ..moment.clone() };
        let (mut acc_moment, mut acc_members, mut acc_modes) =
            (MetricsAccumulator::new(), MetricsAccumulator::new(), MetricsAccumulator::new());
        for i in 0..4000u64 {
            let (z1, z2): (f64, f64) = (StandardNormal.sample(&mut rng), StandardNormal.sample(&mut rng));
            let c = if i % 2 == 0 { a } else { b };
            let truth = [c[0] + 0.5 * z1, c[1] + 0.5 * z2];
            acc_moment.add_with_id(&moment, &[truth], i);
            acc_members.add_with_id(&members, &[truth], i);
            acc_modes.add_with_id(&modes, &[truth], i);
        }
        let (m0, m1, m2) = (acc_moment.finish(), acc_members.finish(), acc_modes.finish());
        assert_eq!(
            (m0.calibration, m0.picp_pred, m0.picp_total, m0.nll),
            (m1.calibration, m1.picp_pred, m1.picp_total, m1.nll)
        );
        assert!(m0.mace.unwrap() > 0.1, "the moment Gaussian is not calibrated here: {:?}", m0.mace);
        assert!(m2.mace.unwrap() < 0.03, "the mixture's HDR is: {:?}", m2.mace);
        assert!((m2.picp_pred.unwrap() - 0.3935).abs() < 0.03, "{:?}", m2.picp_pred);
        // The mixture's NLL is the same for one mode per member or two (the same mixture),
        // and below the moment Gaussian's.
        assert_eq!(m1.nll_mixture, m2.nll_mixture);
        assert!(m2.nll_mixture.unwrap() < m0.nll_mixture.unwrap());
    }

    #[test]
    fn gaussian_draws_cover_39_percent_at_one_sigma_and_are_calibrated() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let cov = Cov2::new(0.5, 0.2, 0.3);
        let (l11, l21, l22) = cov.cholesky().unwrap();
        let step = StepForecast::gaussian([1.0, -1.0], cov, Cov2::isotropic(1e-6));
        let mut acc = MetricsAccumulator::new();
        for _ in 0..20_000 {
            let (a, b): (f64, f64) = (StandardNormal.sample(&mut rng), StandardNormal.sample(&mut rng));
            let truth = [1.0 + l11 * a, -1.0 + l21 * a + l22 * b];
            acc.add(&Forecast::new(vec![step], true), &[truth]);
        }
        let m = acc.finish();
        let expected = 1.0 - (-0.5f64).exp();
        assert!((m.picp_pred.unwrap() - expected).abs() < 0.01, "{:?}", m.picp_pred);
        assert!(m.mace.unwrap() < 0.01, "{:?}", m.mace);
    }

    #[test]
    fn conformal_radii_calibrate_an_over_confident_forecast() {
        // Truth spread 2x the forecast sigma: chi-square radii under-cover, conformal
        // radii fitted on one half of the points cover the other half at every level.
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let step = StepForecast::gaussian([0.0, 0.0], Cov2::isotropic(1.0), Cov2::isotropic(1e-6));
        let fc = Forecast::new(vec![step], true);
        let mut draw = || -> [f64; 2] {
            let (a, b): (f64, f64) = (StandardNormal.sample(&mut rng), StandardNormal.sample(&mut rng));
            [2.0 * a, 2.0 * b]
        };
        // The calibration points' squared Mahalanobis radii under the unit covariance.
        let cal: Vec<f64> = (0..20_000).map(|_| draw()).map(|d| step.predictive.mahalanobis2(d)).collect();
        let radii = conformal_radii2(&cal).unwrap();
        // Closed form: radius^2 of level a is 4 * (-2 ln(1 - a)).
        for (r, a) in radii.iter().zip(CALIBRATION_LEVELS) {
            assert!((r / (4.0 * chi2_2_radius2(a)) - 1.0).abs() < 0.05, "{r} at {a}");
        }
        let mut test = MetricsAccumulator::with_step_recalibration(vec![radii]);
        for _ in 0..20_000 {
            test.add(&fc, &[draw()]);
        }
        let m = test.finish();
        assert!(m.mace.unwrap() > 0.1, "{:?}", m.mace);
        assert!(m.mace_recal.unwrap() < 0.01, "{:?}", m.mace_recal);
        assert!((m.mse - 8.0).abs() < 0.3, "{}", m.mse);
    }

    #[test]
    fn online_recalibration_widens_an_over_confident_forecast_to_nominal() {
        // Truths spread 1.3x the forecast sigma: fixed chi-square regions under-cover at
        // every level; ACI's working levels move until the coverage is nominal.
        let mut rng = rand::rngs::StdRng::seed_from_u64(8);
        let points: Vec<StreamPoint> = (0..40_000)
            .map(|i| {
                let radii2 = (0..3)
                    .map(|_| {
                        let (a, b): (f64, f64) = (StandardNormal.sample(&mut rng), StandardNormal.sample(&mut rng));
                        1.69 * (a * a + b * b)
                    })
                    .collect();
                StreamPoint { stream: i / 20_000, frame: 10 * (i % 20_000) as i64, radii2 }
            })
            .collect();
        let online = online_coverage(&points, 10, 0.005).unwrap();
        for (c, a) in online.iter().zip(CALIBRATION_LEVELS) {
            assert!((c - a).abs() < 0.01, "online coverage {c} at {a}");
        }
        // Without adaptation (gamma tiny) the coverage is that of the fixed regions:
        // P(1.69 chi2 <= r) = 1 - (1 - a)^(1/1.69).
        let fixed = online_coverage(&points, 10, 1e-9).unwrap();
        for (c, a) in fixed.iter().zip(CALIBRATION_LEVELS) {
            let want = 1.0 - (1.0f64 - a).powf(1.0 / 1.69);
            assert!((c - want).abs() < 0.01, "fixed coverage {c}, closed form {want}");
        }
    }

    /// Forty forecasts at every frame (a crowd, windows at stride 1): their updates come
    /// in bursts. The long-run coverage still meets every level (it did not while
    /// `alpha_t` was clipped to [0, 1]: univ's online MACE was 0.068).
    #[test]
    fn online_coverage_meets_the_levels_under_bursts_of_updates() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        let points: Vec<StreamPoint> = (0..1500)
            .flat_map(|f| (0..40).map(move |_| f))
            .map(|f| {
                // Truths much closer than the model says (regions far too wide).
                let radii2 = (0..3).map(|_| -2.0 * (1.0 - rng.random::<f64>()).ln() * 0.2).collect();
                StreamPoint { stream: 0, frame: f * 10, radii2 }
            })
            .collect();
        let c = online_coverage(&points, 10, 0.02).unwrap();
        for (got, level) in c.iter().zip(CALIBRATION_LEVELS) {
            assert!((got - level).abs() < 0.01, "level {level}: coverage {got}");
        }
    }
}
