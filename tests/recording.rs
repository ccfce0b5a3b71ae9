//! Recordings read back by the Rerun CLI of the crate's version (rerun-sdk 0.36.3, set
//! up by scripts/test.sh in ~/.cache/pedcast-venv, or given as PEDCAST_RERUN).

use assert_cmd::cargo::cargo_bin;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

mod common;

use common::{entity_rows, rerun_cli};
use serde_json::Value;

fn pedcast() -> Command {
    let mut c = Command::new(cargo_bin("pedcast"));
    c.current_dir(common::repo()).env_remove("PEDCAST_DATA_DIR");
    c
}

fn verify(path: &Path) {
    let out = Command::new(rerun_cli()).args(["rrd", "verify"]).arg(path).output().unwrap();
    assert!(out.status.success(), "rerun rrd verify {}: {}", path.display(), String::from_utf8_lossy(&out.stderr));
}

/// A small ensemble (M = 2, embed 8, hidden 16) trained on the paper's ETH set with
/// `extra` flags, written to `out`, its run recorded to `record` when given.
fn small_training(extra: &[&str], out: &Path, record: Option<&Path>) -> std::process::Output {
    let mut c = pedcast();
    c.args(["train", "--model", "ensemble", "--scene", "eth", "--protocol", "paper", "--members", "2"])
        .args(["--embed", "8", "--hidden", "16"])
        .args(extra)
        .arg("--out")
        .arg(out);
    if let Some(r) = record {
        c.arg("--record").arg(r);
    }
    c.output().unwrap()
}

/// The temporary files and locks in `dir` (a recording being written, or left).
fn leftovers(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp") || n.ends_with(".lock"))
        .collect();
    v.sort();
    v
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

/// The entities of the documented layout that get one row per window (the
/// pedestrian's own entities are under `/scene/pedestrians/{id}`, checked apart).
const PER_WINDOW: [&str; 16] = [
    "/scene/window/truth",
    "/scene/window/truth/line",
    "/scene/window/measured",
    "/scene/window/marker",
    "/metrics/error/ade",
    "/metrics/error/fde",
    "/metrics/nll",
    "/metrics/coverage/picp_pred",
    "/metrics/coverage/picp_total",
    "/window_info",
    "/scene/crowd/tracks",
    "/scene/crowd/positions",
    "/identity/scene",
    "/identity/pedestrian",
    "/identity/start_frame",
    "/identity/observed_speed",
];

/// The entities of a pedestrian that get one row per window of it.
const PER_PEDESTRIAN_WINDOW: [&str; 8] = [
    "track",
    "track/points",
    "position",
    "forecast",
    "regions/aleatoric",
    "regions/epistemic",
    "regions/sensing",
    "regions/total",
];

/// Static entities: the calibration panel, the frame and the key (the summary is
/// static too, logged at the start and again with the calibration of the windows
/// written at the end).
const STATIC: [&str; 7] = [
    "/calibration/before",
    "/calibration/after",
    "/horizon/error",
    "/scene/frame",
    "/scene/frame/ticks",
    "/key/total",
    "/key/epistemic",
];

/// Rows per pedestrian entity `/scene/pedestrians/{id}/{what}`, summed over the ids.
fn pedestrian_rows(rows: &BTreeMap<String, usize>, what: &str) -> usize {
    rows.iter()
        .filter(|(k, _)| k.starts_with("/scene/pedestrians/") && k.ends_with(&format!("/{what}")))
        .filter(|(k, _)| k.trim_start_matches("/scene/pedestrians/").split('/').count() == what.split('/').count() + 1)
        .map(|(_, n)| n)
        .sum()
}

/// The seconds of a `time` cell (`PT12.4S`).
fn seconds(cell: &str) -> f64 {
    cell.trim_start_matches("PT").trim_end_matches('S').parse().unwrap_or_else(|_| panic!("not a time: {cell}"))
}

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
    for e in PER_PEDESTRIAN_WINDOW {
        assert_eq!(pedestrian_rows(&rows, e), 5, "{e}: {rows:?}");
    }
    for e in STATIC {
        assert_eq!(rows.get(e), Some(&1), "{e}: {rows:?}");
    }
    assert_eq!(rows.get("/summary"), Some(&2), "{rows:?}");
    // The first window played out over its 12 steps on the horizon timeline (its
    // observed track at 0 s).
    for e in ["/scene/playout/truth", "/scene/playout/mean", "/scene/playout/regions/total"] {
        assert_eq!(rows.get(e), Some(&12), "{e}: {rows:?}");
    }
    assert_eq!(rows.get("/scene/playout/observed"), Some(&1), "{rows:?}");
    // The default blueprint: views and containers.
    assert!(rows.keys().filter(|k| k.starts_with("/view/")).count() >= 8, "{rows:?}");
    assert_eq!(leftovers(dir.path()), Vec::<String>::new());
}

/// A network of several modes (a small one, trained here for two epochs) records each
/// window's modes and their regions under its pedestrian, and plays them out on
/// `horizon`; the one-mode networks record none, and the key names both.
#[test]
fn a_network_of_several_modes_records_its_modes() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("k3");
    let out = small_training(&["--modes", "3", "--epochs", "2", "--no-shrink", "--val-windows", "200"], &model, None);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = dir.path().join("modes.rrd");
    let status = pedcast()
        .args(["log", "--scene", "eth", "--model", "ensemble", "--windows", "10..14", "--model-file"])
        .arg(model.with_extension("json"))
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    verify(&out);
    let rows = rows_per_entity(&out);
    for e in ["forecast/modes", "forecast/modes/ends", "regions/modes"] {
        assert_eq!(pedestrian_rows(&rows, e), 4, "{e}: {rows:?}");
    }
    for e in ["/scene/playout/modes", "/scene/playout/modes/ends", "/scene/playout/regions/modes"] {
        assert_eq!(rows.get(e), Some(&12), "{e}: {rows:?}");
    }
    for e in ["/key/modes", "/key/mode_regions"] {
        assert_eq!(rows.get(e), Some(&1), "{e}: {rows:?}");
    }
    let one = dir.path().join("one.rrd");
    let status = pedcast()
        .args(["log", "--scene", "eth", "--model", "ensemble", "--windows", "10..12", "--out"])
        .arg(&one)
        .args(["--model-file", "data/models/experiments/loo-eth-k1-ensemble.json"])
        .status()
        .unwrap();
    assert!(status.success());
    assert_eq!(pedestrian_rows(&rows_per_entity(&one), "forecast/modes"), 0, "one mode: no modes entity");
}

/// A left turn turns left on screen: the scenario's track turns counter-clockwise in
/// the ground plane, and the recording's transform at `/scene` mirrors y so that the
/// 2D view, which draws +y downward, shows it counter-clockwise too.
#[test]
fn a_left_turn_turns_left_in_the_viewer() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("turn.rrd");
    let status = pedcast()
        .args(["log", "--source", "scenarios", "--scene", "turn_left", "--model", "kf", "--windows", "0..11"])
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    verify(&out);
    // The transform: a scale of (1, -1, 1) at /scene and at /calibration (static:
    // on every timeline).
    let scale = |entity: &str| -> Vec<f64> {
        let r = entity_rows(&out, entity, "horizon");
        let s = &r.last().unwrap_or_else(|| panic!("no transform at {entity}"))["Transform3D:scale"][0];
        s.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect()
    };
    let s = scale("/scene");
    assert_eq!(s, vec![1.0, -1.0, 1.0], "scene transform {s:?}");
    assert_eq!(scale("/calibration"), vec![1.0, -1.0, 1.0]);
    // The first window's observed track and truth (its playout at 4.8 s): where the
    // scenario turns, the heading change is counter-clockwise in the ground plane.
    let points = |v: &Value| -> Vec<[f64; 2]> {
        v.as_array().unwrap().iter().map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()]).collect()
    };
    let observed = entity_rows(&out, "/scene/playout/observed/points", "horizon");
    let truth = entity_rows(&out, "/scene/playout/truth/points", "horizon");
    let mut pts = points(&observed[0]["Points2D:positions"]);
    pts.extend(points(&truth.last().unwrap()["Points2D:positions"]));
    assert_eq!(pts.len(), 20, "{observed:?} {truth:?}");
    let (a, b) = (pts[0], pts[pts.len() - 1]);
    let m = pts[pts.len() / 2];
    let cross = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| (q[0] - p[0]) * (r[1] - q[1]) - (q[1] - p[1]) * (r[0] - q[0]);
    // In the ground plane (y up), a left turn is counter-clockwise: cross > 0.
    let world = cross(a, m, b);
    assert!(world > 0.0, "the scenario's last window does not turn left: {pts:?}");
    // On screen: the transform scales y by s[1], then the view draws y downward, which
    // flips the turn's sense once more. Counter-clockwise on screen is what a viewer
    // reads as a left turn.
    let on_screen = |p: [f64; 2]| [p[0], s[1] * p[1]];
    let screen_cross = -cross(on_screen(a), on_screen(m), on_screen(b));
    assert!(screen_cross > 0.0, "drawn turning right: {screen_cross}");
}

/// On `time`, every pedestrian present has its own entity with the forecast made for
/// it at that second; a pedestrian without a window 0.4 s later is cleared.
#[test]
fn on_time_every_pedestrian_present_shows_its_latest_forecast() {
    let dir = tempfile::tempdir().unwrap();
    let out = log_hotel(dir.path(), "0..200", &[]);
    let rows = rows_per_entity(&out);
    let peds: Vec<&String> =
        rows.keys().filter(|k| k.starts_with("/scene/pedestrians/") && k.ends_with("/forecast")).collect();
    assert!(peds.len() >= 3, "{peds:?}");
    // Each window's forecast is under its pedestrian's entity at the window's second.
    let ids = rows_of(&out, "/identity/pedestrian");
    let info = rows_of(&out, "/window_info");
    let mut at: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for (id, w) in ids.iter().zip(&info) {
        let ped = id.last().unwrap().trim_matches(['[', ']']).to_string();
        at.entry(ped).or_default().push(seconds(&w[2]));
    }
    let mut present_at_once = BTreeMap::<String, usize>::new();
    for (ped, times) in &at {
        let forecast = rows_of(&out, &format!("/scene/pedestrians/{ped}/forecast"));
        let logged: Vec<f64> = forecast.iter().map(|r| seconds(&r[2])).collect();
        assert_eq!(&logged, times, "{ped}");
        for t in times {
            *present_at_once.entry(format!("{t:.2}")).or_default() += 1;
        }
        // Cleared 0.4 s after its last window.
        let clears = rows_of(&out, &format!("/scene/pedestrians/{ped}"));
        let last = times.iter().cloned().fold(f64::MIN, f64::max);
        assert!(clears.iter().any(|r| (seconds(&r[2]) - (last + 0.4)).abs() < 1e-6), "{ped}: {clears:?}");
    }
    // Several pedestrians at one second: the crowd, not one at a time.
    assert!(present_at_once.values().any(|&n| n >= 2), "{present_at_once:?}");
    // The windows are recorded in the order of their second.
    let times: Vec<f64> = info.iter().map(|r| seconds(&r[2])).collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]), "{times:?}");
}

/// On `horizon`, a one-window recording plays out its regions growing, with the
/// track and the truth up to each step, in a static frame that holds them all.
#[test]
fn a_one_window_recording_plays_out_its_regions_growing() {
    let dir = tempfile::tempdir().unwrap();
    let out = log_hotel(dir.path(), "40", &[]);
    let rows = rows_per_entity(&out);
    assert_eq!(rows.get("/scene/playout/observed"), Some(&1));
    // The aleatoric rings, one strip each (the total's are dashes where it lies on
    // the aleatoric ring; see below).
    let regions = entity_rows(&out, "/scene/playout/regions/aleatoric", "horizon");
    let totals = entity_rows(&out, "/scene/playout/regions/total", "horizon");
    let truth = entity_rows(&out, "/scene/playout/truth/points", "horizon");
    assert_eq!((regions.len(), totals.len(), truth.len()), (12, 12, 12));
    for (k, row) in truth.iter().enumerate() {
        // At 0.4 (k + 1) s, the truth up to step k.
        assert!((row["index"].as_f64().unwrap() - 0.4 * (k + 1) as f64).abs() < 1e-9, "row {k}: {row}");
        assert_eq!(row["Points2D:positions"].as_array().unwrap().len(), k + 1, "row {k}");
    }
    // Regions grow: as many rings as the drawn steps up to the step and the current
    // one, and the current ring wider at each step.
    let strips: Vec<&Vec<Value>> = regions.iter().map(|r| r["LineStrips2D:strips"].as_array().unwrap()).collect();
    let counts: Vec<usize> = strips.iter().map(|s| s.len()).collect();
    assert_eq!(counts, vec![1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4]);
    let width = |ring: &Value| -> f64 {
        let xs: Vec<f64> = ring.as_array().unwrap().iter().map(|p| p[0].as_f64().unwrap()).collect();
        xs.iter().cloned().fold(f64::MIN, f64::max) - xs.iter().cloned().fold(f64::MAX, f64::min)
    };
    let current: Vec<f64> = strips.iter().map(|s| width(s.last().unwrap())).collect();
    assert!(current.windows(2).all(|w| w[1] > w[0]), "{current:?}");
    // The frame holds every ring of the playout: the view's bounds do not move.
    let frame = entity_rows(&out, "/scene/frame", "horizon");
    let outline = &frame[0]["LineStrips2D:strips"][0];
    let (x0, x1) = (outline[0][0].as_f64().unwrap(), outline[1][0].as_f64().unwrap());
    for ring in strips.last().unwrap().iter() {
        for p in ring.as_array().unwrap() {
            let x = p[0].as_f64().unwrap();
            assert!(x >= x0 && x <= x1, "{x} outside the frame {x0}..{x1}");
        }
    }
    // The window panel names the window played out.
    assert_eq!(entity_rows(&out, "/window_info/playout", "horizon").len(), 1);
    // At 4.8 s hotel's total lies within 10 % of its aleatoric ring: dashed, every
    // other segment of its ring as a strip of two points; a ring of its own is one
    // strip of many.
    let last = totals[11]["LineStrips2D:strips"].as_array().unwrap();
    let dashes = last.iter().filter(|s| s.as_array().unwrap().len() == 2).count();
    let whole = last.iter().filter(|s| s.as_array().unwrap().len() > 2).count();
    assert!(dashes >= 10 && dashes + whole > 4, "{dashes} dashes, {whole} rings");
}

/// A user's CSV logs like a built-in source.
#[test]
fn a_users_csv_logs_to_a_recording() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("mine.csv");
    let mut text = String::from("id,t,x,y\n");
    for id in 0..3 {
        for k in 0..30 {
            let t = k as f64 * 0.4;
            text.push_str(&format!("{id},{t},{},{}\n", 1.2 * t, id as f64 + if id == 2 { 0.05 * t * t } else { 0.0 }));
        }
    }
    std::fs::write(&csv, text).unwrap();
    let out = dir.path().join("mine.rrd");
    let o = pedcast()
        .args(["log", "--csv"])
        .arg(&csv)
        // Each track's 23 windows to its end (the last 12 with a partial truth): 0's are
        // 0..23, 2's 46..69.
        .args(["--model", "ensemble", "--tracks", "0,2", "--windows", "0..5,64..69", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    verify(&out);
    let rows = rows_per_entity(&out);
    assert_eq!(rows.get("/window_info"), Some(&10), "{rows:?}");
    assert!(rows.contains_key("/scene/pedestrians/0/forecast") && rows.contains_key("/scene/pedestrians/2/forecast"));
    // Track 2's last five windows (4 to 0 future samples recorded) are drawn, not scored.
    assert_eq!(rows.get("/metrics/error/ade"), Some(&5), "{rows:?}");
    assert!(!rows.contains_key("/scene/pedestrians/1/forecast"));
    // The summary names the model as the terminal app does.
    let summary = entity_rows(&out, "/summary", "window");
    let text = summary.last().unwrap()["TextDocument:text"].to_string();
    assert!(text.contains("all-ensemble (M = 3, K = 20, shipped)") && text.contains("| R level | 5 % |"), "{text}");
    // It says what the key's modes are.
    assert!(text.contains("`modes` (blue): at most 8 of its futures"), "{text}");
    // The shares of the total variance: a stacked bar per drawn step, its numbers in
    // the summary (an ensemble's epistemic share, too thin to see, reads there).
    for kind in ["aleatoric", "epistemic", "sensing"] {
        assert_eq!(rows.get(&format!("/shares/{kind}")), Some(&1), "{rows:?}");
    }
    assert!(text.contains("Shares of the total variance") && text.contains("epistemic 0."), "{text}");
}

/// The Arrow types of timeline `name`'s column over every chunk of `path`, from `rerun
/// rrd print -vvv` (the column's header cell, then its `type:` cell below it).
fn timeline_types(path: &Path, name: &str) -> std::collections::BTreeSet<String> {
    let out = Command::new(rerun_cli()).args(["rrd", "print", "-vvv"]).arg(path).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = text.lines().collect();
    let cells = |line: &str| {
        line.split('┆')
            .map(|c| c.trim_matches(|ch: char| ch == '│' || ch.is_whitespace()).to_string())
            .collect::<Vec<_>>()
    };
    let mut types = std::collections::BTreeSet::new();
    for (i, line) in lines.iter().enumerate() {
        let header = cells(line);
        // Below the header: a `---` rule, then the types.
        if let Some(col) = header.iter().position(|c| c == name) {
            let below = lines[i + 1..].iter().take(3).map(|l| cells(l).get(col).cloned().unwrap_or_default());
            types.extend(below.filter(|t| t.starts_with("type:")).take(1));
        }
    }
    types
}

/// Scene times that are dates (a robot's stamps since 1970) go on `time` as timestamps,
/// which the viewer shows as the date and time of day; times from 0 stay durations.
#[test]
fn scene_times_since_1970_are_dates_on_the_time_timeline() {
    let dir = tempfile::tempdir().unwrap();
    for (name, t0) in [("stamped", 1_700_000_000.0), ("plain", 0.0)] {
        let csv = dir.path().join(format!("{name}.csv"));
        let mut text = String::from("id,t,x,y\n");
        for k in 0..30 {
            text.push_str(&format!("7,{},{},0\n", t0 + k as f64 * 0.4, 0.5 * k as f64));
        }
        std::fs::write(&csv, text).unwrap();
        let out = dir.path().join(format!("{name}.rrd"));
        let o = pedcast().args(["log", "--model", "kf", "--csv"]).arg(&csv).arg("--out").arg(&out).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        verify(&out);
        let types = timeline_types(&out, "time");
        let want = if t0 > 0.0 { "type: Timestamp(ns)" } else { "type: Duration(ns)" };
        assert_eq!(types.into_iter().collect::<Vec<_>>(), [want.to_string()], "{name}");
    }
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

/// A long recording has its panels over all windows early in the file too (after 256
/// windows, over those), so that the viewer draws them before the file has loaded; the
/// last of them, at the end, is over every window.
#[test]
fn a_long_recording_has_its_panels_early_and_whole_at_the_end() {
    let dir = tempfile::tempdir().unwrap();
    let out = log_hotel(dir.path(), "0..300", &[]);
    verify(&out);
    let rows = rows_per_entity(&out);
    for e in ["/calibration/before", "/horizon/error", "/scene/frame", "/shares/aleatoric"] {
        assert_eq!(rows.get(e), Some(&2), "{e}: {rows:?}");
    }
    // A query sees the last of a static entity's values: the summary over all 300.
    let summary = entity_rows(&out, "/summary", "window");
    let text = summary.last().unwrap()["TextDocument:text"].to_string();
    assert!(text.contains("Calibration of the 300 windows"), "{text}");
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
    assert_eq!(pedestrian_rows(&rows_per_entity(&a), "regions/total"), 4);
    assert_eq!(rows_per_entity(&b).get("/window_info"), Some(&3));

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
    assert!(!c.exists());
    assert_eq!(leftovers(dir.path()), Vec::<String>::new());
}

#[test]
fn sigint_leaves_a_valid_recording_or_none() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("univ.rrd");
    let child = pedcast()
        .args(["log", "--scene", "univ", "--model", "ensemble", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until it is writing, then interrupt.
    let start = std::time::Instant::now();
    while leftovers(dir.path()).is_empty() && start.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    std::thread::sleep(std::time::Duration::from_millis(1500));
    Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    let result = child.wait_with_output().unwrap();
    // Exit 130 as shells do, so that a script can tell an interrupted run from a whole one.
    assert_eq!(result.status.code(), Some(130), "{:?}", result.status);
    assert_eq!(leftovers(dir.path()), Vec::<String>::new(), "partial file left behind");
    let stdout = String::from_utf8_lossy(&result.stdout);
    // It had been writing for 1.5 s: the recording holds the windows done, whole.
    assert!(out.exists(), "no recording after an interrupt: {stdout}");
    verify(&out);
    assert!(stdout.contains("interrupted"), "{stdout}");
    let rows = rows_per_entity(&out);
    let n = rows["/window_info"];
    assert!(n > 0 && n < 24_334, "{n} windows");
    assert!(stdout.contains(&format!("{n} of 24334")), "{stdout}");
}

#[test]
fn a_training_run_records_loss_and_validation_per_member() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("train.rrd");
    let out = small_training(&["--epochs", "3", "--patience", "5"], &dir.path().join("m"), Some(&rec));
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
        if got.get("/window_info") == Some(&6) && got.get("/calibration/before") == Some(&1) {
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

/// Two runs writing one recording: the second is refused with a clear error while the
/// first runs, and the first ends with a whole file (it lost its work before, when the
/// second removed its temporary file). A writer killed outright holds no lock after it
/// ends (the kernel's), and the partial file it left is removed by the next.
#[test]
fn two_writers_of_one_recording_end_with_one_whole_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("same.rrd");
    // A long run writing `out`, once its temporary file is there.
    let long_writer = || {
        let child = pedcast()
            .args(["log", "--scene", "univ", "--model", "ensemble", "--windows", "0..6000", "--out"])
            .arg(&out)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let start = std::time::Instant::now();
        while !leftovers(dir.path()).iter().any(|n| n.ends_with(".tmp")) && start.elapsed().as_secs() < 60 {
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        child
    };
    let first = long_writer();
    let second = pedcast()
        .args(["log", "--scene", "hotel", "--model", "kf", "--windows", "0..3", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(1), "{err}");
    assert!(err.contains("same.rrd") && err.contains("is writing this recording"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    let first = first.wait_with_output().unwrap();
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    verify(&out);
    assert_eq!(rows_per_entity(&out).get("/window_info"), Some(&6000));
    assert_eq!(leftovers(dir.path()), Vec::<String>::new());
    // A run killed outright while writing: the kernel drops its lock, and the next run
    // writes the file and removes the partial one left.
    let mut killed = long_writer();
    killed.kill().unwrap();
    killed.wait().unwrap();
    assert!(leftovers(dir.path()).iter().any(|n| n == &format!("same.rrd.{}.tmp", killed.id())));
    // A lock file naming a pid that runs (this test's: a pid reused by another
    // program) is no lock: only the kernel's lock on it counts.
    std::fs::write(dir.path().join("same.rrd.lock"), std::process::id().to_string()).unwrap();
    let third = log_hotel(dir.path(), "0..3", &[]);
    verify(&third);
    let o = pedcast()
        .args(["log", "--scene", "hotel", "--model", "kf", "--windows", "0..3", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("left by a run that is gone"));
    verify(&out);
    assert_eq!(leftovers(dir.path()), Vec::<String>::new());
}

/// Two jobs of a plan whose outputs are one file spelled two ways are refused before
/// anything is written.
#[test]
fn a_plan_with_one_file_spelled_two_ways_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("a/sub")).unwrap();
    let (one, two) = (dir.path().join("a/p.rrd"), dir.path().join("a/./sub/../p.rrd"));
    let plan = dir.path().join("plan.toml");
    std::fs::write(
        &plan,
        format!(
            "[[job]]\nscene = \"hotel\"\nmodel = \"kf\"\nwindows = \"0..2\"\nout = {one:?}\n\n\
             [[job]]\nscene = \"eth\"\nmodel = \"kf\"\nwindows = \"0..2\"\nout = {two:?}\n"
        ),
    )
    .unwrap();
    let out = pedcast().args(["log", "--plan"]).arg(&plan).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("job 2") && err.contains("output of an earlier job"), "{err}");
    assert!(!one.exists());
}

/// A plan takes what the command line takes (`r_level = "auto"`), and a JSON plan's
/// unknown key is named with its line.
#[test]
fn a_plan_takes_auto_and_names_an_unknown_key_with_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("auto.rrd");
    let plan = dir.path().join("plan.toml");
    std::fs::write(
        &plan,
        format!("[[job]]\nscene = \"hotel\"\nmodel = \"kf\"\nwindows = \"0..3\"\nr_level = \"auto\"\nout = {out:?}\n"),
    )
    .unwrap();
    let o = pedcast().args(["log", "--plan"]).arg(&plan).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    verify(&out);
    let summary = entity_rows(&out, "/summary", "window");
    let text = summary.last().unwrap()["TextDocument:text"].to_string();
    assert!(text.contains("auto (estimated"), "{text}");
    let json = dir.path().join("plan.json");
    std::fs::write(&json, "[{\"scene\": \"hotel\", \"model\": \"kf\",\n \"out\": \"a.rrd\"},\n {\"scene\": \"eth\", \"modle\": \"kf\", \"out\": \"b.rrd\"}]").unwrap();
    let o = pedcast().args(["log", "--plan"]).arg(&json).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("plan.json:3:") && err.contains("modle"), "{err}");

    // A job's settings are named as the plan spells its keys, where the command line
    // names its flags (`--combine has no effect with --model kf`).
    std::fs::write(&plan, "[[job]]\nscene = \"hotel\"\nmodel = \"kf\"\ncombine = \"online\"\nout = \"c.rrd\"\n")
        .unwrap();
    let o = pedcast().args(["log", "--plan"]).arg(&plan).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(err.contains("job 1: combine has no effect with model kf, which has no network"), "{err}");
    assert!(!err.contains("--") && !err.contains('`'), "{err}");
    std::fs::write(&plan, "[[job]]\nscene = \"all\"\nmodel = \"kf\"\nout = \"d.rrd\"\n").unwrap();
    let o = pedcast().args(["log", "--plan"]).arg(&plan).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("job 1: scene takes one scene per recording, got 'all'"), "{err}");
}

/// A viewer that accepts the connection and never answers: the run ends within a
/// bounded time with an error that says the viewer did not take the recording, and the
/// file is written whole (it hung without end, leaving only a temporary file).
#[test]
fn a_stalled_viewer_is_an_error_and_the_file_is_still_written() {
    let dir = tempfile::tempdir().unwrap();
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    // Accept and hold every connection, reading nothing.
    let holder = std::thread::spawn(move || {
        let mut held = Vec::new();
        listener.set_nonblocking(true).unwrap();
        let start = std::time::Instant::now();
        while start.elapsed().as_secs() < 40 {
            if let Ok((c, _)) = listener.accept() {
                held.push(c);
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    });
    let out = dir.path().join("stalled.rrd");
    let started = std::time::Instant::now();
    let o = pedcast()
        .args(["log", "--scene", "hotel", "--model", "kf", "--windows", "0..20", "--connect"])
        .arg(format!("rerun+http://127.0.0.1:{port}/proxy"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(started.elapsed().as_secs() < 30, "it took {:?}", started.elapsed());
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("did not take the recording") && err.lines().count() == 1, "{err}");
    verify(&out);
    assert_eq!(rows_per_entity(&out).get("/window_info"), Some(&20));
    assert_eq!(leftovers(dir.path()), Vec::<String>::new());
    drop(holder);
}

/// `pedcast stream --record` saves the live scene and `--connect` streams it to a viewer
/// as it comes: each agent with its forecasts under its own entity, cleared once it has
/// left, the latency per input frame with forecasts; the file is whole and the viewer
/// got the same.
/// Ctrl-C ends a stream at once while it waits for input on a pipe that stays open
/// (issue 30, item 3): what was due is written, the recording is whole, and the exit is
/// 130. Before, the stream sat in a blocking read until the next line came.
#[test]
fn ctrl_c_ends_a_stream_waiting_on_an_open_pipe() {
    use std::io::{BufRead, Write};
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("live.rrd");
    let mut child = pedcast()
        .args(["stream", "--model", "kf", "--record"])
        .arg(&rrd)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    // One agent walking 4 s at 10 Hz: forecasts are due from 2.8 s on (8 samples at 0.4 s).
    for k in 0..=40 {
        let t = k as f64 * 0.1;
        writeln!(stdin, "{{\"t\": {t}, \"agents\": [{{\"id\": \"a\", \"x\": {}, \"y\": 0.0}}]}}", 1.2 * t).unwrap();
    }
    stdin.flush().unwrap();
    // Wait until the stream has answered the last line (its forecast at t = 4 s),
    // then leave the pipe open and press Ctrl-C.
    let mut stdout = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut lines = Vec::new();
    let mut line = String::new();
    while stdout.read_line(&mut line).unwrap() > 0 {
        let v: Value = serde_json::from_str(&line).unwrap();
        line.clear();
        let last = v["t"].as_f64() == Some(4.0);
        lines.push(v);
        if last {
            break;
        }
    }
    assert!(!lines.is_empty());
    // SAFETY: signalling our own child.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) }, 0);
    let start = std::time::Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        assert!(start.elapsed().as_secs() < 30, "the stream did not end on Ctrl-C with its input open");
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    drop(stdin);
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(status.code(), Some(130), "{err}");
    assert!(err.contains("interrupted by Ctrl-C") && err.contains("the recording is whole"), "{err}");
    verify(&rrd);
    let rows = rows_per_entity(&rrd);
    assert_eq!(rows.get("/scene/pedestrians/a/forecast"), Some(&lines.len()), "{rows:?}");
    assert_eq!(leftovers(dir.path()), Vec::<String>::new());
}

#[test]
fn a_stream_records_its_live_scene_and_streams_it_to_a_viewer() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.jsonl");
    let mut text = String::new();
    // Three agents at 10 Hz for 15 s; agent 2 leaves after 6 s.
    for k in 0..150 {
        let t = k as f64 * 0.1;
        let agents: Vec<String> = (0..3)
            .filter(|&a| a != 2 || t <= 6.0)
            .map(|a| format!("{{\"id\": \"{a}\", \"x\": {}, \"y\": {}}}", 3.0 * a as f64 + 1.3 * t, 0.2 * a as f64 * t))
            .collect();
        text.push_str(&format!("{{\"t\": {t}, \"agents\": [{}]}}\n", agents.join(", ")));
    }
    std::fs::write(&input, text).unwrap();
    let received = dir.path().join("received.rrd");
    let viewer = common::SavingViewer::start(&received);
    let rrd = dir.path().join("live.rrd");
    let out = pedcast()
        .args(["stream", "--model", "ensemble", "--combine", "online", "--in"])
        .arg(&input)
        .arg("--record")
        .arg(&rrd)
        .args(["--connect", &viewer.url()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    verify(&rrd);
    let forecasts: Vec<Value> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let rows = rows_per_entity(&rrd);
    for a in ["0", "1", "2"] {
        let n = forecasts.iter().filter(|f| f["pedestrian"] == a).count();
        assert!(n > 0);
        for what in ["forecast", "position", "track", "regions/total"] {
            assert_eq!(rows.get(&format!("/scene/pedestrians/{a}/{what}")), Some(&n), "{a} {what}: {rows:?}");
        }
    }
    // The agent that left is cleared (a row at its own entity); the others are not.
    assert_eq!(rows.get("/scene/pedestrians/2"), Some(&1), "{rows:?}");
    assert_eq!(rows.get("/scene/pedestrians/0"), None);
    let due_frames: std::collections::BTreeSet<String> = forecasts.iter().map(|f| f["t"].to_string()).collect();
    assert_eq!(rows.get("/metrics/latency_ms"), Some(&due_frames.len()));
    for e in ["/summary", "/scene/frame", "/key/total"] {
        assert!(rows.contains_key(e), "{e}");
    }
    let start = std::time::Instant::now();
    loop {
        let got = if received.exists() { rows_per_entity(&received) } else { BTreeMap::new() };
        if got.get("/metrics/latency_ms") == rows.get("/metrics/latency_ms") {
            assert_eq!(got.get("/scene/pedestrians/1/forecast"), rows.get("/scene/pedestrians/1/forecast"));
            break;
        }
        assert!(start.elapsed().as_secs() < 30, "the viewer received {got:?}");
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
}

/// `log --forecasts FILE` records another model's forecasts: the chosen windows the
/// file has a line for, named by the file's model; a bad line writes nothing.
#[test]
fn a_forecasts_file_logs_its_windows_and_a_bad_one_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let o = pedcast().args(["forecast", "--model", "kf", "--scene", "hotel", "--windows", "3,5,9"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap().replace("\"model\":\"kf\"", "\"model\":\"outside\"");
    let file = dir.path().join("outside.jsonl");
    std::fs::write(&file, &text).unwrap();
    let out = dir.path().join("outside.rrd");
    let o = pedcast()
        .args(["log", "--scene", "hotel", "--windows", "0..20", "--forecasts"])
        .arg(&file)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains(": 3 lines: 3 matched to 20 windows, 0 unmatched, 0 duplicated"), "{stderr}");
    verify(&out);
    assert_eq!(rows_of(&out, "/window_info").len(), 3);
    let summary = entity_rows(&out, "/summary", "window");
    let md = summary.last().unwrap()["TextDocument:text"].to_string();
    assert!(md.contains("outside (forecasts from"), "{md}");
    // A covariance that is not positive definite, on the second line: one line, nothing written.
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    lines[1] = lines[1].replacen("\"predictive\":[[", "\"predictive\":[[-", 1);
    std::fs::write(&file, lines.join("\n")).unwrap();
    let bad = dir.path().join("bad.rrd");
    let o =
        pedcast().args(["log", "--scene", "hotel", "--forecasts"]).arg(&file).arg("--out").arg(&bad).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("outside.jsonl:2: `predictive` at step 1 (0.4 s)") && err.lines().count() == 1, "{err}");
    assert!(!bad.exists());
}
