//! `pedcast forecast`: forecasts as data. The same sources, model, R level and seed as
//! `pedcast eval`, one record per window: JSON lines, or CSV with the same fields
//! flattened. The metrics of these forecasts are eval's for the same arguments.

use super::eval::CombineArg;
use super::SourceArg;
use crate::data::{DataDir, Protocol, Window};
use crate::error::{Check, Error, ParamError};
use crate::filter::{RLevel, RLevelChoice};
use crate::forecast::mcap_out::ForecastsMcap;
pub use crate::forecast::record::{ForecastRecord, ModeRecord};
use crate::forecast::{ModelKind, Pipeline, DEFAULT_NOISE_SEED};
use crate::request::ForecastRequest;
use clap::Args;
use std::io::Write;
use std::path::PathBuf;

/// How `pedcast forecast` writes its records.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RecordFormat {
    /// One JSON object per line.
    Jsonl,
    /// A header and one row per window, the arrays flattened (`mean_1_x`, ...).
    Csv,
}

#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct ForecastArgs {
    /// The forecaster: ensemble, dropout (trained models: DATA_DIR/models/ or shipped), kf or cv.
    #[arg(long)]
    pub model: ModelKind,
    /// Use this model file (NAME.json with NAME.safetensors) instead of the scene's own model.
    #[arg(long)]
    pub model_file: Option<PathBuf>,
    /// Scenes (comma-separated or all): ETH/UCY scenes, VRU behaviours or scenario names.
    #[arg(long, default_value = "all")]
    pub scene: String,
    #[arg(long, value_enum, default_value_t = SourceArg::EthUcy)]
    pub source: SourceArg,
    /// The user's own CSV tracks (a file or a folder) instead of --source.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    #[command(flatten)]
    pub bag: super::BagArgs,
    /// Sensor noise level the filter is told, in percent (0 to 20), or auto.
    #[arg(long, default_value_t = RLevelChoice::Fixed(RLevel::DEFAULT))]
    pub r_level: RLevelChoice,
    /// Level (percent) of the simulated noise when it is not the told level.
    #[arg(long)]
    pub sim_r_level: Option<RLevel>,
    #[arg(long, default_value = "loo")]
    pub protocol: Protocol,
    /// Windows by index in each scene's test windows: `0..50`, `3,7,10..20` (default all).
    #[arg(long)]
    pub windows: Option<String>,
    /// Only the windows of these pedestrian ids (comma-separated).
    #[arg(long)]
    pub tracks: Option<String>,
    /// Only the windows whose last observed second of the scene is in A..B (half-open;
    /// `60..120`, `60..`, `..30`): a stretch of the scene with every pedestrian in it.
    #[arg(long, value_name = "A..B")]
    pub time: Option<String>,
    /// Base seed of the simulated measurement noise.
    #[arg(long, default_value_t = DEFAULT_NOISE_SEED)]
    pub seed: u64,
    /// Use this process noise q instead of the maximum-likelihood fit.
    #[arg(long)]
    pub q: Option<f64>,
    #[arg(long, value_enum, default_value_t = RecordFormat::Jsonl)]
    pub format: RecordFormat,
    /// Combine the network with the filter: none, or online (as `pedcast eval --combine`).
    #[arg(long, value_enum, default_value_t = CombineArg::None)]
    pub combine: CombineArg,
    /// Learning rate eta of --combine online.
    #[arg(long)]
    pub combine_eta: Option<f64>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Add N paths drawn from each forecast's mixture to its record (`samples`, seeded
    /// by the window, as `pedcast eval --samples` draws them).
    #[arg(long, default_value_t = 0)]
    pub samples: usize,
    /// Write to FILE instead of standard output, whole or not at all: FILE.mcap is an
    /// MCAP file with a channel /pedcast/forecasts (json, one message per forecast at
    /// its last observed sample's time); another name gets --format's lines.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// With --mcap and --out FILE.mcap: copy the input bag's channels and messages into
    /// FILE too, so that one file shows the people and their forecasts.
    #[arg(long)]
    pub copy_input: bool,
}

/// Whether `path` names an MCAP output (`.mcap`).
pub fn is_mcap(path: &std::path::Path) -> bool {
    path.extension().is_some_and(|x| x.eq_ignore_ascii_case("mcap"))
}

pub fn run(dir: &DataDir, args: &ForecastArgs) -> Result<(), Error> {
    let request = ForecastRequest {
        source: args.source.into(),
        scene: args.scene.clone(),
        csv: args.csv.clone(),
        mcap: args.bag.mcap.clone(),
        topic: args.bag.topic.clone(),
        protocol: args.protocol,
        model_file: args.model_file.clone(),
        combine: args.combine.into(),
        combine_eta: args.combine_eta,
        r_level: args.r_level,
        sim_r_level: args.sim_r_level,
        seed: args.seed,
        q: args.q,
        windows: args.windows.clone(),
        tracks: args.tracks.clone(),
        time: args.time.clone(),
        // A user's tracks to their ends: the latest window is the one wanted most.
        to_end: true,
        ..ForecastRequest::new(args.model)
    }
    .check()?;
    super::eval::check_threads(args.threads)?;
    crate::modes::check_samples(args.samples)?;
    let threads = crate::job::workers(args.threads);
    let models_dir = dir.root.join("models");
    let mcap_out = args.out.as_deref().filter(|p| is_mcap(p));
    if args.copy_input && (args.bag.mcap.is_none() || mcap_out.is_none()) {
        return Err(ParamError::Invalid(
            "--copy-input copies an --mcap input into an --out FILE.mcap: give both".into(),
        )
        .into());
    }
    if mcap_out.is_some() && args.format == RecordFormat::Csv {
        return Err(ParamError::Invalid(
            "--format csv has no effect with --out FILE.mcap, whose messages are JSON: drop it".into(),
        )
        .into());
    }
    if let Some(out) = mcap_out {
        check_not_input(out, args.bag.mcap.as_deref(), "--out")?;
    }
    if let Some(out) = mcap_out {
        let file = ForecastsMcap::create(out)?;
        let mut messages = Vec::new();
        each_record(dir, &request, args, threads, &models_dir, |record| {
            messages.push(crate::forecast::mcap_out::message_of(&record));
            Ok(())
        })?;
        let copy = if args.copy_input { args.bag.mcap.as_deref() } else { None };
        return file.write_all(messages, copy);
    }
    match &args.out {
        Some(path) => {
            crate::atomic::check_output_file(path)?;
            crate::atomic::write_atomic(path, |tmp| {
                let mut file = std::fs::File::create(tmp).map_err(|e| Error::io(tmp, e))?;
                write_lines(dir, &request, args, threads, &models_dir, &mut file, path)
            })
        }
        None => {
            write_lines(dir, &request, args, threads, &models_dir, &mut std::io::stdout().lock(), "<stdout>".as_ref())
        }
    }
}

/// Refuses an MCAP output (given with `flag`) that is the input bag: its file, or a file
/// in its folder (both existing).
pub(super) fn check_not_input(out: &std::path::Path, bag: Option<&std::path::Path>, flag: &str) -> Result<(), Error> {
    let same = |input: &std::path::Path| matches!((out.canonicalize(), input.canonicalize()), (Ok(o), Ok(i)) if o == i || o.starts_with(&i));
    match bag {
        Some(input) if same(input) => Err(Error::data(out, format!("is the input bag: give {flag} another file"))),
        _ => Ok(()),
    }
}

/// The records as --format's lines to `sink`.
fn write_lines(
    dir: &DataDir,
    request: &ForecastRequest,
    args: &ForecastArgs,
    threads: usize,
    models_dir: &std::path::Path,
    sink: &mut dyn Write,
    name: &std::path::Path,
) -> Result<(), Error> {
    let error = |e: &dyn std::fmt::Display| Error::io(name, std::io::Error::other(e.to_string()));
    let mut out = std::io::BufWriter::new(sink);
    let csv = match args.format {
        RecordFormat::Csv => {
            let mut w = csv::Writer::from_writer(Vec::new());
            w.write_record(ForecastRecord::csv_header()).map_err(|e| error(&e))?;
            out.write_all(&w.into_inner().map_err(|e| error(&e))?).map_err(|e| error(&e))?;
            true
        }
        RecordFormat::Jsonl => false,
    };
    each_record(dir, request, args, threads, models_dir, |record| {
        if csv {
            let mut line = csv::Writer::from_writer(Vec::new());
            line.write_record(record.csv_row()).map_err(|e| error(&e))?;
            out.write_all(&line.into_inner().map_err(|e| error(&e))?).map_err(|e| error(&e))
        } else {
            serde_json::to_writer(&mut out, &record).map_err(|e| error(&e))?;
            out.write_all(b"\n").map_err(|e| error(&e))
        }
    })?;
    out.flush().map_err(|e| error(&e))
}

/// Calls `each` with every window's record, in the request's order.
fn each_record(
    dir: &DataDir,
    request: &ForecastRequest,
    args: &ForecastArgs,
    threads: usize,
    models_dir: &std::path::Path,
    mut each: impl FnMut(ForecastRecord) -> Result<(), Error>,
) -> Result<(), Error> {
    for g in request.groups(dir, false)? {
        let sensing = super::sensing_of(request, &g)?;
        let (forecaster, label) = request.forecaster(models_dir, &g, &sensing, threads)?;
        // Block by block, as eval: memory is bounded by the block, not by the input.
        let selection = request.selection(g.len())?;
        for (first, windows) in g.blocks() {
            let chosen: Vec<Window> = windows
                .into_iter()
                .enumerate()
                .filter(|(j, w)| selection.keeps(first + j, w))
                .map(|(_, w)| w)
                .collect();
            Pipeline::new(forecaster.as_ref(), &sensing).threads(threads).for_each(&chosen, |_, w, o, f| {
                each(ForecastRecord::new(w, f, &label).with_samples(f, args.samples, o.id))
            })?;
        }
    }
    Ok(())
}
