//! Fitting a forecaster to data it was not trained on, on validation windows only
//! (SPEC 3 and 7): the shrink of a network's correction toward the filter's forecast
//! ("never worse than the filter"), and offline recalibration per horizon step (a
//! covariance scale that makes the 1-sigma region cover 39.3 %, then split-conformal
//! radii per nominal level).
//!
//! Both are fitted over several sensing conditions at once
//! ([`MeasurementNoise::TUNING`]: the paper's matched white noise, clean tracks,
//! weaker white noise and correlated noise), because real sensors do not give the
//! white noise at the told level that the simulation gives.

use crate::data::{Window, PRED_LEN};
use crate::filter::{MeasurementNoise, RLevel};
use crate::forecast::{Forecast, Forecaster, KalmanBaseline, Observation, Pipeline, Sensing};
use crate::metrics::{conformal_radii2, MetricsAccumulator};
use crate::model::forecaster::{
    nis_bin, SensingCheck, SensingCheckRow, Shrink, NIS_EDGES, SENSING_CHECK_PERCENT, SENSING_CHECK_Q_FACTORS,
    SENSING_GATE,
};

/// At most this many validation windows (evenly spaced) fit the offline recalibration,
/// as many as early stopping uses.
pub const CALIBRATION_WINDOWS: usize = 2000;

/// Base seed of the noise of the tuning conditions (apart from evaluation's).
pub const TUNING_SEED: u64 = 9;

/// The R levels the filter is told when the shrink is fitted.
pub const SHRINK_R_PERCENT: [f64; 3] = [2.0, 5.0, 10.0];

/// The sensing conditions for fitting: each of [`MeasurementNoise::TUNING`] at the told level.
pub fn tuning_conditions(q: f64, r_level: RLevel) -> Vec<Sensing> {
    MeasurementNoise::TUNING
        .iter()
        .map(|&noise| {
            Sensing::new(q, r_level, TUNING_SEED).expect("q and R level checked by the caller").with_noise(noise)
        })
        .collect()
}

/// Fewer validation forecasts than this in a consistency bin: the bin takes the factors
/// fitted on all bins together.
pub const MIN_BIN_WINDOWS: usize = 200;

/// Fewer forecasts than this in a (scene, condition) group of a bin: the group does not
/// count in that bin's worst case.
pub const MIN_GROUP_WINDOWS: usize = 50;

/// Per group, per step: `[sum d.e, sum d.d, sum e.e]` with `d` the network's correction
/// to the filter's forecast and `e` the filter's error.
type GroupSums = Vec<[[f64; 3]; PRED_LEN]>;

/// The factor `s` in [0, 1] with the lowest pooled squared error among those that
/// leave no group worse than the filter, for groups with sums `[d.e, d.d, e.e]`
/// (`mse_g(s) = ee - 2 s de + s^2 dd`, the filter's at `s = 0`). Each group allows
/// `[0, 2 de / dd]`, so the answer is the pooled least-squares factor `sum de / sum dd`
/// clipped to the smallest of those bounds (0 where some group loses at every `s`).
fn constrained_factor(groups: &[[f64; 3]]) -> f64 {
    let (de, dd): (f64, f64) = groups.iter().fold((0.0, 0.0), |(a, b), g| (a + g[0], b + g[1]));
    if groups.is_empty() || dd <= 0.0 {
        return 0.0;
    }
    let bound = groups.iter().filter(|g| g[1] > 0.0).map(|[de, dd, _]| (2.0 * de / dd).max(0.0)).fold(1.0f64, f64::min);
    (de / dd).clamp(0.0, bound)
}

/// The shrink toward the filter ("never worse than the filter"): per bin of the
/// filter's consistency ([`Observation::nis`], edges [`NIS_EDGES`]) and per future
/// step, the factor `s` in [0, 1] for `mean = kf + s (network - kf)` (`kf` the filter's
/// own forecast) with the lowest squared error over the validation windows among the
/// factors that leave no validation group worse than the filter (a group: one scene of
/// the windows under one tuning condition, the filter told 2, 5 and 10 %). Where the
/// correction hurts some group at every `s`, the factor is 0 and the forecast is the
/// filter's. `network` must forecast without a shrink.
pub fn fit_shrink(network: &dyn Forecaster, windows: &[Window], q: f64, threads: usize) -> Shrink {
    fit_shrink_parts(&[(network, windows)], q, threads)
}

/// Measures a network's sensing head against the filter's own future sensing
/// covariance on validation windows, told each q of [`SENSING_CHECK_Q_FACTORS`] (times
/// the training q `q`) and each R level of [`SENSING_CHECK_PERCENT`] (measurements
/// simulated at the told level, as eval does): the relative error `sensing_rel_rmse`
/// of each, which says where the head serves. `network` must serve its head everywhere
/// (`sensing_gate: None`).
pub fn check_sensing(network: &dyn Forecaster, windows: &[Window], q: f64, threads: usize) -> SensingCheck {
    let rows = SENSING_CHECK_Q_FACTORS
        .iter()
        .map(|&q_factor| {
            let levels = SENSING_CHECK_PERCENT
                .iter()
                .map(|&p| {
                    let level = RLevel::from_percent(p).expect("valid level");
                    let sensing =
                        Sensing::new(q * q_factor, level, TUNING_SEED).expect("q and R level checked by the caller");
                    let pipeline = Pipeline::new(network, &sensing).threads(threads);
                    [p, pipeline.evaluate_sensing(windows).finish().sensing_rel_rmse.unwrap_or(f64::INFINITY)]
                })
                .collect();
            SensingCheckRow { q_factor, levels }
        })
        .collect();
    SensingCheck { gate: SENSING_GATE, q, rows, windows: windows.len() }
}

/// [`fit_shrink`] over several (network, windows) parts at once, every scene of every
/// part a group: for cross-fitting, each part a network on a scene it never saw (a
/// `loo` model on its own test scene), so that the factors say how much of a
/// correction carries over to a new place.
pub fn fit_shrink_parts(parts: &[(&dyn Forecaster, &[Window])], q: f64, threads: usize) -> Shrink {
    let bins = NIS_EDGES.len() + 1;
    let mut scenes: Vec<&str> =
        parts.iter().flat_map(|(_, ws)| ws.iter().map(|w| crate::data::scene_of_file(&w.file))).collect();
    scenes.sort_unstable();
    scenes.dedup();
    let conditions = MeasurementNoise::TUNING.len();
    let n_groups = scenes.len() * conditions;
    // Per bin (the last entry: all bins together), per group: the sums and the count.
    let mut sums: Vec<GroupSums> = vec![vec![[[0.0; 3]; PRED_LEN]; n_groups]; bins + 1];
    let mut counts = vec![vec![0usize; n_groups]; bins + 1];
    for p in SHRINK_R_PERCENT {
        let level = RLevel::from_percent(p).expect("valid level");
        for ((c, sensing), (network, windows)) in
            tuning_conditions(q, level).iter().enumerate().flat_map(|c| parts.iter().map(move |p| (c, p)))
        {
            let per = Pipeline::new(*network, sensing).threads(threads).map(
                windows,
                |w: &Window, o: &Observation, f: &Forecast| {
                    let kf = KalmanBaseline.forecast(o);
                    let mut nd = [[0.0f64; 3]; PRED_LEN];
                    for (k, ((net, base), truth)) in f.steps.iter().zip(&kf.steps).zip(w.future()).enumerate() {
                        let d = [net.mean[0] - base.mean[0], net.mean[1] - base.mean[1]];
                        let e = [truth[0] - base.mean[0], truth[1] - base.mean[1]];
                        nd[k] = [d[0] * e[0] + d[1] * e[1], d[0] * d[0] + d[1] * d[1], e[0] * e[0] + e[1] * e[1]];
                    }
                    let scene = crate::data::scene_of_file(&w.file);
                    (nis_bin(&NIS_EDGES, o.nis()), scenes.iter().position(|s| *s == scene).unwrap_or(0), nd)
                },
            );
            for (b, scene, nd) in per {
                let g = scene * conditions + c;
                for i in [b, bins] {
                    counts[i][g] += 1;
                    for (acc, v) in sums[i][g].iter_mut().zip(&nd) {
                        for j in 0..3 {
                            acc[j] += v[j];
                        }
                    }
                }
            }
        }
    }
    let factors_of = |i: usize| -> [f64; PRED_LEN] {
        std::array::from_fn(|k| {
            let groups: Vec<[f64; 3]> =
                (0..n_groups).filter(|&g| counts[i][g] >= MIN_GROUP_WINDOWS).map(|g| sums[i][g][k]).collect();
            constrained_factor(&groups)
        })
    };
    let pooled = factors_of(bins);
    let windows: Vec<usize> = (0..bins).map(|b| counts[b].iter().sum()).collect();
    let factors = (0..bins).map(|b| if windows[b] >= MIN_BIN_WINDOWS { factors_of(b) } else { pooled }).collect();
    Shrink { nis_edges: NIS_EDGES.to_vec(), factors, windows }
}

/// Offline recalibration of a forecaster at one told R level: Mondrian by the filter's
/// consistency bin ([`NIS_EDGES`]) and horizon step.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    /// Upper edges of the consistency bins (the last bin is open above).
    pub nis_edges: Vec<f64>,
    /// Per bin and step, the factor on the predictive covariance (aleatoric and
    /// epistemic alike) that makes its 1-sigma ellipse cover 39.3 % of the calibration
    /// points of that bin (bins with few points take the factor of all bins).
    pub scale: Vec<[f64; PRED_LEN]>,
    /// Per step, split-conformal squared radii per nominal level, relative to the
    /// scaled covariance.
    pub radii2: Vec<[f64; 9]>,
}

/// Per window: its consistency and the squared Mahalanobis radius of every future point
/// under the predictive covariance.
fn step_radii2(
    forecaster: &dyn Forecaster,
    windows: &[Window],
    sensing: &Sensing,
    threads: usize,
) -> Vec<(f64, [f64; PRED_LEN])> {
    Pipeline::new(forecaster, sensing).threads(threads).map(windows, |w: &Window, o: &Observation, f: &Forecast| {
        let mut r = [f64::NAN; PRED_LEN];
        for (k, v) in f.radii2(w.future(), o.id).into_iter().enumerate() {
            r[k] = v;
        }
        (o.nis(), r)
    })
}

/// The `ceil((n + 1) a)`-th smallest of sorted values.
fn quantile_sorted(v: &[f64], a: f64) -> f64 {
    let n = v.len();
    v[(((n + 1) as f64 * a).ceil() as usize).clamp(1, n) - 1]
}

/// Fits the offline recalibration of `forecaster` at the told level of `sensing` on
/// validation windows under every tuning condition; `None` without windows or
/// uncertainty.
pub fn fit_calibration(
    forecaster: &dyn Forecaster,
    windows: &[Window],
    sensing: &Sensing,
    threads: usize,
) -> Option<Calibration> {
    let bins = NIS_EDGES.len() + 1;
    // Per step: (bin, radius^2) of every calibration point.
    let mut points: Vec<Vec<(usize, f64)>> = vec![Vec::new(); PRED_LEN];
    for cond in tuning_conditions(sensing.q, sensing.r_level) {
        for (nis, r) in step_radii2(forecaster, windows, &cond, threads) {
            let b = nis_bin(&NIS_EDGES, nis);
            for (k, v) in r.iter().enumerate().filter(|(_, v)| v.is_finite()) {
                points[k].push((b, *v));
            }
        }
    }
    let one_sigma = 1.0 - (-0.5f64).exp();
    let mut scale = vec![[1.0; PRED_LEN]; bins];
    let mut radii2 = Vec::with_capacity(PRED_LEN);
    for (k, pts) in points.iter().enumerate() {
        if pts.is_empty() {
            return None;
        }
        let mut all: Vec<f64> = pts.iter().map(|p| p.1).collect();
        all.sort_by(f64::total_cmp);
        let pooled = quantile_sorted(&all, one_sigma);
        for (b, row) in scale.iter_mut().enumerate() {
            let mut v: Vec<f64> = pts.iter().filter(|p| p.0 == b).map(|p| p.1).collect();
            v.sort_by(f64::total_cmp);
            // The 1-sigma radius^2 of a calibrated Gaussian is 1.
            let q = if v.len() >= MIN_BIN_WINDOWS { quantile_sorted(&v, one_sigma) } else { pooled };
            row[k] = if q > 0.0 { q } else { 1.0 };
        }
        let scaled: Vec<f64> = pts.iter().map(|(b, x)| x / scale[*b][k]).collect();
        radii2.push(conformal_radii2(&scaled)?);
    }
    Some(Calibration { nis_edges: NIS_EDGES.to_vec(), scale, radii2 })
}

impl Calibration {
    /// A metrics accumulator that counts coverage with these radii.
    pub fn accumulator(&self) -> MetricsAccumulator {
        MetricsAccumulator::with_step_recalibration(self.radii2.clone())
    }

    /// The calibrated forecast of an observation: predictive covariances scaled per
    /// step by the factors of the observation's consistency bin.
    pub fn apply(&self, obs: &Observation, mut f: Forecast) -> Forecast {
        if f.has_uncertainty {
            let b = nis_bin(&self.nis_edges, obs.nis());
            for (k, c) in self.scale[b.min(self.scale.len() - 1)].into_iter().enumerate().take(f.steps.len()) {
                f.scale_step(k, c);
            }
        }
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::scenarios::Scenario;
    use crate::data::windows_of;
    use crate::forecast::StepForecast;
    use crate::uncertainty::Cov2;

    /// The filter's mean with a fixed, far too small isotropic covariance.
    struct Overconfident;
    impl Forecaster for Overconfident {
        fn name(&self) -> &str {
            "overconfident"
        }
        fn forecast(&self, obs: &Observation) -> Forecast {
            let kf = KalmanBaseline.forecast(obs);
            let steps =
                kf.steps.iter().map(|s| StepForecast::gaussian(s.mean, Cov2::isotropic(1e-4), s.sensing)).collect();
            Forecast::new(steps, true)
        }
    }

    #[test]
    fn calibration_makes_one_sigma_cover_39_percent_on_its_own_points() {
        let w = windows_of(&Scenario::TurnLeft.tracks(3));
        let sensing = Sensing::new(0.04, RLevel::from_percent(5.0).unwrap(), 1).unwrap();
        let cal = fit_calibration(&Overconfident, &w, &sensing, 2).unwrap();
        // Errors of metres against a 1 cm sigma: the scale is large and grows with the horizon.
        for row in &cal.scale {
            assert!(row[0] > 10.0 && row[11] > row[0], "{:?}", cal.scale);
        }
        // On the tuning conditions themselves, the calibrated 1-sigma coverage is 39.3 %
        // up to the conformal rank rounding, and the recalibrated levels are nominal.
        let mut acc = cal.accumulator();
        for cond in tuning_conditions(sensing.q, sensing.r_level) {
            for r in
                Pipeline::new(&Overconfident, &cond).map(&w, |w, o, f| (cal.apply(o, f.clone()), w.future().to_vec()))
            {
                acc.add(&r.0, &r.1);
            }
        }
        let m = acc.finish();
        assert!((m.picp_pred.unwrap() - 0.393).abs() < 0.03, "{:?}", m.picp_pred);
        assert!(m.mace_recal.unwrap() < 0.02, "{:?}", m.mace_recal);
        assert!(m.mace.unwrap() > 0.0);
    }

    #[test]
    fn shrink_is_near_zero_for_a_correction_that_does_not_help() {
        struct Offset(f64);
        impl Forecaster for Offset {
            fn name(&self) -> &str {
                "offset"
            }
            fn forecast(&self, obs: &Observation) -> Forecast {
                let mut kf = KalmanBaseline.forecast(obs);
                kf.steps.iter_mut().for_each(|s| s.mean[1] += self.0);
                kf
            }
        }
        let w = windows_of(&Scenario::WalkNormal.tracks(3));
        // A constant sideways offset does not correlate with the filter's errors on
        // straight walks: the fitted shrink is near 0.
        let s = fit_shrink(&Offset(0.5), &w, 0.04, 2);
        assert!(s.factors.iter().flatten().all(|&x| x < 0.2), "{s:?}");
        assert_eq!(s.windows.iter().sum::<usize>(), w.len() * SHRINK_R_PERCENT.len() * MeasurementNoise::TUNING.len());
    }

    #[test]
    fn the_factor_leaves_no_group_worse_than_the_filter() {
        // One group gains from the whole correction, one loses from any of it: 0.
        assert_eq!(constrained_factor(&[[1.0, 1.0, 4.0], [-0.5, 1.0, 4.0]]), 0.0);
        // mse_a(s) = 4 - 2s + s^2 (no worse than 4 up to s = 2), mse_b(s) = 4 - s + s^2
        // (up to s = 1): the pooled optimum 1.5 / 2 = 0.75 is allowed.
        assert!((constrained_factor(&[[1.0, 1.0, 4.0], [0.5, 1.0, 4.0]]) - 0.75).abs() < 1e-12);
        // mse_b(s) = 4 - 0.4 s + s^2 allows only s <= 0.4, below the pooled 0.7.
        assert!((constrained_factor(&[[1.0, 1.0, 4.0], [0.2, 1.0, 4.0]]) - 0.4).abs() < 1e-12);
        assert_eq!(constrained_factor(&[[2.0, 1.0, 4.0]]), 1.0);
        assert_eq!(constrained_factor(&[]), 0.0);
    }
}
