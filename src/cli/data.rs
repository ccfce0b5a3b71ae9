//! `pedcast data list` and `pedcast data stats`.

use super::output::{print_rows, Format, Row};
use crate::data::scenarios::{Scenario, DEFAULT_SEED};
use crate::data::{load_vru, Behaviour, DataDir, Protocol, Scene, Split, Track};
use crate::error::Error;
use clap::Args;
use serde::Serialize;

#[derive(Debug, Args)]
pub struct StatsArgs {
    #[arg(long, value_enum, default_value_t = Format::Table)]
    pub format: Format,
    /// ETH/UCY protocol: loo or paper.
    #[arg(long, default_value = "loo")]
    pub protocol: Protocol,
}

#[derive(Serialize)]
struct SourceRow {
    source: String,
    location: String,
    status: String,
}

impl Row for SourceRow {
    fn headers(_: &[Self]) -> Vec<&'static str> {
        vec!["source", "location", "status"]
    }
    fn cells(&self) -> Vec<String> {
        vec![self.source.clone(), self.location.clone(), self.status.clone()]
    }
}

pub fn list(dir: &DataDir) -> Result<(), Error> {
    // Present and missing by scene and behaviour, with the same check the loaders use.
    let status = |names: Vec<(&str, bool)>| -> String {
        let (present, missing): (Vec<_>, Vec<_>) = names.into_iter().partition(|(_, p)| *p);
        let list = |v: &[(&str, bool)]| v.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ");
        match (present.is_empty(), missing.is_empty()) {
            (_, true) => format!("present: {}", list(&present)),
            (true, false) => "missing: run scripts/fetch-data.sh".into(),
            (false, false) => {
                format!("present: {}; missing: {} (run scripts/fetch-data.sh)", list(&present), list(&missing))
            }
        }
    };
    let rows = vec![
        SourceRow {
            source: "eth_ucy".into(),
            location: dir.eth_ucy().display().to_string(),
            status: status(Scene::ALL.iter().map(|s| (s.name(), dir.has_scene(*s))).collect()),
        },
        SourceRow {
            source: "vru".into(),
            location: dir.vru().display().to_string(),
            status: status(Behaviour::ALL.iter().map(|b| (b.name(), dir.has_behaviour(*b))).collect()),
        },
        SourceRow {
            source: "scenarios".into(),
            location: "built in".into(),
            status: format!("{} scenarios, seed {DEFAULT_SEED}", Scenario::ALL.len()),
        },
        SourceRow { source: "user_csv".into(), location: "--csv DIR".into(), status: "columns id,t,x,y[,u,v]".into() },
        SourceRow {
            source: "user_bag".into(),
            location: "--mcap BAG [--topic T]".into(),
            status: "ROS 2 bag (MCAP): TrackedPersons, People, PoseArray, MarkerArray".into(),
        },
    ];
    print_rows(&rows, &[], Format::Table)
}

/// One row of `data stats`.
#[derive(Serialize)]
pub struct StatsRow {
    pub source: String,
    pub scene: String,
    pub split: String,
    pub tracks: usize,
    pub windows: usize,
}

impl Row for StatsRow {
    fn headers(_: &[Self]) -> Vec<&'static str> {
        vec!["source", "scene", "split", "tracks", "windows"]
    }
    fn cells(&self) -> Vec<String> {
        vec![
            self.source.clone(),
            self.scene.clone(),
            self.split.clone(),
            self.tracks.to_string(),
            self.windows.to_string(),
        ]
    }
}

fn row(source: &str, scene: &str, split: &str, tracks: &[Track]) -> StatsRow {
    StatsRow {
        source: source.into(),
        scene: scene.into(),
        split: split.into(),
        tracks: tracks.len(),
        windows: tracks.iter().map(Track::window_count).sum(),
    }
}

pub fn stats(dir: &DataDir, args: &StatsArgs) -> Result<(), Error> {
    let mut rows = Vec::new();
    if dir.has_eth_ucy() {
        for scene in Scene::ALL {
            for split in Split::ALL {
                let tracks = dir.load_split(scene, split, args.protocol)?;
                rows.push(row("eth_ucy", scene.name(), split.name(), &tracks));
            }
        }
    } else {
        eprintln!("note: {}: no ETH/UCY data: run scripts/fetch-data.sh", dir.eth_ucy().display());
    }
    if dir.has_vru() {
        for b in Behaviour::ALL {
            rows.push(row("vru", b.name(), "test", &load_vru(&dir.vru(), b)?));
        }
    } else {
        eprintln!("note: {}: no VRU data: run scripts/fetch-data.sh", dir.vru().display());
    }
    for sc in Scenario::ALL {
        rows.push(row("scenario", sc.name(), "test", &sc.tracks(DEFAULT_SEED)));
    }
    print_rows(&rows, &[], args.format)
}
