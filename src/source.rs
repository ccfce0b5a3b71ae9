//! What to forecast: a source's test windows, the filter's `q` for them and the
//! [`ModelScope`] whose trained models serve them (an ETH/UCY scene's models under its
//! protocol; the all-scene models for everything else). The batch CLI and the
//! terminal app both load their windows through [`Source`].

use crate::data::scenarios::{Scenario, DEFAULT_SEED};
use crate::data::{
    load_user_csv_dir, load_vru, scene_of_file, windows_of, Behaviour, DataDir, Protocol, Scene, Split, Track, Window,
};
use crate::error::{Error, Result};
use crate::forecast::{fit_q_on_tracks, DEFAULT_Q};
use crate::model::store::ModelScope;
use std::path::{Path, PathBuf};

/// The names of the groups of sources, as the terminal app lists them and the
/// recordings' summaries show them.
pub mod group {
    /// ETH/UCY as a whole (`--source eth_ucy`, in figures).
    pub const ETH_UCY: &str = "ETH/UCY";
    /// A scene's test split.
    pub const ETH_UCY_TEST: &str = "ETH/UCY test";
    /// A scene's whole recording (`--source eth_ucy_full`).
    pub const ETH_UCY_FULL: &str = "ETH/UCY full";
    pub const VRU: &str = "VRU";
    pub const SCENARIO: &str = "scenario";
    pub const CSV: &str = "CSV";
    /// A robot log's tracked people (`--mcap`).
    pub const BAG: &str = "bag";
}

/// The user's own tracks that the terminal app lists beside the built-in sources: a
/// CSV file or folder, a bag and its topic.
#[derive(Clone, Debug, Default)]
pub struct UserTracks {
    pub csv: Option<PathBuf>,
    pub mcap: Option<PathBuf>,
    pub topic: Option<String>,
}

/// One group of windows to forecast.
#[derive(Clone, Debug, PartialEq)]
pub enum Source {
    /// An ETH/UCY scene's test split under a protocol.
    Split { scene: Scene, protocol: Protocol },
    /// An ETH/UCY scene's whole recordings (`all_data/`), forecast by its `loo` model.
    Recording(Scene),
    /// The VRU tracks of one behaviour.
    Vru(Behaviour),
    /// The VRU tracks of the standing pedestrians pooled ([`Behaviour::STANDING`]:
    /// `starting` with `waiting`), scene `standing`.
    VruStanding,
    /// A built-in scenario.
    Scenario(Scenario),
    /// One scene (file stem) of the user's CSV tracks under `path` (a file or folder).
    Csv { path: PathBuf, scene: String },
    /// The people of one topic of a ROS 2 bag or MCAP file (`topic`: the one topic of
    /// a known type where `None`); the scene is the bag's name.
    Bag { path: PathBuf, topic: Option<String>, scene: String },
}

/// A source's windows.
#[derive(Clone, Debug)]
pub struct SourceWindows {
    pub scene: String,
    /// Whose trained models serve them.
    pub scope: ModelScope,
    pub windows: Vec<Window>,
}

/// q for data outside ETH/UCY: fitted on all ETH/UCY recordings when they are on
/// disk, else [`DEFAULT_Q`] (that fit, as a constant). The fit reads every recording,
/// so it is made once per data folder and process.
pub fn external_q(dir: &DataDir) -> Result<f64> {
    static FITTED: std::sync::Mutex<Vec<(PathBuf, f64)>> = std::sync::Mutex::new(Vec::new());
    if !dir.has_eth_ucy() {
        return Ok(DEFAULT_Q);
    }
    let known = |fitted: &[(PathBuf, f64)]| fitted.iter().find(|(root, _)| *root == dir.root).map(|(_, q)| *q);
    if let Some(q) = known(&FITTED.lock().unwrap_or_else(|e| e.into_inner())) {
        return Ok(q);
    }
    let q = fit_q_on_tracks(&dir.load_all_recordings()?)?;
    FITTED.lock().unwrap_or_else(|e| e.into_inner()).push((dir.root.clone(), q));
    Ok(q)
}

/// The scenes of the user's CSV tracks under `path`, in file order.
pub fn csv_scenes(path: &Path) -> Result<Vec<String>> {
    let mut scenes: Vec<String> = load_user_csv_dir(path)?.iter().map(|t| t.scene.clone()).collect();
    scenes.dedup();
    Ok(scenes)
}

/// What a user's track needs for its first window (forecast from its latest 8 samples on).
const TO_END_NEEDS: &str = "8 samples at 0.4 s = 2.8 s";

/// An error naming where the tracks came from (the one file when there is one, else
/// `folder`) when every track is too short for a window.
fn check_windows(scene: &str, tracks: &[Track], folder: &Path) -> Result<()> {
    check_windows_of(scene, tracks, folder, Track::window_count, "20 samples at 0.4 s = 7.6 s")
}

/// [`check_windows`] with a count of windows per track and what one needs.
fn check_windows_of(
    scene: &str,
    tracks: &[Track],
    folder: &Path,
    count: fn(&Track) -> usize,
    needs: &str,
) -> Result<()> {
    if tracks.iter().all(|t| count(t) == 0) {
        let mut files: Vec<&str> = tracks.iter().map(|t| t.file.as_str()).collect();
        files.dedup();
        let origin = match files.as_slice() {
            [one] if folder.is_dir() => folder.join(one),
            _ => folder.to_path_buf(),
        };
        return Err(Error::data(
            origin,
            format!("{scene}: every track is too short for one window ({needs}): give longer tracks"),
        ));
    }
    Ok(())
}

/// A source's test tracks, with the scene and the models that serve it; their windows
/// can be made a block at a time.
pub struct SourceTracks {
    pub scene: String,
    pub scope: ModelScope,
    pub tracks: Vec<Track>,
}

impl Source {
    /// The scene name (also the model's scene).
    pub fn scene(&self) -> String {
        match self {
            Source::Split { scene, .. } | Source::Recording(scene) => scene.name().into(),
            Source::Vru(b) => b.name().into(),
            Source::VruStanding => Behaviour::STANDING_NAME.into(),
            Source::Scenario(s) => s.name().into(),
            Source::Csv { scene, .. } | Source::Bag { scene, .. } => scene.clone(),
        }
    }

    /// Whose trained models serve the source: the scene's under its protocol for
    /// ETH/UCY (`loo` for whole recordings), the all-scene models otherwise.
    pub fn scope(&self) -> ModelScope {
        match self {
            Source::Split { scene, protocol } => ModelScope::Scene { protocol: *protocol, scene: *scene },
            Source::Recording(scene) => ModelScope::Scene { protocol: Protocol::Loo, scene: *scene },
            Source::Vru(_) | Source::VruStanding | Source::Scenario(_) | Source::Csv { .. } | Source::Bag { .. } => {
                ModelScope::AllScenes
            }
        }
    }

    /// The group it is listed under, as the terminal app and the recordings show it.
    pub fn group(&self) -> &'static str {
        match self {
            Source::Split { .. } => group::ETH_UCY_TEST,
            Source::Recording(_) => group::ETH_UCY_FULL,
            Source::Vru(_) | Source::VruStanding => group::VRU,
            Source::Scenario(_) => group::SCENARIO,
            Source::Csv { .. } => group::CSV,
            Source::Bag { .. } => group::BAG,
        }
    }

    /// Loads the windows; an error when there are none.
    pub fn load(&self, dir: &DataDir) -> Result<SourceWindows> {
        let t = self.load_tracks(dir)?;
        Ok(SourceWindows { scene: t.scene, scope: t.scope, windows: windows_of(&t.tracks) })
    }

    /// Loads the test tracks; an error when they give no window.
    pub fn load_tracks(&self, dir: &DataDir) -> Result<SourceTracks> {
        let scene = self.scene();
        let tracks = match self {
            Source::Split { scene: s, protocol } => {
                let tracks = dir.load_split(*s, Split::Test, *protocol)?;
                check_windows(&scene, &tracks, &dir.eth_ucy().join(s.name()).join("test"))?;
                tracks
            }
            Source::Recording(s) => {
                let tracks: Vec<Track> =
                    dir.load_all_recordings()?.into_iter().filter(|t| scene_of_file(&t.file) == s.name()).collect();
                check_windows(&scene, &tracks, &dir.eth_ucy().join("all_data"))?;
                tracks
            }
            Source::Vru(b) => {
                let tracks = load_vru(&dir.vru(), *b)?;
                check_windows(&scene, &tracks, &dir.vru().join(b.name()))?;
                tracks
            }
            Source::VruStanding => {
                let mut tracks = Vec::new();
                for b in Behaviour::STANDING {
                    tracks.extend(load_vru(&dir.vru(), b)?);
                }
                check_windows(&scene, &tracks, &dir.vru())?;
                tracks
            }
            Source::Scenario(s) => s.tracks(DEFAULT_SEED),
            Source::Csv { path, scene: sc } => {
                let tracks: Vec<Track> = load_user_csv_dir(path)?.into_iter().filter(|t| &t.scene == sc).collect();
                let folder = if path.is_file() {
                    path.parent().map(Path::to_path_buf).unwrap_or_default()
                } else {
                    path.clone()
                };
                // A user's track is forecast from its latest 8 samples (2.8 s) on; its
                // windows with a whole truth are what eval scores.
                check_windows_of(&scene, &tracks, &folder, Track::window_count_to_end, TO_END_NEEDS)?;
                tracks
            }
            Source::Bag { path, topic, .. } => {
                let bag = crate::data::bag::read_bag(path, topic.as_deref())?;
                let tracks = bag.tracks();
                if tracks.iter().all(|t| t.window_count_to_end() == 0) {
                    return Err(Error::data(
                        path,
                        format!(
                            "topic {}: every track is too short for one window ({TO_END_NEEDS}): give longer tracks",
                            bag.topic
                        ),
                    ));
                }
                tracks
            }
        };
        Ok(SourceTracks { scene, scope: self.scope(), tracks })
    }

    /// The filter's q: fitted on the scene's training split for ETH/UCY, else the
    /// external q ([`external_q`]).
    pub fn q(&self, dir: &DataDir) -> Result<f64> {
        match self {
            Source::Split { scene, protocol } => {
                Ok(fit_q_on_tracks(&dir.load_split(*scene, Split::Train, *protocol)?)?)
            }
            Source::Recording(scene) => Ok(fit_q_on_tracks(&dir.load_split(*scene, Split::Train, Protocol::Loo)?)?),
            _ => external_q(dir),
        }
    }

    /// The validation windows of the model that serves this source (for
    /// recalibration): the scene's validation split, or the all-scene models' one.
    pub fn validation(&self, dir: &DataDir) -> Result<Vec<Window>> {
        match self {
            Source::Split { scene, protocol } => Ok(windows_of(&dir.load_split(*scene, Split::Val, *protocol)?)),
            Source::Recording(scene) => Ok(windows_of(&dir.load_split(*scene, Split::Val, Protocol::Loo)?)),
            _ => {
                if !dir.has_eth_ucy() {
                    return Err(Error::data(
                        dir.eth_ucy(),
                        "recalibration needs the ETH/UCY validation tracks: run scripts/fetch-data.sh",
                    ));
                }
                Ok(windows_of(&dir.load_all_recordings_split(Split::Val)?))
            }
        }
    }
}
