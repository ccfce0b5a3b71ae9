//! Online weighting of two forecasters (the filter and a network) along a test stream:
//! per horizon step `h`, a weight `w_h` on the filter and `1 - w_h` on the network;
//! the forecast is the two-component mixture (its mean and moments), and the weight is
//! updated by exponentiated gradient on the squared error of the mixture's mean when
//! the truth of step `h` arrives, `h + 1` steps (0.4 s each) after the forecast was
//! made.
//!
//! With two experts, exponentiated gradient keeps the log-odds `theta_h = ln(w_h / (1 -
//! w_h))` and, for a forecast made with means `mu_kf`, `mu_net` and weight `w`, on the
//! arrival of its truth `y`: `theta_h -= eta * g / s_h` with `g = 2 (mu_w - y) . (mu_kf -
//! mu_net)`, the difference of the two experts' gradients of `|y - mu_w|^2` (the mixture
//! is affine in the weights, so nothing depends on where the origin of the coordinates
//! lies), and `s_h` the mean of `|mu_kf - mu_net|^2` over step `h`'s truths so far, so
//! that `eta` does not depend on the scale of the motion. Its regret bound makes the
//! stream's mean squared error at most the better expert's plus a term that shrinks
//! with the length of the stream; a stream shorter than a step's lag (12 steps for 4.8
//! s) cannot move that step's weight.
//!
//! The stream is pooled per group as online recalibration's is ([`stream_order`]):
//! windows by file, then by their last observed frame; a file's pending truths all
//! arrive before the next file starts, and the weights carry over.

use crate::data::{Window, FRAME_STEP, OBS_LEN};
use crate::forecast::{Forecast, StepForecast};
use crate::metrics::stream_order;
use crate::uncertainty::Cov2;
use std::collections::VecDeque;

/// The default learning rate `eta` (of the normalised gradient; set before it was
/// measured, and `scripts/combine-table.sh` shows the metrics barely move from 0.01 to
/// 0.3).
pub const DEFAULT_ETA: f64 = 0.1;

/// The two-component mixture of step forecasts `a` (weight `w`) and `b` (`1 - w`): the
/// mean and the covariances as the mixture's moments; the spread of the two means is
/// epistemic, the sensing covariance the weighted mean of the two.
pub fn mix(a: &StepForecast, b: &StepForecast, w: f64) -> StepForecast {
    let mean = [w * a.mean[0] + (1.0 - w) * b.mean[0], w * a.mean[1] + (1.0 - w) * b.mean[1]];
    let spread = |m: [f64; 2]| {
        let (dx, dy) = (m[0] - mean[0], m[1] - mean[1]);
        Cov2::new(dx * dx, dx * dy, dy * dy)
    };
    let aleatoric = a.aleatoric.scale(w) + b.aleatoric.scale(1.0 - w);
    let epistemic =
        a.epistemic.scale(w) + b.epistemic.scale(1.0 - w) + spread(a.mean).scale(w) + spread(b.mean).scale(1.0 - w);
    StepForecast {
        mean,
        aleatoric,
        epistemic,
        predictive: aleatoric + epistemic,
        sensing: a.sensing.scale(w) + b.sensing.scale(1.0 - w),
    }
}

/// One step of a combined forecast as it was served: the filter's weight and the two
/// experts' means, what the step's truth is scored against when it arrives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Served {
    pub weight: f64,
    pub kf: [f64; 2],
    pub net: [f64; 2],
}

/// A forecast whose truth for one step has not arrived yet.
#[derive(Clone)]
struct Pending {
    arrive: i64,
    step: usize,
    served: Served,
    truth: [f64; 2],
}

/// The weights along a stream, carried from block to block: what the weights need and
/// no more (per step the log-odds and the scale, and the truths still to come of the
/// forecasts within their 4.8 s).
#[derive(Clone)]
pub struct OnlineCombination {
    eta: f64,
    /// Per step, the log-odds of the filter's weight.
    theta: Vec<f64>,
    /// Per step, the sum of the squared distances of the two means over the truths
    /// arrived, and their number: the gradient's scale.
    scale: Vec<(f64, usize)>,
    pending: VecDeque<Pending>,
    file: Option<String>,
    /// Per step, the sum of the filter's weights used, and how many.
    used: Vec<(f64, usize)>,
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

impl OnlineCombination {
    /// Equal weights to start with, learning rate `eta`.
    pub fn new(eta: f64, steps: usize) -> Self {
        OnlineCombination {
            eta,
            theta: vec![0.0; steps],
            scale: vec![(0.0, 0); steps],
            pending: VecDeque::new(),
            file: None,
            used: vec![(0.0, 0); steps],
        }
    }

    /// Applies every truth that has arrived by `frame` (all of them when `None`).
    fn settle(&mut self, upto: Option<i64>) {
        while let Some(p) = self.pending.front() {
            if upto.is_some_and(|f| p.arrive > f) {
                break;
            }
            let p = self.pending.pop_front().expect("a front");
            self.learn(p.step, &p.served, p.truth);
        }
    }

    /// Learns from the truth `truth` of step `step` of a forecast served as `served`:
    /// one exponentiated-gradient step on that step's weight.
    pub fn learn(&mut self, step: usize, served: &Served, truth: [f64; 2]) {
        let (w, kf, net) = (served.weight, served.kf, served.net);
        let mixed = [w * kf[0] + (1.0 - w) * net[0], w * kf[1] + (1.0 - w) * net[1]];
        let d = [kf[0] - net[0], kf[1] - net[1]];
        let g = 2.0 * ((mixed[0] - truth[0]) * d[0] + (mixed[1] - truth[1]) * d[1]);
        // The gradient over the mean squared distance of the two means so far: a
        // step that does not depend on the scale of the motion (metres or millimetres).
        let s = &mut self.scale[step];
        s.0 += d[0] * d[0] + d[1] * d[1];
        s.1 += 1;
        let norm = s.0 / s.1 as f64;
        if norm > 0.0 {
            // Bounded log-odds keep a weight from freezing at 0 or 1 for good.
            self.theta[step] = (self.theta[step] - self.eta * g / norm).clamp(-30.0, 30.0);
        }
    }

    /// The filter's forecast `kf` and the network's `net` mixed with the weights of
    /// now, with what each step needs to learn from its truth later ([`Self::learn`]).
    pub fn mix_now(&mut self, kf: &Forecast, net: &Forecast) -> (Forecast, Vec<Served>) {
        let (steps, served) = kf
            .steps
            .iter()
            .zip(&net.steps)
            .enumerate()
            .map(|(h, (a, b))| {
                let weight = sigmoid(self.theta[h]);
                self.used[h].0 += weight;
                self.used[h].1 += 1;
                (mix(a, b, weight), Served { weight, kf: a.mean, net: b.mean })
            })
            .unzip();
        (Forecast::new(steps, kf.has_uncertainty || net.has_uncertainty), served)
    }

    /// The combined forecasts of a block of windows (in the windows' order) from the
    /// filter's (`kf`) and the network's (`net`), the weights moving along the block in
    /// stream order.
    pub fn run(&mut self, windows: &[Window], kf: &[Forecast], net: &[Forecast]) -> Vec<Forecast> {
        let mut out: Vec<Option<Forecast>> = vec![None; windows.len()];
        let mut order = stream_order(windows);
        // Pending truths are kept in arrival order: insertion keeps them sorted as the
        // frames increase within a file.
        for i in order.drain(..) {
            let w = &windows[i];
            if self.file.as_deref() != Some(w.file.as_str()) {
                self.settle(None);
                self.file = Some(w.file.clone());
            }
            let frame = w.start_frame + (OBS_LEN as i64 - 1) * FRAME_STEP;
            self.settle(Some(frame));
            let (combined, served) = self.mix_now(&kf[i], &net[i]);
            for (h, (served, truth)) in served.into_iter().zip(w.future()).enumerate() {
                let arrive = frame + (h as i64 + 1) * FRAME_STEP;
                let at = self.pending.partition_point(|p| p.arrive <= arrive);
                let p = Pending { arrive, step: h, served, truth: *truth };
                self.pending.insert(at, p);
            }
            out[i] = Some(combined);
        }
        out.into_iter().map(|f| f.expect("every window combined")).collect()
    }

    /// Per step, the mean weight the filter had in the forecasts made so far.
    pub fn mean_filter_weights(&self) -> Vec<f64> {
        self.used.iter().map(|(s, n)| if *n > 0 { s / *n as f64 } else { f64::NAN }).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{SourceKind, WINDOW_LEN};

    fn window(file: &str, start: i64, xy: [[f64; 2]; WINDOW_LEN]) -> Window {
        Window {
            source: SourceKind::Scenario,
            scene: "s".into(),
            file: file.into(),
            ped_id: "p".into(),
            start_frame: start,
            xy,
            known: crate::data::PRED_LEN,
        }
    }

    fn point_forecast(means: impl Fn(usize) -> [f64; 2]) -> Forecast {
        Forecast::new(
            (0..12).map(|k| StepForecast::gaussian(means(k), Cov2::isotropic(0.1), Cov2::isotropic(0.01))).collect(),
            true,
        )
    }

    #[test]
    fn the_mixture_s_moments_in_closed_form() {
        let var = |v: f64| Cov2::new(v, 0.0, v);
        let a = StepForecast::gaussian([1.0, 0.0], var(0.2), var(0.04));
        let b = StepForecast::gaussian([-1.0, 2.0], var(0.4), var(0.02));
        let m = mix(&a, &b, 0.25);
        assert!((m.mean[0] - (-0.5)).abs() < 1e-12 && (m.mean[1] - 1.5).abs() < 1e-12);
        // w (1 - w) (a - b)(a - b)^T = 0.1875 [[4, -4], [-4, 4]].
        assert!((m.epistemic.xx - 0.75).abs() < 1e-12 && (m.epistemic.xy + 0.75).abs() < 1e-12);
        assert!((m.aleatoric.xx - 0.35).abs() < 1e-12 && (m.sensing.yy - 0.025).abs() < 1e-12);
        assert_eq!(mix(&a, &b, 1.0).mean, a.mean);
    }

    /// On a stream where the filter is always right and the network always off, the
    /// filter's weight grows at every step, and only from truths that have arrived: the
    /// first forecasts (nothing arrived yet) use equal weights.
    #[test]
    fn the_weight_moves_to_the_better_expert_with_the_lag_of_its_step() {
        let xy: [[f64; 2]; WINDOW_LEN] = std::array::from_fn(|k| [k as f64, 0.0]);
        let windows: Vec<Window> = (0..200)
            .map(|i| {
                window("f", i * FRAME_STEP, {
                    let mut v = xy;
                    for p in &mut v {
                        p[0] += i as f64;
                    }
                    v
                })
            })
            .collect();
        let kf: Vec<Forecast> = windows.iter().map(|w| point_forecast(|k| w.future()[k])).collect();
        let net: Vec<Forecast> = windows.iter().map(|w| point_forecast(|k| [w.future()[k][0], 1.0])).collect();
        let mut c = OnlineCombination::new(0.1, 12);
        let out = c.run(&windows, &kf, &net);
        // The first window: nothing has arrived, equal weights.
        assert!((out[0].steps[0].mean[1] - 0.5).abs() < 1e-12);
        // Step 12's first truth arrives 12 windows later: window 11 still at 0.5.
        assert!((out[11].steps[11].mean[1] - 0.5).abs() < 1e-12);
        assert!(out[12].steps[11].mean[1] < 0.5);
        // By the end the filter carries nearly all the weight at every step.
        for k in 0..12 {
            assert!(out[199].steps[k].mean[1] < 0.05, "step {k}: {}", out[199].steps[k].mean[1]);
        }
        assert!(c.mean_filter_weights().iter().all(|w| *w > 0.5));
    }
}
