//! `pedcast bench`: the speed of the reference network on this machine in well under a
//! minute, with the same work as the criterion benches (`benches/train.rs`,
//! `benches/infer.rs`): training windows per second (one epoch over 640 scenario
//! windows at batch 64, the filter and trajectory sampling included, for one network
//! and an M = 3 ensemble) and the inference time per window of an M = 3 ensemble at
//! batch 1 and 256. The median of several repetitions after a warm-up. `--part`
//! measures one of the two (what `scripts/profile.sh` profiles); `--cell` the network
//! with another recurrent cell.

use super::output::Format;
use super::train::CellArg;
use crate::data::scenarios::all_tracks;
use crate::data::windows_of;
use crate::error::{Check, Checked};
use crate::error::{Error, ParamError};
use crate::filter::RLevel;
use crate::forecast::{Forecaster, Sensing};
use crate::model::forecaster::{Method, NetworkForecaster};
use crate::model::layers::CellKind;
use crate::model::network::{NetConfig, Network, Params};
use crate::model::train::{train, TrainConfig};
use clap::Args;
use serde::Serialize;
use std::time::Instant;

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Worker threads of the tensor kernels (sets RAYON_NUM_THREADS).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    #[arg(long, value_enum, default_value_t = Format::Table)]
    pub format: Format,
    /// Measure only training or only inference (for a profile of one of them).
    #[arg(long, value_enum, default_value_t = Part::All)]
    pub part: Part,
    /// The recurrent cell of the network measured.
    #[arg(long, value_enum, default_value_t = CellArg::Lstm)]
    pub cell: CellArg,
}

/// What `pedcast bench` measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Part {
    All,
    Train,
    Infer,
}

/// What `pedcast bench` measured (a part left out is `null`).
#[derive(Debug, Serialize)]
pub struct BenchReport {
    pub threads: usize,
    pub cell: CellKind,
    pub train_windows_per_s_m1: Option<f64>,
    pub train_windows_per_s_m3: Option<f64>,
    /// One member of 3, 6, 12 and 20 modes (`train --modes K`).
    pub train_windows_per_s_m1_k3: Option<f64>,
    pub train_windows_per_s_m1_k6: Option<f64>,
    pub train_windows_per_s_m1_k12: Option<f64>,
    pub train_windows_per_s_m1_k20: Option<f64>,
    /// The time per epoch of six modes over one (M = 1, the same windows).
    pub train_epoch_ratio_k6_over_k1: Option<f64>,
    /// An M = 3 ensemble of six modes forecasting 256 windows at once (ms per window).
    pub infer_ms_per_window_m3_k6_b256: Option<f64>,
    pub infer_ms_per_window_m3_b1: Option<f64>,
    /// The truth's HDR levels of one window (12 steps, 512 draws each) under an MC
    /// dropout forecast of 30 passes x 6 modes (180 components), ms: the packed
    /// evaluation eval uses, and libm's `exp` one component at a time
    /// ([`crate::modes::hdr_level_reference`]), on the same forecasts.
    pub hdr_ms_per_window_k180: Option<f64>,
    pub hdr_ms_per_window_k180_reference: Option<f64>,
    /// The reference's time over the packed evaluation's.
    pub hdr_speedup_k180: Option<f64>,
    pub infer_ms_per_window_m3_b256: Option<f64>,
    /// Floating-point operations per second of training one network (forward,
    /// backward and Adam over the whole epoch, sampling included), in GFLOP/s.
    pub train_gflops_m1: Option<f64>,
    /// `pedcast stream`, 50 agents at 10 Hz (their starts spread over 0.4 s), the M = 3
    /// ensemble: the 99th percentile of the time per input frame (ms).
    pub stream_p99_ms_50_agents: Option<f64>,
    pub pedcast_version: &'static str,
}

/// The median of `reps` timings of `f` (seconds), after one warm-up run.
fn median_seconds(reps: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

/// Measures on the kernels' thread pool of `threads` threads (set before it starts).
pub fn measure(threads: usize, part: Part, cell: CellKind) -> Result<BenchReport, Error> {
    let all = windows_of(&all_tracks(1));
    let windows: Vec<_> = all.iter().cycle().take(640).cloned().collect();
    // Every configuration's epoch in interleaved rounds (a warm-up round, then 5), so
    // that the machine's drift falls on each alike; the median round of each.
    let mut train_rate = [None; 6];
    if part != Part::Infer {
        let configs: Vec<Checked<TrainConfig>> = [(1usize, 1usize), (3, 1), (1, 3), (1, 6), (1, 12), (1, 20)]
            .into_iter()
            .map(|(members, modes)| {
                let speed_floor_mps = if modes > 1 { crate::model::network::DEFAULT_SPEED_FLOOR_MPS } else { 0.0 };
                TrainConfig {
                    epochs: 1,
                    net: NetConfig {
                        members,
                        cell,
                        modes,
                        speed_floor_mps,
                        still_mode: modes > 1,
                        ..Default::default()
                    },
                    ..TrainConfig::ensemble(members, crate::forecast::DEFAULT_Q)
                }
                .check()
            })
            .collect::<Result<_, _>>()?;
        let mut times: Vec<Vec<f64>> = vec![Vec::new(); configs.len()];
        for round in 0..6 {
            for (cfg, t) in configs.iter().zip(&mut times) {
                let start = Instant::now();
                train(cfg, &windows, &[], false, |_| true)?;
                if round > 0 {
                    t.push(start.elapsed().as_secs_f64());
                }
            }
        }
        for (slot, mut t) in times.into_iter().enumerate() {
            t.sort_by(f64::total_cmp);
            train_rate[slot] = Some(windows.len() as f64 / t[t.len() / 2]);
        }
    }
    let (mut b1, mut b256, mut b256_k6, mut hdr, mut hdr_reference) = (None, None, None, None, None);
    if part != Part::Train {
        let sensing = Sensing::new(crate::forecast::DEFAULT_Q, RLevel::DEFAULT, 1)?;
        let obs: Vec<_> = windows.iter().take(256).map(|w| sensing.observe(w)).collect();
        let speed_floor_mps = crate::model::network::DEFAULT_SPEED_FLOOR_MPS;
        let k6 = NetConfig { members: 3, cell, modes: 6, speed_floor_mps, still_mode: true, ..Default::default() };
        let f6 = NetworkForecaster::new(Params::init(k6, &[1, 2, 3]), Method::Ensemble, "ensemble", 0);
        b256_k6 = Some(
            median_seconds(5, || {
                std::hint::black_box(f6.forecast_batch(&obs));
            }) / 256.0
                * 1e3,
        );
        let dropout = NetConfig { members: 1, cell, modes: 6, speed_floor_mps, still_mode: true, ..Default::default() };
        let method = Method::Dropout { p: 0.5, passes: 30 };
        let fd = NetworkForecaster::new(Params::init(dropout, &[4]), method, "dropout", 0);
        let forecasts = fd.forecast_batch(&obs[..16]);
        let time_levels = |level: fn(&[crate::modes::Component], usize, [f64; 2], u64) -> f64| {
            median_seconds(3, || {
                for (f, w) in forecasts.iter().zip(&windows) {
                    for (k, truth) in w.future().iter().enumerate() {
                        std::hint::black_box(level(&f.components, k, *truth, k as u64));
                    }
                }
            }) / forecasts.len() as f64
                * 1e3
        };
        hdr = Some(time_levels(crate::modes::hdr_level));
        hdr_reference = Some(time_levels(crate::modes::hdr_level_reference));
        let params = Params::init(NetConfig { members: 3, cell, ..Default::default() }, &[1, 2, 3]);
        let f = NetworkForecaster::new(params, Method::Ensemble, "ensemble", 0);
        b1 = Some(
            median_seconds(5, || {
                for o in obs.iter().take(200) {
                    std::hint::black_box(f.forecast(o));
                }
            }) / 200.0
                * 1e3,
        );
        b256 = Some(
            median_seconds(5, || {
                std::hint::black_box(f.forecast_batch(&obs));
            }) / 256.0
                * 1e3,
        );
    }
    let mut stream_p99 = None;
    if part != Part::Train {
        let params = Params::init(NetConfig { members: 3, cell, ..Default::default() }, &[1, 2, 3]);
        let f = NetworkForecaster::new(params, Method::Ensemble, "ensemble", 0);
        let sensing = Sensing::new(crate::forecast::DEFAULT_Q, RLevel::DEFAULT, 1)?;
        let mut streamer = crate::stream::Streamer::new(std::sync::Arc::new(f), sensing, "bench");
        let mut times = Vec::new();
        // 60 s of 50 agents walking at 1.3 m/s on headings of their own, one agent
        // starting in each of the first four 0.1 s frames in turn.
        for frame in 0..600 {
            let t = frame as f64 * 0.1;
            let samples: Vec<(String, [f64; 2])> = (0..50)
                .filter(|a| frame >= a % 4)
                .map(|a| {
                    let h = a as f64 * 0.37;
                    (a.to_string(), [1.3 * t * h.cos() + a as f64, 1.3 * t * h.sin()])
                })
                .collect();
            let started = std::time::Instant::now();
            std::hint::black_box(streamer.frame(t, &samples));
            times.push(started.elapsed().as_secs_f64() * 1e3);
        }
        // Once every agent has its first window (after 8 grid points, 3.2 s).
        let mut steady: Vec<f64> = times[40..].to_vec();
        steady.sort_by(f64::total_cmp);
        stream_p99 = Some(steady[(steady.len() as f64 * 0.99).ceil() as usize - 1]);
    }
    let flops = Network::new(NetConfig { cell, ..Default::default() }).training_flops_per_window() as f64;
    Ok(BenchReport {
        threads,
        cell,
        train_windows_per_s_m1: train_rate[0],
        train_windows_per_s_m3: train_rate[1],
        train_windows_per_s_m1_k3: train_rate[2],
        train_windows_per_s_m1_k6: train_rate[3],
        train_windows_per_s_m1_k12: train_rate[4],
        train_windows_per_s_m1_k20: train_rate[5],
        train_epoch_ratio_k6_over_k1: train_rate[0].zip(train_rate[3]).map(|(k1, k6)| k1 / k6),
        infer_ms_per_window_m3_k6_b256: b256_k6,
        infer_ms_per_window_m3_b1: b1,
        hdr_ms_per_window_k180: hdr,
        hdr_ms_per_window_k180_reference: hdr_reference,
        hdr_speedup_k180: hdr.zip(hdr_reference).map(|(h, r)| r / h),
        infer_ms_per_window_m3_b256: b256,
        train_gflops_m1: train_rate[0].map(|r| r * flops / 1e9),
        stream_p99_ms_50_agents: stream_p99,
        pedcast_version: env!("CARGO_PKG_VERSION"),
    })
}

pub fn run(args: &BenchArgs) -> Result<(), Error> {
    if !(1..=super::eval::MAX_THREADS).contains(&args.threads) {
        return Err(ParamError::Invalid(format!(
            "--threads must be 1 to {}, got {}",
            super::eval::MAX_THREADS,
            args.threads
        ))
        .into());
    }
    // Read by the kernels' thread pool when it starts, which is after this point.
    std::env::set_var("RAYON_NUM_THREADS", args.threads.to_string());
    let report = measure(args.threads, args.part, args.cell.into())?;
    match args.format {
        Format::Json => {
            let text = serde_json::to_string_pretty(&report).map_err(|e| Error::io("<stdout>", e.into()))?;
            println!("{text}");
        }
        Format::Table | Format::Csv => {
            let num = |v: Option<f64>, digits: usize| v.map_or("-".to_string(), |v| format!("{v:.digits$}"));
            let rows = [
                ("train_windows_per_s_m1", num(report.train_windows_per_s_m1, 0), "windows/s"),
                ("train_windows_per_s_m3", num(report.train_windows_per_s_m3, 0), "windows/s"),
                ("train_windows_per_s_m1_k3", num(report.train_windows_per_s_m1_k3, 0), "windows/s"),
                ("train_windows_per_s_m1_k6", num(report.train_windows_per_s_m1_k6, 0), "windows/s"),
                ("train_windows_per_s_m1_k12", num(report.train_windows_per_s_m1_k12, 0), "windows/s"),
                ("train_windows_per_s_m1_k20", num(report.train_windows_per_s_m1_k20, 0), "windows/s"),
                ("train_epoch_ratio_k6_over_k1", num(report.train_epoch_ratio_k6_over_k1, 3), "x"),
                ("infer_ms_per_window_m3_b1", num(report.infer_ms_per_window_m3_b1, 4), "ms"),
                ("infer_ms_per_window_m3_b256", num(report.infer_ms_per_window_m3_b256, 4), "ms"),
                ("infer_ms_per_window_m3_k6_b256", num(report.infer_ms_per_window_m3_k6_b256, 4), "ms"),
                ("hdr_ms_per_window_k180", num(report.hdr_ms_per_window_k180, 3), "ms"),
                ("hdr_ms_per_window_k180_reference", num(report.hdr_ms_per_window_k180_reference, 3), "ms"),
                ("hdr_speedup_k180", num(report.hdr_speedup_k180, 2), "x"),
                ("train_gflops_m1", num(report.train_gflops_m1, 1), "GFLOP/s"),
                ("stream_p99_ms_50_agents", num(report.stream_p99_ms_50_agents, 3), "ms"),
                ("threads", report.threads.to_string(), ""),
                ("cell", report.cell.to_string(), ""),
            ];
            let sep = if args.format == Format::Csv { "," } else { "  " };
            for (k, v, unit) in rows {
                if args.format == Format::Csv {
                    println!("{k}{sep}{v}");
                } else {
                    println!("{k:<32}{sep}{v:>10} {unit}");
                }
            }
        }
    }
    Ok(())
}
