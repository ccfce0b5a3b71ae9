//! The encoder-decoder of [`super::network`] written out by hand for the CPU: its
//! forward pass, the loss of [`super::loss`] and the backward pass through time, over
//! the `gemm` crate's matrix products (the ones candle's matmul calls) and the fused
//! LSTM step of [`super::activations`]. Training and inference run here; the candle
//! graph of `network::forward`, `decode` and `loss` is the reference that the tests
//! hold these kernels to (outputs and gradients on the same weights).
//!
//! Where the time goes, and how it is kept small:
//!
//! - every product is a GEMM over the whole batch: the input embedding and the
//!   encoder's input gates for all 8 observed steps at once, the decoder's input
//!   gates once (its input is the same context at all 12 steps), the head once over
//!   all future steps; only the recurrent products run per step;
//! - in the backward, the weight gradients of the recurrent and input products are one
//!   GEMM each over all steps (`[H, T B] x [T B, 4H]`), and the decoder's input-gate
//!   gradient is summed over the steps before its one product;
//! - no graph and no allocation per op: a [`Workspace`] per job holds every activation
//!   that the backward needs, reused from batch to batch;
//! - the work is split into jobs (member x block of batch rows) that run on rayon's
//!   pool, one gradient buffer per job, summed in a fixed order (so a run is
//!   reproducible for a given thread count).
//!
//! Row `t B + b` of a per-step buffer is batch row `b` at step `t`.

use super::activations::lstm_step_backward as step_backward;
use super::activations::lstm_step_forward as step_forward;
use super::features::{Example, Targets};
use super::forecaster::decode_point;
use super::network::{Masks, NetConfig, Params, OUT_FEATURES};
use crate::data::{OBS_LEN, PRED_LEN};
use candle_core::{Result, Storage, Tensor, Var};
use rayon::prelude::*;

/// The parameter names, in the order of [`Weights`]' fields.
pub const NAMES: [&str; 10] = [
    "enc_embed.w",
    "enc_embed.b",
    "enc_lstm.w_ih",
    "enc_lstm.w_hh",
    "enc_lstm.b",
    "dec_lstm.w_ih",
    "dec_lstm.w_hh",
    "dec_lstm.b",
    "head.w",
    "head.b",
];

/// Per-member shapes of the parameters, in the order of [`NAMES`].
fn shapes(c: &NetConfig) -> [Vec<usize>; 10] {
    let all = super::network::shapes(c);
    NAMES.map(|n| all.iter().find(|(name, _, _)| *name == n).map(|s| s.1.clone()).unwrap_or_default())
}

/// Per-member lengths of the parameters, in the order of [`NAMES`].
fn lengths(c: &NetConfig) -> [usize; 10] {
    shapes(c).map(|s| s.iter().product())
}

/// The parameters of `members` networks as plain buffers, each `[M, ...]` in the
/// layout of the candle tensors of [`Params`] (row-major, member first). Also the
/// gradients and Adam's moments.
#[derive(Clone, Debug, PartialEq)]
pub struct Weights {
    pub config: NetConfig,
    pub data: [Vec<f32>; 10],
}

/// One member's parameters, borrowed.
#[derive(Clone, Copy)]
struct Member<'a> {
    embed_w: &'a [f32],
    embed_b: &'a [f32],
    enc_w_ih: &'a [f32],
    enc_w_hh: &'a [f32],
    enc_b: &'a [f32],
    dec_w_ih: &'a [f32],
    dec_w_hh: &'a [f32],
    dec_b: &'a [f32],
    head_w: &'a [f32],
    head_b: &'a [f32],
}

/// Member `m` of `members`' parameters given as whole buffers in [`NAMES`] order.
fn member<'a>(config: &NetConfig, data: [&'a [f32]; 10], m: usize) -> Member<'a> {
    let len = lengths(config);
    let part = |i: usize| &data[i][m * len[i]..(m + 1) * len[i]];
    Member {
        embed_w: part(0),
        embed_b: part(1),
        enc_w_ih: part(2),
        enc_w_hh: part(3),
        enc_b: part(4),
        dec_w_ih: part(5),
        dec_w_hh: part(6),
        dec_b: part(7),
        head_w: part(8),
        head_b: part(9),
    }
}

impl Weights {
    /// All zeros (gradients, moments).
    pub fn zeros(config: NetConfig) -> Self {
        let len = lengths(&config);
        Weights { config, data: len.map(|n| vec![0.0; n * config.members]) }
    }

    /// A copy of candle parameters.
    pub fn from_params(p: &Params) -> Result<Self> {
        let mut data: [Vec<f32>; 10] = Default::default();
        for (d, name) in data.iter_mut().zip(NAMES) {
            *d = p.vars[name].as_tensor().flatten_all()?.to_vec1()?;
        }
        Ok(Weights { config: p.config, data })
    }

    /// Candle parameters with these values (new `Var`s).
    pub fn to_params(&self) -> Result<Params> {
        let dev = candle_core::Device::Cpu;
        let mut vars = std::collections::BTreeMap::new();
        for ((d, name), per_member) in self.data.iter().zip(NAMES).zip(shapes(&self.config)) {
            let mut shape = vec![self.config.members];
            shape.extend(per_member);
            vars.insert(name.to_string(), Var::from_tensor(&Tensor::from_vec(d.clone(), shape, &dev)?)?);
        }
        Ok(Params { config: self.config, vars })
    }

    fn slices(&self) -> [&[f32]; 10] {
        std::array::from_fn(|i| self.data[i].as_slice())
    }

    /// `self += other` for one member of `self` from a one-member `other`.
    fn add_member(&mut self, m: usize, other: &Weights) {
        let len = lengths(&self.config);
        for ((d, o), n) in self.data.iter_mut().zip(&other.data).zip(len) {
            for (x, y) in d[m * n..(m + 1) * n].iter_mut().zip(o) {
                *x += y;
            }
        }
    }

    fn fill(&mut self, v: f32) {
        for d in &mut self.data {
            d.fill(v);
        }
    }
}

/// Runs `f` on the parameters' buffers in place, without copying them (a read lock
/// on each tensor's storage for the duration).
fn with_param_slices<R>(p: &Params, f: impl FnOnce([&[f32]; 10]) -> R) -> Result<R> {
    let guards: Vec<_> = NAMES.iter().map(|n| p.vars[*n].as_tensor().storage_and_layout()).collect();
    let mut slices: Vec<&[f32]> = Vec::with_capacity(NAMES.len());
    for (storage, layout) in &guards {
        let Storage::Cpu(candle_core::CpuStorage::F32(v)) = &**storage else {
            return Err(candle_core::Error::Msg("pedcast kernels take f32 parameters on the CPU".into()));
        };
        let (a, b) = layout.contiguous_offsets().ok_or(candle_core::Error::RequiresContiguous { op: "kernels" })?;
        slices.push(&v[a..b]);
    }
    Ok(f(std::array::from_fn(|i| slices[i])))
}

/// The masks of one job: rows `range` of member `m`.
#[derive(Clone, Copy)]
struct MaskRows<'a> {
    embed: &'a [f32],
    enc_h: &'a [f32],
    dec_h: &'a [f32],
    head: &'a [f32],
}

/// The masks of rows `range` of member `m`.
fn mask_rows_of<'a>(masks: &'a Masks, c: &NetConfig, m: usize, range: &std::ops::Range<usize>) -> MaskRows<'a> {
    let base = m * masks.rows;
    let (a, b) = (base + range.start, base + range.end);
    let (e, h) = (c.embed, c.hidden);
    MaskRows {
        embed: &masks.embed[a * e..b * e],
        enc_h: &masks.enc_h[a * h..b * h],
        dec_h: &masks.dec_h[a * h..b * h],
        head: &masks.head[a * h..b * h],
    }
}

/// `dst (+)= lhs rhs` with `lhs` `[m, k]` and `rhs` `[k, n]` given by their row and
/// column strides, `dst` `[m, n]` row-major; `accumulate` adds to `dst`.
#[allow(clippy::too_many_arguments)]
fn gemm(
    (m, k, n): (usize, usize, usize),
    dst: &mut [f32],
    lhs: &[f32],
    (lhs_rs, lhs_cs): (usize, usize),
    rhs: &[f32],
    (rhs_rs, rhs_cs): (usize, usize),
    accumulate: bool,
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(dst.len() >= m * n, "gemm: destination too small");
    if k == 0 {
        if !accumulate {
            dst[..m * n].fill(0.0);
        }
        return;
    }
    // The furthest element each operand is read at must lie inside it.
    assert!(lhs.len() > (m - 1) * lhs_rs + (k - 1) * lhs_cs, "gemm: lhs too small");
    assert!(rhs.len() > (k - 1) * rhs_rs + (n - 1) * rhs_cs, "gemm: rhs too small");
    #[cfg(target_arch = "x86_64")]
    if rhs_cs == 1 && rhs_rs == n && super::gemm512::available() {
        // SAFETY: the CPU has AVX-512F; the asserts above bound every access.
        unsafe {
            super::gemm512::gemm((m, k, n), dst.as_mut_ptr(), lhs.as_ptr(), (lhs_rs, lhs_cs), rhs.as_ptr(), accumulate)
        };
        return;
    }
    // SAFETY: the asserts above keep every read and write inside the slices; the
    // destination does not alias the operands (a `&mut` and two `&`).
    unsafe { gemm_crate((m, k, n), dst, lhs, (lhs_rs, lhs_cs), rhs, (rhs_rs, rhs_cs), accumulate) }
}

/// [`gemm`] by the `gemm` crate (the path of CPUs without AVX-512).
///
/// # Safety
/// Every element read (`lhs` at `i * lhs_rs + p * lhs_cs`, `rhs` at `p * rhs_rs + j *
/// rhs_cs`) and written (`dst` at `i * n + j`) must lie inside its slice.
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_crate(
    (m, k, n): (usize, usize, usize),
    dst: &mut [f32],
    lhs: &[f32],
    (lhs_rs, lhs_cs): (usize, usize),
    rhs: &[f32],
    (rhs_rs, rhs_cs): (usize, usize),
    accumulate: bool,
) {
    // SAFETY: the caller keeps every access inside the slices.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        )
    }
}

/// `dst (+)= a b`, `a` `[m, k]`, `b` `[k, n]`.
fn mm(dst: &mut [f32], a: &[f32], b: &[f32], (m, k, n): (usize, usize, usize), accumulate: bool) {
    gemm((m, k, n), dst, a, (k, 1), b, (n, 1), accumulate)
}

/// `dst (+)= a^T b`, `a` `[k, m]`, `b` `[k, n]`.
fn mm_tn(dst: &mut [f32], a: &[f32], b: &[f32], (m, k, n): (usize, usize, usize), accumulate: bool) {
    gemm((m, k, n), dst, a, (1, m), b, (n, 1), accumulate)
}

/// `dst = src^T` for `src` `[rows, cols]`.
fn transpose(dst: &mut Vec<f32>, src: &[f32], rows: usize, cols: usize) {
    dst.resize(rows * cols, 0.0);
    for (i, row) in src.chunks_exact(cols).enumerate() {
        for (j, v) in row.iter().enumerate() {
            dst[j * rows + i] = *v;
        }
    }
}

/// Every row of `dst` (`[rows, n]`) set to `bias` (`[n]`).
fn fill_rows(dst: &mut [f32], bias: &[f32]) {
    for row in dst.chunks_exact_mut(bias.len()) {
        row.copy_from_slice(bias);
    }
}

/// `acc[j] += sum_i rows[i][j]`.
fn add_column_sums(acc: &mut [f32], rows: &[f32]) {
    for row in rows.chunks_exact(acc.len()) {
        for (a, r) in acc.iter_mut().zip(row) {
            *a += r;
        }
    }
}

/// `dst = src * mask` with the mask (`[B, w]`) repeated over the steps of `src`
/// (`[steps B, w]`); a copy without a mask.
fn mask_rows(dst: &mut [f32], src: &[f32], mask: Option<&[f32]>) {
    match mask {
        None => dst.copy_from_slice(src),
        Some(mask) => {
            for (d, s) in dst.chunks_exact_mut(mask.len()).zip(src.chunks_exact(mask.len())) {
                for ((d, s), m) in d.iter_mut().zip(s).zip(mask) {
                    *d = s * m;
                }
            }
        }
    }
}

/// `buf *= mask` in place, the mask repeated over the steps as in [`mask_rows`].
fn apply_mask(buf: &mut [f32], mask: Option<&[f32]>) {
    if let Some(mask) = mask {
        for d in buf.chunks_exact_mut(mask.len()) {
            for (d, m) in d.iter_mut().zip(mask) {
                *d *= m;
            }
        }
    }
}

/// What one job's forward keeps for its backward, and the backward's scratch; sized
/// on first use and reused.
#[derive(Default)]
pub struct Workspace {
    rows: usize,
    x: Vec<f32>,
    relu: Vec<f32>,
    emb: Vec<f32>,
    enc_acts: Vec<f32>,
    enc_c: Vec<f32>,
    enc_tc: Vec<f32>,
    enc_h: Vec<f32>,
    enc_hin: Vec<f32>,
    xgd: Vec<f32>,
    dec_acts: Vec<f32>,
    dec_c: Vec<f32>,
    dec_tc: Vec<f32>,
    dec_h: Vec<f32>,
    dec_hin: Vec<f32>,
    head_in: Vec<f32>,
    /// The head's outputs `[P B, 8]`.
    raw: Vec<f32>,
    zeros: Vec<f32>,
    d_raw: Vec<f32>,
    d_dec_h: Vec<f32>,
    dec_dg: Vec<f32>,
    enc_dg: Vec<f32>,
    dh: Vec<f32>,
    dc: Vec<f32>,
    tmp: Vec<f32>,
    dxgd: Vec<f32>,
    d_emb: Vec<f32>,
    /// The transposed weights that the backward multiplies by.
    t_head_w: Vec<f32>,
    t_dec_w_hh: Vec<f32>,
    t_dec_w_ih: Vec<f32>,
    t_enc_w_hh: Vec<f32>,
    t_enc_w_ih: Vec<f32>,
}

impl Workspace {
    fn size(&mut self, c: &NetConfig, b: usize) {
        let (nf, e, h) = (c.in_features(), c.embed, c.hidden);
        let (t, p) = (OBS_LEN * b, PRED_LEN * b);
        self.rows = b;
        for (v, n) in [
            (&mut self.x, t * nf),
            (&mut self.relu, t * e),
            (&mut self.emb, t * e),
            (&mut self.enc_acts, t * 4 * h),
            (&mut self.enc_c, t * h),
            (&mut self.enc_tc, t * h),
            (&mut self.enc_h, t * h),
            (&mut self.enc_hin, t * h),
            (&mut self.xgd, b * 4 * h),
            (&mut self.dec_acts, p * 4 * h),
            (&mut self.dec_c, p * h),
            (&mut self.dec_tc, p * h),
            (&mut self.dec_h, p * h),
            (&mut self.dec_hin, p * h),
            (&mut self.head_in, p * h),
            (&mut self.raw, p * OUT_FEATURES),
            (&mut self.zeros, b * h),
        ] {
            v.resize(n, 0.0);
        }
    }

    fn size_backward(&mut self, c: &NetConfig, b: usize) {
        let (e, h) = (c.embed, c.hidden);
        let (t, p) = (OBS_LEN * b, PRED_LEN * b);
        for (v, n) in [
            (&mut self.d_raw, p * OUT_FEATURES),
            (&mut self.d_dec_h, p * h),
            (&mut self.dec_dg, p * 4 * h),
            (&mut self.enc_dg, t * 4 * h),
            (&mut self.dh, b * h),
            (&mut self.dc, b * h),
            (&mut self.tmp, b * h),
            (&mut self.dxgd, b * 4 * h),
            (&mut self.d_emb, t * e),
        ] {
            v.resize(n, 0.0);
        }
    }
}

/// The forward pass of one member over the batch rows `ex`; leaves the head's
/// outputs in `ws.raw` (`[P B, 8]`) and everything the backward needs in `ws`.
fn forward_job(w: &Member, c: &NetConfig, ex: &[&Example], masks: Option<MaskRows>, ws: &mut Workspace) {
    let (b, nf, e, h) = (ex.len(), c.in_features(), c.embed, c.hidden);
    let g = 4 * h;
    ws.size(c, b);
    for t in 0..OBS_LEN {
        for (j, x) in ex.iter().enumerate() {
            ws.x[(t * b + j) * nf..][..nf].copy_from_slice(&x.feats[t][..nf]);
        }
    }
    // Embedding and the encoder's input gates, all steps at once.
    let tb = OBS_LEN * b;
    fill_rows(&mut ws.relu, w.embed_b);
    mm(&mut ws.relu, &ws.x, w.embed_w, (tb, nf, e), true);
    for v in &mut ws.relu {
        *v = v.max(0.0);
    }
    mask_rows(&mut ws.emb, &ws.relu, masks.map(|m| m.embed));
    fill_rows(&mut ws.enc_acts, w.enc_b);
    mm(&mut ws.enc_acts, &ws.emb, w.enc_w_ih, (tb, e, g), true);
    ws.zeros.fill(0.0);
    for t in 0..OBS_LEN {
        let (bh, bg) = (b * h, b * g);
        let acts = &mut ws.enc_acts[t * bg..(t + 1) * bg];
        let hin = &mut ws.enc_hin[t * bh..(t + 1) * bh];
        if t == 0 {
            hin.fill(0.0);
        } else {
            mask_rows(hin, &ws.enc_h[(t - 1) * bh..t * bh], masks.map(|m| m.enc_h));
            mm(acts, hin, w.enc_w_hh, (b, h, g), true);
        }
        let (before, after) = ws.enc_c.split_at_mut(t * bh);
        let c_prev = if t == 0 { &ws.zeros[..] } else { &before[(t - 1) * bh..] };
        step_forward(
            acts,
            c_prev,
            &mut after[..bh],
            &mut ws.enc_tc[t * bh..(t + 1) * bh],
            &mut ws.enc_h[t * bh..(t + 1) * bh],
            h,
        );
    }
    // The decoder: its input gates once, from the encoder's last hidden state.
    let last = (OBS_LEN - 1) * b * h..OBS_LEN * b * h;
    fill_rows(&mut ws.xgd, w.dec_b);
    mm(&mut ws.xgd, &ws.enc_h[last.clone()], w.dec_w_ih, (b, h, g), true);
    for k in 0..PRED_LEN {
        let (bh, bg) = (b * h, b * g);
        let acts = &mut ws.dec_acts[k * bg..(k + 1) * bg];
        acts.copy_from_slice(&ws.xgd);
        let h_prev = if k == 0 { &ws.enc_h[last.clone()] } else { &ws.dec_h[(k - 1) * bh..k * bh] };
        let hin = &mut ws.dec_hin[k * bh..(k + 1) * bh];
        mask_rows(hin, h_prev, masks.map(|m| m.dec_h));
        mm(acts, hin, w.dec_w_hh, (b, h, g), true);
        let (before, after) = ws.dec_c.split_at_mut(k * bh);
        let c_prev = if k == 0 { &ws.enc_c[last.clone()] } else { &before[(k - 1) * bh..] };
        step_forward(
            acts,
            c_prev,
            &mut after[..bh],
            &mut ws.dec_tc[k * bh..(k + 1) * bh],
            &mut ws.dec_h[k * bh..(k + 1) * bh],
            h,
        );
    }
    mask_rows(&mut ws.head_in, &ws.dec_h, masks.map(|m| m.head));
    fill_rows(&mut ws.raw, w.head_b);
    mm(&mut ws.raw, &ws.head_in, w.head_w, (PRED_LEN * b, h, OUT_FEATURES), true);
}

/// The loss's sums over one job's points: the beta-weighted NLL and the squared
/// sensing errors.
#[derive(Clone, Copy, Default, Debug)]
struct LossSums {
    weighted_nll: f64,
    sensing_sq: f64,
}

/// The loss of [`super::loss::loss`] at the head's outputs `raw` (`[P B, 8]`) and its
/// gradient into `d_raw`, for points that count `1 / points` each in the mean.
#[allow(clippy::too_many_arguments)]
fn loss_job(
    raw: &[f32],
    ex: &[&Example],
    targets: &[&Targets],
    beta: f32,
    sensing_weight: f32,
    points: f32,
    d_raw: &mut [f32],
) -> LossSums {
    let b = ex.len();
    let ln_2pi = (2.0 * std::f32::consts::PI).ln();
    let (mut sums, inv_n, inv_3n) = (LossSums::default(), 1.0 / points, 1.0 / (3.0 * points));
    for k in 0..PRED_LEN {
        for j in 0..b {
            let r = &raw[(k * b + j) * OUT_FEATURES..][..OUT_FEATURES];
            let d = &mut d_raw[(k * b + j) * OUT_FEATURES..][..OUT_FEATURES];
            let s = ex[j].speed;
            let (target, sens) = (targets[j].future[k], targets[j].sensing[k]);
            let out = decode_point(r, s, k);
            // The Gaussian NLL of the offsets (mean = (cv + r0, r1) s).
            let (dx, dy) = (target[0] - out.mean[0], target[1] - out.mean[1]);
            let (sx, sy, rho) = (r[2].exp(), r[3].exp(), out.rho);
            let (z1, z2) = (dx / sx, dy / sy);
            let raw_omr = 1.0 - rho * rho;
            let omr = raw_omr.clamp(1e-6, 1.0);
            let q = z1 * z1 + z2 * z2 - 2.0 * rho * z1 * z2;
            let half_log_det = r[2] + r[3] + 0.5 * omr.ln();
            let nll = half_log_det + 0.5 * q / omr + ln_2pi;
            let weight = if beta == 0.0 { 1.0 } else { (beta * half_log_det).exp() };
            sums.weighted_nll += (weight * nll) as f64;
            let gw = weight * inv_n;
            // d nll / d (dx, dy), then through the mean (mean = (cv + r0, r1) s).
            let (gdx, gdy) = ((z1 - rho * z2) / (omr * sx), (z2 - rho * z1) / (omr * sy));
            d[0] = -gw * gdx * s;
            d[1] = -gw * gdy * s;
            d[2] = gw * (1.0 - z1 * (z1 - rho * z2) / omr);
            d[3] = gw * (1.0 - z2 * (z2 - rho * z1) / omr);
            // d nll / d rho, the clamp's gradient zero where it holds.
            let inside = raw_omr > 1e-6 && raw_omr < 1.0;
            let d_rho = if inside { -rho / omr - z1 * z2 / omr + q * rho / (omr * omr) } else { -z1 * z2 / omr };
            d[4] = gw * d_rho * (1.0 - rho * rho);
            // The sensing covariance from its Cholesky factor.
            let (l11, l21, l22) = (r[5].exp(), r[6], r[7].exp());
            let pred = out.sensing;
            let e = [pred[0] - sens[0], pred[1] - sens[1], pred[2] - sens[2]];
            sums.sensing_sq += (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) as f64;
            let ge = e.map(|x| 2.0 * sensing_weight * x * inv_3n);
            d[5] = ge[0] * 2.0 * l11 * l11 + ge[1] * l11 * l21;
            d[6] = ge[1] * l11 + ge[2] * 2.0 * l21;
            d[7] = ge[2] * 2.0 * l22 * l22;
        }
    }
    sums
}

/// The backward pass of one member after [`forward_job`] and [`loss_job`] (the
/// gradient of the head's outputs in `ws.d_raw`, sized by [`Workspace::size_backward`]):
/// adds the parameter gradients to `grad` (one member).
fn backward_job(w: &Member, c: &NetConfig, masks: Option<MaskRows>, ws: &mut Workspace, grad: &mut Weights) {
    let (b, nf, e, h) = (ws.rows, c.in_features(), c.embed, c.hidden);
    let (g, bh, bg) = (4 * h, b * h, b * 4 * h);
    let (tb, pb) = (OBS_LEN * b, PRED_LEN * b);
    transpose(&mut ws.t_head_w, w.head_w, h, OUT_FEATURES);
    transpose(&mut ws.t_dec_w_hh, w.dec_w_hh, h, g);
    transpose(&mut ws.t_dec_w_ih, w.dec_w_ih, h, g);
    transpose(&mut ws.t_enc_w_hh, w.enc_w_hh, h, g);
    transpose(&mut ws.t_enc_w_ih, w.enc_w_ih, e, g);
    let [g_embed_w, g_embed_b, g_enc_w_ih, g_enc_w_hh, g_enc_b, g_dec_w_ih, g_dec_w_hh, g_dec_b, g_head_w, g_head_b] =
        &mut grad.data;
    // The head.
    mm_tn(g_head_w, &ws.head_in, &ws.d_raw, (h, pb, OUT_FEATURES), true);
    add_column_sums(g_head_b, &ws.d_raw);
    mm(&mut ws.d_dec_h, &ws.d_raw, &ws.t_head_w, (pb, OUT_FEATURES, h), false);
    apply_mask(&mut ws.d_dec_h, masks.map(|m| m.head));
    // The decoder, backward through time.
    ws.dc.fill(0.0);
    let last = (OBS_LEN - 1) * bh..OBS_LEN * bh;
    for k in (0..PRED_LEN).rev() {
        let c_prev = if k == 0 { &ws.enc_c[last.clone()] } else { &ws.dec_c[(k - 1) * bh..k * bh] };
        step_backward(
            &ws.dec_acts[k * bg..(k + 1) * bg],
            c_prev,
            &ws.dec_tc[k * bh..(k + 1) * bh],
            &ws.d_dec_h[k * bh..(k + 1) * bh],
            &mut ws.dc,
            &mut ws.dec_dg[k * bg..(k + 1) * bg],
            h,
        );
        // The gradient of the previous hidden state through the recurrent product.
        mm(&mut ws.tmp, &ws.dec_dg[k * bg..(k + 1) * bg], &ws.t_dec_w_hh, (b, g, h), false);
        // Step 0's previous state is the encoder's last (in `ws.dh`, written here);
        // a later step's is the decoder's own, which the head's gradient reached too.
        apply_mask(&mut ws.tmp, masks.map(|m| m.dec_h));
        if k == 0 {
            ws.dh.copy_from_slice(&ws.tmp);
        } else {
            for (t, d) in ws.d_dec_h[(k - 1) * bh..k * bh].iter_mut().zip(&ws.tmp) {
                *t += d;
            }
        }
    }
    mm_tn(g_dec_w_hh, &ws.dec_hin, &ws.dec_dg, (h, pb, g), true);
    add_column_sums(g_dec_b, &ws.dec_dg);
    ws.dxgd.fill(0.0);
    for k in 0..PRED_LEN {
        for (a, d) in ws.dxgd.iter_mut().zip(&ws.dec_dg[k * bg..(k + 1) * bg]) {
            *a += d;
        }
    }
    mm_tn(g_dec_w_ih, &ws.enc_h[last.clone()], &ws.dxgd, (h, b, g), true);
    // The encoder's last hidden state feeds the decoder's input gates too.
    mm(&mut ws.dh, &ws.dxgd, &ws.t_dec_w_ih, (b, g, h), true);
    // The encoder, backward through time (`ws.dc` holds the gradient of its last c).
    for t in (0..OBS_LEN).rev() {
        let c_prev = if t == 0 { &ws.zeros[..] } else { &ws.enc_c[(t - 1) * bh..t * bh] };
        step_backward(
            &ws.enc_acts[t * bg..(t + 1) * bg],
            c_prev,
            &ws.enc_tc[t * bh..(t + 1) * bh],
            &ws.dh,
            &mut ws.dc,
            &mut ws.enc_dg[t * bg..(t + 1) * bg],
            h,
        );
        if t > 0 {
            mm(&mut ws.tmp, &ws.enc_dg[t * bg..(t + 1) * bg], &ws.t_enc_w_hh, (b, g, h), false);
            mask_rows(&mut ws.dh, &ws.tmp, masks.map(|m| m.enc_h));
        }
    }
    mm_tn(g_enc_w_hh, &ws.enc_hin, &ws.enc_dg, (h, tb, g), true);
    add_column_sums(g_enc_b, &ws.enc_dg);
    mm_tn(g_enc_w_ih, &ws.emb, &ws.enc_dg, (e, tb, g), true);
    // The embedding: through the mask and the ReLU.
    mm(&mut ws.d_emb, &ws.enc_dg, &ws.t_enc_w_ih, (tb, g, e), false);
    apply_mask(&mut ws.d_emb, masks.map(|m| m.embed));
    for (d, r) in ws.d_emb.iter_mut().zip(&ws.relu) {
        if *r <= 0.0 {
            *d = 0.0;
        }
    }
    mm_tn(g_embed_w, &ws.x, &ws.d_emb, (nf, tb, e), true);
    add_column_sums(g_embed_b, &ws.d_emb);
}

/// The jobs of a pass: every member's row blocks (`parts` per member of `rows` rows).
fn jobs(members: usize, rows: usize, parts: usize) -> Vec<(usize, std::ops::Range<usize>)> {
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

/// Floating-point operations (a multiply-add counts two) of the matrix products of
/// one window's forward and backward pass through one network, as the kernels run
/// them: the encoder's first recurrent product is skipped (its state is zero), the
/// decoder's input gates are computed once. The cell, the loss and Adam are left out.
pub fn training_flops_per_window(c: &NetConfig) -> u64 {
    let (nf, e, h) = (c.in_features() as u64, c.embed as u64, c.hidden as u64);
    let (t, p, g) = (OBS_LEN as u64, PRED_LEN as u64, 4 * h);
    let forward = t * nf * e + t * e * g + (t - 1) * h * g + h * g + p * h * g + p * h * OUT_FEATURES as u64;
    // Backward: per product, one for the input's gradient and one for the weight's
    // (none for the observed inputs' gradient); the recurrent products run again for
    // every step.
    let backward = 2 * forward - t * nf * e + h * g;
    2 * (forward + backward)
}

/// The most batch rows of one inference job.
const INFER_BLOCK: usize = 64;

/// The raw head outputs `[P, M, B, 8]` of the networks on `per_member` examples (one
/// list per member, all of the same length), with dropout `masks` when given (rows
/// per member = the batch).
pub fn forward(params: &Params, per_member: &[&[Example]], masks: Option<&Masks>) -> Result<Vec<f32>> {
    with_param_slices(params, |data| forward_slices(&params.config, data, per_member, masks))
}

fn forward_slices(c: &NetConfig, data: [&[f32]; 10], per_member: &[&[Example]], masks: Option<&Masks>) -> Vec<f32> {
    let members = c.members;
    let b = per_member.first().map_or(0, |e| e.len());
    // Blocks of at most INFER_BLOCK rows keep a step's working set in the caches.
    let parts = blocks_per_member(members, b, rayon::current_num_threads()).max(b.div_ceil(INFER_BLOCK));
    let jobs = jobs(members, b, parts);
    thread_local! {
        static WORKSPACE: std::cell::RefCell<Workspace> = std::cell::RefCell::new(Workspace::default());
    }
    let run = |(m, range): &(usize, std::ops::Range<usize>)| {
        let ex: Vec<&Example> = per_member[*m][range.clone()].iter().collect();
        let w = member(c, data, *m);
        WORKSPACE.with_borrow_mut(|ws| {
            forward_job(&w, c, &ex, masks.map(|mk| mask_rows_of(mk, c, *m, range)), ws);
            ws.raw.clone()
        })
    };
    let outs: Vec<Vec<f32>> = map_on_pool(&jobs, run);
    let mut raw = vec![0.0f32; PRED_LEN * members * b * OUT_FEATURES];
    for ((m, range), out) in jobs.iter().zip(&outs) {
        let rows = range.len();
        for k in 0..PRED_LEN {
            let src = &out[k * rows * OUT_FEATURES..(k + 1) * rows * OUT_FEATURES];
            let at = ((k * members + m) * b + range.start) * OUT_FEATURES;
            raw[at..at + src.len()].copy_from_slice(src);
        }
    }
    raw
}

/// The loss of one batch, as [`super::loss::LossParts`] reports it (plain numbers).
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

/// The loss and its gradient over a batch, and Adam, for training (the workspaces
/// and gradient buffers kept from batch to batch).
pub struct Trainer {
    pub weights: Weights,
    pub grad: Weights,
    moments: (Weights, Weights),
    step: i32,
    jobs: Vec<(Workspace, Weights)>,
}

impl Trainer {
    pub fn new(weights: Weights) -> Self {
        let c = weights.config;
        Trainer {
            grad: Weights::zeros(c),
            moments: (Weights::zeros(c), Weights::zeros(c)),
            weights,
            step: 0,
            jobs: Vec::new(),
        }
    }

    /// The loss of the batch (the mean over all points of all members of
    /// `beta-NLL + sensing_weight * sensing MSE`, as `loss::loss`) and its gradient
    /// in `self.grad`.
    pub fn loss_and_grad(&mut self, batch: &Batch, masks: Option<&Masks>, beta: f64, sensing_weight: f64) -> BatchLoss {
        let c = self.weights.config;
        let members = c.members;
        let b = batch.examples.first().map_or(0, |e| e.len());
        let jobs = jobs(members, b, blocks_per_member(members, b, rayon::current_num_threads()));
        let one = NetConfig { members: 1, ..c };
        while self.jobs.len() < jobs.len() {
            self.jobs.push((Workspace::default(), Weights::zeros(one)));
        }
        let points = (PRED_LEN * members * b) as f32;
        let data = self.weights.slices();
        let run = |((ws, grad), (m, range)): (&mut (Workspace, Weights), &(usize, std::ops::Range<usize>))| {
            let w = member(&c, data, *m);
            let ex = &batch.examples[*m][range.clone()];
            let mk = masks.map(|mk| mask_rows_of(mk, &c, *m, range));
            forward_job(&w, &c, ex, mk, ws);
            ws.size_backward(&c, range.len());
            let sums = loss_job(
                &ws.raw,
                ex,
                &batch.targets[*m][range.clone()],
                beta as f32,
                sensing_weight as f32,
                points,
                &mut ws.d_raw,
            );
            grad.fill(0.0);
            backward_job(&w, &c, mk, ws, grad);
            sums
        };
        // As [`map_on_pool`], each job with its own workspace and gradient buffer.
        let sums: Vec<LossSums> = if rayon::current_num_threads() > 1 {
            self.jobs.par_iter_mut().zip(&jobs).map(run).collect()
        } else {
            self.jobs.iter_mut().zip(&jobs).map(run).collect()
        };
        self.grad.fill(0.0);
        let mut member_nll = vec![0.0; members];
        let mut member_sq = vec![0.0; members];
        for (((_, grad), (m, _)), s) in self.jobs.iter().zip(&jobs).zip(&sums) {
            self.grad.add_member(*m, grad);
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
        for (((theta, g), m), v) in
            self.weights.data.iter_mut().zip(&self.grad.data).zip(&mut m1.data).zip(&mut m2.data)
        {
            for (((t, g), m), v) in theta.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
                *m = *m * b1 + g * c1;
                *v = *v * b2 + g * g * c2;
                *t -= (*m * scale_m) / ((*v * scale_v).sqrt() + eps) * lr;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `a` `[m, k]` (or `[k, m]` when `ta`) times `b` `[k, n]`, by the definition.
    fn naive(a: &[f32], b: &[f32], (m, k, n): (usize, usize, usize), ta: bool) -> Vec<f32> {
        let mut out = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                for p in 0..k {
                    let x = if ta { a[p * m + i] } else { a[i * k + p] };
                    out[i * n + j] += x * b[p * n + j];
                }
            }
        }
        out
    }

    /// Both products (the gemm crate's and the AVX-512 one where the CPU has it) on
    /// shapes with row and column tails, plain and transposed, written and accumulated.
    #[test]
    fn products_match_the_naive_products() {
        let close = |x: &[f32], y: &[f32]| x.iter().zip(y).all(|(a, b)| (a - b).abs() < 1e-4 * (1.0 + b.abs()));
        for (m, k, n) in [(5, 3, 4), (13, 7, 70), (6, 64, 256), (64, 12, 8), (7, 33, 33), (1, 1, 1), (20, 9, 129)] {
            let a: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.37).sin()).collect();
            let b: Vec<f32> = (0..k * n).map(|i| (i as f32 * 0.61).cos()).collect();
            let want = naive(&a, &b, (m, k, n), false);
            let mut d = vec![1.0; m * n];
            mm(&mut d, &a, &b, (m, k, n), false);
            assert!(close(&d, &want), "{m}x{k}x{n}");
            mm(&mut d, &a, &b, (m, k, n), true);
            assert!(close(&d, &want.iter().map(|v| 2.0 * v).collect::<Vec<_>>()), "{m}x{k}x{n} accumulated");
            mm_tn(&mut d, &a, &b, (m, k, n), false);
            assert!(close(&d, &naive(&a, &b, (m, k, n), true)), "{m}x{k}x{n} transposed");
            // The gemm crate alone (the path of CPUs without AVX-512).
            let mut e = vec![0.0; m * n];
            // SAFETY: the sizes are the slices' own.
            unsafe { gemm_crate((m, k, n), &mut e, &a, (k, 1), &b, (n, 1), false) };
            assert!(close(&e, &want), "gemm crate {m}x{k}x{n}");
        }
        let mut t = Vec::new();
        transpose(&mut t, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 2, 3);
        assert_eq!(t, [1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
    }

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
