//! Why the 2x2 algebra is written out (`uncertainty::Cov2`) and not nalgebra's
//! `Matrix2`: the operations that metrics, recalibration and the ellipses run per
//! forecast step, timed both ways on the same random covariances, their results
//! compared. `scripts/bench-algebra.sh` runs it (`cargo bench --bench algebra`) and
//! prints the README's table; `tests/algebra.rs` holds `Cov2` to nalgebra.

use nalgebra::{Matrix2, Vector2};
use pedcast::uncertainty::Cov2;
use rand::{Rng, SeedableRng};
use std::hint::black_box;
use std::time::Instant;

const N: usize = 1 << 14;
const REPS: usize = 21;

/// Nanoseconds per item of `f` over all items: the median of REPS runs.
fn ns_per_item(mut f: impl FnMut() -> f64) -> f64 {
    let mut t: Vec<f64> = (0..REPS)
        .map(|_| {
            let s = Instant::now();
            black_box(f());
            s.elapsed().as_secs_f64() * 1e9 / N as f64
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[REPS / 2]
}

fn main() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let covs: Vec<Cov2> = (0..N)
        .map(|_| {
            let (a, b, c) = (rng.random_range(0.05..2.0), rng.random_range(-1.0..1.0), rng.random_range(0.05..2.0));
            Cov2::new(a * a, a * b, b * b + c * c)
        })
        .collect();
    let mats: Vec<Matrix2<f64>> = covs.iter().map(|c| Matrix2::new(c.xx, c.xy, c.xy, c.yy)).collect();
    let ds: Vec<[f64; 2]> = (0..N).map(|_| [rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0)]).collect();
    let vs: Vec<Vector2<f64>> = ds.iter().map(|d| Vector2::new(d[0], d[1])).collect();
    let ln2pi = (2.0 * std::f64::consts::PI).ln();

    println!(
        "| operation (2x2, f64) | `Cov2` (ns) | nalgebra (ns) | nalgebra / `Cov2` | largest relative difference |"
    );
    println!("|---|---|---|---|---|");
    row(
        "squared Mahalanobis distance",
        |i| covs[i].mahalanobis2(ds[i]),
        |i| mats[i].cholesky().map_or(f64::INFINITY, |l| l.solve(&vs[i]).dot(&vs[i])),
    );
    row(
        "Gaussian NLL",
        |i| covs[i].nll(ds[i]),
        |i| {
            let q = mats[i].cholesky().map_or(f64::INFINITY, |l| l.solve(&vs[i]).dot(&vs[i]));
            ln2pi + 0.5 * mats[i].determinant().ln() + 0.5 * q
        },
    );
    row(
        "inverse",
        |i| covs[i].inverse().map_or(0.0, |c| c.xx + c.xy + c.yy),
        |i| mats[i].try_inverse().map_or(0.0, |m| m[(0, 0)] + m[(0, 1)] + m[(1, 1)]),
    );
    row(
        "principal axes (eigenvalues)",
        |i| {
            let a = covs[i].axes();
            a.var_major + a.var_minor
        },
        |i| mats[i].symmetric_eigenvalues().sum(),
    );
}

/// One row of the table: both ways timed, and their largest relative difference.
fn row(name: &str, ours: impl Fn(usize) -> f64, theirs: impl Fn(usize) -> f64) {
    let diff = (0..N).map(|i| ((ours(i) - theirs(i)) / theirs(i).abs().max(1e-300)).abs()).fold(0.0, f64::max);
    let a = ns_per_item(|| (0..N).map(|i| ours(black_box(i))).sum());
    let b = ns_per_item(|| (0..N).map(|i| theirs(black_box(i))).sum());
    println!("| {name} | {a:.2} | {b:.2} | {:.2} | {diff:.1e} |", b / a);
}
