//! Where models are found: a model is named `PROTOCOL-SCENE-KIND` (`loo-eth-ensemble`,
//! `paper-hotel-dropout`) or `all-KIND` for the models trained on all five scenes,
//! which serve data from outside ETH/UCY. `pedcast train` writes to
//! `DATA_DIR/models/NAME.{json,safetensors}`; a model there takes precedence over the
//! shipped model of the same name, which is embedded in the binary (from
//! `data/models/shipped/`).

use super::file::{from_parts, load, ModelSettings};
use super::forecaster::{Method, NetworkForecaster};
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

include!(concat!(env!("OUT_DIR"), "/shipped_models.rs"));

/// The kinds of network (the networks of [`crate::forecast::ModelKind`]; `--model` of
/// `pedcast train`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum NetKind {
    Ensemble,
    Dropout,
}

impl NetKind {
    pub fn name(self) -> &'static str {
        match self {
            NetKind::Ensemble => "ensemble",
            NetKind::Dropout => "dropout",
        }
    }

    /// The kind of a trained network's method.
    pub fn of(method: &Method) -> Self {
        match method {
            Method::Ensemble => NetKind::Ensemble,
            Method::Dropout { .. } => NetKind::Dropout,
        }
    }
}

impl std::fmt::Display for NetKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The name of the model for a scene under a protocol; `scene` "all" (or protocol
/// "external", data from outside ETH/UCY) gives the all-scene model.
pub fn model_name(protocol: &str, scene: &str, kind: NetKind) -> String {
    if scene == "all" || protocol == "external" {
        format!("all-{}", kind.name())
    } else {
        format!("{protocol}-{scene}-{}", kind.name())
    }
}

/// Where a loaded model came from.
#[derive(Clone, Debug, PartialEq)]
pub enum Origin {
    File(PathBuf),
    Shipped,
}

impl std::fmt::Display for Origin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Origin::File(p) => write!(f, "{}", p.display()),
            Origin::Shipped => f.write_str("shipped"),
        }
    }
}

/// The names of the shipped models.
pub fn shipped_names() -> Vec<&'static str> {
    SHIPPED.iter().map(|(n, _, _)| *n).collect()
}

/// A shipped model by name.
pub fn load_shipped(name: &str) -> Option<Result<(NetworkForecaster, ModelSettings)>> {
    SHIPPED.iter().find(|(n, _, _)| *n == name).map(|(n, json, weights)| {
        let base = Path::new("data/models/shipped").join(n);
        from_parts(json, weights, &base.with_extension("json"), &base.with_extension("safetensors"))
    })
}

/// The model `name`: from `models_dir` when it is there, else shipped.
pub fn load_named(models_dir: &Path, name: &str) -> Result<(NetworkForecaster, ModelSettings, Origin)> {
    let base = models_dir.join(name);
    if base.with_extension("json").is_file() {
        let (f, s) = load(&base)?;
        return Ok((f, s, Origin::File(base.with_extension("json"))));
    }
    match load_shipped(name) {
        Some(r) => r.map(|(f, s)| (f, s, Origin::Shipped)),
        None => Err(Error::data(
            base.with_extension("json"),
            format!("no model '{name}' here and none shipped: train it with {}", train_hint(name)),
        )),
    }
}

/// The `pedcast train` command that makes the model `name`.
fn train_hint(name: &str) -> String {
    let parts: Vec<&str> = name.split('-').collect();
    match parts.as_slice() {
        ["all", kind] => format!("'pedcast train --model {kind} --scene all'"),
        [protocol, scene, kind] => format!("'pedcast train --model {kind} --scene {scene} --protocol {protocol}'"),
        _ => "'pedcast train'".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_missing_models() {
        assert_eq!(model_name("loo", "eth", NetKind::Ensemble), "loo-eth-ensemble");
        assert_eq!(model_name("external", "moving", NetKind::Dropout), "all-dropout");
        let dir = tempfile::tempdir().unwrap();
        let e = load_named(dir.path(), "paper-zara2-ensemble").err().unwrap().to_string();
        assert!(e.contains("paper-zara2-ensemble.json") && e.contains("--scene zara2 --protocol paper"), "{e}");
    }
}
