//! Inference time of the reference network as an M = 3 ensemble: one window alone
//! (batch 1) and 256 windows at once, from the filter's observation to the combined
//! forecast (mixture moments), and the parts of the batch of 256. Throughput is in
//! windows.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use pedcast::data::scenarios::all_tracks;
use pedcast::data::windows_of;
use pedcast::filter::RLevel;
use pedcast::forecast::{Forecaster, Sensing};
use pedcast::model::features::Example;
use pedcast::model::forecaster::{Method, NetworkForecaster};
use pedcast::model::kernels;
use pedcast::model::network::{NetConfig, Params};

fn bench(c: &mut Criterion) {
    let windows: Vec<_> = windows_of(&all_tracks(1)).into_iter().cycle().take(256).collect();
    let sensing = Sensing::new(0.036, RLevel::from_percent(5.0).unwrap(), 1).unwrap();
    let obs: Vec<_> = windows.iter().map(|w| sensing.observe(w)).collect();
    let params = Params::init(NetConfig { members: 3, ..Default::default() }, &[1, 2, 3]);
    let f = NetworkForecaster::new(params, Method::Ensemble, "ensemble", 0);
    let mut g = c.benchmark_group("infer_m3");
    for batch in [1usize, 256] {
        g.throughput(Throughput::Elements(batch as u64));
        g.bench_function(format!("batch{batch}"), |b| b.iter(|| f.forecast_batch(&obs[..batch])));
    }
    g.finish();
    // Where the time of a batch of 256 goes: the network inputs from the filter's
    // observations (its innovations included), the network alone, the whole forecast.
    let mut g = c.benchmark_group("infer_m3_b256_parts");
    g.throughput(Throughput::Elements(256));
    g.bench_function("inputs", |b| b.iter(|| obs.iter().map(Example::from_observation).collect::<Vec<_>>()));
    let examples: Vec<Example> = obs.iter().map(Example::from_observation).collect();
    g.bench_function("network", |b| b.iter(|| kernels::forward(&f.params, &[&examples, &examples, &examples], None)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
