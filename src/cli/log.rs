//! `pedcast log`: forecasts of a scene's windows written to a Rerun recording, one job
//! from the command line or many from a plan file (TOML or JSON) run side by side.
//! Windows are forecast and logged batch by batch, so memory stays bounded; a file is
//! written under a temporary name and renamed when whole; Ctrl-C stops every job
//! cleanly, each keeping a valid recording of the windows it had done.

use super::SourceArg;
use crate::data::crowd::Crowd;
use crate::data::{DataDir, Protocol, Window};
use crate::error::{as_keys, Check, Error, ParamError};
use crate::filter::{RLevel, RLevelChoice};
use crate::forecast::{Forecaster, ModelKind, Sensing, DEFAULT_NOISE_SEED};
use crate::job::{side_by_side, Cancel, Control};
use crate::record::forecast::{windows_text, write_windows};
use crate::record::DEFAULT_VIEWER_URL;
use crate::request::{ForecastRequest, Group, Provenance};
use clap::Args;
use serde::Deserialize;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct LogArgs {
    /// A plan file (TOML with [[job]] tables, or JSON: a list of jobs or {"job": [...]})
    /// with one job per recording; the jobs run side by side across the cores.
    #[arg(long, conflicts_with_all = ["scene", "model", "out", "csv", "mcap"])]
    pub plan: Option<PathBuf>,
    /// One scene: an ETH/UCY scene, a VRU behaviour or a scenario name (see --source);
    /// with --csv, the CSV file's scene (its name, as `pedcast eval --csv` prints it)
    /// when the folder has several.
    #[arg(long, required_unless_present_any = ["plan", "csv", "mcap"])]
    pub scene: Option<String>,
    #[arg(long, value_enum, default_value_t = SourceArg::EthUcy)]
    pub source: SourceArg,
    /// Log the user's own CSV tracks (a file, or a folder with --scene naming the file)
    /// instead of --source, read as `pedcast eval --csv` reads them.
    #[arg(long, conflicts_with = "source")]
    pub csv: Option<PathBuf>,
    #[command(flatten)]
    pub bag: super::BagArgs,
    /// Draw the regions of all 12 future steps (default: the drawn steps, every third).
    #[arg(long)]
    pub all_steps: bool,
    /// ensemble, dropout, kf or cv.
    #[arg(long, required_unless_present_any = ["plan", "forecasts"], conflicts_with = "forecasts")]
    pub model: Option<ModelKind>,
    /// Record another model's forecasts instead: a forecasts file (JSON lines or CSV as
    /// `pedcast forecast` writes them), matched to the windows by scene, pedestrian and
    /// start_frame; the windows without a line are left out. One file per recording (a
    /// plan's jobs each take one: `forecasts = "FILE"`).
    #[arg(long, value_name = "FILE", conflicts_with = "plan")]
    pub forecasts: Option<PathBuf>,
    /// Use this model file (NAME.json with NAME.safetensors) instead of the scene's own
    /// model (as `pedcast eval --model-file`).
    #[arg(long, conflicts_with = "plan")]
    pub model_file: Option<PathBuf>,
    /// Sensor noise level in percent (0 to 20), or auto (estimated from the windows).
    #[arg(long, default_value_t = RLevelChoice::Fixed(RLevel::DEFAULT))]
    pub r_level: RLevelChoice,
    #[arg(long, default_value = "loo")]
    pub protocol: Protocol,
    /// Windows by index in the scene's test split: `0..50`, `3,7,10..20` (default all).
    #[arg(long)]
    pub windows: Option<String>,
    /// Only the windows of these pedestrian ids (comma-separated).
    #[arg(long)]
    pub tracks: Option<String>,
    /// Only the windows whose last observed second of the scene is in A..B (half-open;
    /// `60..120`, `60..`, `..30`): a stretch of the scene with every pedestrian in it.
    #[arg(long, value_name = "A..B")]
    pub time: Option<String>,
    #[arg(long, default_value_t = DEFAULT_NOISE_SEED)]
    pub seed: u64,
    /// The recording to write (must end in .rrd).
    #[arg(long, required_unless_present = "plan")]
    pub out: Option<PathBuf>,
    /// Also stream to a running Rerun viewer while the file is written: alone, to one
    /// on this machine, or to the URL given.
    #[arg(long, num_args = 0..=1, default_missing_value = DEFAULT_VIEWER_URL, value_name = "URL")]
    pub connect: Option<String>,
    /// Start the Rerun viewer (the `rerun` on PATH: pip install rerun-sdk==0.36.3) and
    /// stream to it while the file is written.
    #[arg(long, conflicts_with = "connect")]
    pub spawn: bool,
}

/// One job of a plan: a forecast request of one scene (the fields of
/// [`ForecastRequest`], named as the command line's flags) and the recording it writes.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanJob {
    out: PathBuf,
    /// Draw the regions of all 12 future steps (`--all-steps`).
    #[serde(default)]
    all_steps: bool,
    #[serde(flatten)]
    request: ForecastRequest,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlanFile {
    job: Vec<PlanJob>,
}

/// A job ready to run: everything resolved and checked.
struct Job {
    windows: Vec<Window>,
    /// Every pedestrian of the scene's split, drawn around the windows.
    crowd: Crowd,
    forecaster: Box<dyn Forecaster>,
    sensing: Sensing,
    provenance: Provenance,
    out: PathBuf,
}

/// The job of a request of one scene, checked against the data; nothing is written.
fn resolve(dir: &DataDir, request: ForecastRequest, all_steps: bool, out: &Path) -> Result<Job, Error> {
    // A user's tracks are recorded to their ends (the last windows with the truth they have).
    let to_end = request.users_tracks();
    let request = ForecastRequest { to_end, ..request.check()?.into_inner().read_forecasts()? }.check()?;
    let scene = request.scene.as_str();
    if !request.users_tracks() && (scene.contains(',') || scene == "all") {
        return Err(ParamError::Invalid(format!("`scene` takes one scene per recording, got '{scene}'")).into());
    }
    crate::record::check_rrd_path(out)?;
    let mut gs = request.groups(dir, false)?;
    if let (Some(path), n @ 2..) = (&request.csv, gs.len()) {
        let names: Vec<&str> = gs.iter().map(|g| g.scene.as_str()).collect();
        return Err(Error::data(
            path,
            format!("{n} CSV scenes ({}): give `scene` NAME to pick the one to record", names.join(", ")),
        ));
    }
    let g: Group = gs.remove(0);
    let sensing = super::sensing_of(&request, &g)?;
    let all = g.windows();
    let selection = request.selection(all.len())?;
    let mut chosen: Vec<Window> =
        all.iter().enumerate().filter(|(i, w)| selection.keeps(*i, w)).map(|(_, w)| w.clone()).collect();
    if let (Some(spec), true) = (&request.time, chosen.is_empty()) {
        let (lo, hi) =
            all.iter().map(Window::last_observed_seconds).fold((f64::MAX, f64::MIN), |(a, b), t| (a.min(t), b.max(t)));
        return Err(ParamError::Invalid(format!(
            "`time` {spec} holds no window of {}: its windows' last observed seconds run from {lo:.1} to {hi:.1}",
            g.scene
        ))
        .into());
    }
    // Another model's forecasts: the chosen windows it has a line for.
    if let Some(file) = request.forecasts_file()? {
        let of = chosen.len();
        chosen.retain(|w| file.has_line(w));
        eprintln!("{}", file.summary(chosen.len(), of));
        if chosen.is_empty() {
            return Err(Error::data(
                &file.path,
                format!("no line matches a chosen window of {}: nothing to record", g.scene),
            ));
        }
    }
    if let (Some(ids), true) = (&request.tracks, chosen.is_empty()) {
        let ids: Vec<&str> = ids.split(',').map(str::trim).collect();
        // The pedestrians' own windows, by index: where they have some, it is the
        // `windows` given that holds none of them.
        let theirs: Vec<usize> =
            all.iter().enumerate().filter(|(_, w)| ids.contains(&w.ped_id.as_str())).map(|(i, _)| i).collect();
        if let (Some(spec), Some(first), Some(last)) = (&request.windows, theirs.first(), theirs.last()) {
            return Err(ParamError::Invalid(format!(
                "`windows` {spec} holds none of the {} windows of `tracks` {} in {} (theirs are {first}..={last}): \
                 give `windows` among them, or drop it",
                theirs.len(),
                ids.join(","),
                g.scene
            ))
            .into());
        }
        return Err(ParamError::Invalid(format!(
            "`tracks` {}: no windows of these pedestrians in {}",
            ids.join(","),
            g.scene
        ))
        .into());
    }
    let models_dir = dir.root.join("models");
    let (forecaster, label) = request.forecaster(&models_dir, &g, &sensing, 1)?;
    let provenance = request.provenance(&g, label, &sensing, chosen.len(), all_steps);
    let crowd = Crowd::from_windows(&all);
    Ok(Job { windows: chosen, crowd, sensing, forecaster, provenance, out: out.to_path_buf() })
}

/// The jobs of a plan file; nothing is written unless every job is valid.
fn read_plan(dir: &DataDir, path: &Path) -> Result<Vec<Job>, Error> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::data(path, format!("cannot read the plan ({e}): give a TOML or JSON plan file")))?;
    let specs = parse_plan(path, &text)?;
    resolve_plan(dir, path, &specs)
}

/// Parses a plan's text (JSON when `path` ends in `.json`, else TOML) into its jobs'
/// fields, checked for shape only; `path` names it in errors.
pub fn parse_plan(path: &Path, text: &str) -> Result<Vec<PlanJob>, Error> {
    let is_json = path.extension().and_then(|e| e.to_str()) == Some("json");
    let specs: Vec<PlanJob> = if is_json {
        // A list of jobs or {"job": [...]}, told apart by the first character so that an
        // error names its line and key (an untagged enum hid both).
        let parsed = if text.trim_start().starts_with('[') {
            serde_json::from_str::<Vec<PlanJob>>(text)
        } else {
            serde_json::from_str::<PlanFile>(text).map(|p| p.job)
        };
        parsed.map_err(|e| {
            Error::parse(
                path,
                e.line().max(1),
                format!("not a pedcast plan ({}): see 'pedcast log --help'", as_keys(&e.to_string())),
            )
        })?
    } else {
        toml::from_str::<PlanFile>(text)
            .map_err(|e| {
                let line = e.span().map_or(0, |s| text[..s.start.min(text.len())].lines().count().max(1));
                Error::parse(path, line, format!("not a pedcast plan: {}", as_keys(e.message())))
            })?
            .job
    };
    if specs.is_empty() {
        return Err(Error::data(path, "the plan has no jobs: add [[job]] tables"));
    }
    Ok(specs)
}

/// The jobs of a parsed plan, each checked against the data; nothing is written.
fn resolve_plan(dir: &DataDir, path: &Path, specs: &[PlanJob]) -> Result<Vec<Job>, Error> {
    let mut outs = std::collections::HashSet::new();
    let mut jobs = Vec::new();
    for (i, s) in specs.iter().enumerate() {
        // The same file, however it is spelled (`a/p.rrd`, `a/./sub/../p.rrd`).
        if !outs.insert(crate::record::file_identity(&s.out)) {
            return Err(Error::data(
                path,
                format!(
                    "job {}: {} is the output of an earlier job: give each job its own out",
                    i + 1,
                    s.out.display()
                ),
            ));
        }
        let job = resolve(dir, s.request.clone(), s.all_steps, &s.out)
            .map_err(|e| Error::data(path, format!("job {}: {}", i + 1, as_keys(&e.to_string()))))?;
        jobs.push(job);
    }
    Ok(jobs)
}

/// Runs one job, stopped by `cancel`; returns (windows written, total).
fn run_job(
    job: &Job,
    connect: Option<&str>,
    cancel: &Cancel,
    bar: &indicatif::ProgressBar,
) -> Result<(usize, usize), Error> {
    let b = bar.clone();
    let control = Control::new(cancel.clone()).with_progress(move |d| b.set_position(d as u64));
    let done = write_windows(
        &job.out,
        connect,
        &job.provenance,
        &job.windows,
        &job.crowd,
        job.forecaster.as_ref(),
        &job.sensing,
        &control,
    )?;
    Ok((done, job.windows.len()))
}

pub fn run(dir: &DataDir, args: &LogArgs) -> Result<(), Error> {
    let jobs = match &args.plan {
        Some(plan) => read_plan(dir, plan)?,
        None => vec![command_line_job(dir, args)?],
    };
    let connect = viewer(args)?;
    // Ctrl-C stops every job after its current batch; each keeps its windows so far.
    let cancel = crate::job::ctrl_c().cloned().unwrap_or_default();
    let multi = indicatif::MultiProgress::new();
    if !std::io::stderr().is_terminal() {
        multi.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let style = indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} windows {msg} [{eta} left]")
        .expect("valid template");
    let bars: Vec<_> = jobs
        .iter()
        .map(|j| {
            let b = multi.add(indicatif::ProgressBar::new(j.windows.len() as u64));
            b.set_style(style.clone());
            b.set_message(j.out.display().to_string());
            b
        })
        .collect();
    let results = side_by_side(jobs.len(), crate::job::cores(), |i| {
        let r = run_job(&jobs[i], connect.as_deref(), &cancel, &bars[i]);
        bars[i].finish_and_clear();
        r
    });
    outcome(args, &jobs, results, cancel.is_cancelled())
}

/// The one job of the command line's flags.
fn command_line_job(dir: &DataDir, args: &LogArgs) -> Result<Job, Error> {
    let (Some(model), Some(out)) = (args.model.or(args.forecasts.as_ref().map(|_| ModelKind::Kf)), &args.out) else {
        return Err(
            ParamError::Invalid("give --scene, --model (or --forecasts) and --out, or --plan FILE".into()).into()
        );
    };
    let request = ForecastRequest {
        source: args.source.into(),
        scene: args.scene.clone().unwrap_or_else(|| "all".into()),
        csv: args.csv.clone(),
        mcap: args.bag.mcap.clone(),
        topic: args.bag.topic.clone(),
        protocol: args.protocol,
        r_level: args.r_level,
        seed: args.seed,
        windows: args.windows.clone(),
        tracks: args.tracks.clone(),
        time: args.time.clone(),
        model_file: args.model_file.clone(),
        forecasts: args.forecasts.clone(),
        ..ForecastRequest::new(model)
    };
    resolve(dir, request, args.all_steps, out)
}

/// The viewer to stream to: one started here (`--spawn`), the `--connect` URL, or none.
fn viewer(args: &LogArgs) -> Result<Option<String>, Error> {
    if args.spawn {
        rerun::spawn(&rerun::SpawnOptions::default()).map_err(|e| {
            Error::data(
                "rerun",
                format!("cannot start the Rerun viewer ({e}): install it with pip install rerun-sdk==0.36.3"),
            )
        })?;
        Ok(Some(DEFAULT_VIEWER_URL.to_string()))
    } else {
        Ok(args.connect.clone())
    }
}

/// What the jobs wrote, one line each, and the command's error: a failed job's, a
/// count of several, or Ctrl-C's.
fn outcome(
    args: &LogArgs,
    jobs: &[Job],
    results: Vec<Result<(usize, usize), Error>>,
    interrupted: bool,
) -> Result<(), Error> {
    let mut errors = Vec::new();
    for (job, r) in jobs.iter().zip(results) {
        match r {
            Ok((done, total)) if done == total => {
                println!("wrote {} ({})", job.out.display(), windows_text(total))
            }
            Ok((done, total)) => {
                println!("interrupted: wrote {} with {done} of {total} windows", job.out.display())
            }
            Err(e) => errors.push(e),
        }
    }
    // Each error once: a single one is the command's error (printed by main); of
    // several, each is printed and the command's error counts them.
    let n = errors.len();
    let first_err = match n {
        0 | 1 => errors.pop(),
        _ => {
            for e in &errors {
                eprintln!("error: {}", super::message(e));
            }
            Some(Error::data(
                args.plan.as_deref().unwrap_or(Path::new("plan")),
                format!("{n} of {} recordings failed (above); the others were written", jobs.len()),
            ))
        }
    };
    match first_err {
        Some(e) => Err(e),
        None if interrupted => Err(Error::Interrupted("the recordings above hold the windows done before it".into())),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use crate::request::parse_indices;

    #[test]
    fn window_ranges() {
        assert_eq!(parse_indices("0..3,5, 2", 10).unwrap(), vec![0, 1, 2, 5]);
        assert_eq!(parse_indices("8..", 10).unwrap(), vec![8, 9]);
        assert!(parse_indices("12", 10).unwrap_err().to_string().contains("has 10 windows"));
        assert!(parse_indices("a..b", 10).is_err());
        assert!(parse_indices("5..2", 10).unwrap_err().to_string().contains("empty range"));
        assert!(parse_indices("0..99999999", 1197).unwrap_err().to_string().contains("has 1197 windows"));
        assert!(parse_indices(",", 10).unwrap_err().to_string().contains("names no window"));
    }
}
