//! The terminal app's effects: its background work, each kind in one [`crate::job::Slot`] of the
//! one job type (`crate::job`), so that the latest request wins (starting one cancels
//! the one before, whose result is never seen). Forecasts go through the one
//! [`Pipeline`]; the windows, the sensing, the models and the provenance come from the
//! open source's [`ForecastRequest`], as in the CLI.

use super::state::{App, Choice, Current, Loaded, Pane, WinMetrics, WorkDone};
use crate::data::crowd::Crowd;
use crate::data::Window;
use crate::error::Check;
use crate::filter::{NoiseEstimate, RLevelChoice};
use crate::forecast::{Forecaster, ModelKind, Pipeline, Sensing};
use crate::metrics::{add_forecast, MetricsAccumulator};
use crate::record::forecast::{windows_text, write_windows};
use crate::request::ForecastRequest;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Background work that an action or a result asks for ([`App::apply`] returns them;
/// [`App::run_effects`] starts them).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Effect {
    /// Open the selected source.
    OpenSource,
    /// Estimate the open source's sensor noise (R level auto).
    Estimate,
    /// Forecast the selected window.
    Forecast,
    /// Summarise the open source.
    Summary,
    /// Record the selected window, or the whole source.
    Record { whole: bool },
    /// Cancel the running summary or recording.
    CancelJob,
}

impl App {
    /// Starts the background work that `effects` ask for, in order.
    pub fn run_effects(&mut self, effects: Vec<Effect>) {
        for e in effects {
            match e {
                Effect::OpenSource => self.open_source(),
                Effect::Estimate => self.request_estimate(),
                Effect::Forecast => self.request_forecast(),
                Effect::Summary => self.request_summary(),
                Effect::Record { whole } => self.request_record(whole),
                Effect::CancelJob => self.cancel_job(),
            }
        }
    }

    /// Opens the selected source in the background (reading univ and fitting its q
    /// takes a noticeable moment); a missing one only gets a status line.
    pub fn open_source(&mut self) {
        let entry = self.sources[self.source_sel].clone();
        if let Some(why) = &entry.missing {
            self.status = format!("{} {}: {why}", entry.group(), entry.name);
            return;
        }
        self.status = format!("loading {} {}...", entry.group(), entry.name);
        let request = ForecastRequest::of_source(&entry.id, self.model);
        let dir = self.dir.clone();
        self.jobs.load.start("load", 1, move |_| {
            let load = || -> Result<Box<Loaded>, crate::error::Error> {
                // One source is one group.
                let group = request.check()?.groups(&dir, false)?.remove(0);
                let windows = group.windows();
                let crowd = Crowd::from_windows(&windows);
                Ok(Box::new(Loaded { entry, group: Arc::new(group), windows, estimate: None, crowd }))
            };
            load().map_err(|e| e.to_string())
        });
    }

    fn on_loaded(&mut self, loaded: Loaded, fx: &mut Vec<Effect>) {
        self.status = format!("{} {}: {} windows", loaded.entry.group(), loaded.entry.name, loaded.windows.len());
        self.loaded = Some(loaded);
        self.filter.clear();
        self.apply_filter();
        self.window_metrics.clear();
        self.summary = None;
        self.current = None;
        self.focus = Pane::Windows;
        // What was asked of the source before belongs to it.
        self.jobs.estimate.clear();
        if self.r_auto {
            fx.push(Effect::Estimate);
        }
        fx.push(Effect::Forecast);
    }

    /// Estimates the open source's sensor noise in the background (R level auto); the
    /// forecasts wait for it.
    pub(super) fn request_estimate(&mut self) {
        let Some(l) = self.loaded.as_ref().filter(|l| l.estimate.is_none()) else { return };
        let Some(request) = self.request(Choice::Model(ModelKind::Kf)) else { return };
        if self.jobs.estimate.busy() {
            return;
        }
        self.status = format!("R level auto: estimating the sensor noise of {} {}...", l.entry.group(), l.entry.name);
        let request = ForecastRequest { r_level: RLevelChoice::Auto, ..request };
        let group = l.group.clone();
        self.jobs.estimate.start("estimate", 1, move |_| match request.sensing(&group) {
            Ok((sensing, Some(e))) => Ok((e, sensing)),
            Ok((_, None)) => Err("no estimate was made".into()),
            Err(e) => Err(e.to_string()),
        });
    }

    /// The forecaster of `choice` for the open source (loaded once).
    fn forecaster_of(&mut self, choice: Choice) -> Result<Arc<dyn Forecaster>, String> {
        let key = self.model_key(choice).ok_or("open a source first")?;
        if let Some((f, _)) = self.forecasters.get(&key) {
            return Ok(f.clone());
        }
        let (Some(l), Some(request)) = (&self.loaded, self.request(choice)) else {
            return Err("open a source first".into());
        };
        let (f, label) = request.model(&self.models_dir, &l.group).map_err(|e| e.to_string())?;
        let f: Arc<dyn Forecaster> = Arc::from(f);
        self.forecasters.insert(key, (f.clone(), label));
        Ok(f)
    }

    /// Forecasts the selected window in the background.
    pub fn request_forecast(&mut self) {
        let Some(index) = self.selected_window() else {
            self.current = None;
            self.jobs.forecast.clear();
            return;
        };
        let f = match self.forecaster_of(self.choice()) {
            Ok(f) => f,
            Err(e) => {
                self.status = format!("error: {e}");
                self.current = None;
                return;
            }
        };
        let (Some(l), Some(sensing)) = (&self.loaded, self.sensing()) else { return };
        let w = l.windows[index].clone();
        self.jobs.forecast.start("forecast", 1, move |control| {
            // A job cancelled before it began (a newer request came) does no work.
            if control.is_cancelled() {
                return None;
            }
            let (obs, forecast) = Pipeline::new(f.as_ref(), &sensing).one(&w);
            Some((index, Box::new(obs), forecast))
        });
    }

    /// Metrics of the whole source for the current model, kf and cv, in the
    /// background, on every core.
    pub fn request_summary(&mut self) {
        let (Some(l), Some(sensing)) = (&self.loaded, self.sensing()) else {
            self.status = "open a source first".into();
            return;
        };
        let mut windows = l.windows.clone();
        // Another model's forecasts: every model on the windows it has a line for.
        if let Choice::Forecasts(i) = self.choice() {
            windows.retain(|w| self.forecasts[i].has_line(w));
        }
        let computing = format!("summary of {} {}: computing (c cancels)", l.entry.group(), l.entry.name);
        self.status = computing;
        let mut models: Vec<(String, Arc<dyn Forecaster>)> = Vec::new();
        let current = self.choice();
        let baselines = [ModelKind::Kf, ModelKind::Cv].map(Choice::Model);
        for c in std::iter::once(current).chain(baselines.into_iter().filter(|c| *c != current)) {
            let name = match c {
                Choice::Model(m) => m.to_string(),
                // Told apart from pedcast's own model of the same name.
                Choice::Forecasts(_) if ModelKind::ALL.iter().any(|m| m.to_string() == self.choice_name()) => {
                    format!("{} (file)", self.choice_name())
                }
                Choice::Forecasts(_) => self.choice_name(),
            };
            match self.forecaster_of(c) {
                Ok(f) => models.push((name, f)),
                Err(e) => self.status = format!("error: {e}"),
            }
        }
        let total = windows.len() * models.len();
        self.jobs.work.start("summary", total, move |control| {
            let mut rows = Vec::new();
            let mut per_window = Vec::new();
            for (mi, (name, f)) in models.iter().enumerate() {
                let pipeline = Pipeline::new(f.as_ref(), &sensing).threads(crate::job::cores()).control(control);
                let parts = pipeline.fold(
                    &windows,
                    || (MetricsAccumulator::new(), Vec::new()),
                    |(acc, per), i, w, o, fc| {
                        add_forecast(acc, w, o, fc);
                        if mi == 0 {
                            per.push((i, WinMetrics::of(fc, w, o.id).1));
                        }
                    },
                );
                if control.is_cancelled() {
                    return WorkDone::Failed("summary cancelled".into());
                }
                let mut acc = MetricsAccumulator::new();
                for (part, per) in parts {
                    acc.merge(&part);
                    per_window.extend(per);
                }
                rows.push((name.clone(), acc.finish()));
            }
            WorkDone::Summary { rows, per_window }
        });
    }

    /// Cancels the running summary or recording.
    pub fn cancel_job(&mut self) {
        if self.jobs.work.busy() {
            self.jobs.work.cancel();
            self.status = "cancelling...".into();
        }
    }

    /// Records the current window (`whole == false`) or the whole source, in the background.
    pub fn request_record(&mut self, whole: bool) {
        let index = if whole { None } else { self.selected_window() };
        if !whole && index.is_none() {
            self.status = "select a window first".into();
            return;
        }
        let f = match self.forecaster_of(self.choice()) {
            Ok(f) => f,
            Err(e) => {
                self.status = format!("error: {e}");
                return;
            }
        };
        let (Some(l), Some(sensing), Some(path)) = (&self.loaded, self.sensing(), self.recording_name(index)) else {
            return;
        };
        let mut windows: Vec<Window> = match index {
            Some(i) => vec![l.windows[i].clone()],
            None => l.windows.clone(),
        };
        // Another model's forecasts: the windows it has a line for.
        if let Choice::Forecasts(i) = self.choice() {
            windows.retain(|w| self.forecasts[i].has_line(w));
            if windows.is_empty() {
                self.status =
                    format!("nothing to record: {} has no line for these windows", self.forecasts[i].path.display());
                return;
            }
        }
        let all = l.windows.clone();
        let connect = self.connect.clone();
        let Some(request) = self.request(self.choice()) else { return };
        let provenance = request.provenance(&l.group, self.model_label(), &sensing, windows.len(), self.all_steps);
        self.jobs.work.start("recording", windows.len(), move |control| {
            let total = windows.len();
            let crowd = Crowd::from_windows(&all);
            let result =
                write_windows(&path, connect.as_deref(), &provenance, &windows, &crowd, f.as_ref(), &sensing, control);
            match result {
                Ok(done) => WorkDone::Recorded { path, done, total },
                Err(e) => WorkDone::Failed(e.to_string()),
            }
        });
    }

    /// Applies every result that has come; true when one did (the screen is redrawn).
    pub fn poll_jobs(&mut self) -> bool {
        let mut any = false;
        // The work the results ask for next, started once they are all applied.
        let mut fx = Vec::new();
        if let Some(result) = self.jobs.load.poll() {
            any = true;
            match result {
                Ok(l) => self.on_loaded(*l, &mut fx),
                Err(e) => self.status = format!("error: {e}"),
            }
        }
        if let Some(result) = self.jobs.estimate.poll() {
            any = true;
            self.on_estimated(result, &mut fx);
        }
        if let Some(Some((index, obs, forecast))) = self.jobs.forecast.poll() {
            any = true;
            if let Some(l) = self.loaded.as_ref().filter(|l| index < l.windows.len()) {
                if forecast.steps.is_empty() {
                    // A forecasts file without a line for this window.
                    let w = &l.windows[index];
                    self.status = format!(
                        "{} has no forecast of this window (pedestrian {}, start_frame {})",
                        self.choice_name(),
                        w.ped_id,
                        w.start_frame
                    );
                    self.current = None;
                    self.run_effects(fx);
                    return any;
                }
                let (metrics, wm) = WinMetrics::of(&forecast, &l.windows[index], obs.id);
                self.window_metrics.insert(index, wm);
                self.current = Some(Current::new(index, *obs, forecast, metrics));
            }
        }
        if let Some(done) = self.jobs.work.poll() {
            any = true;
            self.on_work_done(done);
        }
        self.run_effects(fx);
        any
    }

    fn on_estimated(&mut self, result: Result<(NoiseEstimate, Sensing), String>, fx: &mut Vec<Effect>) {
        match result {
            Ok((e, sensing)) => {
                if let Some(l) = self.loaded.as_mut() {
                    l.estimate = Some((e, sensing));
                }
                if self.r_auto {
                    self.status = Self::auto_status(&e);
                    self.window_metrics.clear();
                    self.summary = None;
                    fx.push(Effect::Forecast);
                }
            }
            Err(e) => self.status = format!("R level auto: {e}"),
        }
    }

    fn on_work_done(&mut self, done: WorkDone) {
        match done {
            WorkDone::Summary { rows, per_window } => {
                self.window_metrics.extend(per_window);
                self.summary = Some(rows);
                self.show_summary = true;
                self.status = "summary done".into();
            }
            WorkDone::Recorded { path, done, total } => {
                self.status = if done == total {
                    format!("wrote {} ({})", path.display(), windows_text(total))
                } else {
                    format!("stopped: wrote {} with {done} of {total} windows", path.display())
                };
            }
            WorkDone::Failed(msg) => self.status = msg,
        }
    }

    /// Waits (for tests) until every job has reported, or `timeout` passes.
    pub fn wait_jobs(&mut self, timeout: Duration) {
        let end = Instant::now() + timeout;
        while self.jobs.busy() && Instant::now() < end {
            if !self.poll_jobs() {
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        self.poll_jobs();
    }
}
