//! The terminal app's update: an event becomes an [`Action`] ([`action`], which reads
//! the state and changes nothing), and [`App::apply`] carries it out: it changes the
//! state and starts the effects (`super::jobs`).

use super::jobs::Effect;
use super::state::{list_offset, list_rows, App, Choice, Input, Pane, WindowFilter, R_LEVELS};
use super::ui::layout;
use crate::filter::{RLevel, RLevelChoice};
use crate::forecast::{ModelKind, Region};
use ratatui::crossterm::event::{Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers, MouseEvent, MouseEventKind};
use ratatui::layout::{Position, Rect};

/// What the user asked for.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    Quit,
    ShowHelp,
    CloseHelp,
    Focus(Pane),
    /// Esc: close the summary, else clear the filter, else step back a pane.
    Back,
    /// Move the cursor of the focused pane (or pan the canvas) by rows.
    Move(isize),
    /// The wheel over a list: focus it and move its cursor.
    Scroll {
        pane: Pane,
        delta: isize,
    },
    /// Pan the canvas by fractions of its span.
    Pan(f64, f64),
    /// Enter: open the source, or forecast the window and look at it.
    Enter,
    NextModel,
    NextRLevel,
    SetRLevel(Option<RLevel>),
    /// Start typing a filter or an R level.
    StartInput(Input),
    /// The text being typed, changed.
    EditInput(Input),
    CancelInput,
    /// Enter on the text being typed.
    SubmitInput(Input),
    ToggleRegion(Region),
    ToggleCrowd,
    /// Draw the regions of all 12 steps, or of 1.2, 2.4, 3.6 and 4.8 s.
    ToggleAllSteps,
    /// Modes and moments, modes, moments.
    NextPaths,
    Zoom(f64),
    ResetView,
    Summary,
    ToggleSummary,
    CancelJob,
    Record {
        whole: bool,
    },
    /// A click on a row of the sources list or the windows table.
    ClickSource(usize),
    ClickWindow(usize),
    /// A message for the status line (a bad R level typed).
    Status(String),
}

/// The action of an event, if any; `app` is only read.
pub fn action(app: &App, ev: &Event) -> Option<Action> {
    match ev {
        Event::Key(k) if k.kind == KeyEventKind::Press => key_action(app, k),
        Event::Mouse(m) => mouse_action(app, m),
        _ => None,
    }
}

fn key_action(app: &App, k: &KeyEvent) -> Option<Action> {
    if k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL) {
        return Some(Action::Quit);
    }
    if let Some(input) = &app.input {
        return input_action(input, k);
    }
    if app.help {
        return Some(Action::CloseHelp);
    }
    let canvas = app.focus == Pane::Canvas;
    Some(match k.code {
        KeyCode::Char('q') => Action::Quit,
        KeyCode::Char('?') => Action::ShowHelp,
        KeyCode::Tab => Action::Focus(match app.focus {
            Pane::Sources => Pane::Windows,
            Pane::Windows => Pane::Canvas,
            Pane::Canvas => Pane::Sources,
        }),
        KeyCode::BackTab => Action::Focus(match app.focus {
            Pane::Sources => Pane::Canvas,
            Pane::Windows => Pane::Sources,
            Pane::Canvas => Pane::Windows,
        }),
        KeyCode::Esc => Action::Back,
        KeyCode::Up | KeyCode::Char('k') => Action::Move(-1),
        KeyCode::Down | KeyCode::Char('j') => Action::Move(1),
        KeyCode::PageUp => Action::Move(-10),
        KeyCode::PageDown => Action::Move(10),
        KeyCode::Home => Action::Move(-1_000_000),
        KeyCode::End => Action::Move(1_000_000),
        KeyCode::Left if canvas => Action::Pan(-0.1, 0.0),
        KeyCode::Right if canvas => Action::Pan(0.1, 0.0),
        KeyCode::Enter => Action::Enter,
        KeyCode::Char('m') => Action::NextModel,
        KeyCode::Char('r') => Action::NextRLevel,
        KeyCode::Char('R') => Action::StartInput(Input::RLevel(String::new())),
        KeyCode::Char('/') => Action::StartInput(Input::Filter(app.filter.clone())),
        KeyCode::Char(c @ '1'..='4') => Action::ToggleRegion(Region::ALL[c as usize - '1' as usize]),
        KeyCode::Char('o') => Action::ToggleCrowd,
        KeyCode::Char('a') => Action::ToggleAllSteps,
        KeyCode::Char('p') => Action::NextPaths,
        KeyCode::Char('+') | KeyCode::Char('=') => Action::Zoom(1.25),
        KeyCode::Char('-') => Action::Zoom(1.0 / 1.25),
        KeyCode::Char('0') => Action::ResetView,
        KeyCode::Char('s') => Action::Summary,
        KeyCode::Char('S') => Action::ToggleSummary,
        KeyCode::Char('c') => Action::CancelJob,
        KeyCode::Char('w') => Action::Record { whole: false },
        KeyCode::Char('W') => Action::Record { whole: true },
        _ => return None,
    })
}

fn input_action(input: &Input, k: &KeyEvent) -> Option<Action> {
    let edit = |f: &dyn Fn(&mut String)| {
        let mut next = input.clone();
        match &mut next {
            Input::Filter(t) | Input::RLevel(t) => f(t),
        }
        Some(Action::EditInput(next))
    };
    match k.code {
        KeyCode::Esc => Some(Action::CancelInput),
        KeyCode::Enter => Some(Action::SubmitInput(input.clone())),
        KeyCode::Backspace => edit(&|t| {
            t.pop();
        }),
        KeyCode::Char(c) => edit(&|t| t.push(c)),
        _ => None,
    }
}

/// Clicks pick a source (and open it) or a window; the wheel zooms the canvas or
/// moves a list's cursor. The panes are where [`layout`] puts them.
fn mouse_action(app: &App, m: &MouseEvent) -> Option<Action> {
    let a = layout(app, app.screen);
    let at = Position::new(m.column, m.row);
    match m.kind {
        MouseEventKind::Down(_) => {
            if a.sources.contains(at) {
                let row = m.row.saturating_sub(a.sources.y + 1) as usize;
                let first = list_offset(app.source_sel, list_rows(a.sources, 2));
                Some(Action::ClickSource(first + row))
            } else if a.windows.contains(at) {
                // One border line and one header line.
                let row = m.row.saturating_sub(a.windows.y + 2) as usize;
                let first = list_offset(app.win_sel, list_rows(a.windows, 3));
                Some(Action::ClickWindow(first + row))
            } else if a.canvas.contains(at) {
                Some(Action::Focus(Pane::Canvas))
            } else {
                None
            }
        }
        MouseEventKind::ScrollUp | MouseEventKind::ScrollDown => {
            let up = matches!(m.kind, MouseEventKind::ScrollUp);
            if a.canvas.contains(at) {
                Some(Action::Zoom(if up { 1.25 } else { 1.0 / 1.25 }))
            } else if a.sources.contains(at) || a.windows.contains(at) {
                let pane = if a.sources.contains(at) { Pane::Sources } else { Pane::Windows };
                Some(Action::Scroll { pane, delta: if up { -1 } else { 1 } })
            } else {
                None
            }
        }
        _ => None,
    }
}

impl App {
    /// Handles one terminal event.
    pub fn on_event(&mut self, ev: Event) {
        if let Event::Resize(w, h) = ev {
            self.screen = Rect::new(0, 0, w, h);
        }
        if let Some(a) = action(self, &ev) {
            let effects = self.apply(a);
            self.run_effects(effects);
        }
    }

    /// Handles one key press.
    pub fn on_key(&mut self, k: KeyEvent) {
        self.on_event(Event::Key(k));
    }

    /// Carries out an action on the state, and returns the effects it asks for (the
    /// background work that [`App::run_effects`] starts); nothing starts here.
    #[must_use]
    pub fn apply(&mut self, a: Action) -> Vec<Effect> {
        let mut fx = Vec::new();
        self.apply_into(a, &mut fx);
        fx
    }

    fn apply_into(&mut self, a: Action, fx: &mut Vec<Effect>) {
        match a {
            Action::Quit => self.quit = true,
            Action::ShowHelp => self.help = true,
            Action::CloseHelp => self.help = false,
            Action::Focus(p) => self.focus = p,
            Action::Back => self.back(fx),
            Action::Move(delta) => self.move_sel(delta, fx),
            Action::Scroll { pane, delta } => {
                self.focus = pane;
                self.move_sel(delta, fx);
            }
            Action::Pan(dx, dy) => {
                self.pan.0 += dx;
                self.pan.1 += dy;
            }
            Action::Enter => match self.focus {
                Pane::Sources => fx.push(Effect::OpenSource),
                Pane::Windows => {
                    self.focus = Pane::Canvas;
                    fx.push(Effect::Forecast);
                }
                Pane::Canvas => {}
            },
            Action::NextModel => {
                // pedcast's models, then each forecasts file, then round again.
                let all = ModelKind::ALL;
                let n = all.len() + self.forecasts.len();
                let i = match self.choice() {
                    Choice::Model(m) => all.iter().position(|x| *x == m).unwrap_or(0),
                    Choice::Forecasts(f) => all.len() + f,
                };
                let next = (i + 1) % n;
                self.forecasts_sel = next.checked_sub(all.len());
                self.set_model(all[next.min(all.len() - 1)], fx);
            }
            Action::NextRLevel => self.next_r_level(fx),
            Action::SetRLevel(r) => self.set_r_level(r, fx),
            Action::StartInput(i) | Action::EditInput(i) => self.input = Some(i),
            Action::CancelInput => self.input = None,
            Action::SubmitInput(input) => self.submit_input(input, fx),
            Action::ToggleRegion(r) => self.show.toggle(r),
            Action::ToggleCrowd => self.show_crowd = !self.show_crowd,
            Action::ToggleAllSteps => self.all_steps = !self.all_steps,
            Action::NextPaths => self.paths = self.paths.next(),
            Action::Zoom(f) => self.zoom = (self.zoom * f).clamp(0.1, 50.0),
            Action::ResetView => {
                self.zoom = 1.0;
                self.pan = (0.0, 0.0);
            }
            Action::Summary => fx.push(Effect::Summary),
            Action::ToggleSummary => {
                if self.summary.is_none() && !self.show_summary {
                    self.status = "no summary yet: press s to compute one".into();
                }
                self.show_summary = !self.show_summary && self.summary.is_some();
            }
            Action::CancelJob => fx.push(Effect::CancelJob),
            Action::Record { whole } => fx.push(Effect::Record { whole }),
            Action::ClickSource(i) => {
                self.focus = Pane::Sources;
                if i < self.sources.len() {
                    self.source_sel = i;
                    fx.push(Effect::OpenSource);
                }
            }
            Action::ClickWindow(i) => {
                self.focus = Pane::Windows;
                if i < self.visible.len() && i != self.win_sel {
                    self.win_sel = i;
                    self.pan = (0.0, 0.0);
                    fx.push(Effect::Forecast);
                }
            }
            Action::Status(s) => self.status = s,
        }
    }

    /// Esc: closes the summary, else clears the filter, else steps focus back a pane.
    fn back(&mut self, fx: &mut Vec<Effect>) {
        if self.show_summary {
            self.show_summary = false;
        } else if !self.filter.is_empty() {
            self.filter.clear();
            self.apply_filter();
            fx.push(Effect::Forecast);
        } else {
            self.focus = match self.focus {
                Pane::Canvas => Pane::Windows,
                _ => Pane::Sources,
            };
        }
    }

    /// `r`: 0, 2, 5, 10, 15, 20 %, then auto, then round again.
    fn next_r_level(&mut self, fx: &mut Vec<Effect>) {
        let i = R_LEVELS.iter().position(|r| (*r - self.r_level.percent()).abs() < 1e-9);
        let next = match i {
            _ if self.r_auto => Some(R_LEVELS[0]),
            Some(i) if i + 1 == R_LEVELS.len() => None,
            _ => Some(R_LEVELS[i.map_or(0, |i| i + 1)]),
        };
        self.set_r_level(next.map(|p| RLevel::from_percent(p).expect("listed levels are valid")), fx);
    }

    /// Enter in a text input: the window filter, or a typed R level.
    fn submit_input(&mut self, input: Input, fx: &mut Vec<Effect>) {
        self.input = None;
        match input {
            Input::Filter(text) => {
                self.filter = text;
                self.apply_filter();
                fx.push(Effect::Forecast);
            }
            Input::RLevel(text) => match text.parse::<RLevelChoice>() {
                Ok(RLevelChoice::Fixed(r)) => self.set_r_level(Some(r), fx),
                Ok(RLevelChoice::Auto) => self.set_r_level(None, fx),
                Err(_) => {
                    self.status = format!("R level '{}': type a percentage from 0 to 20 (e.g. 5) or auto", text.trim())
                }
            },
        }
    }

    /// Keeps the windows the filter names, one meaning per form ([`WindowFilter`]):
    /// `#90` the window of index 90, `p90` pedestrian 90's windows, other text the
    /// windows of the pedestrians whose id contains it.
    pub fn apply_filter(&mut self) {
        let Some(l) = &self.loaded else { return };
        let f = WindowFilter::parse(&self.filter);
        self.visible = (0..l.windows.len()).filter(|&i| f.keeps(i, &l.windows[i].ped_id)).collect();
        self.win_sel = 0;
        self.pan = (0.0, 0.0);
    }

    fn set_model(&mut self, m: ModelKind, fx: &mut Vec<Effect>) {
        self.model = m;
        self.window_metrics.clear();
        self.summary = None;
        fx.push(Effect::Forecast);
    }

    fn set_r_level(&mut self, r: Option<RLevel>, fx: &mut Vec<Effect>) {
        self.r_auto = r.is_none();
        if let Some(r) = r {
            self.r_level = r;
        }
        self.window_metrics.clear();
        self.summary = None;
        self.status = match (self.r_auto, self.loaded.as_ref().and_then(|l| l.estimate)) {
            (true, Some((e, _))) => Self::auto_status(&e),
            (true, None) => "R level auto: open a source to estimate it".into(),
            (false, _) => format!("R level {}", self.r_level_label()),
        };
        if self.r_auto {
            fx.push(Effect::Estimate);
        }
        fx.push(Effect::Forecast);
    }

    fn move_sel(&mut self, delta: isize, fx: &mut Vec<Effect>) {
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
                    // A new window is shown centred (a pan belongs to the window it was made on).
                    self.pan = (0.0, 0.0);
                    fx.push(Effect::Forecast);
                }
            }
            Pane::Canvas => self.pan.1 += 0.1 * delta as f64,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::DataDir;
    use ratatui::crossterm::event::{MouseButton, MouseEvent};

    fn key(c: KeyCode) -> KeyEvent {
        KeyEvent::new(c, KeyModifiers::NONE)
    }

    fn app_on_scenarios() -> (tempfile::TempDir, App) {
        let tmp = tempfile::tempdir().unwrap();
        let mut app = App::new(DataDir::new(tmp.path()), &Default::default());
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
    fn keys_become_actions_without_changing_the_state() {
        let (_t, app) = app_on_scenarios();
        let ev = |c| Event::Key(key(c));
        assert_eq!(action(&app, &ev(KeyCode::Char('m'))), Some(Action::NextModel));
        assert_eq!(action(&app, &ev(KeyCode::Tab)), Some(Action::Focus(Pane::Windows)));
        assert_eq!(action(&app, &ev(KeyCode::Left)), None, "Left pans only the canvas");
        assert_eq!(action(&app, &ev(KeyCode::Char('x'))), None);
        assert_eq!(app.model, ModelKind::Kf);
        assert_eq!(app.focus, Pane::Sources);
        // A click on the third row of the sources list (below its border).
        let a = layout(&app, app.screen);
        let click = Event::Mouse(MouseEvent {
            kind: MouseEventKind::Down(MouseButton::Left),
            column: a.sources.x + 3,
            row: a.sources.y + 3,
            modifiers: KeyModifiers::NONE,
        });
        let Some(Action::ClickSource(i)) = action(&app, &click) else { panic!("a click on the sources list") };
        // The wheel over the windows table focuses it and moves its cursor.
        let wheel = Event::Mouse(MouseEvent {
            kind: MouseEventKind::ScrollDown,
            column: a.windows.x + 2,
            row: a.windows.y + 2,
            modifiers: KeyModifiers::NONE,
        });
        assert_eq!(action(&app, &wheel), Some(Action::Scroll { pane: Pane::Windows, delta: 1 }));
        // The source clicked is the one drawn on that row.
        let mut t = ratatui::Terminal::new(ratatui::backend::TestBackend::new(100, 30)).unwrap();
        t.draw(|f| super::super::ui::draw(f, &app)).unwrap();
        let buf = t.backend().buffer();
        let row: String =
            (a.sources.x..a.sources.x + a.sources.width).map(|x| buf[(x, a.sources.y + 3)].symbol()).collect();
        assert!(row.contains(&app.sources[i].name) && row.contains(app.sources[i].group()), "{row} / {i}");
    }

    #[test]
    fn actions_return_their_effects_and_start_nothing() {
        let (_t, mut app) = app_on_scenarios();
        assert_eq!(app.apply(Action::Enter), vec![Effect::OpenSource]);
        assert!(!app.jobs.load.busy(), "apply starts no job");
        assert_eq!(app.apply(Action::NextModel), vec![Effect::Forecast]);
        assert_eq!(app.apply(Action::SetRLevel(None)), vec![Effect::Estimate, Effect::Forecast]);
        assert!(app.r_auto);
        assert_eq!(app.apply(Action::Summary), vec![Effect::Summary]);
        assert_eq!(app.apply(Action::ToggleCrowd), vec![]);
        assert!(!app.jobs.estimate.busy() && !app.jobs.forecast.busy() && !app.jobs.work.busy());
        // Run, the source opens.
        app.run_effects(vec![Effect::OpenSource]);
        assert!(app.jobs.load.busy());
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
        assert!(!app.show.contains(Region::Epistemic));
        assert!(Region::ALL.iter().filter(|r| app.show.contains(**r)).count() == 3);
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
        let est = app.loaded.as_ref().unwrap().estimate.unwrap().0.r_level().percent();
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
        // Five forecasts asked for at once: only the last one's result is applied.
        for _ in 0..5 {
            app.on_key(key(KeyCode::Down));
        }
        app.wait_jobs(std::time::Duration::from_secs(10));
        let cur = app.current.as_ref().unwrap();
        assert_eq!(cur.index, 5);
        // Each result names its window, and an applied one leaves that window's metrics
        // in the list: windows 1 to 4's results (stale once the next key came) were
        // never applied, not applied and then replaced.
        let mut applied: Vec<usize> = app.window_metrics.keys().copied().collect();
        applied.sort();
        assert_eq!(applied, [0, 5], "results applied");
        let sensing = app.sensing().unwrap();
        let l = app.loaded.as_ref().unwrap();
        let expected =
            crate::forecast::Forecaster::forecast(&crate::forecast::KalmanBaseline, &sensing.observe(&l.windows[5]));
        assert_eq!(cur.forecast, expected);
    }
}
