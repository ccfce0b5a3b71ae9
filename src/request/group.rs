//! A group of test windows: a scene's tracks with the filter's q, their windows made a
//! block of whole tracks at a time.

use crate::data::{Track, Window};
use crate::model::store::ModelScope;
use crate::source::Source;

/// A named group of test windows with the filter's q for it.
#[derive(Clone)]
pub struct Group {
    /// The source the windows are of.
    pub source: Source,
    pub scene: String,
    pub scope: ModelScope,
    /// The test tracks. Their windows are made a block at a time, so that memory is
    /// bounded by the block, not by the input (a CSV of a million windows).
    pub tracks: Vec<Track>,
    /// `starts[i]`: the index of track `i`'s first window; the last entry is the count.
    starts: Vec<usize>,
    /// Validation windows for recalibration (empty unless asked for).
    pub val: Vec<Window>,
    pub q: f64,
    /// The windows include each track's last ones, with a partial future
    /// ([`crate::data::Track::windows_to_end`]).
    pub to_end: bool,
    /// The most windows of a block ([`Group::blocks`]; [`BLOCK_WINDOWS`]).
    block_windows: usize,
}

/// Windows made and forecast at a time by `pedcast eval` (whole tracks, so a block can
/// hold more): about 30 MB of windows.
pub const BLOCK_WINDOWS: usize = 65_536;

impl Group {
    pub fn new(source: Source, scene: String, scope: ModelScope, tracks: Vec<Track>, val: Vec<Window>, q: f64) -> Self {
        let starts = first_windows(&tracks, Track::window_count);
        Group { source, scene, scope, tracks, starts, val, q, to_end: false, block_windows: BLOCK_WINDOWS }
    }

    /// The same group with each track's last windows too, whose future is recorded in
    /// part or not at all (down to the latest 8 observed samples).
    pub fn with_windows_to_end(self) -> Self {
        let starts = first_windows(&self.tracks, Track::window_count_to_end);
        Group { starts, to_end: true, ..self }
    }

    /// A track's windows, as the group makes them.
    fn track_windows<'a>(&self, t: &'a Track) -> Box<dyn Iterator<Item = Window> + 'a> {
        if self.to_end {
            Box::new(t.windows_to_end())
        } else {
            Box::new(t.windows())
        }
    }

    /// How many windows have their whole 4.8 s truth recorded (all but the tracks'
    /// last ones where the group has those).
    pub fn full_truth_len(&self) -> usize {
        self.tracks.iter().map(Track::window_count).sum()
    }

    /// How many windows the tracks give.
    pub fn len(&self) -> usize {
        self.starts.last().copied().unwrap_or(0)
    }

    /// Whether the tracks give no window.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Every window, in order (for a recording, which holds them anyway).
    pub fn windows(&self) -> Vec<Window> {
        self.tracks.iter().flat_map(|t| self.track_windows(t)).collect()
    }

    /// The windows at the increasing global `indices`.
    pub fn windows_at(&self, indices: impl Iterator<Item = usize>) -> Vec<Window> {
        let mut out = Vec::new();
        let mut t = 0;
        let mut current: Option<Vec<Window>> = None;
        for i in indices {
            while self.starts[t + 1] <= i {
                t += 1;
                current = None;
            }
            let ws = current.get_or_insert_with(|| self.track_windows(&self.tracks[t]).collect());
            out.push(ws[i - self.starts[t]].clone());
        }
        out
    }

    /// The windows in blocks of whole tracks, about [`BLOCK_WINDOWS`] each: (the global
    /// index of the block's first window, its windows).
    pub fn blocks(&self) -> impl Iterator<Item = (usize, Vec<Window>)> + '_ {
        self.block_tracks().into_iter().map(|range| self.block_of_tracks(range))
    }

    /// Block `b` of [`Group::blocks`] alone (none past the last), without making the
    /// windows of the blocks before it.
    pub fn block(&self, b: usize) -> Option<(usize, Vec<Window>)> {
        self.block_tracks().get(b).map(|range| self.block_of_tracks(range.clone()))
    }

    /// The tracks of each block: whole tracks, up to `block_windows` windows (at least
    /// one track).
    fn block_tracks(&self) -> Vec<std::ops::Range<usize>> {
        let mut out = Vec::new();
        let mut t = 0;
        while t < self.tracks.len() {
            let first = self.starts[t];
            let mut end = t + 1;
            while end < self.tracks.len() && self.starts[end + 1] - first <= self.block_windows {
                end += 1;
            }
            out.push(t..end);
            t = end;
        }
        out
    }

    fn block_of_tracks(&self, range: std::ops::Range<usize>) -> (usize, Vec<Window>) {
        let first = self.starts[range.start];
        (first, self.tracks[range].iter().flat_map(|tr| self.track_windows(tr)).collect())
    }

    /// The same group without its validation windows (what forecasting it needs).
    pub fn without_validation(&self) -> Group {
        Group { val: Vec::new(), ..self.clone() }
    }

    /// The same group in blocks of at most `n` windows (whole tracks; for tests of
    /// block-by-block work on small inputs).
    pub fn with_block_windows(self, n: usize) -> Self {
        Group { block_windows: n.max(1), ..self }
    }
}

/// Each track's first window's index among all of them, `count` windows a track, then
/// the total.
fn first_windows(tracks: &[Track], count: fn(&Track) -> usize) -> Vec<usize> {
    let mut starts = Vec::with_capacity(tracks.len() + 1);
    let mut n = 0;
    for t in tracks {
        starts.push(n);
        n += count(t);
    }
    starts.push(n);
    starts
}
