//! Reader for the ETH/UCY split files: tab- or space-separated `frame ped_id x y`.

use super::{scene_of_file, SourceKind, Track};
use crate::error::{Error, Result};
use std::collections::BTreeMap;
use std::path::Path;

/// Frames, positions and the line number of the last row of one pedestrian.
type PedRows = (Vec<i64>, Vec<[f64; 2]>, usize);

/// Reads one ETH/UCY text file into one track per pedestrian (ordered by id).
///
/// Errors name the file and line: a line without four numbers, a value that is not
/// finite, a frame that is not a whole number, or a pedestrian whose frames go
/// backwards or repeat.
pub fn read_eth_ucy_file(path: &Path) -> Result<Vec<Track>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_eth_ucy(path, &text)
}

/// Parses the text of an ETH/UCY file; `path` names it in errors and gives the scene.
pub fn parse_eth_ucy(path: &Path, text: &str) -> Result<Vec<Track>> {
    let file = path.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
    let scene = scene_of_file(&file).to_string();
    let mut peds: BTreeMap<i64, PedRows> = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.is_empty() {
            continue;
        }
        if fields.len() != 4 {
            return Err(Error::parse(
                path,
                line_no,
                format!("expected 4 fields 'frame ped_id x y', found {}: fix or remove this line", fields.len()),
            ));
        }
        let mut v = [0.0f64; 4];
        for (k, f) in fields.iter().enumerate() {
            v[k] = f.parse::<f64>().map_err(|_| {
                Error::parse(
                    path,
                    line_no,
                    format!("'{}' is not a number: fix or remove this line", crate::error::quoted(f)),
                )
            })?;
            if !v[k].is_finite() {
                return Err(Error::parse(
                    path,
                    line_no,
                    format!("'{}' is not a finite number: fix or remove this line", crate::error::quoted(f)),
                ));
            }
        }
        if v[0].fract() != 0.0 || v[1].fract() != 0.0 {
            return Err(Error::parse(path, line_no, "frame and pedestrian id must be whole numbers"));
        }
        super::vru::check_position(path, line_no, v[2], v[3])?;
        if v[0].abs() > 1e15 || v[1].abs() > 1e15 {
            return Err(Error::parse(path, line_no, "frame and pedestrian id must be whole numbers below 1e15"));
        }
        let (frame, ped) = (v[0] as i64, v[1] as i64);
        let entry = peds.entry(ped).or_default();
        if let Some(&last) = entry.0.last() {
            if frame <= last {
                return Err(Error::parse(
                    path,
                    line_no,
                    format!(
                        "pedestrian {ped}: frame {frame} does not come after frame {last} (line {}): time must increase",
                        entry.2
                    ),
                ));
            }
        }
        entry.0.push(frame);
        entry.1.push([v[2], v[3]]);
        entry.2 = line_no;
    }
    Ok(peds
        .into_iter()
        .map(|(ped, (frames, xy, _))| Track {
            source: SourceKind::EthUcy,
            scene: scene.clone(),
            file: file.clone(),
            ped_id: ped.to_string(),
            frames,
            xy,
        })
        .collect())
}
