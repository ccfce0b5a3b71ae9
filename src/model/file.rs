//! Model files (SPEC 3): the parameters as safetensors (`NAME.safetensors`) beside a
//! JSON of their settings (`NAME.json`: model kind, M or dropout p and B, R range,
//! protocol, scene, seed, data fingerprint, metrics, the training settings). Both are
//! written under a temporary name and renamed when complete, so a model on disk is
//! always whole.

use super::forecaster::{Method, NetworkForecaster};
use super::network::{Params, Tensors};
use super::train::TrainConfig;
use crate::atomic::{persist, staged, write_atomic};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Version of the model file layout.
pub const FORMAT_VERSION: u32 = 1;

/// The settings JSON of a model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelSettings {
    pub format_version: u32,
    pub pedcast_version: String,
    pub train: TrainConfig,
    /// Range of the domain-randomised R level in training (%).
    pub r_range_percent: [f64; 2],
    /// Which models it is (`protocol` and `scene` in the JSON; both `all` for the
    /// all-scene models).
    #[serde(flatten)]
    pub scope: super::scope::ModelScope,
    /// FNV-1a hash of the training windows (source ids and positions).
    pub data_fingerprint: String,
    pub train_windows: usize,
    pub val_windows: usize,
    pub epochs_run: usize,
    pub best_val_nll: f64,
    pub train_seconds: f64,
    /// Per future step, the shrink of the network's correction toward the filter's
    /// forecast, fitted on the validation split (`pedcast tune`); absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shrink: Option<super::forecaster::Shrink>,
    /// The sensing head against the filter's covariance on the validation split, by q
    /// and R level (`pedcast tune`): where it serves. Absent: it serves over
    /// `r_range_percent`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensing_check: Option<super::forecaster::SensingCheck>,
    /// A member trained alone (`pedcast train --member I --of M`): which of the
    /// ensemble's members it is, to join with the others (`pedcast ensemble-merge`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub member_of: Option<MemberOf>,
}

/// Member `index` (0-based) of an ensemble of `of`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct MemberOf {
    pub index: usize,
    pub of: usize,
}

impl ModelSettings {
    /// Where the network's sensing head serves (elsewhere the filter's covariance
    /// does): where its check passed, or without a check over the training range.
    pub fn sensing_gate(&self) -> super::forecaster::SensingGate {
        use super::forecaster::SensingGate;
        match &self.sensing_check {
            Some(c) => SensingGate::checked(c),
            None => SensingGate::Levels(self.r_range_percent[0]..=self.r_range_percent[1]),
        }
    }
}

fn json_path(base: &Path) -> PathBuf {
    base.with_extension("json")
}

fn weights_path(base: &Path) -> PathBuf {
    base.with_extension("safetensors")
}

/// Checks that a model can be written at `base` (`base.json` and `base.safetensors`)
/// before the work that makes it starts: its folder is a folder, can be made and
/// written to, and neither file is a folder. Nothing is left behind.
pub fn check_destination(base: &Path) -> Result<()> {
    for p in [base.to_path_buf(), json_path(base), weights_path(base)] {
        if p.is_dir() {
            return Err(Error::data(&p, "is a folder: give the model a file name, e.g. models/NAME"));
        }
    }
    crate::atomic::check_folder(crate::atomic::folder_of(base))
}

/// The parameters as a safetensors file: one little-endian `f32` tensor per parameter,
/// `[M, ...]`, named as the network declares them.
pub fn weights_bytes(params: &Params) -> std::result::Result<Vec<u8>, String> {
    let tensors: Vec<(String, Vec<usize>, Vec<u8>)> = params
        .tensors()
        .into_iter()
        .map(|(name, shape, values)| (name, shape, values.iter().flat_map(|v| v.to_le_bytes()).collect()))
        .collect();
    let views = tensors
        .iter()
        .map(|(name, shape, bytes)| {
            let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), bytes);
            view.map(|v| (name.as_str(), v)).map_err(|e| e.to_string())
        })
        .collect::<std::result::Result<Vec<_>, String>>()?;
    safetensors::serialize(views, None).map_err(|e| e.to_string())
}

/// The tensors of a safetensors file (`f32` only) by name: shape and values.
fn read_weights(bytes: &[u8]) -> std::result::Result<Tensors, String> {
    let file = safetensors::SafeTensors::deserialize(bytes).map_err(|e| e.to_string())?;
    file.iter()
        .map(|(name, view)| {
            if view.dtype() != safetensors::Dtype::F32 {
                return Err(format!("tensor '{name}' is {:?}, not F32", view.dtype()));
            }
            let values = view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            Ok((name.to_string(), (view.shape().to_vec(), values)))
        })
        .collect()
}

/// Saves a model as `base.safetensors` + `base.json` (weights first, so a settings
/// file never points at missing weights).
pub fn save(base: &Path, params: &Params, settings: &ModelSettings) -> Result<()> {
    // Only finite numbers are written: a NaN weight or a null in the settings would make
    // a file that no command can use, over a model that worked.
    if let Some(name) = params.first_non_finite() {
        return Err(Error::data(
            weights_path(base),
            format!("weight '{name}' is not finite (a diverging training run): nothing written, lower `lr`"),
        ));
    }
    if !(settings.best_val_nll.is_finite() && settings.train_seconds.is_finite()) {
        return Err(Error::data(
            json_path(base),
            format!(
                "the best validation NLL is {} (no epoch gave a finite one): nothing written, lower `lr`",
                settings.best_val_nll
            ),
        ));
    }
    if let Some(dir) = base.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let (wp, jp) = (weights_path(base), json_path(base));
    let bytes = weights_bytes(params).map_err(|e| Error::data(&wp, e))?;
    let text = serde_json::to_string_pretty(settings).map_err(|e| Error::data(&jp, e.to_string()))?;
    // Both files are staged before either is renamed, so that a failed write leaves the
    // model that was there (or nothing) as it was.
    let wt = staged(&wp, |tmp| std::fs::write(tmp, &bytes).map_err(|e| Error::io(tmp, e)))?;
    let jt = match staged(&jp, |tmp| std::fs::write(tmp, text + "\n").map_err(|e| Error::io(tmp, e))) {
        Ok(t) => t,
        Err(e) => {
            let _ = std::fs::remove_file(&wt);
            return Err(e);
        }
    };
    // Weights first, so that a settings file never points at missing weights.
    if let Err(e) = persist(&wt, &wp) {
        let _ = std::fs::remove_file(&jt);
        return Err(e);
    }
    persist(&jt, &jp)
}

/// Rewrites the settings JSON of a saved model (after `pedcast tune`), atomically; the
/// weights are left as they are.
pub fn save_settings(base: &Path, settings: &ModelSettings) -> Result<()> {
    let base = base.with_extension("");
    let text = serde_json::to_string_pretty(settings).map_err(|e| Error::data(json_path(&base), e.to_string()))?;
    write_atomic(&json_path(&base), |tmp| std::fs::write(tmp, text + "\n").map_err(|e| Error::io(tmp, e)))
}

/// Loads a model saved by [`save`]; `base` may name either file or neither extension.
pub fn load(base: &Path) -> Result<(NetworkForecaster, ModelSettings)> {
    let base = base.with_extension("");
    let jp = json_path(&base);
    let text = std::fs::read_to_string(&jp)
        .map_err(|e| Error::data(&jp, format!("{e}: train a model with 'pedcast train' or give `model_file`")))?;
    let wp = weights_path(&base);
    let weights = std::fs::read(&wp).map_err(|e| {
        Error::data(&wp, format!("cannot read the weights ({e}): the file is missing, retrain the model"))
    })?;
    from_parts(&text, &weights, &jp, &wp)
}

/// A model from the text of its settings JSON and the bytes of its safetensors;
/// `jp` and `wp` name them in errors.
pub fn from_parts(text: &str, weights: &[u8], jp: &Path, wp: &Path) -> Result<(NetworkForecaster, ModelSettings)> {
    let settings: ModelSettings = serde_json::from_str(text).map_err(|e| {
        Error::parse(jp, e.line(), format!("not a pedcast model settings file ({e}): retrain the model"))
    })?;
    if settings.format_version != FORMAT_VERSION {
        return Err(Error::data(
            jp,
            format!("model format {} is not {FORMAT_VERSION}: retrain the model", settings.format_version),
        ));
    }
    let tensors = read_weights(weights).map_err(|e| {
        Error::data(wp, format!("cannot read the weights ({e}): the file is corrupt, retrain the model"))
    })?;
    let params = Params::from_tensors(settings.train.net, tensors)
        .map_err(|e| Error::data(wp, format!("{e}: the weights do not match {}, retrain the model", jp.display())))?;
    if let Some(name) = params.first_non_finite() {
        return Err(Error::data(
            wp,
            format!("weight '{name}' is not finite (a diverging training run): retrain the model with a lower `lr`"),
        ));
    }
    let name = match settings.train.method {
        Method::Ensemble => "ensemble",
        Method::Dropout { .. } => "dropout",
    };
    Ok((
        NetworkForecaster {
            shrink: settings.shrink.clone(),
            sensing_gate: Some(settings.sensing_gate()),
            ..NetworkForecaster::new(params, settings.train.method, name, settings.train.seed)
        },
        settings,
    ))
}
