//! The real binary in a terminal (tmux): pick a built-in scenario, forecast, record the
//! window, quit; the recording verifies with the Rerun CLI.

use assert_cmd::cargo::cargo_bin;
use std::path::PathBuf;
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

fn rerun_cli() -> PathBuf {
    std::env::var("PEDCAST_RERUN").map(PathBuf::from).unwrap_or_else(|_| {
        PathBuf::from(std::env::var("HOME").unwrap_or_default()).join(".cache/pedcast-venv/bin/rerun")
    })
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
    tmux(&["new-session", "-d", "-s", &session, "-x", "100", "-y", "30", &cmd]);
    wait_for(&session, "sources");
    tmux(&["send-keys", "-t", &session, "Enter"]);
    wait_for(&session, "walk_normal windows: 66");
    wait_for(&session, "t (s)");
    tmux(&["send-keys", "-t", &session, "w"]);
    let screen = wait_for(&session, "wrote recordings/");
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
