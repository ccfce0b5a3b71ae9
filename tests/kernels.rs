//! The hand-written kernels (`model::kernels`) against candle's autograd on the same
//! weights and inputs: forward outputs, the loss, every parameter's gradient (with
//! and without dropout masks, with and without the innovation input), finite
//! differences of the loss, Adam against candle's `AdamW`, and the validation NLL
//! after a seeded epoch trained both ways.

use candle_core::{Device, Tensor};
use candle_nn::optim::{AdamW, Optimizer, ParamsAdamW};
use pedcast::data::scenarios::all_tracks;
use pedcast::data::{windows_of, PRED_LEN};
use pedcast::filter::{RLevel, Sampler};
use pedcast::forecast::Sensing;
use pedcast::model::features::{training_example, Example, ExampleRecipe, Targets};
use pedcast::model::forecaster::{cv_offsets, input_tensors};
use pedcast::model::kernels::{self, Batch, Trainer, Weights};
use pedcast::model::loss::loss;
use pedcast::model::network::{decode, forward, Masks, NetConfig, Params};
use pedcast::model::train::{validation_nll, TrainConfig};
use rand::{Rng, SeedableRng};

const BETA: f64 = 0.5;
const SENSING_WEIGHT: f64 = 1.0;

/// Parameters with every entry drawn uniformly from (-0.3, 0.3), head included (the
/// initial head is zero, which would hide most of the gradient paths).
fn random_params(config: NetConfig, seed: u64) -> Params {
    let p = Params::init(config, &(0..config.members as u64).collect::<Vec<_>>(), &Device::Cpu).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    for v in p.vars.values() {
        let vals: Vec<f32> = (0..v.elem_count()).map(|_| rng.random_range(-0.3..0.3)).collect();
        v.set(&Tensor::from_vec(vals, v.shape(), &Device::Cpu).unwrap()).unwrap();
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

/// The candle graph on `data`: its raw outputs and its loss (a graph to differentiate).
fn candle_graph(p: &Params, data: &[Vec<(Example, Targets)>], masks: Option<&Masks>) -> (Tensor, Tensor) {
    let dev = Device::Cpu;
    let per_member: Vec<Vec<Example>> = data.iter().map(|d| d.iter().map(|e| e.0.clone()).collect()).collect();
    let refs: Vec<&[Example]> = per_member.iter().map(|v| v.as_slice()).collect();
    let (obs, speed) = input_tensors(&refs, p.config.in_features(), &dev).unwrap();
    let (m, b) = (data.len(), data[0].len());
    let mut fut = Vec::new();
    let mut sens = Vec::new();
    for k in 0..PRED_LEN {
        for d in data {
            for e in d {
                fut.extend_from_slice(&e.1.future[k]);
                sens.extend_from_slice(&e.1.sensing[k]);
            }
        }
    }
    let target = Tensor::from_vec(fut, (PRED_LEN, m, b, 2), &dev).unwrap();
    let sens_target = Tensor::from_vec(sens, (PRED_LEN, m, b, 3), &dev).unwrap();
    let tensor_masks = masks.map(|mk| mk.to_tensors(&p.config, &dev).unwrap());
    let raw = forward(p, &obs, PRED_LEN, tensor_masks.as_ref()).unwrap();
    let out = decode(&raw, &speed, &cv_offsets(&dev).unwrap()).unwrap();
    let parts = loss(&out, &target, &sens_target, BETA, SENSING_WEIGHT).unwrap();
    (raw, parts.total)
}

/// The candle graph's raw outputs, loss and gradients (in `kernels::NAMES` order).
fn candle_reference(
    p: &Params,
    data: &[Vec<(Example, Targets)>],
    masks: Option<&Masks>,
) -> (Vec<f32>, f64, Vec<Vec<f32>>) {
    let (raw, total) = candle_graph(p, data, masks);
    let grads = total.backward().unwrap();
    let g = kernels::NAMES
        .iter()
        .map(|n| grads.get(p.vars[*n].as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap())
        .collect();
    (raw.flatten_all().unwrap().to_vec1().unwrap(), total.to_scalar::<f32>().unwrap() as f64, g)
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
    let p = random_params(config, 7);
    let data = examples(config.members, 11, 3);
    let masks = dropout.map(|q| Masks::draw(&config, 11, q, &mut rand::rngs::StdRng::seed_from_u64(5)));
    let (raw_ref, loss_ref, grad_ref) = candle_reference(&p, &data, masks.as_ref());
    // The forward as inference runs it.
    let per_member: Vec<Vec<Example>> = data.iter().map(|d| d.iter().map(|e| e.0.clone()).collect()).collect();
    let refs: Vec<&[Example]> = per_member.iter().map(|v| v.as_slice()).collect();
    let raw = kernels::forward(&p, &refs, masks.as_ref()).unwrap();
    assert!(relative_gap(&raw, &raw_ref) < 1e-5, "raw outputs: {}", relative_gap(&raw, &raw_ref));
    // The loss and its gradient as training runs them.
    let mut trainer = Trainer::new(Weights::from_params(&p).unwrap());
    let l = trainer.loss_and_grad(&batch_of(&data), masks.as_ref(), BETA, SENSING_WEIGHT);
    assert!((l.total - loss_ref).abs() < 1e-5 * (1.0 + loss_ref.abs()), "loss {} vs {loss_ref}", l.total);
    for (i, name) in kernels::NAMES.iter().enumerate() {
        let gap = relative_gap(&trainer.grad.data[i], &grad_ref[i]);
        assert!(gap < 1e-5, "gradient of {name}: relative gap {gap}");
        assert!(grad_ref[i].iter().any(|v| v.abs() > 1e-7), "{name} gets a gradient");
    }
}

#[test]
fn kernels_match_candle_for_an_ensemble() {
    check_against_candle(NetConfig { embed: 8, hidden: 12, members: 3, nis_input: false }, None);
}

#[test]
fn kernels_match_candle_for_the_reference_sizes_with_innovations() {
    check_against_candle(NetConfig { members: 2, nis_input: true, ..Default::default() }, None);
}

#[test]
fn kernels_match_candle_under_dropout() {
    check_against_candle(NetConfig { embed: 8, hidden: 12, members: 1, nis_input: false }, Some(0.3));
}

/// Central differences of the loss against the analytic gradient, at a few
/// coordinates of every parameter; with beta = 0, since the beta-NLL's weight is behind
/// a stop-gradient (the gradient leaves out the weight's own derivative by design).
#[test]
fn the_gradient_matches_finite_differences() {
    let config = NetConfig { embed: 4, hidden: 6, members: 1, nis_input: false };
    let p = random_params(config, 11);
    let data = examples(1, 6, 4);
    let mut trainer = Trainer::new(Weights::from_params(&p).unwrap());
    trainer.loss_and_grad(&batch_of(&data), None, 0.0, SENSING_WEIGHT);
    let grad = trainer.grad.clone();
    let base = trainer.weights.clone();
    let eps = 1e-3f32;
    let mut checked = 0;
    for i in 0..kernels::NAMES.len() {
        let n = base.data[i].len();
        for j in [0, n / 2, n - 1] {
            let mut at = |delta: f32| {
                trainer.weights = base.clone();
                trainer.weights.data[i][j] += delta;
                trainer.loss_and_grad(&batch_of(&data), None, 0.0, SENSING_WEIGHT).total
            };
            let fd = (at(eps) - at(-eps)) / (2.0 * eps as f64);
            let g = grad.data[i][j] as f64;
            assert!(
                (fd - g).abs() < 2e-3 + 2e-2 * g.abs(),
                "{}[{j}]: finite difference {fd}, gradient {g}",
                kernels::NAMES[i]
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 30);
}

/// The same Adam steps as candle's `AdamW` with no weight decay, on the same gradients.
#[test]
fn adam_matches_candle_adamw() {
    let config = NetConfig { embed: 4, hidden: 6, members: 2, nis_input: false };
    let p = random_params(config, 13);
    let data = examples(2, 5, 6);
    let mut trainer = Trainer::new(Weights::from_params(&p).unwrap());
    let reference = p.snapshot().unwrap();
    let mut opt =
        AdamW::new(reference.all_vars(), ParamsAdamW { lr: 1e-2, weight_decay: 0.0, ..Default::default() }).unwrap();
    for _ in 0..3 {
        trainer.loss_and_grad(&batch_of(&data), None, BETA, SENSING_WEIGHT);
        trainer.adam_step(1e-2);
        opt.backward_step(&candle_graph(&reference, &data, None).1).unwrap();
    }
    let after = Weights::from_params(&reference).unwrap();
    for (i, name) in kernels::NAMES.iter().enumerate() {
        let gap = relative_gap(&trainer.weights.data[i], &after.data[i]);
        assert!(gap < 1e-4, "{name} after three steps: relative gap {gap}");
    }
    assert_ne!(trainer.weights, Weights::from_params(&p).unwrap(), "the steps moved the weights");
}

/// One seeded epoch trained with the kernels and with candle's graph and `AdamW` on the
/// same batches reaches the same validation NLL.
#[test]
fn one_seeded_epoch_gives_the_candle_validation_nll() {
    let cfg = TrainConfig {
        net: NetConfig { embed: 16, hidden: 32, members: 2, nis_input: false },
        ..TrainConfig::ensemble(2, 0.036)
    };
    let windows = windows_of(&all_tracks(1));
    let (train_w, val_w) = windows.split_at(windows.len() * 3 / 4);
    let train_w = &train_w[..train_w.len().min(640)];
    let p0 = Params::init(cfg.net, &[cfg.member_seed(0), cfg.member_seed(1)], &Device::Cpu).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(21);
    let data: Vec<Vec<(Example, Targets)>> = (0..2)
        .map(|_| {
            train_w
                .iter()
                .map(|w| training_example(w, cfg.q, Sampler::Cts, &ExampleRecipe::default(), &mut rng))
                .collect()
        })
        .collect();
    // Kernels.
    let mut trainer = Trainer::new(Weights::from_params(&p0).unwrap());
    for start in (0..train_w.len()).step_by(64) {
        let chunk: Vec<Vec<(Example, Targets)>> =
            data.iter().map(|d| d[start..(start + 64).min(d.len())].to_vec()).collect();
        trainer.loss_and_grad(&batch_of(&chunk), None, cfg.beta, cfg.sensing_weight);
        trainer.adam_step(cfg.learning_rate);
    }
    // Candle.
    let reference = p0.snapshot().unwrap();
    let mut opt = AdamW::new(
        reference.all_vars(),
        ParamsAdamW { lr: cfg.learning_rate, weight_decay: 0.0, ..Default::default() },
    )
    .unwrap();
    for start in (0..train_w.len()).step_by(64) {
        let chunk: Vec<Vec<(Example, Targets)>> =
            data.iter().map(|d| d[start..(start + 64).min(d.len())].to_vec()).collect();
        opt.backward_step(&candle_graph(&reference, &chunk, None).1).unwrap();
    }
    let sensing = Sensing::new(cfg.q, RLevel::from_percent(5.0).unwrap(), 7).unwrap();
    let ours = validation_nll(&trainer.weights.to_params().unwrap(), &cfg, val_w, &sensing).unwrap();
    let theirs = validation_nll(&reference, &cfg, val_w, &sensing).unwrap();
    let untrained = validation_nll(&p0, &cfg, val_w, &sensing).unwrap();
    assert!((ours - theirs).abs() < 1e-3, "validation NLL {ours} (kernels) vs {theirs} (candle)");
    assert!((ours - untrained).abs() > 1e-2, "the epoch changed the NLL: {untrained} -> {ours}");
}

/// Split over two threads (row blocks per member), the loss, the gradient and the
/// forward outputs are those of one thread, up to the order of the sums.
#[test]
fn two_threads_give_the_one_thread_results() {
    let config = NetConfig { embed: 8, hidden: 12, members: 3, nis_input: true };
    let p = random_params(config, 17);
    let data = examples(3, 40, 8);
    let per_member: Vec<Vec<Example>> = data.iter().map(|d| d.iter().map(|e| e.0.clone()).collect()).collect();
    let refs: Vec<&[Example]> = per_member.iter().map(|v| v.as_slice()).collect();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut trainer = Trainer::new(Weights::from_params(&p).unwrap());
            let l = trainer.loss_and_grad(&batch_of(&data), None, BETA, SENSING_WEIGHT);
            (l.total, trainer.grad, kernels::forward(&p, &refs, None).unwrap())
        })
    };
    let (l1, g1, raw1) = run(1);
    let (l2, g2, raw2) = run(2);
    assert!((l1 - l2).abs() < 1e-6 * l1.abs().max(1.0), "{l1} vs {l2}");
    assert!(relative_gap(&raw2, &raw1) < 1e-6);
    for (i, name) in kernels::NAMES.iter().enumerate() {
        assert!(relative_gap(&g2.data[i], &g1.data[i]) < 1e-5, "{name}");
    }
}
