//! Helpers shared by the integration tests: reading reference JSON files.
#![allow(dead_code)]

use pedcast::uncertainty::Cov2;
use serde_json::Value;
use std::path::{Path, PathBuf};

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn load_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The reference folders to check against: the project's own fixtures, and
/// ../shared/golden when it is beside the project (it is in development and CI).
pub fn reference_dirs() -> Vec<PathBuf> {
    let mut dirs = vec![repo().join("tests/fixtures")];
    let golden = repo().join("../shared/golden");
    if golden.is_dir() {
        dirs.push(golden);
    } else if std::env::var_os("CI").is_some() {
        // In CI the reference values are always checked: a missing folder is a failure.
        panic!("CI is set but {} is missing: the golden reference values must be checked", golden.display());
    } else {
        eprintln!("note: ../shared/golden not found; checking tests/fixtures only");
    }
    dirs
}

pub fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

pub fn vec2(v: &Value) -> [f64; 2] {
    [f(&v[0]), f(&v[1])]
}

pub fn vecn(v: &Value) -> Vec<f64> {
    v.as_array().expect("array").iter().map(f).collect()
}

pub fn points(v: &Value) -> Vec<[f64; 2]> {
    v.as_array().expect("array").iter().map(vec2).collect()
}

pub fn cov2(v: &Value) -> Cov2 {
    Cov2::from_rows([vec2(&v[0]), vec2(&v[1])])
}

pub fn mat(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().expect("array").iter().map(vecn).collect()
}

pub fn assert_close(a: f64, b: f64, tol: f64, what: &str) {
    let scale = 1.0f64.max(a.abs()).max(b.abs());
    assert!((a - b).abs() <= tol * scale, "{what}: {a} vs {b} (tol {tol})");
}
