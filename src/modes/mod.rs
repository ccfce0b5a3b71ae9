//! Several futures: a forecast's predictive distribution as a weighted mixture of
//! paths ([`Component`]s: the modes of every member pooled), and what is measured on
//! it.
//!
//! - The highest-density region (HDR) level of a truth `y` at one step,
//!   `u(y) = P_X(p(X) >= p(y))` for `X` drawn from the step's mixture: `y` lies in the
//!   HDR of mass `a` iff `u(y) <= a`. For one Gaussian it is exactly the chi-square(2)
//!   CDF of the squared Mahalanobis radius, `1 - exp(-r^2 / 2)`; for a mixture it is
//!   estimated from [`HDR_DRAWS`] draws seeded by the window's identity and the step.
//! - Sampled paths: a component drawn by its weight, then `mu_t + L_t z` with one
//!   standard normal `z` shared by the 12 steps (`L_t` the Cholesky factor), so that a
//!   path moves as a whole; draw `j` of a window from an RNG seeded by the window's
//!   identity and `j`, so that the paths depend on neither the batch nor the thread.
//! - The best-of-N scores of a window's paths and modes ([`PathScores`]): minADE and
//!   minFDE of the sampled paths and of at most N mode means that stand for the
//!   mixture ([`representative_modes`]), the FDE of the best
//!   mode plus `(1 - p)^2` (Argoverse 2's brier-minFDE), the truth's negated log-density
//!   under a Gaussian kernel density estimate of the paths per step (Scott's bandwidth,
//!   clipped at -20, as Trajectron++ reports it), and the NLL under the mixture itself.

mod packed;

use crate::data::splitmix64;
use crate::uncertainty::{outer_ellipse, Cov2};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

/// One component of a forecast's mixture: a path of 12 Gaussians, independent given
/// the component, and its weight.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Component {
    /// The component's share of the forecast's mass (the weights of a forecast sum to 1).
    pub weight: f64,
    /// Per future step: the mean (m) and the predictive covariance (m^2).
    pub steps: Vec<([f64; 2], Cov2)>,
}

/// Draws per window and step from which a mixture's HDR level is estimated.
pub const HDR_DRAWS: usize = 512;
/// The mass of a 2-D Gaussian's 1-sigma ellipse, `1 - exp(-1/2)`: the mass of a
/// mixture's "1-sigma" highest-density region.
pub const ONE_SIGMA_MASS: f64 = 0.393_469_340_287_366_6;
/// Paths drawn per window by default (`eval --samples`): the field's best-of-20.
pub const DEFAULT_SAMPLES: usize = 20;
/// The most paths drawn per window (`--samples`, Python's `samples(n)`).
pub const MAX_SAMPLES: usize = 10_000;

/// `samples` paths per window are at most [`MAX_SAMPLES`].
pub fn check_samples(samples: usize) -> Result<(), crate::ParamError> {
    if samples > MAX_SAMPLES {
        return Err(crate::ParamError::Invalid(format!(
            "`samples` must be 0 to {MAX_SAMPLES} paths per window, got {samples}"
        )));
    }
    Ok(())
}
/// A window misses when its best path ends further than this from the truth (m).
pub const MISS_DISTANCE_M: f64 = 2.0;
/// The floor of the kernel density estimate's log-density (Trajectron++'s clip).
pub const KDE_LOG_DENSITY_FLOOR: f64 = -20.0;

const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// A 2-D Gaussian ready to evaluate: its inverse and normaliser found once.
#[derive(Clone, Copy, Debug)]
struct Gaussian {
    mean: [f64; 2],
    inv: Cov2,
    log_norm: f64,
}

impl Gaussian {
    fn new(mean: [f64; 2], cov: Cov2) -> Option<Self> {
        let det = cov.det();
        if !(det > 0.0 && cov.xx > 0.0) {
            return None;
        }
        Some(Gaussian { mean, inv: cov.inverse()?, log_norm: -LN_2PI - 0.5 * det.ln() })
    }

    fn log_density(&self, y: [f64; 2]) -> f64 {
        let d = [y[0] - self.mean[0], y[1] - self.mean[1]];
        self.log_norm - 0.5 * self.inv.quad(d)
    }
}

/// `log sum_i exp(v_i)` without overflow; minus infinity for no terms.
fn log_sum_exp(values: impl Iterator<Item = f64> + Clone) -> f64 {
    let top = values.clone().fold(f64::NEG_INFINITY, f64::max);
    if !top.is_finite() {
        return top;
    }
    top + values.map(|v| (v - top).exp()).sum::<f64>().ln()
}

/// A step of a mixture, ready to evaluate and draw from: per component its log weight,
/// its Gaussian and its Cholesky factor.
struct StepMixture {
    parts: Vec<(f64, Gaussian, (f64, f64, f64))>,
    /// Cumulative weights, for drawing a component.
    cumulative: Vec<f64>,
}

impl StepMixture {
    /// Step `k` of `components`, each covariance mapped through `widen` first.
    fn new(components: &[Component], k: usize, widen: impl Fn(Cov2) -> Cov2) -> Self {
        let mut parts = Vec::with_capacity(components.len());
        let mut cumulative = Vec::with_capacity(components.len());
        let mut total = 0.0;
        for c in components.iter().filter(|c| c.weight > 0.0) {
            let (mean, cov) = c.steps[k];
            let cov = regularised(widen(cov));
            if let Some(g) = Gaussian::new(mean, cov) {
                total += c.weight;
                parts.push((c.weight.ln(), g, cholesky_psd(cov)));
                cumulative.push(total);
            }
        }
        StepMixture { parts, cumulative }
    }

    fn log_density(&self, y: [f64; 2]) -> f64 {
        let total = self.cumulative.last().copied().unwrap_or(1.0).ln();
        log_sum_exp(self.parts.iter().map(|(lw, g, _)| lw + g.log_density(y))) - total
    }

    /// One draw: a component by its weight, then its Gaussian; with the component's
    /// index among `parts`.
    fn draw<R: Rng + ?Sized>(&self, rng: &mut R) -> (usize, [f64; 2]) {
        let i = pick(&self.cumulative, rng.random::<f64>());
        let (_, g, l) = self.parts[i];
        let z: [f64; 2] = [rng.sample(StandardNormal), rng.sample(StandardNormal)];
        (i, shift(g.mean, l, z))
    }
}

/// The most modes the displays draw for one forecast.
pub const DRAWN_MODES: usize = 8;
/// The least weight of a mode the displays draw.
pub const DRAWN_MODE_WEIGHT: f64 = 0.02;
/// The most components [`representative_modes`] chooses among (the heaviest of a larger
/// mixture), so that its cost stays linear in the mixture's size.
pub const MODE_CANDIDATES: usize = 256;
/// Components whose mean paths lie closer than this (m, mean over the steps: half a
/// pedestrian's shoulder width) are one future to the displays.
pub const DRAWN_MODES_APART_M: f64 = 0.25;

/// The modes a display draws, by decreasing weight: at most [`DRAWN_MODES`] futures
/// that stand for the mixture (the weighted k-medoids of [`representative_modes`], none
/// within [`DRAWN_MODES_APART_M`] of another), each the merge ([`merge_components`]) of
/// the components nearest to it (an ensemble's members' copies of one mode: its weight
/// is then the mass of that future, not one member's share of it), none lighter than
/// [`DRAWN_MODE_WEIGHT`].
pub fn drawn_modes(components: &[Component]) -> Vec<Component> {
    let chosen = choose_modes(components, DRAWN_MODES, DRAWN_MODES_APART_M);
    let mut groups: Vec<Vec<&Component>> = vec![Vec::new(); chosen.len()];
    for c in components {
        let nearest = (0..chosen.len())
            .min_by(|&a, &b| {
                path_distance(c, &components[chosen[a]]).total_cmp(&path_distance(c, &components[chosen[b]]))
            })
            .unwrap_or(0);
        if let Some(g) = groups.get_mut(nearest) {
            g.push(c);
        }
    }
    let mut modes: Vec<Component> = groups.iter().filter(|g| !g.is_empty()).map(|g| merge_components(g)).collect();
    modes.retain(|c| c.weight >= DRAWN_MODE_WEIGHT);
    modes.sort_by(|a, b| b.weight.total_cmp(&a.weight));
    modes
}

/// Components merged into one: their summed weight, per step their weighted mean and the
/// covariance about it (their own covariances and their means' spread); equal shares
/// where their weights are all zero. One component merges into itself.
pub fn merge_components(copies: &[&Component]) -> Component {
    let weight: f64 = copies.iter().map(|c| c.weight).sum();
    let share = |c: &Component| if weight > 0.0 { c.weight / weight } else { 1.0 / copies.len() as f64 };
    let steps = (0..copies.iter().map(|c| c.steps.len()).min().unwrap_or(0))
        .map(|t| {
            let mean = copies.iter().fold([0.0, 0.0], |acc, c| {
                let (m, w) = (c.steps[t].0, share(c));
                [acc[0] + w * m[0], acc[1] + w * m[1]]
            });
            let parts = copies.iter().map(|c| (share(c), c.steps[t].0, c.steps[t].1));
            (mean, crate::uncertainty::spread_about(parts, mean))
        })
        .collect();
    Component { weight, steps }
}

/// The index of the first cumulative weight above `u` times the total.
fn pick(cumulative: &[f64], u: f64) -> usize {
    let target = u * cumulative.last().copied().unwrap_or(0.0);
    cumulative.partition_point(|&c| c <= target).min(cumulative.len().saturating_sub(1))
}

/// `mean + L z` for the Cholesky factor `L = [[l11, 0], [l21, l22]]`.
fn shift(mean: [f64; 2], (l11, l21, l22): (f64, f64, f64), z: [f64; 2]) -> [f64; 2] {
    [mean[0] + l11 * z[0], mean[1] + l21 * z[0] + l22 * z[1]]
}

/// The covariance with a floor of 1e-12 m^2 on its eigenvalues' scale, so that a point
/// forecast's zero covariance still has a density.
fn regularised(cov: Cov2) -> Cov2 {
    if cov.det() > 1e-24 && cov.xx > 0.0 {
        cov
    } else {
        cov + Cov2::new(1e-12, 0.0, 1e-12)
    }
}

/// The Cholesky factor `(l11, l21, l22)` of a positive semi-definite covariance (zero
/// where a direction has no variance).
pub fn cholesky_psd(cov: Cov2) -> (f64, f64, f64) {
    let l11 = cov.xx.max(0.0).sqrt();
    let l21 = if l11 > 0.0 { cov.xy / l11 } else { 0.0 };
    (l11, l21, (cov.yy - l21 * l21).max(0.0).sqrt())
}

/// The squared radius of the chi-square(2) region of mass `u`, `-2 ln(1 - u)`: a HDR
/// level on the scale of a Gaussian's squared Mahalanobis radius (infinite at 1).
pub fn level_radius2(u: f64) -> f64 {
    -2.0 * (1.0 - u.clamp(0.0, 1.0)).ln()
}

/// A window identity `id` mixed with a seed of the caller's: draws of other paths of
/// the same window (Python's `Forecasts.samples(n, seed)`).
pub fn reseeded(id: u64, seed: u64) -> u64 {
    splitmix64(id ^ splitmix64(seed ^ 0x005e_ed0f_0a7b))
}

/// The seed of draw `j` of the window with identity `id` (sampled paths).
fn path_seed(id: u64, j: usize) -> u64 {
    splitmix64(id ^ splitmix64(0x9a7e_5eed ^ j as u64))
}

/// The seed of the HDR draws of step `k` of the window with identity `id`.
fn hdr_seed(id: u64, k: usize) -> u64 {
    splitmix64(id ^ splitmix64(0x4d12_0000 ^ k as u64))
}

/// The HDR level of the truth `y` at step `k` of the mixture `components`: exact for
/// one component, else estimated from [`HDR_DRAWS`] draws seeded by the window's
/// identity `id` and the step. 1 where the mixture has no density.
pub fn hdr_level(components: &[Component], k: usize, y: [f64; 2], id: u64) -> f64 {
    hdr_level_of(components, k, y, id, |c| c)
}

/// [`hdr_level`] of the total region's mixture: each component's covariance replaced
/// by the tight outer ellipse of its Minkowski sum with the sensing ellipse `sensing`.
pub fn hdr_level_total(components: &[Component], sensing: Cov2, k: usize, y: [f64; 2], id: u64) -> f64 {
    hdr_level_of(components, k, y, id, |c| outer_ellipse(sensing, c))
}

fn hdr_level_of(components: &[Component], k: usize, y: [f64; 2], id: u64, widen: impl Fn(Cov2) -> Cov2) -> f64 {
    if let [one] = components {
        let (mean, cov) = one.steps[k];
        let cov = regularised(widen(cov));
        return 1.0 - (-0.5 * cov.mahalanobis2([y[0] - mean[0], y[1] - mean[1]])).exp();
    }
    let mix = StepMixture::new(components, k, widen);
    hdr_level_drawn(&mix, y, HDR_DRAWS, hdr_seed(id, k))
}

/// The HDR level of `y` estimated from `draws` draws of `mix` from `seed`: the share
/// of draws whose density is at least the truth's.
fn hdr_level_drawn(mix: &StepMixture, y: [f64; 2], draws: usize, seed: u64) -> f64 {
    // The weights' total is left out of both sides of the comparison.
    let mut packed = packed::PackedMixture::new(mix.parts.iter().map(|(lw, g, _)| (*lw, g.mean, g.inv, g.log_norm)));
    let at_truth = packed.log_density(y);
    share_denser(mix, at_truth, draws, seed, |i, p, t| packed.at_least(i, p, t))
}

/// The share of `draws` draws of `mix` from `seed` whose log-density is at least the
/// truth's `at_truth` (`at_least(component, draw, at_truth)`, the component it was
/// drawn from told); 1 for an empty mixture.
fn share_denser(
    mix: &StepMixture,
    at_truth: f64,
    draws: usize,
    seed: u64,
    mut at_least: impl FnMut(usize, [f64; 2], f64) -> bool,
) -> f64 {
    if mix.parts.is_empty() {
        return 1.0;
    }
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let denser = (0..draws)
        .filter(|_| {
            let (i, p) = mix.draw(&mut rng);
            at_least(i, p, at_truth)
        })
        .count();
    denser as f64 / draws as f64
}

/// [`hdr_level`] with the mixture's density by [`StepMixture::log_density`] (libm's
/// `exp`, one component at a time, as before the packed evaluation): what
/// `pedcast bench` compares [`hdr_level`] with.
pub fn hdr_level_reference(components: &[Component], k: usize, y: [f64; 2], id: u64) -> f64 {
    let mix = StepMixture::new(components, k, |c| c);
    share_denser(&mix, mix.log_density(y), HDR_DRAWS, hdr_seed(id, k), |_, p, t| mix.log_density(p) >= t)
}

/// [`hdr_level`] by draws even for one component (to check the estimate against the
/// closed form).
pub fn hdr_level_sampled(components: &[Component], k: usize, y: [f64; 2], draws: usize, seed: u64) -> f64 {
    hdr_level_drawn(&StepMixture::new(components, k, |c| c), y, draws, seed)
}

/// The truth's NLL (nats) at step `k` under the mixture; infinite where it has no
/// density.
pub fn mixture_nll(components: &[Component], k: usize, y: [f64; 2]) -> f64 {
    -StepMixture::new(components, k, |c| c).log_density(y)
}

/// `n` paths of the window with identity `id` drawn from its mixture: `[n][steps]`
/// (m). Empty for an empty mixture.
pub fn sample_paths(components: &[Component], n: usize, id: u64) -> Vec<Vec<[f64; 2]>> {
    let usable: Vec<&Component> = components.iter().filter(|c| c.weight > 0.0 && !c.steps.is_empty()).collect();
    if usable.is_empty() {
        return Vec::new();
    }
    let mut cumulative = Vec::with_capacity(usable.len());
    let mut total = 0.0;
    for c in &usable {
        total += c.weight;
        cumulative.push(total);
    }
    (0..n)
        .map(|j| {
            let mut rng = rand::rngs::StdRng::seed_from_u64(path_seed(id, j));
            let c = usable[pick(&cumulative, rng.random::<f64>())];
            let z: [f64; 2] = [rng.sample(StandardNormal), rng.sample(StandardNormal)];
            c.steps.iter().map(|&(mean, cov)| shift(mean, cholesky_psd(cov), z)).collect()
        })
        .collect()
}

/// The best-of-N scores of one window (m, and nats for the NLLs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathScores {
    pub min_ade: f64,
    pub min_fde: f64,
    /// Over at most N mode means that stand for the mixture
    /// ([`representative_modes`]), no noise added.
    pub min_ade_modes: f64,
    pub min_fde_modes: f64,
    /// The FDE of the mode (of all, pooled) that ends nearest the truth, plus
    /// `(1 - p)^2` with `p` its weight.
    pub brier_min_fde: f64,
    /// The truth's negated log-density under the paths' kernel density estimate, mean
    /// over steps (each step's log-density clipped at -20).
    pub nll_kde: f64,
}

/// `(ADE, FDE)` of a path against the truth (over their common steps).
pub fn displacement(path: &[[f64; 2]], future: &[[f64; 2]]) -> (f64, f64) {
    let errors: Vec<f64> = path.iter().zip(future).map(|(p, t)| (p[0] - t[0]).hypot(p[1] - t[1])).collect();
    match errors.last() {
        Some(&last) => (errors.iter().sum::<f64>() / errors.len() as f64, last),
        None => (f64::NAN, f64::NAN),
    }
}

/// The best `(ADE, FDE)` over paths, each minimised on its own (the field's
/// convention); NaN without paths.
fn best_of<'a>(paths: impl Iterator<Item = &'a [[f64; 2]]>, future: &[[f64; 2]]) -> (f64, f64) {
    paths.map(|p| displacement(p, future)).fold((f64::NAN, f64::NAN), |(a, f), (pa, pf)| (a.min(pa), f.min(pf)))
}

/// The mean distance between two components' mean paths over their common steps (m);
/// the same either way round.
fn path_distance(a: &Component, b: &Component) -> f64 {
    let n = a.steps.len().min(b.steps.len());
    // `sqrt(dx^2 + dy^2)`, not `hypot` (which guards against overflow that metres do not
    // reach, at several times the cost: it was a tenth of `pedcast log`'s time).
    let sum: f64 = a
        .steps
        .iter()
        .zip(&b.steps)
        .map(|(p, q)| {
            let (dx, dy) = (p.0[0] - q.0[0], p.0[1] - q.0[1]);
            dx.mul_add(dx, dy * dy).sqrt()
        })
        .sum();
    if n == 0 {
        0.0
    } else {
        sum / n as f64
    }
}

/// The indices of at most `n` components whose mean paths stand for the whole mixture:
/// all of them where there are at most `n`; else the `n` chosen greedily to minimise
/// `sum_c w_c min_s d(c, s)`, each component's weight times its mean path's distance
/// (mean over steps) to the nearest chosen one (weighted k-medoids). The ensembles'
/// members learn much the same modes, so that the heaviest `n` of their pooled modes
/// would be copies of one another; this picks one of each group of copies and spends
/// the rest on the other futures (what the non-maximum suppression of multi-modal heads,
/// MTR's, does with a distance threshold). Ties go to the heavier, then the first. Of a
/// mixture of more than [`MODE_CANDIDATES`] components, only the heaviest of them are
/// candidates (all of them still count in the cost).
pub fn representative_modes(components: &[Component], n: usize) -> Vec<usize> {
    if components.len() <= n {
        return (0..components.len()).collect();
    }
    choose_modes(components, n, 0.0)
}

/// The greedy weighted k-medoids of [`representative_modes`] over every component, with
/// none chosen whose mean path lies closer than `min_apart` (m, mean over steps) to one
/// already chosen: at most `n`, fewer where the rest are that close.
fn choose_modes(components: &[Component], n: usize, min_apart: f64) -> Vec<usize> {
    let m = components.len();
    // The candidates: every component, or the heaviest MODE_CANDIDATES of a larger
    // mixture (a forecasts file's); every component counts in the cost either way.
    let mut candidates: Vec<usize> = (0..m).collect();
    if m > MODE_CANDIDATES {
        candidates.sort_by(|&a, &b| components[b].weight.total_cmp(&components[a].weight).then(a.cmp(&b)));
        candidates.truncate(MODE_CANDIDATES);
    }
    // d[i][c]: candidate i's mean path against component c's; where every component is a
    // candidate, a symmetric matrix, each pair measured once.
    let mut d: Vec<Vec<f64>> = vec![vec![0.0; m]; candidates.len()];
    for (i, &j) in candidates.iter().enumerate() {
        for c in 0..m {
            d[i][c] =
                if m <= MODE_CANDIDATES && c < i { d[c][i] } else { path_distance(&components[c], &components[j]) };
        }
    }
    let mut nearest = vec![f64::INFINITY; m];
    let mut chosen = Vec::with_capacity(n);
    let mut taken = vec![false; candidates.len()];
    for _ in 0..n {
        let cost = |i: usize| -> f64 {
            components.iter().zip(&nearest).zip(&d[i]).map(|((comp, &near), &di)| comp.weight * near.min(di)).sum()
        };
        let best = (0..candidates.len())
            .filter(|&i| !taken[i] && nearest[candidates[i]] >= min_apart)
            .map(|i| (cost(i), i))
            .min_by(|a, b| {
                let (ja, jb) = (candidates[a.1], candidates[b.1]);
                a.0.total_cmp(&b.0).then(components[jb].weight.total_cmp(&components[ja].weight)).then(ja.cmp(&jb))
            });
        let Some((_, i)) = best else { break };
        taken[i] = true;
        chosen.push(candidates[i]);
        for (near, &di) in nearest.iter_mut().zip(&d[i]) {
            *near = near.min(di);
        }
    }
    chosen
}

/// The scores of `paths` (sampled) and of the mixture's modes against the truth.
pub fn score_paths(components: &[Component], paths: &[Vec<[f64; 2]>], future: &[[f64; 2]]) -> PathScores {
    let (min_ade, min_fde) = best_of(paths.iter().map(|p| p.as_slice()), future);
    let mut by_weight: Vec<&Component> = components.iter().collect();
    by_weight.sort_by(|a, b| b.weight.total_cmp(&a.weight));
    let means: Vec<Vec<[f64; 2]>> = by_weight.iter().map(|c| c.steps.iter().map(|s| s.0).collect()).collect();
    let n = paths.len().max(1);
    let mode_means: Vec<Vec<[f64; 2]>> = representative_modes(components, n)
        .into_iter()
        .map(|i| components[i].steps.iter().map(|s| s.0).collect())
        .collect();
    let (min_ade_modes, min_fde_modes) = best_of(mode_means.iter().map(|m| m.as_slice()), future);
    let brier_min_fde = means
        .iter()
        .zip(&by_weight)
        .map(|(m, c)| (displacement(m, future).1, c.weight))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map_or(f64::NAN, |(fde, p)| fde + (1.0 - p).powi(2));
    let steps = future.len().min(paths.first().map_or(0, |p| p.len()));
    let nll_kde = if steps == 0 {
        f64::NAN
    } else {
        let per_step = (0..steps).map(|k| {
            let points: Vec<[f64; 2]> = paths.iter().map(|p| p[k]).collect();
            -kde_log_density(&points, future[k]).max(KDE_LOG_DENSITY_FLOOR)
        });
        per_step.sum::<f64>() / steps as f64
    };
    PathScores { min_ade, min_fde, min_ade_modes, min_fde_modes, brier_min_fde, nll_kde }
}

/// The log-density at `y` of a Gaussian kernel density estimate of `points` with
/// Scott's bandwidth: kernel covariance `n^(-1/3)` times the points' sample covariance
/// (divided by `n - 1`), as `scipy.stats.gaussian_kde` makes it. Minus infinity where
/// the points do not span the plane.
pub fn kde_log_density(points: &[[f64; 2]], y: [f64; 2]) -> f64 {
    let n = points.len();
    if n < 2 {
        return f64::NEG_INFINITY;
    }
    let nf = n as f64;
    let mean = [points.iter().map(|p| p[0]).sum::<f64>() / nf, points.iter().map(|p| p[1]).sum::<f64>() / nf];
    let cov = points
        .iter()
        .fold(Cov2::ZERO, |acc, p| {
            let (dx, dy) = (p[0] - mean[0], p[1] - mean[1]);
            acc + Cov2::new(dx * dx, dx * dy, dy * dy)
        })
        .scale(1.0 / (nf - 1.0));
    let kernel = cov.scale(nf.powf(-1.0 / 3.0));
    let Some(inv) = kernel.inverse().filter(|_| kernel.det() > 0.0) else {
        return f64::NEG_INFINITY;
    };
    let log_norm = -LN_2PI - 0.5 * kernel.det().ln() - nf.ln();
    log_sum_exp(points.iter().map(|p| log_norm - 0.5 * inv.quad([y[0] - p[0], y[1] - p[1]])))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn constant(weight: f64, mean: [f64; 2], cov: Cov2, steps: usize) -> Component {
        Component { weight, steps: vec![(mean, cov); steps] }
    }

    #[test]
    fn one_gaussian_s_level_is_the_chi_square_cdf_and_the_draws_agree() {
        let c = [constant(1.0, [1.0, -2.0], Cov2::new(0.5, 0.2, 0.3), 1)];
        for y in [[1.0, -2.0], [1.4, -1.8], [2.0, -1.0], [0.0, -3.5]] {
            let r2 = Cov2::new(0.5, 0.2, 0.3).mahalanobis2([y[0] - 1.0, y[1] + 2.0]);
            let exact = 1.0 - (-r2 / 2.0).exp();
            assert!((hdr_level(&c, 0, y, 7) - exact).abs() < 1e-12);
            let drawn = hdr_level_sampled(&c, 0, y, 20_000, 3);
            assert!((drawn - exact).abs() < 0.01, "{y:?}: drawn {drawn}, chi-square {exact}");
            assert!((level_radius2(exact) - r2).abs() < 1e-9);
        }
    }

    /// Two concentric isotropic modes: the density falls with the distance from the
    /// centre, so the HDR through `y` is the disc of radius `r = |y - mu|` and
    /// `u = sum_k w_k (1 - exp(-r^2 / 2 s_k^2))`.
    #[test]
    fn a_two_mode_mixture_s_level_matches_its_closed_form() {
        let (s1, s2, w1) = (0.3f64, 1.5f64, 0.7);
        let c =
            [constant(w1, [0.0, 0.0], Cov2::isotropic(s1), 1), constant(1.0 - w1, [0.0, 0.0], Cov2::isotropic(s2), 1)];
        for r in [0.1, 0.3, 0.8, 2.0, 4.0] {
            let want =
                w1 * (1.0 - (-r * r / (2.0 * s1 * s1)).exp()) + (1.0 - w1) * (1.0 - (-r * r / (2.0 * s2 * s2)).exp());
            let got = hdr_level_sampled(&c, 0, [r * 0.6, r * 0.8], 40_000, 5);
            assert!((got - want).abs() < 0.01, "r {r}: {got} against {want}");
            // With the window's own draws (512): within their sampling error.
            assert!((hdr_level(&c, 0, [r * 0.6, r * 0.8], 9) - want).abs() < 0.07);
        }
        // Two far-apart modes of equal weight: the truth at one's 1-sigma circle is at
        // level 0.393, a point between them at level 1.
        let apart =
            [constant(0.5, [-10.0, 0.0], Cov2::isotropic(1.0), 1), constant(0.5, [10.0, 0.0], Cov2::isotropic(1.0), 1)];
        assert!((hdr_level_sampled(&apart, 0, [11.0, 0.0], 40_000, 1) - ONE_SIGMA_MASS).abs() < 0.01);
        assert_eq!(hdr_level_sampled(&apart, 0, [0.0, 0.0], 4_000, 1), 1.0);
        let nll = mixture_nll(&apart, 0, [10.0, 0.0]);
        assert!((nll - (LN_2PI + 2f64.ln())).abs() < 1e-9, "{nll}");
    }

    /// 180 components (30 passes x 6 modes): the packed evaluation counts the same
    /// draws as the one of libm's `exp`, one component at a time.
    #[test]
    fn the_packed_levels_are_the_reference_s() {
        let comps = many_components(180, 12);
        for (i, y) in [[0.1, 0.2], [1.0, -0.5], [3.0, 2.0], [-2.0, 0.7], [8.0, 8.0]].into_iter().enumerate() {
            for k in [0, 5, 11] {
                let (got, want) = (hdr_level(&comps, k, y, i as u64), hdr_level_reference(&comps, k, y, i as u64));
                assert_eq!(got, want, "{y:?} step {k}");
            }
        }
    }

    /// `n` components of `steps` steps spread about the origin, of unequal weights.
    fn many_components(n: usize, steps: usize) -> Vec<Component> {
        (0..n)
            .map(|i| {
                let f = i as f64;
                Component {
                    weight: (1.0 + (f * 0.7).sin().abs()) / n as f64,
                    steps: (0..steps)
                        .map(|k| {
                            let s = 0.05 * (k + 1) as f64;
                            ([(f * 1.3).cos() * s * 4.0, (f * 0.9).sin() * s * 3.0], Cov2::new(s, 0.2 * s, 0.5 * s))
                        })
                        .collect(),
                }
            })
            .collect()
    }

    #[test]
    fn paths_are_seeded_by_the_window_and_move_as_a_whole() {
        let c = vec![
            Component {
                weight: 0.75,
                steps: (0..12).map(|k| ([k as f64, 0.0], Cov2::isotropic(0.1 * (k + 1) as f64))).collect(),
            },
            Component { weight: 0.25, steps: (0..12).map(|k| ([0.0, k as f64], Cov2::isotropic(0.2))).collect() },
        ];
        let a = sample_paths(&c, 20, 42);
        assert_eq!(a, sample_paths(&c, 20, 42));
        assert_ne!(a, sample_paths(&c, 20, 43));
        // The first 5 of 20 draws are the 5 draws of a run of 5: draw j has its own seed.
        assert_eq!(&a[..5], &sample_paths(&c, 5, 42)[..]);
        // One z per path: the offset from the first mode's mean grows with its sigma.
        for p in a.iter().filter(|p| p[11][0] > 5.0) {
            let (d0, d11) = (p[0][1] / 0.1, p[11][1] / 1.2);
            assert!((d0 - d11).abs() < 1e-9, "{d0} {d11}");
        }
        let share = sample_paths(&c, 4000, 1).iter().filter(|p| p[11][0] > 5.0).count() as f64 / 4000.0;
        assert!((share - 0.75).abs() < 0.03, "{share}");
    }

    /// Three copies of one mode and three other futures: the mode means that stand for
    /// the mixture are one of the copies and the two further futures, where the three
    /// heaviest would be the copies.
    #[test]
    fn representative_modes_pick_one_of_each_group_of_copies() {
        let at = |w: f64, y: f64| Component {
            weight: w,
            steps: (1..=4).map(|k| ([k as f64, y], Cov2::isotropic(0.1))).collect(),
        };
        let comps = [at(0.25, 0.0), at(0.25, 0.01), at(0.25, 0.02), at(0.1, 5.0), at(0.1, 12.0), at(0.05, -5.0)];
        // The weighted medoid first (the middle copy: a cost of 1.9535 against 1.9545
        // and 1.9575 for the other two), then the largest gains: y = 12 (0.1 x 11.99
        // against 0.998 for y = 5), then y = 5 (0.1 x 4.99 against 0.05 x 5.01).
        assert_eq!(representative_modes(&comps, 3), vec![1, 4, 3]);
        assert_eq!(representative_modes(&comps, 6), (0..6).collect::<Vec<_>>());
        assert_eq!(representative_modes(&comps[..2], 3), vec![0, 1]);
        // Of a larger mixture than MODE_CANDIDATES, the heaviest are the candidates (the
        // tail's equal weights by their order): 20 of the first 256.
        let many: Vec<Component> =
            (0..300).map(|i| at(if i < 10 { 0.05 } else { 0.5 / 290.0 }, 0.1 * i as f64)).collect();
        let chosen = representative_modes(&many, 20);
        assert!(chosen.len() == 20 && chosen.iter().all(|&j| j < MODE_CANDIDATES), "{chosen:?}");
        let future: Vec<[f64; 2]> = (1..=4).map(|k| [k as f64, 5.0]).collect();
        let paths = vec![future.iter().map(|p| [p[0], 0.0]).collect::<Vec<_>>(); 3];
        let s = score_paths(&comps, &paths, &future);
        assert!(s.min_ade_modes.abs() < 1e-12 && s.min_fde_modes.abs() < 1e-12);
    }

    /// Three members' near copies of four modes (0.01 m apart): the displays draw four
    /// futures, each of the summed weight of its copies and their mean path.
    #[test]
    fn drawn_modes_merge_the_members_copies() {
        let at = |w: f64, y: f64| Component {
            weight: w,
            steps: (1..=4).map(|k| ([k as f64, y], Cov2::isotropic(0.1))).collect(),
        };
        let comps: Vec<Component> = (0..3)
            .flat_map(|i| {
                [(0.4, 0.0), (0.3, 3.0), (0.2, 6.0), (0.1, 9.0)].map(|(w, y)| at(w / 3.0, y + 0.01 * i as f64))
            })
            .collect();
        let drawn = drawn_modes(&comps);
        assert_eq!(drawn.len(), 4);
        for (c, (w, y)) in drawn.iter().zip([(0.4, 0.0), (0.3, 3.0), (0.2, 6.0), (0.1, 9.0)]) {
            assert!((c.weight - w).abs() < 1e-12 && (c.steps[3].0[1] - (y + 0.01)).abs() < 1e-12, "{c:?}");
        }
        // Modes apart are drawn as they are, the lightest left out.
        let apart = [at(0.7, 0.0), at(0.29, 2.0), at(0.01, 4.0)];
        let drawn = drawn_modes(&apart);
        assert_eq!(drawn.iter().map(|c| c.weight).collect::<Vec<_>>(), vec![0.7, 0.29]);
        assert_eq!(drawn[1].steps, apart[1].steps);
    }

    /// A hand-made case: two modes, one along the truth and one 3 m off; three paths.
    #[test]
    fn the_scores_of_a_hand_made_case() {
        let future: Vec<[f64; 2]> = (1..=4).map(|k| [k as f64, 0.0]).collect();
        let good =
            Component { weight: 0.4, steps: future.iter().map(|&p| ([p[0], 0.5], Cov2::isotropic(0.1))).collect() };
        let bad =
            Component { weight: 0.6, steps: future.iter().map(|&p| ([p[0], 3.0], Cov2::isotropic(0.1))).collect() };
        let comps = [good, bad];
        let paths = vec![
            future.iter().map(|p| [p[0], 1.0]).collect::<Vec<_>>(),
            future.iter().map(|p| [p[0] + 2.0, 0.0]).collect(),
            vec![[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 3.0]],
        ];
        let s = score_paths(&comps, &paths, &future);
        // ADEs 1, 2, 0.75; FDEs 1, 2, 3: each minimised on its own.
        assert!((s.min_ade - 0.75).abs() < 1e-12 && (s.min_fde - 1.0).abs() < 1e-12);
        // The modes: 0.5 m off along the whole path; the heavier is 3 m off.
        assert!((s.min_ade_modes - 0.5).abs() < 1e-12 && (s.min_fde_modes - 0.5).abs() < 1e-12);
        assert!((s.brier_min_fde - (0.5 + 0.36)).abs() < 1e-12);
        // The KDE at step 0 of the points (1, 1), (3, 0), (1, 0), at the truth (1, 0).
        let pts = [[1.0, 1.0], [3.0, 0.0], [1.0, 0.0]];
        let cov = Cov2::new(4.0 / 3.0, -1.0 / 3.0, 1.0 / 3.0).scale(3f64.powf(-1.0 / 3.0));
        let want: f64 = pts.iter().map(|p| (-cov.nll([1.0 - p[0], -p[1]])).exp()).sum::<f64>() / 3.0;
        assert!((kde_log_density(&pts, [1.0, 0.0]) - want.ln()).abs() < 1e-12);
        // Far from every path the log-density is clipped at -20.
        let far = score_paths(&comps, &paths, &[[100.0, 100.0]; 4]);
        assert!((far.nll_kde - 20.0).abs() < 1e-12);
    }
}
