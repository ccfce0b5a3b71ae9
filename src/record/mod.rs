//! Rerun recordings (SPEC 6). A [`Recording`] is written under a temporary name of
//! its own (`NAME.rrd.PID.tmp`) and renamed to `NAME.rrd` by [`Recording::finish`],
//! after the stream has been disconnected and its footer written; so an `.rrd` on disk
//! is always whole. While it is written, the kernel's advisory lock on `NAME.rrd.lock`
//! keeps a second writer off the same file: that one gets a clear error, and the first
//! finishes. The kernel drops the lock of a writer that is killed outright; the next
//! writer then removes the temporary file it left. One whose writer runs is never
//! touched.

pub mod forecast;
pub mod live;
pub mod training;

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// Application id of every pedcast recording.
pub const APP_ID: &str = "pedcast";

/// A recording on its way to `dest`. Dropped without [`Recording::finish`] (an error
/// on the way), it removes its temporary file and its lock. Streaming to a viewer too
/// (`--connect`), the viewer has a stream of its own with the same recording id, so
/// that a viewer that does not answer can never hold up the file.
pub struct Recording {
    stream: rerun::RecordingStream,
    tmp: PathBuf,
    dest: PathBuf,
    /// Held while the file is written; released when the recording drops.
    _lock: WriteLock,
    finished: bool,
    viewer: std::cell::RefCell<Option<Viewer>>,
    /// Whether the scene's times are dates (seconds since 1970, as a robot's clock
    /// stamps them): decided by the first time set, the same for the whole recording.
    dates: std::cell::OnceCell<bool>,
}

/// Scene times from this on (s, 2001-09-09) are read as dates: a robot log's or a CSV's
/// stamps since 1970, which the viewer then shows as the date and time of day instead
/// of ten-digit seconds.
pub const DATE_FROM_S: f64 = 1e9;

/// The stream to a viewer, and what went wrong with it.
struct Viewer {
    stream: rerun::RecordingStream,
    url: String,
    /// Set once it did not take the data in time: it gets nothing more.
    failed: Option<String>,
}

/// How long a recording waits for the viewer it streams to, at each checkpoint and at
/// its end: one that has not taken the data by then gets nothing more, the file is
/// written all the same, and the run ends with an error that says so.
pub const VIEWER_WAIT: std::time::Duration = std::time::Duration::from_secs(10);

pub(crate) fn rerun_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::data(path, format!("cannot write the recording ({e}): check the folder is writable"))
}

/// `dest`'s lock: `NAME.rrd.lock`, an open file with the kernel's advisory exclusive
/// lock on it. The kernel releases the lock when its holder ends, however it ends, so
/// no pid is read and no stale lock is ever guessed at. The file is removed by its
/// holder before the lock is released; a taker that locked a file already removed
/// (its name now someone else's, or no one's) tries again.
struct WriteLock {
    path: PathBuf,
    _file: std::fs::File,
}

impl WriteLock {
    fn take(dest: &Path) -> Result<Self> {
        let path = with_suffix(dest, ".lock");
        for _ in 0..8 {
            let file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(|e| Error::io(&path, e))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(std::fs::TryLockError::WouldBlock) => {
                    let holder = std::fs::read_to_string(&path).ok().and_then(|t| t.trim().parse::<u32>().ok());
                    let who = holder.map_or(String::new(), |pid| format!(" (pid {pid})"));
                    return Err(Error::data(
                        dest,
                        format!(
                            "another pedcast{who} is writing this recording: wait for it to finish, or give another --out"
                        ),
                    ));
                }
                Err(std::fs::TryLockError::Error(e)) => return Err(Error::io(&path, e)),
            }
            if !same_file(&file, &path) {
                // Its holder removed it between our open and our lock: take the new one.
                continue;
            }
            // The pid is for the message of a second writer only; the lock is the kernel's.
            use std::io::Write;
            let mut f = &file;
            let _ = f.set_len(0).and_then(|()| write!(f, "{}", std::process::id()));
            return Ok(WriteLock { path, _file: file });
        }
        Err(Error::data(&path, "cannot take the recording's lock: another run keeps taking it, try again"))
    }
}

/// Whether the open `file` is still the one named `path`.
fn same_file(file: &std::fs::File, path: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        match (file.metadata(), std::fs::metadata(path)) {
            (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    {
        let _ = (file, path);
        true
    }
}

impl Drop for WriteLock {
    fn drop(&mut self) {
        // Removed while still locked; the lock goes with the file handle after this.
        let _ = std::fs::remove_file(&self.path);
    }
}

/// `path` with `suffix` after its whole file name (`x.rrd` -> `x.rrd.lock`).
fn with_suffix(path: &Path, suffix: &str) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(suffix);
    path.with_file_name(name)
}

/// Removes the temporary files of `dest` (`NAME.rrd.PID.tmp`) left by runs that
/// ended without finishing (killed outright); called with the lock held, and every
/// writer of `dest` holds it while it writes, so none of them is being written.
/// `NAME.rrd.tmp` of builds before the per-process names is left alone.
fn remove_leftovers(dest: &Path) {
    let Some(name) = dest.file_name().and_then(|n| n.to_str()) else { return };
    let dir = crate::atomic::folder_of(dest);
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let file = entry.file_name();
        let Some(rest) = file.to_str().and_then(|f| f.strip_prefix(name)).and_then(|r| r.strip_suffix(".tmp")) else {
            continue;
        };
        let ours = rest.strip_prefix('.').is_some_and(|pid| pid.parse::<u32>().is_ok());
        if ours && std::fs::remove_file(entry.path()).is_ok() {
            eprintln!("note: removed {}, a partial recording left by a run that is gone", entry.path().display());
        }
    }
}

/// What names the same file as `path` for another path: the absolute path with `.`
/// and `..` resolved, the folder's symbolic links too when it exists (`a/p.rrd` and
/// `a/./sub/../p.rrd` are one file).
pub fn file_identity(path: &Path) -> PathBuf {
    let abs =
        if path.is_absolute() { path.to_path_buf() } else { std::env::current_dir().unwrap_or_default().join(path) };
    let mut out = PathBuf::new();
    for c in abs.components() {
        match c {
            std::path::Component::CurDir => {}
            std::path::Component::ParentDir => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    match (out.parent().and_then(|d| d.canonicalize().ok()), out.file_name()) {
        (Some(dir), Some(name)) => dir.join(name),
        _ => out,
    }
}

/// The address `--connect` uses when given no URL: a viewer on this machine.
pub const DEFAULT_VIEWER_URL: &str = "rerun+http://127.0.0.1:9876/proxy";

/// Refuses a recording path that does not end in `.rrd` (what the viewer opens), or that
/// cannot be written ([`crate::atomic::check_output_file`]), so that a front end can
/// check it before any work.
pub fn check_rrd_path(dest: &Path) -> Result<()> {
    if dest.extension().and_then(|e| e.to_str()) != Some("rrd") {
        return Err(Error::data(dest, "a recording must end in .rrd: give a path like recordings/NAME.rrd"));
    }
    crate::atomic::check_output_file(dest)
}

impl Recording {
    /// Starts a recording that will become `dest`, with an optional default blueprint.
    pub fn create(
        dest: &Path,
        name: &str,
        blueprint: Option<&dyn Fn() -> rerun::blueprint::Blueprint>,
    ) -> Result<Self> {
        Self::create_live(dest, name, blueprint, None)
    }

    /// As [`Recording::create`], also streaming to the Rerun viewer (or server) at
    /// `connect` (a `rerun+http://HOST:PORT/proxy` URL) while the file is written.
    pub fn create_live(
        dest: &Path,
        name: &str,
        blueprint: Option<&dyn Fn() -> rerun::blueprint::Blueprint>,
        connect: Option<&str>,
    ) -> Result<Self> {
        check_rrd_path(dest)?;
        let lock = WriteLock::take(dest)?;
        remove_leftovers(dest);
        let tmp = crate::atomic::own_temp(dest);
        let viewer_uri = match connect {
            None => None,
            Some(url) => match url.parse::<rerun::external::re_uri::RedapUri>() {
                Ok(rerun::external::re_uri::RedapUri::Proxy(uri)) => Some((url.to_string(), uri)),
                _ => {
                    return Err(crate::error::ParamError::Invalid(format!(
                        "`connect` {url}: not a viewer address; give e.g. {DEFAULT_VIEWER_URL}"
                    ))
                    .into())
                }
            },
        };
        let builder = || {
            let b = rerun::RecordingStreamBuilder::new(APP_ID).recording_name(name);
            match &blueprint {
                Some(bp) => b.with_blueprint(bp()),
                None => b,
            }
        };
        let stream = builder().save(&tmp).map_err(|e| rerun_error(&tmp, e))?;
        let viewer = match viewer_uri {
            None => None,
            Some((url, uri)) => {
                let id = stream.store_info().map(|i| i.store_id.recording_id().clone());
                let mut b = builder();
                if let Some(id) = id {
                    b = b.recording_id(id).send_properties(true);
                }
                let v = b.set_sinks((rerun::sink::GrpcSink::new(uri),)).map_err(|e| rerun_error(&tmp, e))?;
                Some(Viewer { stream: v, url, failed: None })
            }
        };
        Ok(Recording {
            stream,
            tmp,
            dest: dest.to_path_buf(),
            _lock: lock,
            finished: false,
            viewer: std::cell::RefCell::new(viewer),
            dates: std::cell::OnceCell::new(),
        })
    }

    /// Each stream, the file's and the viewer's while it takes data.
    fn each(&self, f: impl Fn(&rerun::RecordingStream)) {
        f(&self.stream);
        if let Some(v) = self.viewer.borrow().as_ref().filter(|v| v.failed.is_none()) {
            f(&v.stream);
        }
    }

    /// Sets the sequence timeline `name` for what is logged next.
    pub fn set_time_sequence(&self, name: &'static str, value: i64) {
        self.each(|s| s.set_time_sequence(name, value));
    }

    /// Sets the duration timeline `name` (seconds) for what is logged next.
    pub fn set_duration_secs(&self, name: &'static str, secs: f64) {
        self.each(|s| s.set_duration_secs(name, secs));
    }

    /// Sets the scene's `time` timeline (seconds of the scene) for what is logged next:
    /// a duration, or a date where the recording's first scene time is one
    /// ([`DATE_FROM_S`]).
    pub fn set_scene_time(&self, secs: f64) {
        if *self.dates.get_or_init(|| secs >= DATE_FROM_S) {
            self.each(|s| s.set_timestamp_secs_since_epoch("time", secs));
        } else {
            self.set_duration_secs("time", secs);
        }
    }

    /// What is logged next is not on timeline `name`.
    pub fn disable_timeline(&self, name: &'static str) {
        self.each(|s| s.disable_timeline(name));
    }

    /// Hands what was logged so far on to the file (bounding memory), and waits up to
    /// [`VIEWER_WAIT`] for the viewer to take it; a viewer that does not gets nothing
    /// more (the error comes at [`Recording::finish`]).
    pub fn checkpoint(&self) -> Result<()> {
        self.stream.flush_async().map_err(|e| rerun_error(&self.tmp, e))?;
        let mut viewer = self.viewer.borrow_mut();
        if let Some(v) = viewer.as_mut().filter(|v| v.failed.is_none()) {
            if let Err(e) = v.stream.flush_with_timeout(VIEWER_WAIT) {
                v.failed = Some(e.to_string());
            }
        }
        Ok(())
    }

    /// The temporary file being written.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// Logs an archetype at `path` on the current time; an error names the file.
    pub fn log(&self, path: impl Into<rerun::EntityPath>, what: &dyn rerun::AsComponents) -> Result<()> {
        let path = path.into();
        if let Some(v) = self.viewer.borrow().as_ref().filter(|v| v.failed.is_none()) {
            // The viewer's errors are its own; they never stop the file.
            let _ = v.stream.log(path.clone(), what);
        }
        self.stream.log(path, what).map_err(|e| rerun_error(&self.tmp, e))
    }

    /// Logs a static archetype at `path`; an error names the file.
    pub fn log_static(&self, path: impl Into<rerun::EntityPath>, what: &dyn rerun::AsComponents) -> Result<()> {
        let path = path.into();
        if let Some(v) = self.viewer.borrow().as_ref().filter(|v| v.failed.is_none()) {
            let _ = v.stream.log_static(path.clone(), what);
        }
        self.stream.log_static(path, what).map_err(|e| rerun_error(&self.tmp, e))
    }

    /// Closes the stream (footer written) and renames the file into place. Streaming to
    /// a viewer that did not take the data within [`VIEWER_WAIT`], the file is written
    /// all the same, and then the viewer is the error.
    pub fn finish(mut self) -> Result<PathBuf> {
        self.stream.flush_blocking().map_err(|e| rerun_error(&self.tmp, e))?;
        self.stream.disconnect();
        crate::atomic::persist(&self.tmp, &self.dest)?;
        self.finished = true;
        if let Some(v) = self.viewer.get_mut().as_mut() {
            if v.failed.is_none() {
                if let Err(e) = v.stream.flush_with_timeout(VIEWER_WAIT) {
                    v.failed = Some(e.to_string());
                }
            }
            if let Some(why) = &v.failed {
                return Err(Error::data(
                    &self.dest,
                    format!(
                        "written, but the viewer at {} did not take the recording within {} s ({why}): check that \
                         a Rerun viewer 0.36 listens there",
                        v.url,
                        VIEWER_WAIT.as_secs()
                    ),
                ));
            }
        }
        Ok(self.dest.clone())
    }

    /// Closes the stream and removes the partial file; returns its would-be name.
    pub fn abandon(self) -> PathBuf {
        self.dest.clone()
    }
}

impl Drop for Recording {
    fn drop(&mut self) {
        if !self.finished {
            self.stream.disconnect();
            let _ = std::fs::remove_file(&self.tmp);
        }
        if let Some(v) = self.viewer.get_mut().take() {
            if v.failed.is_some() {
                // Dropping a stream whose viewer does not answer waits without end; its
                // threads end with the process.
                std::mem::forget(v.stream);
            } else {
                v.stream.disconnect();
            }
        }
        // The lock is released when `self._lock` drops, after the file is in place or
        // removed.
    }
}
