//! A step's mixture density evaluated many times (the draws of a HDR level): the
//! components packed by field in lanes of [`LANES`], and `exp` by a polynomial that
//! the compiler turns into vector instructions.
//!
//! A HDR level of a forecast of 180 components (30 MC dropout passes x 6 modes) takes
//! 512 x 180 evaluations of a Gaussian per step; `f64::exp` (libm, one value at a time)
//! and the two passes of [`super::log_sum_exp`] were 9 in 10 of `pedcast eval`'s time.
//! Here an evaluation is one pass that stores the exponents, then either the sum of
//! their exponentials in [`LANES`] fixed partial sums ([`PackedMixture::log_density`])
//! or, for a draw against the truth's density ([`PackedMixture::at_least`]), bounds on
//! that sum that decide most draws. Fused multiply-adds are written out (`mul_add`):
//! the AVX2 and FMA build of the loops and the portable one (whose `mul_add` is
//! libm's, as exact) do the same operations in the same order, so that a level depends
//! on neither the machine nor the thread.

/// Components per block: the partial sums kept (two AVX2 vectors of f64).
const LANES: usize = 8;

/// A step's mixture, `sum_i w_i N(y; m_i, S_i)`, packed by field and padded to a
/// multiple of [`LANES`] with components of no mass.
pub(super) struct PackedMixture {
    mean_x: Vec<f64>,
    mean_y: Vec<f64>,
    /// Of each inverse covariance: `xx`, `2 xy` and `yy`.
    inv_xx: Vec<f64>,
    inv_xy2: Vec<f64>,
    inv_yy: Vec<f64>,
    /// `ln w_i` plus the Gaussian's log-normaliser; minus infinity for a pad.
    offset: Vec<f64>,
    /// The exponents of the last evaluation, and their terms' bounds.
    scratch: Vec<f64>,
    low: Vec<f64>,
    high: Vec<f64>,
}

impl PackedMixture {
    /// Per component: its log weight, mean, inverse covariance and log-normaliser.
    pub(super) fn new(parts: impl ExactSizeIterator<Item = (f64, [f64; 2], crate::uncertainty::Cov2, f64)>) -> Self {
        let n = parts.len().div_ceil(LANES) * LANES;
        let mut m = PackedMixture {
            mean_x: Vec::with_capacity(n),
            mean_y: Vec::with_capacity(n),
            inv_xx: Vec::with_capacity(n),
            inv_xy2: Vec::with_capacity(n),
            inv_yy: Vec::with_capacity(n),
            offset: Vec::with_capacity(n),
            scratch: vec![0.0; n],
            low: vec![0.0; n],
            high: vec![0.0; n],
        };
        for (log_weight, mean, inv, log_norm) in parts {
            m.mean_x.push(mean[0]);
            m.mean_y.push(mean[1]);
            m.inv_xx.push(inv.xx);
            m.inv_xy2.push(2.0 * inv.xy);
            m.inv_yy.push(inv.yy);
            m.offset.push(log_weight + log_norm);
        }
        for field in [&mut m.mean_x, &mut m.mean_y, &mut m.inv_xx, &mut m.inv_xy2, &mut m.inv_yy] {
            field.resize(n, 0.0);
        }
        m.offset.resize(n, f64::NEG_INFINITY);
        m
    }

    /// `ln sum_i w_i N(y; m_i, S_i)` (the weights as given, not normalised); minus
    /// infinity for no components.
    pub(super) fn log_density(&mut self, y: [f64; 2]) -> f64 {
        #[cfg(target_arch = "x86_64")]
        {
            if vector_units() {
                // SAFETY: the CPU has AVX2 and FMA (checked by `vector_units`).
                return unsafe { log_density_avx2(self, y) };
            }
        }
        log_density_body(self, y)
    }

    /// Whether `log_density(y) >= threshold`, the same answer: most draws are decided
    /// by bounds on the sum of exponentials that cost a few operations per component
    /// (`2^f` for `f` in `[0, 1)` lies between its tangent at 1/2 and its chord, within
    /// 8 % of each other), the rest by [`PackedMixture::log_density`]'s own sum. The
    /// bounds decide only with a margin of 1e-9 relative, far above the rounding of
    /// either computation, so that no answer changes.
    ///
    /// `own` is the component `y` was drawn from: the mixture's density is at least that
    /// component's term, so where the term (computed as the full evaluation computes it,
    /// the same bits) clears the threshold the answer is yes at the cost of one term.
    pub(super) fn at_least(&mut self, own: usize, y: [f64; 2], threshold: f64) -> bool {
        if own < self.offset.len() && self.exponent(own, y) >= threshold {
            return true;
        }
        #[cfg(target_arch = "x86_64")]
        {
            if vector_units() {
                // SAFETY: the CPU has AVX2 and FMA (checked by `vector_units`).
                return unsafe { at_least_avx2(self, y, threshold) };
            }
        }
        at_least_body(self, y, threshold)
    }
}

impl PackedMixture {
    /// Component `i`'s exponent `ln w_i + ln N(y; m_i, S_i)`, the operations of
    /// [`exponents`] in its order.
    #[inline(always)]
    fn exponent(&self, i: usize, y: [f64; 2]) -> f64 {
        let (dx, dy) = (y[0] - self.mean_x[i], y[1] - self.mean_y[i]);
        let (a, b, c) = (self.inv_xx[i], self.inv_xy2[i], self.inv_yy[i]);
        (-0.5f64).mul_add(a * dx * dx + (b * dx).mul_add(dy, c * dy * dy), self.offset[i])
    }
}

#[cfg(target_arch = "x86_64")]
fn vector_units() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn log_density_avx2(m: &mut PackedMixture, y: [f64; 2]) -> f64 {
    log_density_body(m, y)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn at_least_avx2(m: &mut PackedMixture, y: [f64; 2], threshold: f64) -> bool {
    at_least_body(m, y, threshold)
}

#[inline(always)]
fn log_density_body(m: &mut PackedMixture, y: [f64; 2]) -> f64 {
    let top = exponents(m, y);
    if !top.is_finite() {
        return top;
    }
    top + sum_of_exponentials(m, top).ln()
}

/// The margin, relative, by which the bounds must clear the threshold to decide.
const BOUND_MARGIN: f64 = 1e-9;

#[inline(always)]
fn at_least_body(m: &mut PackedMixture, y: [f64; 2], threshold: f64) -> bool {
    let top = exponents(m, y);
    // The sum is at least its top term's 1.
    if top >= threshold {
        return true;
    }
    if !top.is_finite() {
        return false;
    }
    // log_density >= threshold  <=>  sum >= exp(threshold - top).
    let needed = (threshold - top).exp();
    let (low, high) = sum_bounds(m, top);
    if low > needed * (1.0 + BOUND_MARGIN) {
        return true;
    }
    if high < needed * (1.0 - BOUND_MARGIN) {
        return false;
    }
    top + sum_of_exponentials(m, top).ln() >= threshold
}

/// Stores each component's exponent `ln w_i + ln N(y; m_i, S_i)` in the scratch and
/// returns the largest.
#[inline(always)]
fn exponents(m: &mut PackedMixture, y: [f64; 2]) -> f64 {
    let fields = m.mean_x.iter().zip(&m.mean_y).zip(&m.inv_xx).zip(&m.inv_xy2).zip(&m.inv_yy).zip(&m.offset);
    for ((((((mx, my), a), b), c), o), v) in fields.zip(&mut m.scratch) {
        let (dx, dy) = (y[0] - mx, y[1] - my);
        *v = (-0.5f64).mul_add(a * dx * dx + (b * dx).mul_add(dy, c * dy * dy), *o);
    }
    let mut top = [f64::NEG_INFINITY; LANES];
    for v in m.scratch.chunks_exact(LANES) {
        for l in 0..LANES {
            top[l] = if v[l] > top[l] { v[l] } else { top[l] };
        }
    }
    reduce(top, |a, b| if b > a { b } else { a })
}

/// `sum_i exp(v_i - top)` of the stored exponents (which it overwrites).
#[inline(always)]
fn sum_of_exponentials(m: &mut PackedMixture, top: f64) -> f64 {
    for v in &mut m.scratch {
        *v = exp_nonpositive(*v - top);
    }
    lane_sum(&m.scratch)
}

/// Lower and upper bounds on [`sum_of_exponentials`]: per term `2^t = 2^n 2^f` with
/// `n = floor(t)`, and `sqrt 2 (1 + (f - 1/2) ln 2) <= 2^f <= 1 + f`. A term below
/// `e^-708` counts 0 in the lower bound and `e^-708` in the upper.
#[inline(always)]
fn sum_bounds(m: &mut PackedMixture, top: f64) -> (f64, f64) {
    const ROUND: f64 = 6_755_399_441_055_744.0;
    for ((v, low), high) in m.scratch.iter().zip(&mut m.low).zip(&mut m.high) {
        let x = v - top;
        let inside = x >= -708.0;
        let t = if inside { x } else { 0.0 } * std::f64::consts::LOG2_E;
        let n = t.floor();
        let f = t - n;
        let k = (n + ROUND).to_bits().wrapping_sub(ROUND.to_bits());
        let scale = f64::from_bits(k.wrapping_add(1023) << 52);
        let tangent = std::f64::consts::SQRT_2 * (f - 0.5).mul_add(std::f64::consts::LN_2, 1.0);
        *low = if inside { tangent * scale } else { 0.0 };
        *high = if inside { (1.0 + f) * scale } else { 3.3e-308 };
    }
    (lane_sum(&m.low), lane_sum(&m.high))
}

/// The sum of `values` (a multiple of [`LANES`] long) in [`LANES`] partial sums.
#[inline(always)]
fn lane_sum(values: &[f64]) -> f64 {
    let mut sums = [0.0; LANES];
    for v in values.chunks_exact(LANES) {
        for l in 0..LANES {
            sums[l] += v[l];
        }
    }
    reduce(sums, |a, b| a + b)
}

/// The lanes combined pairwise in a fixed order.
#[inline(always)]
fn reduce(v: [f64; LANES], f: impl Fn(f64, f64) -> f64) -> f64 {
    let q = [f(v[0], v[1]), f(v[2], v[3]), f(v[4], v[5]), f(v[6], v[7])];
    f(f(q[0], q[1]), f(q[2], q[3]))
}

/// `exp(x)` for `x <= 0` (NaN gives 0), within 2 ulp: `x = n ln 2 + r` with `|r| <=
/// ln 2 / 2` (Cody and Waite's two-part `ln 2`), `exp(r)` by its Taylor series to
/// `r^13` (the remainder below 1e-17 relative), times `2^n` built in the exponent bits.
/// Below -708 (where `2^n` would leave the normal range) it is 0: against the top
/// term's 1 such a term is lost in the sum anyway.
#[inline(always)]
pub(super) fn exp_nonpositive(x: f64) -> f64 {
    const LOG2_E: f64 = std::f64::consts::LOG2_E;
    // fdlibm's split of ln 2: `n * LN2_HI` is exact for |n| < 2^21.
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    // 1.5 * 2^52: adding it rounds to an integer, held in the low bits.
    const ROUND: f64 = 6_755_399_441_055_744.0;
    let inside = x >= -708.0;
    let x = if inside { x } else { 0.0 };
    let t = x.mul_add(LOG2_E, ROUND);
    let n = t - ROUND;
    let r = (-n).mul_add(LN2_LO, (-n).mul_add(LN2_HI, x));
    let mut p: f64 = 1.0 / 6_227_020_800.0; // 1 / 13!
    for d in [479_001_600.0, 39_916_800.0, 3_628_800.0, 362_880.0, 40_320.0, 5_040.0, 720.0, 120.0, 24.0, 6.0, 2.0] {
        p = p.mul_add(r, 1.0 / d);
    }
    p = p.mul_add(r, 1.0);
    p = p.mul_add(r, 1.0);
    // The low bits of `t` hold `n` (in two's complement over the bits of ROUND).
    let k = t.to_bits().wrapping_sub(ROUND.to_bits());
    let scale = f64::from_bits(k.wrapping_add(1023) << 52);
    if inside {
        p * scale
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uncertainty::Cov2;

    #[test]
    fn exp_is_within_two_ulp_of_libm_and_zero_far_below() {
        let mut worst = 0.0f64;
        for i in 0..200_000 {
            let x = -708.0 * (i as f64 / 200_000.0).powi(3);
            let (got, want) = (exp_nonpositive(x), x.exp());
            worst = worst.max(((got - want) / want).abs() / f64::EPSILON);
        }
        assert!(worst <= 2.0, "{worst} ulp");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert_eq!(exp_nonpositive(-709.0), 0.0);
        assert_eq!(exp_nonpositive(f64::NEG_INFINITY), 0.0);
    }

    #[test]
    fn the_packed_density_is_the_mixture_s() {
        // 13 components (a pad of 3), some sharp and far from the points.
        let comps: Vec<(f64, [f64; 2], Cov2)> = (0..13)
            .map(|i| {
                let f = i as f64;
                (
                    (f + 1.0) / 91.0,
                    [f.sin() * 3.0, f.cos() * 2.0 - 1.0],
                    Cov2::new(0.02 + 0.1 * f, 0.01 * f, 0.05 + 0.3 * f),
                )
            })
            .collect();
        let mut packed = PackedMixture::new(
            comps
                .iter()
                .map(|&(w, m, c)| (w.ln(), m, c.inverse().unwrap(), -super::super::LN_2PI - 0.5 * c.det().ln())),
        );
        for y in [[0.0, 0.0], [2.5, 1.0], [-3.0, -3.0], [40.0, -25.0]] {
            let want: f64 = comps.iter().map(|&(w, m, c)| w * (-c.nll([y[0] - m[0], y[1] - m[1]])).exp()).sum();
            let got = packed.log_density(y);
            if want > 1e-300 {
                assert!(
                    (got - want.ln()).abs() < 1e-12 * want.ln().abs().max(1.0),
                    "{y:?}: {got} against {}",
                    want.ln()
                );
            } else {
                assert!(got < -600.0, "{y:?}: {got}");
            }
            // The portable build of the loops gives the same bits as the dispatched one.
            assert_eq!(log_density_body(&mut packed, y).to_bits(), got.to_bits());
            // One component's exponent alone is the loop's, bit for bit.
            exponents(&mut packed, y);
            for i in 0..comps.len() {
                assert_eq!(packed.exponent(i, y).to_bits(), packed.scratch[i].to_bits(), "{y:?} {i}");
            }
        }
        // The bounded comparison answers as the full one, at thresholds far from the
        // density, near it (where the bounds cannot decide) and at it exactly.
        for i in 0..400 {
            let y = [(i as f64 * 0.37).sin() * 4.0, (i as f64 * 0.23).cos() * 3.0 - 1.0];
            let at = packed.log_density(y);
            for d in [-3.0, -0.5, -0.05, -1e-12, 0.0, 1e-12, 0.05, 0.5, 3.0] {
                let t = at + d;
                // Told no component, or any one (the draw's own term, which may decide).
                assert_eq!(packed.at_least(usize::MAX, y, t), at >= t, "{y:?} {d}");
                for own in 0..comps.len() {
                    assert_eq!(packed.at_least(own, y, t), at >= t, "{y:?} {d} {own}");
                }
                assert_eq!(at_least_body(&mut packed, y, t), at >= t, "{y:?} {d}");
            }
        }
        assert!(packed.at_least(0, [1e3, 1e3], f64::NEG_INFINITY));
        assert!(!packed.at_least(0, [1e3, 1e3], 0.0));
        let mut none = PackedMixture::new(std::iter::empty());
        assert_eq!(none.log_density([0.0, 0.0]), f64::NEG_INFINITY);
    }
}
