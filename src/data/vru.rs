//! Reader for the VRU Trajectory Dataset (TH Aschaffenburg): one pedestrian per CSV
//! with header `,timestamp,x,y` (index, s, m) at 50 Hz, in folders by behaviour.

use super::{resample, SourceKind, Track, MAX_GAP_S};
use crate::error::{Error, ParamError, Result};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// The behaviour labels of the VRU set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Behaviour {
    Moving,
    Starting,
    Stopping,
    Waiting,
}

impl Behaviour {
    pub const ALL: [Behaviour; 4] = [Behaviour::Moving, Behaviour::Starting, Behaviour::Stopping, Behaviour::Waiting];

    pub fn name(self) -> &'static str {
        match self {
            Behaviour::Moving => "moving",
            Behaviour::Starting => "starting",
            Behaviour::Stopping => "stopping",
            Behaviour::Waiting => "waiting",
        }
    }

    /// The pedestrians who stand still while observed, pooled as `standing`: whether
    /// one stays (`waiting`) or walks off (`starting`) is not in the observed
    /// positions, so calibration can be asked of them only together.
    pub const STANDING: [Behaviour; 2] = [Behaviour::Starting, Behaviour::Waiting];

    /// The name of [`Behaviour::STANDING`] pooled.
    pub const STANDING_NAME: &'static str = "standing";

    pub fn parse_list(s: &str) -> Result<Vec<Behaviour>, ParamError> {
        if s == "all" {
            return Ok(Behaviour::ALL.to_vec());
        }
        crate::error::no_repeats("`scene`", s.split(',').map(|p| p.trim().parse()).collect::<Result<Vec<_>, _>>()?)
    }
}

impl fmt::Display for Behaviour {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Behaviour {
    type Err = ParamError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Behaviour::ALL.into_iter().find(|b| b.name() == s).ok_or_else(|| ParamError::Unknown {
            what: "VRU behaviour",
            value: s.into(),
            expected: "moving, starting, stopping, waiting, all, or standing (starting and waiting pooled)",
        })
    }
}

/// Positions beyond this many metres from the origin are taken for a unit or parsing
/// mistake, not a pedestrian.
pub const MAX_COORD_M: f64 = 1e6;

/// Times beyond this many seconds (300,000 years) cannot be seconds.
pub const MAX_TIME_S: f64 = 1e13;

/// Checks that a time (s) and a position `x`, `y` (m) are plausible.
pub(crate) fn check_sample(path: &Path, line: usize, t: f64, x: f64, y: f64) -> Result<()> {
    if t.abs() > MAX_TIME_S {
        return Err(Error::parse(
            path,
            line,
            format!("time {t} is beyond {MAX_TIME_S} s: times must be seconds; convert them or fix this line"),
        ));
    }
    check_position(path, line, x, y)
}

/// Checks that `x` and `y` (m) are plausible positions.
pub(crate) fn check_position(path: &Path, line: usize, x: f64, y: f64) -> Result<()> {
    if x.abs() > MAX_COORD_M || y.abs() > MAX_COORD_M {
        return Err(Error::parse(
            path,
            line,
            format!("position ({x}, {y}) is beyond {MAX_COORD_M} m: positions must be metres; fix or remove this line"),
        ));
    }
    Ok(())
}

/// Reads a timed CSV with the given column names for time, x and y, checking each
/// value; returns times and positions.
pub(crate) fn read_timed_rows(
    path: &Path,
    record: &csv::StringRecord,
    line: usize,
    cols: &[usize],
) -> Result<Vec<f64>> {
    cols.iter()
        .map(|&c| {
            let raw = record.get(c).unwrap_or("").trim();
            let v: f64 = raw.parse().map_err(|_| {
                Error::parse(
                    path,
                    line,
                    format!("'{}' is not a number: fix or remove this line", crate::error::quoted(raw)),
                )
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(Error::parse(
                    path,
                    line,
                    format!("'{}' is not a finite number: fix or remove this line", crate::error::quoted(raw)),
                ))
            }
        })
        .collect()
}

/// Reads one VRU file and resamples it to 0.4 s (linear interpolation in time).
pub fn read_vru_file(path: &Path, behaviour: Behaviour) -> Result<Track> {
    let file = std::fs::File::open(path).map_err(|e| Error::data(path, e.to_string()))?;
    parse_vru(path, behaviour, file)
}

/// Parses one VRU CSV from any reader; `path` names it in errors.
pub fn parse_vru(path: &Path, behaviour: Behaviour, input: impl std::io::Read) -> Result<Track> {
    let mut rdr = csv::ReaderBuilder::new().has_headers(true).from_reader(input);
    let headers = rdr.headers().map_err(|e| Error::parse(path, 1, e.to_string()))?.clone();
    let col = |name: &str| headers.iter().position(|h| h.trim() == name);
    let (Some(ct), Some(cx), Some(cy)) = (col("timestamp"), col("x"), col("y")) else {
        return Err(Error::parse(path, 1, "expected the VRU header ',timestamp,x,y'"));
    };
    let mut times = Vec::new();
    let mut xy = Vec::new();
    for (i, rec) in rdr.records().enumerate() {
        let line = i + 2;
        let rec = rec.map_err(|e| Error::parse(path, line, e.to_string()))?;
        let v = read_timed_rows(path, &rec, line, &[ct, cx, cy])?;
        check_sample(path, line, v[0], v[1], v[2])?;
        if let Some(&last) = times.last() {
            if v[0] <= last {
                return Err(Error::parse(
                    path,
                    line,
                    format!("timestamp {} does not come after {last}: time must increase", v[0]),
                ));
            }
        }
        times.push(v[0]);
        xy.push([v[1], v[2]]);
    }
    let (frames, xy) = resample(&times, &xy, MAX_GAP_S);
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    Ok(Track {
        source: SourceKind::Vru,
        scene: behaviour.name().to_string(),
        file: path.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
        ped_id: stem,
        frames,
        xy,
    })
}

/// All VRU tracks of one behaviour under `root` (`data/real_world/vru`), by file name.
pub fn load_vru(root: &Path, behaviour: Behaviour) -> Result<Vec<Track>> {
    let dir = root.join(behaviour.name());
    let entries =
        std::fs::read_dir(&dir).map_err(|_| Error::data(&dir, "no VRU data here: run scripts/fetch-data.sh"))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "csv"))
        .collect();
    files.sort();
    files.iter().map(|f| read_vru_file(f, behaviour)).collect()
}
