//! Noise and sampling around the filter: simulated measurements, domain randomisation
//! of the R level, and trajectory samples from a filter run (CTS and FFBS).

use super::{sandwich, CvFilter, FilterRun, RLevel};
use crate::uncertainty::Cov2;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// Clean positions plus independent `N(0, sigma^2 I)` noise per sample (m).
pub fn simulate_measurements<R: Rng + ?Sized>(clean: &[[f64; 2]], sigma_m: f64, rng: &mut R) -> Vec<[f64; 2]> {
    clean
        .iter()
        .map(|p| {
            let (a, b): (f64, f64) = (StandardNormal.sample(rng), StandardNormal.sample(rng));
            [p[0] + sigma_m * a, p[1] + sigma_m * b]
        })
        .collect()
}

/// Clean positions plus AR(1) noise per axis (m): `e_0 ~ N(0, sigma^2)`,
/// `e_k = rho e_{k-1} + sqrt(1 - rho^2) sigma xi_k`, so every sample has standard
/// deviation `sigma` and consecutive samples correlation `rho` (a tracker's smoothed,
/// coloured error rather than white noise).
pub fn simulate_ar1_measurements<R: Rng + ?Sized>(
    clean: &[[f64; 2]],
    sigma_m: f64,
    rho: f64,
    rng: &mut R,
) -> Vec<[f64; 2]> {
    let innovation = (1.0 - rho * rho).max(0.0).sqrt();
    let mut e = [0.0f64; 2];
    clean
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let (a, b): (f64, f64) = (StandardNormal.sample(rng), StandardNormal.sample(rng));
            e = if k == 0 {
                [sigma_m * a, sigma_m * b]
            } else {
                [rho * e[0] + innovation * sigma_m * a, rho * e[1] + innovation * sigma_m * b]
            };
            [p[0] + e[0], p[1] + e[1]]
        })
        .collect()
}

/// How simulated measurements relate to the noise level the filter is told (SPEC 7:
/// real sensors do not give white noise at exactly the assumed level).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum MeasurementNoise {
    /// White Gaussian noise at the assumed level (the paper's simulation).
    Matched,
    /// No added noise: the tracks as annotated, filtered at the assumed level.
    Clean,
    /// White noise with `factor` times the assumed standard deviation.
    White { factor: f64 },
    /// AR(1) noise with `factor` times the assumed standard deviation and correlation
    /// `rho` between consecutive samples.
    Ar1 { factor: f64, rho: f64 },
}

impl MeasurementNoise {
    /// The measured positions of a clean track when the filter assumes `assumed_sigma_m`.
    pub fn measure<R: Rng + ?Sized>(self, clean: &[[f64; 2]], assumed_sigma_m: f64, rng: &mut R) -> Vec<[f64; 2]> {
        match self {
            MeasurementNoise::Matched => simulate_measurements(clean, assumed_sigma_m, rng),
            MeasurementNoise::Clean => clean.to_vec(),
            MeasurementNoise::White { factor } => simulate_measurements(clean, factor * assumed_sigma_m, rng),
            MeasurementNoise::Ar1 { factor, rho } => {
                simulate_ar1_measurements(clean, factor * assumed_sigma_m, rho, rng)
            }
        }
    }

    /// A short name for tables and model files.
    pub fn label(self) -> String {
        match self {
            MeasurementNoise::Matched => "matched".into(),
            MeasurementNoise::Clean => "clean".into(),
            MeasurementNoise::White { factor } => format!("white x{factor}"),
            MeasurementNoise::Ar1 { factor, rho } => format!("ar1 x{factor} rho {rho}"),
        }
    }

    /// Robust training noise (SPEC 7): per window, the paper's matched white noise
    /// (30 %), the clean track (20 %), white noise at 0.25 to 2 times the assumed
    /// level (log-uniform, 25 %), or AR(1) noise at 0.25 to 1.5 times it with
    /// correlation 0.5 to 0.95 (25 %).
    pub fn draw_robust<R: Rng + ?Sized>(rng: &mut R) -> Self {
        let u: f64 = rng.random();
        let log_uniform = |rng: &mut R, lo: f64, hi: f64| (lo.ln() + rng.random::<f64>() * (hi.ln() - lo.ln())).exp();
        if u < 0.30 {
            MeasurementNoise::Matched
        } else if u < 0.50 {
            MeasurementNoise::Clean
        } else if u < 0.75 {
            MeasurementNoise::White { factor: log_uniform(rng, 0.25, 2.0) }
        } else {
            let factor = log_uniform(rng, 0.25, 1.5);
            MeasurementNoise::Ar1 { factor, rho: rng.random_range(0.5..0.95) }
        }
    }

    /// The fixed conditions on which post-training tuning (shrink toward the filter)
    /// and offline recalibration are fitted: the paper's matched noise and three kinds
    /// of mismatch, so that neither is fitted to the simulation alone.
    pub const TUNING: [MeasurementNoise; 4] = [
        MeasurementNoise::Matched,
        MeasurementNoise::Clean,
        MeasurementNoise::White { factor: 0.5 },
        MeasurementNoise::Ar1 { factor: 0.7, rho: 0.8 },
    ];
}

/// Domain randomisation: an R level drawn uniformly from [2 %, 20 %].
pub fn draw_training_r_level<R: Rng + ?Sized>(rng: &mut R) -> RLevel {
    let p = rng.random_range(2.0..=20.0);
    RLevel::from_percent(p).expect("2..20 % is a valid R level")
}

impl std::fmt::Display for Sampler {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Sampler::Cts => "cts",
            Sampler::Ffbs => "ffbs",
        })
    }
}

/// How to draw one trajectory of states from a filter run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Sampler {
    /// Conditional trajectory sampling (the paper's): draw from the first posterior,
    /// then at each step from `N(F x_{k-1}, Q) * N(m_k, P_k)`.
    Cts,
    /// Forward-filter backward-sampling: an exact draw from the joint smoothing
    /// posterior.
    Ffbs,
}

impl std::str::FromStr for Sampler {
    type Err = crate::error::ParamError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "cts" => Ok(Sampler::Cts),
            "ffbs" => Ok(Sampler::Ffbs),
            other => {
                Err(crate::error::ParamError::Unknown { what: "sampler", value: other.into(), expected: "cts, ffbs" })
            }
        }
    }
}

/// Draws `(position, velocity)` for one axis from `N(mean, c)`.
fn draw_axis<R: Rng + ?Sized>(mean: [f64; 2], c: Cov2, rng: &mut R) -> [f64; 2] {
    let (a, b): (f64, f64) = (StandardNormal.sample(rng), StandardNormal.sample(rng));
    match c.cholesky() {
        Some((l11, l21, l22)) => [mean[0] + l11 * a, mean[1] + l21 * a + l22 * b],
        // Singular: only the position (or nothing) varies.
        None => [mean[0] + c.xx.max(0.0).sqrt() * a, mean[1] + c.yy.max(0.0).sqrt() * b],
    }
}

fn draw_state<R: Rng + ?Sized>(mean: [f64; 4], c: Cov2, rng: &mut R) -> [f64; 4] {
    let x = draw_axis([mean[0], mean[2]], c, rng);
    let y = draw_axis([mean[1], mean[3]], c, rng);
    [x[0], y[0], x[1], y[1]]
}

impl Sampler {
    /// One trajectory of states `[x, y, u, v]`, one per sample of the run.
    pub fn sample<R: Rng + ?Sized>(self, filter: &CvFilter, run: &FilterRun, rng: &mut R) -> Vec<[f64; 4]> {
        match self {
            Sampler::Cts => sample_cts(filter, run, rng),
            Sampler::Ffbs => sample_ffbs(filter, run, rng),
        }
    }
}

/// The CTS step distribution at sample `k` given the propagated state `fx`:
/// `N(Sigma (Q^-1 F x + P^-1 m), Sigma)` with `Sigma = (Q^-1 + P^-1)^-1`, per axis.
/// With `q = 0` the propagated state is kept as it is.
pub fn cts_step(filter: &CvFilter, post: &super::State, fx: [f64; 4]) -> ([f64; 4], Cov2) {
    let (Some(q_inv), Some(p_inv)) = (filter.axis_q().inverse(), post.axis_cov.inverse()) else {
        return (fx, Cov2::ZERO);
    };
    let Some(sigma) = (q_inv + p_inv).inverse() else { return (fx, Cov2::ZERO) };
    let mut mean = [0.0; 4];
    for axis in 0..2 {
        let a = q_inv.mul_vec([fx[axis], fx[axis + 2]]);
        let b = p_inv.mul_vec([post.mean[axis], post.mean[axis + 2]]);
        let m = sigma.mul_vec([a[0] + b[0], a[1] + b[1]]);
        mean[axis] = m[0];
        mean[axis + 2] = m[1];
    }
    (mean, sigma)
}

fn propagate(filter: &CvFilter, x: [f64; 4]) -> [f64; 4] {
    let dt = filter.dt_s;
    [x[0] + dt * x[2], x[1] + dt * x[3], x[2], x[3]]
}

fn sample_cts<R: Rng + ?Sized>(filter: &CvFilter, run: &FilterRun, rng: &mut R) -> Vec<[f64; 4]> {
    let mut out: Vec<[f64; 4]> = Vec::with_capacity(run.posterior.len());
    for (k, post) in run.posterior.iter().enumerate() {
        let x = if k == 0 {
            draw_state(post.mean, post.axis_cov, rng)
        } else {
            let (mean, cov) = cts_step(filter, post, propagate(filter, out[k - 1]));
            draw_state(mean, cov, rng)
        };
        out.push(x);
    }
    out
}

fn sample_ffbs<R: Rng + ?Sized>(filter: &CvFilter, run: &FilterRun, rng: &mut R) -> Vec<[f64; 4]> {
    let n = run.posterior.len();
    let mut out = vec![[0.0; 4]; n];
    let Some(last) = run.posterior.last() else { return out };
    out[n - 1] = draw_state(last.mean, last.axis_cov, rng);
    for k in (0..n - 1).rev() {
        let post = run.posterior[k];
        let next_prior = run.prior[k + 1];
        let j = filter.smoother_gain(post.axis_cov, next_prior.axis_cov);
        let mut mean = post.mean;
        for axis in 0..2 {
            let dp = out[k + 1][axis] - next_prior.mean[axis];
            let dv = out[k + 1][axis + 2] - next_prior.mean[axis + 2];
            mean[axis] += j[0][0] * dp + j[0][1] * dv;
            mean[axis + 2] += j[1][0] * dp + j[1][1] * dv;
        }
        let cov = post.axis_cov - sandwich(j, next_prior.axis_cov);
        out[k] = draw_state(mean, cov, rng);
    }
    out
}
