//! Fused, vectorisable activations for the LSTM (candle's CPU `tanh` calls libm's scalar
//! `tanhf`, which was a quarter of the run time of training and inference).
//!
//! - [`lstm_gates`]: one op for the four gate blocks `[i, f, g, o]` of width `H`
//!   (sigmoid, sigmoid, tanh, sigmoid), in place of four narrows and four activations;
//! - [`fast_tanh`]: `tanh` elementwise.
//!
//! Both use [`exp_approx`], `exp` by range reduction (`x = n ln 2 + r`) and a degree-6
//! polynomial in `r`, relative error under 4e-7, about 2 ulp (a test checks it against libm), written
//! without calls so that the compiler vectorises the loops. The gradients come from the
//! results: `s (1 - s)` for sigmoid, `1 - t^2` for tanh.

use candle_core::{CpuStorage, CustomOp1, DType, Layout, Result, Shape, Tensor};

const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;

/// `exp(x)` for `f32`, vectorisable; saturates to 0 and `f32::MAX`-ish outside
/// `[-87, 88]`.
#[inline(always)]
pub fn exp_approx(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    // Round x / ln 2 to the nearest integer without a libm call.
    const MAGIC: f32 = 12_582_912.0; // 1.5 * 2^23
    let n = (x * std::f32::consts::LOG2_E + MAGIC) - MAGIC;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    p * f32::from_bits(((n as i32 + 127) as u32) << 23)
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

struct LstmGates {
    hidden: usize,
}

struct LstmGatesDeriv {
    hidden: usize,
}

impl CustomOp1 for LstmGates {
    fn name(&self) -> &'static str {
        "lstm-gates"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = contiguous_f32(storage, layout)?;
        let h = self.hidden;
        let mut out = vec![0.0f32; x.len()];
        for (o, xr) in out.chunks_exact_mut(4 * h).zip(x.chunks_exact(4 * h)) {
            for (a, b) in o[..2 * h].iter_mut().zip(&xr[..2 * h]) {
                *a = sigmoid(*b);
            }
            for (a, b) in o[2 * h..3 * h].iter_mut().zip(&xr[2 * h..3 * h]) {
                *a = tanh(*b);
            }
            for (a, b) in o[3 * h..].iter_mut().zip(&xr[3 * h..]) {
                *a = sigmoid(*b);
            }
        }
        Ok((CpuStorage::F32(out), layout.shape().clone()))
    }

    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let deriv = res.contiguous()?.apply_op1_no_bwd(&LstmGatesDeriv { hidden: self.hidden })?;
        Ok(Some(grad_res.mul(&deriv)?))
    }
}

impl CustomOp1 for LstmGatesDeriv {
    fn name(&self) -> &'static str {
        "lstm-gates-deriv"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let y = contiguous_f32(storage, layout)?;
        let h = self.hidden;
        let mut out = vec![0.0f32; y.len()];
        for (o, yr) in out.chunks_exact_mut(4 * h).zip(y.chunks_exact(4 * h)) {
            for (k, (a, s)) in o.iter_mut().zip(yr).enumerate() {
                *a = if (2 * h..3 * h).contains(&k) { 1.0 - s * s } else { s * (1.0 - s) };
            }
        }
        Ok((CpuStorage::F32(out), layout.shape().clone()))
    }
}

struct FastTanh;

impl CustomOp1 for FastTanh {
    fn name(&self) -> &'static str {
        "fast-tanh"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = contiguous_f32(storage, layout)?;
        Ok((CpuStorage::F32(x.iter().map(|v| tanh(*v)).collect()), layout.shape().clone()))
    }

    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad_res.mul(&res.sqr()?.affine(-1.0, 1.0)?)?))
    }
}

/// The LSTM gate activations of `gates` (`[..., 4H]`, f32): sigmoid on the `i`, `f`
/// and `o` blocks, tanh on `g`.
pub fn lstm_gates(gates: &Tensor, hidden: usize) -> Result<Tensor> {
    debug_assert_eq!(gates.dtype(), DType::F32);
    gates.contiguous()?.apply_op1(LstmGates { hidden })
}

/// `tanh` elementwise (f32).
pub fn fast_tanh(x: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op1(FastTanh)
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
    fn fused_gates_and_their_gradients_match_candle() {
        let dev = Device::Cpu;
        let h = 3;
        let v: Vec<f32> = (0..2 * 4 * h).map(|i| (i as f32 * 0.37).sin() * 3.0).collect();
        let x = Var::from_tensor(&Tensor::from_vec(v, (2, 4 * h), &dev).unwrap()).unwrap();
        let w = Tensor::from_vec((0..2 * 4 * h).map(|i| i as f32 * 0.1 - 1.0).collect(), (2, 4 * h), &dev).unwrap();
        let fused = lstm_gates(x.as_tensor(), h).unwrap();
        let reference = Tensor::cat(
            &[
                candle_nn::ops::sigmoid(&x.narrow(1, 0, 2 * h).unwrap()).unwrap(),
                x.narrow(1, 2 * h, h).unwrap().tanh().unwrap(),
                candle_nn::ops::sigmoid(&x.narrow(1, 3 * h, h).unwrap()).unwrap(),
            ],
            1,
        )
        .unwrap();
        let close = |a: &Tensor, b: &Tensor| {
            let d: f32 = a.sub(b).unwrap().abs().unwrap().max_all().unwrap().to_scalar().unwrap();
            assert!(d < 1e-6, "{d}");
        };
        close(&fused, &reference);
        let g1 = fused.mul(&w).unwrap().sum_all().unwrap().backward().unwrap();
        let g2 = reference.mul(&w).unwrap().sum_all().unwrap().backward().unwrap();
        close(g1.get(&x).unwrap(), g2.get(&x).unwrap());
        let t1 = fast_tanh(x.as_tensor()).unwrap();
        close(&t1, &x.as_tensor().tanh().unwrap());
        let g1 = t1.mul(&w).unwrap().sum_all().unwrap().backward().unwrap();
        let g2 = x.as_tensor().tanh().unwrap().mul(&w).unwrap().sum_all().unwrap().backward().unwrap();
        close(g1.get(&x).unwrap(), g2.get(&x).unwrap());
    }
}
