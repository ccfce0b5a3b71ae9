//! The training loss: beta-NLL of the bivariate Gaussian plus the MSE of the sensing
//! covariance against the Kalman filter's, with its gradient with respect to the
//! head's outputs written out by hand.
//!
//! For a 2x2 covariance the beta-NLL weight is `stop(det(Sigma)^(beta/2))`, the
//! geometric mean of the two variances to the power beta (Seitzer et al. weight each
//! variance by `sigma^(2 beta)`; for a full covariance the determinant is the
//! rotation-invariant analogue). `stop` is a stop-gradient: the weight scales the
//! gradient of the NLL and contributes none of its own. `beta = 0` is the plain NLL.
//!
//! A network of several modes ([`mixture_loss_and_gradient`]) is trained on the
//! path-level mixture NLL `-log sum_k w_k prod_t N(y_t; mu_kt, Sigma_kt)` (a
//! log-sum-exp over the modes), per window; the beta weight scales each mode's own
//! gradient at each step (behind a stop-gradient, as above), so that the gradient of
//! mode `k` at step `t` is `r_k stop(det(Sigma_kt)^(beta/2)) d nll_kt`, `r_k` the mode's
//! responsibility for the path, and the logits' gradient is `w_k - r_k`.
//!
//! Under a winner-takes-all warm start (`wta`) the responsibilities are one-hot
//! instead: the mode whose mean path lies closest to the truth (the least sum of
//! squared displacements over the steps) takes the window's whole gradient, and the
//! logits learn to pick it (`w_k - [k = winner]`, the cross-entropy's gradient). The
//! sums still report the mixture NLL, so that epochs compare across the warm start.

use super::features::{Example, Targets};
use super::network::{decode_mode, decode_point, NetConfig, MODE_FEATURES, OUT_FEATURES};
use crate::data::PRED_LEN;

/// The loss's sums over one job's points: the beta-weighted NLL and the squared
/// sensing errors.
#[derive(Clone, Copy, Default, Debug)]
pub struct LossSums {
    pub weighted_nll: f64,
    pub sensing_sq: f64,
    /// The distances of a mixture's mean from the truth (with `MixtureTerms::mean_weight`
    /// only).
    pub mean_dist: f64,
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
    let (mut sums, inv_n, inv_3n) = (LossSums::default(), 1.0 / points, 1.0 / (3.0 * points));
    for k in 0..PRED_LEN {
        for j in 0..b {
            let r = &raw[(k * b + j) * OUT_FEATURES..][..OUT_FEATURES];
            let d = &mut d_raw[(k * b + j) * OUT_FEATURES..][..OUT_FEATURES];
            let s = ex[j].speed;
            let (target, sens) = (targets[j].future[k], targets[j].sensing[k]);
            let out = decode_point(r, s, k);
            // The Gaussian NLL of the offsets (mean = (cv + r0, r1) s).
            let g = PointNll::new(&r[..MODE_FEATURES], out.mean, out.rho, target);
            let weight = if beta == 0.0 { 1.0 } else { (beta * g.half_log_det).exp() };
            sums.weighted_nll += (weight * g.nll) as f64;
            let gw = weight * inv_n;
            g.write_gradient(gw, s, &mut d[..MODE_FEATURES]);
            let sens_d = &mut d[MODE_FEATURES..];
            sums.sensing_sq +=
                sensing_gradient(&r[MODE_FEATURES..], out.sensing, sens, [sensing_weight, inv_3n], sens_d);
        }
    }
    sums
}

/// The bivariate Gaussian NLL of one point and its derivatives with respect to the
/// mean (before the mean's own scale), `log sigma_x`, `log sigma_y` and `rho`.
#[derive(Clone, Copy)]
struct PointNll {
    nll: f32,
    half_log_det: f32,
    /// `d nll / d (y - mean)`.
    gdx: f32,
    gdy: f32,
    g_log_sx: f32,
    g_log_sy: f32,
    d_rho: f32,
    rho: f32,
}

impl PointNll {
    /// `raw` a mode's 5 outputs, `mean` and `rho` as decoded from them.
    fn new(raw: &[f32], mean: [f32; 2], rho: f32, target: [f32; 2]) -> Self {
        let ln_2pi = (2.0 * std::f32::consts::PI).ln();
        let (dx, dy) = (target[0] - mean[0], target[1] - mean[1]);
        let (sx, sy) = (raw[2].exp(), raw[3].exp());
        let (z1, z2) = (dx / sx, dy / sy);
        let raw_omr = 1.0 - rho * rho;
        let omr = raw_omr.clamp(1e-6, 1.0);
        let q = z1 * z1 + z2 * z2 - 2.0 * rho * z1 * z2;
        let half_log_det = raw[2] + raw[3] + 0.5 * omr.ln();
        // d nll / d rho, the clamp's gradient zero where it holds.
        let inside = raw_omr > 1e-6 && raw_omr < 1.0;
        let d_rho = if inside { -rho / omr - z1 * z2 / omr + q * rho / (omr * omr) } else { -z1 * z2 / omr };
        PointNll {
            nll: half_log_det + 0.5 * q / omr + ln_2pi,
            half_log_det,
            gdx: (z1 - rho * z2) / (omr * sx),
            gdy: (z2 - rho * z1) / (omr * sy),
            g_log_sx: 1.0 - z1 * (z1 - rho * z2) / omr,
            g_log_sy: 1.0 - z2 * (z2 - rho * z1) / omr,
            d_rho,
            rho,
        }
    }

    /// Writes `gw` times the NLL's gradient of a mode's 5 raw outputs into `d`, the
    /// mean's correction scaled by `scale`.
    fn write_gradient(&self, gw: f32, scale: f32, d: &mut [f32]) {
        d[0] = -gw * self.gdx * scale;
        d[1] = -gw * self.gdy * scale;
        d[2] = gw * self.g_log_sx;
        d[3] = gw * self.g_log_sy;
        d[4] = gw * self.d_rho * (1.0 - self.rho * self.rho);
    }
}

/// The squared error of the sensing covariance `pred` (decoded from the Cholesky
/// outputs `raw`) against `target`, and its gradient times the sensing weight over the
/// entries counted (`[weight, 1 / entries]`) into `d`.
fn sensing_gradient(raw: &[f32], pred: [f32; 3], target: [f32; 3], [weight, inv]: [f32; 2], d: &mut [f32]) -> f64 {
    let (l11, l21, l22) = (raw[0].exp(), raw[1], raw[2].exp());
    let e = [pred[0] - target[0], pred[1] - target[1], pred[2] - target[2]];
    let ge = e.map(|x| 2.0 * weight * x * inv);
    d[0] = ge[0] * 2.0 * l11 * l11 + ge[1] * l11 * l21;
    d[1] = ge[1] * l11 + ge[2] * 2.0 * l21;
    d[2] = ge[2] * 2.0 * l22 * l22;
    (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) as f64
}

/// The outputs of a network of several modes over one job's rows: the head's `[P B,
/// 5 K + 3]` (row `k B + b`) and the mode logits `[B, K]`.
pub struct MixtureOutputs<'a> {
    pub raw: &'a [f32],
    pub logits: &'a [f32],
    pub config: &'a NetConfig,
}

/// How a network of several modes is trained beside its mixture NLL.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MixtureTerms {
    /// Winner-takes-all responsibilities instead of the posterior ones.
    pub wta: bool,
    /// The weight of the distance of the mixture's mean `m_t = sum_k w_k mu_kt` from the
    /// truth (m per point, as the NLL's points count: the ADE's own error), so that the
    /// moment mean is trained for the ADE and not only as the weighted average of the
    /// modes; 0 leaves it out.
    pub mean_weight: f32,
}

/// The loss of a network of several modes (the module's mixture NLL per window, plus
/// the sensing term as [`loss_and_gradient`]'s, plus `terms.mean_weight` times the
/// distance of the mixture's mean from the truth) and its gradients into `d_raw` and
/// `d_logits`, for points that count `1 / points` each. The sums' `weighted_nll` is
/// the mixture NLL of the paths.
#[allow(clippy::too_many_arguments)]
pub fn mixture_loss_and_gradient(
    out: &MixtureOutputs,
    ex: &[&Example],
    targets: &[&Targets],
    beta: f32,
    sensing_weight: f32,
    points: f32,
    terms: MixtureTerms,
    d_raw: &mut [f32],
    d_logits: &mut [f32],
) -> LossSums {
    let wta = terms.wta;
    let (b, modes, f) = (ex.len(), out.config.modes, out.config.out_features());
    let sens_at = MODE_FEATURES * modes;
    let (mut sums, inv_n, inv_3n) = (LossSums::default(), 1.0 / points, 1.0 / (3.0 * points));
    // One window's points, each decoded once: mode m's step k at `m PRED_LEN + k`; and
    // the sensing covariance per step.
    let mut grid: Vec<PointNll> = Vec::with_capacity(modes * PRED_LEN);
    let mut means: Vec<[f32; 2]> = Vec::with_capacity(modes * PRED_LEN);
    let mut sensing = [[0.0f32; 3]; PRED_LEN];
    // Per mode, the squared displacements of its mean path (for the winner-takes-all).
    let mut sq_dist = vec![0.0f64; modes];
    for j in 0..b {
        let s = ex[j].speed;
        let scale = |m: usize| out.config.correction_scale(s, m);
        let row = |k: usize| &out.raw[(k * b + j) * f..][..f];
        grid.clear();
        means.clear();
        sq_dist.fill(0.0);
        for m in 0..modes {
            for (k, (sensing_k, target)) in sensing.iter_mut().zip(&targets[j].future).enumerate() {
                let r = row(k);
                let mode = &r[MODE_FEATURES * m..][..MODE_FEATURES];
                let o = decode_mode(mode, &r[sens_at..], s, scale(m), k);
                if m == 0 {
                    *sensing_k = o.sensing;
                }
                if wta {
                    sq_dist[m] += ((o.mean[0] - target[0]).powi(2) + (o.mean[1] - target[1]).powi(2)) as f64;
                }
                grid.push(PointNll::new(mode, o.mean, o.rho, *target));
                means.push(o.mean);
            }
        }
        // Each mode's path score `log w_k - sum_t nll_kt`, then the responsibilities.
        let w = super::network::mode_weights(&out.logits[j * modes..(j + 1) * modes]);
        let scores: Vec<f64> = (0..modes)
            .map(|m| {
                let path = &grid[m * PRED_LEN..(m + 1) * PRED_LEN];
                w[m].max(1e-300).ln() - path.iter().map(|p| p.nll as f64).sum::<f64>()
            })
            .collect();
        let top = scores.iter().fold(f64::NEG_INFINITY, |a, &v| a.max(v));
        let z: f64 = scores.iter().map(|v| (v - top).exp()).sum();
        sums.weighted_nll -= top + z.ln();
        let resp: Vec<f64> = if wta {
            let winner = (1..modes).fold(0, |best, m| if sq_dist[m] < sq_dist[best] { m } else { best });
            (0..modes).map(|m| if m == winner { 1.0 } else { 0.0 }).collect()
        } else {
            scores.iter().map(|v| (v - top).exp() / z).collect()
        };
        // The mean term's `d / d w_k` (sum over steps of `-lambda u_t . mu_kt`, `u_t` the
        // unit residual `(y_t - m_t) / |y_t - m_t|`), times `1 / points`, and the `u_t / 2`.
        let lambda = terms.mean_weight * inv_n;
        let mut d_w = vec![0.0f64; modes];
        let mut residual = [[0.0f32; 2]; PRED_LEN];
        if lambda > 0.0 {
            for (k, (e, target)) in residual.iter_mut().zip(&targets[j].future).enumerate() {
                let mut mean = [0.0f64; 2];
                for (m, wm) in w.iter().enumerate() {
                    let mu = means[m * PRED_LEN + k];
                    mean = [mean[0] + wm * mu[0] as f64, mean[1] + wm * mu[1] as f64];
                }
                *e = [target[0] - mean[0] as f32, target[1] - mean[1] as f32];
                let dist = (e[0] * e[0] + e[1] * e[1]).sqrt();
                sums.mean_dist += dist as f64;
                // The distance's gradient in `m_t` is `-e_t / |e_t|`: keep `e / |e|` (halved,
                // as the factor 2 below is the squared error's).
                let inv = 0.5 / dist.max(1e-4);
                *e = [e[0] * inv, e[1] * inv];
                for (m, dw) in d_w.iter_mut().enumerate() {
                    let mu = means[m * PRED_LEN + k];
                    *dw -= 2.0 * (lambda * (e[0] * mu[0] + e[1] * mu[1])) as f64;
                }
            }
        }
        // Through the softmax: `d / d logit_m = w_m (d_w_m - sum_k w_k d_w_k)`.
        let d_w_mean: f64 = w.iter().zip(&d_w).map(|(a, b)| a * b).sum();
        for (m, d) in d_logits[j * modes..(j + 1) * modes].iter_mut().enumerate() {
            *d = ((w[m] - resp[m]) as f32) * inv_n + (w[m] * (d_w[m] - d_w_mean)) as f32;
        }
        for k in 0..PRED_LEN {
            let d = &mut d_raw[(k * b + j) * f..][..f];
            for (m, r) in resp.iter().enumerate() {
                let g = grid[m * PRED_LEN + k];
                let weight = if beta == 0.0 { 1.0 } else { (beta * g.half_log_det).exp() };
                let gw = *r as f32 * weight * inv_n;
                let d_mode = &mut d[MODE_FEATURES * m..][..MODE_FEATURES];
                g.write_gradient(gw, scale(m), d_mode);
                if lambda > 0.0 {
                    // `d / d mu_mk = -lambda w_m u_k`, the mean's raw outputs scaled.
                    let c = 2.0 * lambda * w[m] as f32 * scale(m);
                    d_mode[0] -= c * residual[k][0];
                    d_mode[1] -= c * residual[k][1];
                }
            }
            let (r, target) = (row(k), targets[j].sensing[k]);
            sums.sensing_sq +=
                sensing_gradient(&r[sens_at..], sensing[k], target, [sensing_weight, inv_3n], &mut d[sens_at..]);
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

    /// A window of a network of two modes (speed 1 m/s): the config, the example, the head's
    /// raw outputs with mode 0's and mode 1's five at step k from `modes(k)`, and the
    /// targets with the truth at step k from `truth(k)`.
    fn two_modes(
        modes: impl Fn(usize) -> [[f32; 5]; 2],
        truth: impl Fn(usize) -> [f32; 2],
    ) -> (NetConfig, Example, Vec<f32>, Targets) {
        let config = NetConfig { modes: 2, speed_floor_mps: 0.5, ..Default::default() };
        let f = config.out_features();
        let positions: Vec<[f64; 2]> = (0..8).map(|k| [0.4 * k as f64, 0.0]).collect();
        let ex = Example::new(&positions, &[Cov2::isotropic(0.01); 8], [1.0, 0.0], positions[7]);
        let mut raw = vec![0.0f32; PRED_LEN * f];
        let mut t = Targets { future: [[0.0; 2]; PRED_LEN], sensing: [[1.0, 0.0, 1.0]; PRED_LEN] };
        for k in 0..PRED_LEN {
            let [m0, m1] = modes(k);
            let r = &mut raw[k * f..(k + 1) * f];
            r[..5].copy_from_slice(&m0);
            r[5..10].copy_from_slice(&m1);
            t.future[k] = truth(k);
        }
        (config, ex, raw, t)
    }

    /// Winner-takes-all: the mode whose mean path lies closest to the truth takes the
    /// whole gradient, as the mixture's would be were its responsibility 1 (the other
    /// mode's weight made negligible), and the logits get `w - onehot`.
    #[test]
    fn winner_takes_all_sends_the_gradient_to_the_closest_mode() {
        // Mode 0 on constant velocity, mode 1 bent left; the truth bends left a little more.
        let (config, ex, raw, t) = two_modes(
            |k| [[0.0, 0.0, -0.5, -0.7, 0.1], [-0.1, 0.1 * k as f32, -0.3, -0.2, -0.2]],
            |k| [0.4 * (k + 1) as f32 - 0.12, 0.11 * k as f32 + 0.05],
        );
        let f = config.out_features();
        let points = PRED_LEN as f32;
        let run = |logits: &[f32], wta: bool| {
            let out = MixtureOutputs { raw: &raw, logits, config: &config };
            let (mut d_raw, mut d_logits) = (vec![0.0f32; raw.len()], vec![0.0f32; 2]);
            let terms = MixtureTerms { wta, mean_weight: 0.0 };
            mixture_loss_and_gradient(&out, &[&ex], &[&t], 0.0, 0.0, points, terms, &mut d_raw, &mut d_logits);
            (d_raw, d_logits)
        };
        let logits = [0.4f32, -0.2];
        let (wta_raw, wta_logits) = run(&logits, true);
        let (mix_raw, _) = run(&[-40.0, 0.0], false);
        let (soft_raw, _) = run(&logits, false);
        for k in 0..PRED_LEN {
            for i in 0..5 {
                assert_eq!(wta_raw[k * f + i], 0.0, "mode 0 gets nothing at step {k}");
                let (got, want) = (wta_raw[k * f + 5 + i], mix_raw[k * f + 5 + i]);
                assert!((got - want).abs() < 1e-6 * (1.0 + want.abs()), "step {k} [{i}]: {got} vs {want}");
            }
        }
        assert!(soft_raw[..5].iter().any(|v| v.abs() > 1e-6), "the posterior gives mode 0 a share");
        let w = super::super::network::mode_weights(&logits);
        assert!((wta_logits[0] - w[0] as f32 / points).abs() < 1e-7);
        assert!((wta_logits[1] - (w[1] as f32 - 1.0) / points).abs() < 1e-7);
    }

    /// The mixture mean's term: its value is `|y - sum_k w_k mu_k|` summed over the steps,
    /// and the gradient of `(mixture NLL + lambda mean_dist) / points` with respect to the
    /// means' raw outputs and the logits is its central difference.
    #[test]
    fn the_mean_term_is_the_distance_of_the_mixture_mean_and_its_derivative() {
        let (config, ex, raw, t) = two_modes(
            |k| [[0.05, -0.02 * k as f32, 0.2, 0.1, 0.1], [-0.1, 0.1 * k as f32, 0.3, 0.2, -0.2]],
            |k| [0.4 * (k + 1) as f32 - 0.12, 0.05 * k as f32 + 0.05],
        );
        let f = config.out_features();
        let (points, lambda) = (PRED_LEN as f32, 0.7f32);
        let run = |raw: &[f32], logits: &[f32], mean_weight: f32| {
            let out = MixtureOutputs { raw, logits, config: &config };
            let (mut d_raw, mut d_logits) = (vec![0.0f32; raw.len()], vec![0.0f32; 2]);
            let terms = MixtureTerms { wta: false, mean_weight };
            let sums =
                mixture_loss_and_gradient(&out, &[&ex], &[&t], 0.0, 0.0, points, terms, &mut d_raw, &mut d_logits);
            (sums, d_raw, d_logits)
        };
        let logits = [0.3f32, -0.4];
        let (sums, d_raw, d_logits) = run(&raw, &logits, lambda);
        // The value, by hand from the decoded means.
        let w = super::super::network::mode_weights(&logits);
        let mut want = 0.0f64;
        for k in 0..PRED_LEN {
            let r = &raw[k * f..(k + 1) * f];
            let mean = |m: usize| {
                decode_mode(&r[5 * m..5 * m + 5], &r[10..], ex.speed, config.correction_scale(ex.speed, m), k).mean
            };
            let (a, b) = (mean(0), mean(1));
            let m = [w[0] * a[0] as f64 + w[1] * b[0] as f64, w[0] * a[1] as f64 + w[1] * b[1] as f64];
            want += ((t.future[k][0] as f64 - m[0]).powi(2) + (t.future[k][1] as f64 - m[1]).powi(2)).sqrt();
        }
        assert!((sums.mean_dist - want).abs() < 1e-5 * (1.0 + want), "{} vs {want}", sums.mean_dist);
        assert_eq!(run(&raw, &logits, 0.0).0.mean_dist, 0.0, "no mean term without its weight");
        let loss = |raw: &[f32], logits: &[f32]| {
            let s = run(raw, logits, lambda).0;
            (s.weighted_nll + lambda as f64 * s.mean_dist) / points as f64
        };
        let h = 1e-3f32;
        for k in [0, 5, PRED_LEN - 1] {
            for i in [0, 1, 5, 6] {
                let at = |delta: f32| {
                    let mut r = raw.clone();
                    r[k * f + i] += delta;
                    loss(&r, &logits)
                };
                let fd = (at(h) - at(-h)) / (2.0 * h as f64);
                let got = d_raw[k * f + i] as f64;
                assert!((fd - got).abs() < 2e-3 * (1.0 + fd.abs()), "step {k} [{i}]: {fd} vs {got}");
            }
        }
        for i in 0..2 {
            let at = |delta: f32| {
                let mut l = logits;
                l[i] += delta;
                loss(&raw, &l)
            };
            let fd = (at(h) - at(-h)) / (2.0 * h as f64);
            let got = d_logits[i] as f64;
            assert!((fd - got).abs() < 2e-3 * (1.0 + fd.abs()), "logit {i}: {fd} vs {got}");
        }
        // The term changes the gradient: without it the logits' differ.
        let (_, _, plain) = run(&raw, &logits, 0.0);
        assert!((plain[0] - d_logits[0]).abs() > 1e-4, "{} vs {}", plain[0], d_logits[0]);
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
