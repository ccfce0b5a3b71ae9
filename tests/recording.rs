//! Recordings read back by the Rerun CLI of the crate's version (rerun-sdk 0.36.3, set
//! up by scripts/test.sh in ~/.cache/pedcast-venv, or given as PEDCAST_RERUN).

use assert_cmd::cargo::cargo_bin;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

mod common;

use common::rerun_cli;

fn pedcast() -> Command {
    let mut c = Command::new(cargo_bin("pedcast"));
    c.current_dir(common::repo()).env_remove("PEDCAST_DATA_DIR");
    c
}

fn verify(path: &Path) {
    let out = Command::new(rerun_cli()).args(["rrd", "verify"]).arg(path).output().unwrap();
    assert!(out.status.success(), "rerun rrd verify {}: {}", path.display(), String::from_utf8_lossy(&out.stderr));
}

/// Rows per entity path, from `rerun rrd print`.
fn rows_per_entity(path: &Path) -> BTreeMap<String, usize> {
    let out = Command::new(rerun_cli()).args(["rrd", "print"]).arg(path).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut rows = BTreeMap::new();
    for line in String::from_utf8_lossy(&out.stdout).lines().filter(|l| l.starts_with("Chunk(")) {
        // Chunk(ID) with N rows (SIZE) - /entity - data columns: [...]
        let n: usize =
            line.split(" with ").nth(1).and_then(|r| r.split(' ').next()).and_then(|n| n.parse().ok()).unwrap();
        let entity = line.split(" - ").nth(1).unwrap().to_string();
        *rows.entry(entity).or_default() += n;
    }
    rows
}

/// The cells of every row of `entity`'s chunks, from `rerun rrd print -vvv` (the first
/// line of each cell).
fn rows_of(path: &Path, entity: &str) -> Vec<Vec<String>> {
    let out = Command::new(rerun_cli()).args(["rrd", "print", "-vvv"]).arg(path).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let mut rows = Vec::new();
    let mut inside = false;
    for line in text.lines() {
        if line.starts_with("Chunk(") {
            inside = line.split(" - ").nth(1) == Some(entity);
        } else if inside && line.trim_start_matches(['│', ' ']).starts_with("row_") {
            let cells = line.trim_matches(['│', ' ']).split('┆').map(|c| c.trim().to_string()).collect();
            rows.push(cells);
        }
    }
    rows
}

/// The entities of the README's layout that get one row per window.
const PER_WINDOW: [&str; 23] = [
    "/scene/observed/points",
    "/scene/observed/line",
    "/scene/measured",
    "/scene/truth/points",
    "/scene/truth/line",
    "/scene/forecast/points",
    "/scene/forecast/line",
    "/scene/ellipses/aleatoric",
    "/scene/ellipses/epistemic",
    "/scene/ellipses/sensing",
    "/scene/ellipses/total",
    "/metrics/ade",
    "/metrics/fde",
    "/metrics/nll",
    "/metrics/picp_pred",
    "/metrics/picp_total",
    "/window_info",
    "/scene/crowd/tracks",
    "/scene/crowd/positions",
    "/identity/scene",
    "/identity/pedestrian",
    "/identity/start_frame",
    "/identity/observed_speed",
];

/// Static entities: the calibration panel (the summary is static too, logged at the
/// start and again with the calibration of the windows written at the end).
const STATIC: [&str; 3] = ["/calibration/before", "/calibration/after", "/horizon/error"];

#[test]
fn a_recording_reads_back_with_every_documented_entity() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("walk.rrd");
    let status = pedcast()
        .args(["log", "--scene", "eth", "--model", "ensemble", "--windows", "10..15"])
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    verify(&out);
    let rows = rows_per_entity(&out);
    for e in PER_WINDOW {
        assert_eq!(rows.get(e), Some(&5), "{e}: {rows:?}");
    }
    for e in STATIC {
        assert_eq!(rows.get(e), Some(&1), "{e}: {rows:?}");
    }
    assert_eq!(rows.get("/summary"), Some(&2), "{rows:?}");
    // Each forecast played out over its 12 steps on the horizon timeline.
    for e in ["/scene/horizon/mean", "/scene/horizon/total"] {
        assert_eq!(rows.get(e), Some(&(5 * 12)), "{e}: {rows:?}");
    }
    let playout = rows_of(&out, "/scene/horizon/mean");
    for (i, h) in ["PT0.4S", "PT4.8S"].iter().enumerate() {
        let n = playout.iter().filter(|r| r.iter().any(|c| c == h)).count();
        assert!(n >= 5, "{} windows at horizon {h} (row {i}): {playout:?}", n);
    }
    // The default blueprint: views and containers.
    assert!(rows.keys().filter(|k| k.starts_with("/view/")).count() >= 6, "{rows:?}");
    assert!(!dir.path().join("walk.rrd.tmp").exists());
}

/// Logs hotel's windows `range` with kf into `dir`/hotel.rrd, with `extra` arguments.
fn log_hotel(dir: &Path, range: &str, extra: &[&str]) -> std::path::PathBuf {
    let out = dir.join("hotel.rrd");
    let status = pedcast()
        .args(["log", "--scene", "hotel", "--model", "kf", "--windows", range])
        .args(extra)
        .arg("--out")
        .arg(&out)
        .status();
    assert!(status.unwrap().success());
    out
}

/// Each window's identity columns say which pedestrian and frame it is (what its
/// `window_info` text names), and the `time` timeline is its last observed second.
#[test]
fn identity_columns_and_the_time_timeline_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let out = log_hotel(dir.path(), "0..30", &[]);
    // Columns: row id, log_time, time, window, then the data.
    let info = rows_of(&out, "/window_info");
    let peds = rows_of(&out, "/identity/pedestrian");
    let frames = rows_of(&out, "/identity/start_frame");
    let scenes = rows_of(&out, "/identity/scene");
    assert_eq!((info.len(), peds.len(), frames.len(), scenes.len()), (30, 30, 30, 30));
    for i in 0..30 {
        // `[**window 3**: `eth_ucy/hotel/biwi_hotel.txt/5/30``
        let id = info[i].last().unwrap().split('`').nth(1).unwrap().to_string();
        let parts: Vec<&str> = id.split('/').collect();
        let (ped, start): (&str, i64) = (parts[3], parts[4].parse().unwrap());
        assert_eq!(peds[i][3], info[i][3], "the same window index");
        assert_eq!(peds[i].last().unwrap(), &format!("[{ped}]"), "row {i}");
        assert_eq!(scenes[i].last().unwrap(), "[hotel]");
        let frame: f64 = frames[i].last().unwrap().trim_matches(['[', ']']).parse().unwrap();
        assert_eq!(frame, start as f64);
        let secs: f64 = info[i][2].trim_start_matches("PT").trim_end_matches('S').parse().unwrap();
        assert!((secs - (start + 70) as f64 * 0.04).abs() < 1e-9, "time {secs} for frame {start}");
    }
    // Somebody else is around in the hotel's first windows.
    let crowd = rows_of(&out, "/scene/crowd/positions");
    assert_eq!(crowd.len(), 30);
    assert!(crowd.iter().any(|r| r.iter().any(|c| c.starts_with("[[") && c.contains("], ["))), "{crowd:?}");
}

/// The same recording read back as a dataframe with the Rerun Python API (a local
/// catalog server over the file, `reader(index="window")`, scripts/query-recording.py):
/// one row per window, whose identity columns a query can group by.
#[test]
fn identity_columns_read_back_as_a_dataframe() {
    let dir = tempfile::tempdir().unwrap();
    let out = log_hotel(dir.path(), "0..30", &[]);
    let python = rerun_cli().with_file_name("python");
    let query = |extra: &[&str]| -> serde_json::Value {
        let o = Command::new(&python)
            .arg(common::repo().join("scripts/query-recording.py"))
            .arg(&out)
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let rows = query(&[]);
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 30);
    // The same pedestrians and frames as the identity columns read by the Rerun CLI.
    let peds = rows_of(&out, "/identity/pedestrian");
    let frames = rows_of(&out, "/identity/start_frame");
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r["window"], i as i64);
        assert_eq!(r["scene"], "hotel");
        assert_eq!(format!("[{}]", r["pedestrian"].as_str().unwrap()), *peds[i].last().unwrap());
        let frame: f64 = frames[i].last().unwrap().trim_matches(['[', ']']).parse().unwrap();
        assert_eq!(r["start_frame"].as_f64().unwrap(), frame);
        assert!(r["ade"].as_f64().unwrap() >= 0.0);
    }
    // Grouped by pedestrian: every window counted once.
    let groups = query(&["--group"]);
    let total: u64 = groups.as_object().unwrap().values().map(|g| g["windows"].as_u64().unwrap()).sum();
    assert_eq!(total, 30);
    assert!(groups.as_object().unwrap().len() >= 2, "{groups}");
}

#[test]
fn a_plan_with_two_jobs_gives_two_recordings_and_a_bad_plan_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.rrd"), dir.path().join("b.rrd"));
    let plan = dir.path().join("plan.toml");
    std::fs::write(
        &plan,
        format!(
            "[[job]]\nsource = \"scenarios\"\nscene = \"walk_slow\"\nmodel = \"kf\"\nr_level = 10\nwindows = \"0..4\"\nout = {:?}\n\n\
             [[job]]\nscene = \"eth\"\nmodel = \"ensemble\"\nwindows = \"0..3\"\nout = {:?}\n",
            a, b
        ),
    )
    .unwrap();
    let out = pedcast().args(["log", "--plan"]).arg(&plan).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    verify(&a);
    verify(&b);
    assert_eq!(rows_per_entity(&a).get("/scene/ellipses/total"), Some(&4));
    assert_eq!(rows_per_entity(&b).get("/scene/forecast/line"), Some(&3));

    // A typo in the second job: a clear error naming the file and line, and no file.
    let bad = dir.path().join("bad.toml");
    let c = dir.path().join("c.rrd");
    std::fs::write(
        &bad,
        format!("[[job]]\nscene = \"eth\"\nmodel = \"kf\"\nout = {c:?}\n\n[[job]]\nscene = \"eth\"\nmodle = \"kf\"\nout = \"x.rrd\"\n"),
    )
    .unwrap();
    let out = pedcast().args(["log", "--plan"]).arg(&bad).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("bad.toml:") && err.contains("modle"), "{err}");
    assert!(!c.exists() && !dir.path().join("c.rrd.tmp").exists());
}

#[test]
fn sigint_leaves_a_valid_recording_or_none() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("univ.rrd");
    let tmp = dir.path().join("univ.rrd.tmp");
    let child = pedcast()
        .args(["log", "--scene", "univ", "--model", "ensemble", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until it is writing, then interrupt.
    let start = std::time::Instant::now();
    while !tmp.exists() && start.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    std::thread::sleep(std::time::Duration::from_millis(1500));
    Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    let result = child.wait_with_output().unwrap();
    // Exit 130 as shells do, so that a script can tell an interrupted run from a whole one.
    assert_eq!(result.status.code(), Some(130), "{:?}", result.status);
    assert!(!tmp.exists(), "partial file left behind");
    let stdout = String::from_utf8_lossy(&result.stdout);
    // It had been writing for 1.5 s: the recording holds the windows done, whole.
    assert!(out.exists(), "no recording after an interrupt: {stdout}");
    verify(&out);
    assert!(stdout.contains("interrupted"), "{stdout}");
    let rows = rows_per_entity(&out);
    let n = rows["/scene/forecast/line"];
    assert!(n > 0 && n < 24_334, "{n} windows");
    assert!(stdout.contains(&format!("{n} of 24334")), "{stdout}");
}

#[test]
fn a_training_run_records_loss_and_validation_per_member() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("train.rrd");
    let out = pedcast()
        .args(["train", "--model", "ensemble", "--scene", "eth", "--protocol", "paper", "--members", "2"])
        .args(["--epochs", "3", "--patience", "5", "--embed", "8", "--hidden", "16", "--out"])
        .arg(dir.path().join("m"))
        .arg("--record")
        .arg(&rec)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    verify(&rec);
    let rows = rows_per_entity(&rec);
    for e in [
        "/train/loss/ensemble",
        "/train/loss/member_0",
        "/train/loss/member_1",
        "/train/sensing_mse/ensemble",
        "/train/sensing_mse/member_1",
        "/val/nll/ensemble",
        "/val/nll/member_0",
        "/val/nll/member_1",
    ] {
        assert_eq!(rows.get(e), Some(&3), "{e}: {rows:?}");
    }
    assert_eq!(rows.get("/summary"), Some(&1));
}

/// `--connect` streams to a Rerun process listening on loopback (started here, saving
/// what arrives) while the file is written: the same entities arrive, and the file is
/// whole.
#[test]
fn connect_streams_to_a_local_viewer_process() {
    let dir = tempfile::tempdir().unwrap();
    let received = dir.path().join("received.rrd");
    let viewer = common::SavingViewer::start(&received);
    let out = log_hotel(dir.path(), "0..6", &["--connect", &viewer.url()]);
    verify(&out);
    // Give the server a moment to write what it got, then stop it.
    let written = rows_per_entity(&out);
    let start = std::time::Instant::now();
    loop {
        let got = if received.exists() { rows_per_entity(&received) } else { BTreeMap::new() };
        if got.get("/scene/forecast/line") == Some(&6) && got.get("/calibration/before") == Some(&1) {
            for e in PER_WINDOW {
                assert_eq!(got.get(e), written.get(e), "{e}");
            }
            break;
        }
        assert!(start.elapsed().as_secs() < 30, "the viewer received {got:?}");
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
    drop(viewer);
    // A malformed address is a one-line parameter error, and nothing is written.
    let bad = dir.path().join("bad.rrd");
    let out = pedcast()
        .args(["log", "--scene", "hotel", "--model", "kf", "--windows", "0..2", "--connect", "localhost:1"])
        .arg("--out")
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a viewer address"));
    assert!(!bad.exists());
}
