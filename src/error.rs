//! Errors of the library: parameter errors (a value the user gave is out of range or
//! unknown) apart from run errors (a file that is missing or malformed). Every message
//! says what to do about it.
//!
//! A message names a setting by its field name in backticks (`` `members` ``,
//! `` `r_level` ``): the name a plan's keys and the Python API use. Each front end spells
//! it its own way with [`respell`]; the command line writes its flag (`--members`).

use std::path::PathBuf;

/// A parameter that cannot be used; checked before any work is done.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ParamError {
    #[error("invalid R level '{0}': give a percentage from 0 to 20, e.g. 5")]
    RLevel(String),
    #[error("unknown {what} '{value}': expected one of {expected}")]
    Unknown { what: &'static str, value: String, expected: &'static str },
    #[error("invalid filter parameter: {0}")]
    Filter(String),
    #[error("{0}")]
    Invalid(String),
}

/// Settings that passed their [`Check`]: the only way to make one, so what takes a
/// `Checked<T>` (training takes `Checked<TrainConfig>`, evaluation `Checked<EvalArgs>`)
/// runs on valid settings only, whoever built them (the command line, a plan file, a
/// test).
#[derive(Clone, Debug, PartialEq)]
pub struct Checked<T>(T);

impl<T> Checked<T> {
    /// The settings, to change and check again.
    pub fn into_inner(self) -> T {
        self.0
    }
}

impl<T> std::ops::Deref for Checked<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}

/// Settings with ranges to check before any work is done.
pub trait Check: Sized {
    /// The first setting out of range, as a parameter error (exit code 2).
    fn problems(&self) -> Result<(), ParamError>;

    fn check(self) -> Result<Checked<Self>, ParamError> {
        self.problems()?;
        Ok(Checked(self))
    }
}

/// Any error of a pedcast run.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Param(#[from] ParamError),
    /// A line of an input file that cannot be read.
    #[error("{}:{line}: {msg}", path.display())]
    Parse { path: PathBuf, line: usize, msg: String },
    /// A file or folder that is missing or unusable as a whole.
    #[error("{}: {msg}", path.display())]
    Data { path: PathBuf, msg: String },
    /// In words, without the system's `(os error N)` ([`os_words`]).
    #[error("{}: {}", path.display(), os_words(source))]
    Io { path: PathBuf, source: std::io::Error },
    /// Stopped by Ctrl-C after keeping what was done (exit code 130, as shells use).
    #[error("interrupted by Ctrl-C: {0}")]
    Interrupted(String),
    /// The network's tensor computation failed: not the user's input.
    #[error("the network's computation failed ({0}): please report this")]
    Compute(String),
}

impl Error {
    pub fn parse(path: impl Into<PathBuf>, line: usize, msg: impl Into<String>) -> Self {
        Error::Parse { path: path.into(), line, msg: msg.into() }
    }

    pub fn data(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        Error::Data { path: path.into(), msg: msg.into() }
    }

    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

/// `text` with each setting named in backticks (`` `combine_eta` ``) spelled as `spell`
/// gives it; a name `spell` does not know, and any other backticked text, is left as is.
pub fn respell(text: &str, spell: impl Fn(&str) -> Option<String>) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) = rest.find('`') {
        out.push_str(&rest[..start]);
        let after = &rest[start + 1..];
        let name = after.find('`').map(|end| &after[..end]).filter(|n| is_setting_name(n));
        match name.and_then(|n| spell(n).map(|s| (n, s))) {
            Some((n, s)) => {
                out.push_str(&s);
                rest = &after[n.len() + 1..];
            }
            None => {
                out.push('`');
                rest = after;
            }
        }
    }
    out.push_str(rest);
    out
}

/// `text` with its settings as plain names (`` `members` `` → `members`): a plan's keys.
pub fn as_keys(text: &str) -> String {
    respell(text, |n| Some(n.to_string()))
}

fn is_setting_name(n: &str) -> bool {
    n.starts_with(|c: char| c.is_ascii_lowercase())
        && n.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
}

/// `list` as given, refused when it names one thing twice (`--scene hotel,hotel`
/// evaluated hotel twice).
pub fn no_repeats<T: PartialEq + std::fmt::Display>(what: &str, list: Vec<T>) -> Result<Vec<T>, ParamError> {
    for (i, x) in list.iter().enumerate() {
        if list[..i].contains(x) {
            return Err(ParamError::Invalid(format!("{what} names {x} twice: give each once")));
        }
    }
    Ok(list)
}

/// Input text quoted in a message: at most 80 characters (a 5 MB field is not echoed
/// whole) and control characters, a NUL among them, escaped.
pub fn quoted(text: &str) -> String {
    let mut out: String = text.chars().take(80).flat_map(char::escape_default).collect();
    if text.chars().count() > 80 {
        out.push_str("...");
    }
    out
}

/// An I/O error in words, without the system's `(os error N)`.
pub fn os_words(e: &std::io::Error) -> String {
    let text = e.to_string();
    match text.find(" (os error") {
        Some(i) => text[..i].to_lowercase(),
        None => text,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An I/O error names its path and says what happened in words, not the system's
    /// `(os error N)`.
    #[test]
    fn an_io_error_reads_without_the_system_s_number() {
        let missing = std::fs::File::open("/nonexistent/pedcast/x.csv").unwrap_err();
        let text = Error::io("/nonexistent/pedcast/x.csv", missing).to_string();
        assert_eq!(text, "/nonexistent/pedcast/x.csv: no such file or directory");
    }

    #[test]
    fn respell_renames_the_settings_it_knows_and_leaves_other_text() {
        let flag = |n: &str| (n != "lr").then(|| format!("--{}", n.replace('_', "-")));
        let text =
            "`combine_eta` has no effect without `combine` online; lower `lr`; `a b` and `X` stay, as does a lone `";
        assert_eq!(
            respell(text, flag),
            "--combine-eta has no effect without --combine online; lower `lr`; `a b` and `X` stay, as does a lone `"
        );
        assert_eq!(as_keys("`r_level` 5 or `"), "r_level 5 or `");
        assert_eq!(as_keys("no settings"), "no settings");
    }
}
