//! Output formats shared by the subcommands: aligned text tables, JSON arrays of row
//! objects and CSV with a header.

use crate::error::Error;
use clap::ValueEnum;
use serde::Serialize;
use std::io::Write;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Default)]
pub enum Format {
    #[default]
    Table,
    Json,
    Csv,
}

/// A row that can be printed in every format.
pub trait Row: Serialize {
    /// The table's column names (they may depend on the rows: keys only some have).
    fn headers(rows: &[Self]) -> Vec<&'static str>
    where
        Self: Sized;
    fn cells(&self) -> Vec<String>;
}

fn csv_field(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Null => String::new(),
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Array(a) => a.iter().map(csv_field).collect::<Vec<_>>().join(";"),
        other => other.to_string(),
    }
}

/// Formats an optional number for a table (`-` when absent).
pub fn cell(x: Option<f64>, digits: usize) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v:.digits$}"),
        Some(v) => format!("{v}"),
        None => "-".into(),
    }
}

/// Whether a table cell reads as a number: `0.42`, `5%`, `auto 1.19%`, `-` (none).
fn is_number(s: &str) -> bool {
    let s = s.trim().trim_start_matches("auto ").trim_end_matches('%');
    s == "-" || s.parse::<f64>().is_ok()
}

fn stdout_error(e: std::io::Error) -> Error {
    Error::io("<stdout>", e)
}

/// Prints rows in the chosen format; `footer` rows are only shown in tables.
pub fn print_rows<R: Row>(rows: &[R], footer: &[Vec<String>], format: Format) -> Result<(), Error> {
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    match format {
        Format::Json => {
            serde_json::to_writer_pretty(&mut out, rows).map_err(|e| Error::io("<stdout>", e.into()))?;
            writeln!(out).map_err(stdout_error)?;
        }
        Format::Csv => {
            // Through JSON values, so that array fields (calibration curves) become one
            // field each, their numbers joined by ';'.
            let mut w = csv::Writer::from_writer(out);
            let csv_err = |e: csv::Error| Error::io("<stdout>", std::io::Error::other(e));
            for (i, r) in rows.iter().enumerate() {
                let v = serde_json::to_value(r).map_err(|e| Error::io("<stdout>", std::io::Error::other(e)))?;
                let obj = v.as_object().cloned().unwrap_or_default();
                if i == 0 {
                    w.write_record(obj.keys()).map_err(csv_err)?;
                }
                w.write_record(obj.values().map(csv_field)).map_err(csv_err)?;
            }
            w.flush().map_err(stdout_error)?;
        }
        Format::Table => {
            let headers = R::headers(rows);
            let mut body: Vec<Vec<String>> = rows.iter().map(|r| r.cells()).collect();
            body.extend(footer.iter().cloned());
            let widths: Vec<usize> = (0..headers.len())
                .map(|c| {
                    body.iter().map(|r| r.get(c).map_or(0, |s| s.len())).chain([headers[c].len()]).max().unwrap_or(0)
                })
                .collect();
            // Numbers right-aligned, text left-aligned (header and cells alike), so that
            // a header stands over its column.
            let numeric: Vec<bool> = (0..headers.len())
                .map(|c| c > 0 && body.iter().all(|r| r.get(c).is_none_or(|s| is_number(s))))
                .collect();
            let line = |cells: Vec<String>| -> String {
                cells
                    .iter()
                    .enumerate()
                    .map(|(c, s)| {
                        if numeric.get(c).copied().unwrap_or(false) {
                            format!("{s:>w$}", w = widths[c])
                        } else {
                            format!("{s:<w$}", w = widths[c])
                        }
                    })
                    .collect::<Vec<_>>()
                    .join("  ")
                    .trim_end()
                    .to_string()
            };
            writeln!(out, "{}", line(headers.iter().map(|h| h.to_string()).collect())).map_err(stdout_error)?;
            for (i, r) in body.into_iter().enumerate() {
                if i == rows.len() && !footer.is_empty() {
                    writeln!(out, "{}", "-".repeat(widths.iter().sum::<usize>() + 2 * (widths.len() - 1)))
                        .map_err(stdout_error)?;
                }
                writeln!(out, "{}", line(r)).map_err(stdout_error)?;
            }
        }
    }
    Ok(())
}
