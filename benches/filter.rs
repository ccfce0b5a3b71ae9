//! Kalman filter throughput: 4-state predict + update steps per second on one core
//! (goal: over 10 million). Each iteration filters one 20-sample window.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use pedcast::filter::{simulate_measurements, CvFilter, Sampler};
use rand::SeedableRng;
use std::hint::black_box;

fn windows() -> Vec<Vec<[f64; 2]>> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    (0..256)
        .map(|i| {
            let clean: Vec<[f64; 2]> = (0..20).map(|k| [0.5 * k as f64, 0.01 * (i * k) as f64]).collect();
            simulate_measurements(&clean, 0.15, &mut rng)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let filter = CvFilter::new(0.5, 0.15).unwrap();
    let ws = windows();
    let steps = (ws.len() * 19) as u64;
    let mut g = c.benchmark_group("kalman");
    g.throughput(Throughput::Elements(steps));
    g.bench_function("filter_steps_full_run", |b| {
        b.iter(|| ws.iter().map(|z| filter.run(black_box(z)).log_likelihood).sum::<f64>())
    });
    g.bench_function("filter_steps_loglik_only", |b| {
        b.iter(|| ws.iter().map(|z| filter.log_likelihood(black_box(z))).sum::<f64>())
    });
    let runs: Vec<_> = ws.iter().map(|z| filter.run(z)).collect();
    let mut rng = rand::rngs::StdRng::seed_from_u64(2);
    g.throughput(Throughput::Elements((runs.len() * 20) as u64));
    for s in [Sampler::Cts, Sampler::Ffbs] {
        g.bench_function(format!("{s:?}_sampled_states").to_lowercase(), |b| {
            b.iter(|| runs.iter().map(|r| s.sample(&filter, r, &mut rng)[19][0]).sum::<f64>())
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
