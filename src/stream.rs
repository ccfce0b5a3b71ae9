//! The stream engine under every live front end (`pedcast stream`, Python's
//! `Predictor`): agents' raw samples in, the forecasts that fall due out. Each agent's
//! samples are resampled to 0.4 s from its first sample by linear interpolation, as a
//! user CSV is (`data`'s gap rule: a gap over 0.5 s ends a run, and is jumped in one
//! step); once a run has 8 samples, and at every 0.4 s grid point after, the agent's
//! window falls due. The windows due at one frame are forecast in one batch through
//! the pipeline ([`crate::forecast::Pipeline`]). Optionally the network is weighted
//! online with the filter ([`crate::combine`]), the regions are recalibrated online
//! (adaptive conformal inference, [`crate::metrics::aci_step`]) and the sensor noise is
//! estimated from the windows seen (`auto`). Memory is bounded: per agent the last
//! samples of its run and the forecasts still awaiting a truth.

use crate::combine::OnlineCombination;
use crate::data::{SourceKind, Window, FRAME_S, FRAME_STEP, MAX_GAP_S, OBS_LEN, PRED_LEN, WINDOW_LEN};
use crate::forecast::{Forecast, Forecaster, KalmanBaseline, Pipeline, Sensing};
use serde::Deserialize;
use std::collections::HashMap;
use std::sync::Arc;

/// One input line of a stream: `{"t": 12.4, "agents": [{"id": "7", "x": 1.2, "y": 3.4}]}`
/// (seconds, metres; an id is text or a number).
#[derive(Debug, Deserialize)]
pub struct Frame {
    pub t: f64,
    agents: Vec<AgentSample>,
}

impl Frame {
    /// A line's frame, or what is wrong with it (the JSON parser's words).
    pub fn parse(line: &str) -> Result<Frame, String> {
        serde_json::from_str(line).map_err(|e| e.to_string())
    }

    /// Each agent's id and position.
    pub fn samples(&self) -> Vec<(String, [f64; 2])> {
        self.agents.iter().map(|a| (a.id.text(), [a.x, a.y])).collect()
    }
}

#[derive(Debug, Deserialize)]
struct AgentSample {
    id: AgentId,
    x: f64,
    y: f64,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum AgentId {
    Text(String),
    Number(serde_json::Number),
}

impl AgentId {
    fn text(&self) -> String {
        match self {
            AgentId::Text(s) => s.clone(),
            AgentId::Number(n) => n.to_string(),
        }
    }
}

/// One agent's resampling state.
struct Agent {
    /// The first sample's time: the grid is `t0 + k 0.4 s`.
    t0: f64,
    /// The last raw sample.
    last: (f64, [f64; 2]),
    /// The next grid index to fill.
    k: i64,
    /// The grid samples since the last gap, with their frames.
    run: Vec<(i64, [f64; 2])>,
}

impl Agent {
    fn new(t: f64, p: [f64; 2]) -> Self {
        Agent { t0: t, last: (t, p), k: 0, run: Vec::new() }
    }

    fn frame(&self, k: i64) -> i64 {
        k * FRAME_STEP + (self.t0 / FRAME_S).round() as i64
    }

    /// Takes a raw sample at `t` (after the last): fills the grid points up to it and
    /// returns, for each window that is due, the length of the run it ends at.
    fn push(&mut self, t: f64, p: [f64; 2]) -> Vec<usize> {
        let dt = FRAME_STEP as f64 * FRAME_S;
        // Only the last samples are ever read: memory stays bounded on a long stream.
        if self.run.len() > 4 * OBS_LEN {
            self.run.drain(..self.run.len() - OBS_LEN);
        }
        let mut due = Vec::new();
        let (ta, pa) = self.last;
        if self.run.is_empty() && self.k == 0 {
            // The first sample is the first grid point.
            self.run.push((self.frame(0), p));
            self.k = 1;
            self.last = (t, p);
            if self.run.len() >= OBS_LEN {
                due.push(self.run.len());
            }
            return due;
        }
        loop {
            let g = self.t0 + self.k as f64 * dt;
            if g > t + 1e-9 {
                break;
            }
            if t - ta <= MAX_GAP_S {
                let w = ((g - ta) / (t - ta)).clamp(0.0, 1.0);
                self.run.push((self.frame(self.k), [pa[0] + w * (p[0] - pa[0]), pa[1] + w * (p[1] - pa[1])]));
                if self.run.len() >= OBS_LEN {
                    due.push(self.run.len());
                }
            } else {
                // In a gap: the run ends; the grid goes on from the agent's first sample.
                // The gap is jumped in one step, to the last grid point before `t`, so
                // that an agent seen again at t = 1e12 costs no more than its samples
                // (as `data::resample` does).
                self.run.clear();
                let last_before = ((t - self.t0) / dt - 1e-9).ceil() - 1.0;
                if last_before > self.k as f64 {
                    self.k = last_before.min(i64::MAX as f64 / 2.0 / FRAME_STEP as f64) as i64;
                }
            }
            self.k += 1;
        }
        self.last = (t, p);
        due
    }

    /// The window whose observed part is the run's `upto` samples' last 8 (its future
    /// the last observed position repeated: unknown).
    fn window(&self, id: &str, scene: &str, upto: usize) -> Window {
        let obs = &self.run[upto - OBS_LEN..upto];
        let mut xy = [[0.0; 2]; WINDOW_LEN];
        for (i, (_, p)) in obs.iter().enumerate() {
            xy[i] = *p;
        }
        for slot in xy.iter_mut().skip(OBS_LEN) {
            *slot = obs[OBS_LEN - 1].1;
        }
        Window {
            source: SourceKind::UserCsv,
            scene: scene.to_string(),
            file: format!("{scene}.csv"),
            ped_id: id.to_string(),
            start_frame: obs[0].0,
            xy,
            known: 0,
        }
    }
}

/// The samples of one input line that were refused, by reason: one message per reason
/// with a count, however many agents (a line of 800,000 agents sharing an id is one
/// line on stderr, not 799,999).
#[derive(Default)]
struct Refusals {
    /// Per reason: how many, the first few agents (and whether there were more), the
    /// first message.
    by_reason: std::collections::BTreeMap<u8, (usize, Vec<String>, bool, String)>,
}

impl Refusals {
    /// Agents named in a grouped message.
    const NAMED: usize = 3;

    fn add(&mut self, reason: u8, id: &str, message: impl FnOnce() -> String) {
        let entry = self.by_reason.entry(reason).or_insert_with(|| (0, Vec::new(), false, message()));
        entry.0 += 1;
        if !entry.1.iter().any(|i| i == id) {
            if entry.1.len() < Self::NAMED {
                entry.1.push(id.to_string());
            } else {
                entry.2 = true;
            }
        }
    }

    fn lines(self) -> Vec<String> {
        self.by_reason
            .into_values()
            .map(|(n, ids, more, first)| match n {
                1 => first,
                _ => format!(
                    "{n} samples refused (agents {}{}); the first: {first}",
                    ids.join(", "),
                    if more { ", ..." } else { "" }
                ),
            })
            .collect()
    }
}

/// Forecasts awaiting their truths, per agent: what each step of a forecast is scored
/// against when the agent's grid sample `h + 1` steps after the last observed one
/// arrives (the lag of step `h`'s label).
struct AwaitingTruths<S> {
    /// Per agent: the frame of each forecast's last observed sample, and what it keeps.
    by_agent: HashMap<String, Vec<(i64, S)>>,
}

impl<S> AwaitingTruths<S> {
    fn new() -> Self {
        AwaitingTruths { by_agent: HashMap::new() }
    }

    /// The most forecasts one agent has awaiting truths.
    fn most_per_agent(&self) -> usize {
        self.by_agent.values().map(Vec::len).max().unwrap_or(0)
    }

    /// Keeps `kept` for the forecast of window `w` (made at its last observed sample).
    fn push(&mut self, w: &Window, kept: S) {
        let f0 = w.start_frame + (OBS_LEN as i64 - 1) * FRAME_STEP;
        self.by_agent.entry(w.ped_id.clone()).or_default().push((f0, kept));
    }

    /// Agent `id`'s new grid sample at `frame`: `score(h, kept)` for each forecast whose
    /// step `h` it is the truth of; forecasts with every truth in are dropped.
    fn arrive(&mut self, id: &str, frame: i64, mut score: impl FnMut(usize, &S)) {
        let Some(list) = self.by_agent.get_mut(id) else { return };
        for (f0, kept) in list.iter() {
            let k = (frame - f0) / FRAME_STEP;
            if (frame - f0) % FRAME_STEP == 0 && (1..=PRED_LEN as i64).contains(&k) {
                score((k - 1) as usize, kept);
            }
        }
        list.retain(|(f0, _)| frame - f0 < PRED_LEN as i64 * FRAME_STEP);
    }
}

/// Adaptive conformal inference along the stream, per horizon step, on the 1-sigma
/// predictive region: the miscoverage `alpha_h` it draws at (the region whose
/// chi-square(2) radius^2 is `-2 ln alpha_h`) moves by `gamma (alpha - err)` as each
/// forecast's step-`h` truth arrives, `alpha` the nominal `exp(-1/2)`.
struct OnlineScale {
    gamma: f64,
    alpha: [f64; PRED_LEN],
    pending: AwaitingTruths<Drawn>,
}

/// A forecast served under online recalibration: its means and predictive covariances
/// as the model gave them, and the radius^2 drawn at each step.
type Drawn = (Vec<[f64; 2]>, Vec<crate::uncertainty::Cov2>, [f64; PRED_LEN]);

/// The nominal miscoverage of the 1-sigma region of a 2D Gaussian.
fn one_sigma_alpha() -> f64 {
    (-0.5f64).exp()
}

impl OnlineScale {
    fn new(gamma: f64) -> Self {
        OnlineScale { gamma, alpha: [one_sigma_alpha(); PRED_LEN], pending: AwaitingTruths::new() }
    }

    /// An agent's new grid sample at `frame`: the truths it brings.
    fn arrive(&mut self, id: &str, frame: i64, p: [f64; 2]) {
        let (alpha, gamma) = (&mut self.alpha, self.gamma);
        self.pending.arrive(id, frame, |h, (means, covs, drawn)| {
            let d = [p[0] - means[h][0], p[1] - means[h][1]];
            let covered = covs[h].mahalanobis2(d) <= drawn[h];
            alpha[h] = crate::metrics::aci_step(alpha[h], gamma, one_sigma_alpha(), covered);
        });
    }

    /// Scales a forecast's regions to the radii drawn now and keeps it for its truths.
    fn serve(&mut self, w: &Window, f: &mut Forecast) {
        if !f.has_uncertainty {
            return;
        }
        let drawn: [f64; PRED_LEN] = std::array::from_fn(|h| crate::metrics::aci_radius2(self.alpha[h]));
        let means = f.steps.iter().map(|s| s.mean).collect();
        let covs = f.steps.iter().map(|s| s.predictive).collect();
        self.pending.push(w, (means, covs, drawn));
        for (s, r2) in f.steps.iter_mut().zip(drawn) {
            // The 1-sigma ellipse of the scaled covariance is the drawn region.
            let k = if r2.is_finite() { r2.max(0.0) } else { 1e6 };
            s.aleatoric = s.aleatoric.scale(k);
            s.epistemic = s.epistemic.scale(k);
            s.predictive = s.predictive.scale(k);
        }
    }
}

/// The network weighted online with the filter along the stream: the weights, and the
/// combined forecasts served (each step's weight and experts' means) awaiting their
/// truths.
struct OnlineMix {
    weights: OnlineCombination,
    pending: AwaitingTruths<Vec<crate::combine::Served>>,
}

impl OnlineMix {
    /// An agent's new grid sample at `frame`: the truths it brings.
    fn arrive(&mut self, id: &str, frame: i64, p: [f64; 2]) {
        let weights = &mut self.weights;
        self.pending.arrive(id, frame, |h, served| weights.learn(h, &served[h], p));
    }

    /// The window's combined forecast from the filter's and the network's, kept for its
    /// truths.
    fn serve(&mut self, w: &Window, kf: &Forecast, net: &Forecast) -> Forecast {
        let (combined, served) = self.weights.mix_now(kf, net);
        self.pending.push(w, served);
        combined
    }
}

/// `--r-level auto` along the stream: the windows seen so far, from which the sensor
/// noise and q are estimated anew each time their number doubles.
struct AutoNoise {
    seen: Vec<Window>,
    next_at: usize,
}

/// The windows of the first estimate under `--r-level auto`.
const AUTO_FIRST_WINDOWS: usize = 32;

/// The windows of the last estimate (later windows do not move it).
const AUTO_LAST_WINDOWS: usize = 2048;

impl AutoNoise {
    /// Takes the windows that fell due; a new estimate when their number reached the
    /// next doubling.
    fn observe(&mut self, windows: &[Window], probe: &Sensing) -> Option<crate::filter::NoiseEstimate> {
        if self.next_at > AUTO_LAST_WINDOWS {
            return None;
        }
        let room = AUTO_LAST_WINDOWS.saturating_sub(self.seen.len());
        self.seen.extend(windows.iter().take(room).cloned());
        if self.seen.len() < self.next_at {
            return None;
        }
        self.next_at *= 2;
        let estimate = crate::forecast::estimate_noise(&self.seen, probe).ok();
        if self.next_at > AUTO_LAST_WINDOWS {
            self.seen = Vec::new();
        }
        estimate
    }
}

/// The largest time a stream takes (s; about 300,000 years): beyond it a time is in
/// another unit (epoch nanoseconds are 1.7e18), and the 0.4 s grid's frame numbers
/// would not fit.
pub const MAX_TIME_S: f64 = 1e13;

/// The agents' first time steps the unit check reads ([`Streamer::take_warning`]).
const TIME_UNIT_STEPS: usize = 64;

/// What a [`Streamer`] holds ([`Streamer::held`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Held {
    pub agents: usize,
    pub samples_per_agent: usize,
    pub awaiting_per_agent: usize,
}

/// The most grid samples an agent's run holds: the last ones a window reads, with
/// room to take a sample's grid points before the run is cut back.
pub const MAX_RUN_SAMPLES: usize = 4 * OBS_LEN + 2;

/// The stream's state: each agent's resampling, and the forecaster that serves them.
pub struct Streamer {
    forecaster: Arc<dyn Forecaster>,
    sensing: Sensing,
    scene: String,
    agents: HashMap<String, Agent>,
    online: Option<OnlineScale>,
    mix: Option<OnlineMix>,
    auto: Option<AutoNoise>,
    /// The agents' first time steps (s), for the unit check; emptied once it is done.
    steps: Vec<f64>,
    /// Whether the unit check has been done (it warns once per stream).
    unit_checked: bool,
}

impl Streamer {
    pub fn new(forecaster: Arc<dyn Forecaster>, sensing: Sensing, scene: &str) -> Self {
        Streamer {
            forecaster,
            sensing,
            scene: scene.to_string(),
            agents: HashMap::new(),
            online: None,
            mix: None,
            auto: None,
            steps: Vec::new(),
            unit_checked: false,
        }
    }

    /// Once per stream, when the agents' first time steps have come in: a warning when
    /// their median is above 30 s, as reading a CSV warns (times in milliseconds or
    /// nanoseconds make every sample a gap, and nothing is ever forecast).
    pub fn take_warning(&mut self) -> Option<String> {
        if self.unit_checked || self.steps.len() < TIME_UNIT_STEPS {
            return None;
        }
        self.unit_checked = true;
        crate::data::suspicious_median_step(std::mem::take(&mut self.steps)).map(|median| {
            format!(
                "the median time step of the agents is {median} s: t must be seconds (milliseconds or \
                 nanoseconds would explain this)"
            )
        })
    }

    /// The same stream with the R level and q estimated from the windows seen so far
    /// (`--r-level auto`), starting from its sensing's.
    pub fn with_auto_noise(self) -> Self {
        Streamer { auto: Some(AutoNoise { seen: Vec::new(), next_at: AUTO_FIRST_WINDOWS }), ..self }
    }

    /// What the stream holds: the agents seen, and per agent the most grid samples and
    /// the most forecasts awaiting their truths (bounded whatever the input: the last
    /// samples of a run, the forecasts of the last 4.8 s).
    pub fn held(&self) -> Held {
        let awaiting = [
            self.online.as_ref().map_or(0, |o| o.pending.most_per_agent()),
            self.mix.as_ref().map_or(0, |m| m.pending.most_per_agent()),
        ];
        Held {
            agents: self.agents.len(),
            samples_per_agent: self.agents.values().map(|a| a.run.len()).max().unwrap_or(0),
            awaiting_per_agent: awaiting.into_iter().max().unwrap_or(0),
        }
    }

    /// The sensing the next forecasts are told (under `--r-level auto`, the latest
    /// estimate's).
    pub fn sensing(&self) -> &Sensing {
        &self.sensing
    }

    /// The same stream with the forecaster weighted online with the filter (learning
    /// rate `eta`), before any online recalibration.
    pub fn with_online_combination(self, eta: f64) -> Self {
        let mix = OnlineMix { weights: OnlineCombination::new(eta, PRED_LEN), pending: AwaitingTruths::new() };
        Streamer { mix: Some(mix), ..self }
    }

    /// Per horizon step, the mean weight the filter had in the combined forecasts so far
    /// (`None` without `--combine online`).
    pub fn mean_filter_weights(&self) -> Option<Vec<f64>> {
        self.mix.as_ref().map(|m| m.weights.mean_filter_weights())
    }

    /// The same stream with its regions recalibrated online (step size `gamma`).
    pub fn with_online_calibration(self, gamma: f64) -> Self {
        Streamer { online: Some(OnlineScale::new(gamma)), ..self }
    }

    /// One input frame at `t` (s) with each agent's position: the windows that fall
    /// due, forecast in one batch, and a message for each sample refused.
    pub fn frame(&mut self, t: f64, samples: &[(String, [f64; 2])]) -> (Vec<(Window, Forecast)>, Vec<String>) {
        let mut windows = Vec::new();
        let mut refused = Refusals::default();
        for (id, p) in samples {
            if !(t.is_finite() && p[0].is_finite() && p[1].is_finite()) {
                refused.add(0, id, || format!("agent {id}: t, x and y must be finite numbers: sample refused"));
                continue;
            }
            if t.abs() > MAX_TIME_S {
                refused.add(2, id, || {
                    format!(
                        "agent {id}: time {t} s is beyond {MAX_TIME_S:e} s: give t in seconds (milliseconds or \
                         nanoseconds would explain this): sample refused"
                    )
                });
                continue;
            }
            let agent = self.agents.entry(id.clone()).or_insert_with(|| Agent::new(t, *p));
            if agent.k > 0 && t <= agent.last.0 {
                let last = agent.last.0;
                refused.add(1, id, || format!("agent {id}: time {t} s does not come after {last} s: sample refused"));
                continue;
            }
            if agent.k > 0 && self.steps.len() < TIME_UNIT_STEPS {
                self.steps.push(t - agent.last.0);
            }
            let before = agent.run.last().map(|r| r.0);
            for upto in agent.push(t, *p) {
                windows.push(agent.window(id, &self.scene, upto));
            }
            for (frame, q) in agent.run.iter().filter(|(f, _)| before.is_none_or(|b| *f > b)) {
                if let Some(mix) = self.mix.as_mut() {
                    mix.arrive(id, *frame, *q);
                }
                if let Some(online) = self.online.as_mut() {
                    online.arrive(id, *frame, *q);
                }
            }
        }
        let refused = refused.lines();
        if windows.is_empty() {
            return (Vec::new(), refused);
        }
        if let Some(est) = self.auto.as_mut().and_then(|a| a.observe(&windows, &self.sensing)) {
            if let Ok(sensing) = Sensing::new(est.q, est.r_level(), self.sensing.noise_seed) {
                eprintln!("{}: sensor noise {est}", self.scene);
                self.sensing = sensing;
            }
        }
        // The frame's windows in one batch; with the online weighting, the filter's
        // forecast of each too, from the same observation.
        let mixing = self.mix.is_some();
        let served = Pipeline::new(self.forecaster.as_ref(), &self.sensing)
            .batch(windows.len())
            .map(&windows, |_, obs, f| (f.clone(), mixing.then(|| KalmanBaseline.forecast(obs))));
        let mut forecasts: Vec<Forecast> = match self.mix.as_mut() {
            Some(mix) => windows
                .iter()
                .zip(&served)
                .map(|(w, (net, kf))| match kf {
                    Some(kf) => mix.serve(w, kf, net),
                    None => net.clone(),
                })
                .collect(),
            None => served.into_iter().map(|(f, _)| f).collect(),
        };
        if let Some(online) = self.online.as_mut() {
            for (w, f) in windows.iter().zip(&mut forecasts) {
                online.serve(w, f);
            }
        }
        (windows.into_iter().zip(forecasts).collect(), refused)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::RLevel;
    use rand::{Rng, SeedableRng};

    /// The share of served 1-sigma predictive regions that hold their truth, over 30
    /// agents walking 60 s with measurement noise the filter is not told about.
    fn coverage(online: bool) -> f64 {
        let sensing = Sensing::new(0.036, RLevel::from_percent(0.5).unwrap(), 1).unwrap();
        let mut s = Streamer::new(Arc::new(KalmanBaseline), sensing, "test");
        if online {
            s = s.with_online_calibration(0.02);
        }
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut paths: Vec<Vec<[f64; 2]>> = vec![Vec::new(); 30];
        let mut served = Vec::new();
        for step in 0..600 {
            let t = step as f64 * 0.1;
            let samples: Vec<(String, [f64; 2])> = (0..30)
                .map(|a| {
                    let turn = 0.3 * (t * 0.2 + a as f64).sin();
                    let clean = [t * 1.2 * turn.cos() + a as f64 * 10.0, t * 1.2 * turn.sin()];
                    paths[a].push(clean);
                    let noisy = [clean[0] + rng.random_range(-0.25..0.25), clean[1] + rng.random_range(-0.25..0.25)];
                    (a.to_string(), noisy)
                })
                .collect();
            served.extend(s.frame(t, &samples).0);
        }
        let (mut hit, mut n) = (0, 0);
        for (w, f) in &served {
            let a: usize = w.ped_id.parse().unwrap();
            let f0 = w.start_frame + (OBS_LEN as i64 - 1) * FRAME_STEP;
            for (h, st) in f.steps.iter().enumerate() {
                // Input samples are 0.1 s apart from t = 0: grid frame F is sample F / 2.5.
                let idx = ((f0 + (h as i64 + 1) * FRAME_STEP) as f64 * FRAME_S / 0.1).round() as usize;
                if let Some(p) = paths[a].get(idx) {
                    n += 1;
                    hit += (st.predictive.mahalanobis2([p[0] - st.mean[0], p[1] - st.mean[1]]) <= 1.0) as usize;
                }
            }
        }
        hit as f64 / n as f64
    }

    /// A forecaster whose means are the filter's pushed 0.6 m sideways: worse than the
    /// filter on straight walks.
    struct Biased;

    impl Forecaster for Biased {
        fn name(&self) -> &str {
            "biased"
        }

        fn forecast(&self, obs: &crate::forecast::Observation) -> Forecast {
            let mut f = KalmanBaseline.forecast(obs);
            for s in &mut f.steps {
                s.mean[1] += 0.6;
            }
            f
        }
    }

    #[test]
    fn online_combination_learns_from_the_agents_later_samples() {
        // Ten agents walking straight at 1.2 m/s, sampled at 10 Hz without noise: the
        // filter is about right, the biased expert 0.6 m off. The filter's weight starts
        // at 0.5 and rises as the truths arrive; the combined error falls below the
        // biased expert's by far.
        let sensing = Sensing::new(0.036, RLevel::from_percent(1.0).unwrap(), 1).unwrap();
        let mut s = Streamer::new(Arc::new(Biased), sensing, "test").with_online_combination(0.1);
        let mut served = Vec::new();
        for step in 0..600 {
            let t = step as f64 * 0.1;
            let samples: Vec<(String, [f64; 2])> =
                (0..10).map(|a| (a.to_string(), [1.2 * t, a as f64 * 5.0])).collect();
            served.extend(s.frame(t, &samples).0);
        }
        let weights = s.mean_filter_weights().unwrap();
        assert!(weights.iter().all(|w| *w > 0.7), "mean filter weights {weights:?}");
        // The last forecasts: at every step nearer the truth than the biased 0.6 m.
        let (w, f) = served.last().unwrap();
        let a: usize = w.ped_id.parse().unwrap();
        let f0 = w.start_frame + (OBS_LEN as i64 - 1) * FRAME_STEP;
        for (h, st) in f.steps.iter().enumerate() {
            let t = (f0 + (h as i64 + 1) * FRAME_STEP) as f64 * FRAME_S;
            let truth = [1.2 * t, a as f64 * 5.0];
            let e = ((st.mean[0] - truth[0]).powi(2) + (st.mean[1] - truth[1]).powi(2)).sqrt();
            assert!(e < 0.2, "step {h}: error {e} m");
        }
    }

    #[test]
    fn auto_estimates_the_sensor_noise_from_the_windows_seen() {
        // Twenty agents walking straight at 1.3 m/s, sampled every 0.4 s with white
        // noise of sigma 0.3 m (10 %, as the R levels are defined); the stream starts at
        // the default 5 % and ends told about 10 %.
        let sensing = Sensing::new(0.036, RLevel::DEFAULT, 1).unwrap();
        let mut s = Streamer::new(Arc::new(KalmanBaseline), sensing, "test").with_auto_noise();
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let normal = rand_distr::Normal::new(0.0, 0.3).unwrap();
        let mut told = Vec::new();
        for step in 0..150 {
            let t = step as f64 * 0.4;
            let samples: Vec<(String, [f64; 2])> = (0..20)
                .map(|a| {
                    let clean = [1.3 * t, a as f64 * 4.0];
                    (a.to_string(), [clean[0] + rng.sample(normal), clean[1] + rng.sample(normal)])
                })
                .collect();
            s.frame(t, &samples);
            told.push(s.sensing().r_level.percent());
        }
        assert_eq!(told[0], RLevel::DEFAULT.percent(), "the default until the first estimate");
        let last = *told.last().unwrap();
        let sigma_10 = RLevel::from_percent(10.0).unwrap().sigma_r_m();
        assert!((last - 10.0).abs() < 1.5, "told {last} % at the end (10 % is sigma {sigma_10} m)");
    }

    #[test]
    fn online_calibration_brings_the_one_sigma_coverage_to_nominal() {
        let nominal = 1.0 - (-0.5f64).exp();
        let (raw, calibrated) = (coverage(false), coverage(true));
        eprintln!("1-sigma coverage: raw {raw:.3}, online {calibrated:.3}, nominal {nominal:.3}");
        assert!((raw - nominal).abs() > 0.1, "raw {raw}");
        assert!((calibrated - nominal).abs() < 0.05, "calibrated {calibrated} (raw {raw}, nominal {nominal:.3})");
    }
}
