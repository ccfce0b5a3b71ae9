//! The buffer operations that the layers of [`super::layers`] are written in: the
//! matrix products (over the `gemm` crate, the one candle's matmul calls, or the
//! AVX-512 kernel of [`super::gemm512`] where the CPU has it), and the row-wise
//! fills, sums and masks around them. Buffers are row-major `[rows, width]`.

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
pub(crate) fn mm(dst: &mut [f32], a: &[f32], b: &[f32], (m, k, n): (usize, usize, usize), accumulate: bool) {
    gemm((m, k, n), dst, a, (k, 1), b, (n, 1), accumulate)
}

/// `dst (+)= a^T b`, `a` `[k, m]`, `b` `[k, n]`.
pub(crate) fn mm_tn(dst: &mut [f32], a: &[f32], b: &[f32], (m, k, n): (usize, usize, usize), accumulate: bool) {
    gemm((m, k, n), dst, a, (1, m), b, (n, 1), accumulate)
}

/// `dst = src^T` for `src` `[rows, cols]`.
pub(crate) fn transpose(dst: &mut Vec<f32>, src: &[f32], rows: usize, cols: usize) {
    dst.resize(rows * cols, 0.0);
    for (i, row) in src.chunks_exact(cols).enumerate() {
        for (j, v) in row.iter().enumerate() {
            dst[j * rows + i] = *v;
        }
    }
}

/// Every row of `dst` (`[rows, n]`) set to `bias` (`[n]`).
pub(crate) fn fill_rows(dst: &mut [f32], bias: &[f32]) {
    for row in dst.chunks_exact_mut(bias.len()) {
        row.copy_from_slice(bias);
    }
}

/// `acc[j] += sum_i rows[i][j]`.
pub(crate) fn add_column_sums(acc: &mut [f32], rows: &[f32]) {
    for row in rows.chunks_exact(acc.len()) {
        for (a, r) in acc.iter_mut().zip(row) {
            *a += r;
        }
    }
}

/// `dst = src * mask` with the mask (`[B, w]`) repeated over the steps of `src`
/// (`[steps B, w]`); a copy without a mask.
pub(crate) fn mask_rows(dst: &mut [f32], src: &[f32], mask: Option<&[f32]>) {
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
pub(crate) fn apply_mask(buf: &mut [f32], mask: Option<&[f32]>) {
    if let Some(mask) = mask {
        for d in buf.chunks_exact_mut(mask.len()) {
            for (d, m) in d.iter_mut().zip(mask) {
                *d *= m;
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
}
