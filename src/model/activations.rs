//! The cells' steps over rows, vectorised: the LSTM's and the GRU's forward and
//! backward, each a few simple loops over equal-length slices that the compiler
//! vectorises, compiled twice (AVX2 + FMA where the CPU has them, checked at run time,
//! and the baseline x86-64). [`super::layers::Recurrent`] calls them between its
//! matrix products.
//!
//! The activations use [`exp_approx`], `exp` by range reduction (`x = n ln 2 + r`) and
//! a degree-6 polynomial in `r`, relative error under 4e-7 (about 2 ulp; a test checks
//! it against libm), written without calls or float-to-int casts so that the loops
//! vectorise.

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

/// One LSTM step over rows, in place: `acts` (`[rows, 4H]`, the gates before
/// activation) become the activated gates `i, f, g, o`; then `c = f c_prev + i g`,
/// `tc = tanh(c)` and `h = o tc` (`[rows, H]` each). The forward of
/// [`super::kernels`], which keeps the activated gates and `tanh(c)` for the backward.
#[inline(always)]
fn lstm_forward(acts: &mut [f32], c_prev: &[f32], c: &mut [f32], tc: &mut [f32], hout: &mut [f32], h: usize) {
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

/// The backward of [`lstm_forward`] over rows: from the activated gates, `c_prev`,
/// `tanh(c)` and the gradient `dh` of `h`, with `dc` holding the gradient of `c` from
/// later steps on entry and that of `c_prev` on return; writes the gradient of the
/// gates before activation into `dg` (`[rows, 4H]`).
#[inline(always)]
fn lstm_backward(acts: &[f32], c_prev: &[f32], tc: &[f32], dh: &[f32], dc: &mut [f32], dg: &mut [f32], h: usize) {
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

/// One GRU step over rows, in place (the gate order `r, z, n` of PyTorch and
/// candle-nn): `acts` (`[rows, 3H]`) holds the input gates `x W_ih + b_ih` and `rec`
/// the recurrent product `h W_hh + b_hh`; `acts` becomes the activated gates
/// `r = sigmoid(.)`, `z = sigmoid(.)`, `n = tanh(x_n + r rec_n)`, and
/// `h = (1 - z) n + z h_prev`.
#[inline(always)]
fn gru_forward(acts: &mut [f32], rec: &[f32], h_prev: &[f32], hout: &mut [f32], h: usize) {
    for (((a, r), hp), ho) in acts
        .chunks_exact_mut(3 * h)
        .zip(rec.chunks_exact(3 * h))
        .zip(h_prev.chunks_exact(h))
        .zip(hout.chunks_exact_mut(h))
    {
        for (x, y) in a[..2 * h].iter_mut().zip(&r[..2 * h]) {
            *x = sigmoid(*x + y);
        }
        let (rz, n) = a.split_at_mut(2 * h);
        for k in 0..h {
            n[k] = tanh(n[k] + rz[k] * r[2 * h + k]);
        }
        let z = &rz[h..];
        for k in 0..h {
            ho[k] = n[k] + z[k] * (hp[k] - n[k]);
        }
    }
}

/// The backward of [`gru_forward`] over rows: from the activated gates, `rec`,
/// `h_prev` and the gradient `dh` of `h`, writes the gradients of the input gates
/// (`d_acts`), of the recurrent product (`d_rec`, `[rows, 3H]` each) and the direct
/// part of the gradient of `h_prev` (`d_prev = dh z`; the part through the product is
/// the caller's).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn gru_backward(
    acts: &[f32],
    rec: &[f32],
    h_prev: &[f32],
    dh: &[f32],
    d_acts: &mut [f32],
    d_rec: &mut [f32],
    d_prev: &mut [f32],
    h: usize,
) {
    for ((((((a, r), hp), dh), da), dr), dp) in acts
        .chunks_exact(3 * h)
        .zip(rec.chunks_exact(3 * h))
        .zip(h_prev.chunks_exact(h))
        .zip(dh.chunks_exact(h))
        .zip(d_acts.chunks_exact_mut(3 * h))
        .zip(d_rec.chunks_exact_mut(3 * h))
        .zip(d_prev.chunks_exact_mut(h))
    {
        let (rg, rest) = a.split_at(h);
        let (z, n) = rest.split_at(h);
        let (dar, rest) = da.split_at_mut(h);
        let (daz, dan) = rest.split_at_mut(h);
        for k in 0..h {
            let dn = dh[k] * (1.0 - z[k]) * (1.0 - n[k] * n[k]);
            dan[k] = dn;
            dar[k] = dn * r[2 * h + k] * rg[k] * (1.0 - rg[k]);
            daz[k] = dh[k] * (hp[k] - n[k]) * z[k] * (1.0 - z[k]);
            dp[k] = dh[k] * z[k];
        }
        dr[..2 * h].copy_from_slice(&da[..2 * h]);
        for k in 0..h {
            dr[2 * h + k] = da[2 * h + k] * rg[k];
        }
    }
}

/// Each row loop compiled twice: with AVX2 and FMA (8 lanes, fused multiply-add) where
/// the CPU has them, checked at run time, and for the baseline x86-64 (SSE2); the
/// public function calls the one the CPU can run. Each loop's signature is written
/// once, here.
macro_rules! vectorised {
    ($($(#[$doc:meta])* $public:ident => $base:ident($($arg:ident: $ty:ty),* $(,)?);)*) => {
        #[cfg(target_arch = "x86_64")]
        mod wide {
            $(
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                pub(super) fn $base($($arg: $ty),*) {
                    super::$base($($arg),*)
                }
            )*
        }
        $(
            $(#[$doc])*
            #[allow(clippy::too_many_arguments)]
            pub(crate) fn $public($($arg: $ty),*) {
                #[cfg(target_arch = "x86_64")]
                if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                    // SAFETY: the CPU supports the features the function was compiled for.
                    return unsafe { wide::$base($($arg),*) };
                }
                $base($($arg),*)
            }
        )*
    };
}

vectorised! {
    /// [`lstm_forward`], with AVX2 and FMA where the CPU has them.
    lstm_step_forward => lstm_forward(
        acts: &mut [f32], c_prev: &[f32], c: &mut [f32], tc: &mut [f32], hout: &mut [f32], h: usize,
    );
    /// [`lstm_backward`], with AVX2 and FMA where the CPU has them.
    lstm_step_backward => lstm_backward(
        acts: &[f32], c_prev: &[f32], tc: &[f32], dh: &[f32], dc: &mut [f32], dg: &mut [f32], h: usize,
    );
    /// [`gru_forward`], with AVX2 and FMA where the CPU has them.
    gru_step_forward => gru_forward(acts: &mut [f32], rec: &[f32], h_prev: &[f32], hout: &mut [f32], h: usize);
    /// [`gru_backward`], with AVX2 and FMA where the CPU has them.
    gru_step_backward => gru_backward(
        acts: &[f32],
        rec: &[f32],
        h_prev: &[f32],
        dh: &[f32],
        d_acts: &mut [f32],
        d_rec: &mut [f32],
        d_prev: &mut [f32],
        h: usize,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
