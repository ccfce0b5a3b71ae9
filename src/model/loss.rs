//! The training loss of SPEC 3: beta-NLL of the bivariate Gaussian plus the MSE of the
//! sensing covariance against the Kalman filter's.
//!
//! For a 2x2 covariance the beta-NLL weight is `stop(det(Sigma)^(beta/2))`, the
//! geometric mean of the two variances to the power beta (Seitzer et al. weight each
//! variance by `sigma^(2 beta)`; for a full covariance the determinant is the
//! rotation-invariant analogue). `stop` is `Tensor::detach`: the weight scales the
//! gradient of the NLL and contributes none of its own. `beta = 0` is the plain NLL.

use super::network::HeadOutputs;
use candle_core::{Result, Tensor};

/// Per-point bivariate Gaussian NLL in nats (with `ln 2 pi`) of the offsets `target -
/// mean`, from `log sigma_x`, `log sigma_y` and `rho`; shape `[..., 1]`.
pub fn gaussian_nll(out: &HeadOutputs, target: &Tensor) -> Result<Tensor> {
    let d = target.sub(&out.mean)?;
    let last = d.rank() - 1;
    let z1 = d.narrow(last, 0, 1)?.div(&out.log_sx.exp()?)?;
    let z2 = d.narrow(last, 1, 1)?.div(&out.log_sy.exp()?)?;
    let one_m_r2 = out.rho.sqr()?.affine(-1.0, 1.0)?.clamp(1e-6, 1.0)?;
    let quad = z1.sqr()?.add(&z2.sqr()?)?.sub(&z1.mul(&z2)?.mul(&out.rho)?.affine(2.0, 0.0)?)?.div(&one_m_r2)?;
    let log_det_half = out.log_sx.add(&out.log_sy)?.add(&one_m_r2.log()?.affine(0.5, 0.0)?)?;
    log_det_half.add(&quad.affine(0.5, 0.0)?)?.affine(1.0, (2.0 * std::f64::consts::PI).ln())
}

/// The beta-NLL weight `stop(det(Sigma)^(beta/2))`, shape `[..., 1]`.
pub fn beta_weight(out: &HeadOutputs, beta: f64) -> Result<Tensor> {
    let one_m_r2 = out.rho.sqr()?.affine(-1.0, 1.0)?.clamp(1e-6, 1.0)?;
    let log_det_half = out.log_sx.add(&out.log_sy)?.add(&one_m_r2.log()?.affine(0.5, 0.0)?)?;
    Ok(log_det_half.affine(beta, 0.0)?.exp()?.detach())
}

/// The parts of the loss, averaged over all points.
pub struct LossParts {
    pub total: Tensor,
    pub beta_nll: Tensor,
    pub sensing_mse: Tensor,
    /// Per member: the beta-NLL and the sensing MSE, shape `[M]` each (no gradient
    /// needed; the same graph).
    pub member_beta_nll: Tensor,
    pub member_sensing_mse: Tensor,
}

/// Mean over every dimension but dimension 1 (the member) of a `[P, M, B, k]` tensor.
fn per_member(t: &Tensor) -> Result<Tensor> {
    t.mean_keepdim(3)?.mean_keepdim(2)?.mean_keepdim(0)?.flatten_all()
}

/// `mean(beta-NLL) + sensing_weight * mean((S_pred - S_kf)^2)`, the covariance
/// entries in units of 0.09 m^2.
pub fn loss(
    out: &HeadOutputs,
    target: &Tensor,
    sensing_target: &Tensor,
    beta: f64,
    sensing_weight: f64,
) -> Result<LossParts> {
    let nll = gaussian_nll(out, target)?;
    let weighted = if beta == 0.0 { nll } else { nll.mul(&beta_weight(out, beta)?)? };
    let beta_nll = weighted.mean_all()?;
    let sq = out.sensing.sub(sensing_target)?.sqr()?;
    let sensing_mse = sq.mean_all()?;
    let total = beta_nll.add(&sensing_mse.affine(sensing_weight, 0.0)?)?;
    let (member_beta_nll, member_sensing_mse) = if weighted.rank() == 4 {
        (per_member(&weighted)?.detach(), per_member(&sq)?.detach())
    } else {
        (beta_nll.detach().reshape(1)?, sensing_mse.detach().reshape(1)?)
    };
    Ok(LossParts { total, beta_nll, sensing_mse, member_beta_nll, member_sensing_mse })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uncertainty::Cov2;
    use candle_core::{Device, Var};

    fn outputs(raw: &Tensor) -> HeadOutputs {
        let n = |i| raw.narrow(1, i, 1).unwrap();
        HeadOutputs {
            mean: raw.narrow(1, 0, 2).unwrap(),
            log_sx: n(2),
            log_sy: n(3),
            rho: n(4).tanh().unwrap(),
            sensing: raw.narrow(1, 5, 3).unwrap(),
        }
    }

    const RAW: [[f32; 8]; 3] = [
        [0.1, -0.2, -0.5, 0.3, 0.4, 1.0, 0.0, 1.0],
        [1.0, 0.5, 0.2, -0.7, -1.2, 0.5, 0.1, 0.9],
        [-0.3, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0],
    ];
    const TARGET: [[f32; 2]; 3] = [[0.5, 0.1], [0.0, 1.5], [-1.0, 0.2]];

    #[test]
    fn beta_zero_is_the_closed_form_bivariate_nll() {
        let dev = Device::Cpu;
        let raw = Tensor::new(&RAW, &dev).unwrap();
        let target = Tensor::new(&TARGET, &dev).unwrap();
        let out = outputs(&raw);
        let nll: Vec<f32> = gaussian_nll(&out, &target).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        for (i, r) in RAW.iter().enumerate() {
            let (sx, sy, rho) = ((r[2] as f64).exp(), (r[3] as f64).exp(), (r[4] as f64).tanh());
            let cov = Cov2::new(sx * sx, rho * sx * sy, sy * sy);
            let d = [(TARGET[i][0] - r[0]) as f64, (TARGET[i][1] - r[1]) as f64];
            assert!((nll[i] as f64 - cov.nll(d)).abs() < 1e-5, "{} vs {}", nll[i], cov.nll(d));
        }
        let sens = Tensor::zeros((3, 3), candle_core::DType::F32, &dev).unwrap();
        let l = loss(&out, &target, &sens, 0.0, 0.0).unwrap();
        let mean: f32 = l.total.to_scalar().unwrap();
        assert!((mean - nll.iter().sum::<f32>() / 3.0).abs() < 1e-5);
    }

    /// With beta > 0 the gradient is the NLL's gradient times the (constant) weight:
    /// the stop-gradient sits on the weight, so no gradient flows through it.
    #[test]
    fn beta_weight_is_behind_a_stop_gradient() {
        let dev = Device::Cpu;
        let beta = 0.5;
        let grad_of = |weighted: bool| -> (Vec<Vec<f32>>, Vec<f32>) {
            let raw = Var::new(&RAW, &dev).unwrap();
            let target = Tensor::new(&TARGET, &dev).unwrap();
            let out = outputs(raw.as_tensor());
            let nll = gaussian_nll(&out, &target).unwrap();
            let w = beta_weight(&out, beta).unwrap();
            let l = if weighted { nll.mul(&w).unwrap().sum_all().unwrap() } else { nll.sum_all().unwrap() };
            let g = l.backward().unwrap();
            (g.get(raw.as_tensor()).unwrap().to_vec2().unwrap(), w.flatten_all().unwrap().to_vec1().unwrap())
        };
        let (g_beta, w) = grad_of(true);
        let (g_nll, _) = grad_of(false);
        for i in 0..3 {
            for j in 0..5 {
                let want = w[i] * g_nll[i][j];
                assert!(
                    (g_beta[i][j] - want).abs() < 1e-5 * (1.0 + want.abs()),
                    "[{i}][{j}] {} vs {want}",
                    g_beta[i][j]
                );
            }
        }
        // The weight is det^(beta/2) = (sx sy sqrt(1 - rho^2))^beta.
        let r = RAW[0];
        let det_half = (r[2] + r[3]).exp() * (1.0 - r[4].tanh().powi(2)).sqrt();
        assert!((w[0] - det_half.powf(beta as f32)).abs() < 1e-5);
    }
}
