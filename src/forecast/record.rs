//! Forecasts as data: the record of one window's forecast that `pedcast forecast`,
//! `pedcast stream` and Python's `Predictor` give (JSON lines, or CSV flattened), and
//! that a forecasts file holds when it is read back ([`crate::imported`]).

use crate::data::{Window, PRED_LEN};
use crate::forecast::Forecast;
use crate::uncertainty::Cov2;
use serde::{Deserialize, Serialize};

/// One mode of a forecast line: its weight over the whole forecast, its mean (12
/// points, m) and covariance (12 `[xx, xy, yy]`, m^2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModeRecord {
    pub weight: f64,
    pub mean: Vec<[f64; 2]>,
    pub cov: Vec<[f64; 3]>,
}

/// One window's forecast, as `pedcast forecast` and `pedcast stream` write it.
#[derive(Debug, Serialize)]
pub struct ForecastRecord {
    pub scene: String,
    pub pedestrian: String,
    pub start_frame: i64,
    /// Seconds at the last observed sample.
    pub t: f64,
    /// The model's provenance label (`loo-hotel-ensemble (M = 3, shipped)`, `kf`).
    pub model: String,
    /// The 12 mean positions (m).
    pub mean: Vec<[f64; 2]>,
    /// Per step `[xx, xy, yy]` (m^2).
    pub aleatoric: Vec<[f64; 3]>,
    pub epistemic: Vec<[f64; 3]>,
    pub predictive: Vec<[f64; 3]>,
    pub sensing: Vec<[f64; 3]>,
    /// The tight outer ellipse of the exact total region (sensing + predictive).
    pub total_outer: Vec<[f64; 3]>,
    /// The true future positions recorded: all 12, fewer for a track's last windows,
    /// `null` where none is (the latest window of a track); absent where the source
    /// has no truth at all (a live stream).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth: Option<Option<Vec<[f64; 2]>>>,
    /// How many future positions `truth` holds (12 but at a track's end).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth_steps: Option<usize>,
    /// The forecast's mixture: every member's (or pass's) modes pooled, each with its
    /// weight over the whole forecast, its mean (12 points) and covariance (12
    /// `[xx, xy, yy]`); the filter's one Gaussian; empty for constant velocity.
    pub modes: Vec<ModeRecord>,
    /// Modes per member (K): where 1, the regions and calibration are the moment
    /// Gaussian's even when `modes` holds several (an ensemble's members).
    pub modes_per_member: usize,
    /// MC dropout's B passes, where `modes` are their copies of the same K modes
    /// (pass-major); absent for every other model.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub passes: usize,
    /// `--samples N`: N paths of 12 points drawn from the mixture, seeded by the window.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub samples: Option<Vec<Vec<[f64; 2]>>>,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

fn entries(c: Cov2) -> [f64; 3] {
    [c.xx, c.xy, c.yy]
}

impl ForecastRecord {
    pub fn new(w: &Window, f: &Forecast, model: &str) -> Self {
        let per = |get: fn(&crate::forecast::StepForecast) -> Cov2| f.steps.iter().map(|s| entries(get(s))).collect();
        ForecastRecord {
            scene: w.scene.clone(),
            pedestrian: w.ped_id.clone(),
            start_frame: w.start_frame,
            // To the microsecond: frame times are whole multiples of 40 ms.
            t: (w.last_observed_seconds() * 1e6).round() / 1e6,
            model: model.to_string(),
            mean: f.steps.iter().map(|s| s.mean).collect(),
            aleatoric: per(|s| s.aleatoric),
            epistemic: per(|s| s.epistemic),
            predictive: per(|s| s.predictive),
            sensing: per(|s| s.sensing),
            total_outer: per(|s| s.total_outer()),
            truth: Some((w.known > 0).then(|| w.future().to_vec())),
            truth_steps: Some(w.known),
            modes: f
                .mixture()
                .iter()
                .map(|c| ModeRecord {
                    weight: c.weight,
                    mean: c.steps.iter().map(|s| s.0).collect(),
                    cov: c.steps.iter().map(|s| entries(s.1)).collect(),
                })
                .collect(),
            modes_per_member: f.modes,
            passes: f.passes,
            samples: None,
        }
    }

    /// The record of a live forecast (a stream's), whose truth is not known: no
    /// `truth` field at all.
    pub fn live(w: &Window, f: &Forecast, model: &str) -> Self {
        ForecastRecord { truth: None, truth_steps: None, ..Self::new(w, f, model) }
    }

    /// The record with `n` paths drawn from its forecast's mixture (seeded by the
    /// window's identity `id`; none for 0 or a forecast without uncertainty).
    pub fn with_samples(self, f: &Forecast, n: usize, id: u64) -> Self {
        let samples = (n > 0 && f.has_uncertainty).then(|| crate::modes::sample_paths(&f.mixture(), n, id));
        ForecastRecord { samples, ..self }
    }

    /// The CSV header of the flattened fields.
    pub fn csv_header() -> Vec<String> {
        let mut h: Vec<String> = ["scene", "pedestrian", "start_frame", "t", "model"].map(String::from).to_vec();
        for k in 1..=PRED_LEN {
            h.extend([format!("mean_{k}_x"), format!("mean_{k}_y")]);
        }
        for kind in ["aleatoric", "epistemic", "predictive", "sensing", "total_outer"] {
            for k in 1..=PRED_LEN {
                h.extend(["xx", "xy", "yy"].map(|e| format!("{kind}_{k}_{e}")));
            }
        }
        for k in 1..=PRED_LEN {
            h.extend([format!("truth_{k}_x"), format!("truth_{k}_y")]);
        }
        h.push("truth_steps".into());
        // Of a length that varies from model to model: one field each, as JSON.
        h.extend(["modes", "modes_per_member", "samples", "passes"].map(String::from));
        h
    }

    /// The record's flattened fields, in the order of [`ForecastRecord::csv_header`].
    pub fn csv_row(&self) -> Vec<String> {
        let mut r = vec![
            self.scene.clone(),
            self.pedestrian.clone(),
            self.start_frame.to_string(),
            self.t.to_string(),
            self.model.clone(),
        ];
        r.extend(self.mean.iter().flat_map(|p| p.map(|v| v.to_string())));
        for kind in [&self.aleatoric, &self.epistemic, &self.predictive, &self.sensing, &self.total_outer] {
            r.extend(kind.iter().flat_map(|c| c.map(|v| v.to_string())));
        }
        // The recorded part; empty fields for the steps not recorded.
        let truth = self.truth.as_ref().and_then(|t| t.as_deref()).unwrap_or(&[]);
        r.extend(truth.iter().flat_map(|p| p.map(|v| v.to_string())));
        r.extend(std::iter::repeat_n(String::new(), 2 * (PRED_LEN - truth.len().min(PRED_LEN))));
        r.push(self.truth_steps.map_or(String::new(), |n| n.to_string()));
        r.push(serde_json::to_string(&self.modes).unwrap_or_default());
        r.push(self.modes_per_member.to_string());
        r.push(self.samples.as_ref().map_or(String::new(), |s| serde_json::to_string(s).unwrap_or_default()));
        r.push(if self.passes > 0 { self.passes.to_string() } else { String::new() });
        r
    }
}
