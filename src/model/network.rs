//! The encoder-decoder network, for `M` ensemble members, declared once as a
//! composition of the layers of [`super::layers`]:
//!
//! - an embedding, `relu(x W + b)` (`enc_embed`), of the observed steps' features
//!   (see [`super::features`]), in the frame of the last observed heading;
//! - a recurrent encoder (`enc_lstm` or `enc_gru`) over the 8 observed steps;
//! - a recurrent decoder (`dec_…`) that starts from the encoder's last state and reads
//!   the encoder's last `h` (the context) at each of the 12 future steps;
//! - a linear head (`head`) from each decoder step to 8 numbers: the mean as a
//!   correction to constant velocity, `mu_k = (k dt s, 0) + s (dx_k, dy_k)` with `s`
//!   the observed speed (so a standing pedestrian stays put, and the untrained
//!   network, whose head starts at zero, is constant velocity); the predictive
//!   covariance from `sigma_x = exp(a)`, `sigma_y = exp(b)`, `rho = tanh(c)`; the
//!   sensing covariance `0.3^2 L L^T`, `L = [[exp(d), 0], [e, exp(f)]]`. Both are
//!   positive definite by construction ([`decode_point`]).
//!
//! With `K > 1` modes (`NetConfig::modes`) the head gives `5 K + 3` numbers per step:
//! the mean and covariance of each mode as above (a mode's correction scaled by
//! `max(s, speed_floor)`, so that a standing pedestrian's modes can still move), then
//! the sensing covariance; and a linear layer of its own (`modes`) maps the encoder's
//! last `h` to the K mode weights' logits (a softmax), one set per window. With K = 1
//! neither changes: the head, the parameters and their initialisation are the
//! one-mode network's.
//!
//! The names, shapes and initialisation of the parameters, the gradient's and Adam's
//! layout, the model files' tensors and the FLOP count all come from [`Network::new`].
//! Parameters are initialised from a seeded RNG, in the sorted order of their names,
//! member by member. MC dropout masks the embedding, the recurrent `h` of both
//! recurrent layers where their cells read it, and the head's input ([`Masks`]).

use super::features::{Example, IN_FEATURES, MAX_IN_FEATURES};
use super::layers::{CellKind, Init, Input, Layout, Linear, LinearCache, Recurrent, RecurrentCache, Slot};
use super::ops::{apply_mask, mask_rows};
use crate::data::{OBS_LEN, PRED_LEN};
use crate::filter::DT_S;
use rand::{Rng, SeedableRng};

/// Numbers per future step of a one-mode network.
pub const OUT_FEATURES: usize = 8;
/// Numbers per future step and mode: the mean correction, `log sigma_x`, `log sigma_y`
/// and `atanh rho`.
pub const MODE_FEATURES: usize = 5;
/// Numbers per future step of the sensing covariance's Cholesky factor.
pub const SENSING_FEATURES: usize = 3;
/// The most modes a network may have.
pub const MAX_MODES: usize = 20;
/// The lower bound of the speed that scales a mode's correction (m/s) where a network
/// of several modes does not say.
pub const DEFAULT_SPEED_FLOOR_MPS: f64 = 0.5;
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
    /// The cell of the encoder and the decoder (model files from before the choice
    /// are LSTMs).
    #[serde(default)]
    pub cell: CellKind,
    /// Modes per member (K): paths, each with its weight (model files from before the
    /// choice have one).
    #[serde(default = "one_mode", skip_serializing_if = "is_one")]
    pub modes: usize,
    /// With several modes: the lower bound of the speed that scales each mode's
    /// correction to constant velocity (m/s).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub speed_floor_mps: f64,
    /// With several modes: mode 0 keeps the one-mode network's scale, the observed
    /// speed alone (no floor), so that a standing pedestrian has a mode that stays put
    /// exactly while the others may start.
    #[serde(default, skip_serializing_if = "is_false")]
    pub still_mode: bool,
}

fn is_false(v: &bool) -> bool {
    !*v
}

fn one_mode() -> usize {
    1
}

fn is_one(k: &usize) -> bool {
    *k == 1
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl NetConfig {
    /// The most of each size that a settings file may claim (far above any trained
    /// network; a larger claim is a corrupt or hostile file, refused before allocating).
    pub const MAX_SIZE: usize = 1 << 16;

    /// Refuses a size of zero or above [`Self::MAX_SIZE`], naming it.
    pub fn check_sizes(&self) -> Result<(), String> {
        for (name, v) in
            [("embed", self.embed), ("hidden", self.hidden), ("members", self.members), ("modes", self.modes)]
        {
            if v == 0 || v > Self::MAX_SIZE {
                return Err(format!("the settings claim {name} = {v} (1 to {} expected)", Self::MAX_SIZE));
            }
        }
        Ok(())
    }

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
        Network::new(*self).layout.len
    }

    /// The head's numbers per future step: `5 K + 3` (8 for one mode).
    pub fn out_features(&self) -> usize {
        MODE_FEATURES * self.modes + SENSING_FEATURES
    }

    /// What scales mode `mode`'s correction for a window observed at `speed` (m/s).
    pub fn correction_scale(&self, speed: f32, mode: usize) -> f32 {
        if self.modes > 1 && !(self.still_mode && mode == 0) {
            speed.max(self.speed_floor_mps as f32)
        } else {
            speed
        }
    }
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig {
            embed: 32,
            hidden: 64,
            members: 1,
            nis_input: false,
            cell: CellKind::Lstm,
            modes: 1,
            speed_floor_mps: 0.0,
            still_mode: false,
        }
    }
}

/// The composition: its layers and where their parameters lie.
#[derive(Clone, Debug, PartialEq)]
pub struct Network {
    pub config: NetConfig,
    pub layout: Layout,
    embed: Linear,
    encoder: Recurrent,
    decoder: Recurrent,
    head: Linear,
    /// The mode weights' logits from the encoder's last `h` (several modes only).
    mode_weights: Option<Linear>,
}

/// What one job's forward keeps for its backward (per layer), and the backward's
/// scratch; sized on first use and reused.
#[derive(Default)]
pub struct Cache {
    rows: usize,
    /// The observed features in, `relu(x W + b)` out.
    embed: LinearCache,
    /// The embedding after dropout (the encoder's input).
    emb: Vec<f32>,
    encoder: RecurrentCache,
    decoder: RecurrentCache,
    /// The decoder's `h` after dropout in, the raw outputs `[P B, F]` out.
    head: LinearCache,
    /// The encoder's last `h` in, the mode logits `[B, K]` out (several modes).
    mode_weights: LinearCache,
    /// The loss's gradient of the raw outputs, `[P B, F]`, set before the backward.
    pub d_raw: Vec<f32>,
    /// The loss's gradient of the mode logits, `[B, K]` (several modes).
    pub d_logits: Vec<f32>,
    d_context: Vec<f32>,
    d_dec_h: Vec<f32>,
    d_enc_h: Vec<f32>,
    dc: Vec<f32>,
    d_h0: Vec<f32>,
    d_ctx: Vec<f32>,
    d_emb: Vec<f32>,
}

impl Cache {
    /// The head's outputs of the last forward, `[P B, F]` (row `k B + b`).
    pub fn raw(&self) -> &[f32] {
        &self.head.output
    }

    /// The mode logits of the last forward, `[B, K]` (empty for one mode).
    pub fn logits(&self) -> &[f32] {
        &self.mode_weights.output
    }
}

/// The dropout masks of one job's rows (see [`Masks`]).
#[derive(Clone, Copy)]
pub struct MaskRows<'a> {
    embed: &'a [f32],
    enc_h: &'a [f32],
    dec_h: &'a [f32],
    head: &'a [f32],
}

impl Network {
    /// The network of `config`: the one declaration of its layers.
    pub fn new(config: NetConfig) -> Self {
        let (nf, e, h) = (config.in_features(), config.embed, config.hidden);
        let mut layout = Layout::default();
        let embed = Linear::declare(&mut layout, "enc_embed", nf, e, Init::uniform(nf), Init::uniform(nf));
        let encoder = Recurrent::declare(&mut layout, "enc", config.cell, e, h);
        let decoder = Recurrent::declare(&mut layout, "dec", config.cell, h, h);
        let out = config.out_features();
        let head = Linear::declare(&mut layout, "head", h, out, Init::zeros(), Init::Values(head_bias(config.modes)));
        let mode_weights = (config.modes > 1).then(|| {
            let k = config.modes;
            Linear::declare(&mut layout, "modes", h, k, Init::uniform(h), Init::zeros())
        });
        Network { config, layout, embed, encoder, decoder, head, mode_weights }
    }

    /// The forward pass of one member (parameters `p`) over the batch rows `ex`;
    /// leaves the head's outputs in [`Cache::raw`] and everything the backward needs
    /// in `c`.
    pub fn forward(&self, p: &[f32], ex: &[&Example], masks: Option<MaskRows>, c: &mut Cache) {
        let (b, nf, e) = (ex.len(), self.config.in_features(), self.config.embed);
        c.rows = b;
        c.embed.size(&self.embed, OBS_LEN * b);
        for t in 0..OBS_LEN {
            for (j, x) in ex.iter().enumerate() {
                c.embed.input[(t * b + j) * nf..][..nf].copy_from_slice(&x.feats[t][..nf]);
            }
        }
        self.embed.forward(p, &mut c.embed);
        for v in &mut c.embed.output {
            *v = v.max(0.0);
        }
        c.emb.resize(OBS_LEN * b * e, 0.0);
        mask_rows(&mut c.emb, &c.embed.output, masks.map(|m| m.embed));
        self.encoder.forward(p, Input::Steps(&c.emb), None, OBS_LEN, b, masks.map(|m| m.enc_h), &mut c.encoder);
        let last = c.encoder.last_state();
        match &self.mode_weights {
            Some(mw) => {
                c.mode_weights.size(mw, b);
                c.mode_weights.input.copy_from_slice(last.h);
                mw.forward(p, &mut c.mode_weights);
            }
            // A cache reused from a network of several modes keeps no logits.
            None => c.mode_weights.output.clear(),
        }
        self.decoder.forward(
            p,
            Input::Constant(last.h),
            Some(last),
            PRED_LEN,
            b,
            masks.map(|m| m.dec_h),
            &mut c.decoder,
        );
        c.head.size(&self.head, PRED_LEN * b);
        mask_rows(&mut c.head.input, &c.decoder.h, masks.map(|m| m.head));
        self.head.forward(p, &mut c.head);
    }

    /// The backward pass after [`Self::forward`], from the gradient of the raw outputs
    /// in `c.d_raw`: adds the gradients of one member's parameters to `g`.
    pub fn backward(&self, p: &[f32], masks: Option<MaskRows>, c: &mut Cache, g: &mut [f32]) {
        let (b, h, e) = (c.rows, self.config.hidden, self.config.embed);
        let bh = b * h;
        c.d_dec_h.resize(PRED_LEN * bh, 0.0);
        self.head.backward(p, &mut c.head, &c.d_raw, g, Some(&mut c.d_dec_h));
        apply_mask(&mut c.d_dec_h, masks.map(|m| m.head));
        for v in [&mut c.dc, &mut c.d_h0, &mut c.d_ctx] {
            v.resize(bh, 0.0);
        }
        c.dc.fill(0.0);
        let last = c.encoder.last_state();
        self.decoder.backward(
            p,
            Input::Constant(last.h),
            Some(last),
            masks.map(|m| m.dec_h),
            &mut c.d_dec_h,
            &mut c.dc,
            g,
            &mut c.decoder,
            Some(&mut c.d_ctx),
            Some(&mut c.d_h0),
        );
        // The encoder's last h is the decoder's initial h and its input.
        c.d_enc_h.resize(OBS_LEN * bh, 0.0);
        c.d_enc_h.fill(0.0);
        for ((d, a), x) in c.d_enc_h[(OBS_LEN - 1) * bh..].iter_mut().zip(&c.d_h0).zip(&c.d_ctx) {
            *d = a + x;
        }
        // And the mode weights' input.
        if let Some(mw) = &self.mode_weights {
            c.d_context.resize(bh, 0.0);
            mw.backward(p, &mut c.mode_weights, &c.d_logits, g, Some(&mut c.d_context));
            for (d, x) in c.d_enc_h[(OBS_LEN - 1) * bh..].iter_mut().zip(&c.d_context) {
                *d += x;
            }
        }
        c.d_emb.resize(OBS_LEN * b * e, 0.0);
        self.encoder.backward(
            p,
            Input::Steps(&c.emb),
            None,
            masks.map(|m| m.enc_h),
            &mut c.d_enc_h,
            &mut c.dc,
            g,
            &mut c.encoder,
            Some(&mut c.d_emb),
            None,
        );
        apply_mask(&mut c.d_emb, masks.map(|m| m.embed));
        for (d, r) in c.d_emb.iter_mut().zip(&c.embed.output) {
            if *r <= 0.0 {
                *d = 0.0;
            }
        }
        self.embed.backward(p, &mut c.embed, &c.d_emb, g, None);
    }

    /// Floating-point operations (a multiply-add counts two) of the matrix products of
    /// one window's forward and backward pass through one member, as the layers run
    /// them (the cells, the loss and Adam left out).
    pub fn training_flops_per_window(&self) -> u64 {
        let parts = [
            self.embed.flops(OBS_LEN, false),
            self.encoder.flops(OBS_LEN, false, false, true),
            self.decoder.flops(PRED_LEN, true, true, true),
            self.head.flops(PRED_LEN, true),
            self.mode_weights.as_ref().map_or((0, 0), |mw| mw.flops(1, true)),
        ];
        parts.iter().map(|(f, b)| f + b).sum()
    }
}

/// Named tensors as model files hold them: shape and values (see [`Params::tensor`]).
pub type Tensors = std::collections::HashMap<String, (Vec<usize>, Vec<f32>)>;

/// The parameters of `members` networks: member `m`'s flat vector (in the layout of
/// [`Network::layout`]) at `data[m len..(m + 1) len]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Params {
    pub net: Network,
    pub data: Vec<f32>,
}

impl Params {
    /// Fresh parameters: member `i` is drawn from `seeds[i]` (see [`Layout::init_member`]).
    pub fn init(config: NetConfig, seeds: &[u64]) -> Self {
        assert_eq!(seeds.len(), config.members, "one seed per member");
        let net = Network::new(config);
        let data =
            seeds.iter().flat_map(|&s| net.layout.init_member(&mut rand::rngs::StdRng::seed_from_u64(s))).collect();
        Params { net, data }
    }

    /// All zeros (gradients, moments).
    pub fn zeros(config: NetConfig) -> Self {
        let net = Network::new(config);
        let data = vec![0.0; config.members * net.layout.len];
        Params { net, data }
    }

    pub fn config(&self) -> &NetConfig {
        &self.net.config
    }

    /// Member `m`'s parameters.
    pub fn member(&self, m: usize) -> &[f32] {
        let n = self.net.layout.len;
        &self.data[m * n..(m + 1) * n]
    }

    /// Total number of scalar parameters (`members * config.params_per_member()`).
    pub fn count(&self) -> usize {
        self.data.len()
    }

    /// Members `range` of an ensemble as parameters of their own (copies).
    pub fn members(&self, range: std::ops::Range<usize>) -> Params {
        assert!(range.end <= self.config().members && !range.is_empty(), "member range within the ensemble");
        let n = self.net.layout.len;
        let config = NetConfig { members: range.len(), ..*self.config() };
        Params { net: Network::new(config), data: self.data[range.start * n..range.end * n].to_vec() }
    }

    /// The members of `parts` (networks alike but for their member counts) as one
    /// ensemble, in order.
    pub fn concat(parts: &[Params]) -> Params {
        let first = parts.first().expect("at least one part").config();
        let same = |p: &Params| NetConfig { members: first.members, ..*p.config() } == *first;
        assert!(parts.iter().all(same), "parts of one network");
        let members = parts.iter().map(|p| p.config().members).sum();
        let config = NetConfig { members, ..*first };
        Params { net: Network::new(config), data: parts.iter().flat_map(|p| p.data.iter().copied()).collect() }
    }

    /// The first parameter that holds a NaN or an infinity in any member, if any (a
    /// diverging training run's weights).
    pub fn first_non_finite(&self) -> Option<String> {
        let n = self.net.layout.len;
        self.net.layout.slots.iter().find_map(|s| {
            let bad = self.data.chunks_exact(n).any(|m| m[s.range.clone()].iter().any(|v| !v.is_finite()));
            bad.then(|| s.name.clone())
        })
    }

    /// A parameter as a model file holds it: shape `[M, ...]`, member-major.
    pub fn tensor(&self, slot: &Slot) -> (Vec<usize>, Vec<f32>) {
        let mut shape = vec![self.config().members];
        shape.extend(&slot.shape);
        let values = self.data.chunks_exact(self.net.layout.len).flat_map(|m| &m[slot.range.clone()]).copied();
        (shape, values.collect())
    }

    /// Every parameter by name, as [`Self::tensor`].
    pub fn tensors(&self) -> Vec<(String, Vec<usize>, Vec<f32>)> {
        self.net.layout.slots.iter().map(|s| (s.name.clone(), self.tensor(s).0, self.tensor(s).1)).collect()
    }

    /// Sets parameter `name` of every member from values laid out as [`Self::tensor`].
    pub fn set(&mut self, name: &str, values: &[f32]) -> Result<(), String> {
        let n = self.net.layout.len;
        let slot = self.net.layout.slot(name).ok_or_else(|| format!("no parameter '{name}'"))?.clone();
        let per = slot.range.len();
        if values.len() != per * self.config().members {
            return Err(format!("'{name}' takes {} values, got {}", per * self.config().members, values.len()));
        }
        for (m, v) in self.data.chunks_exact_mut(n).zip(values.chunks_exact(per)) {
            m[slot.range.clone()].copy_from_slice(v);
        }
        Ok(())
    }

    /// Sets every entry of parameter `name` of every member to `value`.
    pub fn fill(&mut self, name: &str, value: f32) -> Result<(), String> {
        let n = self.net.layout.len;
        let range = self.net.layout.slot(name).ok_or_else(|| format!("no parameter '{name}'"))?.range.clone();
        for m in self.data.chunks_exact_mut(n) {
            m[range.clone()].fill(value);
        }
        Ok(())
    }

    /// Parameters of `config` from named tensors (shape and values, as
    /// [`Self::tensor`]), checking that every name is there with its shape.
    pub fn from_tensors(config: NetConfig, mut tensors: Tensors) -> Result<Self, String> {
        // Every shape is checked against the file's tensors before anything of the
        // settings' size is allocated: a settings file may claim any size, the tensors
        // are what the file holds.
        config.check_sizes()?;
        let net = Network::new(config);
        for slot in &net.layout.slots {
            let mut full = vec![config.members];
            full.extend(&slot.shape);
            let (shape, _) = tensors.get(&slot.name).ok_or_else(|| format!("tensor '{}' missing", slot.name))?;
            if *shape != full {
                return Err(format!("tensor '{}' has shape {shape:?}, settings say {full:?}", slot.name));
            }
        }
        if let Some(extra) = tensors.keys().find(|k| net.layout.slot(k).is_none()) {
            return Err(format!("unexpected tensor '{extra}'"));
        }
        let data = vec![0.0; config.members * net.layout.len];
        let mut params = Params { net, data };
        let names: Vec<String> = params.net.layout.slots.iter().map(|s| s.name.clone()).collect();
        for name in &names {
            let (_, values) = tensors.remove(name).expect("checked above");
            params.set(name, &values)?;
        }
        Ok(params)
    }
}

/// Variational dropout masks (one per sequence, shared over time), already scaled by
/// `1 / (1 - p)`: on the embedded input, on the recurrent state of both recurrent
/// layers and on the head's input, as plain buffers `[M, rows, width]`.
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

    /// The masks of rows `range` of member `m`.
    pub fn rows_of(&self, c: &NetConfig, m: usize, range: &std::ops::Range<usize>) -> MaskRows<'_> {
        let base = m * self.rows;
        let (a, b) = (base + range.start, base + range.end);
        let (e, h) = (c.embed, c.hidden);
        MaskRows {
            embed: &self.embed[a * e..b * e],
            enc_h: &self.enc_h[a * h..b * h],
            dec_h: &self.dec_h[a * h..b * h],
            head: &self.head[a * h..b * h],
        }
    }
}

/// `n` inverted-dropout mask values: `1 / keep` with probability `keep`, else 0.
fn mask_values<R: Rng + ?Sized>(rng: &mut R, keep: f64, n: usize) -> Vec<f32> {
    (0..n).map(|_| if rng.random::<f64>() < keep { (1.0 / keep) as f32 } else { 0.0 }).collect()
}

/// The head's initial bias: each mode's sigma 0.5 m; one mode's correction zero (the
/// untrained network is constant velocity), several modes' spread apart so that they
/// can part: mode 0 at constant velocity, the others on a circle of 0.4 (m per m/s of
/// the scale) around it.
fn head_bias(modes: usize) -> Vec<f32> {
    let ls = INITIAL_SIGMA_M.ln() as f32;
    let mut bias = Vec::with_capacity(MODE_FEATURES * modes + SENSING_FEATURES);
    for j in 0..modes {
        let (dx, dy) = if j == 0 {
            (0.0, 0.0)
        } else {
            let a = 2.0 * std::f32::consts::PI * (j - 1) as f32 / (modes - 1) as f32;
            (0.4 * a.cos(), 0.4 * a.sin())
        };
        bias.extend([dx, dy, ls, ls, 0.0]);
    }
    bias.extend([0.0; SENSING_FEATURES]);
    bias
}

/// One point of the head's outputs decoded (in `f32`): the heading-frame mean (m),
/// `log sigma_x`, `log sigma_y`, `rho`, and the sensing covariance entries `/ 0.09`.
pub struct PointOutputs {
    pub mean: [f32; 2],
    pub log_sx: f32,
    pub log_sy: f32,
    pub rho: f32,
    pub sensing: [f32; 3],
}

/// Decodes the head outputs `raw` (8 numbers) of future step `k` (0-based) of a
/// window observed at `speed` (m/s).
pub fn decode_point(raw: &[f32], speed: f32, k: usize) -> PointOutputs {
    let cv = ((k + 1) as f64 * DT_S) as f32;
    let (l11, l21, l22) = (raw[5].exp(), raw[6], raw[7].exp());
    PointOutputs {
        mean: [(cv + raw[0]) * speed, raw[1] * speed],
        log_sx: raw[2],
        log_sy: raw[3],
        rho: raw[4].tanh(),
        sensing: [l11 * l11, l11 * l21, l21 * l21 + l22 * l22],
    }
}

/// Decodes one mode's outputs `mode` (5 numbers) and the sensing outputs `sensing` (3)
/// of future step `k` of a window observed at `speed` (m/s), the correction scaled by
/// `scale` ([`NetConfig::correction_scale`]): a network of several modes' decoding
/// ([`decode_point`] is one mode's, in its own order of operations).
pub fn decode_mode(mode: &[f32], sensing: &[f32], speed: f32, scale: f32, k: usize) -> PointOutputs {
    let cv = ((k + 1) as f64 * DT_S) as f32;
    let (l11, l21, l22) = (sensing[0].exp(), sensing[1], sensing[2].exp());
    PointOutputs {
        mean: [cv * speed + mode[0] * scale, mode[1] * scale],
        log_sx: mode[2],
        log_sy: mode[3],
        rho: mode[4].tanh(),
        sensing: [l11 * l11, l11 * l21, l21 * l21 + l22 * l22],
    }
}

/// The mode weights of one window from its logits (a softmax, in `f64`).
pub fn mode_weights(logits: &[f32]) -> Vec<f64> {
    let top = logits.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v)) as f64;
    let e: Vec<f64> = logits.iter().map(|&v| (v as f64 - top).exp()).collect();
    let z: f64 = e.iter().sum();
    e.into_iter().map(|v| v / z).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_declaration_names_every_parameter_once() {
        let lstm = Network::new(NetConfig::default());
        let names: Vec<&str> = lstm.layout.slots.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "enc_embed.w",
                "enc_embed.b",
                "enc_lstm.w_ih",
                "enc_lstm.w_hh",
                "enc_lstm.b",
                "dec_lstm.w_ih",
                "dec_lstm.w_hh",
                "dec_lstm.b",
                "head.w",
                "head.b"
            ]
        );
        assert_eq!(lstm.layout.len, 58_632);
        let gru = Network::new(NetConfig { cell: CellKind::Gru, ..Default::default() });
        assert!(gru.layout.slot("enc_gru.b_hh").is_some() && gru.layout.slot("dec_gru.w_ih").is_some());
        // 3 gate blocks instead of 4 and a second bias: 32x7 + 32 + (32 + 64 + 2) 192
        // + (64 + 64 + 2) 192 + 64x8 + 8.
        assert_eq!(gru.layout.len, 224 + 32 + 98 * 192 + 130 * 192 + 512 + 8);
        let ranges: usize = gru.layout.slots.iter().map(|s| s.range.len()).sum();
        assert_eq!(ranges, gru.layout.len);
    }

    #[test]
    fn tensors_round_trip_and_are_checked() {
        let p = Params::init(NetConfig { embed: 4, hidden: 6, members: 2, ..Default::default() }, &[3, 4]);
        let tensors: std::collections::HashMap<_, _> =
            p.tensors().into_iter().map(|(n, shape, v)| (n, (shape, v))).collect();
        assert_eq!(tensors["enc_lstm.w_ih"].0, [2, 4, 24]);
        let back = Params::from_tensors(*p.config(), tensors.clone()).unwrap();
        assert_eq!(back, p);
        let mut missing = tensors.clone();
        missing.remove("head.b");
        assert!(Params::from_tensors(*p.config(), missing).unwrap_err().contains("'head.b' missing"));
        let gru = NetConfig { cell: CellKind::Gru, ..*p.config() };
        assert!(Params::from_tensors(gru, tensors).unwrap_err().contains("enc_gru"));
        assert_eq!(p.members(1..2).member(0), p.member(1));
    }
}
