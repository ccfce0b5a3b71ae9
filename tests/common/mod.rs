//! Helpers shared by the integration tests: reading reference JSON files, the Rerun
//! CLI, and a Rerun process that saves what it receives.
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

/// The Rerun CLI of the recording tests (`PEDCAST_RERUN`, else the venv that
/// scripts/test.sh makes).
pub fn rerun_cli() -> PathBuf {
    if let Ok(p) = std::env::var("PEDCAST_RERUN") {
        return PathBuf::from(p);
    }
    let p = PathBuf::from(std::env::var("HOME").unwrap_or_default()).join(".cache/pedcast-venv/bin/rerun");
    assert!(
        p.is_file(),
        "the Rerun CLI is missing: run scripts/test.sh (it installs rerun-sdk==0.36.3) or set PEDCAST_RERUN"
    );
    p
}

/// The rows of `entity` on the `index` timeline of a recording, read back with the
/// Rerun Python API (scripts/entity-rows.py): `{"index": ..., "ARCHETYPE:component": ...}`.
pub fn entity_rows(path: &Path, entity: &str, index: &str) -> Vec<Value> {
    let python = rerun_cli().with_file_name("python");
    let out = std::process::Command::new(&python)
        .arg(repo().join("scripts/entity-rows.py"))
        .arg(path)
        .args([entity, index])
        .output()
        .unwrap();
    assert!(out.status.success(), "entity-rows.py {entity}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice::<Value>(&out.stdout).unwrap().as_array().cloned().unwrap_or_default()
}

/// A Rerun process listening on a free loopback port that saves everything it receives
/// to `path`; killed when dropped, with its process group: the venv's `rerun` is a
/// Python wrapper that starts the real viewer as its child, which killing the wrapper
/// alone left running after the tests.
pub struct SavingViewer {
    pub port: u16,
    child: std::process::Child,
}

impl SavingViewer {
    pub fn start(path: &Path) -> Self {
        // A free port: bind, read it, release it for the viewer process.
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        use std::os::unix::process::CommandExt;
        let child = std::process::Command::new(rerun_cli())
            .args(["--port", &port.to_string(), "--save"])
            .arg(path)
            .process_group(0)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let start = std::time::Instant::now();
        while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(start.elapsed().as_secs() < 60, "the rerun process never listened on {port}");
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        SavingViewer { port, child }
    }

    pub fn url(&self) -> String {
        format!("rerun+http://127.0.0.1:{}/proxy", self.port)
    }
}

impl Drop for SavingViewer {
    fn drop(&mut self) {
        // SAFETY: kill(2) on the group this child leads (`process_group(0)`).
        unsafe { libc::kill(-(self.child.id() as i32), libc::SIGKILL) };
        let _ = self.child.wait();
    }
}

/// The temporary files and locks under `dir`, at any depth (`NAME.EXT.PID.tmp`, the
/// atomic writers' pattern, and `NAME.rrd.lock`): what a finished or failed write
/// must not leave.
pub fn temp_leftovers(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for entry in std::fs::read_dir(&d).unwrap().flatten() {
            let path = entry.path();
            let name = entry.file_name().to_string_lossy().into_owned();
            if path.is_dir() {
                todo.push(path);
            } else if name.ends_with(".tmp") || name.ends_with(".lock") {
                found.push(path);
            }
        }
    }
    found.sort();
    found
}
