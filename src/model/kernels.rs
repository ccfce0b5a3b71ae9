//! Training and inference over the batch: the work split into jobs (member x block of
//! batch rows) that run the [`Network`]'s forward, the loss and the backward on
//! rayon's pool, each with its own [`Cache`] and gradient buffer, the gradients summed
//! in a fixed order (so a run is reproducible for a given thread count); and Adam on
//! the flat parameter vector.

use super::features::{Example, Targets};
use super::loss::{loss_and_gradient, mixture_loss_and_gradient, LossSums, MixtureOutputs, MixtureTerms};
use super::network::{Cache, Masks, NetConfig, Network, Params};
use crate::data::PRED_LEN;
use rayon::prelude::*;

/// One job: member `m`'s batch rows `range`.
type Job = (usize, std::ops::Range<usize>);

/// The jobs of a pass: every member's row blocks (`parts` per member of `rows` rows).
fn jobs(members: usize, rows: usize, parts: usize) -> Vec<Job> {
    (0..members).flat_map(|m| blocks(rows, parts).into_iter().map(move |r| (m, r))).collect()
}

/// `f` over `items` on rayon's pool, or on the caller's thread when the pool has one
/// thread: the hand-off to the pool costs a forecast of one window more than its
/// arithmetic.
pub(crate) fn map_on_pool<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync + Send) -> Vec<R> {
    if rayon::current_num_threads() > 1 {
        items.par_iter().map(f).collect()
    } else {
        items.iter().map(f).collect()
    }
}

/// Splits `rows` batch rows into `parts` contiguous blocks of near-equal size.
fn blocks(rows: usize, parts: usize) -> Vec<std::ops::Range<usize>> {
    let parts = parts.clamp(1, rows.max(1));
    (0..parts).map(|i| i * rows / parts..(i + 1) * rows / parts).collect()
}

/// How many row blocks per member keep every thread of the pool equally busy: the
/// fewest that make the jobs (members x blocks) a multiple of the threads, in blocks
/// of at least 8 rows.
fn blocks_per_member(members: usize, rows: usize, threads: usize) -> usize {
    fn gcd(a: usize, b: usize) -> usize {
        if b == 0 {
            a
        } else {
            gcd(b, a % b)
        }
    }
    let threads = threads.max(1);
    (threads / gcd(members.max(1), threads)).min(rows / 8).max(1)
}

/// The most batch rows of one inference job.
const INFER_BLOCK: usize = 64;

/// The raw head outputs `[P, M, B, F]` of the networks on `per_member` examples (one
/// list per member, all of the same length; `F` the head's numbers per step,
/// [`NetConfig::out_features`]), followed, for a network of several modes, by the
/// mode logits `[M, B, K]`; with dropout `masks` when given (rows per member = the
/// batch).
pub fn forward(params: &Params, per_member: &[&[Example]], masks: Option<&Masks>) -> Vec<f32> {
    let c = params.config();
    let members = c.members;
    let b = per_member.first().map_or(0, |e| e.len());
    // Blocks of at most INFER_BLOCK rows keep a step's working set in the caches.
    let parts = blocks_per_member(members, b, rayon::current_num_threads()).max(b.div_ceil(INFER_BLOCK));
    let jobs = jobs(members, b, parts);
    thread_local! {
        static CACHE: std::cell::RefCell<Cache> = std::cell::RefCell::new(Cache::default());
    }
    let run = |(m, range): &Job| {
        let ex: Vec<&Example> = per_member[*m][range.clone()].iter().collect();
        CACHE.with_borrow_mut(|cache| {
            params.net.forward(params.member(*m), &ex, masks.map(|mk| mk.rows_of(c, *m, range)), cache);
            (cache.raw().to_vec(), cache.logits().to_vec())
        })
    };
    let outs: Vec<(Vec<f32>, Vec<f32>)> = map_on_pool(&jobs, run);
    let (f, k_modes) = (c.out_features(), if c.modes > 1 { c.modes } else { 0 });
    let head_len = PRED_LEN * members * b * f;
    let mut raw = vec![0.0f32; head_len + members * b * k_modes];
    for ((m, range), (out, logits)) in jobs.iter().zip(&outs) {
        let rows = range.len();
        for k in 0..PRED_LEN {
            let src = &out[k * rows * f..(k + 1) * rows * f];
            let at = ((k * members + m) * b + range.start) * f;
            raw[at..at + src.len()].copy_from_slice(src);
        }
        let at = head_len + (m * b + range.start) * k_modes;
        raw[at..at + logits.len()].copy_from_slice(logits);
    }
    raw
}

/// The loss of one batch (plain numbers): the total, its parts, and the parts per
/// member.
#[derive(Clone, Debug, PartialEq)]
pub struct BatchLoss {
    pub total: f64,
    pub beta_nll: f64,
    pub sensing_mse: f64,
    pub member_beta_nll: Vec<f64>,
    pub member_sensing_mse: Vec<f64>,
}

/// One batch for [`Trainer::loss_and_grad`]: per member, the examples and targets of
/// the same windows.
pub struct Batch<'a> {
    pub examples: Vec<Vec<&'a Example>>,
    pub targets: Vec<Vec<&'a Targets>>,
}

/// The loss and its gradient over a batch, and Adam, for training (the caches and
/// gradient buffers kept from batch to batch).
pub struct Trainer {
    pub weights: Params,
    /// The gradient, in the weights' layout.
    pub grad: Vec<f32>,
    moments: (Vec<f32>, Vec<f32>),
    step: i32,
    jobs: Vec<(Cache, Vec<f32>)>,
    /// Row blocks per member whatever the threads (`None`: as many as keep the pool
    /// busy, [`blocks_per_member`]); the gradient's sums then run in the same order on
    /// any number of threads, so the trained weights are the same bits everywhere.
    pub fixed_blocks: Option<usize>,
    /// Several modes: winner-takes-all responsibilities instead of the posterior ones
    /// (the warm start of `TrainConfig::wta_epochs`), and the weight of the mixture
    /// mean's squared error (`TrainConfig::mean_weight`).
    pub terms: MixtureTerms,
}

impl Trainer {
    pub fn new(weights: Params) -> Self {
        let n = weights.count();
        Trainer {
            grad: vec![0.0; n],
            moments: (vec![0.0; n], vec![0.0; n]),
            weights,
            step: 0,
            jobs: Vec::new(),
            fixed_blocks: None,
            terms: MixtureTerms::default(),
        }
    }

    /// The loss of the batch (the mean over all points of all members of
    /// `beta-NLL + sensing_weight * sensing MSE`) and its gradient in `self.grad`.
    pub fn loss_and_grad(&mut self, batch: &Batch, masks: Option<&Masks>, beta: f64, sensing_weight: f64) -> BatchLoss {
        let c: NetConfig = *self.weights.config();
        let net: &Network = &self.weights.net;
        let per = net.layout.len;
        let members = c.members;
        let b = batch.examples.first().map_or(0, |e| e.len());
        let blocks = match self.fixed_blocks {
            Some(n) => n.min(b / 8).max(1),
            None => blocks_per_member(members, b, rayon::current_num_threads()),
        };
        let jobs = jobs(members, b, blocks);
        while self.jobs.len() < jobs.len() {
            self.jobs.push((Cache::default(), vec![0.0; per]));
        }
        let points = (PRED_LEN * members * b) as f32;
        let (weights, terms) = (&self.weights, self.terms);
        let run = |((cache, grad), (m, range)): (&mut (Cache, Vec<f32>), &Job)| {
            let p = weights.member(*m);
            let ex = &batch.examples[*m][range.clone()];
            let mk = masks.map(|mk| mk.rows_of(&c, *m, range));
            net.forward(p, ex, mk, cache);
            let mut d_raw = std::mem::take(&mut cache.d_raw);
            d_raw.resize(cache.raw().len(), 0.0);
            let targets = &batch.targets[*m][range.clone()];
            let (beta, sensing_weight) = (beta as f32, sensing_weight as f32);
            let sums = if c.modes > 1 {
                let mut d_logits = std::mem::take(&mut cache.d_logits);
                d_logits.resize(cache.logits().len(), 0.0);
                let out = MixtureOutputs { raw: cache.raw(), logits: cache.logits(), config: &c };
                let sums = mixture_loss_and_gradient(
                    &out,
                    ex,
                    targets,
                    beta,
                    sensing_weight,
                    points,
                    terms,
                    &mut d_raw,
                    &mut d_logits,
                );
                cache.d_logits = d_logits;
                sums
            } else {
                loss_and_gradient(cache.raw(), ex, targets, beta, sensing_weight, points, &mut d_raw)
            };
            cache.d_raw = d_raw;
            grad.fill(0.0);
            net.backward(p, mk, cache, grad);
            sums
        };
        // As [`map_on_pool`], each job with its own cache and gradient buffer.
        let sums: Vec<LossSums> = if rayon::current_num_threads() > 1 {
            self.jobs.par_iter_mut().zip(&jobs).map(run).collect()
        } else {
            self.jobs.iter_mut().zip(&jobs).map(run).collect()
        };
        self.grad.fill(0.0);
        let mut member_nll = vec![0.0; members];
        let mut member_sq = vec![0.0; members];
        for (((_, grad), (m, _)), s) in self.jobs.iter().zip(&jobs).zip(&sums) {
            for (x, y) in self.grad[m * per..(m + 1) * per].iter_mut().zip(grad) {
                *x += y;
            }
            member_nll[*m] += s.weighted_nll;
            member_sq[*m] += s.sensing_sq;
        }
        let per_member = (PRED_LEN * b) as f64;
        let beta_nll = member_nll.iter().sum::<f64>() / points as f64;
        let sensing_mse = member_sq.iter().sum::<f64>() / (3.0 * points as f64);
        BatchLoss {
            total: beta_nll + sensing_weight * sensing_mse,
            beta_nll,
            sensing_mse,
            member_beta_nll: member_nll.iter().map(|v| v / per_member).collect(),
            member_sensing_mse: member_sq.iter().map(|v| v / (3.0 * per_member)).collect(),
        }
    }

    /// One Adam step on `self.grad` (candle's `AdamW` update with no weight decay,
    /// `beta1 = 0.9`, `beta2 = 0.999`, `eps = 1e-8`).
    pub fn adam_step(&mut self, lr: f64) {
        let (beta1, beta2, eps) = (0.9f64, 0.999f64, 1e-8f64);
        self.step += 1;
        let scale_m = (1.0 / (1.0 - beta1.powi(self.step))) as f32;
        let scale_v = (1.0 / (1.0 - beta2.powi(self.step))) as f32;
        let (b1, b2, lr, eps) = (beta1 as f32, beta2 as f32, lr as f32, eps as f32);
        let (c1, c2) = ((1.0 - beta1) as f32, (1.0 - beta2) as f32);
        let (m1, m2) = &mut self.moments;
        for (((t, g), m), v) in self.weights.data.iter_mut().zip(&self.grad).zip(m1.iter_mut()).zip(m2.iter_mut()) {
            *m = *m * b1 + g * c1;
            *v = *v * b2 + g * g * c2;
            *t -= (*m * scale_m) / ((*v * scale_v).sqrt() + eps) * lr;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_cover_the_rows_once() {
        for (rows, parts) in [(64, 1), (64, 2), (7, 3), (3, 8), (0, 2)] {
            let b = blocks(rows, parts);
            assert_eq!(b.first().map_or(0, |r| r.start), 0);
            assert_eq!(b.last().map_or(0, |r| r.end), rows);
            assert!(b.windows(2).all(|w| w[0].end == w[1].start));
        }
        assert_eq!(blocks_per_member(3, 64, 1), 1);
        assert_eq!(blocks_per_member(1, 64, 2), 2);
        assert_eq!(blocks_per_member(2, 64, 2), 1);
        assert_eq!(blocks_per_member(3, 64, 2), 2);
    }
}
