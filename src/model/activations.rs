//! The LSTM cell as one fused, vectorised op for candle's CPU backend.
//!
//! [`lstm_cell`] goes from the gates (pre-activation, blocks `i, f, g, o`) and the
//! previous state `[h | c]` to the new state `[h | c]`, with its gradient written out
//! by hand. Unfused, the cell was four `narrow`s and five elementwise ops per step:
//! candle's CPU `tanh` calls libm's scalar `tanhf` (a quarter of the profile), the
//! backward of a `narrow` zero-fills a tensor of the full width, and every op
//! allocates its own output.
//!
//! The activations use [`exp_approx`], `exp` by range reduction (`x = n ln 2 + r`) and
//! a degree-6 polynomial in `r`, relative error under 4e-7 (about 2 ulp; a test checks
//! it against libm), written without calls or float-to-int casts so that the loops
//! vectorise.

use candle_core::{CpuStorage, CustomOp2, Layout, Result, Shape, Tensor};

const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;

/// `exp(x)` for `f32`, vectorisable; saturates to 0 and `f32::MAX`-ish outside
/// `[-87, 88]`.
#[inline(always)]
pub fn exp_approx(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    // Round x / ln 2 to the nearest integer without a libm call.
    const MAGIC: f32 = 12_582_912.0; // 1.5 * 2^23
    let t = x * std::f32::consts::LOG2_E + MAGIC;
    let n = t - MAGIC;
    // t's low mantissa bits hold n as an integer (t is in [2^23, 2^24)).
    let ni = t.to_bits() as i32 - MAGIC.to_bits() as i32;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    p * f32::from_bits(((ni + 127) as u32) << 23)
}

#[inline(always)]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp_approx(-x))
}

#[inline(always)]
fn tanh(x: f32) -> f32 {
    1.0 - 2.0 / (exp_approx(2.0 * x) + 1.0)
}

fn contiguous_f32<'a>(storage: &'a CpuStorage, layout: &Layout) -> Result<&'a [f32]> {
    let CpuStorage::F32(data) = storage else {
        return Err(candle_core::Error::Msg("pedcast activations take f32 tensors".into()));
    };
    match layout.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => Err(candle_core::Error::RequiresContiguous { op: "pedcast activation" }),
    }
}

/// The forward pass over rows: in stages of simple loops over equal-length slices,
/// which the compiler vectorises: the activations into a scratch row, then c, then h.
#[inline(always)]
fn cell_forward(gates: &[f32], state: &[f32], out: &mut [f32], h: usize) {
    let mut act = vec![0.0f32; 4 * h];
    for ((o, a), st) in out.chunks_exact_mut(2 * h).zip(gates.chunks_exact(4 * h)).zip(state.chunks_exact(2 * h)) {
        activate(a, &mut act, h);
        let (oh, oc) = o.split_at_mut(h);
        let (i, rest) = act.split_at(h);
        let (f, rest) = rest.split_at(h);
        let (g, og) = rest.split_at(h);
        let cp = &st[h..];
        for k in 0..h {
            oc[k] = f[k] * cp[k] + i[k] * g[k];
        }
        for k in 0..h {
            oh[k] = og[k] * tanh(oc[k]);
        }
    }
}

/// The backward pass over rows (see [`LstmCell::bwd`]).
#[inline(always)]
fn cell_backward(a: &[f32], st: &[f32], out: &[f32], d: &[f32], da: &mut [f32], dst: &mut [f32], h: usize) {
    let mut act = vec![0.0f32; 4 * h];
    let mut tc = vec![0.0f32; h];
    for ((((a, st), out), d), (da, dst)) in a
        .chunks_exact(4 * h)
        .zip(st.chunks_exact(2 * h))
        .zip(out.chunks_exact(2 * h))
        .zip(d.chunks_exact(2 * h))
        .zip(da.chunks_exact_mut(4 * h).zip(dst.chunks_exact_mut(2 * h)))
    {
        activate(a, &mut act, h);
        let (i, rest) = act.split_at(h);
        let (f, rest) = rest.split_at(h);
        let (g, o) = rest.split_at(h);
        let (cp, c) = (&st[h..], &out[h..]);
        let (dh, dc_out) = d.split_at(h);
        let (dai, rest) = da.split_at_mut(h);
        let (daf, rest) = rest.split_at_mut(h);
        let (dag, dao) = rest.split_at_mut(h);
        let dcp = &mut dst[h..];
        for k in 0..h {
            tc[k] = tanh(c[k]);
        }
        for k in 0..h {
            let dc = dc_out[k] + dh[k] * o[k] * (1.0 - tc[k] * tc[k]);
            dai[k] = dc * g[k] * i[k] * (1.0 - i[k]);
            daf[k] = dc * cp[k] * f[k] * (1.0 - f[k]);
            dag[k] = dc * i[k] * (1.0 - g[k] * g[k]);
            dao[k] = dh[k] * tc[k] * o[k] * (1.0 - o[k]);
            dcp[k] = dc * f[k];
        }
    }
}

/// One LSTM step over rows, in place: `acts` (`[rows, 4H]`, the gates before
/// activation) become the activated gates `i, f, g, o`; then `c = f c_prev + i g`,
/// `tc = tanh(c)` and `h = o tc` (`[rows, H]` each). The forward of
/// [`super::kernels`], which keeps the activated gates and `tanh(c)` for the backward.
#[inline(always)]
fn step_forward(acts: &mut [f32], c_prev: &[f32], c: &mut [f32], tc: &mut [f32], hout: &mut [f32], h: usize) {
    for ((((a, cp), c), tc), ho) in acts
        .chunks_exact_mut(4 * h)
        .zip(c_prev.chunks_exact(h))
        .zip(c.chunks_exact_mut(h))
        .zip(tc.chunks_exact_mut(h))
        .zip(hout.chunks_exact_mut(h))
    {
        for x in &mut a[..2 * h] {
            *x = sigmoid(*x);
        }
        for x in &mut a[2 * h..3 * h] {
            *x = tanh(*x);
        }
        for x in &mut a[3 * h..] {
            *x = sigmoid(*x);
        }
        let (i, rest) = a.split_at(h);
        let (f, rest) = rest.split_at(h);
        let (g, o) = rest.split_at(h);
        for k in 0..h {
            c[k] = f[k] * cp[k] + i[k] * g[k];
        }
        for k in 0..h {
            tc[k] = tanh(c[k]);
        }
        for k in 0..h {
            ho[k] = o[k] * tc[k];
        }
    }
}

/// The backward of [`step_forward`] over rows: from the activated gates, `c_prev`,
/// `tanh(c)` and the gradient `dh` of `h`, with `dc` holding the gradient of `c` from
/// later steps on entry and that of `c_prev` on return; writes the gradient of the
/// gates before activation into `dg` (`[rows, 4H]`).
#[inline(always)]
fn step_backward(acts: &[f32], c_prev: &[f32], tc: &[f32], dh: &[f32], dc: &mut [f32], dg: &mut [f32], h: usize) {
    for (((((a, cp), tc), dh), dc), dg) in acts
        .chunks_exact(4 * h)
        .zip(c_prev.chunks_exact(h))
        .zip(tc.chunks_exact(h))
        .zip(dh.chunks_exact(h))
        .zip(dc.chunks_exact_mut(h))
        .zip(dg.chunks_exact_mut(4 * h))
    {
        let (i, rest) = a.split_at(h);
        let (f, rest) = rest.split_at(h);
        let (g, o) = rest.split_at(h);
        let (di, rest) = dg.split_at_mut(h);
        let (df, rest) = rest.split_at_mut(h);
        let (dgg, dout) = rest.split_at_mut(h);
        for k in 0..h {
            let d = dc[k] + dh[k] * o[k] * (1.0 - tc[k] * tc[k]);
            di[k] = d * g[k] * i[k] * (1.0 - i[k]);
            df[k] = d * cp[k] * f[k] * (1.0 - f[k]);
            dgg[k] = d * i[k] * (1.0 - g[k] * g[k]);
            dout[k] = dh[k] * tc[k] * o[k] * (1.0 - o[k]);
            dc[k] = d * f[k];
        }
    }
}

/// The row loops compiled twice: with AVX2 and FMA (8 lanes, fused multiply-add)
/// where the CPU has them, checked at run time, and for the baseline x86-64 (SSE2).
#[cfg(target_arch = "x86_64")]
mod wide {
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn cell_forward(gates: &[f32], state: &[f32], out: &mut [f32], h: usize) {
        super::cell_forward(gates, state, out, h)
    }

    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn cell_backward(
        a: &[f32],
        st: &[f32],
        out: &[f32],
        d: &[f32],
        da: &mut [f32],
        dst: &mut [f32],
        h: usize,
    ) {
        super::cell_backward(a, st, out, d, da, dst, h)
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn step_forward(
        acts: &mut [f32],
        c_prev: &[f32],
        c: &mut [f32],
        tc: &mut [f32],
        hout: &mut [f32],
        h: usize,
    ) {
        super::step_forward(acts, c_prev, c, tc, hout, h)
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn step_backward(
        acts: &[f32],
        c_prev: &[f32],
        tc: &[f32],
        dh: &[f32],
        dc: &mut [f32],
        dg: &mut [f32],
        h: usize,
    ) {
        super::step_backward(acts, c_prev, tc, dh, dc, dg, h)
    }
}

/// Calls the AVX2 + FMA build of a row loop when the CPU has both, else the baseline.
macro_rules! dispatch {
    ($f:ident($($arg:expr),*)) => {{
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                // SAFETY: the CPU supports the features the function was compiled for.
                unsafe { wide::$f($($arg),*) }
            } else {
                $f($($arg),*)
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            $f($($arg),*)
        }
    }};
}

/// The four gate activations of one row: sigmoid, sigmoid, tanh, sigmoid.
#[inline(always)]
fn activate(a: &[f32], act: &mut [f32], h: usize) {
    for (y, x) in act[..2 * h].iter_mut().zip(&a[..2 * h]) {
        *y = sigmoid(*x);
    }
    for (y, x) in act[2 * h..3 * h].iter_mut().zip(&a[2 * h..3 * h]) {
        *y = tanh(*x);
    }
    for (y, x) in act[3 * h..4 * h].iter_mut().zip(&a[3 * h..4 * h]) {
        *y = sigmoid(*x);
    }
}

/// [`step_forward`], with AVX2 and FMA where the CPU has them.
pub(crate) fn lstm_step_forward(
    acts: &mut [f32],
    c_prev: &[f32],
    c: &mut [f32],
    tc: &mut [f32],
    hout: &mut [f32],
    h: usize,
) {
    dispatch!(step_forward(acts, c_prev, c, tc, hout, h))
}

/// [`step_backward`], with AVX2 and FMA where the CPU has them.
pub(crate) fn lstm_step_backward(
    acts: &[f32],
    c_prev: &[f32],
    tc: &[f32],
    dh: &[f32],
    dc: &mut [f32],
    dg: &mut [f32],
    h: usize,
) {
    dispatch!(step_backward(acts, c_prev, tc, dh, dc, dg, h))
}

struct LstmCell {
    hidden: usize,
}

impl CustomOp2 for LstmCell {
    fn name(&self) -> &'static str {
        "lstm-cell"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let (gates, state) = (contiguous_f32(s1, l1)?, contiguous_f32(s2, l2)?);
        let h = self.hidden;
        let mut out = vec![0.0f32; state.len()];
        dispatch!(cell_forward(gates, state, &mut out, h));
        Ok((CpuStorage::F32(out), l2.shape().clone()))
    }

    /// With `tc = tanh(c)`: `dc = dc_out + dh o (1 - tc^2)`, `do = dh tc`,
    /// `di = dc g`, `dg = dc i`, `df = dc c_prev`, `dc_prev = dc f`, then through the
    /// activations; the `h` half of the previous state gets no gradient from here.
    fn bwd(
        &self,
        gates: &Tensor,
        state: &Tensor,
        res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let h = self.hidden;
        let a: Vec<f32> = gates.flatten_all()?.to_vec1()?;
        let st: Vec<f32> = state.flatten_all()?.to_vec1()?;
        let out: Vec<f32> = res.flatten_all()?.to_vec1()?;
        let d: Vec<f32> = grad_res.flatten_all()?.to_vec1()?;
        let mut da = vec![0.0f32; a.len()];
        let mut dst = vec![0.0f32; st.len()];
        dispatch!(cell_backward(&a, &st, &out, &d, &mut da, &mut dst, h));
        let da = Tensor::from_vec(da, gates.shape(), gates.device())?;
        let dst = Tensor::from_vec(dst, state.shape(), state.device())?;
        Ok((Some(da), Some(dst)))
    }
}

/// One LSTM cell update: `gates` `[..., 4H]` (pre-activation, blocks i, f, g, o) and
/// the previous state `[..., 2H]` (`[h | c]`) give the new state `[h | c]` (f32).
pub fn lstm_cell(gates: &Tensor, state: &Tensor, hidden: usize) -> Result<Tensor> {
    gates.contiguous()?.apply_op2(&state.contiguous()?, LstmCell { hidden })
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn exp_tanh_and_sigmoid_match_libm() {
        let mut worst_exp: f32 = 0.0;
        for i in -80_000..=80_000 {
            let x = i as f32 * 1e-3;
            worst_exp = worst_exp.max(((exp_approx(x) - x.exp()) / x.exp()).abs());
            assert!((tanh(x) - x.tanh()).abs() < 3e-7, "tanh({x})");
            assert!((sigmoid(x) - 1.0 / (1.0 + (-x).exp())).abs() < 3e-7, "sigmoid({x})");
        }
        assert!(worst_exp < 4e-7, "{worst_exp}");
        assert_eq!(tanh(100.0), 1.0);
        assert_eq!(tanh(-100.0), -1.0);
        assert!(sigmoid(-200.0) < 1e-37);
    }

    #[test]
    fn the_fused_cell_and_its_gradient_match_the_unfused_cell() {
        let dev = Device::Cpu;
        let h = 4;
        let gv: Vec<f32> = (0..3 * 4 * h).map(|i| (i as f32 * 0.53).cos() * 2.5).collect();
        let sv: Vec<f32> = (0..3 * 2 * h).map(|i| (i as f32 * 0.29).sin()).collect();
        let gates = Var::from_tensor(&Tensor::from_vec(gv, (3, 4 * h), &dev).unwrap()).unwrap();
        let state = Var::from_tensor(&Tensor::from_vec(sv, (3, 2 * h), &dev).unwrap()).unwrap();
        let w = Tensor::from_vec((0..3 * 2 * h).map(|i| i as f32 * 0.07 - 0.5).collect(), (3, 2 * h), &dev).unwrap();
        let fused = lstm_cell(gates.as_tensor(), state.as_tensor(), h).unwrap();
        // The unfused cell with candle's own ops.
        let gt = gates.as_tensor();
        let sig = |t: Tensor| candle_nn::ops::sigmoid(&t).unwrap();
        let (i, f) = (sig(gt.narrow(1, 0, h).unwrap()), sig(gt.narrow(1, h, h).unwrap()));
        let (g, o) = (gt.narrow(1, 2 * h, h).unwrap().tanh().unwrap(), sig(gt.narrow(1, 3 * h, h).unwrap()));
        let c = f.mul(&state.as_tensor().narrow(1, h, h).unwrap()).unwrap().add(&i.mul(&g).unwrap()).unwrap();
        let hh = o.mul(&c.tanh().unwrap()).unwrap();
        let reference = Tensor::cat(&[hh, c], 1).unwrap();
        let close = |a: &Tensor, b: &Tensor| {
            let d: f32 = a.sub(b).unwrap().abs().unwrap().max_all().unwrap().to_scalar().unwrap();
            assert!(d < 2e-6, "{d}");
        };
        close(&fused, &reference);
        let g1 = fused.mul(&w).unwrap().sum_all().unwrap().backward().unwrap();
        let g2 = reference.mul(&w).unwrap().sum_all().unwrap().backward().unwrap();
        close(g1.get(&gates).unwrap(), g2.get(&gates).unwrap());
        close(g1.get(&state).unwrap(), g2.get(&state).unwrap());
    }
}
