//! The independent reference for pedcast's layers: the same encoder-decoder composed
//! of candle-nn's own `Linear`, `LSTM` and `GRU` (PyTorch's layouts and gate orders),
//! stepped by candle-nn and differentiated by candle's autograd, with the loss
//! written in candle's tensor ops. Member by member, from pedcast's parameters.
//!
//! Dropout follows pedcast's definition: the embedding, the recurrent `h` that each
//! step reads (the state handed to candle-nn's `step` has its `h` masked), and the
//! head's input.
#![allow(dead_code)]

use candle_core::{DType, Device, Result, Tensor, Var, D};
use candle_nn::rnn::{GRUConfig, GRUState, LSTMConfig, LSTMState, GRU, LSTM, RNN};
use candle_nn::{Linear, Module, VarBuilder};
use pedcast::data::{OBS_LEN, PRED_LEN};
use pedcast::filter::DT_S;
use pedcast::model::features::{Example, Targets};
use pedcast::model::layers::CellKind;
use pedcast::model::network::{Masks, Params};
use std::collections::HashMap;

/// One member's parameters as candle variables, by pedcast's names, in candle-nn's
/// layouts (weights `[out, in]`, biases `[n]`).
pub struct Member {
    pub vars: Vec<(String, Var)>,
}

/// The candle variables of every member of `params`.
pub struct Reference {
    pub params: Params,
    pub members: Vec<Member>,
}

/// Whether pedcast's parameter `name` is a weight `[in, out]` (candle-nn's is
/// `[out, in]`).
fn is_weight(name: &str) -> bool {
    name.ends_with(".w") || name.ends_with(".w_ih") || name.ends_with(".w_hh")
}

fn transposed(values: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0.0; values.len()];
    for i in 0..rows {
        for j in 0..cols {
            out[j * rows + i] = values[i * cols + j];
        }
    }
    out
}

impl Reference {
    pub fn new(params: &Params) -> Self {
        let dev = Device::Cpu;
        let members = (0..params.config().members)
            .map(|m| {
                let p = params.member(m);
                let vars = params
                    .net
                    .layout
                    .slots
                    .iter()
                    .map(|s| {
                        let v = &p[s.range.clone()];
                        let t = if is_weight(&s.name) {
                            let (i, o) = (s.shape[0], s.shape[1]);
                            Tensor::from_vec(transposed(v, i, o), (o, i), &dev).unwrap()
                        } else {
                            Tensor::from_vec(v.to_vec(), v.len(), &dev).unwrap()
                        };
                        (s.name.clone(), Var::from_tensor(&t).unwrap())
                    })
                    .collect();
                Member { vars }
            })
            .collect();
        Reference { params: params.clone(), members }
    }

    pub fn all_vars(&self) -> Vec<Var> {
        self.members.iter().flat_map(|m| m.vars.iter().map(|(_, v)| v.clone())).collect()
    }

    /// Values per member of every variable, back in pedcast's layout: the current
    /// values (`grads` `None`) or their gradients.
    pub fn to_params(&self, grads: Option<&candle_core::backprop::GradStore>) -> Params {
        let mut out = self.params.clone();
        let n = out.net.layout.len;
        for (m, member) in self.members.iter().enumerate() {
            for (slot, (name, var)) in self.params.net.layout.slots.iter().zip(&member.vars) {
                assert_eq!(&slot.name, name);
                let t = match grads {
                    None => var.as_tensor().clone(),
                    Some(g) => g.get(var.as_tensor()).cloned().unwrap_or_else(|| var.as_tensor().zeros_like().unwrap()),
                };
                let v: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
                let v = if is_weight(name) { transposed(&v, slot.shape[1], slot.shape[0]) } else { v };
                out.data[m * n + slot.range.start..m * n + slot.range.end].copy_from_slice(&v);
            }
        }
        out
    }
}

impl Member {
    fn get(&self, name: &str) -> Tensor {
        self.vars.iter().find(|(n, _)| n == name).map(|(_, v)| v.as_tensor().clone()).unwrap()
    }

    fn linear(&self, name: &str) -> Linear {
        Linear::new(self.get(&format!("{name}.w")), Some(self.get(&format!("{name}.b"))))
    }

    fn recurrent(&self, name: &str, cell: CellKind, inputs: usize, hidden: usize) -> Rnn {
        let dev = Device::Cpu;
        let name = format!("{name}_{}", cell.name());
        let mut t = HashMap::new();
        t.insert("weight_ih_l0".to_string(), self.get(&format!("{name}.w_ih")));
        t.insert("weight_hh_l0".to_string(), self.get(&format!("{name}.w_hh")));
        match cell {
            CellKind::Lstm => {
                t.insert("bias_ih_l0".to_string(), self.get(&format!("{name}.b")));
                let vb = VarBuilder::from_tensors(t, DType::F32, &dev);
                let config = LSTMConfig { b_hh_init: None, ..Default::default() };
                Rnn::Lstm(LSTM::new(inputs, hidden, config, vb).unwrap())
            }
            CellKind::Gru => {
                t.insert("bias_ih_l0".to_string(), self.get(&format!("{name}.b_ih")));
                t.insert("bias_hh_l0".to_string(), self.get(&format!("{name}.b_hh")));
                let vb = VarBuilder::from_tensors(t, DType::F32, &dev);
                Rnn::Gru(GRU::new(inputs, hidden, GRUConfig::default(), vb).unwrap())
            }
        }
    }
}

enum Rnn {
    Lstm(LSTM),
    Gru(GRU),
}

#[derive(Clone)]
enum State {
    Lstm(LSTMState),
    Gru(GRUState),
}

impl State {
    fn h(&self) -> &Tensor {
        match self {
            State::Lstm(s) => &s.h,
            State::Gru(s) => &s.h,
        }
    }
}

impl Rnn {
    fn zero_state(&self, rows: usize) -> State {
        match self {
            Rnn::Lstm(l) => State::Lstm(l.zero_state(rows).unwrap()),
            Rnn::Gru(g) => State::Gru(g.zero_state(rows).unwrap()),
        }
    }

    /// One step from `state` with its `h` masked.
    fn step(&self, x: &Tensor, state: &State, mask: Option<&Tensor>) -> Result<State> {
        let h = match mask {
            Some(m) => state.h().mul(m)?,
            None => state.h().clone(),
        };
        Ok(match (self, state) {
            (Rnn::Lstm(l), State::Lstm(s)) => State::Lstm(l.step(x, &LSTMState::new(h, s.c.clone()))?),
            (Rnn::Gru(g), State::Gru(_)) => State::Gru(g.step(x, &GRUState { h })?),
            _ => unreachable!("a state of the layer's own cell"),
        })
    }
}

/// Member `m`'s masks as tensors `[B, width]`: embed, encoder h, decoder h, head.
fn member_masks(masks: &Masks, m: usize, embed: usize, hidden: usize) -> [Tensor; 4] {
    let dev = Device::Cpu;
    let b = masks.rows;
    let part = |v: &[f32], w: usize| Tensor::from_vec(v[m * b * w..(m + 1) * b * w].to_vec(), (b, w), &dev).unwrap();
    [part(&masks.embed, embed), part(&masks.enc_h, hidden), part(&masks.dec_h, hidden), part(&masks.head, hidden)]
}

/// The raw head outputs `[P, M, B, F]` of every member on its own examples, and for a
/// network of several modes the mode logits `[M, B, K]` from the encoder's last `h`.
pub fn forward(r: &Reference, per_member: &[Vec<Example>], masks: Option<&Masks>) -> (Tensor, Option<Tensor>) {
    let dev = Device::Cpu;
    let c = *r.params.config();
    let nf = c.in_features();
    let mut logits = Vec::new();
    let outs: Vec<Tensor> = r
        .members
        .iter()
        .zip(per_member)
        .enumerate()
        .map(|(m, (member, ex))| {
            let b = ex.len();
            let mk = masks.map(|mk| member_masks(mk, m, c.embed, c.hidden));
            let embed = member.linear("enc_embed");
            let encoder = member.recurrent("enc", c.cell, c.embed, c.hidden);
            let decoder = member.recurrent("dec", c.cell, c.hidden, c.hidden);
            let head = member.linear("head");
            let mut state = encoder.zero_state(b);
            for t in 0..OBS_LEN {
                let x: Vec<f32> = ex.iter().flat_map(|e| e.feats[t][..nf].to_vec()).collect();
                let x = Tensor::from_vec(x, (b, nf), &dev).unwrap();
                let mut emb = embed.forward(&x).unwrap().relu().unwrap();
                if let Some(mk) = &mk {
                    emb = emb.mul(&mk[0]).unwrap();
                }
                state = encoder.step(&emb, &state, mk.as_ref().map(|mk| &mk[1])).unwrap();
            }
            let context = state.h().clone();
            if c.modes > 1 {
                logits.push(member.linear("modes").forward(&context).unwrap());
            }
            let steps: Vec<Tensor> = (0..PRED_LEN)
                .map(|_| {
                    state = decoder.step(&context, &state, mk.as_ref().map(|mk| &mk[2])).unwrap();
                    let h = match &mk {
                        Some(mk) => state.h().mul(&mk[3]).unwrap(),
                        None => state.h().clone(),
                    };
                    head.forward(&h).unwrap()
                })
                .collect();
            Tensor::stack(&steps, 0).unwrap() // [P, B, F]
        })
        .collect();
    let logits = (!logits.is_empty()).then(|| Tensor::stack(&logits, 0).unwrap());
    (Tensor::stack(&outs, 1).unwrap(), logits)
}

/// The head outputs decoded: mean `[P, M, B, 2]` (m), `log sigma_x`, `log sigma_y`,
/// `rho` and the sensing covariance entries `/ 0.09` `[P, M, B, 3]`.
pub struct HeadOutputs {
    pub mean: Tensor,
    pub log_sx: Tensor,
    pub log_sy: Tensor,
    pub rho: Tensor,
    pub sensing: Tensor,
}

/// `speed` `[M, B, 1]` (m/s).
pub fn decode(raw: &Tensor, speed: &Tensor) -> Result<HeadOutputs> {
    let dev = raw.device();
    let cv: Vec<f32> = (1..=PRED_LEN).flat_map(|k| [(k as f64 * DT_S) as f32, 0.0]).collect();
    let cv = Tensor::from_vec(cv, (PRED_LEN, 1, 1, 2), dev)?;
    let corr = raw.narrow(D::Minus1, 0, 2)?;
    let mean = cv.broadcast_add(&corr)?.broadcast_mul(speed)?;
    let log_sx = raw.narrow(D::Minus1, 2, 1)?;
    let log_sy = raw.narrow(D::Minus1, 3, 1)?;
    let rho = raw.narrow(D::Minus1, 4, 1)?.tanh()?;
    let l11 = raw.narrow(D::Minus1, 5, 1)?.exp()?;
    let l21 = raw.narrow(D::Minus1, 6, 1)?;
    let l22 = raw.narrow(D::Minus1, 7, 1)?.exp()?;
    let sensing = Tensor::cat(&[l11.sqr()?, l11.mul(&l21)?, l21.sqr()?.add(&l22.sqr()?)?], D::Minus1)?;
    Ok(HeadOutputs { mean, log_sx, log_sy, rho, sensing })
}

/// `mean(stop(det^(beta/2)) NLL) + sensing_weight * mean((S - S_kf)^2)`.
pub fn loss(
    out: &HeadOutputs,
    target: &Tensor,
    sensing_target: &Tensor,
    beta: f64,
    sensing_weight: f64,
) -> Result<Tensor> {
    let d = target.sub(&out.mean)?;
    let z1 = d.narrow(D::Minus1, 0, 1)?.div(&out.log_sx.exp()?)?;
    let z2 = d.narrow(D::Minus1, 1, 1)?.div(&out.log_sy.exp()?)?;
    let one_m_r2 = out.rho.sqr()?.affine(-1.0, 1.0)?.clamp(1e-6, 1.0)?;
    let quad = z1.sqr()?.add(&z2.sqr()?)?.sub(&z1.mul(&z2)?.mul(&out.rho)?.affine(2.0, 0.0)?)?.div(&one_m_r2)?;
    let log_det_half = out.log_sx.add(&out.log_sy)?.add(&one_m_r2.log()?.affine(0.5, 0.0)?)?;
    let nll = log_det_half.add(&quad.affine(0.5, 0.0)?)?.affine(1.0, (2.0 * std::f64::consts::PI).ln())?;
    let weighted = if beta == 0.0 { nll } else { nll.mul(&log_det_half.affine(beta, 0.0)?.exp()?.detach())? };
    let sensing = out.sensing.sub(sensing_target)?.sqr()?.mean_all()?;
    weighted.mean_all()?.add(&sensing.affine(sensing_weight, 0.0)?)
}

/// The raw outputs and the loss of the reference on `data` (per member, the examples
/// and targets of its windows): a graph to differentiate.
pub fn graph(
    r: &Reference,
    data: &[Vec<(Example, Targets)>],
    masks: Option<&Masks>,
    beta: f64,
    sensing_weight: f64,
) -> (Tensor, Tensor) {
    let dev = Device::Cpu;
    let per_member: Vec<Vec<Example>> = data.iter().map(|d| d.iter().map(|e| e.0.clone()).collect()).collect();
    let (m, b) = (data.len(), data[0].len());
    let speed: Vec<f32> = per_member.iter().flat_map(|mem| mem.iter().map(|e| e.speed)).collect();
    let speed = Tensor::from_vec(speed, (m, b, 1), &dev).unwrap();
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
    let (raw, logits) = forward(r, &per_member, masks);
    match logits {
        None => {
            let out = decode(&raw, &speed).unwrap();
            let total = loss(&out, &target, &sens_target, beta, sensing_weight).unwrap();
            (raw, total)
        }
        Some(logits) => {
            let c = r.params.config();
            // Per mode, what scales its correction.
            let scale: Vec<Tensor> = (0..c.modes)
                .map(|k| {
                    let v: Vec<f32> =
                        per_member.iter().flat_map(|mem| mem.iter().map(|e| c.correction_scale(e.speed, k))).collect();
                    Tensor::from_vec(v, (m, b, 1), &dev).unwrap()
                })
                .collect();
            let total =
                mixture_loss(&raw, &logits, &speed, &scale, &target, &sens_target, c.modes, beta, sensing_weight)
                    .unwrap();
            // The head's outputs, then the logits, as pedcast's forward lays them out.
            let flat = Tensor::cat(&[raw.flatten_all().unwrap(), logits.flatten_all().unwrap()], 0).unwrap();
            (flat, total)
        }
    }
}

/// The Gaussian NLL per point `[P, M, B, 1]` of the head outputs `mode` (5 per point:
/// the correction, `log sigma_x`, `log sigma_y`, `atanh rho`), the correction scaled by
/// `scale`, and half its log-determinant.
fn mode_nll(mode: &Tensor, speed: &Tensor, scale: &Tensor, target: &Tensor) -> Result<(Tensor, Tensor)> {
    let dev = mode.device();
    let cv: Vec<f32> = (1..=PRED_LEN).flat_map(|k| [(k as f64 * DT_S) as f32, 0.0]).collect();
    let cv = Tensor::from_vec(cv, (PRED_LEN, 1, 1, 2), dev)?;
    let mean = cv.broadcast_mul(speed)?.add(&mode.narrow(D::Minus1, 0, 2)?.broadcast_mul(scale)?)?;
    let (log_sx, log_sy) = (mode.narrow(D::Minus1, 2, 1)?, mode.narrow(D::Minus1, 3, 1)?);
    let rho = mode.narrow(D::Minus1, 4, 1)?.tanh()?;
    let d = target.sub(&mean)?;
    let z1 = d.narrow(D::Minus1, 0, 1)?.div(&log_sx.exp()?)?;
    let z2 = d.narrow(D::Minus1, 1, 1)?.div(&log_sy.exp()?)?;
    let one_m_r2 = rho.sqr()?.affine(-1.0, 1.0)?.clamp(1e-6, 1.0)?;
    let quad = z1.sqr()?.add(&z2.sqr()?)?.sub(&z1.mul(&z2)?.mul(&rho)?.affine(2.0, 0.0)?)?.div(&one_m_r2)?;
    let log_det_half = log_sx.add(&log_sy)?.add(&one_m_r2.log()?.affine(0.5, 0.0)?)?;
    let nll = log_det_half.add(&quad.affine(0.5, 0.0)?)?.affine(1.0, (2.0 * std::f64::consts::PI).ln())?;
    Ok((nll, log_det_half))
}

/// The path-level mixture NLL, `-log sum_k w_k prod_t N(y_t; mu_kt, Sigma_kt)` per
/// window (`w = softmax(logits)`), over the points, plus the sensing term. With `beta >
/// 0` a loss whose gradient is the one pedcast defines (the value differs): the
/// logits see `-logsumexp(log w - stop(S))`, and mode `k` at step `t` sees
/// `stop(r_k) stop(det^(beta/2)) nll_kt`, `r_k` the responsibility.
#[allow(clippy::too_many_arguments)]
pub fn mixture_loss(
    raw: &Tensor,
    logits: &Tensor,
    speed: &Tensor,
    scale: &[Tensor],
    target: &Tensor,
    sensing_target: &Tensor,
    modes: usize,
    beta: f64,
    sensing_weight: f64,
) -> Result<Tensor> {
    let points = raw.dims()[..3].iter().product::<usize>() as f64;
    let mut nlls = Vec::new();
    let mut half_log_dets = Vec::new();
    for (k, scale) in scale.iter().enumerate().take(modes) {
        let (nll, hld) = mode_nll(&raw.narrow(D::Minus1, 5 * k, 5)?, speed, scale, target)?;
        nlls.push(nll);
        half_log_dets.push(hld);
    }
    // [P, M, B, K] -> per mode and window the path's NLL [M, B, K].
    let nll = Tensor::cat(&nlls, D::Minus1)?;
    let path = nll.sum(0)?;
    let log_w = candle_nn::ops::log_softmax(logits, D::Minus1)?;
    let mixture = if beta == 0.0 {
        log_w.sub(&path)?.log_sum_exp(D::Minus1)?.neg()?.sum_all()?
    } else {
        let scores = log_w.sub(&path.detach())?;
        let resp = candle_nn::ops::softmax(&scores, D::Minus1)?.detach();
        let weight = Tensor::cat(&half_log_dets, D::Minus1)?.affine(beta, 0.0)?.exp()?.detach();
        let modes_part = nll.mul(&weight)?.broadcast_mul(&resp.unsqueeze(0)?)?.sum_all()?;
        scores.log_sum_exp(D::Minus1)?.neg()?.sum_all()?.add(&modes_part)?
    };
    let l11 = raw.narrow(D::Minus1, 5 * modes, 1)?.exp()?;
    let l21 = raw.narrow(D::Minus1, 5 * modes + 1, 1)?;
    let l22 = raw.narrow(D::Minus1, 5 * modes + 2, 1)?.exp()?;
    let sensing = Tensor::cat(&[l11.sqr()?, l11.mul(&l21)?, l21.sqr()?.add(&l22.sqr()?)?], D::Minus1)?;
    let sensing = sensing.sub(sensing_target)?.sqr()?.mean_all()?;
    mixture.affine(1.0 / points, 0.0)?.add(&sensing.affine(sensing_weight, 0.0)?)
}
