//! Files written whole or not at all: under a temporary name of this process beside the
//! destination, synced to the disk, renamed into place when complete, and the folder
//! synced after the rename (models, figures, recordings, plans' outputs); so a crash or
//! a power loss leaves the old file or the new one under the final name, never an
//! empty or partial one.

use crate::error::{os_words, Error, Result};
use std::path::{Path, PathBuf};

/// Writes `path` atomically: `write` fills a temporary name beside it, which is then
/// [`persist`]ed into place (models, figures).
pub fn write_atomic(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = staged(path, write)?;
    persist(&tmp, path)
}

/// Moves the complete file `tmp` to `path`: its data synced to the disk first, the
/// rename, then the folder synced so that the rename itself survives a power loss. On
/// failure `tmp` is removed and `path` is as it was.
pub fn persist(tmp: &Path, path: &Path) -> Result<()> {
    let done = std::fs::File::open(tmp)
        .and_then(|f| f.sync_all())
        .map_err(|e| Error::io(tmp, e))
        .and_then(|()| std::fs::rename(tmp, path).map_err(|e| Error::io(path, e)));
    if let Err(e) = done {
        let _ = std::fs::remove_file(tmp);
        return Err(e);
    }
    sync_folder(path)
}

/// Syncs the folder that holds `path` (where its name lives). Not every system can
/// open a folder for that (Windows): there the rename alone is what was done.
fn sync_folder(path: &Path) -> Result<()> {
    let dir = folder_of(path);
    #[cfg(unix)]
    std::fs::File::open(dir).and_then(|d| d.sync_all()).map_err(|e| Error::io(dir, e))?;
    #[cfg(not(unix))]
    let _ = dir;
    Ok(())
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

/// Checks that the file `path` can be written (a model's, a recording's, a figure's, an
/// output's) before the work that makes it starts, with the same words for every front
/// end: not a folder, not under a file, its folder made if missing and writable.
/// Nothing is left behind but the folder.
pub fn check_output_file(path: &Path) -> Result<()> {
    if path.is_dir() {
        return Err(Error::data(path, "is a folder: give a file name (a path like DIR/NAME with its extension)"));
    }
    check_folder(folder_of(path))
}

/// The folder that `path`'s name lives in (`.` for a bare file name).
pub fn folder_of(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// Checks that files can be written into the folder `dir` (made if missing) before the
/// work that makes them starts; nothing is left behind but the folder.
pub fn check_folder(dir: &Path) -> Result<()> {
    if let Some(file) = dir.ancestors().find(|a| a.exists()).filter(|a| !a.is_dir()) {
        return Err(Error::data(file, "is a file, not a folder: give a path in a folder"));
    }
    std::fs::create_dir_all(dir).map_err(|e| {
        Error::data(dir, format!("cannot make the folder ({}): give a path in a writable folder", os_words(&e)))
    })?;
    let probe = dir.join(format!(".pedcast-probe.{}.tmp", std::process::id()));
    std::fs::write(&probe, b"").map_err(|e| {
        Error::data(dir, format!("cannot write here ({}): give a path in a writable folder", os_words(&e)))
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}
