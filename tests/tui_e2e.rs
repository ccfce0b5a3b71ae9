//! The real binary in a terminal (tmux): pick a built-in scenario, forecast, record the
//! window, quit; the recording verifies with the Rerun CLI.

mod common;

use assert_cmd::cargo::cargo_bin;
use common::rerun_cli;
use std::process::Command;
use std::time::{Duration, Instant};

fn tmux(args: &[&str]) -> String {
    let out = Command::new("tmux").args(args).output().expect("tmux is installed (scripts/test.sh checks)");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn wait_for(session: &str, text: &str) -> String {
    let start = Instant::now();
    loop {
        let screen = tmux(&["capture-pane", "-p", "-t", session]);
        if screen.contains(text) {
            return screen;
        }
        assert!(start.elapsed() < Duration::from_secs(60), "'{text}' never appeared:\n{screen}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Starts `cmd` (the terminal app) in a tmux session, opens the first source (a
/// built-in scenario), waits for the forecast, records the window with `w`; returns
/// the screen that says it was written.
fn start_open_and_record(session: &str, cmd: &str) -> String {
    tmux(&["new-session", "-d", "-s", session, "-x", "100", "-y", "30", cmd]);
    wait_for(session, "sources");
    tmux(&["send-keys", "-t", session, "Enter"]);
    wait_for(session, "walk_normal windows: 66");
    wait_for(session, "t (s)");
    tmux(&["send-keys", "-t", session, "w"]);
    wait_for(session, "wrote recordings/")
}

#[test]
fn pick_a_scenario_forecast_record_and_quit() {
    let dir = tempfile::tempdir().unwrap();
    let session = format!("pedcast-e2e-{}", std::process::id());
    let cmd = format!(
        "cd {} && {} --data-dir {}; echo exited $? > {}",
        dir.path().display(),
        cargo_bin("pedcast").display(),
        dir.path().join("data").display(),
        dir.path().join("exit").display()
    );
    let screen = start_open_and_record(&session, &cmd);
    assert!(screen.contains("walk_normal-ensemble-r5-w0.rrd"), "{screen}");
    tmux(&["send-keys", "-t", &session, "q"]);
    let exit = dir.path().join("exit");
    let start = Instant::now();
    while !exit.exists() && start.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(100));
    }
    let _ = Command::new("tmux").args(["kill-session", "-t", &session]).output();
    assert_eq!(std::fs::read_to_string(&exit).unwrap().trim(), "exited 0");
    let rrd = dir.path().join("recordings/walk_normal-ensemble-r5-w0.rrd");
    let out = Command::new(rerun_cli()).args(["rrd", "verify"]).arg(&rrd).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// `pedcast tui --connect URL`: `w` also streams the recording to a Rerun process on
/// loopback (started here, saving what arrives).
#[test]
fn record_streams_to_a_connected_viewer() {
    let dir = tempfile::tempdir().unwrap();
    let received = dir.path().join("received.rrd");
    let viewer = common::SavingViewer::start(&received);
    let session = format!("pedcast-e2e-connect-{}", std::process::id());
    let cmd = format!(
        "cd {} && {} --data-dir {} tui --connect {}",
        dir.path().display(),
        cargo_bin("pedcast").display(),
        dir.path().join("data").display(),
        viewer.url(),
    );
    start_open_and_record(&session, &cmd);
    tmux(&["send-keys", "-t", &session, "q"]);
    // What arrived: one window's forecast.
    let start = Instant::now();
    let rows = loop {
        let out = Command::new(rerun_cli()).args(["rrd", "print"]).arg(&received).output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        if text.contains("/scene/window/truth") && text.contains("/calibration/before") {
            break text;
        }
        assert!(start.elapsed() < Duration::from_secs(30), "the viewer received:\n{text}");
        std::thread::sleep(Duration::from_millis(200));
    };
    let _ = Command::new("tmux").args(["kill-session", "-t", &session]).output();
    drop(viewer);
    assert!(rows.contains("/scene/crowd/tracks") && rows.contains("/identity/pedestrian"), "{rows}");
}
