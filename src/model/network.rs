//! The encoder-decoder network of SPEC 3, for `M` ensemble members at once.
//!
//! Every parameter carries the member as its leading dimension (`[M, in, out]`), so one
//! batched matmul runs all members: an M = 3 ensemble costs one set of tensor ops, not
//! three. Inputs and outputs live in the frame of the last observed heading:
//!
//! - input per observed step (7 features): position relative to the last observed
//!   position, displacement from the previous step, and the sensing covariance
//!   `(Sxx, Sxy, Syy) / (0.3 m)^2`;
//! - output per future step (8 numbers): the mean as a correction to constant
//!   velocity, `mu_k = (k dt s, 0) + s * (dx_k, dy_k)` with `s` the observed speed (so a
//!   standing pedestrian stays put, and the untrained network, whose head starts at
//!   zero, is constant velocity); the predictive covariance from
//!   `sigma_x = exp(a)`, `sigma_y = exp(b)`, `rho = tanh(c)`; the sensing covariance
//!   `0.3^2 L L^T`, `L = [[exp(d), 0], [e, exp(f)]]`. Both are positive definite by
//!   construction.
//!
//! Parameters are initialised from a seeded RNG (candle's CPU seed cannot be set), in
//! the sorted order of their names, member by member.

use candle_core::{DType, Device, Result, Tensor, Var, D};
use rand::{Rng, SeedableRng};
use std::collections::BTreeMap;

/// Features per observed step.
pub const IN_FEATURES: usize = 7;
/// Inputs per observed step with the filter's innovation feature ([`NetConfig::nis_input`]).
pub const MAX_IN_FEATURES: usize = IN_FEATURES + 1;
/// Numbers per future step.
pub const OUT_FEATURES: usize = 8;
/// Scale of the sensing covariance features (m^2).
pub const SENSING_SCALE_M2: f64 = 0.09;
/// Initial predictive standard deviation per axis (m): the head's bias.
pub const INITIAL_SIGMA_M: f64 = 0.5;

/// Sizes of the network.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NetConfig {
    pub embed: usize,
    pub hidden: usize,
    pub members: usize,
    /// Also feed the filter's normalised innovation at each observed step (the
    /// evidence of how noisy the measurements really are, against the told R level).
    #[serde(default)]
    pub nis_input: bool,
}

impl NetConfig {
    /// Inputs per observed step.
    pub fn in_features(&self) -> usize {
        if self.nis_input {
            MAX_IN_FEATURES
        } else {
            IN_FEATURES
        }
    }

    /// Scalar parameters of one member.
    pub fn params_per_member(&self) -> usize {
        shapes(self).iter().map(|(_, shape, _)| shape.iter().product::<usize>()).sum()
    }
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig { embed: 32, hidden: 64, members: 1, nis_input: false }
    }
}

/// The parameters of `members` networks, by name.
pub struct Params {
    pub config: NetConfig,
    pub vars: BTreeMap<String, Var>,
}

/// Shapes of the parameters of one member, by name.
pub(crate) fn shapes(c: &NetConfig) -> Vec<(&'static str, Vec<usize>, usize)> {
    let (e, h, nf) = (c.embed, c.hidden, c.in_features());
    // (name, per-member shape, fan-in)
    vec![
        ("dec_lstm.b", vec![1, 4 * h], h),
        ("dec_lstm.w_hh", vec![h, 4 * h], h),
        ("dec_lstm.w_ih", vec![h, 4 * h], h),
        ("enc_embed.b", vec![1, e], nf),
        ("enc_embed.w", vec![nf, e], nf),
        ("enc_lstm.b", vec![1, 4 * h], h),
        ("enc_lstm.w_hh", vec![h, 4 * h], h),
        ("enc_lstm.w_ih", vec![e, 4 * h], e),
        ("head.b", vec![1, OUT_FEATURES], h),
        ("head.w", vec![h, OUT_FEATURES], h),
    ]
}

impl Params {
    /// Fresh parameters: member `i` is drawn from `seeds[i]`. Uniform
    /// `(-1/sqrt(fan_in), 1/sqrt(fan_in))` for weights and LSTM biases (forget gate
    /// bias +1), zero head weights, and a head bias that starts at constant velocity
    /// with `sigma = 0.5 m` and a sensing sigma of 0.3 m.
    pub fn init(config: NetConfig, seeds: &[u64], device: &Device) -> Result<Self> {
        assert_eq!(seeds.len(), config.members, "one seed per member");
        let h = config.hidden;
        let mut data: BTreeMap<&'static str, Vec<f32>> = BTreeMap::new();
        for &seed in seeds {
            let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
            for (name, shape, fan_in) in shapes(&config) {
                let n: usize = shape.iter().product();
                let bound = 1.0 / (fan_in as f32).sqrt();
                let values: Vec<f32> = match name {
                    "head.w" => vec![0.0; n],
                    "head.b" => {
                        let ls = INITIAL_SIGMA_M.ln() as f32;
                        vec![0.0, 0.0, ls, ls, 0.0, 0.0, 0.0, 0.0]
                    }
                    _ => {
                        let mut v: Vec<f32> = (0..n).map(|_| rng.random_range(-bound..bound)).collect();
                        if name.ends_with("lstm.b") {
                            for x in &mut v[h..2 * h] {
                                *x += 1.0;
                            }
                        }
                        v
                    }
                };
                data.entry(name).or_default().extend(values);
            }
        }
        let mut vars = BTreeMap::new();
        for (name, shape, _) in shapes(&config) {
            let mut full = vec![config.members];
            full.extend(&shape);
            let t = Tensor::from_vec(data.remove(name).unwrap_or_default(), full, device)?;
            vars.insert(name.to_string(), Var::from_tensor(&t)?);
        }
        Ok(Params { config, vars })
    }

    /// Wraps loaded tensors, checking names and shapes.
    pub fn from_tensors(
        config: NetConfig,
        mut tensors: std::collections::HashMap<String, Tensor>,
    ) -> std::result::Result<Self, String> {
        let mut vars = BTreeMap::new();
        for (name, shape, _) in shapes(&config) {
            let mut full = vec![config.members];
            full.extend(&shape);
            let t = tensors.remove(name).ok_or_else(|| format!("tensor '{name}' missing"))?;
            if t.dims() != full.as_slice() {
                return Err(format!("tensor '{name}' has shape {:?}, settings say {:?}", t.dims(), full));
            }
            let t = t.to_dtype(DType::F32).map_err(|e| e.to_string())?;
            vars.insert(name.to_string(), Var::from_tensor(&t).map_err(|e| e.to_string())?);
        }
        if let Some(extra) = tensors.keys().next() {
            return Err(format!("unexpected tensor '{extra}'"));
        }
        Ok(Params { config, vars })
    }

    /// The first parameter that holds a NaN or an infinity, if any (a diverging
    /// training run's weights).
    pub fn first_non_finite(&self) -> Option<String> {
        self.vars.iter().find_map(|(name, v)| {
            let finite = v
                .as_tensor()
                .flatten_all()
                .and_then(|t| t.to_vec1::<f32>())
                .map(|x| x.iter().all(|v| v.is_finite()))
                .unwrap_or(false);
            (!finite).then(|| name.clone())
        })
    }

    /// An independent copy of the current values (new `Var`s, same names and config).
    pub fn snapshot(&self) -> Result<Params> {
        let vars = self
            .vars
            .iter()
            .map(|(k, v)| Ok((k.clone(), Var::from_tensor(&v.as_tensor().copy()?)?)))
            .collect::<Result<_>>()?;
        Ok(Params { config: self.config, vars })
    }

    /// Members `range` of an ensemble as parameters of their own (copies).
    pub fn members(&self, range: std::ops::Range<usize>) -> Result<Params> {
        assert!(range.end <= self.config.members && !range.is_empty(), "member range within the ensemble");
        let vars = self
            .vars
            .iter()
            .map(|(k, v)| {
                Ok((k.clone(), Var::from_tensor(&v.as_tensor().narrow(0, range.start, range.len())?.copy()?)?))
            })
            .collect::<Result<_>>()?;
        Ok(Params { config: NetConfig { members: range.len(), ..self.config }, vars })
    }

    pub fn all_vars(&self) -> Vec<Var> {
        self.vars.values().cloned().collect()
    }

    fn get(&self, name: &str) -> &Tensor {
        self.vars.get(name).map(|v| v.as_tensor()).unwrap_or_else(|| panic!("parameter {name} exists by construction"))
    }

    /// Total number of scalar parameters (`members * config.params_per_member()`).
    pub fn count(&self) -> usize {
        self.vars.values().map(|v| v.elem_count()).sum()
    }
}

/// Variational dropout masks (one per sequence, shared over time), already scaled by
/// `1 / (1 - p)`: on the embedded input, on the recurrent state of both LSTMs and on
/// the head's input, as plain buffers `[M, rows, width]` (what the kernels of
/// [`super::kernels`] read).
#[derive(Clone, Debug, PartialEq)]
pub struct Masks {
    pub embed: Vec<f32>,
    pub enc_h: Vec<f32>,
    pub dec_h: Vec<f32>,
    pub head: Vec<f32>,
    /// Batch rows per member.
    pub rows: usize,
}

impl Masks {
    /// Draws masks for `batch` rows of every member from our own RNG with keep
    /// probability `1 - p`.
    pub fn draw<R: Rng + ?Sized>(config: &NetConfig, batch: usize, p: f64, rng: &mut R) -> Self {
        let n = config.members * batch;
        Masks {
            embed: mask_values(rng, 1.0 - p, n * config.embed),
            enc_h: mask_values(rng, 1.0 - p, n * config.hidden),
            dec_h: mask_values(rng, 1.0 - p, n * config.hidden),
            head: mask_values(rng, 1.0 - p, n * config.hidden),
            rows: batch,
        }
    }

    /// Masks of one member whose row `i` is drawn from its own RNG seeded with
    /// `row_seeds[i]`, so that a row's masks do not depend on its place in the batch.
    pub fn draw_per_row(config: &NetConfig, row_seeds: &[u64], p: f64) -> Self {
        let keep = 1.0 - p;
        let widths = [config.embed, config.hidden, config.hidden, config.hidden];
        let mut flat: [Vec<f32>; 4] = Default::default();
        for &seed in row_seeds {
            let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
            for (v, &width) in flat.iter_mut().zip(&widths) {
                v.extend(mask_values(&mut rng, keep, width));
            }
        }
        let [embed, enc_h, dec_h, head] = flat;
        Masks { embed, enc_h, dec_h, head, rows: row_seeds.len() }
    }

    /// The masks as tensors `[M, rows, width]`, for [`forward`].
    pub fn to_tensors(&self, config: &NetConfig, device: &Device) -> Result<DropoutMasks> {
        let m = self.embed.len() / (self.rows * config.embed).max(1);
        let t = |v: &Vec<f32>, w: usize| Tensor::from_vec(v.clone(), (m, self.rows, w), device);
        Ok(DropoutMasks {
            embed: t(&self.embed, config.embed)?,
            enc_h: t(&self.enc_h, config.hidden)?,
            dec_h: t(&self.dec_h, config.hidden)?,
            head: t(&self.head, config.hidden)?,
        })
    }
}

/// [`Masks`] as candle tensors `[M, B, width]`, for the reference graph [`forward`].
pub struct DropoutMasks {
    pub embed: Tensor,
    pub enc_h: Tensor,
    pub dec_h: Tensor,
    pub head: Tensor,
}

/// `n` inverted-dropout mask values: `1 / keep` with probability `keep`, else 0.
fn mask_values<R: Rng + ?Sized>(rng: &mut R, keep: f64, n: usize) -> Vec<f32> {
    (0..n).map(|_| if rng.random::<f64>() < keep { (1.0 / keep) as f32 } else { 0.0 }).collect()
}

/// One LSTM step from precomputed input gates `xg = x W_ih + b` (`[M, B, 4H]`), the
/// recurrent input `h` (the state's first half, after dropout) and the state
/// `[h | c]` (`[M, B, 2H]`); returns the new state, through the fused cell of
/// [`super::activations::lstm_cell`].
fn lstm_step(xg: &Tensor, h: &Tensor, state: &Tensor, w_hh: &Tensor, hidden: usize) -> Result<Tensor> {
    let gates = xg.add(&h.matmul(w_hh)?)?;
    super::activations::lstm_cell(&gates, state, hidden)
}

/// Runs the network. `obs` is `[T_obs, M, B, 7]`; returns the raw head outputs
/// `[T_pred, M, B, 8]`.
///
/// The input embedding and the encoder's input gates are computed for all observed
/// steps in one matmul, the decoder's input gates (its input is the constant context)
/// once, and the head once over all future steps: only the recurrent matmuls run per
/// step.
pub fn forward(p: &Params, obs: &Tensor, pred_len: usize, masks: Option<&DropoutMasks>) -> Result<Tensor> {
    let (t_obs, m, b, nf) = obs.dims4()?;
    let (edim, hdim) = (p.config.embed, p.config.hidden);
    let dev = obs.device();
    let mut state = Tensor::zeros((m, b, 2 * hdim), DType::F32, dev)?;
    // [T, M, B, 7] -> [M, T*B, 7]
    let x = obs.transpose(0, 1)?.contiguous()?.reshape((m, t_obs * b, nf))?;
    let mut x = x.matmul(p.get("enc_embed.w"))?.broadcast_add(p.get("enc_embed.b"))?.relu()?;
    if let Some(mk) = masks {
        x = x.reshape((m, t_obs, b, edim))?.broadcast_mul(&mk.embed.unsqueeze(1)?)?.reshape((m, t_obs * b, edim))?;
    }
    let xg = x.matmul(p.get("enc_lstm.w_ih"))?.broadcast_add(p.get("enc_lstm.b"))?;
    let wh = p.get("enc_lstm.w_hh");
    let h_of = |state: &Tensor| state.narrow(D::Minus1, 0, hdim);
    for t in 0..t_obs {
        let h = h_of(&state)?;
        let hin = match masks {
            Some(mk) => h.mul(&mk.enc_h)?,
            None => h,
        };
        state = lstm_step(&xg.narrow(1, t * b, b)?, &hin, &state, wh, hdim)?;
    }
    let xg = h_of(&state)?.matmul(p.get("dec_lstm.w_ih"))?.broadcast_add(p.get("dec_lstm.b"))?;
    let wh = p.get("dec_lstm.w_hh");
    let mut outs = Vec::with_capacity(pred_len);
    for _ in 0..pred_len {
        let h = h_of(&state)?;
        let hin = match masks {
            Some(mk) => h.mul(&mk.dec_h)?,
            None => h,
        };
        state = lstm_step(&xg, &hin, &state, wh, hdim)?;
        outs.push(h_of(&state)?);
    }
    // [M, P, B, H] -> one head matmul -> [P, M, B, 8]
    let mut hs = Tensor::stack(&outs, 1)?;
    if let Some(mk) = masks {
        hs = hs.broadcast_mul(&mk.head.unsqueeze(1)?)?;
    }
    let out = hs
        .reshape((m, pred_len * b, hdim))?
        .matmul(p.get("head.w"))?
        .broadcast_add(p.get("head.b"))?
        .reshape((m, pred_len, b, OUT_FEATURES))?;
    out.transpose(0, 1)?.contiguous()
}

/// The head outputs turned into the heading-frame forecast:
/// mean `[P, M, B, 2]` (m), `(log sigma_x, log sigma_y, rho)` `[P, M, B, 3]` and the
/// sensing covariance entries `(Sxx, Sxy, Syy) / 0.09` `[P, M, B, 3]`.
pub struct HeadOutputs {
    pub mean: Tensor,
    pub log_sx: Tensor,
    pub log_sy: Tensor,
    pub rho: Tensor,
    pub sensing: Tensor,
}

/// `speed` is `[M, B, 1]` (m/s), `cv` the constant-velocity offsets `[P, 1, 1, 2]`
/// per unit speed (`(k dt, 0)`).
pub fn decode(raw: &Tensor, speed: &Tensor, cv: &Tensor) -> Result<HeadOutputs> {
    let corr = raw.narrow(D::Minus1, 0, 2)?;
    let mean = cv.broadcast_add(&corr)?.broadcast_mul(speed)?;
    let log_sx = raw.narrow(D::Minus1, 2, 1)?;
    let log_sy = raw.narrow(D::Minus1, 3, 1)?;
    let rho = raw.narrow(D::Minus1, 4, 1)?.tanh()?;
    let l11 = raw.narrow(D::Minus1, 5, 1)?.exp()?;
    let l21 = raw.narrow(D::Minus1, 6, 1)?;
    let l22 = raw.narrow(D::Minus1, 7, 1)?.exp()?;
    let sxx = l11.sqr()?;
    let sxy = l11.mul(&l21)?;
    let syy = l21.sqr()?.add(&l22.sqr()?)?;
    let sensing = Tensor::cat(&[sxx, sxy, syy], D::Minus1)?;
    Ok(HeadOutputs { mean, log_sx, log_sy, rho, sensing })
}
