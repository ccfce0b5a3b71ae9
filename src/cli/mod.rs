//! The command-line front end: one file per subcommand, over the library.

mod bench;
mod data;
pub mod eval;
pub mod forecast;
pub mod log;
mod output;
mod report;
pub mod stream;
mod train;

use crate::error::Error;
use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

pub use output::Format;

/// `e` as the command line reports it: the settings the library names in backticks
/// spelled as this program's flags (`` `combine_eta` `` → `--combine-eta`).
pub fn message(e: &Error) -> String {
    use clap::CommandFactory;
    fn longs(c: &clap::Command, out: &mut std::collections::HashSet<String>) {
        out.extend(c.get_arguments().filter_map(|a| a.get_long()).map(str::to_string));
        c.get_subcommands().for_each(|s| longs(s, out));
    }
    let mut flags = std::collections::HashSet::new();
    longs(&Cli::command(), &mut flags);
    crate::error::respell(&e.to_string(), |name| {
        let flag = name.replace('_', "-");
        flags.contains(&flag).then(|| format!("--{flag}"))
    })
}

/// The command line with the defaults that the library's constants hold shown in the
/// help of the flags that take them as `Option`s (a flag left out is `None`, so that
/// one given without effect can be refused), and the viewer's address and the stream's
/// recording that `--connect` alone uses: written from the constants, never copied
/// into the help text.
pub fn command() -> clap::Command {
    use clap::CommandFactory;
    let viewer = crate::record::DEFAULT_VIEWER_URL;
    // (subcommand, or "" for every one and the top level; argument; what to append).
    let notes: Vec<(&str, &str, String)> = vec![
        ("", "aci_gamma", format!("[default: {}]", crate::metrics::DEFAULT_ACI_GAMMA)),
        ("", "combine_eta", format!("[default: {}]", crate::combine::DEFAULT_ETA)),
        ("", "connect", format!("[alone: {viewer}]")),
        ("stream", "connect", format!("[saved to: {}]", stream::DEFAULT_STREAM_RECORDING)),
    ];
    let annotate = |mut cmd: clap::Command, name: &str| {
        for (sub, id, note) in &notes {
            if (sub.is_empty() || *sub == name) && cmd.get_arguments().any(|a| a.get_id() == id) {
                cmd = cmd.mut_arg(id, |a| {
                    let help = a.get_help().map(|h| h.to_string()).unwrap_or_default();
                    a.help(format!("{help} {note}"))
                });
            }
        }
        cmd
    };
    let mut cmd = annotate(Cli::command(), "");
    let names: Vec<String> = cmd.get_subcommands().map(|c| c.get_name().to_string()).collect();
    for name in names {
        cmd = cmd.mut_subcommand(&name, |sub| annotate(sub, &name));
    }
    cmd
}

/// The command line as the binary reads it ([`command`]'s).
pub fn parse() -> Cli {
    use clap::FromArgMatches;
    Cli::from_arg_matches(&command().get_matches()).unwrap_or_else(|e| e.exit())
}

/// Pedestrian trajectory forecasting under sensing uncertainty.
#[derive(Debug, Parser)]
#[command(name = "pedcast", version, about, long_about = None, args_override_self = true)]
pub struct Cli {
    /// The data folder (ETH/UCY under eth_ucy/, VRU under real_world/vru/).
    #[arg(long, global = true, env = "PEDCAST_DATA_DIR", default_value = "data")]
    pub data_dir: PathBuf,
    #[command(subcommand)]
    pub command: Option<Command>,
}

#[derive(Debug, clap::Args)]
pub struct TuiArgs {
    /// Also list the user's CSV tracks in this folder (or file) as sources.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    #[command(flatten)]
    pub bag: BagArgs,
    /// `w` / `W` also stream the recording to a running Rerun viewer: alone, to one on
    /// this machine, or to the URL given.
    #[arg(long, num_args = 0..=1, default_missing_value = crate::record::DEFAULT_VIEWER_URL, value_name = "URL")]
    pub connect: Option<String>,
    /// Forecasts from another model (JSON lines or CSV as `pedcast forecast` writes
    /// them): one more entry of the `m` cycle per file. May be given more than once.
    #[arg(long, value_name = "FILE")]
    pub forecasts: Vec<PathBuf>,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// The terminal app (the default): browse tracks, pick a model and an R level, forecast, record.
    Tui(TuiArgs),
    /// What data there is: sources, scenes, splits, tracks, windows.
    Data {
        #[command(subcommand)]
        command: DataCommand,
    },
    /// Evaluate a forecaster on test windows and print per-scene metrics.
    Eval(eval::EvalArgs),
    /// Fit the filter's process noise q by maximum likelihood on training tracks.
    FitQ(eval::FitQArgs),
    /// Train a deep ensemble or an MC-dropout network and save it.
    Train(train::TrainArgs),
    /// Join ensemble members trained alone (`train --member I --of M`) into their ensemble.
    EnsembleMerge(train::EnsembleMergeArgs),
    /// Fit a trained model's shrink toward the filter on its validation windows and rewrite its JSON.
    Tune(train::TuneArgs),
    /// Measure training and inference speed of the reference network on this machine (under a minute).
    Bench(bench::BenchArgs),
    /// Write forecasts of a scene's windows to a Rerun recording (.rrd), or run a plan of such jobs.
    Log(log::LogArgs),
    /// Write forecasts as data: one JSON object per line (or a CSV row) per window, with
    /// the mean, the four kinds of covariance, the outer total ellipse and the truth.
    Forecast(forecast::ForecastArgs),
    /// Live tracks in, forecasts out: JSON lines of agents' positions on stdin (or --in),
    /// forecasts as JSON lines on stdout (or --out) as soon as they are due.
    Stream(stream::StreamArgs),
    /// Write the figures of an evaluation (SVG and PNG): calibration, per scene, against the R level, ensemble size, per horizon step.
    Report(report::ReportArgs),
}

#[derive(Debug, Subcommand)]
pub enum DataCommand {
    /// The sources, where they are on disk and whether they are present.
    List,
    /// Tracks and windows per source, scene and split.
    Stats(data::StatsArgs),
}

/// Tracked people from a robot log, the flags `eval`, `forecast`, `log`, `stream` and
/// the app share.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct BagArgs {
    /// Tracked people from a robot log instead of --source or --csv: a ROS 2 bag in
    /// MCAP storage (a .mcap file, or the bag's folder with its metadata.yaml), or an
    /// MCAP file of ROS 2 messages.
    #[arg(long, value_name = "FILE")]
    pub mcap: Option<PathBuf>,
    /// With --mcap: the topic of tracked people (spencer TrackedPersons, people_msgs
    /// People, PoseArray or MarkerArray; default: the one topic of such a type).
    #[arg(long, requires = "mcap")]
    pub topic: Option<String>,
}

/// Which trajectories to work on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SourceArg {
    /// ETH/UCY (scenes eth, hotel, univ, zara1, zara2).
    #[value(name = "eth_ucy", alias = "ethucy")]
    EthUcy,
    /// ETH/UCY scenes' whole recordings (all_data/), each forecast by its loo model.
    #[value(name = "eth_ucy_full")]
    EthUcyFull,
    /// The VRU real-world tracks (scenes: behaviours moving, starting, stopping, waiting).
    Vru,
    /// The built-in scenarios (walk_normal, walk_slow, walk_fast, turn_left, turn_right).
    Scenarios,
}

impl From<SourceArg> for crate::request::SourceSet {
    fn from(s: SourceArg) -> Self {
        use crate::request::SourceSet;
        match s {
            SourceArg::EthUcy => SourceSet::EthUcy,
            SourceArg::EthUcyFull => SourceSet::EthUcyFull,
            SourceArg::Vru => SourceSet::Vru,
            SourceArg::Scenarios => SourceSet::Scenarios,
        }
    }
}

impl std::fmt::Display for SourceArg {
    /// The names the terminal app shows.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        crate::request::SourceSet::from(*self).fmt(f)
    }
}

/// A group's sensing for `request`, with the estimate on stderr under `--r-level auto`.
pub fn sensing_of(
    request: &crate::request::ForecastRequest,
    g: &crate::request::Group,
) -> Result<crate::forecast::Sensing, Error> {
    let (sensing, estimate) = request.sensing(g)?;
    if let Some(est) = estimate {
        eprintln!("{}: sensor noise {est}", g.scene);
    }
    Ok(sensing)
}

impl Cli {
    /// Whether the command talks to a Rerun viewer over a socket (`log --connect` or
    /// `--spawn`, `tui --connect`): a closed socket must then be an error, not a signal.
    pub fn uses_sockets(&self) -> bool {
        match &self.command {
            Some(Command::Log(a)) => a.connect.is_some() || a.spawn,
            Some(Command::Tui(a)) => a.connect.is_some(),
            Some(Command::Stream(a)) => a.connect.is_some(),
            _ => false,
        }
    }
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> Result<(), Error> {
    let data_dir = crate::data::DataDir::new(&cli.data_dir);
    match cli.command {
        None => crate::tui::run(data_dir, &Default::default(), None, &[]),
        Some(Command::Tui(args)) => crate::tui::run(
            data_dir,
            &crate::source::UserTracks { csv: args.csv, mcap: args.bag.mcap, topic: args.bag.topic },
            args.connect,
            &args.forecasts,
        ),
        Some(Command::Data { command: DataCommand::List }) => data::list(&data_dir),
        Some(Command::Data { command: DataCommand::Stats(args) }) => data::stats(&data_dir, &args),
        Some(Command::Eval(args)) => eval::eval(&data_dir, args),
        Some(Command::FitQ(args)) => eval::fit_q(&data_dir, &args),
        Some(Command::Train(args)) => train::run(&data_dir, &args),
        Some(Command::Tune(args)) => train::tune(&data_dir, &args),
        Some(Command::EnsembleMerge(args)) => train::ensemble_merge(&data_dir, &args),
        Some(Command::Bench(args)) => bench::run(&args),
        Some(Command::Log(args)) => log::run(&data_dir, &args),
        Some(Command::Forecast(args)) => forecast::run(&data_dir, &args),
        Some(Command::Stream(args)) => stream::run(&data_dir, &args),
        Some(Command::Report(args)) => report::run(&data_dir, &args),
    }
}

#[cfg(test)]
mod tests {
    use super::SourceArg;

    #[test]
    fn sources_are_named_as_the_terminal_app_names_them() {
        assert_eq!(SourceArg::EthUcy.to_string(), "ETH/UCY");
        assert_eq!(SourceArg::Vru.to_string(), "VRU");
        assert_eq!(SourceArg::Scenarios.to_string(), "scenario");
    }

    /// The defaults of the `Option` flags are the library's constants, in every
    /// subcommand that has the flag.
    #[test]
    fn the_help_shows_the_defaults_the_constants_hold() {
        let mut cmd = super::command();
        let mut seen = 0;
        for sub in cmd.get_subcommands_mut() {
            for (id, value) in
                [("aci_gamma", crate::metrics::DEFAULT_ACI_GAMMA), ("combine_eta", crate::combine::DEFAULT_ETA)]
            {
                if let Some(a) = sub.get_arguments().find(|a| a.get_id() == id) {
                    let help = a.get_help().unwrap().to_string();
                    assert!(help.ends_with(&format!("[default: {value}]")), "{} {id}: {help}", sub.get_name());
                    assert_eq!(help.matches("default").count(), 1, "{help}");
                    seen += 1;
                }
            }
        }
        assert_eq!(seen, 5, "eval's and stream's gamma and eta, forecast's eta");
        let viewer = format!("[alone: {}]", crate::record::DEFAULT_VIEWER_URL);
        let connect = |c: &clap::Command| {
            c.get_arguments().find(|a| a.get_id() == "connect").map(|a| a.get_help().unwrap().to_string())
        };
        for sub in ["tui", "log", "stream"] {
            let help = connect(cmd.find_subcommand(sub).unwrap()).unwrap();
            assert!(help.contains(&viewer) && !help.contains("127.0.0.1:9876 "), "{sub}: {help}");
        }
    }
}
