//! `pedcast train`: trains an ensemble or an MC-dropout network on one scene's
//! training split (or on all five scenes' whole recordings), with a progress bar, and
//! writes the model atomically to `DATA_DIR/models/NAME` or `--out`.

use crate::calibration::{check_sensing, fit_shrink, fit_shrink_parts};
use crate::data::{fnv1a, DataDir, Protocol, Scene, Split, Track, Window, FNV_OFFSET};
use crate::error::{Check, Checked};
use crate::error::{Error, ParamError};
use crate::filter::Sampler;
use crate::forecast::{fit_q_on_tracks, DEFAULT_Q};
use crate::model::features::ExampleRecipe;
use crate::model::file::MemberOf;
use crate::model::file::{save, ModelSettings, FORMAT_VERSION};
use crate::model::forecaster::{Method, NetworkForecaster, SensingCheck, Shrink};
use crate::model::layers::CellKind;
use crate::model::network::{NetConfig, Params};
use crate::model::store::{load_network, ModelScope, NetKind};
use crate::model::train::{
    check_network_sizes, ensemble_val_nll, train, train_member, EpochReport, Stopping, TrainConfig,
};
use crate::record::{training, Recording};
use clap::{Args, ValueEnum};
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SamplerArg {
    Cts,
    Ffbs,
}

#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct TrainArgs {
    #[arg(long, value_enum)]
    pub model: NetArg,
    /// The held-out scene (eth, hotel, univ, zara1, zara2), or all: the whole
    /// recordings of all five scenes, one in ten pedestrians held out for validation.
    #[arg(long)]
    pub scene: String,
    #[arg(long, default_value = "loo")]
    pub protocol: Protocol,
    /// Ensemble members (1 to 10).
    #[arg(long, default_value_t = 3)]
    pub members: usize,
    /// Dropout probability.
    #[arg(long, default_value_t = 0.5)]
    pub p: f64,
    /// MC-dropout passes at inference.
    #[arg(long, default_value_t = 30)]
    pub passes: usize,
    #[arg(long, default_value_t = 150)]
    pub epochs: usize,
    /// Epochs without a better validation NLL before stopping.
    #[arg(long, default_value_t = 10)]
    pub patience: usize,
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Multiply the learning rate by this after every epoch without a better validation NLL.
    #[arg(long, default_value_t = 1.0)]
    pub lr_plateau_factor: f64,
    #[arg(long, default_value_t = 0.5)]
    pub beta: f64,
    #[arg(long, default_value_t = 1.0)]
    pub sensing_weight: f64,
    #[arg(long, value_enum, default_value_t = SamplerArg::Cts)]
    pub sampler: SamplerArg,
    #[arg(long, default_value_t = 32)]
    pub embed: usize,
    #[arg(long, default_value_t = 64)]
    pub hidden: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Use this process noise q instead of the maximum-likelihood fit on the training tracks.
    #[arg(long)]
    pub q: Option<f64>,
    /// Validation windows used for early stopping: at most this many, evenly spaced
    /// (0: all).
    #[arg(long, default_value_t = 2000)]
    pub val_windows: usize,
    /// Where to write the model (NAME.json + NAME.safetensors); default
    /// DATA_DIR/models/PROTOCOL-SCENE-KIND.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also record the run (loss, validation NLL, sensing MSE per epoch and member) to this .rrd.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Training noise: matched (the paper's: white noise at the filter's assumed level)
    /// or robust (per window matched, clean, weaker or stronger white, or correlated
    /// AR(1) noise, the filter told the drawn level regardless).
    #[arg(long, value_enum, default_value_t = NoiseArg::Matched)]
    pub noise: NoiseArg,
    /// Fraction of examples fed the filter's means (as at test time) instead of a
    /// sampled trajectory.
    #[arg(long, default_value_t = 0.0)]
    pub mean_inputs: f64,
    /// Mirror half of the training windows.
    #[arg(long)]
    pub mirror: bool,
    /// Fraction of the walking training windows made into starts (standing for the 8
    /// observed samples, then walking the window's first 12 steps).
    #[arg(long, default_value_t = 0.0)]
    pub starts: f64,
    /// Rescale training windows about their last observed position by a log-uniform
    /// factor in LO..HI (e.g. 0.5..2.5).
    #[arg(long)]
    pub scale: Option<String>,
    /// With --modes above 1: train the first N epochs winner-takes-all (each window's
    /// gradient to the mode whose mean path lies closest to it), then on the mixture NLL.
    #[arg(long, default_value_t = 0)]
    pub wta_epochs: usize,
    /// With --modes above 1: add this weight times the distance of the mixture's mean from
    /// the truth (m per step, the ADE's error) to the mixture NLL, so that the moment mean
    /// is trained for the ADE too.
    #[arg(long, default_value_t = 0.0)]
    pub mean_weight: f64,
    /// Draw every training example anew each epoch.
    #[arg(long)]
    pub redraw: bool,
    /// Scene balance of the batches, 0 (none) to 1 (every scene equally often).
    #[arg(long, default_value_t = 0.0)]
    pub scene_balance: f64,
    /// Feed the network the filter's normalised innovation at each observed step.
    #[arg(long)]
    pub nis_input: bool,
    /// Do not fit the shrink toward the filter after training.
    #[arg(long)]
    pub no_shrink: bool,
    /// How an ensemble's members stop: together (on the ensemble's validation NLL), or
    /// member (each trained alone on its own validation NLL, as --member trains one).
    /// Default: together (member with --member).
    #[arg(long, value_enum)]
    pub stopping: Option<StoppingArg>,
    /// Train only member I (0-based) of an ensemble of --of M members, each on its own
    /// schedule (--stopping member): one machine per member; `pedcast ensemble-merge`
    /// joins the M files into the ensemble that one `train --stopping member` makes.
    #[arg(long, value_name = "I", requires = "of")]
    pub member: Option<usize>,
    /// With --member: the ensemble's number of members.
    #[arg(long, value_name = "M", requires = "member", conflicts_with = "members")]
    pub of: Option<usize>,
    /// The recurrent cell of the encoder and the decoder.
    #[arg(long, value_enum, default_value_t = CellArg::Lstm)]
    pub cell: CellArg,
    /// Modes per member (K, 1 to 20): K weighted paths per forecast, trained on the
    /// path-level mixture NLL. 1 is the one-mode network.
    #[arg(long, default_value_t = 1)]
    pub modes: usize,
    /// With --modes above 1: the lower bound of the speed (m/s) that scales each mode's
    /// correction to constant velocity, so that a standing pedestrian's modes can move.
    #[arg(long, default_value_t = crate::model::network::DEFAULT_SPEED_FLOOR_MPS)]
    pub speed_floor: f64,
    /// With --modes above 1: mode 0 scaled by the observed speed alone (no floor), so
    /// that a standing pedestrian keeps a mode that stays put.
    #[arg(long)]
    pub still_mode: bool,
}

/// `--stopping`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum StoppingArg {
    Together,
    Member,
}

/// `--model`: the kind of network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum NetArg {
    Ensemble,
    Dropout,
}

impl From<NetArg> for NetKind {
    fn from(n: NetArg) -> Self {
        match n {
            NetArg::Ensemble => NetKind::Ensemble,
            NetArg::Dropout => NetKind::Dropout,
        }
    }
}

/// `--cell`: the recurrent cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum CellArg {
    Lstm,
    Gru,
}

impl From<CellArg> for CellKind {
    fn from(c: CellArg) -> Self {
        match c {
            CellArg::Lstm => CellKind::Lstm,
            CellArg::Gru => CellKind::Gru,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum NoiseArg {
    Matched,
    Robust,
}

/// `LO..HI` with 0 < LO <= HI.
fn parse_scale(s: &str) -> Result<[f64; 2], ParamError> {
    let bad = || ParamError::Invalid(format!("--scale takes LO..HI with 0 < LO <= HI (e.g. 0.5..2.5), got '{s}'"));
    let (lo, hi) = s.split_once("..").ok_or_else(bad)?;
    let (lo, hi): (f64, f64) = (lo.trim().parse().map_err(|_| bad())?, hi.trim().parse().map_err(|_| bad())?);
    if !(lo > 0.0 && hi >= lo && hi.is_finite()) {
        return Err(bad());
    }
    Ok([lo, hi])
}

/// FNV-1a over the windows' ids and positions.
pub fn fingerprint(windows: &[Window]) -> String {
    let mut h = FNV_OFFSET;
    for w in windows {
        h = fnv1a(h, w.id().as_bytes());
        for p in &w.xy {
            h = fnv1a(h, &p[0].to_le_bytes());
            h = fnv1a(h, &p[1].to_le_bytes());
        }
    }
    format!("{h:016x}")
}

/// The training settings of the command line, with the filter's `q`.
fn config(args: &TrainArgs, q: f64) -> Result<TrainConfig, ParamError> {
    // The flags of the other kind of network too, as the settings' own check does.
    let members = args.of.unwrap_or(args.members);
    check_network_sizes(members, args.p, args.passes)?;
    let stopping = match (args.member, args.stopping) {
        (Some(_), Some(StoppingArg::Together)) => {
            return Err(ParamError::Invalid(
                "--member trains one member on its own schedule: drop --stopping together".into(),
            ))
        }
        (Some(i), _) if i >= members => {
            return Err(ParamError::Invalid(format!("--member {i}: give 0 to {} (--of {members})", members - 1)))
        }
        (Some(_), _) | (None, Some(StoppingArg::Member)) => Stopping::Member,
        (None, _) => Stopping::Together,
    };
    let (members, method) = match NetKind::from(args.model) {
        NetKind::Ensemble => (members, Method::Ensemble),
        NetKind::Dropout if args.member.is_some() || stopping == Stopping::Member => {
            return Err(ParamError::Invalid(
                "--member and --stopping member are for ensembles (an MC-dropout network is one network)".into(),
            ))
        }
        NetKind::Dropout => (1, Method::Dropout { p: args.p, passes: args.passes }),
    };
    Ok(TrainConfig {
        net: NetConfig {
            embed: args.embed,
            hidden: args.hidden,
            members,
            nis_input: args.nis_input,
            cell: args.cell.into(),
            modes: args.modes,
            speed_floor_mps: if args.modes > 1 { args.speed_floor } else { 0.0 },
            still_mode: args.modes > 1 && args.still_mode,
        },
        method,
        epochs: args.epochs,
        batch: args.batch,
        learning_rate: args.lr,
        beta: args.beta,
        sensing_weight: args.sensing_weight,
        patience: args.patience,
        sampler: match args.sampler {
            SamplerArg::Cts => Sampler::Cts,
            SamplerArg::Ffbs => Sampler::Ffbs,
        },
        seed: args.seed,
        q,
        lr_plateau_factor: args.lr_plateau_factor,
        recipe: ExampleRecipe {
            robust_noise: args.noise == NoiseArg::Robust,
            mean_inputs: args.mean_inputs,
            mirror: args.mirror,
            scale: args.scale.as_deref().map(parse_scale).transpose()?,
            starts: args.starts,
        },
        redraw: args.redraw,
        scene_balance: args.scene_balance,
        stopping,
        wta_epochs: args.wta_epochs,
        mean_weight: args.mean_weight,
    })
}

pub fn run(dir: &DataDir, args: &TrainArgs) -> Result<(), Error> {
    // Every setting is checked before any data is read (q again once fitted).
    let cfg = config(args, args.q.unwrap_or(DEFAULT_Q))?.check()?;
    let kind = NetKind::from(args.model);
    let scope = ModelScope::parse(&args.scene, args.protocol)?;
    let (train_tracks, val_tracks) = load_tracks(dir, scope)?;
    let member = args.member.map(|index| MemberOf { index, of: cfg.net.members });
    let name = match member {
        Some(m) => format!("{}-member-{}-of-{}", scope.model_name(kind), m.index, m.of),
        None => scope.model_name(kind),
    };
    let out = args.out.clone().unwrap_or_else(|| dir.root.join("models").join(&name));
    // Where the model goes is checked before hours of training, not after.
    crate::model::file::check_destination(&out)?;
    let train_w = crate::data::windows_of(&train_tracks);
    let val_w = crate::data::thin(crate::data::windows_of(&val_tracks), args.val_windows);
    if train_w.is_empty() {
        return Err(Error::data(dir.eth_ucy(), format!("{name}: no training windows: check the data folder")));
    }
    let q = match args.q {
        Some(q) => q,
        None => fit_q_on_tracks(&train_tracks)?,
    };
    let cfg = TrainConfig { q, ..cfg.into_inner() }.check()?;
    let recording = match &args.record {
        Some(path) => Some(training_recording(path, &name, &cfg, train_w.len(), val_w.len())?),
        None => None,
    };
    eprintln!(
        "training {name}: {} training windows, {} validation windows, q = {q:.4}, {} parameters per member",
        train_w.len(),
        val_w.len(),
        cfg.net.params_per_member()
    );
    // Ctrl-C stops after the current epoch; the best model so far is saved.
    let stop = crate::job::ctrl_c().cloned().unwrap_or_default();
    let started = std::time::Instant::now();
    let trained = train_with_progress(&cfg, member.map(|m| m.index), &train_w, &val_w, recording.as_ref(), &stop);
    let (params, history) = match trained {
        Ok(r) => r,
        Err(e) => {
            if let Some(rec) = recording {
                rec.abandon();
            }
            return Err(match e {
                Error::Param(_) | Error::Interrupted(_) => e,
                other => Error::data(&out, format!("training failed: {other}")),
            });
        }
    };
    let best_epoch_nll = history.iter().map(|r| r.val_nll).fold(f64::INFINITY, f64::min);
    if !best_epoch_nll.is_finite() {
        // A diverging run (loss NaN): writing it would replace a working model by one
        // that nothing can use.
        if let Some(rec) = recording {
            rec.abandon();
        }
        return Err(Error::data(
            &out,
            "training diverged: no epoch had a finite validation NLL; nothing was written: lower --lr",
        ));
    }
    let epochs_run = history.iter().map(|r| r.epoch).max().unwrap_or(0);
    let settings = if let Some(m) = member {
        // One member, joined with the others (and fitted) by `pedcast ensemble-merge`.
        let run = Run {
            scope,
            train_w: &train_w,
            val_w: &val_w,
            epochs_run,
            best_val_nll: best_epoch_nll,
            member_of: Some(m),
        };
        ModelSettings { train_seconds: started.elapsed().as_secs_f64(), ..run.settings(&cfg.member_alone(), None) }
    } else {
        // Members that stopped each on its own: the ensemble's NLL is scored once they
        // are joined, as `pedcast ensemble-merge` scores it.
        let best_val_nll = match cfg.stopping {
            Stopping::Member if cfg.net.members > 1 => ensemble_val_nll(&params, &cfg, &val_w)?,
            _ => best_epoch_nll,
        };
        let run = Run { scope, train_w: &train_w, val_w: &val_w, epochs_run, best_val_nll, member_of: None };
        let fitted = Fitted::on(&params, &cfg, &val_w, !args.no_shrink);
        ModelSettings { train_seconds: started.elapsed().as_secs_f64(), ..run.settings(&cfg, Some(fitted)) }
    };
    let best_val_nll = settings.best_val_nll;
    save(&out, &params, &settings)?;
    if let Some(rec) = recording {
        let path = rec.finish()?;
        eprintln!("recorded the run to {}", path.display());
    }
    let interrupted = stop.is_cancelled();
    let why = if interrupted { " (stopped by Ctrl-C)" } else { "" };
    let epochs = match history.len() {
        1 => "1 epoch".to_string(),
        n => format!("{n} epochs"),
    };
    let epochs = match (member, cfg.stopping) {
        (Some(m), _) => format!("member {} of {}, {epochs}", m.index, m.of),
        (None, Stopping::Member) if cfg.net.members > 1 => {
            format!("{} members trained alone, at most {epochs_run} epochs each", cfg.net.members)
        }
        _ => epochs,
    };
    println!(
        "wrote {} ({epochs}{why}, best validation NLL {best_val_nll:.3}, {:.0} s)",
        out.with_extension("json").display(),
        settings.train_seconds
    );
    if interrupted {
        return Err(Error::Interrupted(format!(
            "{} holds the best model so far",
            out.with_extension("json").display()
        )));
    }
    Ok(())
}

/// Trains with a progress bar (on a terminal; else a line per epoch on stderr), logging
/// each epoch to `recording`; stops after the epoch in which `stop` is set.
fn train_with_progress(
    cfg: &Checked<TrainConfig>,
    member: Option<usize>,
    train_w: &[Window],
    val_w: &[Window],
    recording: Option<&Recording>,
    stop: &crate::job::Cancel,
) -> Result<(Params, Vec<EpochReport>), Error> {
    let tty = std::io::stderr().is_terminal();
    let bar =
        crate::job::progress_bar(cfg.epochs as u64, "{bar:30} epoch {pos}/{len} {msg} [{elapsed} elapsed, {eta} left]");
    let mut best = f64::INFINITY;
    let on_epoch = |r: &EpochReport| {
        best = best.min(r.val_nll);
        let msg = format!(
            "loss {:.3} sensing MSE {:.4} val NLL {:.3} (best {best:.3}) {:.1} s",
            r.loss, r.sensing_mse, r.val_nll, r.seconds
        );
        if tty {
            bar.set_position(r.epoch as u64);
            bar.set_message(msg);
        } else {
            eprintln!("epoch {}/{} {msg}", r.epoch, cfg.epochs);
        }
        if let Some(rec) = recording {
            if let Err(e) = training::log_epoch(rec, r) {
                eprintln!("warning: {e}");
            }
        }
        !stop.is_cancelled()
    };
    let result = match member {
        Some(i) => train_member(cfg, i, train_w, val_w, recording.is_some(), on_epoch),
        None => train(cfg, train_w, val_w, recording.is_some(), on_epoch),
    };
    bar.finish_and_clear();
    result
}

/// What a finished training run saves beside its weights.
struct Run<'a> {
    scope: ModelScope,
    train_w: &'a [Window],
    val_w: &'a [Window],
    epochs_run: usize,
    best_val_nll: f64,
    member_of: Option<MemberOf>,
}

impl Run<'_> {
    /// The model's settings file: how it was trained, on what, and what was fitted
    /// after (`train_seconds` left 0 for the caller).
    fn settings(&self, cfg: &TrainConfig, fitted: Option<Fitted>) -> ModelSettings {
        let (shrink, sensing_check) = match fitted {
            Some(f) => (f.shrink, Some(f.sensing_check)),
            None => (None, None),
        };
        ModelSettings {
            format_version: FORMAT_VERSION,
            pedcast_version: env!("CARGO_PKG_VERSION").into(),
            train: cfg.clone(),
            r_range_percent: [2.0, 20.0],
            scope: self.scope,
            data_fingerprint: fingerprint(self.train_w),
            train_windows: self.train_w.len(),
            val_windows: self.val_w.len(),
            epochs_run: self.epochs_run,
            best_val_nll: self.best_val_nll,
            train_seconds: 0.0,
            shrink,
            sensing_check,
            member_of: self.member_of,
        }
    }
}

/// `pedcast ensemble-merge`: joins members trained alone into their ensemble.
#[derive(Debug, Args)]
pub struct EnsembleMergeArgs {
    /// The members' model files (NAME.json, from `pedcast train --member I --of M`), all M of them, in any order.
    #[arg(required = true, value_name = "MEMBER")]
    pub members: Vec<PathBuf>,
    /// Where to write the ensemble (NAME, or NAME.json).
    #[arg(long)]
    pub out: PathBuf,
    /// Do not fit the shrink toward the filter after joining.
    #[arg(long)]
    pub no_shrink: bool,
}

/// Joins the members into the ensemble that one `pedcast train --stopping member` with
/// the same settings and seed makes: their weights in member order, then the ensemble's
/// validation NLL and the fits after training (shrink, sensing check) on the same
/// validation windows. The files must be every member of one run: the same settings,
/// data and seed.
pub fn ensemble_merge(dir: &DataDir, args: &EnsembleMergeArgs) -> Result<(), Error> {
    let out = args.out.with_extension("");
    crate::model::file::check_destination(&out)?;
    let mut members = Vec::new();
    for path in &args.members {
        let (net, settings) = crate::model::file::load(path)?;
        let Some(of) = settings.member_of else {
            return Err(Error::data(
                path.with_extension("json"),
                "is not a member trained alone: give the files `pedcast train --member I --of M` wrote",
            ));
        };
        members.push((path.with_extension("json"), of, net.params, settings));
    }
    members.sort_by_key(|(_, of, _, _)| of.index);
    let (first_path, first_of, _, first) = &members[0];
    let of = first_of.of;
    for (path, m, _, s) in &members {
        // Everything but what is the member's own must be the first member's.
        let alike = ModelSettings {
            member_of: Some(MemberOf { index: first_of.index, ..*m }),
            best_val_nll: first.best_val_nll,
            epochs_run: first.epochs_run,
            train_seconds: first.train_seconds,
            ..s.clone()
        };
        if alike != *first {
            return Err(Error::data(
                path,
                format!(
                    "was not trained as {} was (settings, data or seed differ): give the members of one run",
                    first_path.display()
                ),
            ));
        }
    }
    let indices: Vec<usize> = members.iter().map(|(_, m, _, _)| m.index).collect();
    if indices != (0..of).collect::<Vec<_>>() {
        return Err(Error::data(
            first_path,
            format!("members {indices:?} of an ensemble of {of}: give each of 0 to {} once", of - 1),
        ));
    }
    let cfg = TrainConfig { net: NetConfig { members: of, ..first.train.net }, ..first.train.clone() }.check()?;
    let (train_tracks, val_tracks) = load_tracks(dir, first.scope)?;
    let train_w = crate::data::windows_of(&train_tracks);
    let val_w = crate::data::thin(crate::data::windows_of(&val_tracks), first.val_windows);
    if fingerprint(&train_w) != first.data_fingerprint {
        return Err(Error::data(
            first_path,
            "the members were trained on other data than this data folder holds: merge where they were trained",
        ));
    }
    let params = Params::concat(&members.iter().map(|(_, _, p, _)| p.clone()).collect::<Vec<_>>());
    let run = Run {
        scope: first.scope,
        train_w: &train_w,
        val_w: &val_w,
        epochs_run: members.iter().map(|(_, _, _, s)| s.epochs_run).max().unwrap_or(0),
        best_val_nll: ensemble_val_nll(&params, &cfg, &val_w)?,
        member_of: None,
    };
    let fitted = Fitted::on(&params, &cfg, &val_w, !args.no_shrink);
    let train_seconds = members.iter().map(|(_, _, _, s)| s.train_seconds).sum();
    let settings = ModelSettings { train_seconds, ..run.settings(&cfg, Some(fitted)) };
    save(&out, &params, &settings)?;
    println!(
        "wrote {} ({of} members, best validation NLL {:.3})",
        out.with_extension("json").display(),
        settings.best_val_nll
    );
    Ok(())
}

/// The training and validation tracks of a model scope.
fn load_tracks(dir: &DataDir, scope: ModelScope) -> Result<(Vec<Track>, Vec<Track>), Error> {
    Ok(match scope {
        ModelScope::AllScenes => {
            (dir.load_all_recordings_split(Split::Train)?, dir.load_all_recordings_split(Split::Val)?)
        }
        ModelScope::Scene { protocol, scene } => {
            (dir.load_split(scene, Split::Train, protocol)?, dir.load_split(scene, Split::Val, protocol)?)
        }
    })
}

/// The recording of a training run at `path`, its summary logged.
fn training_recording(
    path: &std::path::Path,
    name: &str,
    cfg: &TrainConfig,
    n_train: usize,
    n_val: usize,
) -> Result<Recording, Error> {
    let rec = Recording::create(path, &format!("pedcast train {name}"), Some(&training::blueprint))?;
    training::log_summary(&rec, &summary_markdown(name, cfg, n_train, n_val))?;
    Ok(rec)
}

/// What is fitted on the validation windows after training.
struct Fitted {
    shrink: Option<Shrink>,
    sensing_check: SensingCheck,
}

impl Fitted {
    /// The shrink toward the filter (when `shrink`) and the sensing check of the trained
    /// `params`, fitted on `val_w`; each printed on stderr.
    fn on(params: &Params, cfg: &TrainConfig, val_w: &[Window], shrink: bool) -> Self {
        let net = NetworkForecaster::new(params.clone(), cfg.method, "net", cfg.seed);
        let threads = crate::job::workers(None);
        let shrink = shrink.then(|| {
            let s = fit_shrink(&net, val_w, cfg.q, threads);
            eprintln!("shrink toward the filter per step (fitted on the validation windows):\n{}", fmt_shrink(&s));
            s
        });
        let sensing_check = check_sensing(&net, val_w, cfg.q, threads);
        eprintln!("{}", fmt_sensing_check(&sensing_check));
        Fitted { shrink, sensing_check }
    }
}

/// The sensing check as lines: per checked q, the relative error per level and where
/// the head serves.
fn fmt_sensing_check(c: &SensingCheck) -> String {
    let mut out = format!(
        "sensing head against the filter ({} validation windows, relative RMSE; the head serves within {}, \
         the filter's covariance elsewhere):",
        c.windows, c.gate
    );
    for row in &c.rows {
        let levels: Vec<String> = row.levels.iter().map(|[p, rel]| format!("{p} %: {rel:.3}")).collect();
        let range = row.head_range(c.gate);
        let serves = match (range.start(), range.end()) {
            _ if range.is_empty() => "no level".to_string(),
            (a, b) if a == b => format!("{a} % only"),
            (a, b) => format!("{a} to {b} %"),
        };
        let q = c.q * row.q_factor;
        out.push_str(&format!("\n  q = {q:.4} ({} x): {}; head at {serves}", row.q_factor, levels.join(", ")));
    }
    out
}

/// The shrink as lines: per consistency bin, its windows and factors per step.
fn fmt_shrink(s: &Shrink) -> String {
    let mut lo = 0.0;
    let mut out = Vec::new();
    for (b, (f, n)) in s.factors.iter().zip(&s.windows).enumerate() {
        let hi = s.nis_edges.get(b).copied().unwrap_or(f64::INFINITY);
        let factors: Vec<String> = f.iter().map(|v| format!("{v:.2}")).collect();
        out.push(format!("  NIS {lo}..{hi} ({n} forecasts): {}", factors.join(" ")));
        lo = hi;
    }
    out.join("\n")
}

#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct TuneArgs {
    /// The model to tune (NAME.json beside NAME.safetensors); its JSON is rewritten.
    #[arg(long)]
    pub model_file: PathBuf,
    /// Validation windows: at most this many, evenly spaced (0: all).
    #[arg(long, default_value_t = 2000)]
    pub val_windows: usize,
    /// Remove the shrink instead of fitting it.
    #[arg(long)]
    pub clear: bool,
    /// Only check the sensing head against the filter by R level on the validation
    /// windows (which says where it serves), keeping the shrink.
    #[arg(long, conflicts_with_all = ["clear", "cross_fit"])]
    pub sensing_only: bool,
    /// For an all-scene model: fit the shrink leave-one-scene-out instead, each scene's
    /// loo model of the same kind on that scene's test split (never seen by it), so that
    /// the factors say how much of the correction carries over to a place the network
    /// never saw (the all-scene models serve VRU, scenarios and user tracks).
    #[arg(long)]
    pub cross_fit: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// `pedcast tune`: fits a trained model's shrink toward the filter and checks its
/// sensing head, on the validation windows of its own training data (never its test
/// scene), and rewrites its JSON.
pub fn tune(dir: &DataDir, args: &TuneArgs) -> Result<(), Error> {
    let (net, mut settings) = crate::model::file::load(&args.model_file)?;
    let json = args.model_file.with_extension("json");
    let scope = settings.scope;
    if args.cross_fit && scope != ModelScope::AllScenes {
        return Err(ParamError::Invalid(format!(
            "--cross-fit is for all-scene models; {} is a {scope} model",
            json.display()
        ))
        .into());
    }
    if args.clear {
        settings.shrink = None;
        return crate::model::file::save_settings(&args.model_file, &settings);
    }
    let threads = crate::job::workers(args.threads);
    let (_, val_tracks) = load_tracks(dir, scope)?;
    let val_w = crate::data::thin(crate::data::windows_of(&val_tracks), args.val_windows);
    // The network as trained: its own sensing head at every level and no shrink.
    let net = NetworkForecaster { sensing_gate: None, shrink: None, ..net };
    let check = check_sensing(&net, &val_w, settings.train.q, threads);
    println!("{}: {}", json.display(), fmt_sensing_check(&check));
    settings.sensing_check = Some(check);
    if args.cross_fit {
        settings.shrink = Some(cross_fitted_shrink(dir, &settings, &json, args.val_windows, threads)?);
    } else if !args.sensing_only {
        let s = fit_shrink(&net, &val_w, settings.train.q, threads);
        println!(
            "{}: shrink toward the filter ({} validation windows):\n{}",
            json.display(),
            val_w.len(),
            fmt_shrink(&s)
        );
        settings.shrink = Some(s);
    }
    crate::model::file::save_settings(&args.model_file, &settings)
}

/// An all-scene model's shrink fitted leave-one-scene-out: each scene's loo model of
/// the same kind on that scene's test split (`tune --cross-fit`).
fn cross_fitted_shrink(
    dir: &DataDir,
    settings: &ModelSettings,
    json: &std::path::Path,
    val_windows: usize,
    threads: usize,
) -> Result<Shrink, Error> {
    let kind = NetKind::of(&settings.train.method);
    let models_dir = dir.root.join("models");
    let mut nets = Vec::new();
    let mut tests = Vec::new();
    for scene in Scene::ALL {
        let loo = ModelScope::Scene { protocol: Protocol::Loo, scene };
        let (f, _, origin) = load_network(&models_dir, loo, kind)?;
        let name = loo.model_name(kind);
        eprintln!("cross-fit: {name} ({origin}) on the {} test split", scene.name());
        nets.push(NetworkForecaster { shrink: None, ..f });
        let n = val_windows / Scene::ALL.len();
        tests.push(crate::data::thin(crate::data::windows_of(&dir.load_split(scene, Split::Test, Protocol::Loo)?), n));
    }
    let parts: Vec<(&dyn crate::forecast::Forecaster, &[Window])> =
        nets.iter().zip(&tests).map(|(f, w)| (f as &dyn crate::forecast::Forecaster, w.as_slice())).collect();
    let s = fit_shrink_parts(&parts, settings.train.q, threads);
    let n: usize = tests.iter().map(Vec::len).sum();
    println!(
        "{}: shrink toward the filter, cross-fitted ({n} test windows of the loo models' own scenes):\n{}",
        json.display(),
        fmt_shrink(&s)
    );
    Ok(s)
}

fn summary_markdown(name: &str, cfg: &TrainConfig, n_train: usize, n_val: usize) -> String {
    format!(
        "# pedcast train {name}\n\n\
         pedcast {}\n\n\
         | setting | value |\n|---|---|\n\
         | method | {} |\n| members | {} |\n| embed / hidden | {} / {} |\n| epochs (max) | {} |\n\
         | patience | {} |\n| batch | {} |\n| learning rate | {} |\n| beta | {} |\n| sensing weight | {} |\n\
         | sampler | {} |\n| seed | {} |\n| q (m^2/s^3) | {:.4} |\n| training windows | {n_train} |\n\
         | validation windows | {n_val} |\n\n\
         Series on the `epoch` timeline: `train/loss` (beta-NLL + sensing term), `train/sensing_mse` \
         (in (0.09 m^2)^2), `val/nll` (nats per point at R = 5 %), each for the ensemble and per member.\n",
        env!("CARGO_PKG_VERSION"),
        cfg.method,
        cfg.net.members,
        cfg.net.embed,
        cfg.net.hidden,
        cfg.epochs,
        cfg.patience,
        cfg.batch,
        cfg.learning_rate,
        cfg.beta,
        cfg.sensing_weight,
        cfg.sampler,
        cfg.seed,
        cfg.q
    )
}
