//! The sensing model (SPEC 2): R levels, simulated measurements, the constant-velocity
//! Kalman filter, the RTS smoother and trajectory sampling (CTS and FFBS).
//!
//! State `[x, y, u, v]` (m, m/s), `dt = 0.4 s`, `F = [[I, dt I], [0, I]]`, `H = [I, 0]`,
//! white-acceleration process noise `Q = q [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]]`
//! (q in m^2/s^3), `R = sigma_R^2 I`, `P0 = diag(R, (1.5 m/s)^2 I)`.
//!
//! Because F, H, Q, R and P0 all act on the x and y axes alike and never couple them,
//! the 4x4 covariance is block diagonal with the *same* 2x2 block for `(x, u)` and
//! `(y, v)` at every step. The filter therefore carries one per-axis covariance
//! `[[pp, pv], [pv, vv]]` (a [`Cov2`] of m^2, m^2/s, m^2/s^2) and two means: this is
//! the full Kalman filter, not an approximation, and it is what makes it fast.

mod sampling;

pub use sampling::{
    draw_training_r_level, simulate_ar1_measurements, simulate_measurements, MeasurementNoise, Sampler,
};

use crate::error::ParamError;
use crate::uncertainty::Cov2;
use std::f64::consts::PI;
use std::fmt;
use std::str::FromStr;

/// Sample period of every track after resampling (s).
pub const DT_S: f64 = 0.4;
/// Reference distance that turns an R level into metres (m).
pub const D_REF_M: f64 = 3.0;
/// Measurement standard deviation used for `p = 0`, to keep the filter well-posed (m).
pub const SIGMA_R_EXACT_M: f64 = 0.001;
/// Prior standard deviation of each velocity component at the first sample (m/s).
pub const SIGMA_V0_MPS: f64 = 1.5;
/// Highest R level accepted (%).
pub const MAX_R_LEVEL_PERCENT: f64 = 20.0;

/// [`RLevel::DEFAULT`] in percent.
pub const DEFAULT_R_PERCENT: f64 = 5.0;

/// A sensor noise level `p`: `sigma_R = p * d_ref` per axis. Only a checked value
/// between 0 and 20 % can be built.
#[derive(Clone, Copy, Debug, PartialEq, PartialOrd)]
pub struct RLevel {
    fraction: f64,
}

impl RLevel {
    /// The R level that pedcast assumes when none is given (5 %): the CLI's default,
    /// the terminal app's first level, training's validation and the simulated noise
    /// under `auto`.
    pub const DEFAULT: RLevel = RLevel { fraction: DEFAULT_R_PERCENT / 100.0 };

    /// The level from a percentage (`5.0` is 5 %).
    pub fn from_percent(percent: f64) -> Result<Self, ParamError> {
        if !percent.is_finite() || !(0.0..=MAX_R_LEVEL_PERCENT).contains(&percent) {
            return Err(ParamError::RLevel(format!("{percent}")));
        }
        Ok(RLevel { fraction: percent / 100.0 })
    }

    /// The level as a fraction (`0.05` for 5 %).
    pub fn fraction(self) -> f64 {
        self.fraction
    }

    pub fn percent(self) -> f64 {
        self.fraction * 100.0
    }

    /// Measurement noise standard deviation per axis (m); 1 mm for `p = 0`.
    pub fn sigma_r_m(self) -> f64 {
        if self.fraction == 0.0 {
            SIGMA_R_EXACT_M
        } else {
            self.fraction * D_REF_M
        }
    }

    /// Standard deviation of the noise to *add* to clean positions (m); 0 for `p = 0`.
    pub fn simulated_sigma_m(self) -> f64 {
        self.fraction * D_REF_M
    }

    /// The level as a user reads it: `5 %`, or for a level estimated from the data
    /// (`R level auto`) `auto (estimated 0.03 %, sigma_R 0.001 m)`.
    pub fn describe(self, estimated: bool) -> String {
        if estimated {
            format!("auto (estimated {:.2} %, sigma_R {:.3} m)", self.percent(), self.sigma_r_m())
        } else {
            format!("{} %", (self.percent() * 1e6).round() / 1e6)
        }
    }
}

impl fmt::Display for RLevel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}%", (self.percent() * 1e6).round() / 1e6)
    }
}

impl FromStr for RLevel {
    type Err = ParamError;
    /// Parses a percentage, with or without a trailing `%`: `5`, `5%`, `2.5`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim().trim_end_matches('%').trim();
        let p: f64 = t.parse().map_err(|_| ParamError::RLevel(s.to_string()))?;
        RLevel::from_percent(p)
    }
}

/// An R level as a user gives it: a fixed percentage, or `auto` (estimated from the
/// data by maximum likelihood, [`fit_noise`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RLevelChoice {
    Fixed(RLevel),
    Auto,
}

impl fmt::Display for RLevelChoice {
    /// As the CLI takes it: `5` (percent) or `auto`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RLevelChoice::Fixed(r) => write!(f, "{}", (r.percent() * 1e6).round() / 1e6),
            RLevelChoice::Auto => f.write_str("auto"),
        }
    }
}

impl FromStr for RLevelChoice {
    type Err = ParamError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.trim().eq_ignore_ascii_case("auto") {
            Ok(RLevelChoice::Auto)
        } else {
            s.parse().map(RLevelChoice::Fixed)
        }
    }
}

/// Filter state at one sample: mean `[x, y, u, v]` and the per-axis covariance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct State {
    pub mean: [f64; 4],
    /// Covariance of `(x, u)`, equal to that of `(y, v)`; no cross-axis terms.
    pub axis_cov: Cov2,
}

impl State {
    pub fn position(&self) -> [f64; 2] {
        [self.mean[0], self.mean[1]]
    }

    pub fn velocity(&self) -> [f64; 2] {
        [self.mean[2], self.mean[3]]
    }

    /// The 2x2 position covariance (m^2): `pp I`.
    pub fn position_cov(&self) -> Cov2 {
        Cov2::new(self.axis_cov.xx, 0.0, self.axis_cov.xx)
    }

    /// The full 4x4 covariance in the order `[x, y, u, v]`.
    pub fn cov4(&self) -> [[f64; 4]; 4] {
        let Cov2 { xx: pp, xy: pv, yy: vv } = self.axis_cov;
        [[pp, 0.0, pv, 0.0], [0.0, pp, 0.0, pv], [pv, 0.0, vv, 0.0], [0.0, pv, 0.0, vv]]
    }
}

/// The output of one filter pass over a sequence of measurements.
#[derive(Clone, Debug, PartialEq)]
pub struct FilterRun {
    /// Posterior at every sample.
    pub posterior: Vec<State>,
    /// Prior (predicted) state at every sample; `prior[0]` is the initial posterior.
    pub prior: Vec<State>,
    /// Sum of the innovation log-densities of samples 1.. (nats).
    pub log_likelihood: f64,
}

/// The constant-velocity Kalman filter with process noise `q` and measurement noise
/// `sigma_r_m` per axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CvFilter {
    pub dt_s: f64,
    /// White-acceleration spectral density (m^2/s^3).
    pub q: f64,
    pub sigma_r_m: f64,
}

impl CvFilter {
    /// A filter at `dt = 0.4 s`. `q >= 0` and `sigma_r_m > 0` are checked.
    pub fn new(q: f64, sigma_r_m: f64) -> Result<Self, ParamError> {
        if !(q.is_finite() && q >= 0.0) {
            return Err(ParamError::Filter(format!("process noise q must be >= 0, got {q}")));
        }
        if !(sigma_r_m.is_finite() && sigma_r_m > 0.0) {
            return Err(ParamError::Filter(format!("sigma_R must be > 0 m, got {sigma_r_m}")));
        }
        Ok(CvFilter { dt_s: DT_S, q, sigma_r_m })
    }

    /// The filter for an R level.
    pub fn for_r_level(q: f64, r_level: RLevel) -> Result<Self, ParamError> {
        CvFilter::new(q, r_level.sigma_r_m())
    }

    /// Per-axis process noise `q [[dt^3/3, dt^2/2], [dt^2/2, dt]]`.
    pub fn axis_q(&self) -> Cov2 {
        let dt = self.dt_s;
        Cov2::new(self.q * dt.powi(3) / 3.0, self.q * dt * dt / 2.0, self.q * dt)
    }

    fn r(&self) -> f64 {
        self.sigma_r_m * self.sigma_r_m
    }

    /// The posterior at the first sample: the measurement, zero velocity,
    /// `P0 = diag(R, (1.5 m/s)^2 I)`.
    pub fn init(&self, z0: [f64; 2]) -> State {
        State { mean: [z0[0], z0[1], 0.0, 0.0], axis_cov: Cov2::new(self.r(), 0.0, SIGMA_V0_MPS * SIGMA_V0_MPS) }
    }

    /// `F P F^T + Q` for the per-axis covariance.
    pub fn predict_cov(&self, c: Cov2) -> Cov2 {
        let dt = self.dt_s;
        let q = self.axis_q();
        Cov2::new(c.xx + 2.0 * dt * c.xy + dt * dt * c.yy + q.xx, c.xy + dt * c.yy + q.xy, c.yy + q.yy)
    }

    /// One prediction step.
    pub fn predict(&self, s: &State) -> State {
        let dt = self.dt_s;
        let m = s.mean;
        State { mean: [m[0] + dt * m[2], m[1] + dt * m[3], m[2], m[3]], axis_cov: self.predict_cov(s.axis_cov) }
    }

    /// The posterior covariance after a measurement update of the prior `c`.
    pub fn update_cov(&self, c: Cov2) -> Cov2 {
        let s = c.xx + self.r();
        Cov2::new(c.xx - c.xx * c.xx / s, c.xy - c.xx * c.xy / s, c.yy - c.xy * c.xy / s)
    }

    /// One measurement update; returns the posterior and the innovation log-density.
    pub fn update(&self, prior: &State, z: [f64; 2]) -> (State, f64) {
        let c = prior.axis_cov;
        let s = c.xx + self.r();
        let (kp, kv) = (c.xx / s, c.xy / s);
        let m = prior.mean;
        let (ix, iy) = (z[0] - m[0], z[1] - m[1]);
        let mean = [m[0] + kp * ix, m[1] + kp * iy, m[2] + kv * ix, m[3] + kv * iy];
        let log_density = -(2.0 * PI).ln() - s.ln() - (ix * ix + iy * iy) / (2.0 * s);
        (State { mean, axis_cov: self.update_cov(c) }, log_density)
    }

    /// Filters the measurements `z` (m): init at `z[0]`, then predict + update.
    /// An empty input gives an empty run.
    pub fn run(&self, z: &[[f64; 2]]) -> FilterRun {
        let mut posterior = Vec::with_capacity(z.len());
        let mut prior = Vec::with_capacity(z.len());
        let mut log_likelihood = 0.0;
        if let Some(&z0) = z.first() {
            let s0 = self.init(z0);
            posterior.push(s0);
            prior.push(s0);
            let mut s = s0;
            for &zk in &z[1..] {
                let p = self.predict(&s);
                let (post, ll) = self.update(&p, zk);
                log_likelihood += ll;
                prior.push(p);
                posterior.push(post);
                s = post;
            }
        }
        FilterRun { posterior, prior, log_likelihood }
    }

    /// Only the log-likelihood of `z` (no states kept): the hot loop of the q fit.
    pub fn log_likelihood(&self, z: &[[f64; 2]]) -> f64 {
        let Some(&z0) = z.first() else { return 0.0 };
        let mut s = self.init(z0);
        let mut ll = 0.0;
        for &zk in &z[1..] {
            let (post, l) = self.update(&self.predict(&s), zk);
            ll += l;
            s = post;
        }
        ll
    }

    /// `n` prediction steps from `s` (no measurements): the filter's own forecast.
    pub fn predict_n(&self, s: &State, n: usize) -> Vec<State> {
        let mut out = Vec::with_capacity(n);
        let mut cur = *s;
        for _ in 0..n {
            cur = self.predict(&cur);
            out.push(cur);
        }
        out
    }

    /// The posterior position covariances the filter would have over the next `n`
    /// samples if they were measured. The Kalman covariance does not depend on the
    /// measured values, so this is exact without them.
    pub fn future_sensing_cov(&self, s: &State, n: usize) -> Vec<Cov2> {
        let mut c = s.axis_cov;
        (0..n)
            .map(|_| {
                c = self.update_cov(self.predict_cov(c));
                Cov2::new(c.xx, 0.0, c.xx)
            })
            .collect()
    }

    /// Rauch-Tung-Striebel smoothed states of a run.
    pub fn smooth(&self, run: &FilterRun) -> Vec<State> {
        let n = run.posterior.len();
        let mut out = run.posterior.clone();
        for k in (0..n.saturating_sub(1)).rev() {
            let post = run.posterior[k];
            let next_prior = run.prior[k + 1];
            let j = self.smoother_gain(post.axis_cov, next_prior.axis_cov);
            let next = out[k + 1];
            let mut mean = post.mean;
            for axis in 0..2 {
                let dp = next.mean[axis] - next_prior.mean[axis];
                let dv = next.mean[axis + 2] - next_prior.mean[axis + 2];
                mean[axis] += j[0][0] * dp + j[0][1] * dv;
                mean[axis + 2] += j[1][0] * dp + j[1][1] * dv;
            }
            let d = next.axis_cov - next_prior.axis_cov;
            let axis_cov = post.axis_cov + sandwich(j, d);
            out[k] = State { mean, axis_cov };
        }
        out
    }

    /// The smoother gain `J = P F^T Pbar^-1` of one axis.
    fn smoother_gain(&self, post: Cov2, next_prior: Cov2) -> [[f64; 2]; 2] {
        let dt = self.dt_s;
        // P F^T with F = [[1, dt], [0, 1]].
        let pft = [[post.xx + dt * post.xy, post.xy], [post.xy + dt * post.yy, post.yy]];
        let inv = next_prior.inverse().unwrap_or(Cov2::ZERO);
        [
            [pft[0][0] * inv.xx + pft[0][1] * inv.xy, pft[0][0] * inv.xy + pft[0][1] * inv.yy],
            [pft[1][0] * inv.xx + pft[1][1] * inv.xy, pft[1][0] * inv.xy + pft[1][1] * inv.yy],
        ]
    }
}

/// `J C J^T` for a general 2x2 `J` and a symmetric `C`.
pub(crate) fn sandwich(j: [[f64; 2]; 2], c: Cov2) -> Cov2 {
    let jc = [
        [j[0][0] * c.xx + j[0][1] * c.xy, j[0][0] * c.xy + j[0][1] * c.yy],
        [j[1][0] * c.xx + j[1][1] * c.xy, j[1][0] * c.xy + j[1][1] * c.yy],
    ];
    Cov2::new(
        jc[0][0] * j[0][0] + jc[0][1] * j[0][1],
        jc[0][0] * j[1][0] + jc[0][1] * j[1][1],
        jc[1][0] * j[1][0] + jc[1][1] * j[1][1],
    )
}

/// Fits `q` by maximum likelihood: the value in `[1e-4, 1e2]` m^2/s^3 that maximises the
/// summed innovation log-likelihood of the measured tracks under noise `sigma_r_m`.
/// A coarse grid in `log q` followed by golden-section refinement.
pub fn fit_q(tracks: &[Vec<[f64; 2]>], sigma_r_m: f64) -> Result<f64, ParamError> {
    let total = |log_q: f64| -> f64 {
        let f = CvFilter { dt_s: DT_S, q: log_q.exp(), sigma_r_m };
        tracks.iter().map(|t| f.log_likelihood(t)).sum()
    };
    if tracks.iter().all(|t| t.len() < 2) {
        return Err(ParamError::Filter("no track with two or more samples to fit q on".into()));
    }
    let (lo, hi) = (Q_SEARCH.0.ln(), Q_SEARCH.1.ln());
    let n = 24;
    let grid: Vec<f64> = (0..=n).map(|i| lo + (hi - lo) * i as f64 / n as f64).collect();
    let best = (0..=n).max_by(|&a, &b| total(grid[a]).total_cmp(&total(grid[b]))).unwrap_or(0);
    Ok(golden_max(total, grid[best.saturating_sub(1)], grid[(best + 1).min(n)], 1e-6).exp())
}

/// Per sample of a run over measurements `z`, the normalised innovation squared per
/// axis, `|nu_k|^2 / (2 S_k)` (1 on average when the noise is as the filter is told);
/// 1 for the first sample, which has no innovation.
pub fn normalised_innovations(filter: &CvFilter, run: &FilterRun, z: &[[f64; 2]]) -> Vec<f64> {
    let r = filter.sigma_r_m * filter.sigma_r_m;
    z.iter()
        .zip(&run.prior)
        .enumerate()
        .map(|(k, (zk, p))| {
            if k == 0 {
                return 1.0;
            }
            let s = p.axis_cov.xx + r;
            let (ix, iy) = (zk[0] - p.mean[0], zk[1] - p.mean[1]);
            (ix * ix + iy * iy) / (2.0 * s)
        })
        .collect()
}

/// Golden-section maximisation of `f` over `[a, b]` to a bracket of `tol`.
fn golden_max(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64, tol: f64) -> f64 {
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    while b - a > tol {
        if fc > fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = f(d);
        }
    }
    0.5 * (a + b)
}

/// The sensor's noise and the process noise estimated together (SPEC 7,
/// `--r-level auto`): the `(q, sigma_R)` that maximise the summed innovation
/// log-likelihood of the measured tracks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseEstimate {
    pub q: f64,
    pub sigma_r_m: f64,
}

impl fmt::Display for NoiseEstimate {
    /// `estimated 1.19 % (sigma_R 0.036 m), q 0.0131 m^2/s^3`, as eval and the terminal app say it.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "estimated {:.2} % (sigma_R {:.3} m), q {:.4} m^2/s^3{}",
            self.r_level().percent(),
            self.sigma_r_m,
            self.q,
            self.at_bound().map_or(String::new(), |why| format!(" ({why})"))
        )
    }
}

/// The search ranges of the noise fit: sigma_R from 1 mm to 0.75 m, q from 1e-4 to 100.
const SIGMA_R_SEARCH_M: (f64, f64) = (1e-3, 0.75);
const Q_SEARCH: (f64, f64) = (1e-4, 1e2);

impl NoiseEstimate {
    /// What it means when the estimate sits at an end of its search range (within 5 %):
    /// no noise to find, or nothing but noise.
    pub fn at_bound(&self) -> Option<&'static str> {
        let near = |v: f64, b: f64| (v / b).ln().abs() < 0.05;
        if near(self.sigma_r_m, SIGMA_R_SEARCH_M.0) || near(self.q, Q_SEARCH.0) {
            Some("at the low end of the search: the tracks look noise-free or smoothed, so the level is a bound, not a measurement")
        } else if near(self.sigma_r_m, SIGMA_R_SEARCH_M.1) || near(self.q, Q_SEARCH.1) {
            Some(
                "at the high end of the search: the tracks look like noise, so the level is a bound, not a measurement",
            )
        } else {
            None
        }
    }
}

impl NoiseEstimate {
    /// `sigma_R` as an R level, clamped to the valid 0 to 20 %.
    pub fn r_level(&self) -> RLevel {
        let p = (100.0 * self.sigma_r_m / D_REF_M).clamp(0.0, MAX_R_LEVEL_PERCENT);
        RLevel::from_percent(p).expect("clamped to the valid range")
    }
}

/// Estimates `(q, sigma_R)` by maximum likelihood: a grid in `log sigma_R` over 1 mm
/// to 0.75 m (25 % of 3 m) with `q` fitted at each point ([`fit_q`]), then
/// golden-section refinement of `log sigma_R` around the best grid point.
pub fn fit_noise(tracks: &[Vec<[f64; 2]>]) -> Result<NoiseEstimate, ParamError> {
    if tracks.iter().all(|t| t.len() < 3) {
        return Err(ParamError::Filter("no track with three or more samples to estimate the sensor noise on".into()));
    }
    let profile = |log_sigma: f64| -> f64 {
        let sigma = log_sigma.exp();
        let q = fit_q(tracks, sigma).unwrap_or(1.0);
        let f = CvFilter { dt_s: DT_S, q, sigma_r_m: sigma };
        tracks.iter().map(|t| f.log_likelihood(t)).sum()
    };
    let (lo, hi) = (SIGMA_R_SEARCH_M.0.ln(), SIGMA_R_SEARCH_M.1.ln());
    let n = 20;
    let grid: Vec<f64> = (0..=n).map(|i| lo + (hi - lo) * i as f64 / n as f64).collect();
    let values: Vec<f64> = grid.iter().map(|&g| profile(g)).collect();
    let best = (0..=n).max_by(|&a, &b| values[a].total_cmp(&values[b])).unwrap_or(0);
    let log_sigma = golden_max(profile, grid[best.saturating_sub(1)], grid[(best + 1).min(n)], 1e-4);
    let sigma_r_m = log_sigma.exp();
    Ok(NoiseEstimate { q: fit_q(tracks, sigma_r_m)?, sigma_r_m })
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn r_level_parsing() {
        assert_eq!("5%".parse::<RLevel>().unwrap().fraction(), 0.05);
        assert_relative_eq!("5".parse::<RLevel>().unwrap().sigma_r_m(), 0.15, epsilon = 1e-15);
        assert_eq!("0".parse::<RLevel>().unwrap().sigma_r_m(), 0.001);
        assert!("21".parse::<RLevel>().is_err());
        assert!("-1".parse::<RLevel>().is_err());
        assert!("abc".parse::<RLevel>().is_err());
    }

    /// One predict + update by hand for a 1-D axis, q = 1, dt = 0.4, sigma_R = 0.1.
    #[test]
    fn hand_computed_step() {
        let f = CvFilter::new(1.0, 0.1).unwrap();
        let s0 = f.init([0.0, 0.0]);
        let prior = f.predict(&s0);
        // pp = 0.01 + 0.16 * 2.25 + 0.064/3, pv = 0.4 * 2.25 + 0.08, vv = 2.25 + 0.4
        assert_relative_eq!(prior.axis_cov.xx, 0.01 + 0.36 + 0.064 / 3.0, epsilon = 1e-15);
        assert_relative_eq!(prior.axis_cov.xy, 0.98, epsilon = 1e-15);
        assert_relative_eq!(prior.axis_cov.yy, 2.65, epsilon = 1e-15);
        let (post, _) = f.update(&prior, [0.5, -0.2]);
        let s = prior.axis_cov.xx + 0.01;
        assert_relative_eq!(post.mean[0], prior.axis_cov.xx / s * 0.5, epsilon = 1e-15);
        assert_relative_eq!(post.mean[3], 0.98 / s * -0.2, epsilon = 1e-15);
        assert_relative_eq!(post.axis_cov.yy, 2.65 - 0.98 * 0.98 / s, epsilon = 1e-15);
    }

    #[test]
    fn zero_process_noise_on_exact_line_predicts_the_line() {
        let f = CvFilter::new(0.0, SIGMA_R_EXACT_M).unwrap();
        let (x0, v) = ([1.0, -2.0], [1.2, 0.5]);
        let z: Vec<[f64; 2]> = (0..8).map(|k| [x0[0] + v[0] * 0.4 * k as f64, x0[1] + v[1] * 0.4 * k as f64]).collect();
        let run = f.run(&z);
        let pred = f.predict_n(run.posterior.last().unwrap(), 12);
        // The zero-velocity prior (1.5 m/s) pulls the estimate by O(R / P0): with 1 mm
        // measurements that is below a micrometre after 8 samples.
        for (i, s) in pred.iter().enumerate() {
            let t = 0.4 * (8 + i) as f64;
            assert_relative_eq!(s.mean[0], x0[0] + v[0] * t, epsilon = 1e-6);
            assert_relative_eq!(s.mean[1], x0[1] + v[1] * t, epsilon = 1e-6);
        }
        // With q = 0 the predicted covariance grows exactly as F P F^T.
        let last = run.posterior.last().unwrap().axis_cov;
        let c = pred[11].axis_cov;
        let dt = 0.4 * 12.0;
        assert_relative_eq!(c.xx, last.xx + 2.0 * dt * last.xy + dt * dt * last.yy, epsilon = 1e-15);
    }

    #[test]
    fn q_fit_recovers_the_generating_value() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let q_true = 0.3;
        let f = CvFilter::new(q_true, 0.1).unwrap();
        let proc = Normal::new(0.0, 1.0).unwrap();
        let tracks: Vec<Vec<[f64; 2]>> = (0..300)
            .map(|_| {
                let mut x = [0.0, 0.0, 1.0, 0.2];
                (0..40)
                    .map(|_| {
                        // Exact discretisation of white acceleration per axis.
                        let (l11, l21, l22) = f.axis_q().cholesky().unwrap();
                        for axis in 0..2 {
                            let (a, b) = (proc.sample(&mut rng), proc.sample(&mut rng));
                            x[axis] += 0.4 * x[axis + 2] + l11 * a;
                            x[axis + 2] += l21 * a + l22 * b;
                        }
                        [x[0] + 0.1 * proc.sample(&mut rng), x[1] + 0.1 * proc.sample(&mut rng)]
                    })
                    .collect()
            })
            .collect();
        let q = fit_q(&tracks, 0.1).unwrap();
        assert!((q / q_true - 1.0).abs() < 0.15, "fitted q {q}");
    }
}
