//! Training (SPEC 3): per member one sampled trajectory of every training window
//! (domain-randomised R level, filter, CTS or FFBS; made batch by batch from an RNG
//! per member, window and draw), then Adam at 1e-3 on batches of
//! 64 with the layers' forward and backward passes, all members and row blocks as
//! parallel jobs ([`super::kernels`]), with early stopping on the validation NLL.
//!
//! Validation uses test-time inputs: the validation windows measured at 5 % with a
//! fixed seed and filtered, as `pedcast eval` does; its NLL is the ensemble's (the
//! mixture moments' Gaussian), the number the paper's Table II reports.

use super::features::{training_example, Example, ExampleRecipe, Targets};
use super::forecaster::{Method, NetworkForecaster};
use super::kernels::{map_on_pool, Batch, Trainer};
use super::loss::MixtureTerms;
use super::network::{Masks, NetConfig, Params};
use crate::data::Window;
use crate::error::{Check, Checked, ParamError};
use crate::filter::{RLevel, Sampler};
use crate::forecast::{Pipeline, Sensing};
use rand::distr::Distribution;
use rand::seq::SliceRandom;
use rand::SeedableRng;

/// Training settings.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainConfig {
    pub net: NetConfig,
    pub method: Method,
    pub epochs: usize,
    pub batch: usize,
    pub learning_rate: f64,
    pub beta: f64,
    pub sensing_weight: f64,
    /// Epochs without a better validation NLL before stopping.
    pub patience: usize,
    pub sampler: Sampler,
    pub seed: u64,
    /// The filter's process noise (m^2/s^3).
    pub q: f64,
    /// The learning rate is multiplied by this after every epoch without a better
    /// validation NLL (1 keeps it constant).
    #[serde(default = "no_decay")]
    pub lr_plateau_factor: f64,
    /// How the examples are made (noise, inputs, augmentation); the paper's by default.
    #[serde(default)]
    pub recipe: ExampleRecipe,
    /// Draw every example anew each epoch (fresh noise, samples and augmentation)
    /// instead of the same draw every epoch.
    #[serde(default)]
    pub redraw: bool,
    /// Scene balance of the batches: each epoch draws as many windows as there are,
    /// with replacement, window weights `n_scene^-balance` (0: every window once, in
    /// a shuffled order; 1: every scene equally often).
    #[serde(default)]
    pub scene_balance: f64,
    /// How an ensemble's members stop (absent from a model file: together).
    #[serde(default, skip_serializing_if = "Stopping::is_together")]
    pub stopping: Stopping,
    /// Several modes: the first this many epochs train winner-takes-all (each window's
    /// gradient to its closest mode only), the rest on the mixture NLL.
    #[serde(default, skip_serializing_if = "is_zero_epochs")]
    pub wta_epochs: usize,
    /// Several modes: the weight of the distance of the mixture's mean from the truth
    /// beside the mixture NLL (0: the mixture NLL alone).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub mean_weight: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

fn is_zero_epochs(n: &usize) -> bool {
    *n == 0
}

fn no_decay() -> f64 {
    1.0
}

/// When an ensemble's training stops, and on what its learning rate decays.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stopping {
    /// The members train side by side on one schedule, decided by the ensemble's
    /// validation NLL (the best epoch of the ensemble is kept).
    #[default]
    Together,
    /// Each member is trained alone on its own schedule, decided by its own validation
    /// NLL: so a member can be trained on another machine (`pedcast train --member I
    /// --of M`) and the members joined after (`pedcast ensemble-merge`), to the same
    /// weights as one run.
    Member,
}

impl Stopping {
    fn is_together(&self) -> bool {
        *self == Stopping::Together
    }
}

impl TrainConfig {
    pub fn ensemble(members: usize, q: f64) -> Self {
        TrainConfig {
            net: NetConfig { members, ..Default::default() },
            method: Method::Ensemble,
            epochs: 150,
            batch: 64,
            learning_rate: 1e-3,
            beta: 0.5,
            sensing_weight: 1.0,
            patience: 10,
            sampler: Sampler::Cts,
            seed: 1,
            q,
            lr_plateau_factor: 1.0,
            recipe: ExampleRecipe::default(),
            redraw: false,
            scene_balance: 0.0,
            stopping: Stopping::Together,
            wta_epochs: 0,
            mean_weight: 0.0,
        }
    }

    /// The settings member `index` is trained with alone under [`Stopping::Member`]:
    /// one member, seeded as the ensemble's member `index` ([`Self::member_seed`]).
    pub fn member_alone(&self) -> TrainConfig {
        TrainConfig { net: NetConfig { members: 1, ..self.net }, ..self.clone() }
    }

    /// Member `i`'s seed.
    pub fn member_seed(&self, i: usize) -> u64 {
        crate::data::splitmix64(self.seed.wrapping_mul(1000).wrapping_add(i as u64))
    }
}

/// The ranges of `members` (1 to 10), `p` ([0, 1)) and `passes` (at least 1):
/// [`TrainConfig`]'s check, which `pedcast train` also runs on the flags that the
/// kind of network it trains does not use (an out-of-range flag is an error either way).
pub fn check_network_sizes(members: usize, p: f64, passes: usize) -> std::result::Result<(), ParamError> {
    if !(1..=10).contains(&members) {
        return Err(ParamError::Invalid(format!("`members` must be 1 to 10, got {members}")));
    }
    if !(0.0..1.0).contains(&p) {
        return Err(ParamError::Invalid(format!("`p` must be in [0, 1), got {p}")));
    }
    if passes == 0 {
        return Err(ParamError::Invalid("`passes`, `epochs`, `batch`, `embed` and `hidden` must be at least 1".into()));
    }
    Ok(())
}

impl Check for TrainConfig {
    /// The ranges of the training settings (named in backticks, as `pedcast train` spells them in its flags).
    fn problems(&self) -> std::result::Result<(), ParamError> {
        let bad = |m: String| Err(ParamError::Invalid(m));
        let (p, passes) = match self.method {
            Method::Dropout { p, passes } => (p, passes),
            Method::Ensemble => (0.0, 1),
        };
        check_network_sizes(self.net.members, p, passes)?;
        let max_modes = crate::model::network::MAX_MODES;
        if !(1..=max_modes).contains(&self.net.modes) {
            return bad(format!("`modes` must be 1 to {max_modes}, got {}", self.net.modes));
        }
        if !(self.net.speed_floor_mps >= 0.0 && self.net.speed_floor_mps.is_finite()) {
            return bad(format!("`speed_floor` must be a number >= 0 (m/s), got {}", self.net.speed_floor_mps));
        }
        if self.epochs == 0 || self.batch == 0 || self.net.embed == 0 || self.net.hidden == 0 {
            return bad("`passes`, `epochs`, `batch`, `embed` and `hidden` must be at least 1".into());
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return bad(format!("`lr` must be a number > 0, got {}", self.learning_rate));
        }
        if !(self.lr_plateau_factor > 0.0 && self.lr_plateau_factor <= 1.0) {
            return bad(format!("`lr_plateau_factor` must be in (0, 1], got {}", self.lr_plateau_factor));
        }
        if !(0.0..=1.0).contains(&self.beta) {
            return bad(format!("`beta` must be in [0, 1], got {}", self.beta));
        }
        if !(self.sensing_weight >= 0.0 && self.sensing_weight.is_finite()) {
            return bad(format!("`sensing_weight` must be a number >= 0, got {}", self.sensing_weight));
        }
        if !(self.q.is_finite() && self.q >= 0.0) {
            return Err(ParamError::Filter(format!("`q` must be a number >= 0, got {}", self.q)));
        }
        let r = &self.recipe;
        if !(0.0..=1.0).contains(&r.mean_inputs) || !(0.0..=1.0).contains(&self.scene_balance) {
            return bad(format!(
                "`mean_inputs` and `scene_balance` must be in [0, 1], got {} and {}",
                r.mean_inputs, self.scene_balance
            ));
        }
        if self.wta_epochs > 0 && self.net.modes == 1 {
            return bad("`wta_epochs` is for networks of several modes (--modes above 1)".into());
        }
        if !(self.mean_weight.is_finite() && self.mean_weight >= 0.0) {
            return bad(format!("`mean_weight` must be 0 or more, got {}", self.mean_weight));
        }
        if self.mean_weight > 0.0 && self.net.modes == 1 {
            return bad("`mean_weight` is for networks of several modes (--modes above 1)".into());
        }
        if !(0.0..=1.0).contains(&r.starts) {
            return bad(format!("`starts` must be in [0, 1], got {}", r.starts));
        }
        if let Some([lo, hi]) = r.scale {
            if !(lo > 0.0 && hi >= lo && hi.is_finite()) {
                return bad(format!("`scale` takes LO..HI with 0 < LO <= HI (e.g. 0.5..2.5), got {lo}..{hi}"));
            }
        }
        Ok(())
    }
}

/// What happened in one epoch.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct EpochReport {
    pub epoch: usize,
    /// Mean training loss over batches.
    pub loss: f64,
    /// Mean sensing MSE over batches ((0.09 m^2)^2 units).
    pub sensing_mse: f64,
    pub val_nll: f64,
    /// Per member: mean beta-NLL and sensing MSE over batches, and (when asked for)
    /// the validation NLL of the member alone.
    pub member_loss: Vec<f64>,
    pub member_sensing_mse: Vec<f64>,
    pub member_val_nll: Vec<f64>,
    pub seconds: f64,
}

/// Trains a network on windows; `on_epoch` sees every epoch's report and may stop
/// training by returning false. `member_validation` adds each member's own validation
/// NLL to the reports (M more validation passes). Returns the parameters of the best
/// validation epoch.
pub fn train(
    cfg: &Checked<TrainConfig>,
    train_windows: &[Window],
    val_windows: &[Window],
    member_validation: bool,
    mut on_epoch: impl FnMut(&EpochReport) -> bool,
) -> crate::error::Result<(Params, Vec<EpochReport>)> {
    let seeds: Vec<u64> = (0..cfg.net.members).map(|i| cfg.member_seed(i)).collect();
    if cfg.stopping == Stopping::Together || cfg.net.members == 1 {
        return train_seeded(cfg, &seeds, train_windows, val_windows, member_validation, on_epoch);
    }
    let mut parts = Vec::new();
    let mut history = Vec::new();
    let mut stopped = false;
    for i in 0..cfg.net.members {
        let (p, h) = train_member(cfg, i, train_windows, val_windows, member_validation, |r| {
            let go = on_epoch(r);
            stopped |= !go;
            go
        })?;
        parts.push(p);
        history.extend(h);
        if stopped {
            break;
        }
    }
    if stopped && parts.len() < cfg.net.members {
        // Stopped before every member was trained: the members trained so far are not
        // the ensemble asked for; the caller reports the stop.
        return Err(crate::error::Error::Interrupted(format!(
            "{} of {} members were trained",
            parts.len(),
            cfg.net.members
        )));
    }
    Ok((Params::concat(&parts), history))
}

/// Row blocks per batch of a member trained alone ([`Stopping::Member`]), whatever the
/// threads: four keep two to four cores busy on one member.
const MEMBER_BLOCKS: usize = 4;

/// Member `index` of the ensemble `cfg` trained alone under [`Stopping::Member`]: the
/// one-member network of [`TrainConfig::member_alone`] from the ensemble's seed for
/// that member, on its own schedule. The same whether one run trains every member or a
/// machine trains this one.
pub fn train_member(
    cfg: &Checked<TrainConfig>,
    index: usize,
    train_windows: &[Window],
    val_windows: &[Window],
    member_validation: bool,
    on_epoch: impl FnMut(&EpochReport) -> bool,
) -> crate::error::Result<(Params, Vec<EpochReport>)> {
    let alone = cfg.member_alone().check()?;
    train_seeded(&alone, &[cfg.member_seed(index)], train_windows, val_windows, member_validation, on_epoch)
}

/// [`train`] of the members seeded by `seeds` (one per member), side by side.
fn train_seeded(
    cfg: &Checked<TrainConfig>,
    seeds: &[u64],
    train_windows: &[Window],
    val_windows: &[Window],
    member_validation: bool,
    mut on_epoch: impl FnMut(&EpochReport) -> bool,
) -> crate::error::Result<(Params, Vec<EpochReport>)> {
    let members = cfg.net.members;
    let mut trainer = Trainer::new(Params::init(cfg.net, seeds));
    if cfg.stopping == Stopping::Member {
        // A member trained alone gives the same weights on a machine of any size.
        trainer.fixed_blocks = Some(MEMBER_BLOCKS);
    }
    // Member m's example of window i: one sampled trajectory (and noise, inputs and
    // augmentation) from an RNG of its own, the same every epoch, or drawn anew each
    // epoch when `redraw` is set. Made batch by batch, so that memory is bounded by the
    // batch and not by the data set, and on every thread.
    let example = |m: usize, i: usize, epoch: u64| -> (Example, Targets) {
        let draw = if cfg.redraw { epoch } else { 0 };
        let mix = crate::data::splitmix64;
        let mut rng = rand::rngs::StdRng::seed_from_u64(mix(seeds[m] ^ mix(i as u64 ^ mix(draw ^ 0x5eed))));
        training_example(&train_windows[i], cfg.q, cfg.sampler, &cfg.recipe, &mut rng)
    };
    let weights = scene_weights(train_windows, cfg.scene_balance);
    let mut lr = cfg.learning_rate;
    // A parameter error stays one (exit 2), not a computation error.
    let val_sensing = validation_sensing(cfg)?;
    let mut order: Vec<usize> = (0..train_windows.len()).collect();
    let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed ^ 0x0bad_cafe);
    let mut best: Option<(f64, Params)> = None;
    let mut since_best = 0;
    let mut history = Vec::new();
    for epoch in 1..=cfg.epochs {
        let start = std::time::Instant::now();
        match &weights {
            Some(w) => order = (0..train_windows.len()).map(|_| w.sample(&mut rng)).collect(),
            None => order.shuffle(&mut rng),
        }
        trainer.terms = MixtureTerms { wta: epoch <= cfg.wta_epochs, mean_weight: cfg.mean_weight as f32 };
        let sums = train_epoch(&mut trainer, cfg, &order, &|m, i| example(m, i, epoch as u64), lr, &mut rng);
        let params = trainer.weights.clone();
        let val_nll = validation_nll(&params, cfg, val_windows, &val_sensing);
        let member_val_nll = if member_validation && members > 1 {
            (0..members).map(|i| validation_nll(&params.members(i..i + 1), cfg, val_windows, &val_sensing)).collect()
        } else if member_validation {
            vec![val_nll]
        } else {
            Vec::new()
        };
        let report = sums.report(epoch, val_nll, member_val_nll, start.elapsed().as_secs_f64());
        let keep_going = on_epoch(&report);
        history.push(report);
        if best.as_ref().is_none_or(|(b, _)| val_nll < *b) {
            best = Some((val_nll, params));
            since_best = 0;
        } else {
            since_best += 1;
            lr *= cfg.lr_plateau_factor;
        }
        if !keep_going || since_best >= cfg.patience {
            break;
        }
    }
    match best {
        Some((_, p)) => Ok((p, history)),
        None => Ok((trainer.weights, history)),
    }
}

/// One epoch's sums over its batches: the loss and the sensing error, in all and per
/// member.
struct EpochSums {
    loss: f64,
    sensing: f64,
    member_loss: Vec<f64>,
    member_sensing: Vec<f64>,
    batches: usize,
}

impl EpochSums {
    /// The epoch's report: the sums as means per batch, with the validation NLLs.
    fn report(self, epoch: usize, val_nll: f64, member_val_nll: Vec<f64>, seconds: f64) -> EpochReport {
        let n = self.batches.max(1) as f64;
        let per_batch = |v: Vec<f64>| v.into_iter().map(|x| x / n).collect();
        EpochReport {
            epoch,
            loss: self.loss / n,
            sensing_mse: self.sensing / n,
            val_nll,
            member_loss: per_batch(self.member_loss),
            member_sensing_mse: per_batch(self.member_sensing),
            member_val_nll,
            seconds,
        }
    }
}

/// One pass over the training windows in `order`, batch by batch: each member's
/// examples (`example(member, window)`), the dropout masks from `rng`, the gradient and
/// an Adam step at learning rate `lr`.
fn train_epoch(
    trainer: &mut Trainer,
    cfg: &TrainConfig,
    order: &[usize],
    example: &(dyn Fn(usize, usize) -> (Example, Targets) + Sync),
    lr: f64,
    rng: &mut rand::rngs::StdRng,
) -> EpochSums {
    let members = cfg.net.members;
    let mut sums = EpochSums {
        loss: 0.0,
        sensing: 0.0,
        member_loss: vec![0.0; members],
        member_sensing: vec![0.0; members],
        batches: 0,
    };
    for idx in order.chunks(cfg.batch) {
        let data: Vec<Vec<(Example, Targets)>> = (0..members).map(|m| map_on_pool(idx, |&i| example(m, i))).collect();
        let batch = Batch {
            examples: data.iter().map(|d| d.iter().map(|e| &e.0).collect()).collect(),
            targets: data.iter().map(|d| d.iter().map(|e| &e.1).collect()).collect(),
        };
        let masks = match cfg.method {
            Method::Dropout { p, .. } => Some(Masks::draw(&cfg.net, idx.len(), p, rng)),
            Method::Ensemble => None,
        };
        let parts = trainer.loss_and_grad(&batch, masks.as_ref(), cfg.beta, cfg.sensing_weight);
        trainer.adam_step(lr);
        sums.loss += parts.total;
        sums.sensing += parts.sensing_mse;
        for (acc, v) in sums.member_loss.iter_mut().zip(&parts.member_beta_nll) {
            *acc += v;
        }
        for (acc, v) in sums.member_sensing.iter_mut().zip(&parts.member_sensing_mse) {
            *acc += v;
        }
        sums.batches += 1;
    }
    sums
}

/// Window weights `n_scene^-balance` for scene-balanced batches (`None` for 0).
fn scene_weights(windows: &[Window], balance: f64) -> Option<rand::distr::weighted::WeightedIndex<f64>> {
    if balance == 0.0 || windows.is_empty() {
        return None;
    }
    let mut counts = std::collections::HashMap::new();
    for w in windows {
        *counts.entry(crate::data::scene_of_file(&w.file)).or_insert(0usize) += 1;
    }
    let weights = windows.iter().map(|w| (counts[crate::data::scene_of_file(&w.file)] as f64).powf(-balance));
    rand::distr::weighted::WeightedIndex::new(weights).ok()
}

/// The sensing under which training scores the validation windows.
fn validation_sensing(cfg: &TrainConfig) -> crate::error::Result<Sensing> {
    Ok(Sensing::new(cfg.q, RLevel::DEFAULT, 7)?)
}

/// The validation NLL of `params` as a whole (the ensemble's, for several members),
/// as training scores an epoch: what a model file's `best_val_nll` holds for an
/// ensemble whose members stopped each on its own.
pub fn ensemble_val_nll(params: &Params, cfg: &TrainConfig, windows: &[Window]) -> crate::error::Result<f64> {
    Ok(validation_nll(params, cfg, windows, &validation_sensing(cfg)?))
}

/// The forecaster's NLL (nats per point) on validation windows at test-time inputs:
/// under the moment Gaussian for a network of one mode, under the predictive mixture
/// (`nll_mixture`) for several.
pub fn validation_nll(params: &Params, cfg: &TrainConfig, windows: &[Window], sensing: &Sensing) -> f64 {
    if windows.is_empty() {
        return f64::NAN;
    }
    let f = NetworkForecaster::new(params.clone(), cfg.method, "val", 1);
    if cfg.net.modes == 1 {
        return Pipeline::new(&f, sensing).evaluate(windows).finish().nll.unwrap_or(f64::NAN);
    }
    // The mixture's NLL alone (none of the other metrics' draws).
    let parts = Pipeline::new(&f, sensing).fold(
        windows,
        || (0.0, 0usize),
        |acc, _, w, _, fc| {
            let mixture = fc.mixture();
            for (k, truth) in w.future().iter().enumerate() {
                acc.0 += crate::modes::mixture_nll(&mixture, k, *truth);
                acc.1 += 1;
            }
        },
    );
    let (sum, n) = parts.into_iter().fold((0.0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::scenarios::Scenario;
    use crate::data::windows_of;

    #[test]
    fn settings_out_of_range_cannot_run() {
        let base = TrainConfig::ensemble(3, 0.036);
        assert!(base.clone().check().is_ok());
        let e = TrainConfig { learning_rate: -1.0, ..base.clone() }.check().unwrap_err();
        assert!(e.to_string().contains("`lr` must be a number > 0, got -1"), "{e}");
        assert!(TrainConfig::ensemble(11, 0.036).check().unwrap_err().to_string().contains("`members`"));
        let dropout = TrainConfig { method: Method::Dropout { p: 1.0, passes: 30 }, ..base.clone() };
        assert!(dropout.check().unwrap_err().to_string().contains("`p` must be in [0, 1)"));
        let e = TrainConfig { q: f64::NAN, ..base.clone() }.check().unwrap_err();
        assert!(matches!(e, ParamError::Filter(_)), "{e}");
        let scale = ExampleRecipe { scale: Some([2.0, 1.0]), ..Default::default() };
        assert!(TrainConfig { recipe: scale, ..base }.check().unwrap_err().to_string().contains("`scale`"));
    }

    fn small_config(members: usize) -> TrainConfig {
        TrainConfig {
            epochs: 3,
            patience: 5,
            net: NetConfig { embed: 8, hidden: 16, members, ..Default::default() },
            ..TrainConfig::ensemble(members, 0.04)
        }
    }

    #[test]
    fn parameter_count_per_member_matches_the_parameters() {
        let cfg = NetConfig { members: 3, ..Default::default() };
        let p = Params::init(cfg, &[1, 2, 3]);
        assert_eq!(p.count(), 3 * cfg.params_per_member());
        assert_eq!(cfg.params_per_member(), 58_632);
    }

    #[test]
    fn seeded_training_is_reproducible() {
        let w = windows_of(&Scenario::TurnLeft.tracks(1));
        let cfg = small_config(2);
        let cfg = cfg.check().unwrap();
        let (a, ha) = train(&cfg, &w, &w[..10], false, |_| true).unwrap();
        let (b, hb) = train(&cfg, &w, &w[..10], false, |_| true).unwrap();
        assert_eq!(ha.iter().map(|r| r.loss).collect::<Vec<_>>(), hb.iter().map(|r| r.loss).collect::<Vec<_>>());
        assert_eq!(a, b);
    }
}
