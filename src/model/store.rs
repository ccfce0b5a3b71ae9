//! Where models are found: a model is named `PROTOCOL-SCENE-KIND` (`loo-eth-ensemble`,
//! `paper-hotel-dropout`) or `all-KIND` for the models trained on all five scenes,
//! which serve data from outside ETH/UCY. `pedcast train` writes to
//! `DATA_DIR/models/NAME.{json,safetensors}`; a model there takes precedence over the
//! shipped model of the same name, which is embedded in the binary (from
//! `data/models/shipped/`).

use super::file::{from_parts, load, ModelSettings};
use super::forecaster::NetworkForecaster;
pub use super::scope::{ModelScope, NetKind};
#[cfg(test)]
use crate::data::{Protocol, Scene};
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

include!(concat!(env!("OUT_DIR"), "/shipped_models.rs"));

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

/// The model `name` (`loo-hotel-ensemble`, `all-dropout`, ...): from `models_dir` when
/// it is there, else shipped; `None` when it is neither.
fn find(models_dir: &Path, name: &str) -> Option<Result<(NetworkForecaster, ModelSettings, Origin)>> {
    let base = models_dir.join(name);
    if base.with_extension("json").is_file() {
        return Some(load(&base).map(|(f, s)| (f, s, Origin::File(base.with_extension("json")))));
    }
    load_shipped(name).map(|r| r.map(|(f, s)| (f, s, Origin::Shipped)))
}

/// The model `name`, as [`find`] looks for it; an error naming the shipped models when
/// there is none.
pub fn load_by_name(models_dir: &Path, name: &str) -> Result<(NetworkForecaster, ModelSettings, Origin)> {
    find(models_dir, name).unwrap_or_else(|| {
        Err(Error::data(
            models_dir.join(name).with_extension("json"),
            format!("no model '{name}' here and none shipped: give one of {}", shipped_names().join(", ")),
        ))
    })
}

/// The model of `kind` for `scope`: from `models_dir` when it is there, else shipped.
fn load_named(
    models_dir: &Path,
    scope: ModelScope,
    kind: NetKind,
) -> Result<(NetworkForecaster, ModelSettings, Origin)> {
    let name = scope.model_name(kind);
    find(models_dir, &name).unwrap_or_else(|| {
        Err(Error::data(
            models_dir.join(&name).with_extension("json"),
            format!("no model '{name}' here and none shipped: train it with {}", train_hint(scope, kind)),
        ))
    })
}

/// The network of `kind` that serves `scope` (the one function that picks a model: the
/// batch CLI and the terminal app both call it): from `models_dir` when trained there,
/// else shipped. An error when the file holds another kind of network.
pub fn load_network(
    models_dir: &Path,
    scope: ModelScope,
    kind: NetKind,
) -> Result<(NetworkForecaster, ModelSettings, Origin)> {
    let (f, settings, origin) = load_named(models_dir, scope, kind)?;
    check_kind(&f, &settings, kind, &origin.to_string())?;
    Ok((f, settings, origin))
}

/// An error naming `origin` when the model is not a network of `kind`.
pub fn check_kind(f: &NetworkForecaster, settings: &ModelSettings, kind: NetKind, origin: &str) -> Result<()> {
    if NetKind::of(&settings.train.method) != kind {
        return Err(Error::data(origin, format!("this model is {}, not {kind}: give `model` {}", f.name, f.name)));
    }
    Ok(())
}

/// A network's name as the terminal app and the recordings show it:
/// `loo-eth-ensemble (M = 3, shipped)`, `all-dropout (p = 0.5, B = 30, FILE)`.
pub fn describe(name: &str, f: &NetworkForecaster, origin: &Origin) -> String {
    format!("{name} ({}, {origin})", f.detail())
}

/// The `pedcast train` command that makes the model of `kind` for `scope`.
fn train_hint(scope: ModelScope, kind: NetKind) -> String {
    match scope {
        ModelScope::AllScenes => format!("'pedcast train --model {kind} --scene all'"),
        ModelScope::Scene { protocol, scene } => {
            format!("'pedcast train --model {kind} --scene {} --protocol {protocol}'", scene.name())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_missing_models() {
        let loo_eth = ModelScope::Scene { protocol: Protocol::Loo, scene: Scene::Eth };
        assert_eq!(loo_eth.model_name(NetKind::Ensemble), "loo-eth-ensemble");
        assert_eq!(ModelScope::AllScenes.model_name(NetKind::Dropout), "all-dropout");
        assert_eq!(ModelScope::parse("hotel", Protocol::Paper).unwrap().to_string(), "paper-hotel");
        assert_eq!(ModelScope::parse("all", Protocol::Paper).unwrap(), ModelScope::AllScenes);
        assert!(ModelScope::parse("eth,hotel", Protocol::Loo).unwrap_err().to_string().contains("one scene"));
        let paper_zara2 = ModelScope::Scene { protocol: Protocol::Paper, scene: Scene::Zara2 };
        let hint = train_hint(paper_zara2, NetKind::Ensemble);
        assert_eq!(hint, "'pedcast train --model ensemble --scene zara2 --protocol paper'");
        // A protocol with a '-' in its name (the hint once split the model's name on it).
        let windows_zara2 = ModelScope::Scene { protocol: Protocol::PaperWindows, scene: Scene::Zara2 };
        let hint = train_hint(windows_zara2, NetKind::Dropout);
        assert!(hint.contains("--model dropout --scene zara2 --protocol paper-windows"), "{hint}");
        // Every scope's networks are shipped: an empty models folder falls back to them.
        let dir = tempfile::tempdir().unwrap();
        for scope in [paper_zara2, windows_zara2, ModelScope::AllScenes] {
            for kind in [NetKind::Ensemble, NetKind::Dropout] {
                let (_, _, origin) = load_network(dir.path(), scope, kind).unwrap();
                assert_eq!(origin, Origin::Shipped, "{scope} {kind}");
            }
        }
        // A name nothing has: the error names the file and says what to do.
        let e = load_by_name(dir.path(), "paper-zara2-gru").err().unwrap().to_string();
        assert!(e.contains("paper-zara2-gru.json") && e.contains("loo-hotel-ensemble"), "{e}");
    }
}
