//! Built-in scenarios: the paper's five out-of-distribution cases (walking at normal,
//! slow and fast speed, turning left, turning right), generated deterministically from
//! a seed. They are clean tracks; like every source, their observed samples get
//! simulated sensor noise at the chosen R level when a forecast is made.
//!
//! Speeds follow measured pedestrian gait: slow 0.7 m/s, normal 1.35 m/s, fast
//! 1.9 m/s (each with a per-pedestrian spread of about 8 %, and a small gait
//! oscillation of the speed); the turns are exactly 90 degrees at about 30 deg/s, starting at a
//! random sample between the 5th and the 15th.

use super::{SourceKind, Track, FRAME_STEP};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::f64::consts::PI;

/// Default seed of the built-in scenarios.
pub const DEFAULT_SEED: u64 = 7;
/// Samples per scenario track (11 windows each).
pub const TRACK_LEN: usize = 30;
/// Pedestrians per scenario.
pub const PEDS_PER_SCENARIO: usize = 6;

/// The five scenarios.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Scenario {
    WalkNormal,
    WalkSlow,
    WalkFast,
    TurnLeft,
    TurnRight,
}

impl Scenario {
    pub const ALL: [Scenario; 5] =
        [Scenario::WalkNormal, Scenario::WalkSlow, Scenario::WalkFast, Scenario::TurnLeft, Scenario::TurnRight];

    pub fn name(self) -> &'static str {
        match self {
            Scenario::WalkNormal => "walk_normal",
            Scenario::WalkSlow => "walk_slow",
            Scenario::WalkFast => "walk_fast",
            Scenario::TurnLeft => "turn_left",
            Scenario::TurnRight => "turn_right",
        }
    }

    /// Mean walking speed (m/s).
    pub fn speed_mps(self) -> f64 {
        match self {
            Scenario::WalkSlow => 0.7,
            Scenario::WalkFast => 1.9,
            _ => 1.35,
        }
    }

    /// Turn rate (rad/s, positive to the left) while turning.
    fn turn_rate(self) -> f64 {
        match self {
            Scenario::TurnLeft => PI / 6.0,
            Scenario::TurnRight => -PI / 6.0,
            _ => 0.0,
        }
    }

    pub fn parse_list(s: &str) -> Result<Vec<Scenario>, crate::error::ParamError> {
        if s == "all" {
            return Ok(Scenario::ALL.to_vec());
        }
        let list = s
            .split(',')
            .map(|p| {
                Scenario::ALL.into_iter().find(|sc| sc.name() == p.trim()).ok_or_else(|| {
                    crate::error::ParamError::Unknown {
                        what: "scenario",
                        value: p.into(),
                        expected: "walk_normal, walk_slow, walk_fast, turn_left, turn_right, all",
                    }
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        crate::error::no_repeats("`scene`", list.into_iter().map(Named).collect())
            .map(|v| v.into_iter().map(|n| n.0).collect())
    }

    /// The scenario's clean tracks for a seed.
    pub fn tracks(self, seed: u64) -> Vec<Track> {
        let index = Scenario::ALL.iter().position(|s| *s == self).unwrap_or(0) as u64;
        let mut rng = rand::rngs::StdRng::seed_from_u64(super::splitmix64(seed.wrapping_mul(31).wrapping_add(index)));
        let spread = Normal::new(1.0, 0.08).expect("valid normal");
        let dt = FRAME_STEP as f64 * super::FRAME_S;
        (0..PEDS_PER_SCENARIO)
            .map(|p| {
                let factor: f64 = spread.sample(&mut rng);
                let speed = self.speed_mps() * factor.clamp(0.75, 1.25);
                let mut heading = rng.random_range(0.0..2.0 * PI);
                let turn_start = rng.random_range(4..15usize);
                let turn_samples = ((PI / 2.0) / self.turn_rate().abs().max(1e-9) / dt).round() as usize;
                let gait_phase = rng.random_range(0.0..2.0 * PI);
                let mut pos = [rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)];
                let mut xy = Vec::with_capacity(TRACK_LEN);
                for k in 0..TRACK_LEN {
                    xy.push(pos);
                    let turning = self.turn_rate() != 0.0 && k >= turn_start && k < turn_start + turn_samples;
                    if turning {
                        heading += self.turn_rate().signum() * (PI / 2.0) / turn_samples as f64;
                    }
                    let v = speed * (1.0 + 0.03 * (gait_phase + k as f64 * 1.7).sin());
                    pos = [pos[0] + v * dt * heading.cos(), pos[1] + v * dt * heading.sin()];
                }
                Track {
                    source: SourceKind::Scenario,
                    scene: self.name().to_string(),
                    file: self.name().to_string(),
                    ped_id: (p + 1).to_string(),
                    frames: (0..TRACK_LEN as i64).map(|k| k * FRAME_STEP).collect(),
                    xy,
                }
            })
            .collect()
    }
}

/// The tracks of every scenario for a seed, scenario by scenario.
pub fn all_tracks(seed: u64) -> Vec<Track> {
    Scenario::ALL.iter().flat_map(|s| s.tracks(seed)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenarios_are_deterministic_and_realistic() {
        assert_eq!(all_tracks(3), all_tracks(3));
        assert_ne!(all_tracks(3), all_tracks(4));
        for sc in Scenario::ALL {
            for t in sc.tracks(DEFAULT_SEED) {
                let v = t.mean_speed_mps();
                assert!((v / sc.speed_mps() - 1.0).abs() < 0.3, "{} speed {v}", sc.name());
                assert_eq!(t.window_count(), TRACK_LEN - 19);
            }
        }
    }

    #[test]
    fn turns_turn_the_right_way() {
        for (sc, sign) in [(Scenario::TurnLeft, 1.0), (Scenario::TurnRight, -1.0)] {
            for t in sc.tracks(DEFAULT_SEED) {
                let (a, b) = (t.xy[1], t.xy[0]);
                let (c, d) = (t.xy[TRACK_LEN - 1], t.xy[TRACK_LEN - 2]);
                let h0 = (a[1] - b[1]).atan2(a[0] - b[0]);
                let h1 = (c[1] - d[1]).atan2(c[0] - d[0]);
                let turn = (h1 - h0 + 3.0 * PI).rem_euclid(2.0 * PI) - PI;
                assert!((turn * sign - PI / 2.0).abs() < 0.2, "{} turned {turn}", sc.name());
            }
        }
    }
}

/// A scenario shown by its name (for [`crate::error::no_repeats`]).
#[derive(PartialEq)]
struct Named(Scenario);

impl std::fmt::Display for Named {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.0.name())
    }
}
