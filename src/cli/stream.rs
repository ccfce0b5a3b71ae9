//! `pedcast stream`: live tracks in, forecasts out. Each input line is one JSON object,
//! `{"t": 12.4, "agents": [{"id": "7", "x": 1.2, "y": 3.4}, ...]}` (seconds, metres).
//! Each agent's samples are resampled to 0.4 s from its first sample by linear
//! interpolation, as a user CSV is (a gap over 0.5 s ends a run of samples); once a run
//! has 8 samples, and at every 0.4 s grid point after, the agent's window is forecast.
//! The forecasts due at one input line are made in one batch and written at once, one
//! JSON object per forecast in `pedcast forecast`'s format (no `truth`) with
//! `latency_ms`. A malformed line gets one line on stderr and the stream goes on; a
//! sample going back in time or not finite is refused for its agent only.
//!
//! `--combine online` weights the network with the filter per horizon step, the weights
//! learning from each agent's own later samples ([`crate::combine`]); `--calibration
//! online` then scales the regions by adaptive conformal inference the same way.
//! `--record FILE.rrd` saves the live scene, and `--connect` also draws it in a Rerun
//! viewer as it comes ([`crate::record::live`]).

use super::eval::CombineArg;
use crate::error::{Check, Error, ParamError};
use crate::filter::{RLevel, RLevelChoice};
use crate::forecast::mcap_out::ForecastsMcap;
use crate::forecast::record::ForecastRecord;
use crate::forecast::{Forecaster, ModelKind, Sensing, DEFAULT_NOISE_SEED};
use crate::model::store::{describe, load_network, ModelScope};
use crate::record::live::LiveScene;
use crate::stream::{Frame, Streamer};
use clap::Args;
use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Debug, Args)]
pub struct StreamArgs {
    /// ensemble, dropout (the all-scene models, as for user CSV tracks), kf or cv.
    #[arg(long)]
    pub model: ModelKind,
    /// Sensor noise level the filter is told, in percent (0 to 20), or auto: estimated
    /// with q from the windows seen so far (at 32 windows, then each time their number
    /// doubles, up to 2048; the default level until the first estimate).
    #[arg(long, default_value_t = RLevelChoice::Fixed(RLevel::DEFAULT))]
    pub r_level: RLevelChoice,
    /// The input, JSON lines (default: standard input).
    #[arg(long = "in", value_name = "FILE")]
    pub input: Option<PathBuf>,
    /// The output, JSON lines (default: standard output).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// The input's people from a robot log instead of --in: the bag's messages in order,
    /// as stream lines (each message's people at their stamp).
    #[command(flatten)]
    pub bag: super::BagArgs,
    /// Also write the forecasts to an MCAP file (channel /pedcast/forecasts, as
    /// `pedcast forecast --out FILE.mcap`), whole when the stream ends (its end, or
    /// Ctrl-C).
    #[arg(long, value_name = "FILE.mcap")]
    pub out_mcap: Option<PathBuf>,
    /// The scene the agents' windows are named under (their file is SCENE.csv, so that a
    /// CSV replayed as a stream names its windows as `pedcast forecast --csv` does).
    #[arg(long, default_value = "stream")]
    pub scene: String,
    /// Recalibration of the regions along the stream: none; online (adaptive conformal
    /// inference on the 1-sigma predictive region, per horizon step, updated as each
    /// step's truth arrives: the agent's own sample 0.4 s (h + 1) later).
    #[arg(long, value_enum, default_value_t = StreamCalibration::None)]
    pub calibration: StreamCalibration,
    /// Step size gamma of --calibration online.
    #[arg(long)]
    pub aci_gamma: Option<f64>,
    /// Combine the network with the filter: none; online (per horizon step, a weight
    /// on each, the forecast their mixture, the weight updated by exponentiated gradient
    /// on the squared error as each step's truth arrives from the agent's own samples).
    #[arg(long, value_enum, default_value_t = CombineArg::None)]
    pub combine: CombineArg,
    /// Learning rate eta of --combine online.
    #[arg(long)]
    pub combine_eta: Option<f64>,
    /// Save the live scene as a Rerun recording (must end in .rrd); written atomically
    /// when the stream ends (its end, or Ctrl-C).
    #[arg(long, value_name = "FILE.rrd")]
    pub record: Option<PathBuf>,
    /// Also draw the live scene in a running Rerun viewer: alone, one on this machine,
    /// or the URL given; without --record the scene is saved to a recording too.
    #[arg(long, num_args = 0..=1, default_missing_value = crate::record::DEFAULT_VIEWER_URL, value_name = "URL")]
    pub connect: Option<String>,
}

/// Where `--connect` saves the live scene when no `--record` is given.
pub const DEFAULT_STREAM_RECORDING: &str = "recordings/stream.rrd";

/// `pedcast stream --calibration`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum StreamCalibration {
    None,
    Online,
}

impl Check for StreamArgs {
    fn problems(&self) -> Result<(), ParamError> {
        let ignored = |flag: &str, why: &str| Err(ParamError::Invalid(format!("{flag} has no effect {why}: drop it")));
        if let Some(g) = self.aci_gamma {
            if self.calibration != StreamCalibration::Online {
                return ignored("--aci-gamma", "without --calibration online");
            }
            if !(g > 0.0 && g <= 1.0) {
                return Err(ParamError::Invalid(format!("--aci-gamma must be in (0, 1], got {g}")));
            }
        }
        if let Some(eta) = self.combine_eta {
            if self.combine != CombineArg::Online {
                return ignored("--combine-eta", "without --combine online");
            }
            if !(eta.is_finite() && eta > 0.0) {
                return Err(ParamError::Invalid(format!("--combine-eta must be a number above 0, got {eta}")));
            }
        }
        if self.combine == CombineArg::Online && self.model.net().is_none() {
            return Err(ParamError::Invalid(format!(
                "--combine online weights a network with the filter; --model {} is no network: give --model ensemble or dropout",
                self.model
            )));
        }
        Ok(())
    }
}

/// The stream's forecaster (a baseline, or the all-scene network) and its provenance
/// label.
fn stream_forecaster(dir: &crate::data::DataDir, model: ModelKind) -> Result<(Arc<dyn Forecaster>, String), Error> {
    Ok(match model.baseline() {
        Some(f) => {
            let name = f.name().to_string();
            (f.into(), name)
        }
        None => {
            let kind = model.net().ok_or_else(|| ParamError::Invalid("--model has no network".into()))?;
            let (f, _, origin) = load_network(&dir.root.join("models"), ModelScope::AllScenes, kind)?;
            let label = describe(&ModelScope::AllScenes.model_name(kind), &f, &origin);
            (Arc::new(f), label)
        }
    })
}

/// The streamer the checked flags ask for: online combination, then online
/// recalibration.
fn build_streamer(args: &StreamArgs, forecaster: Arc<dyn Forecaster>, sensing: Sensing) -> Streamer {
    let mut streamer = Streamer::new(forecaster, sensing, &args.scene);
    if args.r_level == RLevelChoice::Auto {
        streamer = streamer.with_auto_noise();
    }
    if args.combine == CombineArg::Online {
        streamer = streamer.with_online_combination(args.combine_eta.unwrap_or(crate::combine::DEFAULT_ETA));
    }
    if args.calibration == StreamCalibration::Online {
        streamer = streamer.with_online_calibration(args.aci_gamma.unwrap_or(crate::metrics::DEFAULT_ACI_GAMMA));
    }
    streamer
}

/// A bag's people as stream lines: one per message and stamp, in the bag's order.
fn bag_lines(path: &std::path::Path, topic: Option<&str>) -> Result<Vec<u8>, Error> {
    let bag = crate::data::bag::read_bag(path, topic)?;
    let mut out = Vec::new();
    for (_, people) in &bag.messages {
        // One line per stamp (a MarkerArray's markers each have their own), in time order.
        let mut stamps: Vec<f64> = people.iter().map(|s| s.t).collect();
        stamps.sort_by(f64::total_cmp);
        stamps.dedup();
        for t in stamps {
            let agents: Vec<serde_json::Value> = people
                .iter()
                .filter(|s| s.t == t)
                .map(|s| serde_json::json!({"id": s.id, "x": s.xy[0], "y": s.xy[1]}))
                .collect();
            serde_json::to_writer(&mut out, &serde_json::json!({"t": t, "agents": agents})).expect("JSON to memory");
            out.push(b'\n');
        }
    }
    Ok(out)
}

/// How often the stream, waiting for input, looks at Ctrl-C.
const INPUT_TICK: std::time::Duration = std::time::Duration::from_millis(50);

/// Lines of `reader` (each with its `\n`), read on a thread of their own and handed
/// over a few at a time (the channel holds 64, so a fast input waits for the stream
/// rather than filling memory). The channel closes at the end of the input, after an
/// error is sent; a thread still blocked on a read ends with the process.
fn read_lines_on_a_thread(mut reader: Box<dyn BufRead + Send>) -> std::sync::mpsc::Receiver<std::io::Result<Vec<u8>>> {
    let (tx, rx) = std::sync::mpsc::sync_channel(64);
    std::thread::spawn(move || loop {
        let mut bytes = Vec::new();
        match reader.read_until(b'\n', &mut bytes) {
            Ok(0) => break,
            Ok(_) => {
                if tx.send(Ok(bytes)).is_err() {
                    break;
                }
            }
            Err(e) => {
                let _ = tx.send(Err(e));
                break;
            }
        }
    });
    rx
}

pub fn run(dir: &crate::data::DataDir, args: &StreamArgs) -> Result<(), Error> {
    args.problems()?;
    let (forecaster, label) = stream_forecaster(dir, args.model)?;
    let q = crate::source::external_q(dir)?;
    let told = match args.r_level {
        RLevelChoice::Fixed(r) => r,
        RLevelChoice::Auto => RLevel::DEFAULT,
    };
    let sensing = Sensing::new(q, told, DEFAULT_NOISE_SEED)?;
    if args.input.is_some() && args.bag.mcap.is_some() {
        return Err(ParamError::Invalid("--in and --mcap both name the input: give one".into()).into());
    }
    let input_name = match (&args.input, &args.bag.mcap) {
        (Some(p), _) | (None, Some(p)) => p.display().to_string(),
        (None, None) => "<stdin>".to_string(),
    };
    let reader: Box<dyn BufRead + Send> = match (&args.input, &args.bag.mcap) {
        (Some(p), _) => Box::new(std::io::BufReader::new(std::fs::File::open(p).map_err(|e| Error::io(p, e))?)),
        (None, Some(bag)) => Box::new(std::io::Cursor::new(bag_lines(bag, args.bag.topic.as_deref())?)),
        (None, None) => Box::new(std::io::BufReader::new(std::io::stdin())),
    };
    let mut mcap_out = match &args.out_mcap {
        Some(p) if !crate::cli::forecast::is_mcap(p) => {
            return Err(
                ParamError::Invalid(format!("--out-mcap {}: give a file name ending in .mcap", p.display())).into()
            )
        }
        Some(p) => {
            crate::cli::forecast::check_not_input(p, args.bag.mcap.as_deref(), "--out-mcap")?;
            Some(ForecastsMcap::create(p)?)
        }
        None => None,
    };
    let out_name = args.out.clone().unwrap_or_else(|| PathBuf::from("<stdout>"));
    let mut out: Box<dyn Write> = match &args.out {
        Some(p) => Box::new(std::io::BufWriter::new(std::fs::File::create(p).map_err(|e| Error::io(p, e))?)),
        None => Box::new(std::io::BufWriter::new(std::io::stdout())),
    };
    let mut streamer = build_streamer(args, forecaster, sensing);
    let label = match args.combine {
        CombineArg::Online => format!("{label} with kf, weighted online"),
        CombineArg::None => label,
    };
    let record = args.record.clone().or_else(|| args.connect.as_ref().map(|_| PathBuf::from(DEFAULT_STREAM_RECORDING)));
    let mut live = match &record {
        Some(path) => {
            Some(LiveScene::create(path, args.connect.as_deref(), &label, &args.r_level.to_string(), &args.scene)?)
        }
        None => None,
    };
    // Ctrl-C ends the stream at once, also while it waits for input that does not come
    // (a pipe that stays open): the input is read on a thread of its own, and the loop
    // waits for its lines a tick at a time, so that it sees the stop between ticks and
    // writes what is due and finishes the recording whole.
    let stop = crate::job::ctrl_c().cloned().unwrap_or_default();
    let lines = read_lines_on_a_thread(reader);
    for n in 1.. {
        let bytes = loop {
            if stop.is_cancelled() {
                break None;
            }
            match lines.recv_timeout(INPUT_TICK) {
                Ok(read) => break Some(read.map_err(|e| Error::io(&input_name, e))?),
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => continue,
                // The input ended.
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break None,
            }
        };
        let Some(bytes) = bytes else { break };
        // A corrupt line is one line on stderr, like any malformed line; the stream goes on.
        let Ok(line) = std::str::from_utf8(&bytes) else {
            eprintln!(
                "error: {input_name}:{n}: not UTF-8 text: the line is skipped (save or send the stream as UTF-8)"
            );
            continue;
        };
        let line = line.trim_end_matches(['\n', '\r']).to_string();
        if line.trim().is_empty() {
            continue;
        }
        let started = std::time::Instant::now();
        let frame = match Frame::parse(&line) {
            Ok(f) => f,
            Err(e) => {
                eprintln!("error: {input_name}:{n}: not a stream line ({e}): give {{\"t\": seconds, \"agents\": [{{\"id\": ..., \"x\": ..., \"y\": ...}}]}}");
                continue;
            }
        };
        let samples = frame.samples();
        let (due, refused) = streamer.frame(frame.t, &samples);
        for why in refused {
            eprintln!("error: {input_name}:{n}: {why}");
        }
        if let Some(warning) = streamer.take_warning() {
            eprintln!("warning: {input_name}:{n}: {warning}");
        }
        let latency_ms = started.elapsed().as_secs_f64() * 1e3;
        if let Some(scene) = live.as_mut() {
            scene.frame(frame.t, &due, latency_ms)?;
        }
        if due.is_empty() {
            continue;
        }
        for (w, f) in &due {
            let record = ForecastRecord::live(w, f, &label);
            let mut v = serde_json::to_value(&record).map_err(|e| Error::io(&out_name, e.into()))?;
            v["latency_ms"] = serde_json::json!((latency_ms * 1e3).round() / 1e3);
            v["r_level"] = serde_json::json!(streamer.sensing().r_level.percent());
            serde_json::to_writer(&mut out, &v).map_err(|e| Error::io(&out_name, e.into()))?;
            out.write_all(b"\n").map_err(|e| Error::io(&out_name, e))?;
            if let Some(file) = mcap_out.as_mut() {
                file.add(record.t, &v)?;
            }
        }
        out.flush().map_err(|e| Error::io(&out_name, e))?;
    }
    out.flush().map_err(|e| Error::io(&out_name, e))?;
    if let Some(file) = mcap_out {
        file.finish()?;
    }
    if let Some(scene) = live {
        let path = scene.finish()?;
        eprintln!("recorded the live scene to {}", path.display());
    }
    if stop.is_cancelled() {
        return Err(Error::Interrupted("the forecasts above were written, and the recording is whole".into()));
    }
    Ok(())
}
