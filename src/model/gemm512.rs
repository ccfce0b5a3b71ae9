//! A matrix product for the kernels' shapes with AVX-512, where the CPU has it.
//!
//! `dst[m, n] (+)= lhs[m, k] rhs[k, n]` with `rhs` in contiguous rows (the weights,
//! or their transposes, and the per-step gate gradients), `lhs` by any strides (a
//! transposed `lhs` costs nothing: its entries are broadcast one at a time), `dst`
//! row-major. The `gemm` crate (what candle uses) runs AVX2 and FMA on stable Rust;
//! its AVX-512 kernels need a nightly compiler. This microkernel keeps a tile of 6
//! rows x 64 columns of `dst` in 24 of the 32 vector registers and, for each `p`,
//! loads one row of 64 `rhs` values (4 vectors) and broadcasts 6 `lhs` values: 24
//! fused multiply-adds per 10 loads, no packing. Column tails use masked loads and
//! stores (which do not touch memory outside the mask).

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// Whether [`gemm`] can run here (checked once, then cached by std).
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Rows of a tile.
const MR: usize = 6;
/// Columns of a tile (four vectors of 16).
const NR: usize = 64;

/// `dst[m, n] (+)= lhs[m, k] rhs[k, n]`; `lhs` element `(i, p)` is
/// `lhs[i * lhs_rs + p * lhs_cs]`, `rhs` element `(p, j)` is `rhs[p * n + j]`, `dst`
/// element `(i, j)` is `dst[i * n + j]`.
///
/// # Safety
/// The CPU must have AVX-512F ([`available`]); `dst` must hold `m * n` values, `rhs`
/// `k * n`, and `lhs` every `i * lhs_rs + p * lhs_cs` for `i < m`, `p < k`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm(
    (m, k, n): (usize, usize, usize),
    dst: *mut f32,
    lhs: *const f32,
    (lhs_rs, lhs_cs): (usize, usize),
    rhs: *const f32,
    accumulate: bool,
) {
    let mut j0 = 0;
    while j0 < n {
        let width = (n - j0).min(NR);
        let vectors = width.div_ceil(16);
        let tail = width - 16 * (vectors - 1);
        let last_mask: __mmask16 = if tail == 16 { 0xffff } else { (1u16 << tail) - 1 };
        let mut i0 = 0;
        while i0 < m {
            let rows = (m - i0).min(MR);
            let t = Tile {
                k,
                dst: dst.add(i0 * n + j0),
                dst_rs: n,
                lhs: lhs.add(i0 * lhs_rs),
                lhs_rs,
                lhs_cs,
                rhs: rhs.add(j0),
                rhs_rs: n,
                last_mask,
                accumulate,
            };
            macro_rules! dispatch {
                ($($r:literal),*) => {
                    match (rows, vectors) {
                        $(
                            ($r, 1) => t.run::<$r, 1>(),
                            ($r, 2) => t.run::<$r, 2>(),
                            ($r, 3) => t.run::<$r, 3>(),
                            ($r, _) => t.run::<$r, 4>(),
                        )*
                        _ => unreachable!("tiles have 1 to {MR} rows"),
                    }
                };
            }
            dispatch!(1, 2, 3, 4, 5, 6);
            i0 += rows;
        }
        j0 += NR;
    }
}

/// One tile of `dst`: where it starts and how to walk the operands.
#[cfg(target_arch = "x86_64")]
struct Tile {
    k: usize,
    dst: *mut f32,
    dst_rs: usize,
    lhs: *const f32,
    lhs_rs: usize,
    lhs_cs: usize,
    rhs: *const f32,
    rhs_rs: usize,
    last_mask: __mmask16,
    accumulate: bool,
}

#[cfg(target_arch = "x86_64")]
impl Tile {
    /// `R` rows by `V` vectors of 16 columns (the last one masked).
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn run<const R: usize, const V: usize>(&self) {
        let mut acc = [[_mm512_setzero_ps(); V]; R];
        for p in 0..self.k {
            let row = self.rhs.add(p * self.rhs_rs);
            let mut b = [_mm512_setzero_ps(); V];
            for (v, bv) in b.iter_mut().enumerate() {
                *bv = if v + 1 == V {
                    _mm512_maskz_loadu_ps(self.last_mask, row.add(16 * v))
                } else {
                    _mm512_loadu_ps(row.add(16 * v))
                };
            }
            let a = self.lhs.add(p * self.lhs_cs);
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let x = _mm512_set1_ps(*a.add(r * self.lhs_rs));
                for (acc_rv, bv) in acc_r.iter_mut().zip(&b) {
                    *acc_rv = _mm512_fmadd_ps(x, *bv, *acc_rv);
                }
            }
        }
        for (r, acc_r) in acc.iter().enumerate() {
            for (v, value) in acc_r.iter().enumerate() {
                let at = self.dst.add(r * self.dst_rs + 16 * v);
                let mask = if v + 1 == V { self.last_mask } else { 0xffff };
                let value =
                    if self.accumulate { _mm512_add_ps(*value, _mm512_maskz_loadu_ps(mask, at)) } else { *value };
                _mm512_mask_storeu_ps(at, mask, value);
            }
        }
    }
}
