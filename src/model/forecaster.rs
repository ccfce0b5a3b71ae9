//! Networks as forecasters (SPEC 4): a deep ensemble (the members' outputs) or MC
//! dropout (B passes of one network with fresh variational masks), combined by the
//! mixture moments into mean, aleatoric, epistemic, predictive and sensing covariances.

use super::features::Example;
use super::network::{decode, forward, DropoutMasks, NetConfig, Params, SENSING_SCALE_M2};
use crate::data::{OBS_LEN, PRED_LEN};
use crate::filter::DT_S;
use crate::forecast::{Forecast, Forecaster, Observation, StepForecast};
use crate::uncertainty::{mixture_moments, Cov2};
use candle_core::{Device, Result, Tensor};
use rand::SeedableRng;

/// How the network's uncertainty over its own weights is sampled.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Method {
    /// `M` independently trained members (M is the parameters' leading dimension).
    Ensemble,
    /// One network with dropout `p`, kept on for `passes` passes at inference.
    Dropout { p: f64, passes: usize },
}

/// The constant-velocity offsets per unit speed, `(k dt, 0)`, shape `[P, 1, 1, 2]`.
pub fn cv_offsets(device: &Device) -> Result<Tensor> {
    let v: Vec<f32> = (1..=PRED_LEN).flat_map(|k| [(k as f64 * DT_S) as f32, 0.0]).collect();
    Tensor::from_vec(v, (PRED_LEN, 1, 1, 2), device)
}

/// Stacks examples into `[T_obs, M, B, 7]` inputs and `[M, B, 1]` speeds. `per_member`
/// holds one example list per member (all of the same length).
pub fn input_tensors(per_member: &[&[Example]], device: &Device) -> Result<(Tensor, Tensor)> {
    let m = per_member.len();
    let b = per_member.first().map_or(0, |e| e.len());
    let mut obs = Vec::with_capacity(OBS_LEN * m * b * 7);
    for t in 0..OBS_LEN {
        for member in per_member {
            for e in member.iter() {
                obs.extend_from_slice(&e.feats[t]);
            }
        }
    }
    let speed: Vec<f32> = per_member.iter().flat_map(|mem| mem.iter().map(|e| e.speed)).collect();
    Ok((Tensor::from_vec(obs, (OBS_LEN, m, b, 7), device)?, Tensor::from_vec(speed, (m, b, 1), device)?))
}

/// A trained network that forecasts.
pub struct NetworkForecaster {
    pub params: Params,
    pub method: Method,
    pub name: String,
    /// Seed of the MC-dropout masks (each batch of forecasts restarts from it).
    pub mask_seed: u64,
}

/// Per-sample outputs in the world frame: `[sample][step] -> (mean, predictive, sensing)`.
type SampleOutputs = Vec<Vec<([f64; 2], Cov2, Cov2)>>;

impl NetworkForecaster {
    fn samples(&self, examples: &[Example]) -> Result<Vec<SampleOutputs>> {
        let dev = Device::Cpu;
        let b = examples.len();
        let (members, masks, reps) = match self.method {
            Method::Ensemble => (self.params.config.members, None, 1),
            Method::Dropout { p, passes } => {
                let mut rng = rand::rngs::StdRng::seed_from_u64(self.mask_seed);
                let cfg = NetConfig { members: 1, ..self.params.config };
                (1, Some(DropoutMasks::draw(&cfg, b * passes, p, &mut rng, &dev)?), passes)
            }
        };
        // Dropout passes are laid out along the batch: pass-major.
        let repeated: Vec<Example> = (0..reps).flat_map(|_| examples.iter().cloned()).collect();
        let per_member: Vec<&[Example]> = (0..members).map(|_| repeated.as_slice()).collect();
        let (obs, speed) = input_tensors(&per_member, &dev)?;
        let raw = forward(&self.params, &obs, PRED_LEN, masks.as_ref())?;
        let out = decode(&raw, &speed, &cv_offsets(&dev)?)?;
        let to4 = |t: &Tensor| -> Result<Vec<Vec<Vec<Vec<f32>>>>> {
            let (p, m, bb, k) = t.dims4()?;
            let flat: Vec<f32> = t.flatten_all()?.to_vec1()?;
            Ok((0..p)
                .map(|i| {
                    (0..m)
                        .map(|j| (0..bb).map(|l| flat[((i * m + j) * bb + l) * k..][..k].to_vec()).collect())
                        .collect()
                })
                .collect())
        };
        let (mean, lsx, lsy, rho, sens) =
            (to4(&out.mean)?, to4(&out.log_sx)?, to4(&out.log_sy)?, to4(&out.rho)?, to4(&out.sensing)?);
        let n_samples = members * reps;
        let mut result: Vec<SampleOutputs> = vec![vec![Vec::with_capacity(PRED_LEN); n_samples]; b];
        for (w, (ex, window_samples)) in examples.iter().zip(result.iter_mut()).enumerate() {
            for (s, sample) in window_samples.iter_mut().enumerate() {
                let (m, col) = match self.method {
                    Method::Ensemble => (s, w),
                    Method::Dropout { .. } => (0, s * b + w),
                };
                for k in 0..PRED_LEN {
                    let mu = mean[k][m][col].clone();
                    let (sx, sy, r) =
                        ((lsx[k][m][col][0] as f64).exp(), (lsy[k][m][col][0] as f64).exp(), rho[k][m][col][0] as f64);
                    let pred = Cov2::new(sx * sx, r * sx * sy, sy * sy);
                    let se = &sens[k][m][col];
                    let sensing = Cov2::new(se[0] as f64, se[1] as f64, se[2] as f64).scale(SENSING_SCALE_M2);
                    sample.push((
                        ex.to_world([mu[0] as f64, mu[1] as f64]),
                        ex.cov_to_world(pred),
                        ex.cov_to_world(sensing),
                    ));
                }
            }
        }
        Ok(result)
    }

    /// Forecasts from examples; `Err` only on a tensor failure.
    pub fn forecast_examples(&self, examples: &[Example]) -> Result<Vec<Forecast>> {
        Ok(self.samples(examples)?.into_iter().map(combine).collect())
    }
}

/// Mixture moments of the samples of one window, step by step.
pub fn combine(samples: SampleOutputs) -> Forecast {
    let steps = (0..PRED_LEN)
        .map(|k| {
            let means: Vec<[f64; 2]> = samples.iter().map(|s| s[k].0).collect();
            let covs: Vec<Cov2> = samples.iter().map(|s| s[k].1).collect();
            let mm = mixture_moments(&means, &covs);
            let n = samples.len() as f64;
            let sensing = samples.iter().fold(Cov2::ZERO, |acc, s| acc + s[k].2).scale(1.0 / n);
            StepForecast {
                mean: mm.mean,
                aleatoric: mm.aleatoric,
                epistemic: mm.epistemic,
                predictive: mm.predictive,
                sensing,
            }
        })
        .collect();
    Forecast { steps, has_uncertainty: true }
}

impl Forecaster for NetworkForecaster {
    fn name(&self) -> &str {
        &self.name
    }

    fn forecast(&self, obs: &Observation) -> Forecast {
        self.forecast_batch(std::slice::from_ref(obs)).remove(0)
    }

    fn forecast_batch(&self, obs: &[Observation]) -> Vec<Forecast> {
        let examples: Vec<Example> = obs.iter().map(Example::from_observation).collect();
        // Tensor ops on shapes we built cannot fail short of running out of memory.
        self.forecast_examples(&examples).expect("network forward pass on well-formed tensors")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uncertainty::Cov2;

    fn example(v: [f64; 2]) -> Example {
        let positions: Vec<[f64; 2]> = (0..8).map(|k| [v[0] * 0.4 * k as f64, v[1] * 0.4 * k as f64]).collect();
        Example::new(&positions, &[Cov2::isotropic(0.1); 8], v, positions[7])
    }

    #[test]
    fn untrained_networks_forecast_constant_velocity() {
        let params = Params::init(NetConfig { members: 3, ..Default::default() }, &[1, 2, 3], &Device::Cpu).unwrap();
        let f = NetworkForecaster { params, method: Method::Ensemble, name: "ensemble".into(), mask_seed: 0 };
        let ex = example([1.0, 0.5]);
        let out = f.forecast_examples(std::slice::from_ref(&ex)).unwrap().remove(0);
        for (k, s) in out.steps.iter().enumerate() {
            let t = 0.4 * (k + 1) as f64;
            assert!(
                (s.mean[0] - (ex.origin[0] + t)).abs() < 1e-5 && (s.mean[1] - (ex.origin[1] + 0.5 * t)).abs() < 1e-5
            );
            // Identical heads: no epistemic spread, predictive sigma 0.5 m, sensing 0.3 m.
            assert!(s.epistemic.trace() < 1e-10);
            assert!((s.predictive.xx - 0.25).abs() < 1e-5 && (s.sensing.yy - 0.09).abs() < 1e-5);
        }
    }

    #[test]
    fn dropout_with_p_zero_has_no_epistemic_variance() {
        let mut params = Params::init(NetConfig::default(), &[5], &Device::Cpu).unwrap();
        // Give the head weights so that the output depends on the hidden state.
        let w = params.vars["head.w"].as_tensor().ones_like().unwrap().affine(0.05, 0.0).unwrap();
        params.vars.get_mut("head.w").unwrap().set(&w).unwrap();
        let ex = [example([1.0, 0.0]), example([0.3, -0.8])];
        let f0 = NetworkForecaster {
            params,
            method: Method::Dropout { p: 0.0, passes: 8 },
            name: "dropout".into(),
            mask_seed: 1,
        };
        for fc in f0.forecast_examples(&ex).unwrap() {
            for s in &fc.steps {
                assert!(s.epistemic.trace() < 1e-10, "{:?}", s.epistemic);
            }
        }
        let f5 = NetworkForecaster { method: Method::Dropout { p: 0.5, passes: 8 }, ..f0 };
        let spread: f64 = f5.forecast_examples(&ex).unwrap().iter().map(|fc| fc.steps[11].epistemic.trace()).sum();
        assert!(spread > 1e-6, "dropout p = 0.5 should spread the passes: {spread}");
    }

    #[test]
    fn batched_members_equal_members_run_alone() {
        let dev = Device::Cpu;
        let cfg3 = NetConfig { members: 3, ..Default::default() };
        let all = Params::init(cfg3, &[10, 11, 12], &dev).unwrap();
        let ex = vec![example([1.0, 0.2]), example([-0.4, 0.9])];
        let (obs, _) = input_tensors(&[&ex, &ex, &ex], &dev).unwrap();
        let together = forward(&all, &obs, PRED_LEN, None).unwrap();
        for m in 0..3 {
            let one = Params::init(NetConfig { members: 1, ..Default::default() }, &[10 + m as u64], &dev).unwrap();
            let (obs1, _) = input_tensors(&[&ex], &dev).unwrap();
            let alone: Vec<f32> =
                forward(&one, &obs1, PRED_LEN, None).unwrap().flatten_all().unwrap().to_vec1().unwrap();
            let part: Vec<f32> = together.narrow(1, m, 1).unwrap().flatten_all().unwrap().to_vec1().unwrap();
            assert_eq!(alone, part, "member {m}");
        }
    }
}
