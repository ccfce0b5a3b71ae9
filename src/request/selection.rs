//! Which windows of a scene a request keeps: `windows` by index, `tracks` by pedestrian,
//! `time` by the seconds of the scene.

use crate::data::Window;
use crate::error::ParamError;

/// Window indices from `--windows` syntax (`0..50`, `3,7,10..20`) for a scene of `n`
/// windows.
pub fn parse_indices(spec: &str, n: usize) -> Result<Vec<usize>, ParamError> {
    let bad = |part: &str| {
        ParamError::Invalid(format!(
            "`windows`: cannot read '{part}': give indices or half-open ranges like 0..50 or 3,7,10..20"
        ))
    };
    let mut out = Vec::new();
    for part in spec.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        if let Some((a, b)) = part.split_once("..") {
            let a: usize = if a.is_empty() { 0 } else { a.parse().map_err(|_| bad(part))? };
            let b: usize = if b.is_empty() { n } else { b.parse().map_err(|_| bad(part))? };
            if a >= b {
                return Err(ParamError::Invalid(format!(
                    "`windows`: {part} is an empty range: give START..END with START < END (half-open)"
                )));
            }
            if b > n {
                return Err(ParamError::Invalid(format!(
                    "`windows`: {part} runs past the last window: the scene has {n} windows (0..{n})"
                )));
            }
            out.extend(a..b);
        } else {
            out.push(part.parse().map_err(|_| bad(part))?);
        }
    }
    out.sort_unstable();
    out.dedup();
    if out.is_empty() {
        return Err(ParamError::Invalid(format!("`windows` '{spec}' names no window: give e.g. 0..50")));
    }
    if let Some(&i) = out.iter().find(|&&i| i >= n) {
        return Err(ParamError::Invalid(format!("`windows`: window {i} does not exist: the scene has {n} windows")));
    }
    Ok(out)
}

/// The windows `--windows` (indices into a scene's `n` windows) and `--tracks`
/// (pedestrian ids) keep: `log`, `forecast` and the
/// plans select alike.
pub struct Selection {
    indices: Option<std::collections::HashSet<usize>>,
    ids: Option<Vec<String>>,
    /// `--time A..B`: the last observed second's half-open range.
    time: Option<(f64, f64)>,
}

impl Selection {
    pub fn new(windows: Option<&str>, tracks: Option<&str>, n: usize) -> Result<Self, ParamError> {
        Ok(Selection {
            indices: windows.map(|spec| parse_indices(spec, n)).transpose()?.map(|v| v.into_iter().collect()),
            ids: tracks.map(|t| t.split(',').map(|s| s.trim().to_string()).collect()),
            time: None,
        })
    }

    /// The same selection, also by `time` (`A..B`, seconds of the scene).
    pub fn with_time(self, time: Option<&str>) -> Result<Self, ParamError> {
        Ok(Selection { time: time.map(parse_time_range).transpose()?, ..self })
    }

    /// Whether the window at `index` of the scene is kept.
    pub fn keeps(&self, index: usize, w: &Window) -> bool {
        self.indices.as_ref().is_none_or(|s| s.contains(&index))
            && self.ids.as_ref().is_none_or(|ids| ids.contains(&w.ped_id))
            && self.time.is_none_or(|(a, b)| {
                let t = w.last_observed_seconds();
                t >= a && t < b
            })
    }
}

/// `--time A..B` (seconds of the scene; `A..` and `..B` leave an end open).
pub fn parse_time_range(spec: &str) -> Result<(f64, f64), ParamError> {
    let bad = || {
        ParamError::Invalid(format!(
            "`time` '{spec}': give a half-open range of seconds of the scene, like 60..120, 60.. or ..30"
        ))
    };
    let (a, b) = spec.trim().split_once("..").ok_or_else(bad)?;
    let end =
        |v: &str, open: f64| if v.trim().is_empty() { Ok(open) } else { v.trim().parse::<f64>().map_err(|_| bad()) };
    let (a, b) = (end(a, f64::NEG_INFINITY)?, end(b, f64::INFINITY)?);
    if a.is_nan() || b.is_nan() || a >= b {
        return Err(ParamError::Invalid(format!("`time` '{spec}' is empty: give A..B with A < B (seconds)")));
    }
    Ok((a, b))
}
