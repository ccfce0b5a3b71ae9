//! From windows and filter states to network inputs and targets, in the frame of the
//! last observed heading (SPEC 3).
//!
//! The frame (origin, heading) and the speed come from the filter's last observed
//! posterior mean, in training and at test time alike. The observed positions fed to
//! the network are the filter's means at test time and one sampled trajectory (CTS or
//! FFBS) in training, so that the network learns from the spread of trajectories that
//! the sensing noise allows.

use crate::data::{Window, OBS_LEN, PRED_LEN};
use crate::filter::{CvFilter, MeasurementNoise, RLevel, Sampler};
use crate::forecast::Observation;
use crate::uncertainty::Cov2;
use rand::Rng;

/// Features per observed step: position relative to the last observed position,
/// displacement from the previous step, and the sensing covariance
/// `(Sxx, Sxy, Syy) / (0.3 m)^2`.
pub const IN_FEATURES: usize = 7;
/// Features per observed step with the filter's innovation (a network's `nis_input`).
pub const MAX_IN_FEATURES: usize = IN_FEATURES + 1;
/// Scale of the sensing covariance features and outputs (m^2).
pub const SENSING_SCALE_M2: f64 = 0.09;

/// Index of the innovation feature in [`Example::feats`].
const IN_NIS: usize = MAX_IN_FEATURES - 1;

/// One window as the network sees it.
#[derive(Clone, Debug, PartialEq)]
pub struct Example {
    /// Per observed step: position and displacement in the heading frame, the sensing
    /// covariance, and the filter's normalised innovation (used when the network has
    /// `nis_input`).
    pub feats: [[f32; MAX_IN_FEATURES]; OBS_LEN],
    /// Observed speed (m/s).
    pub speed: f32,
    /// `(cos, sin)` of the heading.
    pub heading: [f64; 2],
    /// Last observed position (m), the origin of the outputs.
    pub origin: [f64; 2],
    /// The window's identity (a hash; 0 in training), which seeds its dropout masks.
    pub id: u64,
    /// The filter's consistency over the observed samples ([`Observation::nis`]; 1 in
    /// training), which picks the shrink toward the filter.
    pub nis: f64,
}

/// Training targets of one example: the clean future in the heading frame (m) and the
/// filter's sensing covariance of the future steps in units of 0.09 m^2.
#[derive(Clone, Debug, PartialEq)]
pub struct Targets {
    pub future: [[f32; 2]; PRED_LEN],
    pub sensing: [[f32; 3]; PRED_LEN],
}

impl Example {
    /// Builds the inputs from observed positions (m), their sensing covariances, and
    /// the filter's last velocity (m/s) and position (m), which set the frame.
    pub fn new(positions: &[[f64; 2]], sensing: &[Cov2], velocity: [f64; 2], origin: [f64; 2]) -> Self {
        let speed = (velocity[0] * velocity[0] + velocity[1] * velocity[1]).sqrt();
        let heading = if speed > 1e-9 { [velocity[0] / speed, velocity[1] / speed] } else { [1.0, 0.0] };
        let mut feats = [[0.0f32; MAX_IN_FEATURES]; OBS_LEN];
        for k in 0..OBS_LEN {
            let rel = rotate_into(heading, [positions[k][0] - origin[0], positions[k][1] - origin[1]]);
            let disp = if k == 0 {
                [0.0, 0.0]
            } else {
                rotate_into(heading, [positions[k][0] - positions[k - 1][0], positions[k][1] - positions[k - 1][1]])
            };
            let s = rotate_cov_into(heading, sensing[k]).scale(1.0 / SENSING_SCALE_M2);
            feats[k] = [rel[0], rel[1], disp[0], disp[1], s.xx, s.xy, s.yy, 1.0].map(|v| v as f32);
        }
        Example { feats, speed: speed as f32, heading, origin, id: 0, nis: 1.0 }
    }

    /// The inputs at test time: the filter's posterior over the observed samples.
    pub fn from_observation(obs: &Observation) -> Self {
        let positions: Vec<[f64; 2]> = obs.run.posterior.iter().map(|s| s.position()).collect();
        let sensing: Vec<Cov2> = obs.run.posterior.iter().map(|s| s.position_cov()).collect();
        let last = obs.run.posterior[OBS_LEN - 1];
        let mut e = Example {
            id: obs.id,
            nis: obs.nis(),
            ..Example::new(&positions, &sensing, last.velocity(), last.position())
        };
        e.set_innovations(&crate::filter::normalised_innovations(&obs.filter, &obs.run, &obs.measured));
        e
    }

    /// Sets the innovation feature of each step (clipped to [0, 10]).
    pub fn set_innovations(&mut self, innovations: &[f64]) {
        for (f, v) in self.feats.iter_mut().zip(innovations) {
            f[IN_NIS] = v.clamp(0.0, 10.0) as f32;
        }
    }

    /// A heading-frame offset (m) back to a world position.
    pub fn to_world(&self, p: [f64; 2]) -> [f64; 2] {
        let [c, s] = self.heading;
        [self.origin[0] + c * p[0] - s * p[1], self.origin[1] + s * p[0] + c * p[1]]
    }

    /// A heading-frame covariance back to the world frame.
    pub fn cov_to_world(&self, cov: Cov2) -> Cov2 {
        rotate_cov_into([self.heading[0], -self.heading[1]], cov)
    }
}

/// Rotates a world vector into the frame whose x axis is `heading`.
fn rotate_into(heading: [f64; 2], v: [f64; 2]) -> [f64; 2] {
    let [c, s] = heading;
    [c * v[0] + s * v[1], -s * v[0] + c * v[1]]
}

/// `R^T C R` for the rotation `R` of `heading`.
fn rotate_cov_into(heading: [f64; 2], cov: Cov2) -> Cov2 {
    let [c, s] = heading;
    let j = [[c, s], [-s, c]];
    crate::filter::sandwich(j, cov)
}

/// How training examples depart from the paper's recipe (SPEC 7). The default is the
/// paper's: matched white noise, sampled trajectories as inputs, no augmentation.
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct ExampleRecipe {
    /// Draw the simulated noise apart from the filter's assumed level
    /// ([`MeasurementNoise::draw_robust`]) instead of matching it.
    #[serde(default)]
    pub robust_noise: bool,
    /// Fraction of examples whose inputs are the filter's means, as at test time,
    /// instead of a sampled trajectory.
    #[serde(default)]
    pub mean_inputs: f64,
    /// Mirror half of the windows (x -> -x in the world frame).
    #[serde(default)]
    pub mirror: bool,
    /// Rescale each window about its last observed position by a factor drawn
    /// log-uniformly from this range (the same walk slower or faster).
    #[serde(default)]
    pub scale: Option<[f64; 2]>,
    /// Fraction of the windows that walk (over 2 m in their 20 samples) made into a
    /// start: the pedestrian stands at its first position for the 8 observed samples,
    /// then walks the window's own first 12 steps.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub starts: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// How far a window must walk (m, first to last of its 20 samples) to be made a start.
const START_MIN_WALK_M: f64 = 2.0;

/// A window's clean positions after the recipe's mirroring and rescaling (no random
/// draws when both are off, so the paper's recipe draws what it always drew).
fn augmented<R: Rng + ?Sized>(window: &Window, recipe: &ExampleRecipe, rng: &mut R) -> Vec<[f64; 2]> {
    let mut xy = window.xy.to_vec();
    if recipe.mirror && rng.random::<bool>() {
        xy.iter_mut().for_each(|p| p[0] = -p[0]);
    }
    if let Some([lo, hi]) = recipe.scale {
        let f = (lo.ln() + rng.random::<f64>() * (hi.ln() - lo.ln())).exp();
        let o = xy[OBS_LEN - 1];
        xy.iter_mut().for_each(|p| *p = [o[0] + f * (p[0] - o[0]), o[1] + f * (p[1] - o[1])]);
    }
    if recipe.starts > 0.0 && rng.random::<f64>() < recipe.starts {
        let (first, last) = (xy[0], xy[xy.len() - 1]);
        if (last[0] - first[0]).hypot(last[1] - first[1]) > START_MIN_WALK_M {
            return as_start(&xy);
        }
    }
    xy
}

/// A walk made into a start: 8 samples standing at its first position, then its first
/// 12 steps.
fn as_start(xy: &[[f64; 2]]) -> Vec<[f64; 2]> {
    std::iter::repeat_n(xy[0], OBS_LEN).chain(xy[1..=PRED_LEN].iter().copied()).collect()
}

/// One training example of a window for one member: noisy measurements at a randomised
/// R level, the filter over all 20 samples, one sampled trajectory of states; the
/// inputs come from the sample's observed part (or the filter's means, per the recipe)
/// and the filter's covariances, the targets are the clean future and the filter's
/// future covariances.
pub fn training_example<R: Rng + ?Sized>(
    window: &Window,
    q: f64,
    sampler: Sampler,
    recipe: &ExampleRecipe,
    rng: &mut R,
) -> (Example, Targets) {
    let r_level: RLevel = crate::filter::draw_training_r_level(rng);
    let filter = CvFilter::for_r_level(q, r_level).expect("q >= 0 and sigma_R > 0 are checked upstream");
    let clean = augmented(window, recipe, rng);
    let noise = if recipe.robust_noise { MeasurementNoise::draw_robust(rng) } else { MeasurementNoise::Matched };
    let z = noise.measure(&clean, r_level.simulated_sigma_m(), rng);
    let run = filter.run(&z);
    let use_means = recipe.mean_inputs > 0.0 && rng.random::<f64>() < recipe.mean_inputs;
    let positions: Vec<[f64; 2]> = if use_means {
        run.posterior[..OBS_LEN].iter().map(|s| s.position()).collect()
    } else {
        let states = sampler.sample(&filter, &run, rng);
        states[..OBS_LEN].iter().map(|s| [s[0], s[1]]).collect()
    };
    let sensing: Vec<Cov2> = run.posterior[..OBS_LEN].iter().map(|s| s.position_cov()).collect();
    let last = run.posterior[OBS_LEN - 1];
    let mut example = Example::new(&positions, &sensing, last.velocity(), last.position());
    example.set_innovations(&crate::filter::normalised_innovations(&filter, &run, &z[..OBS_LEN]));
    let mut future = [[0.0f32; 2]; PRED_LEN];
    let mut sens = [[0.0f32; 3]; PRED_LEN];
    for k in 0..PRED_LEN {
        let p = clean[OBS_LEN + k];
        let rel = rotate_into(example.heading, [p[0] - example.origin[0], p[1] - example.origin[1]]);
        future[k] = [rel[0] as f32, rel[1] as f32];
        let s =
            rotate_cov_into(example.heading, run.posterior[OBS_LEN + k].position_cov()).scale(1.0 / SENSING_SCALE_M2);
        sens[k] = [s.xx as f32, s.xy as f32, s.yy as f32];
    }
    (example, Targets { future, sensing: sens })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_start_stands_then_walks_the_window_s_first_steps() {
        let walk: Vec<[f64; 2]> = (0..20).map(|k| [0.5 * k as f64, 0.1 * k as f64]).collect();
        let s = as_start(&walk);
        assert_eq!(s.len(), 20);
        assert!(s[..OBS_LEN].iter().all(|p| *p == walk[0]));
        assert_eq!(&s[OBS_LEN..], &walk[1..13]);
    }

    #[test]
    fn heading_frame_round_trips() {
        let positions: Vec<[f64; 2]> = (0..8).map(|k| [1.0 + 0.3 * k as f64, 2.0 + 0.4 * k as f64]).collect();
        let sensing = vec![Cov2::new(0.02, 0.005, 0.03); 8];
        let e = Example::new(&positions, &sensing, [0.75, 1.0], positions[7]);
        assert!((e.speed - 1.25).abs() < 1e-6);
        // Along the heading, the observed points lie on the negative x axis.
        for k in 0..8 {
            assert!(e.feats[k][1].abs() < 1e-6, "{:?}", e.feats[k]);
            assert!((e.feats[k][0] + 0.5 * (7 - k) as f32).abs() < 1e-5);
        }
        let w = e.to_world([1.0, 0.5]);
        let back = rotate_into(e.heading, [w[0] - e.origin[0], w[1] - e.origin[1]]);
        assert!((back[0] - 1.0).abs() < 1e-12 && (back[1] - 0.5).abs() < 1e-12);
        let c = Cov2::new(0.3, 0.1, 0.2);
        let round = e.cov_to_world(rotate_cov_into(e.heading, c));
        assert!((round.xx - c.xx).abs() < 1e-12 && (round.xy - c.xy).abs() < 1e-12 && (round.yy - c.yy).abs() < 1e-12);
    }
}
