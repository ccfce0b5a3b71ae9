//! pedcast's layers and training (`model::layers`, `model::kernels`) against the same
//! composition built from candle-nn's own `Linear`, `LSTM` and `GRU` and
//! differentiated by candle's autograd (`reference/`), for every cell: forward
//! outputs, the loss and every parameter's gradient (with and without dropout, with
//! and without the innovation input); finite differences of the loss; Adam against
//! candle's `AdamW`; and the validation NLL after a seeded epoch trained both ways.

mod reference;

use candle_nn::optim::{AdamW, Optimizer, ParamsAdamW};
use pedcast::data::scenarios::all_tracks;
use pedcast::data::windows_of;
use pedcast::filter::{RLevel, Sampler};
use pedcast::forecast::Sensing;
use pedcast::model::features::{training_example, Example, ExampleRecipe, Targets};
use pedcast::model::kernels::{self, Batch, Trainer};
use pedcast::model::layers::CellKind;
use pedcast::model::network::{Masks, NetConfig, Params};
use pedcast::model::train::{validation_nll, TrainConfig};
use rand::{Rng, SeedableRng};
use reference::Reference;

const BETA: f64 = 0.5;
const SENSING_WEIGHT: f64 = 1.0;

/// Parameters with every entry drawn uniformly from (-0.3, 0.3), head included (the
/// initial head is zero, which would hide most of the gradient paths).
fn random_params(config: NetConfig, seed: u64) -> Params {
    let mut p = Params::init(config, &(0..config.members as u64).collect::<Vec<_>>());
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    for v in &mut p.data {
        *v = rng.random_range(-0.3..0.3);
    }
    p
}

/// Training examples of scenario windows, one list per member.
fn examples(members: usize, batch: usize, seed: u64) -> Vec<Vec<(Example, Targets)>> {
    let windows = windows_of(&all_tracks(1));
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    (0..members)
        .map(|m| {
            (0..batch)
                .map(|i| {
                    let w = &windows[(i * 7 + m * 13) % windows.len()];
                    let mut e = training_example(w, 0.04, Sampler::Cts, &ExampleRecipe::default(), &mut rng);
                    // Innovation features that vary, for the networks that read them.
                    e.0.set_innovations(&(0..8).map(|k| 0.3 + 0.2 * (k + i) as f64 % 1.7).collect::<Vec<_>>());
                    e
                })
                .collect()
        })
        .collect()
}

fn batch_of(data: &[Vec<(Example, Targets)>]) -> Batch<'_> {
    Batch {
        examples: data.iter().map(|d| d.iter().map(|e| &e.0).collect()).collect(),
        targets: data.iter().map(|d| d.iter().map(|e| &e.1).collect()).collect(),
    }
}

/// `max |a - b| / max |b|`.
fn relative_gap(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs() as f64));
    let gap = a.iter().zip(b).fold(0.0f64, |m, (x, y)| m.max((x - y).abs() as f64));
    gap / scale.max(1e-30)
}

fn check_against_candle(config: NetConfig, dropout: Option<f64>) {
    check_against_candle_at(config, dropout, BETA);
}

fn check_against_candle_at(config: NetConfig, dropout: Option<f64>, beta: f64) {
    let p = random_params(config, 7);
    let data = examples(config.members, 11, 3);
    let masks = dropout.map(|q| Masks::draw(&config, 11, q, &mut rand::rngs::StdRng::seed_from_u64(5)));
    let r = Reference::new(&p);
    let (raw_ref, loss_ref) = reference::graph(&r, &data, masks.as_ref(), beta, SENSING_WEIGHT);
    let grad_ref = r.to_params(Some(&loss_ref.backward().unwrap()));
    let raw_ref: Vec<f32> = raw_ref.flatten_all().unwrap().to_vec1().unwrap();
    let loss_ref = loss_ref.to_scalar::<f32>().unwrap() as f64;
    // The forward as inference runs it.
    let per_member: Vec<Vec<Example>> = data.iter().map(|d| d.iter().map(|e| e.0.clone()).collect()).collect();
    let refs: Vec<&[Example]> = per_member.iter().map(|v| v.as_slice()).collect();
    let raw = kernels::forward(&p, &refs, masks.as_ref());
    assert!(relative_gap(&raw, &raw_ref) < 1e-5, "raw outputs: {}", relative_gap(&raw, &raw_ref));
    // The loss and its gradient as training runs them.
    let mut trainer = Trainer::new(p.clone());
    let l = trainer.loss_and_grad(&batch_of(&data), masks.as_ref(), beta, SENSING_WEIGHT);
    // (With several modes and beta > 0 the reference's value is not the loss, only its
    // gradient is.)
    if config.modes == 1 || beta == 0.0 {
        assert!((l.total - loss_ref).abs() < 1e-5 * (1.0 + loss_ref.abs()), "loss {} vs {loss_ref}", l.total);
    }
    let grad = Params { data: trainer.grad.clone(), ..p.clone() };
    for slot in &p.net.layout.slots {
        let (ours, theirs) = (grad.tensor(slot).1, grad_ref.tensor(slot).1);
        let gap = relative_gap(&ours, &theirs);
        assert!(gap < 1e-5, "gradient of {}: relative gap {gap}", slot.name);
        assert!(theirs.iter().any(|v| v.abs() > 1e-7), "{} gets a gradient", slot.name);
    }
}

fn small(members: usize, cell: CellKind) -> NetConfig {
    NetConfig { embed: 8, hidden: 12, members, nis_input: false, cell, ..Default::default() }
}

#[test]
fn an_lstm_ensemble_matches_candle_nn() {
    check_against_candle(small(3, CellKind::Lstm), None);
}

#[test]
fn a_gru_ensemble_matches_candle_nn() {
    check_against_candle(small(3, CellKind::Gru), None);
}

#[test]
fn the_reference_sizes_with_innovations_match_candle_nn() {
    for cell in CellKind::ALL {
        check_against_candle(NetConfig { members: 2, nis_input: true, cell, ..Default::default() }, None);
    }
}

#[test]
fn both_cells_match_candle_nn_under_dropout() {
    for cell in CellKind::ALL {
        check_against_candle(small(1, cell), Some(0.3));
    }
}

/// Several modes: the wider head, the mode weights' layer and the path-level mixture
/// NLL (beta = 0, and the beta-weighted gradient) against candle's autograd, for both
/// cells and under dropout.
#[test]
fn several_modes_match_candle_nn() {
    for (cell, beta, dropout, still_mode) in
        [(CellKind::Lstm, 0.0, None, false), (CellKind::Gru, 0.5, None, true), (CellKind::Lstm, 0.5, Some(0.3), true)]
    {
        let config = NetConfig { modes: 3, speed_floor_mps: 0.5, still_mode, ..small(2, cell) };
        check_against_candle_at(config, dropout, beta);
    }
}

/// Central differences of the loss against the analytic gradient, at a few
/// coordinates of every parameter; with beta = 0, since the beta-NLL's weight is behind
/// a stop-gradient (the gradient leaves out the weight's own derivative by design).
#[test]
fn the_gradient_matches_finite_differences() {
    for cell in CellKind::ALL {
        let config = NetConfig { embed: 4, hidden: 6, members: 1, nis_input: false, cell, ..Default::default() };
        let p = random_params(config, 11);
        let data = examples(1, 6, 4);
        let mut trainer = Trainer::new(p.clone());
        trainer.loss_and_grad(&batch_of(&data), None, 0.0, SENSING_WEIGHT);
        let grad = trainer.grad.clone();
        let mut checked = 0;
        for slot in &p.net.layout.slots {
            let r = slot.range.clone();
            for j in [r.start, (r.start + r.end) / 2, r.end - 1] {
                let mut at = |delta: f32| {
                    trainer.weights = p.clone();
                    trainer.weights.data[j] += delta;
                    trainer.loss_and_grad(&batch_of(&data), None, 0.0, SENSING_WEIGHT).total
                };
                let eps = 1e-3f32;
                let fd = (at(eps) - at(-eps)) / (2.0 * eps as f64);
                let g = grad[j] as f64;
                assert!(
                    (fd - g).abs() < 2e-3 + 2e-2 * g.abs(),
                    "{cell} {}[{j}]: finite difference {fd}, gradient {g}",
                    slot.name
                );
                checked += 1;
            }
        }
        assert_eq!(checked, 3 * p.net.layout.slots.len());
    }
}

/// The same Adam steps as candle's `AdamW` with no weight decay, on the same gradients.
#[test]
fn adam_matches_candle_adamw() {
    let config = NetConfig { embed: 4, hidden: 6, members: 2, ..Default::default() };
    let p = random_params(config, 13);
    let data = examples(2, 5, 6);
    let mut trainer = Trainer::new(p.clone());
    let reference = Reference::new(&p);
    let mut opt =
        AdamW::new(reference.all_vars(), ParamsAdamW { lr: 1e-2, weight_decay: 0.0, ..Default::default() }).unwrap();
    for _ in 0..3 {
        trainer.loss_and_grad(&batch_of(&data), None, BETA, SENSING_WEIGHT);
        trainer.adam_step(1e-2);
        opt.backward_step(&reference::graph(&reference, &data, None, BETA, SENSING_WEIGHT).1).unwrap();
    }
    let after = reference.to_params(None);
    for slot in &p.net.layout.slots {
        let gap = relative_gap(&trainer.weights.tensor(slot).1, &after.tensor(slot).1);
        assert!(gap < 1e-4, "{} after three steps: relative gap {gap}", slot.name);
    }
    assert_ne!(trainer.weights, p, "the steps moved the weights");
}

/// One seeded epoch trained by pedcast and by candle-nn's layers with candle's `AdamW`
/// on the same batches reaches the same validation NLL, for each cell.
#[test]
fn one_seeded_epoch_gives_the_candle_validation_nll() {
    for cell in CellKind::ALL {
        let cfg = TrainConfig {
            net: NetConfig { embed: 16, hidden: 32, members: 2, nis_input: false, cell, ..Default::default() },
            ..TrainConfig::ensemble(2, 0.036)
        };
        let windows = windows_of(&all_tracks(1));
        let (train_w, val_w) = windows.split_at(windows.len() * 3 / 4);
        let train_w = &train_w[..train_w.len().min(640)];
        let p0 = Params::init(cfg.net, &[cfg.member_seed(0), cfg.member_seed(1)]);
        let mut rng = rand::rngs::StdRng::seed_from_u64(21);
        let data: Vec<Vec<(Example, Targets)>> = (0..2)
            .map(|_| {
                train_w
                    .iter()
                    .map(|w| training_example(w, cfg.q, Sampler::Cts, &ExampleRecipe::default(), &mut rng))
                    .collect()
            })
            .collect();
        let chunks = || {
            (0..train_w.len())
                .step_by(64)
                .map(|start| data.iter().map(|d| d[start..(start + 64).min(d.len())].to_vec()).collect::<Vec<Vec<_>>>())
        };
        let mut trainer = Trainer::new(p0.clone());
        for chunk in chunks() {
            trainer.loss_and_grad(&batch_of(&chunk), None, cfg.beta, cfg.sensing_weight);
            trainer.adam_step(cfg.learning_rate);
        }
        let reference = Reference::new(&p0);
        let adam = ParamsAdamW { lr: cfg.learning_rate, weight_decay: 0.0, ..Default::default() };
        let mut opt = AdamW::new(reference.all_vars(), adam).unwrap();
        for chunk in chunks() {
            opt.backward_step(&reference::graph(&reference, &chunk, None, cfg.beta, cfg.sensing_weight).1).unwrap();
        }
        let sensing = Sensing::new(cfg.q, RLevel::from_percent(5.0).unwrap(), 7).unwrap();
        let ours = validation_nll(&trainer.weights, &cfg, val_w, &sensing);
        let theirs = validation_nll(&reference.to_params(None), &cfg, val_w, &sensing);
        let untrained = validation_nll(&p0, &cfg, val_w, &sensing);
        assert!((ours - theirs).abs() < 1e-3, "{cell}: validation NLL {ours} (pedcast) vs {theirs} (candle-nn)");
        assert!((ours - untrained).abs() > 1e-2, "{cell}: the epoch changed the NLL: {untrained} -> {ours}");
    }
}

/// Split over two threads (row blocks per member), the loss, the gradient and the
/// forward outputs are those of one thread, up to the order of the sums.
#[test]
fn two_threads_give_the_one_thread_results() {
    for cell in CellKind::ALL {
        let config = NetConfig { embed: 8, hidden: 12, members: 3, nis_input: true, cell, ..Default::default() };
        let p = random_params(config, 17);
        let data = examples(3, 40, 8);
        let per_member: Vec<Vec<Example>> = data.iter().map(|d| d.iter().map(|e| e.0.clone()).collect()).collect();
        let refs: Vec<&[Example]> = per_member.iter().map(|v| v.as_slice()).collect();
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut trainer = Trainer::new(p.clone());
                let l = trainer.loss_and_grad(&batch_of(&data), None, BETA, SENSING_WEIGHT);
                (l.total, trainer.grad, kernels::forward(&p, &refs, None))
            })
        };
        let (l1, g1, raw1) = run(1);
        let (l2, g2, raw2) = run(2);
        assert!((l1 - l2).abs() < 1e-6 * l1.abs().max(1.0), "{l1} vs {l2}");
        assert!(relative_gap(&raw2, &raw1) < 1e-6);
        for slot in &p.net.layout.slots {
            let r = slot.range.clone();
            assert!(relative_gap(&g2[r.clone()], &g1[r]) < 1e-5, "{cell} {}", slot.name);
        }
    }
}
