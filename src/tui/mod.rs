//! The terminal app (pedcast's main job): browse the sources' windows, pick a model and
//! an R level, look at the forecast and its ellipses, summarise a source, record.
//!
//! In parts: [`state`] is what the app holds; [`update`] turns an event into an action
//! and carries it out; [`jobs`] runs its effects in the background (the one job type,
//! the one forecasting pipeline); [`ui`] draws the state without changing it. The
//! event loop [`run_app`] redraws when something happened (an event, a result, a
//! job's progress), not on a timer; it is generic over ratatui's `Backend` so that
//! the tests drive it on a `TestBackend`. In a terminal, input and the jobs' results
//! arrive on one channel ([`Msg`]): the loop sleeps on it while nothing runs, and
//! wakes every 100 ms for a running job's progress.

pub mod jobs;
pub mod state;
pub mod ui;
pub mod update;

use crate::data::DataDir;
use crate::error::{Error, ParamError};
use crate::imported::ForecastsFile;
use crate::source::UserTracks;
use ratatui::backend::Backend;
use ratatui::crossterm::event::{self, DisableMouseCapture, EnableMouseCapture};
use ratatui::crossterm::execute;
use ratatui::layout::Rect;
use ratatui::Terminal;
use state::App;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

/// What wakes the terminal app's loop: input, or a job that has ended.
pub enum Msg {
    Input(event::Event),
    JobEnded,
}

/// How long the loop waits for a message while a job runs (its progress is redrawn).
pub const PROGRESS_TICK: Duration = Duration::from_millis(100);

/// Draws and handles events until the user quits. `next_event(wait)` gives the next
/// event, waiting at most `wait` (`None`: until something comes, an event or a job's
/// end), or `None` when none came.
pub fn run_app<B: Backend>(
    terminal: &mut Terminal<B>,
    app: &mut App,
    mut next_event: impl FnMut(Option<Duration>) -> std::io::Result<Option<event::Event>>,
) -> std::io::Result<()>
where
    std::io::Error: From<B::Error>,
{
    let mut dirty = true;
    let mut shown_progress = None;
    while !app.quit {
        let size = terminal.size()?;
        app.screen = Rect::new(0, 0, size.width, size.height);
        dirty |= app.poll_jobs();
        let progress = app.progress();
        if progress != shown_progress {
            shown_progress = progress;
            dirty = true;
        }
        if dirty {
            terminal.draw(|f| ui::draw(f, app))?;
            dirty = false;
        }
        let wait = if app.jobs.busy() { Some(PROGRESS_TICK) } else { None };
        if let Some(ev) = next_event(wait)? {
            app.on_event(ev);
            dirty = true;
        }
    }
    Ok(())
}

/// Opens the app in this terminal, and restores the terminal on quit, error or panic.
pub fn run(dir: DataDir, user: &UserTracks, connect: Option<String>, forecasts: &[PathBuf]) -> Result<(), Error> {
    // A bad forecasts file is refused before the terminal is taken.
    let files = forecasts.iter().map(|p| ForecastsFile::read(p).map(Arc::new)).collect::<Result<Vec<_>, Error>>()?;
    if !std::io::stdout().is_terminal() {
        return Err(ParamError::Invalid(
            "the terminal app needs a terminal: run pedcast in one, or use 'pedcast eval' / 'pedcast log' in scripts"
                .into(),
        )
        .into());
    }
    let mut app = App::new(dir, user);
    app.connect = connect;
    app.forecasts = files;
    let mut terminal = ratatui::try_init().map_err(|e| Error::io("<terminal>", e))?;
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let _ = execute!(std::io::stdout(), DisableMouseCapture);
        hook(info);
    }));
    let _ = execute!(std::io::stdout(), EnableMouseCapture);
    // Input and the jobs' ends on one channel.
    let (tx, rx) = std::sync::mpsc::channel();
    let woken = tx.clone();
    app.jobs.set_waker(std::sync::Arc::new(move || {
        let _ = woken.send(Msg::JobEnded);
    }));
    std::thread::spawn(move || {
        while let Ok(ev) = event::read() {
            if tx.send(Msg::Input(ev)).is_err() {
                break;
            }
        }
    });
    let result = run_app(&mut terminal, &mut app, |wait| {
        let msg = match wait {
            Some(d) => match rx.recv_timeout(d) {
                Ok(m) => m,
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => return Ok(None),
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                    return Err(std::io::Error::other("the terminal's input ended"))
                }
            },
            None => rx.recv().map_err(|_| std::io::Error::other("the terminal's input ended"))?,
        };
        Ok(match msg {
            Msg::Input(ev) => Some(ev),
            Msg::JobEnded => None,
        })
    });
    let _ = execute!(std::io::stdout(), DisableMouseCapture);
    ratatui::restore();
    result.map_err(|e| Error::io("<terminal>", e))
}
