//! The sources a request's `scene` names among the user's CSV scenes, a bag's one
//! scene and the VRU behaviours.

use crate::data::Behaviour;
use crate::error::{Error, ParamError};
use crate::source::{csv_scenes, Source};
use std::path::Path;

/// The scenes of the user's CSV tracks under `csv` that `scenes` names (`all`, or
/// file stems, comma-separated).
pub(super) fn csv_sources(csv: &Path, scenes: &str) -> Result<Vec<Source>, Error> {
    let all = csv_scenes(csv)?;
    let of = |scene: String| Source::Csv { path: csv.to_path_buf(), scene };
    if scenes.trim() == "all" {
        return Ok(all.into_iter().map(of).collect());
    }
    let mut out = Vec::new();
    for name in scenes.split(',').map(str::trim) {
        if !all.iter().any(|s| s == name) {
            return Err(Error::data(
                csv,
                format!("no CSV scene '{name}': give `scene` all or one of {}", all.join(", ")),
            ));
        }
        out.push(of(name.to_string()));
    }
    Ok(out)
}

/// The one source of a bag: `scenes` is `all` or the bag's name (its folder's, or its
/// file's stem).
pub(super) fn bag_sources(path: &Path, topic: Option<&str>, scenes: &str) -> Result<Vec<Source>, Error> {
    let stem = if path.is_dir() { path.file_name() } else { path.file_stem() };
    let name = stem.map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let scenes = scenes.trim();
    if scenes != "all" && scenes != name {
        return Err(Error::data(path, format!("no scene '{scenes}' in this bag: give `scene` all or {name}")));
    }
    Ok(vec![Source::Bag { path: path.to_path_buf(), topic: topic.map(String::from), scene: name }])
}

/// The VRU sources of `--scene`: behaviours, `all` of them, and `standing` (the
/// standing pedestrians pooled).
pub(super) fn vru_sources(scenes: &str) -> Result<Vec<Source>, ParamError> {
    let mut out = Vec::new();
    let mut rest = Vec::new();
    for name in scenes.split(',').map(str::trim) {
        if name == Behaviour::STANDING_NAME {
            out.push(Source::VruStanding);
        } else {
            rest.push(name);
        }
    }
    if out.len() > 1 {
        return Err(ParamError::Invalid(format!("`scene` {scenes}: {} is named twice", Behaviour::STANDING_NAME)));
    }
    if !rest.is_empty() {
        let behaviours = Behaviour::parse_list(&rest.join(","))?;
        out.splice(0..0, behaviours.into_iter().map(Source::Vru));
    }
    Ok(out)
}
