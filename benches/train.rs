//! Training throughput of the reference network (embed 32, hidden 64, batch 64):
//! windows per second for one network and for an M = 3 ensemble in one set of tensors.
//! Each iteration is one epoch over 640 scenario windows (10 batches), validation off.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use pedcast::data::scenarios::all_tracks;
use pedcast::data::windows_of;
use pedcast::error::Check;
use pedcast::model::network::NetConfig;
use pedcast::model::train::{train, TrainConfig};

fn bench(c: &mut Criterion) {
    let all = windows_of(&all_tracks(1));
    let windows: Vec<_> = all.iter().cycle().take(640).cloned().collect();
    let mut g = c.benchmark_group("train_epoch");
    g.sample_size(10);
    g.throughput(Throughput::Elements(windows.len() as u64));
    for members in [1, 3] {
        let cfg = TrainConfig {
            epochs: 1,
            net: NetConfig { members, ..Default::default() },
            ..TrainConfig::ensemble(members, 0.036)
        }
        .check()
        .unwrap();
        g.bench_function(format!("reference_m{members}"), |b| {
            b.iter(|| train(&cfg, &windows, &[], false, |_| true).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
