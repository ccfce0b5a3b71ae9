//! `pedcast eval` and `pedcast fit-q`.

use super::output::{cell, print_rows, Format, Row};
use super::SourceArg;
use crate::data::scenarios::{Scenario, DEFAULT_SEED};
use crate::data::{load_user_csv_dir, load_vru, windows_of, Behaviour, DataDir, Protocol, Scene, Split, Track, Window};
use crate::error::{Error, ParamError};
use crate::filter::RLevel;
use crate::forecast::{evaluate, fit_q_on_tracks, ModelKind, Sensing, DEFAULT_NOISE_SEED, DEFAULT_Q};
use crate::metrics::Metrics;
use clap::Args;
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// The forecaster: cv or kf.
    #[arg(long)]
    pub model: ModelKind,
    /// Scenes (comma-separated or all): ETH/UCY scenes, VRU behaviours or scenario names.
    #[arg(long, default_value = "all")]
    pub scene: String,
    #[arg(long, value_enum, default_value_t = SourceArg::EthUcy)]
    pub source: SourceArg,
    /// Evaluate the user's own CSV tracks (a file or a folder) instead of --source.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Sensor noise level in percent (0 to 20).
    #[arg(long, default_value = "5")]
    pub r_level: RLevel,
    #[arg(long, default_value = "loo")]
    pub protocol: Protocol,
    #[arg(long, value_enum, default_value_t = Format::Table)]
    pub format: Format,
    /// Base seed of the simulated measurement noise.
    #[arg(long, default_value_t = DEFAULT_NOISE_SEED)]
    pub seed: u64,
    /// Use this process noise q instead of the maximum-likelihood fit.
    #[arg(long)]
    pub q: Option<f64>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// One row of `pedcast eval`.
#[derive(Debug, Serialize)]
pub struct EvalRow {
    pub model: String,
    pub scene: String,
    pub protocol: String,
    pub r_level: f64,
    pub windows: usize,
    pub ade: f64,
    pub fde: f64,
    pub picp_pred: Option<f64>,
    pub picp_total: Option<f64>,
    pub mpiw_x: Option<f64>,
    pub mpiw_y: Option<f64>,
    pub mpiw: Option<f64>,
    pub nll: Option<f64>,
    pub mace: Option<f64>,
}

impl EvalRow {
    fn new(model: &str, scene: &str, protocol: &str, r_level: RLevel, m: &Metrics) -> Self {
        EvalRow {
            model: model.into(),
            scene: scene.into(),
            protocol: protocol.into(),
            r_level: r_level.percent(),
            windows: m.windows,
            ade: m.ade,
            fde: m.fde,
            picp_pred: m.picp_pred,
            picp_total: m.picp_total,
            mpiw_x: m.mpiw_x,
            mpiw_y: m.mpiw_y,
            mpiw: m.mpiw,
            nll: m.nll,
            mace: m.mace,
        }
    }

    fn values(&self) -> [Option<f64>; 9] {
        [
            Some(self.ade),
            Some(self.fde),
            self.picp_pred,
            self.picp_total,
            self.mpiw_x,
            self.mpiw_y,
            self.mpiw,
            self.nll,
            self.mace,
        ]
    }
}

impl Row for EvalRow {
    fn headers() -> Vec<&'static str> {
        vec![
            "model",
            "scene",
            "protocol",
            "r_level",
            "windows",
            "ade",
            "fde",
            "picp_pred",
            "picp_total",
            "mpiw_x",
            "mpiw_y",
            "mpiw",
            "nll",
            "mace",
        ]
    }
    fn cells(&self) -> Vec<String> {
        let mut c = vec![
            self.model.clone(),
            self.scene.clone(),
            self.protocol.clone(),
            format!("{}%", self.r_level),
            self.windows.to_string(),
        ];
        c.extend(self.values().iter().map(|v| cell(*v, 3)));
        c
    }
}

/// A named group of test windows with the filter's q for it.
struct Group {
    scene: String,
    protocol: String,
    windows: Vec<Window>,
    q: f64,
}

/// q for data outside ETH/UCY: fitted on all ETH/UCY recordings when they are on disk.
fn external_q(dir: &DataDir) -> Result<f64, Error> {
    if dir.has_eth_ucy() {
        Ok(fit_q_on_tracks(&dir.load_all_recordings()?)?)
    } else {
        Ok(DEFAULT_Q)
    }
}

/// The windows of a scene's tracks, or an error naming where they came from (the one
/// file when there is one, else `folder`) when every track is too short.
fn windows_or_error(scene: &str, tracks: &[Track], folder: &Path) -> Result<Vec<Window>, Error> {
    let windows = windows_of(tracks);
    if windows.is_empty() {
        let mut files: Vec<&str> = tracks.iter().map(|t| t.file.as_str()).collect();
        files.dedup();
        let origin = match files.as_slice() {
            [one] if folder.is_dir() => folder.join(one),
            _ => folder.to_path_buf(),
        };
        return Err(Error::data(
            origin,
            format!(
                "{scene}: every track is too short for one window (20 samples at 0.4 s = 7.6 s): give longer tracks"
            ),
        ));
    }
    Ok(windows)
}

fn groups(dir: &DataDir, args: &EvalArgs) -> Result<Vec<Group>, Error> {
    let q_or = |fit: &dyn Fn() -> Result<f64, Error>| -> Result<f64, Error> {
        match args.q {
            Some(q) => Ok(q),
            None => fit(),
        }
    };
    let mut out = Vec::new();
    if let Some(csv) = &args.csv {
        let tracks = load_user_csv_dir(csv)?;
        let q = q_or(&|| external_q(dir))?;
        let mut scenes: Vec<String> = tracks.iter().map(|t| t.scene.clone()).collect();
        scenes.dedup();
        for scene in scenes {
            let part: Vec<Track> = tracks.iter().filter(|t| t.scene == scene).cloned().collect();
            let folder =
                if csv.is_file() { csv.parent().map(Path::to_path_buf).unwrap_or_default() } else { csv.clone() };
            let windows = windows_or_error(&scene, &part, &folder)?;
            out.push(Group { scene, protocol: "external".into(), windows, q });
        }
        return Ok(out);
    }
    match args.source {
        SourceArg::EthUcy => {
            for scene in Scene::parse_list(&args.scene)? {
                let q = q_or(&|| Ok(fit_q_on_tracks(&dir.load_split(scene, Split::Train, args.protocol)?)?))?;
                let folder = dir.eth_ucy().join(scene.name()).join("test");
                let windows =
                    windows_or_error(scene.name(), &dir.load_split(scene, Split::Test, args.protocol)?, &folder)?;
                out.push(Group { scene: scene.name().into(), protocol: args.protocol.name().into(), windows, q });
            }
        }
        SourceArg::Vru => {
            let behaviours = Behaviour::parse_list(&args.scene)?;
            let q = q_or(&|| external_q(dir))?;
            for b in behaviours {
                let windows = windows_or_error(b.name(), &load_vru(&dir.vru(), b)?, &dir.vru().join(b.name()))?;
                out.push(Group { scene: b.name().into(), protocol: "external".into(), windows, q });
            }
        }
        SourceArg::Scenarios => {
            let scenarios = Scenario::parse_list(&args.scene)?;
            let q = q_or(&|| external_q(dir))?;
            for sc in scenarios {
                let windows = windows_of(&sc.tracks(DEFAULT_SEED));
                out.push(Group { scene: sc.name().into(), protocol: "external".into(), windows, q });
            }
        }
    }
    Ok(out)
}

fn threads(arg: Option<usize>) -> usize {
    arg.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1))
}

pub fn eval(dir: &DataDir, args: &EvalArgs) -> Result<(), Error> {
    if let Some(q) = args.q {
        if !(q.is_finite() && q >= 0.0) {
            return Err(ParamError::Filter(format!("--q must be a number >= 0, got {q}")).into());
        }
    }
    let forecaster = args.model.forecaster();
    let mut rows = Vec::new();
    for g in groups(dir, args)? {
        let sensing = Sensing::new(g.q, args.r_level, args.seed)?;
        let metrics = evaluate(forecaster.as_ref(), &g.windows, &sensing, threads(args.threads)).finish();
        rows.push(EvalRow::new(forecaster.name(), &g.scene, &g.protocol, args.r_level, &metrics));
    }
    let mut footer = Vec::new();
    if rows.len() > 1 {
        let mut mean = vec![
            rows[0].model.clone(),
            "mean".into(),
            rows[0].protocol.clone(),
            format!("{}%", args.r_level.percent()),
        ];
        mean.push(rows.iter().map(|r| r.windows).sum::<usize>().to_string());
        for i in 0..9 {
            let vals: Option<Vec<f64>> = rows.iter().map(|r| r.values()[i]).collect();
            mean.push(cell(vals.map(|v| v.iter().sum::<f64>() / v.len() as f64), 3));
        }
        footer.push(mean);
    }
    print_rows(&rows, &footer, args.format)
}

#[derive(Debug, Args)]
pub struct FitQArgs {
    /// ETH/UCY scenes (comma-separated or all), or all-recordings for the whole
    /// recordings in all_data/.
    #[arg(long, default_value = "all")]
    pub scene: String,
    #[arg(long, default_value = "loo")]
    pub protocol: Protocol,
    #[arg(long, value_enum, default_value_t = Format::Table)]
    pub format: Format,
}

#[derive(Serialize)]
struct QRow {
    scene: String,
    protocol: String,
    tracks: usize,
    q: f64,
}

impl Row for QRow {
    fn headers() -> Vec<&'static str> {
        vec!["scene", "protocol", "train tracks", "q (m^2/s^3)"]
    }
    fn cells(&self) -> Vec<String> {
        vec![self.scene.clone(), self.protocol.clone(), self.tracks.to_string(), format!("{:.4}", self.q)]
    }
}

pub fn fit_q(dir: &DataDir, args: &FitQArgs) -> Result<(), Error> {
    let mut rows = Vec::new();
    if args.scene == "all-recordings" {
        let tracks = dir.load_all_recordings()?;
        rows.push(QRow {
            scene: "all-recordings".into(),
            protocol: "-".into(),
            tracks: tracks.len(),
            q: fit_q_on_tracks(&tracks)?,
        });
    } else {
        for scene in Scene::parse_list(&args.scene)? {
            let tracks = dir.load_split(scene, Split::Train, args.protocol)?;
            rows.push(QRow {
                scene: scene.name().into(),
                protocol: args.protocol.name().into(),
                tracks: tracks.len(),
                q: fit_q_on_tracks(&tracks)?,
            });
        }
    }
    print_rows(&rows, &[], args.format)
}
