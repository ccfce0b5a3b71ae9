//! Trajectory data (SPEC 1): tracks from ETH/UCY, the VRU real-world set, the user's
//! own CSV files and the built-in scenarios; windows of 8 observed + 12 future samples
//! at 0.4 s; the `loo` and `paper` protocols.
//!
//! Every track is stored at 0.4 s with ETH/UCY frame numbers (one frame = 0.04 s, so
//! consecutive samples are 10 frames apart). Real-world and user tracks are resampled
//! to that grid by linear interpolation in time ([`resample`]).

pub mod bag;
pub mod crowd;
mod eth_ucy;
pub mod scenarios;
mod user_csv;
mod vru;

pub use eth_ucy::{parse_eth_ucy, read_eth_ucy_file};
pub use user_csv::{load_user_csv_dir, parse_user_csv, read_user_csv};
pub use vru::{load_vru, parse_vru, read_vru_file, Behaviour};

mod loading;
mod resampling;
mod scenes;
mod seeds;

pub use loading::DataDir;
pub use resampling::{resample, suspicious_median_step, MAX_GAP_S, SUSPICIOUS_STEP_S};
pub use scenes::{scene_of_file, Protocol, Scene, Split, PAPER_SPLIT_SEED};
pub(crate) use seeds::splitmix64;
pub use seeds::{fnv1a, FNV_OFFSET};

use serde::{Deserialize, Serialize};
use std::fmt;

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
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum SourceKind {
    EthUcy,
    Vru,
    Scenario,
    UserCsv,
    /// People tracked in a robot log (a ROS 2 bag or MCAP file, [`bag`]).
    UserBag,
}

impl SourceKind {
    pub fn name(self) -> &'static str {
        match self {
            SourceKind::EthUcy => "eth_ucy",
            SourceKind::Vru => "vru",
            SourceKind::Scenario => "scenario",
            SourceKind::UserCsv => "user_csv",
            SourceKind::UserBag => "user_bag",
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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

/// All windows of a set of tracks, in track order.
pub fn windows_of(tracks: &[Track]) -> Vec<Window> {
    tracks.iter().flat_map(|t| t.windows()).collect()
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
