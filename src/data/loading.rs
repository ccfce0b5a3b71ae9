//! The data folder: reading its ETH/UCY scenes and splits, VRU behaviours.

use super::scenes::paper_part;
use super::*;
use crate::error::{Error, Result};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use std::path::{Path, PathBuf};

/// The project's data folder (`data/` by default).
#[derive(Clone, Debug)]
pub struct DataDir {
    pub root: PathBuf,
}

impl DataDir {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        DataDir { root: root.into() }
    }

    pub fn eth_ucy(&self) -> PathBuf {
        self.root.join("eth_ucy")
    }

    pub fn vru(&self) -> PathBuf {
        self.root.join("real_world").join("vru")
    }

    /// True when the ETH/UCY data folder is there (some scene's split folders).
    pub fn has_eth_ucy(&self) -> bool {
        Scene::ALL.into_iter().any(|s| self.has_scene(s))
    }

    /// True when `scene`'s split folders (train, val, test) are all present: the one
    /// presence check of `data list`, `data stats`, the terminal app and the loaders.
    pub fn has_scene(&self, scene: Scene) -> bool {
        Split::ALL.into_iter().all(|split| self.eth_ucy().join(scene.name()).join(split.name()).is_dir())
    }

    pub fn has_vru(&self) -> bool {
        Behaviour::ALL.into_iter().any(|b| self.has_behaviour(b))
    }

    /// True when the VRU folder of behaviour `b` is present.
    pub fn has_behaviour(&self, b: Behaviour) -> bool {
        self.vru().join(b.name()).is_dir()
    }

    fn missing_eth_ucy(&self) -> Error {
        Error::data(
            self.eth_ucy(),
            "no ETH/UCY data here: run scripts/fetch-data.sh, or point pedcast at the data folder (`data_dir`)",
        )
    }

    /// The tracks of one scene and split under a protocol.
    pub fn load_split(&self, scene: Scene, split: Split, protocol: Protocol) -> Result<Vec<Track>> {
        if !self.has_eth_ucy() {
            return Err(self.missing_eth_ucy());
        }
        match protocol {
            Protocol::Loo if !self.has_scene(scene) => Err(Error::data(
                self.eth_ucy().join(scene.name()),
                "the scene's train, val and test folders are not all there: run scripts/fetch-data.sh",
            )),
            Protocol::Loo => read_txt_folder(&self.eth_ucy().join(scene.name()).join(split.name())),
            Protocol::Paper => {
                let mut tracks = self.paper_recording(scene)?;
                let mut keys: Vec<(String, String)> =
                    tracks.iter().map(|t| (t.file.clone(), t.ped_id.clone())).collect();
                keys.sort();
                keys.dedup();
                let chosen: std::collections::HashSet<(String, String)> = paper_part(keys, split).into_iter().collect();
                tracks.retain(|t| chosen.contains(&(t.file.clone(), t.ped_id.clone())));
                Ok(tracks)
            }
            Protocol::PaperWindows => {
                // Each window becomes a track of its own 20 samples.
                let windows: Vec<Track> = self
                    .paper_recording(scene)?
                    .iter()
                    .flat_map(|t| {
                        t.windows().map(|w| Track {
                            source: t.source,
                            scene: t.scene.clone(),
                            file: t.file.clone(),
                            ped_id: t.ped_id.clone(),
                            frames: (0..WINDOW_LEN as i64).map(|k| w.start_frame + k * FRAME_STEP).collect(),
                            xy: w.xy.to_vec(),
                        })
                    })
                    .collect();
                Ok(paper_part(windows, split))
            }
        }
    }

    /// The recording a `paper` protocol splits: the scene's whole recording (its `loo`
    /// test split), eth and hotel pooled for `eth` (the paper's "ETH hotel" set).
    fn paper_recording(&self, scene: Scene) -> Result<Vec<Track>> {
        let mut tracks = read_txt_folder(&self.eth_ucy().join(scene.name()).join("test"))?;
        if scene == Scene::Eth {
            tracks.extend(read_txt_folder(&self.eth_ucy().join(Scene::Hotel.name()).join("test"))?);
        }
        Ok(tracks)
    }

    /// The whole recordings of `all_data/` (used to train the all-scene models).
    pub fn load_all_recordings(&self) -> Result<Vec<Track>> {
        let dir = self.eth_ucy().join("all_data");
        if !dir.is_dir() {
            return Err(self.missing_eth_ucy());
        }
        read_txt_folder(&dir)
    }

    /// The whole recordings split by pedestrian for the all-scene models: one in ten
    /// pedestrians (seeded) is held out for validation (`Split::Val`), the rest is
    /// `Split::Train`; there is no test part (those models are tested elsewhere).
    pub fn load_all_recordings_split(&self, split: Split) -> Result<Vec<Track>> {
        let mut tracks = self.load_all_recordings()?;
        let mut keys: Vec<(String, String)> = tracks.iter().map(|t| (t.file.clone(), t.ped_id.clone())).collect();
        keys.sort();
        keys.dedup();
        let mut rng = rand::rngs::StdRng::seed_from_u64(PAPER_SPLIT_SEED);
        keys.shuffle(&mut rng);
        let n_val = (keys.len() as f64 / 10.0).round() as usize;
        let chosen: std::collections::HashSet<(String, String)> = match split {
            Split::Val => keys[..n_val].iter().cloned().collect(),
            Split::Train => keys[n_val..].iter().cloned().collect(),
            Split::Test => Default::default(),
        };
        tracks.retain(|t| chosen.contains(&(t.file.clone(), t.ped_id.clone())));
        Ok(tracks)
    }
}

/// Reads every `*.txt` in a folder, in file-name order.
fn read_txt_folder(dir: &Path) -> Result<Vec<Track>> {
    let entries = std::fs::read_dir(dir).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            Error::data(dir, "folder missing: run scripts/fetch-data.sh")
        } else {
            Error::io(dir, e)
        }
    })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "txt"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(Error::data(dir, "no .txt split files here: run scripts/fetch-data.sh"));
    }
    let mut tracks = Vec::new();
    for f in files {
        tracks.extend(read_eth_ucy_file(&f)?);
    }
    Ok(tracks)
}
