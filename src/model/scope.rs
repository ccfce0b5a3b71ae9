//! Which trained models serve a group of windows ([`ModelScope`]) and of what kind
//! ([`NetKind`]): the vocabulary of model names and model files.

use super::forecaster::Method;
use crate::data::{Protocol, Scene};
use crate::error::ParamError;
use serde::{Deserialize, Serialize};

/// The kinds of network (the networks of [`crate::forecast::ModelKind`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NetKind {
    Ensemble,
    Dropout,
}

impl crate::forecast::ModelKind {
    /// The network kind of a network model; `None` for the baselines.
    pub fn net(self) -> Option<NetKind> {
        use crate::forecast::ModelKind;
        match self {
            ModelKind::Ensemble => Some(NetKind::Ensemble),
            ModelKind::Dropout => Some(NetKind::Dropout),
            ModelKind::Cv | ModelKind::Kf => None,
        }
    }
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

/// Which trained models serve a group of windows: those of one ETH/UCY scene under a
/// protocol (trained without that scene's test pedestrians), or those trained on all
/// five scenes, which serve every source outside ETH/UCY (VRU, the scenarios, user
/// CSV tracks).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "ScopeFields", into = "ScopeFields")]
pub enum ModelScope {
    Scene { protocol: Protocol, scene: Scene },
    AllScenes,
}

impl ModelScope {
    /// The model's name: `PROTOCOL-SCENE-KIND`, or `all-KIND`.
    pub fn model_name(self, kind: NetKind) -> String {
        match self {
            ModelScope::Scene { protocol, scene } => format!("{protocol}-{}-{kind}", scene.name()),
            ModelScope::AllScenes => format!("all-{kind}"),
        }
    }

    /// The protocol as tables and model files write it: `loo`, `paper`,
    /// `paper-windows`, or `all` for the all-scene models.
    pub fn protocol_name(self) -> &'static str {
        match self {
            ModelScope::Scene { protocol, .. } => protocol.name(),
            ModelScope::AllScenes => "all",
        }
    }

    /// The scene as tables and model files write it (`all` for the all-scene models).
    pub fn scene_name(self) -> &'static str {
        match self {
            ModelScope::Scene { scene, .. } => scene.name(),
            ModelScope::AllScenes => "all",
        }
    }

    /// The scope of `--scene` (one ETH/UCY scene, or `all`) under `protocol`.
    pub fn parse(scene: &str, protocol: Protocol) -> std::result::Result<Self, ParamError> {
        if scene == "all" {
            return Ok(ModelScope::AllScenes);
        }
        match Scene::parse_list(scene)?.as_slice() {
            [one] => Ok(ModelScope::Scene { protocol, scene: *one }),
            _ => Err(ParamError::Invalid(format!(
                "`scene` takes one scene or all, got '{scene}': train one scene at a time"
            ))),
        }
    }
}

impl std::fmt::Display for ModelScope {
    /// `loo-eth`, `paper-hotel`, `all`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ModelScope::Scene { protocol, scene } => write!(f, "{protocol}-{}", scene.name()),
            ModelScope::AllScenes => f.write_str("all"),
        }
    }
}

/// A scope as model files write it: `protocol` and `scene`, both `all` for the
/// all-scene models.
#[derive(Serialize, Deserialize)]
struct ScopeFields {
    protocol: String,
    scene: String,
}

impl From<ModelScope> for ScopeFields {
    fn from(s: ModelScope) -> Self {
        ScopeFields { protocol: s.protocol_name().into(), scene: s.scene_name().into() }
    }
}

impl TryFrom<ScopeFields> for ModelScope {
    type Error = ParamError;
    fn try_from(f: ScopeFields) -> std::result::Result<Self, ParamError> {
        match (f.protocol.as_str(), f.scene.as_str()) {
            ("all", "all") => Ok(ModelScope::AllScenes),
            ("all", other) => Err(ParamError::Invalid(format!("protocol all with scene '{other}': give scene all"))),
            (protocol, scene) => {
                let protocol: Protocol = protocol.parse()?;
                let scene: Scene = scene.parse()?;
                Ok(ModelScope::Scene { protocol, scene })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scope_reads_back_as_model_files_write_it() {
        for scope in [
            ModelScope::AllScenes,
            ModelScope::Scene { protocol: Protocol::PaperWindows, scene: Scene::Zara2 },
            ModelScope::Scene { protocol: Protocol::Loo, scene: Scene::Eth },
        ] {
            let json = serde_json::to_value(scope).unwrap();
            assert_eq!(json["protocol"], scope.protocol_name());
            assert_eq!(json["scene"], scope.scene_name());
            assert_eq!(serde_json::from_value::<ModelScope>(json).unwrap(), scope);
        }
        let bad = serde_json::json!({"protocol": "loo", "scene": "mars"});
        assert!(serde_json::from_value::<ModelScope>(bad).unwrap_err().to_string().contains("mars"));
    }
}
