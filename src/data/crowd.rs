//! The pedestrians around a window: every other pedestrian of the same file present at
//! the window's last observed frame, with where they walked over the observed span.
//! A forecast is read against them: a miss caused by an interaction shows.

use super::{Window, FRAME_STEP, OBS_LEN};
use std::collections::HashMap;

/// Positions of every pedestrian by frame, indexed by file and frame (built from
/// windows, whose clean positions overlap: each (pedestrian, frame) is kept once).
#[derive(Debug, Default)]
pub struct Crowd {
    /// Per pedestrian (file, id): position by frame.
    tracks: Vec<HashMap<i64, [f64; 2]>>,
    /// Per pedestrian, its id.
    names: Vec<String>,
    ids: HashMap<(String, String), usize>,
    /// (file, frame) -> the pedestrians present.
    present: HashMap<(String, i64), Vec<usize>>,
}

/// One neighbour of a window.
#[derive(Clone, Debug, PartialEq)]
pub struct Neighbour {
    pub ped_id: String,
    /// Positions at the observed frames where the pedestrian was seen, oldest first;
    /// the last is at the window's last observed frame.
    pub track: Vec<[f64; 2]>,
}

impl Crowd {
    /// The crowd of a set of windows (typically all windows of a scene).
    pub fn from_windows(windows: &[Window]) -> Self {
        let mut crowd = Crowd::default();
        for w in windows {
            let key = (w.file.clone(), w.ped_id.clone());
            let next = crowd.tracks.len();
            let i = *crowd.ids.entry(key).or_insert(next);
            if i == next {
                crowd.tracks.push(HashMap::new());
                crowd.names.push(w.ped_id.clone());
            }
            for (k, p) in w.xy.iter().enumerate() {
                let frame = w.start_frame + k as i64 * FRAME_STEP;
                if crowd.tracks[i].insert(frame, *p).is_none() {
                    crowd.present.entry((w.file.clone(), frame)).or_default().push(i);
                }
            }
        }
        crowd
    }

    /// The other pedestrians present at `w`'s last observed frame, by id.
    pub fn around(&self, w: &Window) -> Vec<Neighbour> {
        let last = w.start_frame + (OBS_LEN as i64 - 1) * FRAME_STEP;
        let me = self.ids.get(&(w.file.clone(), w.ped_id.clone()));
        let mut out: Vec<Neighbour> = self
            .present
            .get(&(w.file.clone(), last))
            .into_iter()
            .flatten()
            .filter(|&&i| Some(&i) != me)
            .map(|&i| {
                let track = (0..OBS_LEN as i64)
                    .filter_map(|k| self.tracks[i].get(&(w.start_frame + k * FRAME_STEP)).copied())
                    .collect();
                Neighbour { ped_id: self.names[i].clone(), track }
            })
            .collect();
        out.sort_by(|a, b| a.ped_id.cmp(&b.ped_id));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{SourceKind, WINDOW_LEN};

    fn window(ped: &str, start: i64, x0: f64) -> Window {
        let mut xy = [[0.0; 2]; WINDOW_LEN];
        for (k, p) in xy.iter_mut().enumerate() {
            *p = [x0 + k as f64, 0.0];
        }
        Window {
            source: SourceKind::Scenario,
            scene: "s".into(),
            file: "f".into(),
            ped_id: ped.into(),
            start_frame: start,
            xy,
            known: crate::data::PRED_LEN,
        }
    }

    #[test]
    fn neighbours_are_the_others_present_at_the_last_observed_frame() {
        // a: frames 0..190; b: frames 50..240 (present at a's last observed frame 70,
        // seen from frame 50 on); c: frames 100.. (not yet there at frame 70).
        let (a, b, c) = (window("a", 0, 0.0), window("b", 50, 100.0), window("c", 100, 200.0));
        let crowd = Crowd::from_windows(&[a.clone(), b, c, window("a", 10, 1.0)]);
        let n = crowd.around(&a);
        assert_eq!(n.len(), 1);
        assert_eq!(n[0].ped_id, "b");
        // b at frames 50, 60, 70: its samples 0, 1, 2.
        assert_eq!(n[0].track, vec![[100.0, 0.0], [101.0, 0.0], [102.0, 0.0]]);
        // Another file's pedestrians are not around.
        let mut other = window("d", 0, 0.0);
        other.file = "g".into();
        assert!(crowd.around(&other).is_empty());
    }
}
