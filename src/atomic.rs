//! Files written whole or not at all: under a temporary name of this process beside the
//! destination, renamed into place when complete (models, figures, recordings).

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// Writes `path` atomically: `write` fills a temporary name beside it, which is then
/// renamed into place (models, figures).
pub fn write_atomic(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = staged(path, write)?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

/// The temporary name beside `path` that this process writes it under:
/// `NAME.EXT.PID.tmp` (two writers of one file never share one).
pub fn own_temp(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".{}.tmp", std::process::id()));
    path.with_file_name(name)
}

/// Fills [`own_temp`]`(path)` with `write` and returns it; on failure removes it.
pub fn staged(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<PathBuf> {
    let tmp = own_temp(path);
    match write(&tmp) {
        Ok(()) => Ok(tmp),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}
