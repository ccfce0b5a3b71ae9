//! The training loss: beta-NLL of the bivariate Gaussian plus the MSE of the sensing
//! covariance against the Kalman filter's, with its gradient with respect to the
//! head's outputs written out by hand.
//!
//! For a 2x2 covariance the beta-NLL weight is `stop(det(Sigma)^(beta/2))`, the
//! geometric mean of the two variances to the power beta (Seitzer et al. weight each
//! variance by `sigma^(2 beta)`; for a full covariance the determinant is the
//! rotation-invariant analogue). `stop` is a stop-gradient: the weight scales the
//! gradient of the NLL and contributes none of its own. `beta = 0` is the plain NLL.

use super::features::{Example, Targets};
use super::network::{decode_point, OUT_FEATURES};
use crate::data::PRED_LEN;

/// The loss's sums over one job's points: the beta-weighted NLL and the squared
/// sensing errors.
#[derive(Clone, Copy, Default, Debug)]
pub struct LossSums {
    pub weighted_nll: f64,
    pub sensing_sq: f64,
}

/// The loss at the head's outputs `raw` (`[P B, 8]`, row `k B + b`) of the windows
/// `ex` and their `targets`, and its gradient into `d_raw`, for points that count
/// `1 / points` each in the mean: `mean(beta-NLL) + sensing_weight * mean((S_pred -
/// S_kf)^2)`, the covariance entries in units of 0.09 m^2. Returns the sums of the
/// job's points.
#[allow(clippy::too_many_arguments)]
pub fn loss_and_gradient(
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uncertainty::Cov2;

    const RAW: [[f32; 8]; 3] = [
        [0.1, -0.2, -0.5, 0.3, 0.4, 1.0, 0.0, 1.0],
        [1.0, 0.5, 0.2, -0.7, -1.2, 0.5, 0.1, 0.9],
        [-0.3, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0],
    ];

    /// Three windows (speed 1), each with `RAW[i]` as its raw outputs at every step:
    /// their targets, and the loss with its gradient.
    fn loss_of(raw: &[f32], beta: f32, sensing_weight: f32) -> (LossSums, Vec<f32>, Vec<(Example, Targets)>) {
        let positions: Vec<[f64; 2]> = (0..8).map(|k| [0.4 * k as f64, 0.0]).collect();
        let base = Example::new(&positions, &[Cov2::isotropic(0.01); 8], [1.0, 0.0], positions[7]);
        let data: Vec<(Example, Targets)> = (0..3)
            .map(|i| {
                let mut t = Targets { future: [[0.0; 2]; PRED_LEN], sensing: [[0.0; 3]; PRED_LEN] };
                for k in 0..PRED_LEN {
                    t.future[k] = [0.5 * k as f32 - 0.3 * i as f32, 0.1 + 0.07 * (i * k) as f32];
                    t.sensing[k] = [1.0, 0.1 * i as f32, 0.8];
                }
                (base.clone(), t)
            })
            .collect();
        let ex: Vec<&Example> = data.iter().map(|d| &d.0).collect();
        let tg: Vec<&Targets> = data.iter().map(|d| &d.1).collect();
        let mut d = vec![0.0f32; raw.len()];
        let sums = loss_and_gradient(raw, &ex, &tg, beta, sensing_weight, (3 * PRED_LEN) as f32, &mut d);
        (sums, d, data)
    }

    fn raw() -> Vec<f32> {
        (0..PRED_LEN).flat_map(|_| RAW.as_flattened().iter().copied()).collect()
    }

    #[test]
    fn beta_zero_is_the_closed_form_bivariate_nll() {
        let (sums, _, data) = loss_of(&raw(), 0.0, 0.0);
        let mut want = 0.0;
        for k in 0..PRED_LEN {
            for (r, (ex, t)) in RAW.iter().zip(&data) {
                let out = decode_point(r, ex.speed, k);
                let (sx, sy, rho) = ((r[2] as f64).exp(), (r[3] as f64).exp(), (r[4] as f64).tanh());
                let cov = Cov2::new(sx * sx, rho * sx * sy, sy * sy);
                want += cov.nll([(t.future[k][0] - out.mean[0]) as f64, (t.future[k][1] - out.mean[1]) as f64]);
            }
        }
        assert!((sums.weighted_nll - want).abs() < 1e-3, "{} vs {want}", sums.weighted_nll);
    }

    /// With beta > 0 the gradient is the NLL's gradient times the (constant) weight
    /// `det^(beta/2) = (sx sy sqrt(1 - rho^2))^beta`: no gradient flows through it.
    #[test]
    fn beta_weight_is_behind_a_stop_gradient() {
        let (_, g_beta, _) = loss_of(&raw(), 0.5, 0.0);
        let (_, g_nll, _) = loss_of(&raw(), 0.0, 0.0);
        for (i, r) in RAW.iter().enumerate() {
            let w = ((r[2] + r[3]).exp() * (1.0 - r[4].tanh().powi(2)).sqrt()).powf(0.5);
            for j in 0..5 {
                let (got, want) = (g_beta[i * 8 + j], w * g_nll[i * 8 + j]);
                assert!((got - want).abs() < 1e-5 * (1.0 + want.abs()), "[{i}][{j}] {got} vs {want}");
            }
        }
    }

    /// The sensing term's gradient by central differences of its mean.
    #[test]
    fn the_sensing_gradient_is_the_derivative_of_the_squared_error() {
        let (_, d, _) = loss_of(&raw(), 0.0, 1.0);
        for j in 5..8 {
            let at = |delta: f32| {
                let mut r = raw();
                r[j] += delta;
                loss_of(&r, 0.0, 1.0).0.sensing_sq / (9.0 * PRED_LEN as f64)
            };
            let fd = (at(1e-3) - at(-1e-3)) / 2e-3;
            assert!((fd - d[j] as f64).abs() < 1e-3 * (1.0 + fd.abs()), "entry {j}: {fd} vs {}", d[j]);
        }
    }
}
