//! Trajectory data (SPEC 1): tracks from ETH/UCY, the VRU real-world set, the user's
//! own CSV files and the built-in scenarios; windows of 8 observed + 12 future samples
//! at 0.4 s; the `loo` and `paper` protocols.
//!
//! Every track is stored at 0.4 s with ETH/UCY frame numbers (one frame = 0.04 s, so
//! consecutive samples are 10 frames apart). Real-world and user tracks are resampled
//! to that grid by linear interpolation in time ([`resample`]).

pub mod crowd;
mod eth_ucy;
pub mod scenarios;
mod user_csv;
mod vru;

pub use eth_ucy::{parse_eth_ucy, read_eth_ucy_file};
pub use user_csv::{load_user_csv_dir, parse_user_csv, read_user_csv};
pub use vru::{load_vru, parse_vru, read_vru_file, Behaviour};

use crate::error::{Error, ParamError, Result};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use serde::Serialize;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// Observed samples per window.
pub const OBS_LEN: usize = 8;
/// Future samples per window.
pub const PRED_LEN: usize = 12;
/// Samples per window.
pub const WINDOW_LEN: usize = OBS_LEN + PRED_LEN;
/// Frames between consecutive samples (ETH/UCY numbering: 10 frames = 0.4 s).
pub const FRAME_STEP: i64 = 10;
/// Seconds per frame.
pub const FRAME_S: f64 = 0.04;

/// Where a track comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum SourceKind {
    EthUcy,
    Vru,
    Scenario,
    UserCsv,
}

impl SourceKind {
    pub fn name(self) -> &'static str {
        match self {
            SourceKind::EthUcy => "eth_ucy",
            SourceKind::Vru => "vru",
            SourceKind::Scenario => "scenario",
            SourceKind::UserCsv => "user_csv",
        }
    }
}

impl fmt::Display for SourceKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// One pedestrian's track at 0.4 s (possibly with gaps in `frames`).
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    pub source: SourceKind,
    /// Scene or group: `eth`, `hotel`, ..., a VRU behaviour, a scenario name, a file.
    pub scene: String,
    /// The file the track was read from (file name only), or the scenario name.
    pub file: String,
    pub ped_id: String,
    /// Frame numbers, strictly increasing.
    pub frames: Vec<i64>,
    /// Positions (m).
    pub xy: Vec<[f64; 2]>,
}

impl Track {
    /// Mean speed over consecutive samples without gaps (m/s).
    pub fn mean_speed_mps(&self) -> f64 {
        let mut sum = 0.0;
        let mut n = 0;
        for i in 1..self.xy.len() {
            if self.frames[i] - self.frames[i - 1] == FRAME_STEP {
                sum += dist(self.xy[i], self.xy[i - 1]) / (FRAME_STEP as f64 * FRAME_S);
                n += 1;
            }
        }
        if n == 0 {
            0.0
        } else {
            sum / n as f64
        }
    }

    /// The runs of consecutive samples (no gap), as index ranges.
    pub fn contiguous_runs(&self) -> Vec<std::ops::Range<usize>> {
        let mut runs = Vec::new();
        let mut start = 0;
        for i in 1..=self.frames.len() {
            if i == self.frames.len() || self.frames[i] - self.frames[i - 1] != FRAME_STEP {
                if i > start {
                    runs.push(start..i);
                }
                start = i;
            }
        }
        runs
    }

    /// Number of windows this track yields.
    pub fn window_count(&self) -> usize {
        self.contiguous_runs().iter().map(|r| (r.len() + 1).saturating_sub(WINDOW_LEN)).sum()
    }

    /// The windows of this track, stride 1, never across a gap.
    pub fn windows(&self) -> impl Iterator<Item = Window> + '_ {
        self.contiguous_runs().into_iter().flat_map(move |r| {
            (r.start..(r.end + 1).saturating_sub(WINDOW_LEN)).map(move |s| self.window_at(s, PRED_LEN))
        })
    }

    /// Number of windows [`Track::windows_to_end`] yields.
    pub fn window_count_to_end(&self) -> usize {
        self.contiguous_runs().iter().map(|r| (r.len() + 1).saturating_sub(OBS_LEN)).sum()
    }

    /// Every window of 8 observed samples, stride 1, never across a gap, the latest
    /// included: those near a run's end have only the future samples that were
    /// recorded (`known` of 12, down to none), what a user forecasts from the end of a
    /// track.
    pub fn windows_to_end(&self) -> impl Iterator<Item = Window> + '_ {
        self.contiguous_runs().into_iter().flat_map(move |r| {
            let end = r.end;
            (r.start..(end + 1).saturating_sub(OBS_LEN))
                .map(move |s| self.window_at(s, (end - s - OBS_LEN).min(PRED_LEN)))
        })
    }

    /// The window from sample `s` with `known` future samples (the rest repeat the last
    /// known position: unknown).
    fn window_at(&self, s: usize, known: usize) -> Window {
        let mut xy = [[0.0; 2]; WINDOW_LEN];
        let have = OBS_LEN + known;
        xy[..have].copy_from_slice(&self.xy[s..s + have]);
        let last = xy[have - 1];
        for slot in &mut xy[have..] {
            *slot = last;
        }
        Window {
            source: self.source,
            scene: self.scene.clone(),
            file: self.file.clone(),
            ped_id: self.ped_id.clone(),
            start_frame: self.frames[s],
            xy,
            known,
        }
    }
}

pub(crate) fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// 20 consecutive clean samples of one pedestrian: 8 observed, 12 future.
#[derive(Clone, Debug, PartialEq)]
pub struct Window {
    pub source: SourceKind,
    pub scene: String,
    pub file: String,
    pub ped_id: String,
    /// Frame number of the first observed sample.
    pub start_frame: i64,
    /// Clean positions (m); after the `known` future samples, the last known position
    /// repeated.
    pub xy: [[f64; 2]; WINDOW_LEN],
    /// Future samples recorded: 12 for every window of [`Track::windows`]; fewer for the
    /// last windows of a track forecast to its end ([`Track::windows_to_end`]) and for a
    /// live stream's (0).
    pub known: usize,
}

impl Window {
    pub fn observed(&self) -> &[[f64; 2]] {
        &self.xy[..OBS_LEN]
    }

    /// The recorded future samples (`known` of them; all 12 but at a track's end).
    pub fn future(&self) -> &[[f64; 2]] {
        &self.xy[OBS_LEN..OBS_LEN + self.known]
    }

    /// Whether the whole 4.8 s future is recorded (what metrics need).
    pub fn has_full_truth(&self) -> bool {
        self.known == PRED_LEN
    }

    /// The observed speed (m/s): the displacement from the first to the last observed
    /// position over the observed span.
    pub fn observed_speed(&self) -> f64 {
        let (a, b) = (self.xy[0], self.xy[OBS_LEN - 1]);
        dist(a, b) / ((OBS_LEN - 1) as f64 * FRAME_STEP as f64 * FRAME_S)
    }

    /// A stable identifier: `source/scene/file/ped/start_frame`.
    pub fn id(&self) -> String {
        format!("{}/{}/{}/{}/{}", self.source, self.scene, self.file, self.ped_id, self.start_frame)
    }

    /// The window's last observed sample in seconds of its scene (what the recordings'
    /// `time` timeline and `--time` read).
    pub fn last_observed_seconds(&self) -> f64 {
        (self.start_frame + (OBS_LEN as i64 - 1) * FRAME_STEP) as f64 * FRAME_S
    }

    /// A seed derived from the window's identity and a base seed (FNV-1a then
    /// SplitMix64), so that every model sees the same simulated noise for a window.
    pub fn noise_seed(&self, base_seed: u64) -> u64 {
        splitmix64(fnv1a(FNV_OFFSET, self.id().as_bytes()) ^ splitmix64(base_seed))
    }
}

/// The FNV-1a offset basis: the hash of no bytes.
pub const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// FNV-1a (64 bit) of `bytes`, continuing from the hash `h` (start from [`FNV_OFFSET`]).
pub fn fnv1a(mut h: u64, bytes: &[u8]) -> u64 {
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

pub(crate) fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e3779b97f4a7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
    z ^ (z >> 31)
}

/// The five ETH/UCY scenes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Scene {
    Eth,
    Hotel,
    Univ,
    Zara1,
    Zara2,
}

impl Scene {
    pub const ALL: [Scene; 5] = [Scene::Eth, Scene::Hotel, Scene::Univ, Scene::Zara1, Scene::Zara2];
    pub const EXPECTED: &'static str = "eth, hotel, univ, zara1, zara2, all";

    pub fn name(self) -> &'static str {
        match self {
            Scene::Eth => "eth",
            Scene::Hotel => "hotel",
            Scene::Univ => "univ",
            Scene::Zara1 => "zara1",
            Scene::Zara2 => "zara2",
        }
    }

    /// Parses `eth|hotel|univ|zara1|zara2|all` into a list of scenes.
    pub fn parse_list(s: &str) -> Result<Vec<Scene>, ParamError> {
        if s == "all" {
            return Ok(Scene::ALL.to_vec());
        }
        crate::error::no_repeats("`scene`", s.split(',').map(|p| p.trim().parse()).collect::<Result<Vec<_>, _>>()?)
    }
}

impl fmt::Display for Scene {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Scene {
    type Err = ParamError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Scene::ALL.into_iter().find(|sc| sc.name() == s).ok_or_else(|| ParamError::Unknown {
            what: "scene",
            value: s.into(),
            expected: Scene::EXPECTED,
        })
    }
}

/// The scene that an ETH/UCY file name belongs to (`biwi_eth_train.txt` -> `eth`).
pub fn scene_of_file(file: &str) -> &'static str {
    let f = file.to_ascii_lowercase();
    if f.starts_with("biwi_eth") {
        "eth"
    } else if f.starts_with("biwi_hotel") {
        "hotel"
    } else if f.starts_with("students") || f.starts_with("uni_examples") {
        "univ"
    } else if f.starts_with("crowds_zara01") {
        "zara1"
    } else if f.starts_with("crowds_zara02") {
        "zara2"
    } else if f.starts_with("crowds_zara03") {
        "zara3"
    } else {
        "other"
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub const ALL: [Split; 3] = [Split::Train, Split::Val, Split::Test];

    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// How ETH/UCY is split into train, validation and test.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    /// Leave one scene out: the split files under `<scene>/{train,val,test}`.
    #[default]
    Loo,
    /// Within one scene: pedestrians split 80/20 into train and test with a fixed
    /// seed; one in eight of the training pedestrians is held out for validation.
    /// Scene `eth` is the paper's ETH set, the eth and hotel recordings pooled.
    Paper,
    /// The paper's split as the paper made it: the windows of the scene's recording
    /// (eth and hotel pooled for `eth`) shuffled with a fixed seed and split 80/20,
    /// one in eight training windows held out for validation. Overlapping windows of
    /// one walk fall on both sides, which flatters the test figures.
    #[serde(rename = "paper-windows")]
    PaperWindows,
}

impl Protocol {
    pub fn name(self) -> &'static str {
        match self {
            Protocol::Loo => "loo",
            Protocol::Paper => "paper",
            Protocol::PaperWindows => "paper-windows",
        }
    }
}

impl fmt::Display for Protocol {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Protocol {
    type Err = ParamError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "loo" => Ok(Protocol::Loo),
            "paper" => Ok(Protocol::Paper),
            "paper-windows" => Ok(Protocol::PaperWindows),
            other => Err(ParamError::Unknown {
                what: "protocol",
                value: other.into(),
                expected: "loo, paper, paper-windows",
            }),
        }
    }
}

/// Seed of the `paper` protocol's pedestrian split.
pub const PAPER_SPLIT_SEED: u64 = 2023;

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

/// The part of `items` (pedestrians or windows) that a `paper` protocol gives to a
/// split: shuffled with [`PAPER_SPLIT_SEED`], 20 % test, one in eight of the rest
/// validation, the rest training.
fn paper_part<T>(mut items: Vec<T>, split: Split) -> Vec<T> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(PAPER_SPLIT_SEED);
    items.shuffle(&mut rng);
    let n_test = (items.len() as f64 * 0.2).round() as usize;
    let n_val = ((items.len() - n_test) as f64 / 8.0).round() as usize;
    let mut rest = items.split_off(n_test);
    match split {
        Split::Test => items,
        Split::Val => {
            rest.truncate(n_val);
            rest
        }
        Split::Train => rest.split_off(n_val),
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

/// All windows of a set of tracks, in track order.
pub fn windows_of(tracks: &[Track]) -> Vec<Window> {
    tracks.iter().flat_map(|t| t.windows()).collect()
}

/// Raw samples further apart than this (s) are a gap that windows must not cross (CSV,
/// VRU and stream tracks alike).
pub const MAX_GAP_S: f64 = 0.5;

/// A median raw time step above this (s) looks like timestamps in milliseconds or
/// nanoseconds: CSV reading and the stream warn once.
pub const SUSPICIOUS_STEP_S: f64 = 30.0;

/// Resamples a timed track to 0.4 s by linear interpolation in time, starting at the
/// first timestamp. Sample times that fall in a gap longer than `max_gap_s` between raw
/// samples are left out, so that windows never cross the gap. `times` must be strictly
/// increasing (checked by the readers). Returns frame numbers and positions.
pub fn resample(times_s: &[f64], xy: &[[f64; 2]], max_gap_s: f64) -> (Vec<i64>, Vec<[f64; 2]>) {
    let mut frames = Vec::new();
    let mut out = Vec::new();
    let (Some(&t0), Some(&t_end)) = (times_s.first(), times_s.last()) else { return (frames, out) };
    let dt = FRAME_STEP as f64 * FRAME_S;
    let mut j = 0;
    let mut k: i64 = 0;
    loop {
        let t = t0 + k as f64 * dt;
        if t > t_end + 1e-9 {
            break;
        }
        while j + 1 < times_s.len() && times_s[j + 1] < t {
            j += 1;
        }
        let p = if j + 1 < times_s.len() {
            let (ta, tb) = (times_s[j], times_s[j + 1]);
            if tb - ta <= max_gap_s || (t - ta).abs() < 1e-9 {
                let w = ((t - ta) / (tb - ta)).clamp(0.0, 1.0);
                Some([xy[j][0] + w * (xy[j + 1][0] - xy[j][0]), xy[j][1] + w * (xy[j + 1][1] - xy[j][1])])
            } else {
                // In a gap: jump to the last grid time before its end in one step, so
                // that the work is bounded by the samples, not the gap's length.
                let next = ((tb - t0) / dt - 1e-9).ceil() as i64 - 1;
                k = k.max(next);
                None
            }
        } else {
            Some(xy[j])
        };
        if let Some(p) = p {
            frames.push(k * FRAME_STEP + (t0 / FRAME_S).round() as i64);
            out.push(p);
        }
        k += 1;
    }
    (frames, out)
}

/// At most `n` windows, evenly spaced (all when `n` is 0 or larger than the set).
pub fn thin(windows: Vec<Window>, n: usize) -> Vec<Window> {
    if n == 0 || windows.len() <= n {
        return windows;
    }
    let step = windows.len() as f64 / n as f64;
    (0..n).map(|i| windows[(i as f64 * step) as usize].clone()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(frames: Vec<i64>) -> Track {
        let xy = frames.iter().map(|&f| [f as f64, 0.0]).collect();
        Track { source: SourceKind::EthUcy, scene: "t".into(), file: "f".into(), ped_id: "1".into(), frames, xy }
    }

    #[test]
    fn windows_never_cross_gaps() {
        // 25 consecutive samples, a gap, then 20 more.
        let mut frames: Vec<i64> = (0..25).map(|k| k * 10).collect();
        frames.extend((0..20).map(|k| 1000 + k * 10));
        let t = track(frames);
        assert_eq!(t.window_count(), 6 + 1);
        let w: Vec<Window> = t.windows().collect();
        assert_eq!(w.len(), 7);
        assert_eq!(w[6].start_frame, 1000);
        for win in &w {
            for i in 1..WINDOW_LEN {
                assert_eq!(win.xy[i][0] - win.xy[i - 1][0], 10.0);
            }
        }
    }

    #[test]
    fn resampling_interpolates_linearly_and_skips_gaps() {
        let times: Vec<f64> = (0..=100).map(|k| k as f64 * 0.02).collect();
        let xy: Vec<[f64; 2]> = times.iter().map(|t| [2.0 * t, -t]).collect();
        let (frames, out) = resample(&times, &xy, 0.5);
        assert_eq!(frames.len(), 6);
        assert_eq!(frames[1] - frames[0], 10);
        for (k, p) in out.iter().enumerate() {
            let t = k as f64 * 0.4;
            assert!((p[0] - 2.0 * t).abs() < 1e-9 && (p[1] + t).abs() < 1e-9);
        }
        let (frames, _) = resample(&[0.0, 0.4, 3.0, 3.4], &[[0.0; 2]; 4], 0.5);
        assert_eq!(frames, vec![0, 10, 80]);
    }

    #[test]
    fn noise_seed_depends_on_window_identity() {
        let t = track((0..21).map(|k| k * 10).collect());
        let w: Vec<Window> = t.windows().collect();
        assert_ne!(w[0].noise_seed(1), w[1].noise_seed(1));
        assert_eq!(w[0].noise_seed(1), w[0].clone().noise_seed(1));
        assert_ne!(w[0].noise_seed(1), w[0].noise_seed(2));
    }
}
