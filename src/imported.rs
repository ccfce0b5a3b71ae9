//! Forecasts from other models: a forecasts file (JSON lines or CSV, as `pedcast
//! forecast` writes them) read and checked line by line, matched to a source's windows by
//! (scene, pedestrian, first observed frame), and served as a [`Forecaster`] so that
//! every analysis of pedcast's own models (metrics, calibration, the app, recordings)
//! serves it too.
//!
//! A line needs `scene`, `pedestrian`, `start_frame` and `mean` (12 points); it may add
//! `predictive` (or `aleatoric` and `epistemic`), `modes` and `samples`. The sensing
//! covariance is never read from the file: it is the filter's at the told R level, over
//! the window as pedcast observes it, so that the total region is formed as for
//! pedcast's own forecasts.

use crate::data::{Window, PRED_LEN};
use crate::error::Error;
use crate::forecast::{Forecast, Forecaster, Observation, StepForecast};
use crate::modes::{Component, MAX_SAMPLES};
use crate::uncertainty::Cov2;
use serde::Deserialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub use crate::forecast::record::ModeRecord;

/// A pedestrian id as a file gives it: text, or a number.
#[derive(Deserialize)]
#[serde(untagged)]
enum Id {
    Text(String),
    Int(i64),
    Number(f64),
}

/// A line as read, before its checks. Fields the reader does not use (`t`, `sensing`,
/// `total_outer`, `truth`, any other) are ignored.
#[derive(Deserialize)]
struct Line {
    scene: String,
    pedestrian: Id,
    start_frame: i64,
    model: Option<String>,
    mean: Vec<[f64; 2]>,
    aleatoric: Option<Vec<[f64; 3]>>,
    epistemic: Option<Vec<[f64; 3]>>,
    predictive: Option<Vec<[f64; 3]>>,
    #[serde(default)]
    modes: Option<Vec<ModeRecord>>,
    /// Modes per member (K) of the model that wrote the line: where 1, its regions are
    /// the moment Gaussian's even with several modes (an ensemble's members); where
    /// absent, the number of modes.
    modes_per_member: Option<usize>,
    /// MC dropout's passes, where `modes` are their copies of the same K modes.
    passes: Option<usize>,
    samples: Option<Vec<Vec<[f64; 2]>>>,
}

/// The key a line is matched to a window by.
type Key = (String, String, i64);

/// The key of a window: its scene, pedestrian and first observed frame.
pub fn window_key(w: &Window) -> Key {
    (w.scene.clone(), w.ped_id.clone(), w.start_frame)
}

/// One checked line.
#[derive(Clone, Debug)]
struct Entry {
    steps: Vec<StepForecast>,
    has_uncertainty: bool,
    components: Vec<Component>,
    modes: usize,
    passes: usize,
    samples: Vec<Vec<[f64; 2]>>,
}

/// A forecasts file, read and checked whole.
#[derive(Debug)]
pub struct ForecastsFile {
    pub path: PathBuf,
    /// The model's name: the first line's `model`, else the file's stem.
    pub name: String,
    entries: Vec<Entry>,
    by_key: HashMap<Key, usize>,
    /// Lines read (forecasts, duplicates included).
    pub lines: usize,
    /// Lines whose key an earlier line already had (the first one serves).
    pub duplicated: usize,
}

/// Reading numbers: the JSON that Python's `json.dumps` writes for NaN and infinity is
/// not JSON, so say what it is rather than where the parser stopped.
fn json_error(text: &str, e: serde_json::Error) -> String {
    if ["NaN", "Infinity"].iter().any(|bad| text.contains(bad)) {
        "a NaN or infinite number: give finite numbers (drop the window, or fix the model's output)".into()
    } else {
        format!("cannot read the line: {e}")
    }
}

impl ForecastsFile {
    /// Reads a forecasts file: CSV when its name ends in `.csv`, else JSON lines (blank
    /// lines skipped). The first bad line is refused with its line number and what is
    /// wrong with it.
    pub fn read(path: &Path) -> Result<Self, Error> {
        let text = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let text = String::from_utf8(text).map_err(|e| {
            let line = 1 + e.as_bytes()[..e.utf8_error().valid_up_to()].iter().filter(|&&b| b == b'\n').count();
            Error::parse(path, line, "not UTF-8 text: save the file as UTF-8")
        })?;
        let is_csv = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"));
        let lines = if is_csv { csv_lines(path, &text)? } else { json_lines(path, &text)? };
        let mut file = ForecastsFile {
            path: path.to_path_buf(),
            name: String::new(),
            entries: Vec::with_capacity(lines.len()),
            by_key: HashMap::with_capacity(lines.len()),
            lines: lines.len(),
            duplicated: 0,
        };
        for (number, line) in lines {
            if file.name.is_empty() {
                file.name = line.model.clone().filter(|m| !m.trim().is_empty()).unwrap_or_default();
            }
            let key = (line.scene.clone(), line.pedestrian_text(), line.start_frame);
            let entry = Entry::check(line).map_err(|msg| Error::parse(path, number, msg))?;
            if file.by_key.contains_key(&key) {
                file.duplicated += 1;
            } else {
                file.by_key.insert(key, file.entries.len());
                file.entries.push(entry);
            }
        }
        if file.lines == 0 {
            return Err(Error::data(path, "no forecast in the file: give one JSON object (or CSV row) per window"));
        }
        if file.name.is_empty() {
            file.name = path.file_stem().map_or_else(|| path.display().to_string(), |s| s.to_string_lossy().into());
        }
        Ok(file)
    }

    /// The forecaster of the file's lines that match `windows` (a group's), with the
    /// identities of those windows.
    pub fn matched(self: &Arc<Self>, windows: impl IntoIterator<Item = Window>) -> Matched {
        let mut by_id = HashMap::new();
        for w in windows {
            if let Some(&i) = self.by_key.get(&window_key(&w)) {
                by_id.insert(w.noise_seed(0), i);
            }
        }
        Matched { file: Arc::clone(self), by_id }
    }

    /// Whether the file has a line for window `w`.
    pub fn has_line(&self, w: &Window) -> bool {
        self.by_key.contains_key(&window_key(w))
    }

    /// How many distinct lines (forecasts) the file holds.
    pub fn forecasts(&self) -> usize {
        self.entries.len()
    }

    /// The one line that `pedcast eval` (and the others) print of the matching: lines
    /// read, matched to the windows, unmatched, duplicated.
    pub fn summary(&self, matched: usize, windows: usize) -> String {
        let unmatched = self.forecasts() - matched.min(self.forecasts());
        let mut s = format!(
            "{}: {} lines: {matched} matched to {windows} windows, {unmatched} unmatched, {} duplicated",
            self.path.display(),
            self.lines,
            self.duplicated
        );
        if matched == 0 {
            s.push_str(
                " (lines match a window by scene, pedestrian and start_frame, the window's first observed frame, \
                 as `pedcast forecast` writes them; check them against `pedcast forecast --model kf`)",
            );
        }
        s
    }
}

impl Line {
    fn pedestrian_text(&self) -> String {
        match &self.pedestrian {
            Id::Text(s) => s.clone(),
            Id::Int(i) => i.to_string(),
            Id::Number(x) => x.to_string(),
        }
    }
}

/// The seconds ahead of future step `k` (0-based), for messages.
fn step_name(field: &str, k: usize) -> String {
    format!("`{field}` at step {} ({:.1} s)", k + 1, 0.4 * (k + 1) as f64)
}

fn check_points(field: &str, points: &[[f64; 2]]) -> Result<(), String> {
    if points.len() != PRED_LEN {
        return Err(format!("`{field}` has {} points: give {PRED_LEN} (4.8 s at 0.4 s)", points.len()));
    }
    if let Some(k) = points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(format!("{} is not finite: give finite positions (m)", step_name(field, k)));
    }
    Ok(())
}

/// A field of 12 covariances, each positive definite (or, with `semi`, positive
/// semi-definite: an epistemic part may be zero).
fn check_covs(field: &str, covs: &[[f64; 3]], semi: bool) -> Result<Vec<Cov2>, String> {
    if covs.len() != PRED_LEN {
        return Err(format!("`{field}` has {} entries: give {PRED_LEN} of [xx, xy, yy] (m^2)", covs.len()));
    }
    covs.iter()
        .enumerate()
        .map(|(k, c)| {
            let [xx, xy, yy] = *c;
            let cov = Cov2::new(xx, xy, yy);
            let scale = xx.abs().max(yy.abs());
            let ok = if semi {
                c.iter().all(|v| v.is_finite()) && xx >= 0.0 && yy >= 0.0 && cov.det() >= -1e-12 * scale * scale
            } else {
                cov.is_positive_definite()
            };
            if ok {
                Ok(cov)
            } else {
                let kind = if semi { "positive semi-definite" } else { "positive definite" };
                Err(format!(
                    "{} [{xx}, {xy}, {yy}] is not {kind}: give [xx, xy, yy] with xx > 0, yy > 0 and xx yy > xy^2",
                    step_name(field, k)
                ))
            }
        })
        .collect()
}

/// Whether every entry of a covariance field is zero (a point forecast's, as `pedcast
/// forecast` writes constant velocity's).
fn all_zero(covs: &Option<Vec<[f64; 3]>>) -> bool {
    covs.as_ref().is_some_and(|c| c.iter().all(|e| e.iter().all(|v| *v == 0.0)))
}

/// Relative tolerance on the modes' weights summing to 1.
const WEIGHT_SUM_TOLERANCE: f64 = 1e-6;

impl Entry {
    fn check(line: Line) -> Result<Entry, String> {
        check_points("mean", &line.mean)?;
        let modes = line.modes.unwrap_or_default();
        let mut components = Vec::with_capacity(modes.len());
        for (i, m) in modes.iter().enumerate() {
            let field = format!("modes[{i}].mean");
            check_points(&field, &m.mean)?;
            let covs = check_covs(&format!("modes[{i}].cov"), &m.cov, false)?;
            if !(m.weight.is_finite() && m.weight >= 0.0) {
                return Err(format!("`modes[{i}].weight` is {}: give a weight >= 0", m.weight));
            }
            components.push(Component { weight: m.weight, steps: m.mean.iter().copied().zip(covs).collect() });
        }
        if !components.is_empty() {
            let sum: f64 = components.iter().map(|c| c.weight).sum();
            if (sum - 1.0).abs() > WEIGHT_SUM_TOLERANCE {
                return Err(format!("the modes' weights sum to {sum}: give weights that sum to 1"));
            }
            for c in &mut components {
                c.weight /= sum;
            }
        }
        let none_or_zero = |c: &Option<Vec<[f64; 3]>>| c.is_none() || all_zero(c);
        let point = components.is_empty()
            && none_or_zero(&line.predictive)
            && none_or_zero(&line.aleatoric)
            && none_or_zero(&line.epistemic);
        let (aleatoric, epistemic, predictive) = if point {
            (None, None, None)
        } else {
            let given = |field: &str, c: &Option<Vec<[f64; 3]>>, semi| c.as_ref().map(|c| check_covs(field, c, semi));
            let predictive = given("predictive", &line.predictive, false).transpose()?;
            let aleatoric = given("aleatoric", &line.aleatoric, predictive.is_some()).transpose()?;
            let epistemic = given("epistemic", &line.epistemic, true).transpose()?;
            if predictive.is_none() && aleatoric.is_some() != epistemic.is_some() {
                return Err("`aleatoric` without `epistemic` (or the other way): give both, or `predictive`".into());
            }
            (aleatoric, epistemic, predictive)
        };
        let steps: Vec<StepForecast> = (0..PRED_LEN)
            .map(|k| {
                let mean = line.mean[k];
                let (a, e) = match (&aleatoric, &epistemic, &predictive) {
                    (Some(a), Some(e), _) => (a[k], e[k]),
                    (_, _, Some(p)) => (p[k], Cov2::ZERO),
                    _ if !components.is_empty() => {
                        let parts = components.iter().map(|c| (c.weight, c.steps[k].0, c.steps[k].1));
                        (crate::uncertainty::spread_about(parts, mean), Cov2::ZERO)
                    }
                    _ => (Cov2::ZERO, Cov2::ZERO),
                };
                let p = predictive.as_ref().map_or(a + e, |p| p[k]);
                StepForecast { mean, aleatoric: a, epistemic: e, predictive: p, sensing: Cov2::ZERO }
            })
            .collect();
        let samples = line.samples.unwrap_or_default();
        if samples.len() > MAX_SAMPLES {
            return Err(format!("`samples` has {} paths: give at most {MAX_SAMPLES}", samples.len()));
        }
        for (i, s) in samples.iter().enumerate() {
            check_points(&format!("samples[{i}]"), s)?;
        }
        let modes = line.modes_per_member.unwrap_or(components.len()).max(1);
        // Passes that do not divide the modes into copies of K are a file's error.
        let passes = line.passes.unwrap_or(0);
        if passes > 0 && passes * modes != components.len() {
            return Err(format!(
                "`passes` is {passes} but `modes` has {} entries, not {passes} x {modes} (`modes_per_member`): \
                 drop `passes` or give each pass's {modes} modes",
                components.len()
            ));
        }
        Ok(Entry { steps, has_uncertainty: !point, components, modes, passes, samples })
    }
}

/// The lines of a JSON lines file with their line numbers.
fn json_lines(path: &Path, text: &str) -> Result<Vec<(usize, Line)>, Error> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str::<Line>(l)
                .map(|line| (i + 1, line))
                .map_err(|e| Error::parse(path, i + 1, json_error(l, e)))
        })
        .collect()
}

/// The rows of a CSV as `pedcast forecast --format csv` writes it (`mean_1_x`, ...,
/// `aleatoric_1_xx`, ..., `modes` and `samples` as JSON), as lines.
fn csv_lines(path: &Path, text: &str) -> Result<Vec<(usize, Line)>, Error> {
    let mut reader = csv::ReaderBuilder::new().flexible(false).from_reader(text.as_bytes());
    let headers = reader.headers().map_err(|e| Error::parse(path, 1, format!("cannot read the header: {e}")))?.clone();
    let column: HashMap<&str, usize> = headers.iter().enumerate().map(|(i, h)| (h.trim(), i)).collect();
    for need in ["scene", "pedestrian", "start_frame", "mean_1_x", "mean_1_y"] {
        if !column.contains_key(need) {
            return Err(Error::parse(
                path,
                1,
                format!("no column `{need}`: give scene, pedestrian, start_frame and mean_1_x .. mean_12_y"),
            ));
        }
    }
    let mut out = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line() as usize);
            Error::parse(path, line, format!("cannot read the row: {e}"))
        })?;
        let line = record.position().map_or(0, |p| p.line() as usize);
        let row = csv_row(&column, &record).map_err(|msg| Error::parse(path, line, msg))?;
        out.push((line, row));
    }
    Ok(out)
}

/// One CSV row as a line: the flattened fields gathered back.
fn csv_row(column: &HashMap<&str, usize>, record: &csv::StringRecord) -> Result<Line, String> {
    let field = |name: &str| column.get(name).and_then(|&i| record.get(i)).map(str::trim).filter(|v| !v.is_empty());
    let number = |name: &str| -> Result<Option<f64>, String> {
        field(name)
            .map(|v| v.parse::<f64>().map_err(|_| format!("column `{name}`: cannot read '{v}' as a number")))
            .transpose()
    };
    let required = |name: &str| field(name).ok_or_else(|| format!("column `{name}` is empty: give it"));
    let start_frame = required("start_frame")?;
    let start_frame = start_frame
        .parse()
        .map_err(|_| format!("column `start_frame`: cannot read '{start_frame}' as a whole number"))?;
    let mut mean = Vec::with_capacity(PRED_LEN);
    for k in 1..=PRED_LEN {
        let (x, y) = (format!("mean_{k}_x"), format!("mean_{k}_y"));
        let get = |n: &str| number(n)?.ok_or_else(|| format!("column `{n}` is missing or empty: give all 12 means"));
        mean.push([get(&x)?, get(&y)?]);
    }
    // A covariance field where its columns are there and filled.
    let covs = |kind: &str| -> Result<Option<Vec<[f64; 3]>>, String> {
        if number(&format!("{kind}_1_xx"))?.is_none() {
            return Ok(None);
        }
        (1..=PRED_LEN)
            .map(|k| {
                let e = |s: &str| {
                    let n = format!("{kind}_{k}_{s}");
                    number(&n)?
                        .ok_or_else(|| format!("column `{n}` is missing or empty: give all 12 steps of `{kind}`"))
                };
                Ok([e("xx")?, e("xy")?, e("yy")?])
            })
            .collect::<Result<Vec<_>, String>>()
            .map(Some)
    };
    let json = |name: &str| -> Result<Option<serde_json::Value>, String> {
        field(name)
            .map(|v| serde_json::from_str(v).map_err(|e| format!("column `{name}`: {}", json_error(v, e))))
            .transpose()
    };
    Ok(Line {
        scene: required("scene")?.to_string(),
        pedestrian: Id::Text(required("pedestrian")?.to_string()),
        start_frame,
        model: field("model").map(str::to_string),
        mean,
        aleatoric: covs("aleatoric")?,
        epistemic: covs("epistemic")?,
        predictive: covs("predictive")?,
        modes: typed("modes", json("modes")?)?,
        modes_per_member: number("modes_per_member")?.map(|v| v as usize),
        passes: number("passes")?.map(|v| v as usize),
        samples: typed("samples", json("samples")?)?,
    })
}

/// A JSON field of a CSV row as its type.
fn typed<T: serde::de::DeserializeOwned>(name: &str, v: Option<serde_json::Value>) -> Result<Option<T>, String> {
    v.map(|v| serde_json::from_value(v).map_err(|e| format!("column `{name}`: {e}"))).transpose()
}

/// A forecasts file's lines matched to a group's windows, served by window identity;
/// a window without a line gets an empty forecast, which the metrics skip.
pub struct Matched {
    file: Arc<ForecastsFile>,
    by_id: HashMap<u64, usize>,
}

impl Matched {
    /// How many of the windows have a forecast.
    pub fn len(&self) -> usize {
        self.by_id.len()
    }

    pub fn is_empty(&self) -> bool {
        self.by_id.is_empty()
    }

    /// Whether the window with identity `id` ([`Window::noise_seed`] of 0) has a forecast.
    pub fn has(&self, id: u64) -> bool {
        self.by_id.contains_key(&id)
    }
}

impl Forecaster for Matched {
    fn name(&self) -> &str {
        &self.file.name
    }

    /// The line's forecast, its sensing the filter's over the window at the told R level
    /// (as the filter's own forecast has it); empty where no line matched.
    fn forecast(&self, obs: &Observation) -> Forecast {
        let Some(&i) = self.by_id.get(&obs.id) else {
            return Forecast::new(Vec::new(), false);
        };
        let e = &self.file.entries[i];
        let sensing = obs.future_sensing_cov(PRED_LEN);
        let steps = e
            .steps
            .iter()
            .zip(sensing)
            .map(|(s, sens)| StepForecast { sensing: if e.has_uncertainty { sens } else { Cov2::ZERO }, ..*s })
            .collect();
        Forecast {
            components: e.components.clone(),
            modes: e.modes,
            passes: e.passes,
            samples: e.samples.clone(),
            ..Forecast::new(steps, e.has_uncertainty)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{SourceKind, Track};
    use crate::filter::RLevel;
    use crate::forecast::Sensing;
    use crate::metrics::MetricsAccumulator;

    /// A user track of 20 samples on a line, as recorded (no simulated noise).
    fn window() -> Window {
        let t = Track {
            source: SourceKind::UserCsv,
            scene: "walk".into(),
            file: "walk".into(),
            ped_id: "7".into(),
            frames: (0..20).map(|k| k * 10).collect(),
            xy: (0..20).map(|k| [0.5 * k as f64, 0.1 * k as f64]).collect(),
        };
        let w = t.windows().next().unwrap();
        w
    }

    fn points(w: &Window, offset: [f64; 2]) -> serde_json::Value {
        w.future().iter().map(|p| [p[0] + offset[0], p[1] + offset[1]]).collect::<Vec<_>>().into()
    }

    fn write(lines: &[String], ext: &str) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(format!("mine.{ext}"));
        std::fs::write(&path, lines.join("\n")).unwrap();
        (dir, path)
    }

    /// A hand-made line with two modes and two sampled paths: every metric of it is
    /// known in closed form.
    #[test]
    fn a_hand_made_line_with_modes_and_samples_has_its_closed_form_metrics() {
        let w = window();
        let var = 0.04;
        let cov = serde_json::json!(vec![[var, 0.0, var]; PRED_LEN]);
        let line = serde_json::json!({
            "scene": "walk", "pedestrian": 7, "start_frame": w.start_frame, "model": "mine",
            "mean": points(&w, [0.3, 0.4]),
            "modes": [
                {"weight": 0.75, "mean": points(&w, [1.0, 0.0]), "cov": cov},
                {"weight": 0.25, "mean": points(&w, [0.0, 0.0]), "cov": cov},
            ],
            "samples": [points(&w, [0.0, 2.5]), points(&w, [0.1, 0.0])],
        });
        let (_dir, path) = write(&[line.to_string()], "jsonl");
        let file = Arc::new(ForecastsFile::read(&path).unwrap());
        assert_eq!((file.name.as_str(), file.lines, file.duplicated), ("mine", 1, 0));
        let sensing = Sensing::new(0.05, RLevel::from_percent(5.0).unwrap(), 1).unwrap();
        let matched = file.matched([w.clone()]);
        assert_eq!(matched.len(), 1);
        let obs = sensing.observe(&w);
        let f = matched.forecast(&obs);
        // The moments about the given mean: the modes' covariance plus their offsets.
        let d = [(0.7_f64, -0.4_f64), (-0.3, -0.4)];
        let xx = var + 0.75 * d[0].0.powi(2) + 0.25 * d[1].0.powi(2);
        let xy = 0.75 * d[0].0 * d[0].1 + 0.25 * d[1].0 * d[1].1;
        assert!((f.steps[4].predictive.xx - xx).abs() < 1e-12 && (f.steps[4].predictive.xy - xy).abs() < 1e-12);
        assert_eq!(f.steps[4].epistemic, Cov2::ZERO);
        // The sensing is the filter's own future covariance, not the file's.
        let last = obs.run.posterior[OBS_LEN_TEST - 1];
        assert_eq!(f.steps[11].sensing, obs.filter.future_sensing_cov(&last, PRED_LEN)[11]);
        let mut acc = MetricsAccumulator::new().with_samples(20);
        acc.add_with_id(&f, w.future(), obs.id);
        let m = acc.finish();
        assert!((m.ade - 0.5).abs() < 1e-12 && (m.fde - 0.5).abs() < 1e-12);
        // The given paths, not 20 drawn: the second is 0.1 m off at every step.
        assert_eq!(m.samples, Some(2));
        assert!((m.min_ade.unwrap() - 0.1).abs() < 1e-12 && (m.min_fde.unwrap() - 0.1).abs() < 1e-12);
        assert_eq!((m.min_ade_modes, m.min_fde_modes, m.miss_rate), (Some(0.0), Some(0.0), Some(0.0)));
        // Brier: the exact mode (FDE 0) with weight 0.25.
        assert!((m.brier_min_fde.unwrap() - 0.5625).abs() < 1e-12);
        // The truth's density: 0.25 of the exact mode's peak plus 0.75 of the other's at 1 m.
        let peak = 1.0 / (2.0 * std::f64::consts::PI * var);
        let nll = -(0.25 * peak + 0.75 * peak * (-1.0 / (2.0 * var)).exp()).ln();
        assert!((m.nll_mixture.unwrap() - nll).abs() < 1e-9, "{:?} vs {nll}", m.nll_mixture);
        // Two modes: the regions are the mixture's highest-density ones.
        assert!(f.is_multimodal());
    }

    const OBS_LEN_TEST: usize = crate::data::OBS_LEN;

    /// A line of the mean alone is a point forecast; predictive alone is all aleatoric;
    /// a window without a line gets an empty forecast, which the metrics skip.
    #[test]
    fn the_least_line_and_unmatched_windows() {
        let w = window();
        let base = |extra: serde_json::Value| {
            let mut v = serde_json::json!({"scene": "walk", "pedestrian": "7", "start_frame": w.start_frame,
                "mean": points(&w, [0.0, 0.0])});
            v.as_object_mut().unwrap().extend(extra.as_object().unwrap().clone());
            v.to_string()
        };
        let sensing = Sensing::new(0.05, RLevel::from_percent(5.0).unwrap(), 1).unwrap();
        let obs = sensing.observe(&w);
        let (_d, path) = write(&[base(serde_json::json!({}))], "jsonl");
        let f = Arc::new(ForecastsFile::read(&path).unwrap()).matched([w.clone()]).forecast(&obs);
        assert!(!f.has_uncertainty && f.steps.len() == PRED_LEN);
        let pred = serde_json::json!({"predictive": vec![[0.1, 0.02, 0.2]; PRED_LEN]});
        let (_d, path) = write(&[base(pred.clone()), base(pred)], "jsonl");
        let file = Arc::new(ForecastsFile::read(&path).unwrap());
        assert_eq!((file.name.as_str(), file.lines, file.duplicated, file.forecasts()), ("mine", 2, 1, 1));
        let f = file.matched([w.clone()]).forecast(&obs);
        assert_eq!(f.steps[3].aleatoric, Cov2::new(0.1, 0.02, 0.2));
        assert!(f.has_uncertainty && !f.is_multimodal());
        // Another pedestrian's window has no line.
        let other = Window { ped_id: "8".into(), ..w.clone() };
        let m = file.matched([other.clone()]);
        assert!(m.is_empty());
        let mut acc = MetricsAccumulator::new();
        acc.add_with_id(&m.forecast(&sensing.observe(&other)), other.future(), 0);
        assert_eq!(acc.windows(), 0);
        assert!(file.summary(0, 1).contains("0 matched") && file.summary(0, 1).contains("start_frame"));
    }

    /// Bad lines are refused with the file, the line and what is wrong.
    #[test]
    fn bad_lines_are_refused_with_file_line_and_what_is_wrong() {
        let w = window();
        let good = serde_json::json!({"scene": "walk", "pedestrian": "7", "start_frame": w.start_frame,
            "mean": points(&w, [0.0, 0.0])})
        .to_string();
        let cov = |c: [f64; 3]| serde_json::json!(vec![c; PRED_LEN]);
        let with = |key: &str, v: serde_json::Value| {
            let mut l: serde_json::Value = serde_json::from_str(&good).unwrap();
            l[key] = v;
            l.to_string()
        };
        let short: Vec<[f64; 2]> = vec![[0.0, 0.0]; 11];
        let cases = [
            (good.replacen("[4.0", "[NaN", 1), "NaN"),
            (with("predictive", cov([0.1, 0.2, 0.1])), "not positive definite"),
            (with("predictive", cov([-0.1, 0.0, 0.1])), "step 1 (0.4 s)"),
            (with("mean", serde_json::json!(short)), "11 points: give 12"),
            (with("aleatoric", cov([0.1, 0.0, 0.1])), "give both"),
            (
                with(
                    "modes",
                    serde_json::json!([{"weight": 0.5, "mean": points(&w, [0.0, 0.0]), "cov": cov([0.1, 0.0, 0.1])}]),
                ),
                "sum to 0.5",
            ),
            (with("samples", serde_json::json!([short])), "`samples[0]` has 11 points"),
            (
                {
                    let mut l: serde_json::Value = serde_json::from_str(&good).unwrap();
                    l["modes"] = serde_json::json!([{"weight": 1.0, "mean": points(&w, [0.0, 0.0]), "cov": cov([0.1, 0.0, 0.1])}]);
                    l["passes"] = serde_json::json!(2);
                    l.to_string()
                },
                "`passes` is 2 but `modes` has 1 entries",
            ),
            ("{\"scene\": \"walk\"}".to_string(), "missing field"),
        ];
        for (bad, expect) in cases {
            let (_d, path) = write(&[good.clone(), bad], "jsonl");
            let err = ForecastsFile::read(&path).unwrap_err().to_string();
            assert!(err.starts_with(&format!("{}:2: ", path.display())), "{err}");
            assert!(err.contains(expect), "'{err}' lacks '{expect}'");
            assert_eq!(err.lines().count(), 1, "{err}");
        }
        let (_d, path) = write(&["scene,pedestrian,start_frame,mean_1_x".into()], "csv");
        let err = ForecastsFile::read(&path).unwrap_err().to_string();
        assert!(err.contains(":1: no column `mean_1_y`"), "{err}");
    }
}
