//! Timed tracks resampled to the 0.4 s grid, with the gap rule every reader and the
//! stream share.

use super::{FRAME_S, FRAME_STEP};

/// Raw samples further apart than this (s) are a gap that windows must not cross (CSV,
/// VRU and stream tracks alike).
pub const MAX_GAP_S: f64 = 0.5;

/// A median raw time step above this (s) looks like timestamps in milliseconds or
/// nanoseconds: CSV reading and the stream warn once.
pub const SUSPICIOUS_STEP_S: f64 = 30.0;

/// The median of raw time steps `steps` (s) where it is above [`SUSPICIOUS_STEP_S`]
/// (timestamps in milliseconds or nanoseconds), for the one warning CSV reading and the
/// stream give; `None` for no steps or a plausible median.
pub fn suspicious_median_step(mut steps: Vec<f64>) -> Option<f64> {
    if steps.is_empty() {
        return None;
    }
    steps.sort_by(f64::total_cmp);
    Some(steps[steps.len() / 2]).filter(|&median| median > SUSPICIOUS_STEP_S)
}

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
