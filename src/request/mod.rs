//! A forecast request: what to forecast (a source's scenes, or the user's CSV tracks,
//! and which of their windows) with which model, told which R level (or `auto`), under
//! which simulated noise level, seed and q. It is resolved in one place into groups of
//! test windows (one per scene), each with its sensing, its forecaster and the
//! provenance of what was made. `pedcast eval`, `forecast`, `log`, the plans of `log`
//! (a plan is a list of requests, read with serde), `report` and the terminal app all
//! build one; none builds another front end's arguments.

use crate::calibration::CALIBRATION_WINDOWS;
use crate::data::scenarios::Scenario;
use crate::data::{Behaviour, DataDir, Protocol, Scene, Window};
use crate::error::{Check, Error, ParamError};
use crate::filter::{NoiseEstimate, RLevel, RLevelChoice};
use crate::forecast::{estimate_noise, Forecaster, ModelKind, Sensing, DEFAULT_NOISE_SEED};
use crate::imported::ForecastsFile;
use crate::model::forecaster::{Method, NetworkForecaster};
use crate::model::store::{check_kind, describe, load_network, Origin};
use crate::source::Source;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;

mod combined;
mod group;
mod naming;
mod selection;

use combined::combined_online;
pub use group::{Group, BLOCK_WINDOWS};
use naming::{bag_sources, csv_sources, vru_sources};
pub use selection::{parse_indices, parse_time_range, Selection};

/// Which named sources the scenes are of.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SourceSet {
    /// ETH/UCY scenes' test splits (eth, hotel, univ, zara1, zara2) under a protocol.
    #[default]
    #[serde(alias = "ethucy")]
    EthUcy,
    /// ETH/UCY scenes' whole recordings (`all_data/`), each forecast by its `loo` model
    /// (which never saw it).
    EthUcyFull,
    /// VRU behaviours (moving, starting, stopping, waiting, and standing pooled).
    Vru,
    /// The built-in scenarios.
    Scenarios,
}

impl std::fmt::Display for SourceSet {
    /// The names the terminal app and the recordings show.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        use crate::source::group;
        f.write_str(match self {
            SourceSet::EthUcy => group::ETH_UCY,
            SourceSet::EthUcyFull => group::ETH_UCY_FULL,
            SourceSet::Vru => group::VRU,
            SourceSet::Scenarios => group::SCENARIO,
        })
    }
}

/// The network alone, or weighted online with the filter ([`crate::combine`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Combine {
    #[default]
    None,
    Online,
}

/// What to forecast and with what. Read from a plan file (TOML or JSON), its fields
/// are the command line's flags with `_` for `-`, each with the flag's default; a
/// text field is read as the flag reads it (`r_level = "auto"`, `r_level = 5`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default)]
pub struct ForecastRequest {
    pub source: SourceSet,
    /// Scenes of `source` (with `csv`: of the CSV's scenes), comma-separated, or `all`.
    pub scene: String,
    /// The user's CSV tracks (a file or a folder, its files the scenes) instead of
    /// `source`.
    pub csv: Option<PathBuf>,
    /// A robot log's tracked people (a ROS 2 bag in MCAP storage: a `.mcap` file or
    /// the bag's folder) instead of `source`; its scene is the bag's name.
    pub mcap: Option<PathBuf>,
    /// With `mcap`: the topic to read (default: the one topic of a known type).
    pub topic: Option<String>,
    /// The ETH/UCY protocol whose test splits (and models) serve.
    #[serde(deserialize_with = "text::parsed")]
    pub protocol: Protocol,
    #[serde(deserialize_with = "text::parsed")]
    pub model: ModelKind,
    /// This model file for every scene instead of each scene's own model.
    pub model_file: Option<PathBuf>,
    /// Only the first K members of an ensemble.
    pub members: Option<usize>,
    /// With `members`: the K members from this one on (0-based) instead of the first K,
    /// for the spread over members (`pedcast report`'s whiskers).
    #[serde(default)]
    pub first_member: Option<usize>,
    /// MC-dropout passes (default: the model's).
    pub passes: Option<usize>,
    /// The network as trained, without its shrink toward the filter.
    pub no_shrink: bool,
    pub combine: Combine,
    /// The learning rate of [`Combine::Online`] (default [`crate::combine::DEFAULT_ETA`]).
    pub combine_eta: Option<f64>,
    /// The R level the filter is told, or `auto` (estimated with q from the windows).
    #[serde(deserialize_with = "text::parsed")]
    pub r_level: RLevelChoice,
    /// The level of the simulated noise when it is not the told level (`auto`: 5 %).
    #[serde(deserialize_with = "text::parsed_some")]
    pub sim_r_level: Option<RLevel>,
    /// Base seed of the simulated measurement noise.
    pub seed: u64,
    /// This process noise q instead of the fit.
    pub q: Option<f64>,
    /// Only these windows of each scene, by index: `0..50`, `3,7,10..20`.
    pub windows: Option<String>,
    /// Only the windows of these pedestrian ids (comma-separated).
    pub tracks: Option<String>,
    /// Only the windows whose last observed second lies in `A..B` (seconds of the
    /// scene, half-open; either end may be left out).
    pub time: Option<String>,
    /// Forecasts from another model, read from this forecasts file (JSON lines or CSV,
    /// as `pedcast forecast` writes them), instead of `model`.
    pub forecasts: Option<PathBuf>,
    /// The forecasts file once read ([`ForecastRequest::read_forecasts`]); read on
    /// first use otherwise.
    #[serde(skip)]
    pub imported: Option<Imported>,
    /// With `csv`: also the last windows of each track, whose future is recorded in
    /// part or not at all (what `forecast`, `log` and the app forecast; `eval` scores
    /// whole truths only).
    #[serde(skip)]
    pub to_end: bool,
}

/// A forecasts file read once and shared by the groups of a request (equal when it is
/// the same read).
#[derive(Clone, Debug)]
pub struct Imported(pub Arc<ForecastsFile>);

impl PartialEq for Imported {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}

impl Default for ForecastRequest {
    /// What the command line's flags default to (`--model ensemble`).
    fn default() -> Self {
        ForecastRequest::new(ModelKind::Ensemble)
    }
}

/// Fields that a plan gives as text (or as a number) and that are read as the command
/// line reads them, by their `FromStr`, so that the two take the same values and
/// refuse others with the same message.
mod text {
    use serde::de::{Deserializer, Error};
    use serde::Deserialize;
    use std::str::FromStr;

    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Raw {
        Number(f64),
        Text(String),
    }

    pub fn parsed<'de, D: Deserializer<'de>, T: FromStr<Err: std::fmt::Display>>(d: D) -> Result<T, D::Error> {
        let text = match Raw::deserialize(d).map_err(|_| D::Error::custom("expected a number or a string"))? {
            Raw::Number(n) => n.to_string(),
            Raw::Text(t) => t,
        };
        text.parse().map_err(D::Error::custom)
    }

    pub fn parsed_some<'de, D: Deserializer<'de>, T: FromStr<Err: std::fmt::Display>>(
        d: D,
    ) -> Result<Option<T>, D::Error> {
        parsed(d).map(Some)
    }
}

impl ForecastRequest {
    /// Every scene of ETH/UCY's loo test splits with `model`, told the default R level.
    pub fn new(model: ModelKind) -> Self {
        ForecastRequest {
            source: SourceSet::EthUcy,
            scene: "all".into(),
            csv: None,
            mcap: None,
            topic: None,
            protocol: Protocol::Loo,
            model,
            model_file: None,
            members: None,
            first_member: None,
            passes: None,
            no_shrink: false,
            combine: Combine::None,
            combine_eta: None,
            r_level: RLevelChoice::Fixed(RLevel::DEFAULT),
            sim_r_level: None,
            seed: DEFAULT_NOISE_SEED,
            q: None,
            windows: None,
            tracks: None,
            time: None,
            forecasts: None,
            imported: None,
            to_end: false,
        }
    }

    /// The request of the forecasts in `path`, read now, of the same windows as `self`.
    pub fn of_forecasts(&self, path: &Path) -> Result<Self, Error> {
        let file = Arc::new(ForecastsFile::read(path)?);
        Ok(ForecastRequest {
            forecasts: Some(path.to_path_buf()),
            imported: Some(Imported(file)),
            model_file: None,
            members: None,
            first_member: None,
            passes: None,
            no_shrink: false,
            combine: Combine::None,
            combine_eta: None,
            ..self.clone()
        })
    }

    /// The same request with its forecasts file read (once, for every group).
    pub fn read_forecasts(self) -> Result<Self, Error> {
        match (&self.forecasts, &self.imported) {
            (Some(path), None) => {
                let file = Arc::new(ForecastsFile::read(path)?);
                Ok(ForecastRequest { imported: Some(Imported(file)), ..self })
            }
            _ => Ok(self),
        }
    }

    /// The forecasts file of the request, read (now, when it was not yet).
    pub fn forecasts_file(&self) -> Result<Option<Arc<ForecastsFile>>, Error> {
        match (&self.imported, &self.forecasts) {
            (Some(i), _) => Ok(Some(Arc::clone(&i.0))),
            (None, Some(path)) => Ok(Some(Arc::new(ForecastsFile::read(path)?))),
            (None, None) => Ok(None),
        }
    }

    /// The model's name as the rows and the app show it: the forecasts file's model,
    /// or `model`.
    pub fn model_name(&self) -> String {
        match &self.imported {
            Some(i) => i.0.name.clone(),
            None => self.model.to_string(),
        }
    }

    /// The same request of another source's windows (the same model, R level, seed
    /// and q): `vru`, `scenarios`, `eth_ucy`, `eth_ucy_full`, `SOURCE:SCENES`
    /// (`scenarios:walk_fast,turn_left`), or the path of a CSV file or folder.
    pub fn against(&self, other: &str) -> Result<Self, Error> {
        let (name, scene) = other.split_once(':').unwrap_or((other, "all"));
        let source = match name.trim() {
            "eth_ucy" | "ethucy" => Some(SourceSet::EthUcy),
            "eth_ucy_full" => Some(SourceSet::EthUcyFull),
            "vru" => Some(SourceSet::Vru),
            "scenarios" => Some(SourceSet::Scenarios),
            _ => None,
        };
        let base = ForecastRequest { windows: None, tracks: None, time: None, ..self.clone() };
        match source {
            Some(source) => {
                Ok(ForecastRequest { source, scene: scene.trim().into(), csv: None, mcap: None, topic: None, ..base })
            }
            None if crate::data::bag::is_bag(Path::new(other)) => {
                Ok(ForecastRequest { mcap: Some(other.into()), csv: None, topic: None, scene: "all".into(), ..base })
            }
            None if Path::new(other).exists() => {
                Ok(ForecastRequest { csv: Some(other.into()), mcap: None, topic: None, scene: "all".into(), ..base })
            }
            None => Err(ParamError::Invalid(format!(
                "`ood_against` {other}: no source or file of that name: give vru, scenarios, eth_ucy, \
                 SOURCE:SCENES (scenarios:walk_fast) or a CSV file or folder"
            ))
            .into()),
        }
    }

    /// The request of one source (as the terminal app lists them) with `model`.
    pub fn of_source(source: &Source, model: ModelKind) -> Self {
        let named = |set, scene: String| ForecastRequest { source: set, scene, ..ForecastRequest::new(model) };
        match source {
            Source::Split { scene, protocol } => {
                ForecastRequest { protocol: *protocol, ..named(SourceSet::EthUcy, scene.name().into()) }
            }
            Source::Recording(scene) => named(SourceSet::EthUcyFull, scene.name().into()),
            Source::Vru(_) | Source::VruStanding => named(SourceSet::Vru, source.scene()),
            Source::Scenario(s) => named(SourceSet::Scenarios, s.name().into()),
            // A user's tracks to their ends, as `pedcast forecast --csv` makes them.
            Source::Csv { path, scene } => ForecastRequest {
                csv: Some(path.clone()),
                scene: scene.clone(),
                to_end: true,
                ..named(SourceSet::EthUcy, String::new())
            },
            Source::Bag { path, topic, scene } => ForecastRequest {
                mcap: Some(path.clone()),
                topic: topic.clone(),
                scene: scene.clone(),
                to_end: true,
                ..named(SourceSet::EthUcy, String::new())
            },
        }
    }

    /// Whether the tracks are the user's own (`csv` or `mcap`): forecast to their ends
    /// with `to_end`.
    pub fn users_tracks(&self) -> bool {
        self.csv.is_some() || self.mcap.is_some()
    }

    /// The sources that `csv`, `mcap`, `source` and `scene` name.
    pub fn sources(&self) -> Result<Vec<Source>, Error> {
        if let Some(csv) = &self.csv {
            return csv_sources(csv, &self.scene);
        }
        if let Some(path) = &self.mcap {
            return bag_sources(path, self.topic.as_deref(), &self.scene);
        }
        Ok(match self.source {
            SourceSet::EthUcy => match Scene::parse_list(&self.scene) {
                Ok(scenes) => {
                    scenes.into_iter().map(|scene| Source::Split { scene, protocol: self.protocol }).collect()
                }
                // Not ETH/UCY's: the one source whose names they are (`turn_left`, `stopping`).
                Err(e) => match self.source_of_names() {
                    Some(set) => return ForecastRequest { source: set, ..self.clone() }.sources(),
                    None => return Err(e.into()),
                },
            },
            SourceSet::EthUcyFull => Scene::parse_list(&self.scene)?.into_iter().map(Source::Recording).collect(),
            SourceSet::Vru => vru_sources(&self.scene)?,
            SourceSet::Scenarios => Scenario::parse_list(&self.scene)?.into_iter().map(Source::Scenario).collect(),
        })
    }

    /// The one other source (scenarios or VRU) every name of `scene` belongs to, where
    /// there is one: so that `--scene turn_left` needs no `--source`. No two sources
    /// share a name.
    fn source_of_names(&self) -> Option<SourceSet> {
        let names: Vec<&str> = self.scene.split(',').map(str::trim).collect();
        let is_vru = |n: &str| n == Behaviour::STANDING_NAME || Behaviour::parse_list(n).is_ok();
        if names.iter().all(|n| *n != "all" && Scenario::parse_list(n).is_ok()) {
            Some(SourceSet::Scenarios)
        } else if names.iter().all(|n| *n != "all" && is_vru(n)) {
            Some(SourceSet::Vru)
        } else {
            None
        }
    }

    /// The groups of test windows, one per scene (with the validation windows of their
    /// models when `validation`, for offline recalibration).
    pub fn groups(&self, dir: &DataDir, validation: bool) -> Result<Vec<Group>, Error> {
        let mut out = Vec::new();
        for src in self.sources()? {
            let loaded = src.load_tracks(dir)?;
            let q = match self.q {
                Some(q) => q,
                None => src.q(dir)?,
            };
            let val =
                if validation { crate::data::thin(src.validation(dir)?, CALIBRATION_WINDOWS) } else { Vec::new() };
            let g = Group::new(src, loaded.scene, loaded.scope, loaded.tracks, val, q);
            out.push(if self.to_end && self.users_tracks() { g.with_windows_to_end() } else { g });
        }
        Ok(out)
    }

    /// The windows `windows` and `tracks` keep of a scene's `n`.
    pub fn selection(&self, n: usize) -> Result<Selection, ParamError> {
        Selection::new(self.windows.as_deref(), self.tracks.as_deref(), n)?.with_time(self.time.as_deref())
    }

    /// The network for a group (`--model-file`, or the group's own model by name) with its
    /// provenance label, as the terminal app shows it: `loo-zara2-ensemble (M = 3, shipped)`.
    fn network(&self, models_dir: &Path, g: &Group) -> Result<(NetworkForecaster, String), Error> {
        let Some(kind) = self.model.net() else {
            return Err(
                ParamError::Invalid(format!("`model` {}: a baseline has no trained network", self.model)).into()
            );
        };
        let (mut f, settings, name, from) = match &self.model_file {
            Some(p) => {
                let (f, s) = crate::model::file::load(p)?;
                let origin = p.with_extension("json");
                check_kind(&f, &s, kind, &origin.display().to_string())?;
                let name = p.file_stem().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned());
                (f, s, name, Origin::File(origin))
            }
            None => {
                let (f, s, origin) = load_network(models_dir, g.scope, kind)?;
                (f, s, g.scope.model_name(kind), origin)
            }
        };
        let is_ensemble = matches!(settings.train.method, Method::Ensemble);
        if let Some(k) = self.members {
            let m = f.params.config().members;
            let first = self.first_member.unwrap_or(0);
            if !is_ensemble || first + k > m {
                let which = if first > 0 { format!(" from member {first}") } else { String::new() };
                return Err(ParamError::Invalid(format!("`members` {k}{which}: the model has {m} member(s)")).into());
            }
            f.params = f.params.members(first..first + k);
            f.name = if first > 0 { format!("ensemble-m{k}-from{first}") } else { format!("ensemble-m{k}") };
        }
        if let (Some(b), Method::Dropout { p, .. }) = (self.passes, f.method) {
            f.method = Method::Dropout { p, passes: b };
        }
        if self.no_shrink {
            f.shrink = None;
        }
        let label = describe(&name, &f, &from);
        Ok((f, label))
    }

    /// The model alone (never combined) for a group, with its provenance label: the
    /// baseline (labelled by its name) or [`Self::network`]'s.
    pub fn model(&self, models_dir: &Path, g: &Group) -> Result<(Box<dyn Forecaster>, String), Error> {
        if let Some(file) = self.forecasts_file()? {
            let matched = file.matched(g.blocks().flat_map(|(_, ws)| ws));
            let label = format!("{} (forecasts from {})", file.name, file.path.display());
            return Ok((Box::new(matched), label));
        }
        match self.model.baseline() {
            Some(f) => {
                let name = f.name().to_string();
                Ok((f, name))
            }
            None => {
                let (f, label) = self.network(models_dir, g)?;
                Ok((Box::new(f), label))
            }
        }
    }

    /// A group's sensing (the told R level and q, estimated under `auto`, and the
    /// simulated level), with the estimate under `auto`.
    pub fn sensing(&self, g: &Group) -> Result<(Sensing, Option<NoiseEstimate>), Error> {
        // The evenly spaced windows the estimate reads, made from the tracks.
        self.sensing_with(g.q, || g.windows_at(crate::forecast::noise_fit_sample(g.len())))
    }

    /// The sensing of windows whose filter q is `q` (the request's own `q` first), as
    /// [`ForecastRequest::sensing`] gives a group's: under `auto` estimated from the
    /// windows `fit_sample` gives (the evenly spaced ones of
    /// [`crate::forecast::noise_fit_sample`]). For a front end that holds its windows
    /// whole (Python's `Windows`).
    pub fn sensing_with(
        &self,
        q: f64,
        fit_sample: impl FnOnce() -> Vec<Window>,
    ) -> Result<(Sensing, Option<NoiseEstimate>), Error> {
        let sim = self.sim_r_level;
        let q = self.q.unwrap_or(q);
        match self.r_level {
            RLevelChoice::Fixed(r) => {
                let s = Sensing::new(q, r, self.seed)?;
                Ok((sim.map_or(s, |l| s.with_sim_level(l)), None))
            }
            RLevelChoice::Auto => {
                let level = sim.unwrap_or(RLevel::DEFAULT);
                let probe = Sensing::new(q, level, self.seed)?;
                let est = estimate_noise(&fit_sample(), &probe)?;
                Ok((Sensing::new(est.q, est.r_level(), self.seed)?.with_sim_level(level), Some(est)))
            }
        }
    }

    /// What a recording of `windows` of a group says it shows: the forecaster's `label`,
    /// the R level as told (`auto 1.19 %` when estimated), the seed and the source.
    pub fn provenance(
        &self,
        g: &Group,
        label: String,
        sensing: &Sensing,
        windows: usize,
        all_steps: bool,
    ) -> Provenance {
        Provenance {
            model: label,
            r_level: sensing.r_level.describe(self.r_level == RLevelChoice::Auto),
            // Real tracks carry their own noise: no seed draws any.
            seed: match g.source {
                Source::Vru(_) | Source::VruStanding | Source::Csv { .. } | Source::Bag { .. } => None,
                _ => Some(self.seed),
            },
            scene: g.scene.clone(),
            source: g.source.group().to_string(),
            windows,
            all_steps,
        }
    }

    /// A group's forecaster (the model, weighted online with the filter under
    /// [`Combine::Online`]) with its provenance label, as the terminal app shows it:
    /// `loo-zara2-ensemble (M = 3, shipped)`.
    pub fn forecaster(
        &self,
        models_dir: &Path,
        g: &Group,
        sensing: &Sensing,
        threads: usize,
    ) -> Result<(Box<dyn Forecaster>, String), Error> {
        let (forecaster, label) = self.model(models_dir, g)?;
        Ok(match self.combine {
            Combine::None => (forecaster, label),
            Combine::Online => {
                let eta = self.combine_eta.unwrap_or(crate::combine::DEFAULT_ETA);
                let label = format!("{label} with kf, weighted online (eta {eta})");
                (Box::new(combined_online(forecaster, g, sensing, eta, threads)), label)
            }
        })
    }
}

impl ForecastRequest {
    /// The settings only a network takes, named as the library names them, each with
    /// whether it is given.
    pub fn network_settings(&self) -> [(&'static str, bool); 5] {
        [
            ("`model_file`", self.model_file.is_some()),
            ("`combine`", self.combine != Combine::None),
            ("`members`", self.members.is_some()),
            ("`passes`", self.passes.is_some()),
            ("`no_shrink`", self.no_shrink),
        ]
    }
}

impl Check for ForecastRequest {
    /// A setting out of range, or one that does nothing in this combination, is
    /// refused (never ignored); messages name the settings in backticks (see [`crate::error::respell`]).
    fn problems(&self) -> Result<(), ParamError> {
        if let Some(q) = self.q {
            if !(q.is_finite() && q >= 0.0) {
                return Err(ParamError::Filter(format!("`q` must be a number >= 0, got {q}")));
            }
        }
        for (flag, v) in [("`members`", self.members), ("`passes`", self.passes)] {
            if v == Some(0) {
                return Err(ParamError::Invalid(format!("{flag} must be at least 1")));
            }
        }
        let ignored = |flag: &str, why: &str| Err(ParamError::Invalid(format!("{flag} has no effect {why}: drop it")));
        if self.csv.is_some() && self.mcap.is_some() {
            return Err(ParamError::Invalid("`csv` and `mcap` both name the tracks: give one".into()));
        }
        if self.topic.is_some() && self.mcap.is_none() {
            return ignored("`topic`", "without `mcap`");
        }
        if self.combine_eta.is_some() && self.combine != Combine::Online {
            return ignored("`combine_eta`", "without `combine` online");
        }
        if let Some(eta) = self.combine_eta {
            if !(eta > 0.0 && eta.is_finite()) {
                return Err(ParamError::Invalid(format!("`combine_eta` must be a number > 0, got {eta}")));
            }
        }
        if self.q.is_some() && self.r_level == RLevelChoice::Auto {
            return ignored("`q`", "with `r_level` auto, which estimates q with the noise");
        }
        // The settings of a network, on forecasts that have none.
        let without_network = if self.forecasts.is_some() {
            Some("on a forecasts file's forecasts, which have no network".to_string())
        } else {
            self.model.baseline().map(|_| format!("with `model` {}, which has no network", self.model))
        };
        if let Some(why) = without_network {
            if let Some((flag, _)) = self.network_settings().into_iter().find(|(_, given)| *given) {
                return ignored(flag, &why);
            }
        }
        if self.model == ModelKind::Ensemble && self.passes.is_some() {
            return ignored("`passes`", "with `model` ensemble (dropout's passes)");
        }
        if self.model == ModelKind::Dropout && self.members.is_some() {
            return ignored("`members`", "with `model` dropout (an ensemble's members)");
        }
        if self.first_member.is_some() && self.members.is_none() {
            return ignored("`first_member`", "without `members`");
        }
        Ok(())
    }
}

/// What a recording says it shows (its summary and its properties).
#[derive(Clone, Debug, PartialEq)]
pub struct Provenance {
    /// The model's provenance label, as the terminal app shows it:
    /// `loo-zara2-ensemble (M = 3, shipped)`, or `kf`.
    pub model: String,
    /// The R level as [`crate::filter::RLevel::describe`] gives it.
    pub r_level: String,
    /// The seed of the simulated noise, where noise is simulated (ETH/UCY, scenarios).
    pub seed: Option<u64>,
    pub scene: String,
    /// The group of sources it is of, as the terminal app lists it ([`Source::group`]).
    pub source: String,
    pub windows: usize,
    /// Draw the regions of all 12 steps (else the drawn steps, 1.2 to 4.8 s).
    pub all_steps: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The request of each source the terminal app lists names that source and no other.
    #[test]
    fn a_sources_request_names_that_source() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("tracks");
        std::fs::create_dir(&csv).unwrap();
        for name in ["a", "b"] {
            std::fs::write(csv.join(format!("{name}.csv")), "id,t,x,y\n1,0,0,0\n").unwrap();
        }
        let mut sources = vec![
            Source::Split { scene: Scene::Hotel, protocol: Protocol::Paper },
            Source::Recording(Scene::Zara1),
            Source::Vru(Behaviour::Moving),
            Source::VruStanding,
            Source::Scenario(Scenario::TurnLeft),
        ];
        sources.extend(["a", "b"].map(|s| Source::Csv { path: csv.clone(), scene: s.into() }));
        for s in sources {
            let r = ForecastRequest::of_source(&s, ModelKind::Kf).check().unwrap();
            assert_eq!(r.sources().unwrap(), vec![s.clone()], "{s:?}");
        }
        // A CSV scene that is none of the files' is refused with the ones there are.
        let r = ForecastRequest { csv: Some(csv.clone()), scene: "c".into(), ..ForecastRequest::new(ModelKind::Kf) };
        let err = r.sources().unwrap_err().to_string();
        assert!(err.contains("'c'") && err.contains("a, b"), "{err}");
    }

    /// `members` K with `first_member` I is the ensemble of members I to I + K - 1: each
    /// member alone forecasts differently, the first alone is `members` 1, and a range
    /// past the last member or a first member without `members` is refused.
    #[test]
    fn a_first_member_picks_the_members_from_it_on() {
        let dir = tempfile::tempdir().unwrap();
        let data = DataDir::new(dir.path());
        let request = |members: Option<usize>, first: Option<usize>| ForecastRequest {
            members,
            first_member: first,
            ..ForecastRequest::of_source(&Source::Scenario(Scenario::TurnLeft), ModelKind::Ensemble)
        };
        let g = request(None, None).groups(&data, false).unwrap().remove(0);
        let windows = g.windows_at(0..4);
        let forecasts = |r: ForecastRequest| {
            let (sensing, _) = r.sensing(&g).unwrap();
            let (f, _) = r.check().unwrap().model(&data.root.join("models"), &g).unwrap();
            crate::forecast::Pipeline::new(f.as_ref(), &sensing).map(&windows, |_, _, f| f.clone())
        };
        let alone: Vec<_> = (0..3).map(|i| forecasts(request(Some(1), Some(i)))).collect();
        assert_eq!(alone[0], forecasts(request(Some(1), None)));
        assert!(alone[0] != alone[1] && alone[1] != alone[2], "each member forecasts its own");
        let e = request(Some(1), Some(3)).check().unwrap().model(&data.root.join("models"), &g).err().unwrap();
        assert!(e.to_string().contains("`members` 1 from member 3: the model has 3 member(s)"), "{e}");
        let e = request(None, Some(1)).problems().unwrap_err();
        assert!(e.to_string().contains("`first_member` has no effect without `members`"), "{e}");
    }

    /// A plan's request reads its fields as the command line reads its flags, with the
    /// flags' defaults, and refuses a bad value with the command line's message.
    #[test]
    fn a_request_reads_as_the_command_line() {
        let r: ForecastRequest = toml::from_str(
            "source = \"vru\"\nscene = \"moving\"\nmodel = \"dropout\"\nr_level = \"auto\"\nsim_r_level = 10\n\
             protocol = \"paper-windows\"\ncombine = \"online\"\nwindows = \"0..3\"\n",
        )
        .unwrap();
        let expected = ForecastRequest {
            source: SourceSet::Vru,
            scene: "moving".into(),
            protocol: Protocol::PaperWindows,
            combine: Combine::Online,
            r_level: RLevelChoice::Auto,
            sim_r_level: Some(RLevel::from_percent(10.0).unwrap()),
            windows: Some("0..3".into()),
            ..ForecastRequest::new(ModelKind::Dropout)
        };
        assert_eq!(r, expected);
        let r: ForecastRequest = serde_json::from_str("{\"r_level\": 2.5}").unwrap();
        assert_eq!(r, ForecastRequest { r_level: "2.5".parse().unwrap(), ..ForecastRequest::default() });
        let err = toml::from_str::<ForecastRequest>("model = \"lstm\"\n").unwrap_err().to_string();
        let cli = "lstm".parse::<ModelKind>().unwrap_err().to_string();
        assert!(err.contains(&cli), "{err} / {cli}");
        let err = serde_json::from_str::<ForecastRequest>("{\"r_level\": 40}").unwrap_err().to_string();
        assert!(err.contains(&"40".parse::<RLevelChoice>().unwrap_err().to_string()), "{err}");
    }
}
