//! Networks as forecasters (SPEC 4): a deep ensemble (the members' outputs) or MC
//! dropout (B passes of one network with fresh variational masks), combined by the
//! mixture moments into mean, aleatoric, epistemic, predictive and sensing covariances.

use super::features::Example;
use super::features::SENSING_SCALE_M2;
use super::kernels;
use super::network::{decode_mode, decode_point, mode_weights, Masks, NetConfig, Params, PointOutputs, MODE_FEATURES};
use crate::data::PRED_LEN;
use crate::filter::DT_S;
use crate::forecast::{Forecast, Forecaster, MemberStep, Observation, StepForecast};
use crate::modes::Component;
use crate::uncertainty::{mixture_moments, Cov2};
use std::ops::RangeInclusive;

/// How the network's uncertainty over its own weights is sampled.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Method {
    /// `M` independently trained members (M is the parameters' leading dimension).
    Ensemble,
    /// One network with dropout `p`, kept on for `passes` passes at inference.
    Dropout { p: f64, passes: usize },
}

impl std::fmt::Display for Method {
    /// `ensemble`, `dropout (p = 0.5, B = 30)`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Method::Ensemble => f.write_str("ensemble"),
            Method::Dropout { p, passes } => write!(f, "dropout (p = {p}, B = {passes})"),
        }
    }
}

/// A trained network that forecasts.
pub struct NetworkForecaster {
    pub params: Params,
    pub method: Method,
    pub name: String,
    /// Base seed of the MC-dropout masks; each window's masks are drawn from it and the
    /// window's identity, so a forecast does not depend on the batch it is in.
    pub mask_seed: u64,
    /// The factors applied to the network's correction to the filter's forecast (1:
    /// the network as trained, 0: the filter's mean), fitted on validation windows
    /// after training (`calibration::fit_shrink`); `None`: the network as trained.
    pub shrink: Option<Shrink>,
    /// Where the sensing head serves. Elsewhere the forecast's sensing covariance is the
    /// filter's own (what the head learned to predict, computed exactly: the filter's
    /// covariance had the future been measured), not the head's. `None`: the head
    /// serves everywhere (a network made in memory, or being checked).
    pub sensing_gate: Option<SensingGate>,
}

/// The told R levels (%) at which [`SensingCheck`] measures the sensing head: the
/// training range, 2 to 20 %, at about even ratios.
pub const SENSING_CHECK_PERCENT: [f64; 8] = [2.0, 3.0, 4.0, 5.0, 7.0, 10.0, 14.0, 20.0];

/// The told q at which [`SensingCheck`] measures the sensing head, as factors of the
/// model's training q: a scene's own q (fitted on its tracks, or estimated under
/// `--r-level auto`) ranges from about a fifth of the training q (hotel's slow walkers)
/// to about twice it, and the filter's covariance, which the head learned at one q,
/// moves with it.
pub const SENSING_CHECK_Q_FACTORS: [f64; 5] = [0.25, 0.5, 1.0, 2.0, 4.0];

/// The largest relative error (`sensing_rel_rmse` on the validation windows) at which
/// the sensing head serves. Below the 0.2 that the test scenes are held to, for the
/// margin that a scene the network never saw takes.
pub const SENSING_GATE: f64 = 0.15;

/// The sensing head measured against the filter's own covariance on the validation
/// windows of the model's training data, by told q and R level (`pedcast tune`; made
/// by `calibration::check_sensing`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SensingCheck {
    /// The largest relative error at which the head serves.
    pub gate: f64,
    /// The q that the rows' factors multiply (m^2/s^3): the model's training q.
    pub q: f64,
    /// One row per checked q, by increasing factor.
    pub rows: Vec<SensingCheckRow>,
    /// The validation windows measured.
    pub windows: usize,
}

/// The sensing head checked at one told q.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SensingCheckRow {
    /// The told q over the training q.
    pub q_factor: f64,
    /// `[R level %, sensing_rel_rmse]`, by increasing level.
    pub levels: Vec<[f64; 2]>,
}

impl SensingCheckRow {
    /// Where the head serves at this q: from the lowest to the highest level of the
    /// longest run of consecutive checked levels within `gate` (the first such run on a
    /// tie); empty when no level is.
    pub fn head_range(&self, gate: f64) -> RangeInclusive<f64> {
        let mut best: Option<(usize, usize)> = None;
        let mut start = None;
        for (i, [_, rel]) in self.levels.iter().enumerate() {
            if *rel <= gate {
                let s = *start.get_or_insert(i);
                if best.is_none_or(|(a, b)| i - s > b - a) {
                    best = Some((s, i));
                }
            } else {
                start = None;
            }
        }
        match best {
            Some((a, b)) => self.levels[a][0]..=self.levels[b][0],
            None => RangeInclusive::new(1.0, 0.0),
        }
    }
}

/// Where a network's sensing head serves ([`NetworkForecaster::sensing_gate`]).
#[derive(Clone, Debug, PartialEq)]
pub enum SensingGate {
    /// At these told R levels (%), at any q: the training range of a model that was
    /// never checked.
    Levels(RangeInclusive<f64>),
    /// Where a [`SensingCheck`] passed: the training q, and per checked q (as the log
    /// of its factor) the levels at which the head serves.
    Checked { q: f64, rows: Vec<(f64, RangeInclusive<f64>)> },
}

impl SensingGate {
    /// The gate of a check, its ranges found once (not per forecast).
    pub fn checked(check: &SensingCheck) -> Self {
        let rows = check.rows.iter().map(|r| (r.q_factor.ln(), r.head_range(check.gate))).collect();
        SensingGate::Checked { q: check.q, rows }
    }

    /// Whether the head serves a forecast told this R level (%) and q. Under a check,
    /// the row of the nearest checked q on a log scale speaks, if `q` is within half a
    /// step (a factor sqrt 2) of it; beyond the checked qs the filter serves.
    pub fn head_serves(&self, r_percent: f64, q: f64) -> bool {
        match self {
            SensingGate::Levels(range) => range.contains(&r_percent),
            SensingGate::Checked { q: q_train, rows } => {
                let ratio = (q / q_train).ln();
                rows.iter()
                    .map(|(ln_factor, range)| ((ratio - ln_factor).abs(), range))
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .is_some_and(|(d, range)| d <= 0.5 * std::f64::consts::LN_2 + 1e-9 && range.contains(&r_percent))
            }
        }
    }
}

/// Upper edges of the bins of the filter's consistency ([`Observation::nis`], 1 when
/// the noise is as told) that the shrink toward the filter is fitted in.
pub const NIS_EDGES: [f64; 7] = [0.05, 0.1, 0.25, 0.5, 0.75, 1.0, 1.5];

/// The shrink of a network's correction toward the filter's forecast: per bin of the
/// filter's consistency over the observed samples, a factor per future step. A gate:
/// where the measurements are cleaner than the filter is told (a better sensor, or
/// smoothed tracks) the correction learned on noisy data may not help, and the
/// validation windows say by how much to keep it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Shrink {
    /// Upper edges of the bins (the last bin is open above).
    pub nis_edges: Vec<f64>,
    /// Per bin (one more than the edges), the factor per step.
    pub factors: Vec<[f64; PRED_LEN]>,
    /// Validation forecasts per bin when it was fitted.
    pub windows: Vec<usize>,
}

/// The bin of a consistency value among bins with upper `edges` (the last bin is open
/// above): the binning of the shrink and of the offline recalibration.
pub fn nis_bin(edges: &[f64], nis: f64) -> usize {
    edges.iter().position(|&e| nis < e).unwrap_or(edges.len())
}

impl Shrink {
    /// One factor per step for every window.
    pub fn uniform(factors: [f64; PRED_LEN]) -> Self {
        Shrink { nis_edges: Vec::new(), factors: vec![factors], windows: vec![0] }
    }

    /// The factors per step for a window with consistency `nis`.
    pub fn factors_for(&self, nis: f64) -> &[f64; PRED_LEN] {
        &self.factors[nis_bin(&self.nis_edges, nis).min(self.factors.len() - 1)]
    }
}

/// The seed of the dropout masks of pass `pass` for the window with identity `id`.
pub fn dropout_row_seed(mask_seed: u64, id: u64, pass: usize) -> u64 {
    crate::data::splitmix64(mask_seed ^ crate::data::splitmix64(id ^ crate::data::splitmix64(pass as u64 + 1)))
}

/// One sample's outputs (an ensemble member, or a dropout pass) in the world frame:
/// its modes, each with its weight and per step its mean and predictive covariance, and
/// per step its sensing covariance.
struct Sample {
    modes: Vec<(f64, Vec<MemberStep>)>,
    sensing: Vec<Cov2>,
}

impl Sample {
    /// The sample's own distribution at step `k` as its moments (SPEC's decomposition
    /// with modes): the mean `m = sum_j w_j mu_j` and `A = sum_j w_j (Sigma_j + (mu_j -
    /// m)(mu_j - m)')`; one mode's own mean and covariance.
    fn moments(&self, k: usize) -> MemberStep {
        if let [(_, steps)] = self.modes.as_slice() {
            return steps[k];
        }
        let mean =
            self.modes.iter().fold([0.0, 0.0], |acc, (w, st)| [acc[0] + w * st[k].0[0], acc[1] + w * st[k].0[1]]);
        let cov = crate::uncertainty::spread_about(self.modes.iter().map(|(w, st)| (*w, st[k].0, st[k].1)), mean);
        (mean, cov)
    }
}

impl NetworkForecaster {
    /// Its size as the recordings and the terminal app show it: `M = 3`, or
    /// `p = 0.5, B = 30`, with `, K = 6` for a network of several modes.
    pub fn detail(&self) -> String {
        let size = match self.method {
            Method::Ensemble => format!("M = {}", self.params.config().members),
            Method::Dropout { p, passes } => format!("p = {p}, B = {passes}"),
        };
        match self.params.config().modes {
            1 => size,
            k => format!("{size}, K = {k}"),
        }
    }

    /// A forecaster with the network as trained (no shrink toward the filter).
    pub fn new(params: Params, method: Method, name: impl Into<String>, mask_seed: u64) -> Self {
        NetworkForecaster { params, method, name: name.into(), mask_seed, shrink: None, sensing_gate: None }
    }

    fn samples(&self, examples: &[Example]) -> Vec<Vec<Sample>> {
        let b = examples.len();
        let config = *self.params.config();
        let (members, masks, reps) = match self.method {
            Method::Ensemble => (config.members, None, 1),
            Method::Dropout { p, passes } => {
                let cfg = NetConfig { members: 1, ..config };
                let seeds: Vec<u64> = (0..passes)
                    .flat_map(|s| examples.iter().map(move |e| dropout_row_seed(self.mask_seed, e.id, s)))
                    .collect();
                (1, Some(Masks::draw_per_row(&cfg, &seeds, p)), passes)
            }
        };
        // Dropout passes are laid out along the batch: pass-major.
        let repeated: Vec<Example> =
            if reps == 1 { Vec::new() } else { (0..reps).flat_map(|_| examples.iter().cloned()).collect() };
        let rows = if reps == 1 { examples } else { repeated.as_slice() };
        let per_member: Vec<&[Example]> = (0..members).map(|_| rows).collect();
        // [P, M, rows, F], then the mode logits [M, rows, K] of several modes.
        let raw = kernels::forward(&self.params, &per_member, masks.as_ref());
        let (n_rows, f, modes) = (rows.len(), config.out_features(), config.modes);
        let head_len = PRED_LEN * members * n_rows * f;
        let n_samples = members * reps;
        examples
            .iter()
            .enumerate()
            .map(|(w, ex)| {
                let shrink = self.shrink.as_ref().map(|s| s.factors_for(ex.nis));
                (0..n_samples)
                    .map(|s| {
                        let (m, col) = match self.method {
                            Method::Ensemble => (s, w),
                            Method::Dropout { .. } => (0, s * b + w),
                        };
                        let weights = if modes > 1 {
                            mode_weights(&raw[head_len + (m * n_rows + col) * modes..][..modes])
                        } else {
                            vec![1.0]
                        };
                        let head = |k: usize| &raw[((k * members + m) * n_rows + col) * f..][..f];
                        // Mode j's step k at `j PRED_LEN + k`, each decoded once.
                        let outs: Vec<PointOutputs> = (0..modes)
                            .flat_map(|j| (0..PRED_LEN).map(move |k| (j, k)))
                            .map(|(j, k)| {
                                let r = head(k);
                                if modes == 1 {
                                    decode_point(r, ex.speed, k)
                                } else {
                                    decode_mode(
                                        &r[MODE_FEATURES * j..][..MODE_FEATURES],
                                        &r[MODE_FEATURES * modes..],
                                        ex.speed,
                                        config.correction_scale(ex.speed, j),
                                        k,
                                    )
                                }
                            })
                            .collect();
                        let decode = |k: usize, j: usize| &outs[j * PRED_LEN + k];
                        let sensing = (0..PRED_LEN)
                            .map(|k| {
                                let se = decode(k, 0).sensing;
                                ex.cov_to_world(
                                    Cov2::new(se[0] as f64, se[1] as f64, se[2] as f64).scale(SENSING_SCALE_M2),
                                )
                            })
                            .collect();
                        // The filter's forecast in the heading frame is (speed k dt, 0).
                        let cv = |k: usize| ex.speed as f64 * (k + 1) as f64 * DT_S;
                        // With several modes the shrink moves the sample's mixture as a
                        // whole: its mean goes where one mode's would, and its modes keep
                        // their spread about it. The shrink is fitted on the mean alone;
                        // pulling each mode toward the filter would merge the modes.
                        let offsets: Option<Vec<[f64; 2]>> = shrink.filter(|_| modes > 1).map(|shrink| {
                            (0..PRED_LEN)
                                .map(|k| {
                                    let m = weights.iter().enumerate().fold([0.0, 0.0], |a, (j, &w)| {
                                        let mu = decode(k, j).mean;
                                        [a[0] + w * mu[0] as f64, a[1] + w * mu[1] as f64]
                                    });
                                    [(cv(k) + shrink[k] * (m[0] - cv(k))) - m[0], shrink[k] * m[1] - m[1]]
                                })
                                .collect()
                        });
                        let modes = weights
                            .iter()
                            .enumerate()
                            .map(|(j, &weight)| {
                                let steps = (0..PRED_LEN)
                                    .map(|k| {
                                        let out = decode(k, j);
                                        let mut mu = out.mean.map(|v| v as f64);
                                        if let Some(offsets) = &offsets {
                                            mu = [mu[0] + offsets[k][0], mu[1] + offsets[k][1]];
                                        } else if let Some(shrink) = shrink {
                                            // One mode: its own mean shrunk, in this order of
                                            // operations, so its figures stay to the bit.
                                            mu = [cv(k) + shrink[k] * (mu[0] - cv(k)), shrink[k] * mu[1]];
                                        }
                                        let (sx, sy, r) =
                                            ((out.log_sx as f64).exp(), (out.log_sy as f64).exp(), out.rho as f64);
                                        let pred = Cov2::new(sx * sx, r * sx * sy, sy * sy);
                                        (ex.to_world(mu), ex.cov_to_world(pred))
                                    })
                                    .collect();
                                (weight, steps)
                            })
                            .collect();
                        Sample { modes, sensing }
                    })
                    .collect()
            })
            .collect()
    }

    /// Forecasts from examples, each with its mixture's components (every member's or
    /// pass's modes, of weight `w_k / M` or `w_k / B`); an ensemble's keep their members
    /// (each member's own moments).
    pub fn forecast_examples(&self, examples: &[Example]) -> Vec<Forecast> {
        let ensemble = matches!(self.method, Method::Ensemble);
        let modes = self.params.config().modes;
        self.samples(examples)
            .into_iter()
            .map(|samples| {
                let moments = combine(&samples);
                let members = if ensemble {
                    samples.iter().map(|s| (0..PRED_LEN).map(|k| s.moments(k)).collect()).collect()
                } else {
                    Vec::new()
                };
                // The samples' modes moved (not copied) into the mixture; MC dropout's
                // passes are copies of the same modes.
                let passes = if ensemble { 0 } else { samples.len() };
                let n = samples.len() as f64;
                let components = samples
                    .into_iter()
                    .flat_map(|s| s.modes.into_iter().map(move |(w, steps)| Component { weight: w / n, steps }))
                    .collect();
                Forecast { members, components, modes, passes, ..moments }
            })
            .collect()
    }
}

/// Mixture moments of the samples of one window, step by step: over the samples'
/// own moments (their modes' mixture), the mean, aleatoric, epistemic and predictive
/// covariances; the sensing covariance their mean.
fn combine(samples: &[Sample]) -> Forecast {
    let steps = (0..PRED_LEN)
        .map(|k| {
            let (means, covs): (Vec<[f64; 2]>, Vec<Cov2>) = samples.iter().map(|s| s.moments(k)).unzip();
            let mm = mixture_moments(&means, &covs);
            let n = samples.len() as f64;
            let sensing = samples.iter().fold(Cov2::ZERO, |acc, s| acc + s.sensing[k]).scale(1.0 / n);
            StepForecast {
                mean: mm.mean,
                aleatoric: mm.aleatoric,
                epistemic: mm.epistemic,
                predictive: mm.predictive,
                sensing,
            }
        })
        .collect();
    Forecast::new(steps, true)
}

impl Forecaster for NetworkForecaster {
    fn name(&self) -> &str {
        &self.name
    }

    fn forecast(&self, obs: &Observation) -> Forecast {
        self.forecast_batch(std::slice::from_ref(obs)).remove(0)
    }

    fn forecast_batch(&self, obs: &[Observation]) -> Vec<Forecast> {
        let examples: Vec<Example> = obs.iter().map(Example::from_observation).collect();
        let mut forecasts = self.forecast_examples(&examples);
        if let Some(gate) = &self.sensing_gate {
            for (o, f) in obs.iter().zip(&mut forecasts) {
                if !gate.head_serves(o.r_level.percent(), o.filter.q) {
                    for (s, c) in f.steps.iter_mut().zip(o.future_sensing_cov(PRED_LEN)) {
                        s.sensing = c;
                    }
                }
            }
        }
        forecasts
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uncertainty::Cov2;

    fn example(v: [f64; 2]) -> Example {
        let positions: Vec<[f64; 2]> = (0..8).map(|k| [v[0] * 0.4 * k as f64, v[1] * 0.4 * k as f64]).collect();
        Example::new(&positions, &[Cov2::isotropic(0.1); 8], v, positions[7])
    }

    #[test]
    fn the_head_serves_over_the_longest_run_of_levels_within_the_gate() {
        let row = |q_factor: f64, rel: &[f64]| SensingCheckRow {
            q_factor,
            levels: SENSING_CHECK_PERCENT.iter().zip(rel).map(|(&p, &r)| [p, r]).collect(),
        };
        // 2 and 3 % fail, 4 to 20 % pass: the head serves from 4 to 20 %.
        assert_eq!(row(1.0, &[0.9, 0.3, 0.15, 0.1, 0.05, 0.04, 0.05, 0.1]).head_range(0.15), 4.0..=20.0);
        // A pass at 2 % cut off by a failure at 3 %, a longer run from 5 to 10 %.
        let r = row(1.0, &[0.1, 0.3, 0.2, 0.1, 0.1, 0.1, 0.16, 0.1]).head_range(0.15);
        assert_eq!(r, 5.0..=10.0);
        assert!(!r.contains(&2.0) && !r.contains(&20.0) && r.contains(&7.5));
        // Nothing passes: the filter serves at every level.
        let none = row(1.0, &[0.5; 8]).head_range(0.15);
        assert!(none.is_empty() && !none.contains(&5.0));
        // By q: the nearest checked q within a factor sqrt 2 speaks; beyond the checked
        // qs the filter serves.
        let check = SensingCheck {
            gate: 0.15,
            q: 0.04,
            rows: vec![row(0.5, &[0.5; 8]), row(1.0, &[0.9, 0.3, 0.15, 0.1, 0.05, 0.04, 0.05, 0.1])],
            windows: 10,
        };
        let check = SensingGate::checked(&check);
        assert!(check.head_serves(5.0, 0.04) && check.head_serves(5.0, 0.055) && !check.head_serves(3.0, 0.04));
        assert!(!check.head_serves(5.0, 0.025), "nearer 0.5 x, which fails everywhere");
        assert!(!check.head_serves(5.0, 0.06) && !check.head_serves(5.0, 0.013), "beyond the checked qs");
        let gate = SensingGate::Levels(2.0..=20.0);
        assert!(gate.head_serves(2.0, 1.0) && !gate.head_serves(1.0, 0.04));
    }

    #[test]
    fn untrained_networks_forecast_constant_velocity() {
        let params = Params::init(NetConfig { members: 3, ..Default::default() }, &[1, 2, 3]);
        let f = NetworkForecaster::new(params, Method::Ensemble, "ensemble", 0);
        let ex = example([1.0, 0.5]);
        let out = f.forecast_examples(std::slice::from_ref(&ex)).remove(0);
        for (k, s) in out.steps.iter().enumerate() {
            let t = 0.4 * (k + 1) as f64;
            assert!(
                (s.mean[0] - (ex.origin[0] + t)).abs() < 1e-5 && (s.mean[1] - (ex.origin[1] + 0.5 * t)).abs() < 1e-5
            );
            // Identical heads: no epistemic spread, predictive sigma 0.5 m, sensing 0.3 m.
            assert!(s.epistemic.trace() < 1e-10);
            assert!((s.predictive.xx - 0.25).abs() < 1e-5 && (s.sensing.yy - 0.09).abs() < 1e-5);
        }
    }

    /// A network of several modes, as an ensemble or under MC dropout: M x K (or B x K)
    /// components whose weights sum to 1, whose weighted means are the forecast's mean,
    /// and whose spread about each sample's own mean is aleatoric (SPEC's decomposition).
    #[test]
    fn several_modes_pool_into_the_mixture_and_its_moments() {
        for (members, method) in [(2, Method::Ensemble), (1, Method::Dropout { p: 0.3, passes: 4 })] {
            let config = NetConfig { members, modes: 3, speed_floor_mps: 0.5, still_mode: true, ..Default::default() };
            let mut params = Params::init(config, &[7, 8][..members]);
            params.fill("head.w", 0.03).unwrap();
            let mut ex = example([1.0, 0.3]);
            ex.id = 5;
            let f =
                NetworkForecaster::new(params, method, "m", 2).forecast_examples(std::slice::from_ref(&ex)).remove(0);
            let samples = if members == 2 { 2 } else { 4 };
            assert_eq!((f.components.len(), f.modes), (3 * samples, 3));
            assert!(f.is_multimodal());
            assert!((f.components.iter().map(|c| c.weight).sum::<f64>() - 1.0).abs() < 1e-12);
            for k in 0..PRED_LEN {
                let mean = f
                    .components
                    .iter()
                    .fold([0.0, 0.0], |a, c| [a[0] + c.weight * c.steps[k].0[0], a[1] + c.weight * c.steps[k].0[1]]);
                assert!((mean[0] - f.steps[k].mean[0]).abs() < 1e-9 && (mean[1] - f.steps[k].mean[1]).abs() < 1e-9);
                // The modes start apart: their spread shows as aleatoric, beyond their own covariances.
                let own = f.components.iter().fold(0.0, |a, c| a + c.weight * c.steps[k].1.trace());
                assert!(f.steps[k].aleatoric.trace() > own + 1e-6, "step {k}");
            }
            // An ensemble keeps its members' own moments (for the paper's NLL); dropout none.
            assert_eq!(f.members.len(), if members == 2 { 2 } else { 0 });
        }
    }

    #[test]
    fn dropout_with_p_zero_has_no_epistemic_variance() {
        let mut params = Params::init(NetConfig::default(), &[5]);
        // Give the head weights so that the output depends on the hidden state.
        params.fill("head.w", 0.05).unwrap();
        let ex = [example([1.0, 0.0]), example([0.3, -0.8])];
        let f0 = NetworkForecaster::new(params, Method::Dropout { p: 0.0, passes: 8 }, "dropout", 1);
        for fc in f0.forecast_examples(&ex) {
            for s in &fc.steps {
                assert!(s.epistemic.trace() < 1e-10, "{:?}", s.epistemic);
            }
        }
        let f5 = NetworkForecaster { method: Method::Dropout { p: 0.5, passes: 8 }, ..f0 };
        let spread: f64 = f5.forecast_examples(&ex).iter().map(|fc| fc.steps[11].epistemic.trace()).sum();
        assert!(spread > 1e-6, "dropout p = 0.5 should spread the passes: {spread}");
    }

    #[test]
    fn batched_members_equal_members_run_alone() {
        let all = Params::init(NetConfig { members: 3, ..Default::default() }, &[10, 11, 12]);
        let ex = vec![example([1.0, 0.2]), example([-0.4, 0.9])];
        let together = kernels::forward(&all, &[&ex, &ex, &ex], None);
        for m in 0..3 {
            let one = Params::init(NetConfig { members: 1, ..Default::default() }, &[10 + m as u64]);
            assert_eq!(one, all.members(m..m + 1), "member {m}'s parameters");
            let alone = kernels::forward(&one, &[&ex], None);
            // [P, M, B, 8]: member m's rows of every step.
            let part: Vec<f32> =
                (0..PRED_LEN).flat_map(|k| together[(k * 3 + m) * 16..(k * 3 + m + 1) * 16].to_vec()).collect();
            assert_eq!(alone, part, "member {m}");
        }
    }

    #[test]
    fn a_window_s_dropout_forecast_does_not_depend_on_its_batch() {
        let mut params = Params::init(NetConfig::default(), &[5]);
        params.fill("head.w", 0.05).unwrap();
        let f = NetworkForecaster::new(params, Method::Dropout { p: 0.5, passes: 6 }, "dropout", 3);
        let mut a = example([1.0, 0.0]);
        a.id = 11;
        let mut b = example([0.3, -0.8]);
        b.id = 12;
        let alone = f.forecast_examples(std::slice::from_ref(&b)).remove(0);
        let second = f.forecast_examples(&[a.clone(), b.clone()]).remove(1);
        let first = f.forecast_examples(&[b.clone(), a]).remove(0);
        assert_eq!(alone, second);
        assert_eq!(alone, first);
        // Another identity draws other masks.
        b.id = 13;
        assert_ne!(alone, f.forecast_examples(std::slice::from_ref(&b)).remove(0));
    }

    #[test]
    fn shrink_zero_gives_the_filter_s_mean_and_a_half_the_midpoint() {
        let mut params = Params::init(NetConfig { members: 2, ..Default::default() }, &[1, 2]);
        params.fill("head.w", 0.05).unwrap();
        let ex = example([1.0, 0.5]);
        let raw = NetworkForecaster::new(params.clone(), Method::Ensemble, "e", 0);
        let net = raw.forecast_examples(std::slice::from_ref(&ex)).remove(0);
        let zero = NetworkForecaster {
            shrink: Some(Shrink::uniform([0.0; PRED_LEN])),
            ..NetworkForecaster::new(params.clone(), Method::Ensemble, "e", 0)
        };
        let z = zero.forecast_examples(std::slice::from_ref(&ex)).remove(0);
        let half = NetworkForecaster {
            shrink: Some(Shrink::uniform([0.5; PRED_LEN])),
            ..NetworkForecaster::new(params, Method::Ensemble, "e", 0)
        };
        let h = half.forecast_examples(std::slice::from_ref(&ex)).remove(0);
        for k in 0..PRED_LEN {
            let t = 0.4 * (k + 1) as f64;
            let kf = [ex.origin[0] + t, ex.origin[1] + 0.5 * t];
            assert!((z.steps[k].mean[0] - kf[0]).abs() < 1e-5 && (z.steps[k].mean[1] - kf[1]).abs() < 1e-5);
            assert!(z.steps[k].epistemic.trace() < 1e-12, "members agree once shrunk to the filter");
            for (i, base) in kf.iter().enumerate() {
                let want = base + 0.5 * (net.steps[k].mean[i] - base);
                assert!((h.steps[k].mean[i] - want).abs() < 1e-5);
            }
        }
        assert!((net.steps[11].mean[1] - (ex.origin[1] + 0.5 * 4.8)).abs() > 1e-3, "the head moves the mean");
    }

    /// With several modes the shrink moves each member's mixture as a whole: its mean is
    /// shrunk as one mode's would be, and its modes keep their offsets from that mean.
    #[test]
    fn the_shrink_moves_a_member_s_modes_together() {
        let config = NetConfig { members: 2, modes: 3, speed_floor_mps: 0.5, still_mode: true, ..Default::default() };
        let mut params = Params::init(config, &[3, 4]);
        params.fill("head.w", 0.04).unwrap();
        let ex = example([1.0, 0.5]);
        let net = NetworkForecaster::new(params.clone(), Method::Ensemble, "e", 0)
            .forecast_examples(std::slice::from_ref(&ex))
            .remove(0);
        for factor in [0.0, 0.5] {
            let shrunk = NetworkForecaster {
                shrink: Some(Shrink::uniform([factor; PRED_LEN])),
                ..NetworkForecaster::new(params.clone(), Method::Ensemble, "e", 0)
            };
            let f = shrunk.forecast_examples(std::slice::from_ref(&ex)).remove(0);
            for k in 0..PRED_LEN {
                let t = 0.4 * (k + 1) as f64;
                let kf = [ex.origin[0] + t, ex.origin[1] + 0.5 * t];
                for (i, base) in kf.iter().enumerate() {
                    let want = base + factor * (net.steps[k].mean[i] - base);
                    assert!((f.steps[k].mean[i] - want).abs() < 1e-5, "factor {factor}, step {k}");
                }
                // Member m's modes are components 3 m .. 3 m + 3: their offsets from their
                // member's mean are the unshrunk network's.
                for m in 0..2 {
                    let mean_of = |fc: &Forecast| {
                        fc.components[3 * m..3 * m + 3].iter().fold([0.0, 0.0], |a, c| {
                            [a[0] + 2.0 * c.weight * c.steps[k].0[0], a[1] + 2.0 * c.weight * c.steps[k].0[1]]
                        })
                    };
                    let (a, b) = (mean_of(&net), mean_of(&f));
                    for j in 3 * m..3 * m + 3 {
                        for i in 0..2 {
                            let (before, after) =
                                (net.components[j].steps[k].0[i] - a[i], f.components[j].steps[k].0[i] - b[i]);
                            assert!((before - after).abs() < 1e-9, "factor {factor}, step {k}, mode {j}");
                        }
                    }
                }
            }
            assert!(
                (net.components[1].steps[11].0[0] - net.components[2].steps[11].0[0]).abs() > 1e-3,
                "the modes are apart"
            );
        }
    }
}
