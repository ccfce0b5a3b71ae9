//! Uncertainty geometry in the ground plane (SPEC 4): symmetric 2x2 covariances
//! (m^2), their 1-sigma ellipses, the moments of a uniform mixture (deep ensemble or
//! MC-dropout passes) with its aleatoric / epistemic split, and the Minkowski sum of
//! the sensing and predictive ellipses that makes up the total uncertainty.
//!
//! The total region is the exact Minkowski sum `E_S (+) E_P` of the 1-sigma ellipses
//! `{x : x^T S^-1 x <= 1}` and `{x : x^T P^-1 x <= 1}`. It is not an ellipse; where one
//! Gaussian is needed, [`outer_ellipse`] gives the tight outer ellipse
//! `(1 + 1/c) S + (1 + c) P`, `c = sqrt(tr S / tr P)`.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// A symmetric 2x2 covariance `[[xx, xy], [xy, yy]]` in m^2.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Cov2 {
    pub xx: f64,
    pub xy: f64,
    pub yy: f64,
}

impl std::ops::Add for Cov2 {
    type Output = Cov2;
    #[inline]
    fn add(self, o: Cov2) -> Cov2 {
        Cov2::new(self.xx + o.xx, self.xy + o.xy, self.yy + o.yy)
    }
}

impl std::ops::Sub for Cov2 {
    type Output = Cov2;
    #[inline]
    fn sub(self, o: Cov2) -> Cov2 {
        Cov2::new(self.xx - o.xx, self.xy - o.xy, self.yy - o.yy)
    }
}

/// Principal axes of a covariance: variances along the major and minor axes (m^2)
/// and the angle of the major axis from +x (radians).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Axes {
    pub var_major: f64,
    pub var_minor: f64,
    pub angle_rad: f64,
}

impl Cov2 {
    pub const ZERO: Cov2 = Cov2 { xx: 0.0, xy: 0.0, yy: 0.0 };

    #[inline]
    pub fn new(xx: f64, xy: f64, yy: f64) -> Self {
        Cov2 { xx, xy, yy }
    }

    /// `s^2 I`, an isotropic covariance of standard deviation `sigma_m`.
    #[inline]
    pub fn isotropic(sigma_m: f64) -> Self {
        Cov2::new(sigma_m * sigma_m, 0.0, sigma_m * sigma_m)
    }

    #[inline]
    pub fn from_rows(m: [[f64; 2]; 2]) -> Self {
        Cov2::new(m[0][0], 0.5 * (m[0][1] + m[1][0]), m[1][1])
    }

    #[inline]
    pub fn trace(self) -> f64 {
        self.xx + self.yy
    }

    #[inline]
    pub fn det(self) -> f64 {
        self.xx * self.yy - self.xy * self.xy
    }

    #[inline]
    pub fn scale(self, s: f64) -> Cov2 {
        Cov2::new(self.xx * s, self.xy * s, self.yy * s)
    }

    /// True when the matrix is symmetric positive definite (finite, positive minors).
    #[inline]
    pub fn is_positive_definite(self) -> bool {
        self.xx.is_finite() && self.yy.is_finite() && self.xy.is_finite() && self.xx > 0.0 && self.det() > 0.0
    }

    /// The inverse, or `None` when the matrix is singular.
    #[inline]
    pub fn inverse(self) -> Option<Cov2> {
        let d = self.det();
        if d == 0.0 || !d.is_finite() {
            return None;
        }
        Some(Cov2::new(self.yy / d, -self.xy / d, self.xx / d))
    }

    /// `v^T C v`.
    #[inline]
    pub fn quad(self, v: [f64; 2]) -> f64 {
        self.xx * v[0] * v[0] + 2.0 * self.xy * v[0] * v[1] + self.yy * v[1] * v[1]
    }

    /// `C v`.
    #[inline]
    pub fn mul_vec(self, v: [f64; 2]) -> [f64; 2] {
        [self.xx * v[0] + self.xy * v[1], self.xy * v[0] + self.yy * v[1]]
    }

    /// Squared Mahalanobis distance `d^T C^-1 d` of the offset `d` (m); infinite for a
    /// singular covariance unless `d` is zero.
    #[inline]
    pub fn mahalanobis2(self, d: [f64; 2]) -> f64 {
        let det = self.det();
        if det.is_nan() || det <= 0.0 {
            return if d == [0.0, 0.0] { 0.0 } else { f64::INFINITY };
        }
        (self.yy * d[0] * d[0] - 2.0 * self.xy * d[0] * d[1] + self.xx * d[1] * d[1]) / det
    }

    /// Eigen-decomposition: variances along the principal axes and the major axis angle.
    #[inline]
    pub fn axes(self) -> Axes {
        let mid = 0.5 * (self.xx + self.yy);
        let half_diff = 0.5 * (self.xx - self.yy);
        let r = (half_diff * half_diff + self.xy * self.xy).sqrt();
        Axes {
            var_major: mid + r,
            var_minor: (mid - r).max(0.0),
            angle_rad: 0.5 * (2.0 * self.xy).atan2(self.xx - self.yy),
        }
    }

    /// The lower Cholesky factor `L` (`C = L L^T`) as `(l11, l21, l22)`, or `None`
    /// when the matrix is not positive definite.
    #[inline]
    pub fn cholesky(self) -> Option<(f64, f64, f64)> {
        if !self.is_positive_definite() {
            return None;
        }
        let l11 = self.xx.sqrt();
        let l21 = self.xy / l11;
        let l22 = (self.yy - l21 * l21).sqrt();
        Some((l11, l21, l22))
    }

    /// Bivariate Gaussian negative log-likelihood in nats (including `log 2 pi`) of
    /// the offset `d` from the mean.
    #[inline]
    pub fn nll(self, d: [f64; 2]) -> f64 {
        (2.0 * PI).ln() + 0.5 * self.det().ln() + 0.5 * self.mahalanobis2(d)
    }

    /// Closed polyline of the `k_sigma` ellipse around `center`, `n` distinct points
    /// (the first point is repeated at the end).
    pub fn ellipse_polyline(self, center: [f64; 2], k_sigma: f64, n: usize) -> Vec<[f64; 2]> {
        let axes = self.axes();
        let (a, b) = (k_sigma * axes.var_major.sqrt(), k_sigma * axes.var_minor.sqrt());
        let (s, c) = axes.angle_rad.sin_cos();
        (0..=n)
            .map(|i| {
                let t = 2.0 * PI * (i % n.max(1)) as f64 / n.max(1) as f64;
                let (ex, ey) = (a * t.cos(), b * t.sin());
                [center[0] + c * ex - s * ey, center[1] + s * ex + c * ey]
            })
            .collect()
    }
}

/// Mixture moments of a uniformly weighted set of Gaussian outputs (SPEC 4).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MixtureMoments {
    /// `mu* = mean_i mu_i` (m).
    pub mean: [f64; 2],
    /// `A = mean_i Sigma_i` (m^2).
    pub aleatoric: Cov2,
    /// `E = mean_i (mu_i - mu*)(mu_i - mu*)^T`, divided by M (m^2).
    pub epistemic: Cov2,
    /// `Sigma* = A + E` (m^2).
    pub predictive: Cov2,
}

/// Moments of the uniform mixture of `N(means[i], covs[i])`. Panics on empty or
/// mismatched input, which only a programming error can give.
pub fn mixture_moments(means: &[[f64; 2]], covs: &[Cov2]) -> MixtureMoments {
    assert!(!means.is_empty() && means.len() == covs.len(), "mixture needs matching, non-empty members");
    let m = means.len() as f64;
    let mean = [means.iter().map(|p| p[0]).sum::<f64>() / m, means.iter().map(|p| p[1]).sum::<f64>() / m];
    let aleatoric = covs.iter().fold(Cov2::ZERO, |acc, c| acc + *c).scale(1.0 / m);
    let epistemic = means
        .iter()
        .fold(Cov2::ZERO, |acc, p| {
            let (dx, dy) = (p[0] - mean[0], p[1] - mean[1]);
            acc + Cov2::new(dx * dx, dx * dy, dy * dy)
        })
        .scale(1.0 / m);
    MixtureMoments { mean, aleatoric, epistemic, predictive: aleatoric + epistemic }
}

/// The covariance about `center` of a weighted mixture of Gaussians `(w, mu, Sigma)`:
/// `sum w (Sigma + (mu - center)(mu - center)^T)` (about the mixture's own mean, its
/// covariance).
pub fn spread_about(parts: impl IntoIterator<Item = (f64, [f64; 2], Cov2)>, center: [f64; 2]) -> Cov2 {
    parts.into_iter().fold(Cov2::ZERO, |acc, (w, mu, c)| {
        let (dx, dy) = (mu[0] - center[0], mu[1] - center[1]);
        acc + (c + Cov2::new(dx * dx, dx * dy, dy * dy)).scale(w)
    })
}

/// Support function `h(u) = sqrt(u^T S u) + sqrt(u^T P u)` of the Minkowski sum of
/// the 1-sigma ellipses of `sensing` and `predictive`, for a unit vector `u`.
pub fn minkowski_support(sensing: Cov2, predictive: Cov2, u: [f64; 2]) -> f64 {
    sensing.quad(u).max(0.0).sqrt() + predictive.quad(u).max(0.0).sqrt()
}

/// The boundary point of the Minkowski sum with outer unit normal `u`:
/// `S u / sqrt(u^T S u) + P u / sqrt(u^T P u)` (offset from the centre, m).
pub fn minkowski_boundary_point(sensing: Cov2, predictive: Cov2, u: [f64; 2]) -> [f64; 2] {
    let part = |c: Cov2| {
        let q = c.quad(u);
        if q > 0.0 {
            let cu = c.mul_vec(u);
            let s = q.sqrt();
            [cu[0] / s, cu[1] / s]
        } else {
            [0.0, 0.0]
        }
    };
    let (a, b) = (part(sensing), part(predictive));
    [a[0] + b[0], a[1] + b[1]]
}

/// A polyline as dashes: every other one of its segments, each as its two ends (a
/// dashed outline, for a ring drawn on top of another of nearly its size).
pub fn dashes(points: &[[f64; 2]]) -> Vec<[[f64; 2]; 2]> {
    points.windows(2).step_by(2).map(|p| [p[0], p[1]]).collect()
}

/// Closed polyline of the exact Minkowski boundary around `center`, from `n` equally
/// spaced normal directions (the first point repeated at the end).
pub fn minkowski_boundary(sensing: Cov2, predictive: Cov2, center: [f64; 2], n: usize) -> Vec<[f64; 2]> {
    let n = n.max(3);
    (0..=n)
        .map(|i| {
            let t = 2.0 * PI * (i % n) as f64 / n as f64;
            let p = minkowski_boundary_point(sensing, predictive, [t.cos(), t.sin()]);
            [center[0] + p[0], center[1] + p[1]]
        })
        .collect()
}

/// Whether the offset `d` (m) from the centre lies in the exact Minkowski sum of the
/// 1-sigma ellipses of `sensing` and `predictive`.
///
/// `d` is in the sum exactly when some `x` in the sensing ellipse has `d - x` in the
/// predictive ellipse, i.e. when `min_{x^T S^-1 x <= 1} (d - x)^T P^-1 (d - x) <= 1`.
/// With `S = L L^T` and `x = L y` this is a trust-region problem over the unit disc,
/// solved exactly through its secular equation (bisection on the multiplier).
pub fn minkowski_contains(sensing: Cov2, predictive: Cov2, d: [f64; 2]) -> bool {
    let Some(p_inv) = predictive.inverse().filter(|_| predictive.is_positive_definite()) else {
        // No predictive spread: the set is the sensing ellipse itself.
        return sensing.mahalanobis2(d) <= 1.0;
    };
    let Some((l11, l21, l22)) = sensing.cholesky() else {
        return predictive.mahalanobis2(d) <= 1.0;
    };
    // y-space: A' = L^T P^-1 L, d' = L^-1 d.
    let dy = [d[0] / l11, (d[1] - l21 * d[0] / l11) / l22];
    if dy[0] * dy[0] + dy[1] * dy[1] <= 1.0 {
        return true;
    }
    // L^T P^-1 L for L = [[l11, 0], [l21, l22]].
    let (pa, pb, pc) = (p_inv.xx, p_inv.xy, p_inv.yy);
    let a = Cov2::new(
        l11 * l11 * pa + 2.0 * l11 * l21 * pb + l21 * l21 * pc,
        l11 * l22 * pb + l21 * l22 * pc,
        l22 * l22 * pc,
    );
    let axes = a.axes();
    let (s, c) = axes.angle_rad.sin_cos();
    let eig = [axes.var_major, axes.var_minor.max(1e-300)];
    let coef = [c * dy[0] + s * dy[1], -s * dy[0] + c * dy[1]];
    // |y(lambda)|^2 with y_i = a_i c_i / (a_i + lambda), decreasing in lambda >= 0.
    let norm2 = |lam: f64| (0..2).map(|i| (eig[i] * coef[i] / (eig[i] + lam)).powi(2)).sum::<f64>();
    let value = |lam: f64| (0..2).map(|i| eig[i] * (lam * coef[i] / (eig[i] + lam)).powi(2)).sum::<f64>();
    let mut hi = 1.0;
    while norm2(hi) > 1.0 && hi < 1e300 {
        hi *= 2.0;
    }
    let mut lo = 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if norm2(mid) > 1.0 {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-15 * hi {
            break;
        }
    }
    value(0.5 * (lo + hi)) <= 1.0
}

/// The tight outer ellipse of the Minkowski sum, `(1 + 1/c) S + (1 + c) P` with
/// `c = sqrt(tr S / tr P)`; `S + P`-free limits when one of them vanishes.
pub fn outer_ellipse(sensing: Cov2, predictive: Cov2) -> Cov2 {
    let (ts, tp) = (sensing.trace(), predictive.trace());
    if ts.is_nan() || ts <= 0.0 {
        return predictive;
    }
    if tp.is_nan() || tp <= 0.0 {
        return sensing;
    }
    let c = (ts / tp).sqrt();
    sensing.scale(1.0 + 1.0 / c) + predictive.scale(1.0 + c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn axes_of_rotated_ellipse() {
        let (a, b, t): (f64, f64, f64) = (4.0, 1.0, 0.3);
        let (s, c) = t.sin_cos();
        let cov = Cov2::new(a * c * c + b * s * s, (a - b) * s * c, a * s * s + b * c * c);
        let ax = cov.axes();
        assert_relative_eq!(ax.var_major, 4.0, epsilon = 1e-12);
        assert_relative_eq!(ax.var_minor, 1.0, epsilon = 1e-12);
        assert_relative_eq!(ax.angle_rad, 0.3, epsilon = 1e-12);
        for p in cov.ellipse_polyline([1.0, 2.0], 1.0, 32) {
            assert_relative_eq!(cov.mahalanobis2([p[0] - 1.0, p[1] - 2.0]), 1.0, epsilon = 1e-9);
        }
    }

    #[test]
    fn two_circles_sum_to_circle_of_summed_radius() {
        let (s, p) = (Cov2::isotropic(0.2), Cov2::isotropic(0.5));
        for q in minkowski_boundary(s, p, [0.0, 0.0], 64) {
            assert_relative_eq!((q[0] * q[0] + q[1] * q[1]).sqrt(), 0.7, epsilon = 1e-12);
        }
        assert!(minkowski_contains(s, p, [0.0, 0.699]));
        assert!(!minkowski_contains(s, p, [0.0, 0.701]));
        assert_relative_eq!(outer_ellipse(s, p).xx, 0.49, epsilon = 1e-12);
    }

    #[test]
    fn membership_agrees_with_boundary_and_outer_ellipse_contains_set() {
        let s = Cov2::new(0.09, 0.02, 0.03);
        let p = Cov2::new(0.2, -0.15, 0.4);
        let outer = outer_ellipse(s, p);
        for q in minkowski_boundary(s, p, [0.0, 0.0], 360) {
            assert!(minkowski_contains(s, p, [q[0] * 0.999, q[1] * 0.999]));
            assert!(!minkowski_contains(s, p, [q[0] * 1.001, q[1] * 1.001]));
            assert!(outer.mahalanobis2(q) <= 1.0 + 1e-9);
        }
    }

    #[test]
    fn mixture_of_one_member_has_no_epistemic() {
        let m = mixture_moments(&[[1.0, 2.0]], &[Cov2::isotropic(0.3)]);
        assert_eq!(m.epistemic, Cov2::ZERO);
        assert_eq!(m.predictive, Cov2::isotropic(0.3));
    }
}
