//! The terminal app's state and its background jobs, apart from drawing (`ui`) and the
//! terminal (`mod`). Every computation (forecast, source summary, recording) runs on
//! a thread and reports back over a channel; each request carries a number and only
//! the latest request's result is shown ("the latest request wins").

use crate::data::crowd::Crowd;
use crate::data::scenarios::Scenario;
use crate::data::{Behaviour, DataDir, Protocol, Scene, Window};
use crate::filter::RLevel;
use crate::forecast::{Forecast, Forecaster, ModelKind, Observation, Sensing, DEFAULT_NOISE_SEED};
use crate::metrics::{Metrics, MetricsAccumulator};
use crate::model::store::{describe, load_network, ModelScope};
use crate::record::forecast::{windows_text, write_windows, Provenance};
use crate::source::{csv_scenes, Source};
use ratatui::crossterm::event::{Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers, MouseEvent, MouseEventKind};
use ratatui::layout::Rect;
use std::cell::Cell;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::Arc;

/// The R levels that `r` steps through.
pub const R_LEVELS: [f64; 6] = [0.0, 2.0, 5.0, 10.0, 15.0, 20.0];
/// Level of the simulated noise of ETH/UCY and scenario windows under R level `auto`
/// (the estimate then sets only what the filter is told), as `pedcast eval` does.
pub const AUTO_SIM_PERCENT: f64 = 5.0;
/// The models that `m` steps through.
pub const MODELS: [ModelKind; 4] = [ModelKind::Ensemble, ModelKind::Dropout, ModelKind::Kf, ModelKind::Cv];

/// One entry of the sources list.
#[derive(Clone, Debug, PartialEq)]
pub struct SourceEntry {
    pub name: String,
    pub id: Source,
    /// Why it cannot be opened, with the command that fixes it.
    pub missing: Option<String>,
}

impl SourceEntry {
    /// The group it is listed under (`ETH/UCY`, `VRU`, ...).
    pub fn group(&self) -> &'static str {
        self.id.group()
    }
}

/// The windows of the open source.
pub struct Loaded {
    pub entry: SourceEntry,
    pub windows: Vec<Window>,
    pub q: f64,
    /// Whose trained models serve it.
    pub scope: ModelScope,
    /// The sensor noise and q estimated from the observed samples (for R level
    /// `auto`; simulated sources measured at 5 %), computed in the background the
    /// first time `auto` is used on the source.
    pub estimate: Option<crate::filter::NoiseEstimate>,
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

/// The forecast on screen.
pub struct Current {
    pub index: usize,
    pub obs: Observation,
    pub forecast: Forecast,
    pub metrics: Metrics,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pane {
    Sources,
    Windows,
    Canvas,
}

/// A background job's progress.
#[derive(Clone, Debug, PartialEq)]
pub struct Progress {
    pub what: String,
    pub done: usize,
    pub total: usize,
}

/// Messages from jobs.
pub enum JobMsg {
    Loaded {
        req: u64,
        result: Result<Box<Loaded>, String>,
        external: Option<f64>,
    },
    Forecast {
        req: u64,
        index: usize,
        obs: Box<Observation>,
        forecast: Forecast,
    },
    Progress {
        req: u64,
        done: usize,
        total: usize,
    },
    Summary {
        req: u64,
        rows: Vec<(String, Metrics)>,
        per_window: Vec<(usize, WinMetrics)>,
    },
    Recorded {
        req: u64,
        path: PathBuf,
        done: usize,
        total: usize,
    },
    Failed {
        req: u64,
        msg: String,
    },
    /// The sensor-noise estimate of the source of load request `req` (R level auto).
    Estimated {
        req: u64,
        result: Result<crate::filter::NoiseEstimate, String>,
    },
}

/// Text being typed: a filter or an R level.
#[derive(Clone, Debug, PartialEq)]
pub enum Input {
    Filter(String),
    RLevel(String),
}

/// Screen areas of the last frame, for the mouse.
#[derive(Clone, Copy, Debug, Default)]
pub struct Areas {
    pub sources: Rect,
    pub windows: Rect,
    pub canvas: Rect,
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
    /// The R level the filter is told (the estimate's when `r_auto`).
    pub r_level: RLevel,
    /// R level `auto`: estimated from the open source's observed samples.
    pub r_auto: bool,
    pub input: Option<Input>,
    pub show: [bool; 4],
    /// Draw the other pedestrians present at the window's last observed frame.
    pub show_crowd: bool,
    /// The Rerun viewer that recordings (`w`, `W`) also stream to.
    pub connect: Option<String>,
    pub zoom: f64,
    /// Pan in fractions of the view's span.
    pub pan: (f64, f64),
    pub current: Option<Current>,
    pub window_metrics: HashMap<usize, WinMetrics>,
    pub summary: Option<Vec<(String, Metrics)>>,
    pub show_summary: bool,
    pub progress: Option<Progress>,
    pub status: String,
    pub help: bool,
    pub quit: bool,
    pub areas: Cell<Areas>,
    forecast_req: u64,
    load_req: u64,
    job_req: u64,
    /// Jobs started and not yet reported (for tests that wait).
    pending: usize,
    cancel: Arc<AtomicBool>,
    tx: Sender<JobMsg>,
    rx: Receiver<JobMsg>,
    /// Loaded forecasters by model name, with their labels.
    forecasters: HashMap<String, (Arc<dyn Forecaster>, String)>,
    external_q: Option<f64>,
}

/// The sources, with missing ones marked.
pub fn list_sources(dir: &DataDir, csv: Option<&std::path::Path>) -> Vec<SourceEntry> {
    let mut out = Vec::new();
    let fetch = "missing: run scripts/fetch-data.sh".to_string();
    let entry = |name: &str, id, present: bool| SourceEntry {
        name: name.into(),
        id,
        missing: (!present).then(|| fetch.clone()),
    };
    for s in Scene::ALL {
        out.push(entry(s.name(), Source::Split { scene: s, protocol: Protocol::Loo }, dir.has_eth_ucy()));
    }
    let whole = dir.eth_ucy().join("all_data").is_dir();
    for s in Scene::ALL {
        out.push(entry(s.name(), Source::Recording(s), whole));
    }
    for b in Behaviour::ALL {
        out.push(entry(b.name(), Source::Vru(b), dir.has_vru()));
    }
    for s in Scenario::ALL {
        out.push(entry(s.name(), Source::Scenario(s), true));
    }
    if let Some(csv) = csv {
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
    out
}

fn window_metrics(f: &Forecast, w: &Window) -> (Metrics, WinMetrics) {
    let m = crate::metrics::window_metrics(f, w.future());
    let wm = WinMetrics { ade: m.ade, fde: m.fde, coverage: m.picp_total };
    (m, wm)
}

impl App {
    pub fn new(dir: DataDir, csv: Option<&std::path::Path>) -> Self {
        let (tx, rx) = channel();
        let sources = list_sources(&dir, csv);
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
            r_level: RLevel::from_percent(5.0).expect("5 % is valid"),
            r_auto: false,
            input: None,
            show: [true; 4],
            show_crowd: true,
            connect: None,
            zoom: 1.0,
            pan: (0.0, 0.0),
            current: None,
            window_metrics: HashMap::new(),
            summary: None,
            show_summary: false,
            progress: None,
            status: "Enter opens a source, ? shows every key".into(),
            help: false,
            quit: false,
            areas: Cell::new(Areas::default()),
            forecast_req: 0,
            load_req: 0,
            job_req: 0,
            pending: 0,
            cancel: Arc::new(AtomicBool::new(false)),
            tx,
            rx,
            forecasters: HashMap::new(),
            external_q: None,
        }
    }

    /// The window under the cursor (index into the source's windows).
    pub fn selected_window(&self) -> Option<usize> {
        self.visible.get(self.win_sel).copied()
    }

    /// Opens the selected source; a missing one only gets a status line.
    /// Opens the selected source in the background (reading univ and fitting its q
    /// takes a noticeable moment); a missing one only gets a status line.
    pub fn open_source(&mut self) {
        let entry = self.sources[self.source_sel].clone();
        if let Some(why) = &entry.missing {
            self.status = format!("{} {}: {why}", entry.group(), entry.name);
            return;
        }
        self.status = format!("loading {} {}...", entry.group(), entry.name);
        self.load_req += 1;
        self.pending += 1;
        let (req, tx, dir, cached) = (self.load_req, self.tx.clone(), self.dir.clone(), self.external_q);
        std::thread::spawn(move || {
            let mut external = cached;
            let result = entry.id.load(&dir).and_then(|l| {
                let q = entry.id.q(&dir, &mut external)?;
                let crowd = Crowd::from_windows(&l.windows);
                Ok(Loaded { entry, windows: l.windows, q, scope: l.scope, estimate: None, crowd })
            });
            let _ = tx.send(JobMsg::Loaded { req, result: result.map(Box::new).map_err(|e| e.to_string()), external });
        });
    }

    fn on_loaded(&mut self, loaded: Loaded) {
        self.status = format!("{} {}: {} windows", loaded.entry.group(), loaded.entry.name, loaded.windows.len());
        self.loaded = Some(loaded);
        self.filter.clear();
        self.apply_filter();
        self.window_metrics.clear();
        self.summary = None;
        self.current = None;
        self.focus = Pane::Windows;
        if self.r_auto {
            self.request_estimate();
        }
        self.request_forecast();
    }

    /// Estimates the open source's sensor noise in the background (R level auto); the
    /// forecasts wait for it.
    fn request_estimate(&mut self) {
        let Some(l) = self.loaded.as_ref().filter(|l| l.estimate.is_none()) else { return };
        self.status = format!("R level auto: estimating the sensor noise of {} {}...", l.entry.group(), l.entry.name);
        self.pending += 1;
        let (req, tx, windows, q) = (self.load_req, self.tx.clone(), l.windows.clone(), l.q);
        std::thread::spawn(move || {
            let result = RLevel::from_percent(AUTO_SIM_PERCENT)
                .and_then(|sim| Sensing::new(q, sim, DEFAULT_NOISE_SEED))
                .and_then(|probe| crate::forecast::estimate_noise(&windows, &probe))
                .map_err(|e| e.to_string());
            let _ = tx.send(JobMsg::Estimated { req, result });
        });
    }

    /// The status line of R level auto, once estimated.
    fn auto_status(e: &crate::filter::NoiseEstimate) -> String {
        format!("R level auto: {e}")
    }

    pub fn apply_filter(&mut self) {
        let Some(l) = &self.loaded else { return };
        let f = self.filter.trim().to_lowercase();
        self.visible = (0..l.windows.len())
            .filter(|&i| f.is_empty() || l.windows[i].ped_id.to_lowercase().contains(&f) || i.to_string() == f)
            .collect();
        self.win_sel = 0;
    }

    fn model_key(&self, model: ModelKind) -> Option<String> {
        let l = self.loaded.as_ref()?;
        Some(match model.net() {
            None => model.to_string(),
            Some(kind) => l.scope.model_name(kind),
        })
    }

    /// The forecaster of the current model for the open source (loaded once).
    fn forecaster(&mut self) -> Result<Arc<dyn Forecaster>, String> {
        self.forecaster_of(self.model)
    }

    /// The forecaster of `model` for the open source (loaded once).
    fn forecaster_of(&mut self, model: ModelKind) -> Result<Arc<dyn Forecaster>, String> {
        let key = self.model_key(model).ok_or("open a source first")?;
        if let Some((f, _)) = self.forecasters.get(&key) {
            return Ok(f.clone());
        }
        let (f, label): (Arc<dyn Forecaster>, String) = match model.baseline() {
            Some(b) => (Arc::from(b), key.clone()),
            None => {
                let (scope, kind) = (self.loaded.as_ref().ok_or("open a source first")?.scope, model.net());
                let kind = kind.expect("a model that is not a baseline is a network");
                let (f, _, origin) = load_network(&self.models_dir, scope, kind).map_err(|e| e.to_string())?;
                let label = describe(&key, &f, &origin);
                (Arc::new(f), label)
            }
        };
        self.forecasters.insert(key, (f.clone(), label));
        Ok(f)
    }

    /// Serves `name` (e.g. `all-ensemble`) with this forecaster instead of loading the
    /// model of that name (tests use a fixed forecaster, so that retraining the shipped
    /// models does not change a UI snapshot).
    pub fn set_forecaster(&mut self, name: &str, f: Arc<dyn Forecaster>, label: &str) {
        self.forecasters.insert(name.to_string(), (f, label.to_string()));
    }

    /// The current model with its name and size once loaded: `loo-eth-ensemble (M = 3, shipped)`.
    pub fn model_label(&self) -> String {
        match self.model_key(self.model).and_then(|k| self.forecasters.get(&k)) {
            Some((_, label)) => label.clone(),
            None => self.model.to_string(),
        }
    }

    fn sensing(&self) -> Option<Sensing> {
        let l = self.loaded.as_ref()?;
        if self.r_auto {
            let e = l.estimate?;
            let sim = RLevel::from_percent(AUTO_SIM_PERCENT).ok()?;
            return Sensing::new(e.q, e.r_level(), DEFAULT_NOISE_SEED).ok().map(|s| s.with_sim_level(sim));
        }
        Sensing::new(l.q, self.r_level, DEFAULT_NOISE_SEED).ok()
    }

    /// The R level as shown: `5 %`, or `auto 1.19 %` with the estimate.
    pub fn r_level_label(&self) -> String {
        if !self.r_auto {
            return format!("{} %", self.r_level.percent());
        }
        match self.loaded.as_ref().and_then(|l| l.estimate) {
            Some(e) => format!("auto {:.2} %", e.r_level().percent()),
            None => "auto".into(),
        }
    }

    /// Forecasts the selected window in the background.
    pub fn request_forecast(&mut self) {
        let Some(index) = self.selected_window() else {
            self.current = None;
            return;
        };
        let f = match self.forecaster() {
            Ok(f) => f,
            Err(e) => {
                self.status = format!("error: {e}");
                self.current = None;
                return;
            }
        };
        let (Some(l), Some(sensing)) = (&self.loaded, self.sensing()) else { return };
        self.forecast_req += 1;
        let req = self.forecast_req;
        let w = l.windows[index].clone();
        let tx = self.tx.clone();
        self.pending += 1;
        std::thread::spawn(move || {
            let obs = sensing.observe(&w);
            let forecast = f.forecast(&obs);
            let _ = tx.send(JobMsg::Forecast { req, index, obs: Box::new(obs), forecast });
        });
    }

    /// Metrics of the whole source for the current model, kf and cv, in the background.
    pub fn request_summary(&mut self) {
        let (Some(l), Some(sensing)) = (&self.loaded, self.sensing()) else {
            self.status = "open a source first".into();
            return;
        };
        let windows = l.windows.clone();
        let mut models: Vec<(String, Arc<dyn Forecaster>)> = Vec::new();
        let current = self.model;
        for m in std::iter::once(current).chain([ModelKind::Kf, ModelKind::Cv].into_iter().filter(|m| *m != current)) {
            match self.forecaster_of(m) {
                Ok(f) => models.push((m.to_string(), f)),
                Err(e) => self.status = format!("error: {e}"),
            }
        }
        let req = self.start_job("summary", windows.len() * models.len());
        let (tx, cancel) = (self.tx.clone(), self.cancel.clone());
        std::thread::spawn(move || {
            let mut rows = Vec::new();
            let mut per_window = Vec::new();
            let total = windows.len() * models.len();
            let mut done = 0;
            for (mi, (name, f)) in models.iter().enumerate() {
                let mut acc = MetricsAccumulator::new();
                for (ci, chunk) in windows.chunks(64).enumerate() {
                    if cancel.load(Ordering::SeqCst) {
                        let _ = tx.send(JobMsg::Failed { req, msg: "summary cancelled".into() });
                        return;
                    }
                    let obs: Vec<Observation> = chunk.iter().map(|w| sensing.observe(w)).collect();
                    for (j, (fc, w)) in f.forecast_batch(&obs).iter().zip(chunk).enumerate() {
                        acc.add(fc, w.future());
                        if mi == 0 {
                            per_window.push((ci * 64 + j, window_metrics(fc, w).1));
                        }
                    }
                    done += chunk.len();
                    let _ = tx.send(JobMsg::Progress { req, done, total });
                }
                rows.push((name.clone(), acc.finish()));
            }
            let _ = tx.send(JobMsg::Summary { req, rows, per_window });
        });
    }

    fn start_job(&mut self, what: &str, total: usize) -> u64 {
        // The latest request wins: a running job is told to stop.
        self.cancel.store(true, Ordering::SeqCst);
        self.cancel = Arc::new(AtomicBool::new(false));
        self.job_req += 1;
        self.pending += 1;
        self.progress = Some(Progress { what: what.into(), done: 0, total });
        self.job_req
    }

    /// Cancels the running background job.
    pub fn cancel_job(&mut self) {
        if self.progress.is_some() {
            self.cancel.store(true, Ordering::SeqCst);
            self.status = "cancelling...".into();
        }
    }

    fn recording_name(&self, index: Option<usize>) -> Option<PathBuf> {
        let l = self.loaded.as_ref()?;
        let r = if self.r_auto { "auto".to_string() } else { self.r_level.percent().to_string() };
        let name = match l.entry.id {
            Source::Recording(_) => format!("{}-whole", l.entry.name),
            _ => l.entry.name.clone(),
        };
        let stem = match index {
            Some(i) => format!("{name}-{}-r{r}-w{i}", self.model),
            None => format!("{name}-{}-r{r}", self.model),
        };
        Some(self.recordings_dir.join(format!("{stem}.rrd")))
    }

    /// Records the current window (`whole == false`) or the whole source, in the background.
    pub fn request_record(&mut self, whole: bool) {
        let index = if whole { None } else { self.selected_window() };
        if !whole && index.is_none() {
            self.status = "select a window first".into();
            return;
        }
        let f = match self.forecaster() {
            Ok(f) => f,
            Err(e) => {
                self.status = format!("error: {e}");
                return;
            }
        };
        let (Some(l), Some(sensing), Some(path)) = (&self.loaded, self.sensing(), self.recording_name(index)) else {
            return;
        };
        let windows: Vec<Window> = match index {
            Some(i) => vec![l.windows[i].clone()],
            None => l.windows.clone(),
        };
        let all = l.windows.clone();
        let connect = self.connect.clone();
        let provenance = Provenance {
            model: f.name().to_string(),
            model_detail: self.model_label(),
            r_level_percent: sensing.r_level.percent(),
            seed: DEFAULT_NOISE_SEED,
            scene: l.entry.name.clone(),
            source: l.entry.group().to_string(),
            windows: windows.len(),
        };
        let req = self.start_job("recording", windows.len());
        let (tx, cancel) = (self.tx.clone(), self.cancel.clone());
        std::thread::spawn(move || {
            let total = windows.len();
            let crowd = Crowd::from_windows(&all);
            let result = write_windows(
                &path,
                connect.as_deref(),
                &provenance,
                &windows,
                &crowd,
                f.as_ref(),
                &sensing,
                &cancel,
                |done| {
                    let _ = tx.send(JobMsg::Progress { req, done, total });
                },
            );
            let _ = tx.send(match result {
                Ok(done) => JobMsg::Recorded { req, path, done, total },
                Err(e) => JobMsg::Failed { req, msg: e.to_string() },
            });
        });
    }

    /// Applies one job message; stale results are dropped.
    pub fn on_job(&mut self, msg: JobMsg) {
        match msg {
            JobMsg::Loaded { req, result, external } => {
                self.pending = self.pending.saturating_sub(1);
                if external.is_some() {
                    self.external_q = external;
                }
                if req != self.load_req {
                    return;
                }
                match result {
                    Ok(l) => self.on_loaded(*l),
                    Err(e) => self.status = format!("error: {e}"),
                }
            }
            JobMsg::Estimated { req, result } => {
                self.pending = self.pending.saturating_sub(1);
                if req != self.load_req {
                    return;
                }
                match result {
                    Ok(e) => {
                        if let Some(l) = self.loaded.as_mut() {
                            l.estimate = Some(e);
                        }
                        if self.r_auto {
                            self.status = Self::auto_status(&e);
                            self.window_metrics.clear();
                            self.summary = None;
                            self.request_forecast();
                        }
                    }
                    Err(e) => self.status = format!("R level auto: {e}"),
                }
            }
            JobMsg::Forecast { req, index, obs, forecast } => {
                self.pending = self.pending.saturating_sub(1);
                let Some(l) = &self.loaded else { return };
                if req != self.forecast_req || index >= l.windows.len() {
                    return;
                }
                let (metrics, wm) = window_metrics(&forecast, &l.windows[index]);
                self.window_metrics.insert(index, wm);
                self.current = Some(Current { index, obs: *obs, forecast, metrics });
            }
            JobMsg::Progress { req, done, total } => {
                if req == self.job_req {
                    if let Some(p) = &mut self.progress {
                        p.done = done;
                        p.total = total;
                    }
                }
            }
            JobMsg::Summary { req, rows, per_window } => {
                self.pending = self.pending.saturating_sub(1);
                if req == self.job_req {
                    self.progress = None;
                    self.window_metrics.extend(per_window);
                    self.summary = Some(rows);
                    self.show_summary = true;
                    self.status = "summary done".into();
                }
            }
            JobMsg::Recorded { req, path, done, total } => {
                self.pending = self.pending.saturating_sub(1);
                if req == self.job_req {
                    self.progress = None;
                }
                self.status = if done == total {
                    format!("wrote {} ({})", path.display(), windows_text(total))
                } else {
                    format!("stopped: wrote {} with {done} of {total} windows", path.display())
                };
            }
            JobMsg::Failed { req, msg } => {
                self.pending = self.pending.saturating_sub(1);
                if req == self.job_req {
                    self.progress = None;
                    self.status = msg;
                }
            }
        }
    }

    /// Applies every job message that has arrived.
    pub fn drain_jobs(&mut self) {
        while let Ok(m) = self.rx.try_recv() {
            self.on_job(m);
        }
    }

    /// Waits (for tests) until every started job has reported, or `timeout` passes.
    pub fn wait_jobs(&mut self, timeout: std::time::Duration) {
        let end = std::time::Instant::now() + timeout;
        while self.pending > 0 {
            let left = end.saturating_duration_since(std::time::Instant::now());
            match self.rx.recv_timeout(left) {
                Ok(m) => self.on_job(m),
                Err(_) => break,
            }
        }
    }

    fn set_model(&mut self, m: ModelKind) {
        self.model = m;
        self.window_metrics.clear();
        self.summary = None;
        self.request_forecast();
    }

    fn set_r_level(&mut self, r: Option<RLevel>) {
        self.r_auto = r.is_none();
        if let Some(r) = r {
            self.r_level = r;
        }
        self.window_metrics.clear();
        self.summary = None;
        self.status = match (self.r_auto, self.loaded.as_ref().and_then(|l| l.estimate)) {
            (true, Some(e)) => Self::auto_status(&e),
            (true, None) => "R level auto: open a source to estimate it".into(),
            (false, _) => format!("R level {}", self.r_level_label()),
        };
        if self.r_auto {
            self.request_estimate();
        }
        self.request_forecast();
    }

    fn move_sel(&mut self, delta: isize) {
        match self.focus {
            Pane::Sources => {
                let n = self.sources.len() as isize;
                self.source_sel = (self.source_sel as isize + delta).clamp(0, n - 1) as usize;
            }
            Pane::Windows => {
                if self.visible.is_empty() {
                    return;
                }
                let n = self.visible.len() as isize;
                let new = (self.win_sel as isize + delta).clamp(0, n - 1) as usize;
                if new != self.win_sel {
                    self.win_sel = new;
                    self.request_forecast();
                }
            }
            Pane::Canvas => self.pan.1 += 0.1 * delta as f64,
        }
    }

    pub fn on_event(&mut self, ev: Event) {
        match ev {
            Event::Key(k) if k.kind == KeyEventKind::Press => self.on_key(k),
            Event::Mouse(m) => self.on_mouse(m),
            _ => {}
        }
    }

    pub fn on_key(&mut self, k: KeyEvent) {
        if k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL) {
            self.quit = true;
            return;
        }
        if let Some(input) = self.input.clone() {
            self.on_input_key(input, k);
            return;
        }
        if self.help {
            self.help = false;
            return;
        }
        match k.code {
            KeyCode::Char('q') => self.quit = true,
            KeyCode::Char('?') => self.help = true,
            KeyCode::Tab => {
                self.focus = match self.focus {
                    Pane::Sources => Pane::Windows,
                    Pane::Windows => Pane::Canvas,
                    Pane::Canvas => Pane::Sources,
                }
            }
            KeyCode::BackTab => {
                self.focus = match self.focus {
                    Pane::Sources => Pane::Canvas,
                    Pane::Windows => Pane::Sources,
                    Pane::Canvas => Pane::Windows,
                }
            }
            KeyCode::Esc => {
                if self.show_summary {
                    self.show_summary = false;
                } else if !self.filter.is_empty() {
                    self.filter.clear();
                    self.apply_filter();
                    self.request_forecast();
                } else {
                    self.focus = match self.focus {
                        Pane::Canvas => Pane::Windows,
                        _ => Pane::Sources,
                    };
                }
            }
            KeyCode::Up | KeyCode::Char('k') => self.move_sel(-1),
            KeyCode::Down | KeyCode::Char('j') => self.move_sel(1),
            KeyCode::PageUp => self.move_sel(-10),
            KeyCode::PageDown => self.move_sel(10),
            KeyCode::Home => self.move_sel(-1_000_000),
            KeyCode::End => self.move_sel(1_000_000),
            KeyCode::Left if self.focus == Pane::Canvas => self.pan.0 -= 0.1,
            KeyCode::Right if self.focus == Pane::Canvas => self.pan.0 += 0.1,
            KeyCode::Enter => match self.focus {
                Pane::Sources => self.open_source(),
                Pane::Windows => {
                    self.focus = Pane::Canvas;
                    self.request_forecast();
                }
                Pane::Canvas => {}
            },
            KeyCode::Char('m') => {
                let i = MODELS.iter().position(|m| *m == self.model).unwrap_or(0);
                self.set_model(MODELS[(i + 1) % MODELS.len()]);
            }
            KeyCode::Char('r') => {
                // 0, 2, 5, 10, 15, 20 %, then auto, then round again.
                let i = R_LEVELS.iter().position(|r| (*r - self.r_level.percent()).abs() < 1e-9);
                match i {
                    _ if self.r_auto => self.set_r_level(Some(RLevel::from_percent(R_LEVELS[0]).expect("valid"))),
                    Some(i) if i + 1 == R_LEVELS.len() => self.set_r_level(None),
                    _ => {
                        let next = R_LEVELS[i.map_or(0, |i| i + 1)];
                        self.set_r_level(Some(RLevel::from_percent(next).expect("listed levels are valid")));
                    }
                }
            }
            KeyCode::Char('R') => self.input = Some(Input::RLevel(String::new())),
            KeyCode::Char('/') => self.input = Some(Input::Filter(self.filter.clone())),
            KeyCode::Char(c @ '1'..='4') => {
                let i = c as usize - '1' as usize;
                self.show[i] = !self.show[i];
            }
            KeyCode::Char('o') => self.show_crowd = !self.show_crowd,
            KeyCode::Char('+') | KeyCode::Char('=') => self.zoom = (self.zoom * 1.25).min(50.0),
            KeyCode::Char('-') => self.zoom = (self.zoom / 1.25).max(0.1),
            KeyCode::Char('0') => {
                self.zoom = 1.0;
                self.pan = (0.0, 0.0);
            }
            KeyCode::Char('s') => self.request_summary(),
            KeyCode::Char('S') => self.show_summary = !self.show_summary && self.summary.is_some(),
            KeyCode::Char('c') => self.cancel_job(),
            KeyCode::Char('w') => self.request_record(false),
            KeyCode::Char('W') => self.request_record(true),
            _ => {}
        }
    }

    fn on_input_key(&mut self, input: Input, k: KeyEvent) {
        let (mut text, is_filter) = match input {
            Input::Filter(t) => (t, true),
            Input::RLevel(t) => (t, false),
        };
        match k.code {
            KeyCode::Esc => {
                self.input = None;
                return;
            }
            KeyCode::Enter => {
                self.input = None;
                if is_filter {
                    self.filter = text;
                    self.apply_filter();
                    self.request_forecast();
                } else {
                    match text.parse::<crate::filter::RLevelChoice>() {
                        Ok(crate::filter::RLevelChoice::Fixed(r)) => self.set_r_level(Some(r)),
                        Ok(crate::filter::RLevelChoice::Auto) => self.set_r_level(None),
                        Err(e) => self.status = e.to_string(),
                    }
                }
                return;
            }
            KeyCode::Backspace => {
                text.pop();
            }
            KeyCode::Char(c) => text.push(c),
            _ => {}
        }
        self.input = Some(if is_filter { Input::Filter(text) } else { Input::RLevel(text) });
    }

    fn on_mouse(&mut self, m: MouseEvent) {
        let a = self.areas.get();
        let inside = |r: Rect| m.column >= r.x && m.column < r.x + r.width && m.row >= r.y && m.row < r.y + r.height;
        match m.kind {
            MouseEventKind::Down(_) => {
                if inside(a.sources) {
                    self.focus = Pane::Sources;
                    let row = m.row.saturating_sub(a.sources.y + 1) as usize;
                    let first = list_offset(self.source_sel, a.sources.height.saturating_sub(2) as usize);
                    if first + row < self.sources.len() {
                        self.source_sel = first + row;
                        self.open_source();
                    }
                } else if inside(a.windows) {
                    self.focus = Pane::Windows;
                    // One border line and one header line.
                    let row = m.row.saturating_sub(a.windows.y + 2) as usize;
                    let first = list_offset(self.win_sel, a.windows.height.saturating_sub(3) as usize);
                    if first + row < self.visible.len() && first + row != self.win_sel {
                        self.win_sel = first + row;
                        self.request_forecast();
                    }
                } else if inside(a.canvas) {
                    self.focus = Pane::Canvas;
                }
            }
            MouseEventKind::ScrollUp | MouseEventKind::ScrollDown => {
                let up = matches!(m.kind, MouseEventKind::ScrollUp);
                if inside(a.canvas) {
                    self.zoom = if up { (self.zoom * 1.25).min(50.0) } else { (self.zoom / 1.25).max(0.1) };
                } else if inside(a.sources) || inside(a.windows) {
                    self.focus = if inside(a.sources) { Pane::Sources } else { Pane::Windows };
                    self.move_sel(if up { -1 } else { 1 });
                }
            }
            _ => {}
        }
    }
}

/// First visible row of a list of `rows` rows that shows `sel`.
pub fn list_offset(sel: usize, rows: usize) -> usize {
    if rows == 0 {
        return sel;
    }
    sel.saturating_sub(rows - 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ratatui::crossterm::event::KeyEvent;

    fn key(c: KeyCode) -> KeyEvent {
        KeyEvent::new(c, KeyModifiers::NONE)
    }

    fn app_on_scenarios() -> (tempfile::TempDir, App) {
        let tmp = tempfile::tempdir().unwrap();
        let mut app = App::new(DataDir::new(tmp.path()), None);
        app.model = ModelKind::Kf;
        (tmp, app)
    }

    #[test]
    fn missing_sources_are_listed_and_skipped() {
        let (_t, app) = app_on_scenarios();
        assert!(app.sources.iter().filter(|s| s.group() != "scenario").all(|s| s.missing.is_some()));
        // The cursor starts on the first source that exists.
        assert_eq!(app.sources[app.source_sel].group(), "scenario");
    }

    #[test]
    fn selection_toggles_and_inputs() {
        let (_t, mut app) = app_on_scenarios();
        app.on_key(key(KeyCode::Enter));
        assert!(app.status.starts_with("loading"), "{}", app.status);
        app.wait_jobs(std::time::Duration::from_secs(10));
        assert_eq!(app.focus, Pane::Windows);
        assert_eq!(app.visible.len(), 66);
        app.on_key(key(KeyCode::Down));
        app.on_key(key(KeyCode::Char('j')));
        assert_eq!(app.win_sel, 2);
        app.on_key(key(KeyCode::Up));
        assert_eq!(app.selected_window(), Some(1));
        app.on_key(key(KeyCode::End));
        assert_eq!(app.win_sel, 65);
        app.on_key(key(KeyCode::Char('2')));
        assert_eq!(app.show, [true, false, true, true]);
        app.on_key(key(KeyCode::Char('r')));
        assert_eq!(app.r_level.percent(), 10.0);
        app.on_key(key(KeyCode::Char('R')));
        for c in "7.5".chars() {
            app.on_key(key(KeyCode::Char(c)));
        }
        app.on_key(key(KeyCode::Enter));
        assert_eq!(app.r_level.percent(), 7.5);
        app.on_key(key(KeyCode::Char('R')));
        for c in "99".chars() {
            app.on_key(key(KeyCode::Char(c)));
        }
        app.on_key(key(KeyCode::Enter));
        assert_eq!(app.r_level.percent(), 7.5);
        assert!(app.status.contains("0 to 20"), "{}", app.status);
        // R level auto: the estimate of the open source (simulated at 5 %).
        app.on_key(key(KeyCode::Char('R')));
        for c in "auto".chars() {
            app.on_key(key(KeyCode::Char(c)));
        }
        app.on_key(key(KeyCode::Enter));
        app.wait_jobs(std::time::Duration::from_secs(30));
        assert!(app.r_auto && app.status.contains("estimated"), "{}", app.status);
        let est = app.loaded.as_ref().unwrap().estimate.unwrap().r_level().percent();
        assert!((est / 5.0 - 1.0).abs() < 0.25, "estimated {est} % of simulated 5 %");
        assert!(app.r_level_label().starts_with("auto "), "{}", app.r_level_label());
        app.on_key(key(KeyCode::Char('r')));
        assert!(!app.r_auto && app.r_level.percent() == 0.0);
        // Filter by pedestrian id.
        app.on_key(key(KeyCode::Char('/')));
        app.on_key(key(KeyCode::Char('3')));
        app.on_key(key(KeyCode::Enter));
        assert!(!app.visible.is_empty() && app.visible.len() < 66);
        let l = app.loaded.as_ref().unwrap();
        assert!(app.visible.iter().all(|&i| l.windows[i].ped_id.contains('3') || i == 3));
        app.on_key(key(KeyCode::Esc));
        assert_eq!(app.visible.len(), 66);
        app.on_key(key(KeyCode::Char('m')));
        assert_eq!(app.model, ModelKind::Cv);
        app.on_key(key(KeyCode::Char('q')));
        assert!(app.quit);
    }

    #[test]
    fn only_the_latest_forecast_is_shown() {
        let (_t, mut app) = app_on_scenarios();
        app.on_key(key(KeyCode::Enter));
        app.wait_jobs(std::time::Duration::from_secs(10));
        let sensing = app.sensing().unwrap();
        let l = app.loaded.as_ref().unwrap();
        let (w0, w5) = (l.windows[0].clone(), l.windows[5].clone());
        let f5 = crate::forecast::KalmanBaseline.forecast(&sensing.observe(&w5));
        let f0 = crate::forecast::KalmanBaseline.forecast(&sensing.observe(&w0));
        // Request 2 (window 5) is the latest; request 1's result (window 0) arrives after it.
        app.forecast_req = 2;
        app.on_job(JobMsg::Forecast { req: 2, index: 5, obs: Box::new(sensing.observe(&w5)), forecast: f5.clone() });
        app.on_job(JobMsg::Forecast { req: 1, index: 0, obs: Box::new(sensing.observe(&w0)), forecast: f0 });
        assert_eq!(app.current.as_ref().unwrap().index, 5);
        assert_eq!(app.current.as_ref().unwrap().forecast, f5);
        // A source that finished loading after another was asked for is dropped.
        app.load_req = 7;
        app.on_job(JobMsg::Loaded { req: 6, result: Err("stale".into()), external: None });
        assert!(!app.status.contains("stale"));
        // A stale summary is dropped too.
        app.job_req = 3;
        app.on_job(JobMsg::Summary { req: 2, rows: vec![], per_window: vec![] });
        assert!(app.summary.is_none());
    }
}
