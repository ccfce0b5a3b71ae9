//! `combine` online for a batch front end: the network weighted with the filter along a
//! group's windows, made block by block as they are asked for.

use super::Group;
use crate::data::Window;
use crate::forecast::{Forecaster, Pipeline, Sensing};

/// The network's forecasts of a group's windows weighted online with the filter's
/// ([`crate::combine`]), made block by block along the group as they are asked for.
/// It keeps what the weights need, not the forecasts: the weights at the start of each
/// block reached so far, the forecasts of the one block asked for last, and each
/// window's block (12 bytes a window). A pass in the group's order (eval, a recording)
/// makes each block once; a window of an earlier block (the app going back) remakes
/// that block from its starting weights. A window of no block of the group (it cannot
/// come from the request's own windows) gets the two mixed at the latest weights.
pub(super) struct OnlineCombined {
    name: String,
    net: Box<dyn Forecaster>,
    /// The group's tracks, to make a block's windows again (no validation windows).
    group: Group,
    sensing: Sensing,
    threads: usize,
    /// Each window's identity with its block, sorted by identity.
    block_of: Vec<(u64, u32)>,
    /// Windows whose experts' forecasts are made at a time ([`COMBINE_CHUNK`]).
    chunk: usize,
    state: std::sync::Mutex<CombinedState>,
}

/// Windows whose two experts' forecasts are made at a time within a block.
const COMBINE_CHUNK: usize = 4096;

struct CombinedState {
    /// The weights at the start of blocks `0..starts.len()`.
    starts: Vec<crate::combine::OnlineCombination>,
    /// The weights after the last block made in order.
    latest: crate::combine::OnlineCombination,
    /// The block made last and its combined forecasts by window identity.
    cached: Option<(usize, std::collections::HashMap<u64, crate::forecast::Forecast>)>,
}

pub(super) fn combined_online(
    net: Box<dyn Forecaster>,
    g: &Group,
    sensing: &Sensing,
    eta: f64,
    threads: usize,
) -> OnlineCombined {
    let mut block_of: Vec<(u64, u32)> = Vec::with_capacity(g.len());
    for (b, (_, windows)) in g.blocks().enumerate() {
        block_of.extend(windows.iter().map(|w| (w.noise_seed(0), b as u32)));
    }
    block_of.sort_unstable();
    let group = g.without_validation();
    let first = crate::combine::OnlineCombination::new(eta, crate::data::PRED_LEN);
    OnlineCombined {
        name: format!("{}+kf", net.name()),
        net,
        group,
        sensing: *sensing,
        threads,
        block_of,
        chunk: COMBINE_CHUNK,
        state: std::sync::Mutex::new(CombinedState { starts: vec![first.clone()], latest: first, cached: None }),
    }
}

impl OnlineCombined {
    /// The block `b`'s combined forecasts, made from the weights at its start; the
    /// weights at the start of the next block are kept when `b` is the furthest yet.
    fn make_block(&self, state: &mut CombinedState, b: usize) {
        let Some((_, windows)) = self.group.block(b) else { return };
        // The block before is dropped first: one block's forecasts at a time.
        state.cached = None;
        let mut weights = state.starts[b].clone();
        // In the block's stream order, a chunk at a time: the weights move along the
        // order as over the whole block at once, and only a chunk's forecasts of the two
        // experts are held beside the block's combined ones.
        let ordered: Vec<Window> =
            crate::metrics::stream_order(&windows).into_iter().map(|i| windows[i].clone()).collect();
        drop(windows);
        let of = |f: &dyn Forecaster, part: &[Window]| {
            Pipeline::new(f, &self.sensing).threads(self.threads).map(part, |_, _, f| f.clone())
        };
        let mut by_id = std::collections::HashMap::with_capacity(ordered.len());
        for part in ordered.chunks(self.chunk) {
            let kf = of(&crate::forecast::KalmanBaseline, part);
            let combined = weights.run(part, &kf, &of(self.net.as_ref(), part));
            by_id.extend(part.iter().map(|w| w.noise_seed(0)).zip(combined));
        }
        if b + 1 == state.starts.len() {
            state.starts.push(weights.clone());
            state.latest = weights;
        }
        state.cached = Some((b, by_id));
    }

    fn serve(&self, state: &mut CombinedState, obs: &crate::forecast::Observation) -> crate::forecast::Forecast {
        let block = self.block_of.binary_search_by_key(&obs.id, |e| e.0).ok().map(|i| self.block_of[i].1 as usize);
        let Some(b) = block else {
            // Not a window of the group: the two mixed at the latest weights, learning nothing.
            let kf = crate::forecast::KalmanBaseline.forecast(obs);
            return state.latest.clone().mix_now(&kf, &self.net.forecast(obs)).0;
        };
        if state.cached.as_ref().map(|c| c.0) != Some(b) {
            // The blocks before it first, in order, so that its starting weights are known.
            for earlier in state.starts.len() - 1..b {
                self.make_block(state, earlier);
            }
            self.make_block(state, b);
        }
        let cached = &state.cached.as_ref().expect("the block just made").1;
        cached.get(&obs.id).cloned().expect("a window of its block")
    }
}

impl Forecaster for OnlineCombined {
    fn name(&self) -> &str {
        &self.name
    }

    fn forecast(&self, obs: &crate::forecast::Observation) -> crate::forecast::Forecast {
        self.forecast_batch(std::slice::from_ref(obs)).remove(0)
    }

    fn forecast_batch(&self, obs: &[crate::forecast::Observation]) -> Vec<crate::forecast::Forecast> {
        let mut state = self.state.lock().unwrap_or_else(|e| e.into_inner());
        obs.iter().map(|o| self.serve(&mut state, o)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::scenarios::Scenario;
    use crate::data::Track;
    use crate::filter::RLevel;
    use crate::model::store::ModelScope;
    use crate::source::Source;

    /// The online combination made block by block as windows are asked for gives the
    /// forecasts of one pass over the blocks in order, whatever order they are asked
    /// in (the app going back remakes a block from its starting weights), and a window
    /// of no block gets a forecast, not a panic.
    #[test]
    fn the_online_combination_made_as_asked_equals_one_pass_in_order() {
        use crate::forecast::{ConstantVelocity, KalmanBaseline};
        let tracks: Vec<Track> =
            [Scenario::TurnLeft, Scenario::WalkFast, Scenario::TurnRight].iter().flat_map(|s| s.tracks(3)).collect();
        let g =
            Group::new(Source::Scenario(Scenario::TurnLeft), "s".into(), ModelScope::AllScenes, tracks, vec![], 0.036)
                .with_block_windows(70);
        assert!(g.blocks().count() >= 3, "several blocks");
        let sensing = Sensing::new(0.036, RLevel::DEFAULT, 1).unwrap();
        // One pass over the blocks in order, the weights carried along.
        let mut weights = crate::combine::OnlineCombination::new(0.1, crate::data::PRED_LEN);
        let mut want = Vec::new();
        for (_, windows) in g.blocks() {
            let of = |f: &dyn Forecaster| Pipeline::new(f, &sensing).map(&windows, |_, _, f| f.clone());
            want.extend(weights.run(&windows, &of(&KalmanBaseline), &of(&ConstantVelocity)));
        }
        let windows = g.windows();
        let obs: Vec<_> = windows.iter().map(|w| sensing.observe(w)).collect();
        let served = combined_online(Box::new(ConstantVelocity), &g, &sensing, 0.1, 1);
        assert_eq!(served.forecast_batch(&obs), want, "in order");
        // Asked for backwards, the experts' forecasts made 16 windows at a time.
        let fresh = OnlineCombined { chunk: 16, ..combined_online(Box::new(ConstantVelocity), &g, &sensing, 0.1, 1) };
        let backwards: Vec<_> = obs.iter().rev().map(|o| fresh.forecast(o)).collect();
        assert!(backwards.into_iter().rev().eq(want.iter().cloned()), "asked for from the last window back");
        // The state kept: a start per block and one block's forecasts.
        let state = fresh.state.lock().unwrap();
        assert_eq!(state.starts.len(), g.blocks().count() + 1);
        assert!(state.cached.as_ref().unwrap().1.len() <= 70);
        drop(state);
        let mut stranger = windows[0].clone();
        stranger.ped_id = "not in the group".into();
        assert_eq!(fresh.forecast(&sensing.observe(&stranger)).steps.len(), crate::data::PRED_LEN);
    }
}
