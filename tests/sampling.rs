//! Trajectory sampling: the moments of many draws against closed forms.
//!
//! FFBS draws are exact samples of the joint smoothing posterior, so their per-step
//! mean and covariance must match the RTS smoother's. CTS draws start from the first
//! filter posterior and then follow `x_k ~ N(Sigma_k (Q^-1 F x_{k-1} + P_k^-1 m_k),
//! Sigma_k)`: their marginals are Gaussian with a mean and covariance that follow a
//! linear recursion, computed here independently and compared with the draws. At the
//! first sample that marginal is the filter's posterior itself.

use pedcast::filter::{simulate_measurements, CvFilter, FilterRun, Sampler};
use pedcast::uncertainty::Cov2;
use rand::SeedableRng;

const DRAWS: usize = 20_000;

fn run() -> (CvFilter, FilterRun) {
    let filter = CvFilter::new(0.6, 0.3).unwrap();
    let clean: Vec<[f64; 2]> = (0..20)
        .map(|k| {
            let t = k as f64 * 0.4;
            [1.2 * t, 0.8 * (0.5 * t).sin()]
        })
        .collect();
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let z = simulate_measurements(&clean, 0.3, &mut rng);
    let r = filter.run(&z);
    (filter, r)
}

/// Sample mean and per-axis covariance of (x, u) and of (y, v) at each step.
fn moments(draws: &[Vec<[f64; 4]>], k: usize) -> ([f64; 4], Cov2, Cov2) {
    let n = draws.len() as f64;
    let mut mean = [0.0; 4];
    for d in draws {
        for i in 0..4 {
            mean[i] += d[k][i] / n;
        }
    }
    let cov =
        |a: usize, b: usize| draws.iter().map(|d| (d[k][a] - mean[a]) * (d[k][b] - mean[b])).sum::<f64>() / (n - 1.0);
    (mean, Cov2::new(cov(0, 0), cov(0, 2), cov(2, 2)), Cov2::new(cov(1, 1), cov(1, 3), cov(3, 3)))
}

fn check(draws: &[Vec<[f64; 4]>], want_mean: &[[f64; 4]], want_cov: &[Cov2], what: &str) {
    let n = draws.len() as f64;
    for k in 0..want_mean.len() {
        let (mean, cx, cy) = moments(draws, k);
        let c = want_cov[k];
        let sd = [c.xx.sqrt(), c.xx.sqrt(), c.yy.sqrt(), c.yy.sqrt()];
        for i in 0..4 {
            // 5 standard errors of the mean.
            assert!(
                (mean[i] - want_mean[k][i]).abs() < 5.0 * sd[i] / n.sqrt(),
                "{what} step {k} mean[{i}]: {} vs {}",
                mean[i],
                want_mean[k][i]
            );
        }
        for got in [cx, cy] {
            // Sample variances have relative standard error sqrt(2/n) ~ 1 %.
            assert!((got.xx / c.xx - 1.0).abs() < 0.05, "{what} step {k} var pos {} vs {}", got.xx, c.xx);
            assert!((got.yy / c.yy - 1.0).abs() < 0.05, "{what} step {k} var vel {} vs {}", got.yy, c.yy);
            let corr_err = (got.xy - c.xy) / (c.xx * c.yy).sqrt();
            assert!(corr_err.abs() < 0.04, "{what} step {k} cov {} vs {}", got.xy, c.xy);
        }
    }
}

#[test]
fn ffbs_draws_match_the_smoother() {
    let (filter, r) = run();
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let draws: Vec<Vec<[f64; 4]>> = (0..DRAWS).map(|_| Sampler::Ffbs.sample(&filter, &r, &mut rng)).collect();
    let smoothed = filter.smooth(&r);
    let means: Vec<[f64; 4]> = smoothed.iter().map(|s| s.mean).collect();
    let covs: Vec<Cov2> = smoothed.iter().map(|s| s.axis_cov).collect();
    check(&draws, &means, &covs, "ffbs");
}

/// 2x2 helpers for the independent CTS recursion.
fn mul(a: [[f64; 2]; 2], b: [[f64; 2]; 2]) -> [[f64; 2]; 2] {
    [
        [a[0][0] * b[0][0] + a[0][1] * b[1][0], a[0][0] * b[0][1] + a[0][1] * b[1][1]],
        [a[1][0] * b[0][0] + a[1][1] * b[1][0], a[1][0] * b[0][1] + a[1][1] * b[1][1]],
    ]
}
fn t(a: [[f64; 2]; 2]) -> [[f64; 2]; 2] {
    [[a[0][0], a[1][0]], [a[0][1], a[1][1]]]
}
fn inv(a: [[f64; 2]; 2]) -> [[f64; 2]; 2] {
    let d = a[0][0] * a[1][1] - a[0][1] * a[1][0];
    [[a[1][1] / d, -a[0][1] / d], [-a[1][0] / d, a[0][0] / d]]
}
fn add(a: [[f64; 2]; 2], b: [[f64; 2]; 2]) -> [[f64; 2]; 2] {
    [[a[0][0] + b[0][0], a[0][1] + b[0][1]], [a[1][0] + b[1][0], a[1][1] + b[1][1]]]
}
fn apply(a: [[f64; 2]; 2], v: [f64; 2]) -> [f64; 2] {
    [a[0][0] * v[0] + a[0][1] * v[1], a[1][0] * v[0] + a[1][1] * v[1]]
}

#[test]
fn cts_draws_match_their_closed_form_marginals() {
    let (filter, r) = run();
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let draws: Vec<Vec<[f64; 4]>> = (0..DRAWS).map(|_| Sampler::Cts.sample(&filter, &r, &mut rng)).collect();
    let dt = filter.dt_s;
    let f = [[1.0, dt], [0.0, 1.0]];
    let q = filter.q;
    let qm = [[q * dt.powi(3) / 3.0, q * dt * dt / 2.0], [q * dt * dt / 2.0, q * dt]];
    let q_inv = inv(qm);
    let rows = |c: Cov2| [[c.xx, c.xy], [c.xy, c.yy]];
    let p0 = r.posterior[0];
    let mut mean = vec![p0.mean];
    let mut cov = vec![rows(p0.axis_cov)];
    for k in 1..r.posterior.len() {
        let post = r.posterior[k];
        let p_inv = inv(rows(post.axis_cov));
        let sigma = inv(add(q_inv, p_inv));
        let g = mul(mul(sigma, q_inv), f);
        let mut m = [0.0; 4];
        for axis in 0..2 {
            let prev = [mean[k - 1][axis], mean[k - 1][axis + 2]];
            let a = apply(g, prev);
            let b = apply(mul(sigma, p_inv), [post.mean[axis], post.mean[axis + 2]]);
            m[axis] = a[0] + b[0];
            m[axis + 2] = a[1] + b[1];
        }
        mean.push(m);
        cov.push(add(mul(mul(g, cov[k - 1]), t(g)), sigma));
    }
    let covs: Vec<Cov2> = cov.iter().map(|c| Cov2::from_rows(*c)).collect();
    check(&draws, &mean, &covs, "cts");
    // At the first sample the CTS marginal is the filter's first posterior, the
    // measurement with the velocity prior: per axis diag(sigma_R^2, (1.5 m/s)^2).
    let first = Cov2::new(0.3 * 0.3, 0.0, 1.5 * 1.5);
    assert!((covs[0].xx - first.xx).abs() < 1e-12 && covs[0].xy.abs() < 1e-12 && (covs[0].yy - first.yy).abs() < 1e-12);
}

#[test]
fn seeded_sampling_is_reproducible() {
    let (filter, r) = run();
    for s in [Sampler::Cts, Sampler::Ffbs] {
        let a = s.sample(&filter, &r, &mut rand::rngs::StdRng::seed_from_u64(1));
        let b = s.sample(&filter, &r, &mut rand::rngs::StdRng::seed_from_u64(1));
        assert_eq!(a, b);
    }
}
