//! The terminal app's state: what is open, selected and shown, and the background jobs
//! that fill it in. [`super::update`] changes it (key -> action -> effect),
//! [`super::jobs`] runs the work, [`super::ui`] draws it without changing it.

use crate::data::crowd::Crowd;
use crate::data::scenarios::Scenario;
use crate::data::{Behaviour, DataDir, Protocol, Scene, Window};
use crate::filter::{NoiseEstimate, RLevel, RLevelChoice};
use crate::forecast::{Forecast, Forecaster, ModelKind, Observation, Region, Sensing};
use crate::imported::ForecastsFile;
use crate::job::Slot;
use crate::metrics::Metrics;
use crate::request::{ForecastRequest, Group};
use crate::source::{csv_scenes, Source, UserTracks};
use ratatui::layout::Rect;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

/// The R levels that `r` steps through.
pub const R_LEVELS: [f64; 6] = [0.0, 2.0, 5.0, 10.0, 15.0, 20.0];
/// One entry of the sources list.
#[derive(Clone, Debug, PartialEq)]
pub struct SourceEntry {
    pub name: String,
    pub id: Source,
    /// Why it cannot be opened, with the command that fixes it.
    pub missing: Option<String>,
}

impl SourceEntry {
    /// The group it is listed under: `ETH/UCY test` (a scene's leave-one-out test
    /// split), `ETH/UCY full` (the scene's whole recording), `VRU`, `scenario`, `CSV`.
    pub fn group(&self) -> &'static str {
        self.id.group()
    }
}

/// The windows of the open source.
pub struct Loaded {
    pub entry: SourceEntry,
    /// Its tracks, q and model scope, as the request resolved them.
    pub group: Arc<Group>,
    pub windows: Vec<Window>,
    /// The sensor noise and q estimated from the observed samples (for R level
    /// `auto`; simulated sources measured at 5 %) with the sensing they give,
    /// computed in the background the first time `auto` is used on the source.
    pub estimate: Option<(NoiseEstimate, Sensing)>,
    /// Every pedestrian of the source, drawn around the current window.
    pub crowd: Crowd,
}

/// A window's metrics in the table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WinMetrics {
    pub ade: f64,
    pub fde: f64,
    pub coverage: Option<f64>,
}

impl WinMetrics {
    /// A window's metrics, and the table's part of them.
    /// Scored only where the whole 4.8 s truth is recorded: a track's last windows
    /// (forecast to its end) get none, `-` in the list.
    /// `id` is the window's identity, which seeds a mixture's draws as in eval.
    pub fn of(f: &Forecast, w: &Window, id: u64) -> (Metrics, WinMetrics) {
        let truth = if w.has_full_truth() { w.future() } else { &[] };
        let m = crate::metrics::window_metrics(f, truth, id);
        let wm = WinMetrics { ade: m.ade, fde: m.fde, coverage: m.picp_total };
        (m, wm)
    }
}

/// The forecast on screen.
pub struct Current {
    pub index: usize,
    pub obs: Observation,
    pub forecast: Forecast,
    pub metrics: Metrics,
    /// The modes drawn for a forecast of several modes ([`crate::modes::drawn_modes`]
    /// of its shown components), made once with the forecast, not at every frame;
    /// empty for one mode.
    pub modes: Vec<crate::modes::Component>,
}

impl Current {
    pub fn new(index: usize, obs: Observation, forecast: Forecast, metrics: Metrics) -> Self {
        let modes =
            if forecast.is_multimodal() { crate::modes::drawn_modes(&forecast.shown_components()) } else { Vec::new() };
        Current { index, obs, forecast, metrics, modes }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pane {
    Sources,
    Windows,
    Canvas,
}

/// A background job's progress, as drawn.
#[derive(Clone, Debug, PartialEq)]
pub struct Progress {
    pub what: String,
    pub done: usize,
    pub total: usize,
}

/// The model on screen: one of pedcast's, or a forecasts file by index into
/// [`App::forecasts`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Choice {
    Model(ModelKind),
    Forecasts(usize),
}

/// What the window filter (`/`) keeps: one meaning per form.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum WindowFilter {
    All,
    /// `#90`: the window of that index.
    Index(usize),
    /// `p90`: the windows of the pedestrian with exactly that id.
    Pedestrian(String),
    /// Other text: the windows of the pedestrians whose id contains it.
    IdContains(String),
}

impl WindowFilter {
    /// The prompt's reminder of the forms.
    pub const HINT: &'static str = "#N window N, pID pedestrian ID, text: ids containing it";

    pub fn parse(text: &str) -> Self {
        let t = text.trim().to_lowercase();
        if t.is_empty() {
            return WindowFilter::All;
        }
        if let Some(n) = t.strip_prefix('#').and_then(|n| n.trim().parse().ok()) {
            return WindowFilter::Index(n);
        }
        match t.strip_prefix('p') {
            Some(id) if !id.is_empty() => WindowFilter::Pedestrian(id.to_string()),
            _ => WindowFilter::IdContains(t),
        }
    }

    pub fn keeps(&self, index: usize, ped_id: &str) -> bool {
        match self {
            WindowFilter::All => true,
            WindowFilter::Index(n) => index == *n,
            WindowFilter::Pedestrian(id) => ped_id.to_lowercase() == *id,
            WindowFilter::IdContains(t) => ped_id.to_lowercase().contains(t),
        }
    }
}

/// Text being typed: a filter or an R level.
#[derive(Clone, Debug, PartialEq)]
pub enum Input {
    Filter(String),
    RLevel(String),
}

pub struct App {
    pub dir: DataDir,
    pub models_dir: PathBuf,
    pub recordings_dir: PathBuf,
    pub sources: Vec<SourceEntry>,
    pub source_sel: usize,
    pub loaded: Option<Loaded>,
    /// Indices into `loaded.windows` that pass the filter.
    pub visible: Vec<usize>,
    pub filter: String,
    pub win_sel: usize,
    pub focus: Pane,
    pub model: ModelKind,
    /// Forecasts from other models (`pedcast tui --forecasts FILE`), read at start:
    /// more entries of the `m` cycle, after pedcast's own models.
    pub forecasts: Vec<Arc<ForecastsFile>>,
    /// The forecasts file shown instead of `model`, by index into `forecasts`.
    pub forecasts_sel: Option<usize>,
    /// The R level the filter is told (the estimate's when `r_auto`).
    pub r_level: RLevel,
    /// R level `auto`: estimated from the open source's observed samples.
    pub r_auto: bool,
    pub input: Option<Input>,
    /// The kinds of region drawn.
    pub show: Shown,
    /// Draw the other pedestrians present at the window's last observed frame.
    pub show_crowd: bool,
    /// Draw the regions of all 12 future steps (else 1.2, 2.4, 3.6 and 4.8 s).
    pub all_steps: bool,
    /// What a forecast of several modes is drawn as: its modes, its moments, or both.
    pub paths: Paths,
    /// The Rerun viewer that recordings (`w`, `W`) also stream to.
    pub connect: Option<String>,
    pub zoom: f64,
    /// Pan in fractions of the view's span.
    pub pan: (f64, f64),
    pub current: Option<Current>,
    pub window_metrics: HashMap<usize, WinMetrics>,
    pub summary: Option<Vec<(String, Metrics)>>,
    pub show_summary: bool,
    pub status: String,
    pub help: bool,
    pub quit: bool,
    /// The terminal's size, for the mouse (the event loop keeps it current).
    pub screen: Rect,
    pub(super) jobs: Jobs,
    /// Loaded forecasters by model name, with their labels.
    pub(super) forecasters: HashMap<String, (Arc<dyn Forecaster>, String)>,
}

/// The sources, with missing ones marked.
pub fn list_sources(dir: &DataDir, user: &UserTracks) -> Vec<SourceEntry> {
    let mut out = Vec::new();
    let fetch = "missing: run scripts/fetch-data.sh".to_string();
    let entry = |name: &str, id, present: bool| SourceEntry {
        name: name.into(),
        id,
        missing: (!present).then(|| fetch.clone()),
    };
    for s in Scene::ALL {
        out.push(entry(s.name(), Source::Split { scene: s, protocol: Protocol::Loo }, dir.has_scene(s)));
    }
    let whole = dir.eth_ucy().join("all_data").is_dir();
    for s in Scene::ALL {
        out.push(entry(s.name(), Source::Recording(s), whole));
    }
    for b in Behaviour::ALL {
        out.push(entry(b.name(), Source::Vru(b), dir.has_behaviour(b)));
    }
    for s in Scenario::ALL {
        out.push(entry(s.name(), Source::Scenario(s), true));
    }
    if let Some(csv) = user.csv.as_deref() {
        match csv_scenes(csv) {
            Ok(scenes) => {
                for scene in scenes {
                    out.push(entry(&scene.clone(), Source::Csv { path: csv.to_path_buf(), scene }, true));
                }
            }
            Err(e) => out.push(SourceEntry {
                name: csv.display().to_string(),
                id: Source::Csv { path: csv.to_path_buf(), scene: String::new() },
                missing: Some(e.to_string()),
            }),
        }
    }
    if let Some(path) = &user.mcap {
        // Read now, so that a bag that cannot be read is listed with its error.
        let read = crate::data::bag::read_bag(path, user.topic.as_deref());
        let id = |scene: String| Source::Bag { path: path.clone(), topic: user.topic.clone(), scene };
        out.push(match read {
            Ok(bag) => entry(&bag.scene.clone(), id(bag.scene), true),
            Err(e) => {
                SourceEntry { name: path.display().to_string(), id: id(String::new()), missing: Some(e.to_string()) }
            }
        });
    }
    out
}

impl App {
    pub fn new(dir: DataDir, user: &UserTracks) -> Self {
        let sources = list_sources(&dir, user);
        let source_sel = sources.iter().position(|s| s.missing.is_none()).unwrap_or(0);
        App {
            models_dir: dir.root.join("models"),
            recordings_dir: PathBuf::from("recordings"),
            dir,
            sources,
            source_sel,
            loaded: None,
            visible: Vec::new(),
            filter: String::new(),
            win_sel: 0,
            focus: Pane::Sources,
            model: ModelKind::Ensemble,
            forecasts: Vec::new(),
            forecasts_sel: None,
            r_level: RLevel::DEFAULT,
            r_auto: false,
            input: None,
            show: Shown::ALL,
            show_crowd: true,
            all_steps: false,
            paths: Paths::Both,
            connect: None,
            zoom: 1.0,
            pan: (0.0, 0.0),
            current: None,
            window_metrics: HashMap::new(),
            summary: None,
            show_summary: false,
            status: "Enter opens a source, ? shows every key".into(),
            help: false,
            quit: false,
            screen: Rect::new(0, 0, 100, 30),
            jobs: Jobs::default(),
            forecasters: HashMap::new(),
        }
    }

    /// The window under the cursor (index into the source's windows).
    pub fn selected_window(&self) -> Option<usize> {
        self.visible.get(self.win_sel).copied()
    }

    /// The running job's progress (a summary or a recording).
    pub fn progress(&self) -> Option<Progress> {
        self.jobs.work.progress().map(|(what, done, total)| Progress { what: what.into(), done, total })
    }

    /// The model on screen: one of pedcast's, or a forecasts file.
    pub fn choice(&self) -> Choice {
        match self.forecasts_sel {
            Some(i) if i < self.forecasts.len() => Choice::Forecasts(i),
            _ => Choice::Model(self.model),
        }
    }

    /// The model's short name: `ensemble`, `kf`, or a forecasts file's model.
    pub fn choice_name(&self) -> String {
        match self.choice() {
            Choice::Model(m) => m.to_string(),
            Choice::Forecasts(i) => self.forecasts[i].name.clone(),
        }
    }

    /// The name the forecasters are cached under: the baseline's, the network's model
    /// name for the open source, or the forecasts file's path with the source.
    pub(super) fn model_key(&self, choice: Choice) -> Option<String> {
        let l = self.loaded.as_ref()?;
        Some(match choice {
            Choice::Model(model) => match model.net() {
                None => model.to_string(),
                Some(kind) => l.group.scope.model_name(kind),
            },
            Choice::Forecasts(i) => format!("forecasts {} of {}", self.forecasts[i].path.display(), l.entry.id.scene()),
        })
    }

    /// Serves `name` (e.g. `all-ensemble`) with this forecaster instead of loading the
    /// model of that name (tests use a fixed forecaster, so that retraining the shipped
    /// models does not change a UI snapshot).
    pub fn set_forecaster(&mut self, name: &str, f: Arc<dyn Forecaster>, label: &str) {
        self.forecasters.insert(name.to_string(), (f, label.to_string()));
    }

    /// The current model with its name and size once loaded: `loo-eth-ensemble (M = 3, shipped)`.
    pub fn model_label(&self) -> String {
        match self.model_key(self.choice()).and_then(|k| self.forecasters.get(&k)) {
            Some((_, label)) => label.clone(),
            None => self.choice_name(),
        }
    }

    /// The forecast request of the open source with `choice` at the current R level.
    pub(super) fn request(&self, choice: Choice) -> Option<ForecastRequest> {
        let l = self.loaded.as_ref()?;
        let r_level = if self.r_auto { RLevelChoice::Auto } else { RLevelChoice::Fixed(self.r_level) };
        let (model, imported) = match choice {
            Choice::Model(m) => (m, None),
            Choice::Forecasts(i) => (ModelKind::Kf, Some(Arc::clone(&self.forecasts[i]))),
        };
        let base = ForecastRequest { r_level, ..ForecastRequest::of_source(&l.entry.id, model) };
        Some(match imported {
            Some(file) => ForecastRequest {
                forecasts: Some(file.path.clone()),
                imported: Some(crate::request::Imported(file)),
                ..base
            },
            None => base,
        })
    }

    /// How the open source's windows are measured at the current R level (under
    /// `auto`, once estimated).
    pub fn sensing(&self) -> Option<Sensing> {
        let l = self.loaded.as_ref()?;
        if self.r_auto {
            return l.estimate.map(|(_, s)| s);
        }
        self.request(self.choice())?.sensing(&l.group).ok().map(|(s, _)| s)
    }

    /// The R level as shown: `5 %`, or `auto 1.19 %` with the estimate.
    pub fn r_level_label(&self) -> String {
        if !self.r_auto {
            return format!("{} %", self.r_level.percent());
        }
        match self.loaded.as_ref().and_then(|l| l.estimate) {
            Some((e, _)) => format!("auto {:.2} %", e.r_level().percent()),
            None => "auto".into(),
        }
    }

    /// The status line of R level auto, once estimated.
    pub(super) fn auto_status(e: &NoiseEstimate) -> String {
        format!("R level auto: {e}")
    }

    /// Where `w` (`whole == false`: the window `index`) writes its recording.
    pub(super) fn recording_name(&self, index: Option<usize>) -> Option<PathBuf> {
        let l = self.loaded.as_ref()?;
        let r = if self.r_auto { "auto".to_string() } else { self.r_level.percent().to_string() };
        let name = match l.entry.id {
            Source::Recording(_) => format!("{}-whole", l.entry.name),
            _ => l.entry.name.clone(),
        };
        let model = match self.choice() {
            Choice::Model(m) => m.to_string(),
            Choice::Forecasts(i) => self.forecasts[i]
                .path
                .file_stem()
                .map_or_else(|| "forecasts".into(), |s| s.to_string_lossy().into_owned()),
        };
        let stem = match index {
            Some(i) => format!("{name}-{model}-r{r}-w{i}"),
            None => format!("{name}-{model}-r{r}"),
        };
        Some(self.recordings_dir.join(format!("{stem}.rrd")))
    }
}

/// Rows of a list pane after `chrome` lines of border and header.
pub fn list_rows(area: Rect, chrome: u16) -> usize {
    area.height.saturating_sub(chrome) as usize
}

/// First visible row of a list of `rows` rows that shows `sel` (the view's scrolling
/// and the mouse's hit test both use it).
pub fn list_offset(sel: usize, rows: usize) -> usize {
    if rows == 0 {
        return sel;
    }
    sel.saturating_sub(rows - 1)
}
/// The kinds of region the canvas draws, by kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shown([bool; 4]);

impl Shown {
    /// Every kind.
    pub const ALL: Shown = Shown([true; 4]);

    pub fn contains(self, region: Region) -> bool {
        self.0[region as usize]
    }

    pub fn toggle(&mut self, region: Region) {
        self.0[region as usize] ^= true;
    }
}

/// What a forecast of several modes is drawn as (`p` steps through them).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Paths {
    /// Each mode's path and regions, and the moments' mean and regions.
    Both,
    /// The modes alone.
    Modes,
    /// The moments alone (the mean and the regions of the moment Gaussian).
    Moments,
}

impl Paths {
    pub fn next(self) -> Self {
        match self {
            Paths::Both => Paths::Modes,
            Paths::Modes => Paths::Moments,
            Paths::Moments => Paths::Both,
        }
    }

    pub fn modes(self) -> bool {
        self != Paths::Moments
    }

    pub fn moments(self) -> bool {
        self != Paths::Modes
    }

    pub fn name(self) -> &'static str {
        match self {
            Paths::Both => "modes+moments",
            Paths::Modes => "modes",
            Paths::Moments => "moments",
        }
    }
}

/// What a summary or a recording ends with.
pub enum WorkDone {
    Summary { rows: Vec<(String, Metrics)>, per_window: Vec<(usize, WinMetrics)> },
    Recorded { path: PathBuf, done: usize, total: usize },
    Failed(String),
}

/// A source opened, or why not.
pub type LoadDone = Result<Box<Loaded>, String>;

/// The app's background work, one slot per kind.
#[derive(Default)]
pub struct Jobs {
    /// Opening a source: its windows and q.
    pub load: Slot<LoadDone>,
    /// The open source's sensor-noise estimate (R level auto).
    pub estimate: Slot<Result<(NoiseEstimate, Sensing), String>>,
    /// The selected window's forecast (`None` when cancelled before it began).
    pub forecast: Slot<Option<(usize, Box<Observation>, Forecast)>>,
    /// A summary or a recording (one at a time, with a progress gauge).
    pub work: Slot<WorkDone>,
}

impl Jobs {
    /// Calls `waker` whenever a job of any kind ends.
    pub fn set_waker(&mut self, waker: crate::job::Waker) {
        self.load.set_waker(waker.clone());
        self.estimate.set_waker(waker.clone());
        self.forecast.set_waker(waker.clone());
        self.work.set_waker(waker);
    }

    pub fn busy(&self) -> bool {
        self.load.busy() || self.estimate.busy() || self.forecast.busy() || self.work.busy()
    }
}
