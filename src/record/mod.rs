//! Rerun recordings (SPEC 6). A [`Recording`] is written under a temporary name
//! (`NAME.rrd.tmp`) and renamed to `NAME.rrd` by [`Recording::finish`], after the stream
//! has been disconnected and its footer written; so an `.rrd` on disk is always whole.

pub mod forecast;
pub mod training;

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// Application id of every pedcast recording.
pub const APP_ID: &str = "pedcast";

/// A recording on its way to `dest`.
pub struct Recording {
    pub stream: rerun::RecordingStream,
    tmp: PathBuf,
    dest: PathBuf,
}

pub(crate) fn rerun_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::data(path, format!("cannot write the recording ({e}): check the folder is writable"))
}

/// The address `--connect` uses when given no URL: a viewer on this machine.
pub const DEFAULT_VIEWER_URL: &str = "rerun+http://127.0.0.1:9876/proxy";

impl Recording {
    /// Starts a recording that will become `dest`, with an optional default blueprint.
    pub fn create(dest: &Path, name: &str, blueprint: Option<rerun::blueprint::Blueprint>) -> Result<Self> {
        Self::create_live(dest, name, blueprint, None)
    }

    /// As [`Recording::create`], also streaming to the Rerun viewer (or server) at
    /// `connect` (a `rerun+http://HOST:PORT/proxy` URL) while the file is written.
    pub fn create_live(
        dest: &Path,
        name: &str,
        blueprint: Option<rerun::blueprint::Blueprint>,
        connect: Option<&str>,
    ) -> Result<Self> {
        if dest.extension().and_then(|e| e.to_str()) != Some("rrd") {
            return Err(Error::data(dest, "a recording must end in .rrd: give e.g. --out recordings/NAME.rrd"));
        }
        if let Some(dir) = dest.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        let tmp = dest.with_extension("rrd.tmp");
        if tmp.exists() {
            // A run killed outright (no chance to clean up) left it; it is never whole.
            std::fs::remove_file(&tmp).map_err(|e| Error::io(&tmp, e))?;
            eprintln!("note: removed {}, a partial recording left by an earlier run", tmp.display());
        }
        let mut builder = rerun::RecordingStreamBuilder::new(APP_ID).recording_name(name);
        if let Some(bp) = blueprint {
            builder = builder.with_blueprint(bp);
        }
        let stream = match connect {
            None => builder.save(&tmp).map_err(|e| rerun_error(&tmp, e))?,
            Some(url) => {
                let uri = match url.parse::<rerun::external::re_uri::RedapUri>() {
                    Ok(rerun::external::re_uri::RedapUri::Proxy(uri)) => uri,
                    _ => {
                        return Err(crate::error::ParamError::Invalid(format!(
                            "--connect {url}: not a viewer address; give e.g. {DEFAULT_VIEWER_URL}"
                        ))
                        .into())
                    }
                };
                let file = rerun::sink::FileSink::new(&tmp).map_err(|e| rerun_error(&tmp, e))?;
                builder.set_sinks((file, rerun::sink::GrpcSink::new(uri))).map_err(|e| rerun_error(&tmp, e))?
            }
        };
        Ok(Recording { stream, tmp, dest: dest.to_path_buf() })
    }

    /// The temporary file being written.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// Logs an archetype at `path` on the current time; an error names the file.
    pub fn log(&self, path: impl Into<rerun::EntityPath>, what: &dyn rerun::AsComponents) -> Result<()> {
        self.stream.log(path, what).map_err(|e| rerun_error(&self.tmp, e))
    }

    /// Logs a static archetype at `path`; an error names the file.
    pub fn log_static(&self, path: impl Into<rerun::EntityPath>, what: &dyn rerun::AsComponents) -> Result<()> {
        self.stream.log_static(path, what).map_err(|e| rerun_error(&self.tmp, e))
    }

    /// Closes the stream (footer written) and renames the file into place.
    pub fn finish(self) -> Result<PathBuf> {
        let Recording { stream, tmp, dest } = self;
        stream.flush_blocking().map_err(|e| rerun_error(&tmp, e))?;
        stream.disconnect();
        drop(stream);
        std::fs::rename(&tmp, &dest).map_err(|e| Error::io(&dest, e))?;
        Ok(dest)
    }

    /// Closes the stream and removes the partial file; returns its would-be name.
    pub fn abandon(self) -> PathBuf {
        let Recording { stream, tmp, dest } = self;
        stream.disconnect();
        drop(stream);
        let _ = std::fs::remove_file(&tmp);
        dest
    }
}
