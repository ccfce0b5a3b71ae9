//! A forecast request: what to forecast (a source's scenes, or the user's CSV tracks,
//! and which of their windows) with which model, told which R level (or `auto`), under
//! which simulated noise level, seed and q. It is resolved in one place into groups of
//! test windows (one per scene), each with its sensing, its forecaster and the
//! provenance of what was made. `pedcast eval`, `forecast`, `log`, the plans of `log`
//! (a plan is a list of requests, read with serde), `report` and the terminal app all
//! build one; none builds another front end's arguments.

use crate::calibration::CALIBRATION_WINDOWS;
use crate::data::scenarios::Scenario;
use crate::data::{Behaviour, DataDir, Protocol, Scene, Track, Window};
use crate::error::{Check, Error, ParamError};
use crate::filter::{NoiseEstimate, RLevel, RLevelChoice};
use crate::forecast::{estimate_noise, Forecaster, ModelKind, Pipeline, Sensing, DEFAULT_NOISE_SEED};
use crate::imported::ForecastsFile;
use crate::model::forecaster::{Method, NetworkForecaster};
use crate::model::store::{check_kind, describe, load_network, ModelScope, Origin};
use crate::source::{csv_scenes, Source};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;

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
    /// The ETH/UCY protocol whose test splits (and models) serve.
    #[serde(deserialize_with = "text::parsed")]
    pub protocol: Protocol,
    #[serde(deserialize_with = "text::parsed")]
    pub model: ModelKind,
    /// This model file for every scene instead of each scene's own model.
    pub model_file: Option<PathBuf>,
    /// Only the first K members of an ensemble.
    pub members: Option<usize>,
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
            protocol: Protocol::Loo,
            model,
            model_file: None,
            members: None,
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
            Some(source) => Ok(ForecastRequest { source, scene: scene.trim().into(), csv: None, ..base }),
            None if Path::new(other).exists() => {
                Ok(ForecastRequest { csv: Some(other.into()), scene: "all".into(), ..base })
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
        }
    }

    /// The sources that `csv`, `source` and `scene` name.
    pub fn sources(&self) -> Result<Vec<Source>, Error> {
        if let Some(csv) = &self.csv {
            return csv_sources(csv, &self.scene);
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
            out.push(if self.to_end && self.csv.is_some() { g.with_windows_to_end() } else { g });
        }
        Ok(out)
    }

    /// The windows `windows` and `tracks` keep of a scene's `n`.
    pub fn selection(&self, n: usize) -> Result<Selection, ParamError> {
        let s = Selection::new(self.windows.as_deref(), self.tracks.as_deref(), n)?;
        Ok(Selection { time: self.time.as_deref().map(parse_time_range).transpose()?, ..s })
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
            if !is_ensemble || k > m {
                return Err(ParamError::Invalid(format!("`members` {k}: the model has {m} member(s)")).into());
            }
            f.params = f.params.members(0..k);
            f.name = format!("ensemble-m{k}");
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
                Source::Vru(_) | Source::VruStanding | Source::Csv { .. } => None,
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

/// A named group of test windows with the filter's q for it.
#[derive(Clone)]
pub struct Group {
    /// The source the windows are of.
    pub source: Source,
    pub scene: String,
    pub scope: ModelScope,
    /// The test tracks. Their windows are made a block at a time, so that memory is
    /// bounded by the block, not by the input (a CSV of a million windows).
    pub tracks: Vec<Track>,
    /// `starts[i]`: the index of track `i`'s first window; the last entry is the count.
    starts: Vec<usize>,
    /// Validation windows for recalibration (empty unless asked for).
    pub val: Vec<Window>,
    pub q: f64,
    /// The windows include each track's last ones, with a partial future
    /// ([`crate::data::Track::windows_to_end`]).
    pub to_end: bool,
    /// The most windows of a block ([`Group::blocks`]; [`BLOCK_WINDOWS`]).
    block_windows: usize,
}

/// Windows made and forecast at a time by `pedcast eval` (whole tracks, so a block can
/// hold more): about 30 MB of windows.
pub const BLOCK_WINDOWS: usize = 65_536;

impl Group {
    pub fn new(source: Source, scene: String, scope: ModelScope, tracks: Vec<Track>, val: Vec<Window>, q: f64) -> Self {
        let starts = first_windows(&tracks, Track::window_count);
        Group { source, scene, scope, tracks, starts, val, q, to_end: false, block_windows: BLOCK_WINDOWS }
    }

    /// The same group with each track's last windows too, whose future is recorded in
    /// part or not at all (down to the latest 8 observed samples).
    pub fn with_windows_to_end(self) -> Self {
        let starts = first_windows(&self.tracks, Track::window_count_to_end);
        Group { starts, to_end: true, ..self }
    }

    /// A track's windows, as the group makes them.
    fn track_windows<'a>(&self, t: &'a Track) -> Box<dyn Iterator<Item = Window> + 'a> {
        if self.to_end {
            Box::new(t.windows_to_end())
        } else {
            Box::new(t.windows())
        }
    }

    /// How many windows have their whole 4.8 s truth recorded (all but the tracks'
    /// last ones where the group has those).
    pub fn full_truth_len(&self) -> usize {
        self.tracks.iter().map(Track::window_count).sum()
    }

    /// How many windows the tracks give.
    pub fn len(&self) -> usize {
        self.starts.last().copied().unwrap_or(0)
    }

    /// Whether the tracks give no window.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Every window, in order (for a recording, which holds them anyway).
    pub fn windows(&self) -> Vec<Window> {
        self.tracks.iter().flat_map(|t| self.track_windows(t)).collect()
    }

    /// The windows at the increasing global `indices`.
    pub fn windows_at(&self, indices: impl Iterator<Item = usize>) -> Vec<Window> {
        let mut out = Vec::new();
        let mut t = 0;
        let mut current: Option<Vec<Window>> = None;
        for i in indices {
            while self.starts[t + 1] <= i {
                t += 1;
                current = None;
            }
            let ws = current.get_or_insert_with(|| self.track_windows(&self.tracks[t]).collect());
            out.push(ws[i - self.starts[t]].clone());
        }
        out
    }

    /// The windows in blocks of whole tracks, about [`BLOCK_WINDOWS`] each: (the global
    /// index of the block's first window, its windows).
    pub fn blocks(&self) -> impl Iterator<Item = (usize, Vec<Window>)> + '_ {
        self.block_tracks().into_iter().map(|range| self.block_of_tracks(range))
    }

    /// Block `b` of [`Group::blocks`] alone (none past the last), without making the
    /// windows of the blocks before it.
    pub fn block(&self, b: usize) -> Option<(usize, Vec<Window>)> {
        self.block_tracks().get(b).map(|range| self.block_of_tracks(range.clone()))
    }

    /// The tracks of each block: whole tracks, up to `block_windows` windows (at least
    /// one track).
    fn block_tracks(&self) -> Vec<std::ops::Range<usize>> {
        let mut out = Vec::new();
        let mut t = 0;
        while t < self.tracks.len() {
            let first = self.starts[t];
            let mut end = t + 1;
            while end < self.tracks.len() && self.starts[end + 1] - first <= self.block_windows {
                end += 1;
            }
            out.push(t..end);
            t = end;
        }
        out
    }

    fn block_of_tracks(&self, range: std::ops::Range<usize>) -> (usize, Vec<Window>) {
        let first = self.starts[range.start];
        (first, self.tracks[range].iter().flat_map(|tr| self.track_windows(tr)).collect())
    }

    /// The same group in blocks of at most `n` windows (whole tracks; for tests of
    /// block-by-block work on small inputs).
    pub fn with_block_windows(self, n: usize) -> Self {
        Group { block_windows: n.max(1), ..self }
    }
}

/// Each track's first window's index among all of them, `count` windows a track, then
/// the total.
fn first_windows(tracks: &[Track], count: fn(&Track) -> usize) -> Vec<usize> {
    let mut starts = Vec::with_capacity(tracks.len() + 1);
    let mut n = 0;
    for t in tracks {
        starts.push(n);
        n += count(t);
    }
    starts.push(n);
    starts
}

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

/// The scenes of the user's CSV tracks under `csv` that `scenes` names (`all`, or
/// file stems, comma-separated).
fn csv_sources(csv: &Path, scenes: &str) -> Result<Vec<Source>, Error> {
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

/// The VRU sources of `--scene`: behaviours, `all` of them, and `standing` (the
/// standing pedestrians pooled).
fn vru_sources(scenes: &str) -> Result<Vec<Source>, ParamError> {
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

/// The network's forecasts of a group's windows weighted online with the filter's
/// ([`crate::combine`]), made block by block along the group as they are asked for.
/// It keeps what the weights need, not the forecasts: the weights at the start of each
/// block reached so far, the forecasts of the one block asked for last, and each
/// window's block (12 bytes a window). A pass in the group's order (eval, a recording)
/// makes each block once; a window of an earlier block (the app going back) remakes
/// that block from its starting weights. A window of no block of the group (it cannot
/// come from the request's own windows) gets the two mixed at the latest weights.
struct OnlineCombined {
    name: String,
    net: Box<dyn Forecaster>,
    /// The group's tracks, to make a block's windows again (no validation windows).
    group: Group,
    sensing: Sensing,
    threads: usize,
    /// Each window's identity with its block, sorted by identity.
    block_of: Vec<(u64, u32)>,
    /// Windows whose experts' forecasts are made at a time ([`COMBINE_CHUNK`]).
    chunk: usize,
    state: std::sync::Mutex<CombinedState>,
}

/// Windows whose two experts' forecasts are made at a time within a block.
const COMBINE_CHUNK: usize = 4096;

struct CombinedState {
    /// The weights at the start of blocks `0..starts.len()`.
    starts: Vec<crate::combine::OnlineCombination>,
    /// The weights after the last block made in order.
    latest: crate::combine::OnlineCombination,
    /// The block made last and its combined forecasts by window identity.
    cached: Option<(usize, std::collections::HashMap<u64, crate::forecast::Forecast>)>,
}

fn combined_online(net: Box<dyn Forecaster>, g: &Group, sensing: &Sensing, eta: f64, threads: usize) -> OnlineCombined {
    let mut block_of: Vec<(u64, u32)> = Vec::with_capacity(g.len());
    for (b, (_, windows)) in g.blocks().enumerate() {
        block_of.extend(windows.iter().map(|w| (w.noise_seed(0), b as u32)));
    }
    block_of.sort_unstable();
    let group = Group { val: Vec::new(), ..g.clone() };
    let first = crate::combine::OnlineCombination::new(eta, crate::data::PRED_LEN);
    OnlineCombined {
        name: format!("{}+kf", net.name()),
        net,
        group,
        sensing: sensing.clone(),
        threads,
        block_of,
        chunk: COMBINE_CHUNK,
        state: std::sync::Mutex::new(CombinedState { starts: vec![first.clone()], latest: first, cached: None }),
    }
}

impl OnlineCombined {
    /// The block `b`'s combined forecasts, made from the weights at its start; the
    /// weights at the start of the next block are kept when `b` is the furthest yet.
    fn make_block(&self, state: &mut CombinedState, b: usize) {
        let Some((_, windows)) = self.group.block(b) else { return };
        // The block before is dropped first: one block's forecasts at a time.
        state.cached = None;
        let mut weights = state.starts[b].clone();
        // In the block's stream order, a chunk at a time: the weights move along the
        // order as over the whole block at once, and only a chunk's forecasts of the two
        // experts are held beside the block's combined ones.
        let ordered: Vec<Window> =
            crate::metrics::stream_order(&windows).into_iter().map(|i| windows[i].clone()).collect();
        drop(windows);
        let of = |f: &dyn Forecaster, part: &[Window]| {
            Pipeline::new(f, &self.sensing).threads(self.threads).map(part, |_, _, f| f.clone())
        };
        let mut by_id = std::collections::HashMap::with_capacity(ordered.len());
        for part in ordered.chunks(self.chunk) {
            let kf = of(&crate::forecast::KalmanBaseline, part);
            let combined = weights.run(part, &kf, &of(self.net.as_ref(), part));
            by_id.extend(part.iter().map(|w| w.noise_seed(0)).zip(combined));
        }
        if b + 1 == state.starts.len() {
            state.starts.push(weights.clone());
            state.latest = weights;
        }
        state.cached = Some((b, by_id));
    }

    fn serve(&self, state: &mut CombinedState, obs: &crate::forecast::Observation) -> crate::forecast::Forecast {
        let block = self.block_of.binary_search_by_key(&obs.id, |e| e.0).ok().map(|i| self.block_of[i].1 as usize);
        let Some(b) = block else {
            // Not a window of the group: the two mixed at the latest weights, learning nothing.
            let kf = crate::forecast::KalmanBaseline.forecast(obs);
            return state.latest.clone().mix_now(&kf, &self.net.forecast(obs)).0;
        };
        if state.cached.as_ref().map(|c| c.0) != Some(b) {
            // The blocks before it first, in order, so that its starting weights are known.
            for earlier in state.starts.len() - 1..b {
                self.make_block(state, earlier);
            }
            self.make_block(state, b);
        }
        let cached = &state.cached.as_ref().expect("the block just made").1;
        cached.get(&obs.id).cloned().expect("a window of its block")
    }
}

impl Forecaster for OnlineCombined {
    fn name(&self) -> &str {
        &self.name
    }

    fn forecast(&self, obs: &crate::forecast::Observation) -> crate::forecast::Forecast {
        self.forecast_batch(std::slice::from_ref(obs)).remove(0)
    }

    fn forecast_batch(&self, obs: &[crate::forecast::Observation]) -> Vec<crate::forecast::Forecast> {
        let mut state = self.state.lock().unwrap_or_else(|e| e.into_inner());
        obs.iter().map(|o| self.serve(&mut state, o)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The online combination made block by block as windows are asked for gives the
    /// forecasts of one pass over the blocks in order, whatever order they are asked
    /// in (the app going back remakes a block from its starting weights), and a window
    /// of no block gets a forecast, not a panic.
    #[test]
    fn the_online_combination_made_as_asked_equals_one_pass_in_order() {
        use crate::forecast::{ConstantVelocity, KalmanBaseline};
        let tracks: Vec<Track> =
            [Scenario::TurnLeft, Scenario::WalkFast, Scenario::TurnRight].iter().flat_map(|s| s.tracks(3)).collect();
        let g =
            Group::new(Source::Scenario(Scenario::TurnLeft), "s".into(), ModelScope::AllScenes, tracks, vec![], 0.036)
                .with_block_windows(70);
        assert!(g.blocks().count() >= 3, "several blocks");
        let sensing = Sensing::new(0.036, RLevel::DEFAULT, 1).unwrap();
        // One pass over the blocks in order, the weights carried along.
        let mut weights = crate::combine::OnlineCombination::new(0.1, crate::data::PRED_LEN);
        let mut want = Vec::new();
        for (_, windows) in g.blocks() {
            let of = |f: &dyn Forecaster| Pipeline::new(f, &sensing).map(&windows, |_, _, f| f.clone());
            want.extend(weights.run(&windows, &of(&KalmanBaseline), &of(&ConstantVelocity)));
        }
        let windows = g.windows();
        let obs: Vec<_> = windows.iter().map(|w| sensing.observe(w)).collect();
        let served = combined_online(Box::new(ConstantVelocity), &g, &sensing, 0.1, 1);
        assert_eq!(served.forecast_batch(&obs), want, "in order");
        // Asked for backwards, the experts' forecasts made 16 windows at a time.
        let fresh = OnlineCombined { chunk: 16, ..combined_online(Box::new(ConstantVelocity), &g, &sensing, 0.1, 1) };
        let backwards: Vec<_> = obs.iter().rev().map(|o| fresh.forecast(o)).collect();
        assert!(backwards.into_iter().rev().eq(want.iter().cloned()), "asked for from the last window back");
        // The state kept: a start per block and one block's forecasts.
        let state = fresh.state.lock().unwrap();
        assert_eq!(state.starts.len(), g.blocks().count() + 1);
        assert!(state.cached.as_ref().unwrap().1.len() <= 70);
        drop(state);
        let mut stranger = windows[0].clone();
        stranger.ped_id = "not in the group".into();
        assert_eq!(fresh.forecast(&sensing.observe(&stranger)).steps.len(), crate::data::PRED_LEN);
    }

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
