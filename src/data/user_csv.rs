//! Reader for the user's own tracks.
//!
//! Format: a CSV file with a header row naming at least the columns `id,t,x,y`
//! (pedestrian id, time in seconds, position in metres), in any order; the optional
//! columns `u,v` (velocity, m/s) are checked but not used, since pedcast estimates
//! velocity with its own filter. Rows of different pedestrians may interleave; the
//! times of one pedestrian must increase. Tracks are resampled to 0.4 s by linear
//! interpolation in time; raw samples more than 0.5 s apart make a gap.

use super::vru::{check_sample, read_timed_rows};
use super::{resample, suspicious_median_step, SourceKind, Track, MAX_GAP_S};
use crate::error::{Error, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Refuses a file in UTF-16 (its byte order mark, or the zero bytes of ASCII text in
/// every other place) before the CSV reader sees it, naming the encoding.
fn check_encoding(path: &Path, input: &mut impl std::io::BufRead) -> Result<()> {
    let head = input.fill_buf().map_err(|e| Error::io(path, e))?;
    // Without its byte order mark, ASCII text in UTF-16 has a zero byte in every other
    // place (odd places little-endian, even places big-endian); a stray NUL in UTF-8
    // text is left to the reader, which names its line.
    let head = &head[..head.len().min(64)];
    let zeros_at = |parity: usize| head.iter().skip(parity).step_by(2).filter(|&&b| b == 0).count();
    let pairs = head.len() / 2;
    let utf16 = head.starts_with(&[0xFF, 0xFE])
        || head.starts_with(&[0xFE, 0xFF])
        || (pairs >= 2 && (zeros_at(0) * 4 >= pairs * 3 || zeros_at(1) * 4 >= pairs * 3));
    if utf16 {
        return Err(Error::parse(path, 1, "the file is UTF-16: save it as UTF-8 (CSV UTF-8)"));
    }
    Ok(())
}

/// A CSV reader's error at `line` in words: bytes that are not UTF-8 are named as an
/// encoding (Latin-1, Windows-1252) to save as UTF-8; others with `hint`.
fn csv_error(path: &Path, line: usize, e: &csv::Error, hint: &str) -> Error {
    match e.kind() {
        csv::ErrorKind::Utf8 { pos, .. } => Error::parse(
            path,
            pos.as_ref().map_or(line, |p| p.line() as usize),
            "bytes that are not UTF-8 (Latin-1 or Windows-1252, for example): save the file as UTF-8",
        ),
        _ => Error::parse(path, line, format!("{e}: {hint}")),
    }
}

/// Reads one user CSV file into one track per pedestrian id (ordered by id).
pub fn read_user_csv(path: &Path) -> Result<Vec<Track>> {
    let file = std::fs::File::open(path).map_err(|e| Error::data(path, e.to_string()))?;
    parse_user_csv(path, file)
}

/// Parses user CSV from any reader; `path` names it in errors and gives the scene.
pub fn parse_user_csv(path: &Path, input: impl std::io::Read) -> Result<Vec<Track>> {
    let mut input = std::io::BufReader::new(input);
    check_encoding(path, &mut input)?;
    let mut rdr = csv::ReaderBuilder::new().has_headers(true).trim(csv::Trim::All).from_reader(input);
    let headers = rdr.headers().map_err(|e| csv_error(path, 1, &e, "give the file a header row 'id,t,x,y'"))?.clone();
    let col = |name: &str| headers.iter().position(|h| h.eq_ignore_ascii_case(name));
    // A column named twice would be read from its first place without a word.
    for name in ["id", "t", "x", "y", "u", "v"] {
        if headers.iter().filter(|h| h.eq_ignore_ascii_case(name)).count() > 1 {
            return Err(Error::parse(path, 1, format!("the header names column '{name}' twice: keep one")));
        }
    }
    let missing: Vec<&str> = ["id", "t", "x", "y"].into_iter().filter(|n| col(n).is_none()).collect();
    let (Some(ci), Some(ct), Some(cx), Some(cy)) = (col("id"), col("t"), col("x"), col("y")) else {
        return Err(Error::parse(
            path,
            1,
            format!(
                "header '{}' lacks the column{} {}: add a header row 'id,t,x,y'",
                crate::error::quoted(&headers.iter().collect::<Vec<_>>().join(",")),
                if missing.len() == 1 { "" } else { "s" },
                missing.join(", ")
            ),
        ));
    };
    let mut numeric = vec![ct, cx, cy];
    numeric.extend(col("u"));
    numeric.extend(col("v"));
    let mut peds: BTreeMap<String, (Vec<f64>, Vec<[f64; 2]>)> = BTreeMap::new();
    for (i, rec) in rdr.records().enumerate() {
        let line = i + 2;
        let rec = rec.map_err(|e| csv_error(path, line, &e, "every row needs the header's columns"))?;
        let id = rec.get(ci).unwrap_or("").to_string();
        if id.is_empty() {
            return Err(Error::parse(path, line, "empty pedestrian id: give every row an id"));
        }
        let v = read_timed_rows(path, &rec, line, &numeric)?;
        check_sample(path, line, v[0], v[1], v[2])?;
        let entry = peds.entry(id.clone()).or_default();
        if let Some(&last) = entry.0.last() {
            if v[0] <= last {
                return Err(Error::parse(
                    path,
                    line,
                    format!("pedestrian {id}: time {} s does not come after {last} s: time must increase", v[0]),
                ));
            }
        }
        entry.0.push(v[0]);
        entry.1.push([v[1], v[2]]);
    }
    if peds.is_empty() {
        return Err(Error::data(path, "no tracks in this file: add rows 'id,t,x,y' below the header"));
    }
    warn_on_time_unit(path, &peds);
    let file = path.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let scene = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    Ok(peds
        .into_iter()
        .map(|(id, (times, xy))| {
            let (frames, xy) = resample(&times, &xy, MAX_GAP_S);
            Track { source: SourceKind::UserCsv, scene: scene.clone(), file: file.clone(), ped_id: id, frames, xy }
        })
        .collect())
}

/// Warns when the median time step between a pedestrian's rows is implausibly long
/// for a tracker (times in milliseconds or nanoseconds read as seconds).
fn warn_on_time_unit(path: &Path, peds: &BTreeMap<String, (Vec<f64>, Vec<[f64; 2]>)>) {
    // Once per file and run: a file read twice (its scenes, then its windows) warns once.
    static WARNED: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());
    let steps: Vec<f64> = peds.values().flat_map(|(t, _)| t.windows(2).map(|w| w[1] - w[0])).collect();
    if let Some(median) = suspicious_median_step(steps) {
        let mut warned = WARNED.lock().unwrap_or_else(|e| e.into_inner());
        if warned.iter().any(|p| p == path) {
            return;
        }
        warned.push(path.to_path_buf());
        eprintln!(
            "warning: {}: the median time step is {median} s: column t must be seconds (milliseconds or \
             nanoseconds would explain this)",
            path.display()
        );
    }
}

/// Every `*.csv` in `dir` (or `dir` itself when it is a file), by file name.
pub fn load_user_csv_dir(dir: &Path) -> Result<Vec<Track>> {
    if dir.is_file() {
        return read_user_csv(dir);
    }
    let entries = std::fs::read_dir(dir)
        .map_err(|e| Error::data(dir, format!("{e}: give a CSV file or a folder of CSV files")))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("csv")))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(Error::data(
            dir,
            "no .csv files here: give a CSV file, or a folder of them, with columns id,t,x,y",
        ));
    }
    let mut tracks = Vec::new();
    for f in files {
        tracks.extend(read_user_csv(&f)?);
    }
    Ok(tracks)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn error_of(bytes: &[u8]) -> String {
        parse_user_csv(Path::new("walk.csv"), bytes).unwrap_err().to_string()
    }

    /// A file saved in another encoding is named as such, with its line, instead of the
    /// CSV reader's `invalid UTF-8 in field 0`.
    #[test]
    fn a_file_in_another_encoding_is_named_with_what_to_do() {
        let text = "id,t,x,y\n1,0,0,0\n1,0.4,0.5,0\n";
        let utf16: Vec<u8> =
            [0xFF, 0xFE].into_iter().chain(text.encode_utf16().flat_map(|u| u.to_le_bytes())).collect();
        let e = error_of(&utf16);
        assert!(e.starts_with("walk.csv:1: the file is UTF-16") && e.contains("save it as UTF-8"), "{e}");
        // UTF-16 without its byte order mark: the zero bytes of ASCII text.
        let e = error_of(&utf16[2..]);
        assert!(e.contains("UTF-16"), "{e}");
        // Latin-1: the byte of 'é' in an id on line 3.
        let e = error_of(b"id,t,x,y\n1,0,0,0\nJos\xe9,0.4,0.5,0\n");
        assert!(e.starts_with("walk.csv:3: bytes that are not UTF-8") && e.contains("Latin-1"), "{e}");
        // A stray NUL in UTF-8 text is no UTF-16.
        assert!(!error_of(b"id,t,x,y\na,0,1\x002,0\n").contains("UTF-16"));
        // The same in UTF-8 reads (with its byte order mark too).
        assert!(parse_user_csv(Path::new("walk.csv"), "\u{feff}id,t,x,y\nJosé,0,0,0\n".as_bytes()).is_ok());
    }
}
