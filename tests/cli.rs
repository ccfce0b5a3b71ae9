//! The `pedcast` binary end to end: data stats, eval tables, and the one-line errors
//! for bad input.

mod common;

use assert_cmd::Command;
use predicates::prelude::*;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn pedcast() -> Command {
    let mut c = Command::cargo_bin("pedcast").unwrap();
    c.env("NO_COLOR", "1").env_remove("PEDCAST_DATA_DIR").current_dir(common::repo());
    c
}

fn json_rows(args: &[&str]) -> Vec<Value> {
    let out = pedcast().args(args).output().unwrap();
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice::<Value>(&out.stdout).unwrap().as_array().unwrap().clone()
}

#[test]
fn data_stats_gives_the_loo_test_window_counts() {
    let rows = json_rows(&["data", "stats", "--format", "json"]);
    let want = [("eth", 364), ("hotel", 1197), ("univ", 24334), ("zara1", 2356), ("zara2", 5910)];
    for (scene, n) in want {
        let row = rows
            .iter()
            .find(|r| r["source"] == "eth_ucy" && r["scene"] == scene && r["split"] == "test")
            .unwrap_or_else(|| panic!("no row for {scene}"));
        assert_eq!(row["windows"], n, "{scene}");
        assert!(row["tracks"].as_u64().unwrap() > 0);
    }
    for r in &rows {
        for k in ["source", "scene", "split", "tracks", "windows"] {
            assert!(r.get(k).is_some(), "missing key {k} in {r}");
        }
    }
    assert_eq!(rows.iter().filter(|r| r["source"] == "vru").count(), 4);
    assert_eq!(rows.iter().filter(|r| r["source"] == "scenario").count(), 5);
}

/// Reads ETH/UCY files and computes the constant-velocity ADE and FDE on clean data,
/// written here from the definitions, independently of the library.
fn independent_cv(files: &[std::path::PathBuf]) -> (usize, f64, f64) {
    let (mut n, mut ade_sum, mut fde_sum) = (0usize, 0.0, 0.0);
    for f in files {
        let mut peds: BTreeMap<String, Vec<(i64, f64, f64)>> = BTreeMap::new();
        for line in std::fs::read_to_string(f).unwrap().lines() {
            let v: Vec<&str> = line.split_whitespace().collect();
            if v.len() != 4 {
                continue;
            }
            let frame = v[0].parse::<f64>().unwrap() as i64;
            peds.entry(v[1].to_string()).or_default().push((frame, v[2].parse().unwrap(), v[3].parse().unwrap()));
        }
        for (_, mut s) in peds {
            s.sort_by_key(|p| p.0);
            for start in 0..s.len().saturating_sub(19) {
                let w = &s[start..start + 20];
                if w.windows(2).any(|p| p[1].0 - p[0].0 != 10) {
                    continue;
                }
                let (vx, vy) = (w[7].1 - w[6].1, w[7].2 - w[6].2);
                let mut sum = 0.0;
                let mut last = 0.0;
                for k in 1..=12 {
                    let (px, py) = (w[7].1 + k as f64 * vx, w[7].2 + k as f64 * vy);
                    last = ((px - w[7 + k].1).powi(2) + (py - w[7 + k].2).powi(2)).sqrt();
                    sum += last;
                }
                n += 1;
                ade_sum += sum / 12.0;
                fde_sum += last;
            }
        }
    }
    (n, ade_sum / n as f64, fde_sum / n as f64)
}

#[test]
fn cv_baseline_matches_an_independent_computation() {
    let rows = json_rows(&["eval", "--model", "cv", "--scene", "all", "--r-level", "0", "--format", "json"]);
    assert_eq!(rows.len(), 5);
    for row in &rows {
        let scene = row["scene"].as_str().unwrap();
        let dir = common::repo().join("data/eth_ucy").join(scene).join("test");
        let mut files: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
        files.sort();
        let (n, ade, fde) = independent_cv(&files);
        assert_eq!(row["windows"], n, "{scene}");
        assert!((row["ade"].as_f64().unwrap() - ade).abs() < 1e-9, "{scene} ade {} vs {ade}", row["ade"]);
        assert!((row["fde"].as_f64().unwrap() - fde).abs() < 1e-9, "{scene} fde {} vs {fde}", row["fde"]);
        assert!(row["picp_pred"].is_null() && row["nll"].is_null() && row["mace"].is_null());
    }
}

#[test]
fn eval_json_rows_have_the_documented_keys() {
    let rows = json_rows(&["eval", "--model", "kf", "--scene", "eth,hotel", "--r-level", "5", "--format", "json"]);
    assert_eq!(rows.len(), 2);
    let keys = [
        "model",
        "scene",
        "protocol",
        "r_level",
        "windows",
        "ade",
        "fde",
        "mse",
        "picp_pred",
        "picp_total",
        "mpiw_x",
        "mpiw_y",
        "mpiw",
        "nll",
        "nll_paper",
        "mace",
        "mace_recal",
        "sensing_mse",
        "sensing_rel_rmse",
        "calibration",
        "calibration_recal",
        "mace_online",
        "calibration_online",
        "q",
        "r_level_estimated",
        "step_error",
        "step_sigma",
        "nll_mixture",
        "samples",
        "min_ade",
        "min_fde",
        "min_ade_modes",
        "min_fde_modes",
        "miss_rate",
        "miss_rate_modes",
        "brier_min_fde",
        "nll_kde",
        "share_aleatoric",
        "share_epistemic",
        "share_sensing",
        "sigma_error_spearman",
    ];
    for r in &rows {
        let obj = r.as_object().unwrap();
        assert_eq!(obj.len(), keys.len(), "{r}");
        for k in keys {
            assert!(obj.contains_key(k), "missing {k}");
        }
        assert_eq!(r["model"], "kf");
        assert_eq!(r["protocol"], "loo");
        assert_eq!(r["r_level"], 5.0);
        let picp = r["picp_pred"].as_f64().unwrap();
        assert!(picp > 0.0 && picp < 1.0);
        assert!(r["picp_total"].as_f64().unwrap() >= picp);
        // The filter's forecast has no epistemic part, and its covariance is the same
        // in every window: its sigma cannot rank the errors.
        let shares: Vec<f64> =
            ["share_aleatoric", "share_epistemic", "share_sensing"].iter().map(|k| r[k][3].as_f64().unwrap()).collect();
        assert_eq!(shares[1], 0.0);
        assert!((shares.iter().sum::<f64>() - 1.0).abs() < 1e-12 && shares[2] > 0.0);
        assert!(r["sigma_error_spearman"].is_null());
    }
}

/// `--ood-against`: how well each window's variance tells another source's windows
/// from the scene's own. The filter's variance is the same in every window, so it tells
/// nothing (0.5); an ensemble's varies with the window.
#[test]
fn ood_against_gives_the_aurocs_of_the_variances() {
    let args = |model| {
        vec!["eval", "--model", model, "--scene", "hotel", "--format", "json", "--ood-against", "scenarios:walk_fast"]
    };
    let kf = json_rows(&args("kf"));
    assert_eq!((kf[0]["epistemic_auroc"].as_f64(), kf[0]["total_auroc"].as_f64()), (Some(0.5), Some(0.5)));
    let n = kf[0]["ood_windows"].as_u64().unwrap();
    assert!(n > 10, "{n}");
    let ens = json_rows(&args("ensemble"));
    let a = ens[0]["epistemic_auroc"].as_f64().unwrap();
    assert!(a > 0.0 && a < 1.0 && a != 0.5, "{a}");
    assert_eq!(ens[0]["ood_windows"].as_u64(), Some(n));
    let sp = ens[0]["sigma_error_spearman"].as_f64().unwrap();
    assert!(sp > -1.0 && sp < 1.0, "{sp}");
    one_line_error(
        Path::new("data"),
        &["eval", "--model", "kf", "--ood-against", "nowhere"],
        &["--ood-against nowhere"],
    );
}

#[test]
fn eval_tables_print_for_cv_and_kf() {
    for model in ["cv", "kf"] {
        pedcast().args(["eval", "--model", model, "--scene", "all"]).assert().success().stdout(
            predicate::str::contains("eth")
                .and(predicate::str::contains("zara2"))
                .and(predicate::str::contains("mean")),
        );
    }
    pedcast()
        .args(["eval", "--model", "kf", "--scene", "eth", "--format", "csv"])
        .assert()
        .success()
        .stdout(predicate::str::starts_with("model,scene,protocol,r_level,windows,ade,fde,mse,picp_pred"));
}

#[test]
fn built_in_scenarios_need_no_data() {
    let tmp = tempfile::tempdir().unwrap();
    let out = pedcast()
        .args([
            "--data-dir",
            tmp.path().to_str().unwrap(),
            "eval",
            "--model",
            "kf",
            "--source",
            "scenarios",
            "--format",
            "json",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rows: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(rows.as_array().unwrap().len(), 5);
}

#[test]
fn vru_tracks_evaluate_by_behaviour() {
    let rows = json_rows(&["eval", "--model", "kf", "--source", "vru", "--format", "json"]);
    let scenes: Vec<&str> = rows.iter().map(|r| r["scene"].as_str().unwrap()).collect();
    assert_eq!(scenes, ["moving", "starting", "stopping", "waiting"]);
    assert!(rows.iter().all(|r| r["windows"].as_u64().unwrap() > 0));
    // Served by the all-scene models.
    assert!(rows.iter().all(|r| r["protocol"] == "all"), "{rows:?}");
}

/// A throw-away data folder with one valid training file and the given test file.
fn data_with_test_file(test_text: &str) -> tempfile::TempDir {
    let tmp = tempfile::tempdir().unwrap();
    let scene = tmp.path().join("eth_ucy/eth");
    for split in ["train", "val", "test"] {
        std::fs::create_dir_all(scene.join(split)).unwrap();
    }
    let train: String = (0..25).map(|k| format!("{}\t1.0\t{:.2}\t0.50\n", k * 10, k as f64 * 0.5)).collect();
    std::fs::write(scene.join("train/a_train.txt"), &train).unwrap();
    std::fs::write(scene.join("val/a_val.txt"), &train).unwrap();
    std::fs::write(scene.join("test/biwi_eth.txt"), test_text).unwrap();
    tmp
}

fn one_line_error(dir: &Path, args: &[&str], expect: &[&str]) {
    let out = pedcast().arg("--data-dir").arg(dir).args(args).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
    assert!(err.starts_with("error: "), "{err}");
    for e in expect {
        assert!(err.contains(e), "'{err}' lacks '{e}'");
    }
    assert!(!err.contains("panicked"));
}

#[test]
fn bad_eth_ucy_input_gets_a_one_line_error_with_file_and_line() {
    let good: String = (0..20).map(|k| format!("{}\t1.0\t{:.2}\t0.50\n", k * 10, k as f64 * 0.4)).collect();
    let cases = [
        (format!("{good}200\t1.0\tabc\t0.5\n"), "biwi_eth.txt:21", "not a number"),
        (format!("{good}200\t1.0\tnan\t0.5\n"), "biwi_eth.txt:21", "finite"),
        (format!("{good}100\t1.0\t1.0\t0.5\n"), "biwi_eth.txt:21", "time must increase"),
        (format!("{good}200\t1.0\t1.0\n"), "biwi_eth.txt:21", "expected 4 fields"),
        ("0\t1.0\t0.0\t0.0\n10\t1.0\t0.4\t0.0\n".to_string(), "biwi_eth.txt", "too short"),
    ];
    for (text, place, what) in cases {
        let d = data_with_test_file(&text);
        one_line_error(d.path(), &["eval", "--model", "cv", "--scene", "eth"], &[place, what]);
    }
}

#[test]
fn missing_data_and_unknown_names_get_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    one_line_error(tmp.path(), &["eval", "--model", "cv", "--scene", "eth"], &["eth_ucy", "scripts/fetch-data.sh"]);
    one_line_error(tmp.path(), &["eval", "--model", "kf", "--source", "vru"], &["vru", "scripts/fetch-data.sh"]);
    let out = pedcast().args(["eval", "--model", "cv", "--scene", "atlantis"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("unknown scene 'atlantis'") && err.contains("eth, hotel"), "{err}");
    let out = pedcast().args(["eval", "--model", "transformer"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown model 'transformer'"));
    let out = pedcast().args(["eval", "--model", "kf", "--r-level", "40"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("0 to 20"));
}

/// `--per track` and `--per window` split a CSV's row by pedestrian and by window,
/// keyed in every format; the windows add up to the file's.
#[test]
fn eval_per_track_and_per_window() {
    let tmp = tempfile::tempdir().unwrap();
    let csv = tmp.path().join("three.csv");
    let mut text = String::from("id,t,x,y\n");
    for k in 0..30 {
        let t = k as f64 * 0.4;
        // a and b walk straight; c turns left, so the filter misses it most.
        let (cx, cy) = if t < 6.0 { (t, 2.0) } else { (6.0 + (t - 6.0) * 0.3, 2.0 + (t - 6.0)) };
        text.push_str(&format!("a,{t},{t},0\nb,{t},0,{}\nc,{t},{cx},{cy}\n", 0.9 * t));
    }
    std::fs::write(&csv, text).unwrap();
    let run = |per: &str, format: &str| -> std::process::Output {
        let o = pedcast()
            .args(["eval", "--model", "kf", "--csv"])
            .arg(&csv)
            .args(["--per", per, "--format", format])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        o
    };
    let rows: Vec<Value> = serde_json::from_slice(&run("track", "json").stdout).unwrap();
    assert_eq!(rows.len(), 3);
    let peds: Vec<&str> = rows.iter().map(|r| r["pedestrian"].as_str().unwrap()).collect();
    assert_eq!(peds, ["a", "b", "c"]);
    assert!(rows.iter().all(|r| r["scene"] == "three" && r["windows"] == 11), "{rows:?}");
    let worst = rows.iter().max_by(|x, y| x["ade"].as_f64().partial_cmp(&y["ade"].as_f64()).unwrap()).unwrap();
    assert_eq!(worst["pedestrian"], "c", "the turning track is where the filter fails");
    let scene: Vec<Value> = serde_json::from_slice(&run("scene", "json").stdout).unwrap();
    let mean_ade = rows.iter().map(|r| r["ade"].as_f64().unwrap()).sum::<f64>() / 3.0;
    assert!((scene[0]["ade"].as_f64().unwrap() - mean_ade).abs() < 1e-9, "equal tracks: the scene's ADE is their mean");
    assert!(scene[0].get("pedestrian").is_none());
    let windows: Vec<Value> = serde_json::from_slice(&run("window", "json").stdout).unwrap();
    assert_eq!(windows.len(), 33);
    assert!(windows.iter().all(|r| r["windows"] == 1 && r["start_frame"].is_i64()), "{:?}", windows[0]);
    // CSV and table carry the keys too.
    let csv_out = String::from_utf8(run("window", "csv").stdout).unwrap();
    assert!(csv_out.lines().next().unwrap().starts_with("model,scene,pedestrian,start_frame,"), "{csv_out}");
    assert_eq!(csv_out.lines().count(), 34);
    let table = String::from_utf8(run("track", "table").stdout).unwrap();
    assert!(table.lines().next().unwrap().contains("pedestrian"), "{table}");
}

/// With `--csv FOLDER`, `--scene` picks the CSV scenes (file stems) to forecast; a name
/// that is none of them is refused with the ones there are.
#[test]
fn scene_picks_a_csv_folders_files() {
    let tmp = tempfile::tempdir().unwrap();
    for (name, speed) in [("north", 1.0), ("east", 0.5), ("west", 1.5)] {
        let mut text = String::from("id,t,x,y\n");
        for k in 0..30 {
            let t = k as f64 * 0.4;
            text.push_str(&format!("a,{t},{},0\n", speed * t));
        }
        std::fs::write(tmp.path().join(format!("{name}.csv")), text).unwrap();
    }
    let eval = |scene: &str| {
        pedcast()
            .args(["eval", "--model", "kf", "--format", "json", "--csv"])
            .arg(tmp.path())
            .args(["--scene", scene])
            .output()
            .unwrap()
    };
    let o = eval("west,north");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: Vec<Value> = serde_json::from_slice(&o.stdout).unwrap();
    let scenes: Vec<&str> = rows.iter().map(|r| r["scene"].as_str().unwrap()).collect();
    assert_eq!(scenes, ["west", "north"]);
    let all: Vec<Value> = serde_json::from_slice(&eval("all").stdout).unwrap();
    assert_eq!(all.len(), 3);
    let o = eval("south");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("'south'") && err.contains("east, north, west") && err.lines().count() == 1, "{err}");
}

#[test]
fn user_csv_tracks_and_their_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let good = tmp.path().join("walk.csv");
    let mut text = String::from("id,t,x,y,u,v\n");
    for k in 0..60 {
        let t = k as f64 * 0.2;
        text.push_str(&format!("a,{t},{},{},1.0,0.0\nb,{t},0.0,{},0,0.8\n", 1.0 * t, 0.1, 0.8 * t));
    }
    std::fs::write(&good, &text).unwrap();
    let out =
        pedcast().args(["eval", "--model", "kf", "--csv"]).arg(&good).args(["--format", "json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rows: Value = serde_json::from_slice(&out.stdout).unwrap();
    // 12 s at 0.4 s is 30 samples: 11 windows per pedestrian.
    assert_eq!(rows[0]["windows"], 22);
    assert!(rows[0]["ade"].as_f64().unwrap() < 0.05);

    let cases = [
        ("nan.csv", "id,t,x,y\na,0,0,0\na,0.4,NaN,0\n", "nan.csv:3", "finite"),
        ("back.csv", "id,t,x,y\na,0,0,0\na,0.4,1,0\na,0.2,2,0\n", "back.csv:4", "time must increase"),
        ("hdr.csv", "who,when,x,y\na,0,0,0\n", "hdr.csv:1", "id,t,x,y"),
        ("short.csv", "id,t,x,y\na,0,0,0\na,0.4,1,0\n", "short.csv", "too short"),
        ("empty.csv", "id,t,x,y\n", "empty.csv", "no tracks"),
        ("far.csv", "id,t,x,y\na,0,0,0\na,0.4,1e300,0\n", "far.csv:3", "beyond"),
        ("late.csv", "id,t,x,y\na,0,0,0\na,1e20,1,0\n", "late.csv:3", "seconds"),
    ];
    for (name, body, place, what) in cases {
        let p = tmp.path().join(name);
        std::fs::write(&p, body).unwrap();
        let out = pedcast().args(["eval", "--model", "kf", "--csv"]).arg(&p).output().unwrap();
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains(place) && err.contains(what), "{name}: {err}");
    }
}

#[test]
fn a_huge_time_gap_costs_no_more_than_its_samples() {
    // 30 samples, then one 10^12 s later (a timestamp in ms read as seconds): the
    // resampler must skip the gap at once, not walk it in 0.4 s steps.
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("gap.csv");
    let mut text = String::from("id,t,x,y\n");
    for k in 0..30 {
        text.push_str(&format!("a,{},{},0\n", k as f64 * 0.4, k as f64 * 0.5));
    }
    text.push_str("a,1e12,20,0\n");
    std::fs::write(&p, text).unwrap();
    let t0 = std::time::Instant::now();
    let rows: Value = serde_json::from_slice(
        &pedcast().args(["eval", "--model", "kf", "--format", "json", "--csv"]).arg(&p).output().unwrap().stdout,
    )
    .unwrap();
    assert_eq!(rows[0]["windows"], 11);
    assert!(t0.elapsed().as_secs() < 60, "took {:?}", t0.elapsed());
}

#[test]
fn negative_numbers_get_the_range_error_not_a_parse_error() {
    for args in [
        &["eval", "--model", "kf", "--r-level", "-1"][..],
        &["eval", "--model", "kf", "--q", "-1"],
        &["train", "--model", "ensemble", "--scene", "eth", "--lr", "-1"],
    ] {
        let out = pedcast().args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!err.contains("unexpected argument"), "{args:?}: {err}");
        assert!(err.contains("-1"), "{args:?}: {err}");
    }
}

#[test]
fn data_list_names_every_source() {
    pedcast().args(["data", "list"]).assert().success().stdout(
        predicate::str::contains("eth_ucy")
            .and(predicate::str::contains("vru"))
            .and(predicate::str::contains("scenarios")),
    );
    // Text columns are left-aligned under their header: each header starts where the
    // column's values start.
    let out = pedcast().args(["data", "list"]).output().unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    for (header, value) in [("location", "built in"), ("status", "5 scenarios")] {
        let at = lines[0].find(header).unwrap();
        let row = lines.iter().find(|l| l.contains(value)).unwrap();
        assert_eq!(row.find(value), Some(at), "{header}:\n{text}");
    }
}

/// A scene name of one other source needs no `--source` (`turn_left` is a scenario);
/// `--time A..B` keeps the windows whose last observed second is in the range; a
/// `--windows` that holds none of `--tracks`' windows says so.
#[test]
fn scenes_resolve_in_every_source_and_windows_by_time() {
    let rows = json_rows(&["eval", "--model", "kf", "--scene", "turn_left", "--format", "json"]);
    assert_eq!(
        (rows.len(), rows[0]["scene"].as_str(), rows[0]["protocol"].as_str()),
        (1, Some("turn_left"), Some("all"))
    );
    let all = pedcast().args(["forecast", "--model", "cv", "--scene", "hotel"]).output().unwrap();
    let some = pedcast().args(["forecast", "--model", "cv", "--scene", "hotel", "--time", "60..120"]).output().unwrap();
    let t = |o: &std::process::Output| -> Vec<f64> {
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .map(|l| serde_json::from_str::<Value>(l).unwrap()["t"].as_f64().unwrap())
            .collect()
    };
    let (all, some) = (t(&all), t(&some));
    assert!(!some.is_empty() && some.iter().all(|s| (60.0..120.0).contains(s)), "{some:?}");
    assert_eq!(some.len(), all.iter().filter(|s| (60.0..120.0).contains(*s)).count());
    one_line_error(
        Path::new("data"),
        &["forecast", "--model", "cv", "--scene", "hotel", "--time", "9..3"],
        &["--time", "A < B"],
    );
    let tmp = tempfile::tempdir().unwrap();
    let csv = tmp.path().join("mine.csv");
    let mut text = String::from("id,t,x,y\n");
    for id in ["a", "b", "c"] {
        for k in 0..30 {
            text.push_str(&format!("{id},{},{},0\n", k as f64 * 0.4, k as f64 * 0.5));
        }
    }
    std::fs::write(&csv, text).unwrap();
    let out = tmp.path().join("mine.rrd");
    one_line_error(
        Path::new("data"),
        &[
            "log",
            "--model",
            "kf",
            "--csv",
            csv.to_str().unwrap(),
            "--tracks",
            "c",
            "--windows",
            "5",
            "--out",
            out.to_str().unwrap(),
        ],
        &["--windows 5 holds none of the 23 windows of --tracks c", "theirs are 46..=68"],
    );
}

#[test]
fn default_q_is_the_fit_on_all_recordings() {
    let rows = json_rows(&["fit-q", "--scene", "all-recordings", "--format", "json"]);
    let q = rows[0]["q"].as_f64().unwrap();
    assert!(
        (q / pedcast::forecast::DEFAULT_Q - 1.0).abs() < 0.01,
        "fit {q} vs DEFAULT_Q {}",
        pedcast::forecast::DEFAULT_Q
    );
    // Per-scene fits under loo are close to it: the motion model is shared.
    for r in json_rows(&["fit-q", "--format", "json"]) {
        let qs = r["q"].as_f64().unwrap();
        assert!(qs > 0.5 * q && qs < 2.0 * q, "{r}");
    }
}

#[test]
fn train_writes_a_model_that_eval_loads() {
    let tmp = tempfile::tempdir().unwrap();
    let base = tmp.path().join("m/paper-eth-ensemble");
    let rec = tmp.path().join("train.rrd");
    let out = pedcast()
        .args(["train", "--model", "ensemble", "--scene", "eth", "--protocol", "paper", "--members", "2"])
        .args(["--epochs", "2", "--embed", "8", "--hidden", "16", "--out"])
        .arg(&base)
        .arg("--record")
        .arg(&rec)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("paper-eth-ensemble.json") && stdout.contains("2 epochs"), "{stdout}");
    let settings: Value = serde_json::from_str(&std::fs::read_to_string(base.with_extension("json")).unwrap()).unwrap();
    assert_eq!(settings["train"]["net"]["members"], 2);
    assert_eq!(settings["scene"], "eth");
    // The paper's ETH set: the eth and hotel recordings pooled, split by pedestrian.
    assert_eq!(settings["train_windows"], 1108);
    let bins = pedcast::model::forecaster::NIS_EDGES.len() + 1;
    assert_eq!(settings["shrink"]["factors"].as_array().unwrap().len(), bins, "the shrink is fitted after training");
    assert!(rec.exists());
    assert_eq!(common::temp_leftovers(tmp.path()), Vec::<PathBuf>::new());
    let model = base.with_extension("json");
    let rows = json_rows(&[
        "eval",
        "--model",
        "ensemble",
        "--scene",
        "eth",
        "--protocol",
        "paper",
        "--model-file",
        model.to_str().unwrap(),
        "--format",
        "json",
    ]);
    assert_eq!(rows[0]["windows"], 280);
    assert!(rows[0]["nll"].as_f64().unwrap().is_finite());
    // A diverging run to the same place (loss NaN) writes nothing, exits 1 and leaves
    // the good model as it was.
    let before = (
        std::fs::read(base.with_extension("json")).unwrap(),
        std::fs::read(base.with_extension("safetensors")).unwrap(),
    );
    let out = pedcast()
        .args(["train", "--model", "ensemble", "--scene", "eth", "--protocol", "paper", "--members", "1"])
        .args(["--epochs", "2", "--embed", "8", "--hidden", "16", "--lr", "1e6", "--out"])
        .arg(&base)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("training diverged"));
    let after = (
        std::fs::read(base.with_extension("json")).unwrap(),
        std::fs::read(base.with_extension("safetensors")).unwrap(),
    );
    assert!(before == after, "the diverging run changed the model");
    // The wrong kind, too many members: one-line errors.
    one_line_error(
        Path::new("data"),
        &[
            "eval",
            "--model",
            "dropout",
            "--scene",
            "eth",
            "--protocol",
            "paper",
            "--model-file",
            model.to_str().unwrap(),
        ],
        &["paper-eth-ensemble.json", "--model ensemble"],
    );
    one_line_error(
        Path::new("data"),
        &[
            "eval",
            "--model",
            "ensemble",
            "--scene",
            "eth",
            "--protocol",
            "paper",
            "--members",
            "3",
            "--model-file",
            model.to_str().unwrap(),
        ],
        &["--members 3", "2 member"],
    );
    one_line_error(Path::new("data"), &["train", "--model", "ensemble", "--scene", "eth,hotel"], &["one scene"]);
    one_line_error(
        Path::new("data"),
        &["log", "--model", "kf", "--scene", "all", "--out", "all.rrd"],
        &["--scene takes one scene per recording"],
    );
    one_line_error(
        Path::new("data"),
        &["log", "--model", "kf", "--scene", "hotel", "--out", "hotel.txt"],
        &["hotel.txt: a recording must end in .rrd"],
    );
    one_line_error(
        Path::new("data"),
        &["train", "--model", "ensemble", "--scene", "eth", "--members", "11"],
        &["1 to 10"],
    );
    // A flag the kind of network does not use is still checked.
    one_line_error(
        Path::new("data"),
        &["train", "--model", "ensemble", "--scene", "eth", "--p", "1.5"],
        &["--p must be in [0, 1)"],
    );
    one_line_error(
        Path::new("data"),
        &["train", "--model", "dropout", "--scene", "eth", "--members", "0"],
        &["1 to 10"],
    );
}

#[test]
fn the_terminal_app_without_a_terminal_says_so() {
    one_line_error(Path::new("data"), &[], &["needs a terminal", "pedcast eval"]);
}

#[test]
fn every_shipped_model_loads() {
    let names = pedcast::model::store::shipped_names();
    assert!(!names.is_empty());
    for n in names {
        let (f, s) = pedcast::model::store::load_shipped(n).unwrap().unwrap();
        let kind = pedcast::model::store::NetKind::of(&s.train.method);
        assert_eq!(f.name, kind.to_string());
        assert_eq!(s.scope.model_name(kind), n);
    }
}

#[test]
fn a_trained_model_in_the_data_folder_takes_precedence_over_the_shipped_one() {
    let tmp = tempfile::tempdir().unwrap();
    let eval = |dir: &Path| {
        let out = pedcast()
            .arg("--data-dir")
            .arg(dir)
            .args(["eval", "--model", "ensemble", "--source", "scenarios", "--scene", "walk_slow", "--format", "json"])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice::<Value>(&out.stdout).unwrap()[0]["ade"].as_f64().unwrap()
    };
    let shipped = eval(tmp.path());
    // Train a tiny all-scene-named model from the repository's data into the empty data folder.
    let out = pedcast()
        .args(["train", "--model", "ensemble", "--scene", "eth", "--protocol", "paper", "--members", "1"])
        .args(["--epochs", "1", "--embed", "4", "--hidden", "4", "--out"])
        .arg(tmp.path().join("models/all-ensemble"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let local = eval(tmp.path());
    assert!((local - shipped).abs() > 1e-6, "the local model was not used: {local} vs {shipped}");
}

/// `pedcast report` renders every figure, as SVG and PNG, from a small evaluation.
#[test]
fn report_writes_every_figure_as_svg_and_png() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("figures");
    let run = pedcast()
        .args(["report", "--source", "scenarios", "--scene", "walk_normal,turn_left", "--r-levels", "0,5"])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    // Not on a terminal: a line per evaluation as it starts, never minutes of silence.
    let stderr = String::from_utf8_lossy(&run.stderr);
    let lines: Vec<&str> = stderr.lines().filter(|l| l.starts_with("report: evaluation ")).collect();
    assert!(lines.len() >= 10 && lines[0].starts_with("report: evaluation 1 of "), "{stderr}");
    let stems = [
        "calibration",
        "calibration_online",
        "scenes_ade",
        "scenes_fde",
        "r_level_ade",
        "r_level_nll",
        "ensemble_size",
        "ensemble_size_ade",
        "ensemble_size_picp",
        "ensemble_size_mpiw",
        "horizon_error",
        "horizon_sigma",
    ];
    for stem in stems {
        let svg = std::fs::read_to_string(out.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"), "{stem}");
        assert!(svg.contains("<polyline") || svg.contains("<rect x"), "{stem} draws something");
        let png = std::fs::read(out.join(format!("{stem}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{stem}.png");
    }
    // The per-scene figures name the scenes and every model; the calibration figure both curves.
    let scenes = std::fs::read_to_string(out.join("scenes_ade.svg")).unwrap();
    for name in ["walk_normal", "turn_left", "ensemble", "dropout", "kf"] {
        assert!(scenes.contains(name), "{name}");
    }
    // cv, several times the filter's error, is off the ratio axis: named in the title.
    assert!(scenes.contains("cv, ") && scenes.contains("x kf, is off the axis"), "{scenes}");
    let cal = std::fs::read_to_string(out.join("calibration.svg")).unwrap();
    assert!(cal.contains(">ensemble<") && cal.contains(">ideal<"), "{cal}");
    let online = std::fs::read_to_string(out.join("calibration_online.svg")).unwrap();
    assert!(online.contains("coverage minus nominal level") && online.contains(">ensemble<"));
    // The mean forecast over kf's: kf's own bars are at 1 on the ratio axis.
    assert!(scenes.contains("kf&apos;s ADE") || scenes.contains("kf's ADE"), "{scenes}");
    // The ensemble-size figure counts members: no tick at 1.5.
    let size = std::fs::read_to_string(out.join("ensemble_size.svg")).unwrap();
    assert!(size.contains(">2</text>") && !size.contains(">1.5</text>"), "{size}");
    // The spread over members: whiskers on the ensemble's bars (one per scene, each
    // member alone) and at M = 1 and 2 of the ensemble-size figures (the other
    // contiguous subsets of that size).
    assert_eq!(scenes.matches(r#"class="spread""#).count(), 2, "{scenes}");
    assert!(
        scenes.contains("whiskers: the ensemble&apos;s members alone")
            || scenes.contains("whiskers: the ensemble's members alone")
    );
    assert_eq!(size.matches(r#"class="spread""#).count(), 2, "{size}");
    // PNGs large enough to read on a screen.
    let png = std::fs::read(out.join("calibration.png")).unwrap();
    let width = u32::from_be_bytes([png[16], png[17], png[18], png[19]]);
    assert!(width >= 1200, "{width} px wide");
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 2 * stems.len(), "no temporary files left");
}

/// Output into a closed pipe (`pedcast eval ... 2>&1 | head -c 300` once head has had
/// its bytes) ends pedcast quietly by SIGPIPE, as command-line tools do; it panicked
/// (exit 101) writing its error message to the closed stderr.
#[cfg(unix)]
#[test]
fn output_into_a_closed_pipe_ends_quietly() {
    use std::os::unix::process::ExitStatusExt;
    let mut child = std::process::Command::new(assert_cmd::cargo::cargo_bin("pedcast"))
        .current_dir(common::repo())
        .env_remove("PEDCAST_DATA_DIR")
        .args(["eval", "--model", "kf", "--scene", "eth,hotel", "--format", "json"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Both ends closed before it has written anything (the evaluation takes a while).
    drop(child.stdout.take());
    drop(child.stderr.take());
    let status = child.wait().unwrap();
    assert_eq!(status.signal(), Some(libc_sigpipe()), "{status:?}");
}

/// SIGPIPE's number on Linux and the BSDs.
#[cfg(unix)]
fn libc_sigpipe() -> i32 {
    13
}

/// Where the output goes is checked before the work: a model under a regular file, onto
/// a folder or where its JSON is a folder, and figures into a file, fail at once with a
/// one-line error that names the path, and leave nothing behind.
#[test]
fn outputs_are_checked_before_the_work() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("a-file");
    std::fs::write(&file, "x").unwrap();
    std::fs::create_dir_all(tmp.path().join("folder")).unwrap();
    std::fs::create_dir_all(tmp.path().join("m.json")).unwrap();
    for (out, expect) in [
        (file.join("m"), "is a file, not a folder"),
        (tmp.path().join("folder"), "is a folder"),
        (tmp.path().join("m"), "m.json: is a folder"),
    ] {
        let started = std::time::Instant::now();
        let o = pedcast()
            .args(["train", "--model", "ensemble", "--scene", "eth", "--protocol", "paper", "--epochs", "30"])
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{}: {err}", out.display());
        assert!(err.contains(expect) && err.lines().count() == 1, "{}: {err}", out.display());
        // Refused before a single epoch (30 would take a while).
        assert!(started.elapsed().as_secs() < 10, "{}", out.display());
    }
    let o = pedcast().args(["report", "--out"]).arg(&file).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("is a file, not a folder"));
    // A recording: the same checks and words, not the system's.
    std::fs::create_dir_all(tmp.path().join("folder/x.rrd")).unwrap();
    let locked = tmp.path().join("folder/locked");
    std::fs::create_dir_all(&locked).unwrap();
    let mut cases = vec![
        (file.join("x.rrd"), "is a file, not a folder"),
        (tmp.path().join("folder/x.rrd"), "is a folder: give a file name"),
    ];
    // A folder without write permission (root writes there all the same).
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o500)).unwrap();
    if std::fs::write(locked.join("probe"), "").is_err() {
        cases.push((locked.join("x.rrd"), "cannot write here (permission denied): give a path in a writable folder"));
    }
    for (out, expect) in cases {
        let o = pedcast().args(["log", "--scene", "hotel", "--model", "kf", "--out"]).arg(&out).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{}: {err}", out.display());
        assert!(err.contains(expect) && err.lines().count() == 1, "{}: {err}", out.display());
        assert!(!err.contains("os error"), "{err}");
    }
    std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o700)).unwrap();
    let _ = std::fs::remove_file(locked.join("probe"));
    let mut left: Vec<String> = std::fs::read_dir(tmp.path())
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    assert_eq!(left, ["a-file", "folder", "m.json"]);
}

/// `data list` and `data stats` agree on a scene whose folder is missing: list names it
/// missing (it said every scene was present), stats fails naming it.
#[test]
fn data_list_and_stats_agree_on_a_missing_scene() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(tmp.path().join("eth_ucy")).unwrap();
    for scene in ["eth", "hotel"] {
        let status = std::process::Command::new("cp")
            .arg("-r")
            .arg(common::repo().join("data/eth_ucy").join(scene))
            .arg(tmp.path().join("eth_ucy"))
            .status()
            .unwrap();
        assert!(status.success());
    }
    std::fs::create_dir_all(tmp.path().join("real_world/vru/moving")).unwrap();
    let o = pedcast().arg("--data-dir").arg(tmp.path()).args(["data", "list"]).output().unwrap();
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("present: eth, hotel; missing: univ, zara1, zara2"), "{text}");
    assert!(text.contains("present: moving; missing: starting, stopping, waiting"), "{text}");
    let o = pedcast().arg("--data-dir").arg(tmp.path()).args(["data", "stats"]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("univ") && err.contains("fetch-data.sh"), "{err}");
}

/// A flag with no effect in its combination is refused with a one-line parameter error
/// (exit 2) naming it, never silently ignored; a list naming one scene twice and a
/// header naming a column twice are refused too.
#[test]
fn flags_with_no_effect_are_refused() {
    for (args, names) in [
        (vec!["--model", "kf", "--aci-gamma", "0.05"], "--aci-gamma"),
        (vec!["--model", "kf", "--r-level", "auto", "--q", "0.03"], "--q"),
        (vec!["--model", "ensemble", "--passes", "5"], "--passes"),
        (vec!["--model", "dropout", "--members", "2"], "--members"),
        (vec!["--model", "kf", "--no-shrink"], "--no-shrink"),
        (vec!["--model", "cv", "--model-file", "x.json"], "--model-file"),
        (vec!["--model", "kf", "--threads", "999999999999"], "--threads"),
        (vec!["--model", "kf", "--scene", "hotel,hotel"], "hotel twice"),
        (vec!["--model", "kf", "--passes", "0"], "--passes must be at least 1"),
    ] {
        let o = pedcast().arg("eval").args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(names) && err.lines().count() == 1, "{args:?}: {err}");
    }
    // Online calibration takes --aci-gamma.
    let rows = json_rows(&[
        "eval",
        "--model",
        "kf",
        "--scene",
        "eth",
        "--calibration",
        "online",
        "--aci-gamma",
        "0.05",
        "--format",
        "json",
    ]);
    assert!(rows[0]["mace_online"].as_f64().is_some());
    let tmp = tempfile::tempdir().unwrap();
    let twice = tmp.path().join("twice.csv");
    std::fs::write(&twice, "id,t,x,y,x\na,0,0,0,1\n").unwrap();
    let o = pedcast().args(["eval", "--model", "kf", "--csv"]).arg(&twice).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("twice.csv:1:") && err.contains("column 'x' twice"), "{err}");
    let lacking = tmp.path().join("lacking.csv");
    std::fs::write(&lacking, "id,time,x,y\na,0,0,0\n").unwrap();
    let o = pedcast().args(["eval", "--model", "kf", "--csv"]).arg(&lacking).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("lacks the column t:"), "{err}");
}

/// Messages that needed a fix of their own: a huge field is cut, a NUL byte escaped,
/// the milliseconds warning said once, and `--r-level auto` at an end of its search
/// range says what that means.
#[test]
fn messages_quote_input_safely_and_say_what_a_bound_means() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |name: &str, text: &str, extra: &[&str]| -> String {
        let p = tmp.path().join(name);
        std::fs::write(&p, text).unwrap();
        let o = pedcast().args(["eval", "--model", "kf", "--csv"]).arg(&p).args(extra).output().unwrap();
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let err = run("big.csv", &format!("id,t,x,y\na,0,{},0\n", "7".repeat(5_000_000)), &[]);
    assert!(err.len() < 400 && err.contains("..."), "{} bytes", err.len());
    let err = run("nul.csv", "id,t,x,y\na,0,1\u{0}2,0\n", &[]);
    assert!(err.contains("1\\u{0}2") && !err.contains('\u{0}'), "{err:?}");
    let ms: String = std::iter::once("id,t,x,y\n".to_string())
        .chain((0..40).map(|k| format!("a,{},{},0\n", k * 400, k as f64 * 0.5)))
        .collect();
    let err = run("ms.csv", &ms, &[]);
    assert_eq!(err.matches("median time step").count(), 1, "{err}");
    let clean: String = std::iter::once("id,t,x,y\n".to_string())
        .chain((0..40).map(|k| format!("a,{},{},0\n", k as f64 * 0.4, k as f64 * 0.5)))
        .collect();
    let err = run("clean.csv", &clean, &["--r-level", "auto"]);
    assert!(err.contains("at the low end of the search") && err.contains("a bound, not a measurement"), "{err}");
}

/// A CSV larger than one block of windows is evaluated block by block: the rows per
/// track add up to the file's windows, and the file's ADE is their window-weighted mean.
#[test]
fn a_csv_larger_than_a_block_evaluates_block_by_block() {
    let tmp = tempfile::tempdir().unwrap();
    let csv = tmp.path().join("big.csv");
    let status = std::process::Command::new("python3")
        .arg(common::repo().join("scripts/make-big-csv.py"))
        .arg(&csv)
        .args(["70", "1000"])
        .status()
        .unwrap();
    assert!(status.success());
    let run = |per: &str| -> Vec<Value> {
        let o = pedcast()
            .args(["eval", "--model", "kf", "--format", "json", "--per", per, "--csv"])
            .arg(&csv)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let whole = run("scene");
    let n = whole[0]["windows"].as_u64().unwrap();
    assert!(n > pedcast::request::BLOCK_WINDOWS as u64, "{n} windows fit one block");
    let tracks = run("track");
    assert_eq!(tracks.len(), 70);
    assert_eq!(tracks.iter().map(|r| r["windows"].as_u64().unwrap()).sum::<u64>(), n);
    let weighted: f64 =
        tracks.iter().map(|r| r["ade"].as_f64().unwrap() * r["windows"].as_f64().unwrap()).sum::<f64>() / n as f64;
    assert!((weighted - whole[0]["ade"].as_f64().unwrap()).abs() < 1e-9, "{weighted} {}", whole[0]["ade"]);
}

/// `pedcast forecast` writes one record per window whose metrics are eval's for the
/// same arguments: ADE, FDE and the predictive 1-sigma coverage recomputed here from
/// the records equal eval's; the CSV has the same fields flattened.
#[test]
fn forecast_records_give_evals_metrics() {
    // An ensemble of one mode per member, whose PICP is the moment Gaussian's (the
    // shipped ones have six: theirs is the mixture's, from draws).
    let k1 =
        ["--model", "ensemble", "--scene", "eth", "--model-file", "data/models/experiments/loo-eth-k1-ensemble.json"];
    let out = pedcast().arg("forecast").args(k1).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let records: Vec<Value> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let eval = json_rows(&[&["eval"][..], &k1, &["--format", "json"]].concat());
    assert_eq!(records.len() as u64, eval[0]["windows"].as_u64().unwrap());
    let (mut ade, mut fde, mut inside, mut points) = (0.0, 0.0, 0usize, 0usize);
    for r in &records {
        assert_eq!(r["scene"], "eth");
        assert!(r["model"].as_str().unwrap().starts_with("loo-eth-k1-ensemble (M = 3"), "{}", r["model"]);
        let mean = r["mean"].as_array().unwrap();
        let truth = r["truth"].as_array().unwrap();
        assert_eq!((mean.len(), truth.len(), r["total_outer"].as_array().unwrap().len()), (12, 12, 12));
        let mut sum = 0.0;
        for k in 0..12 {
            let (dx, dy) = (
                truth[k][0].as_f64().unwrap() - mean[k][0].as_f64().unwrap(),
                truth[k][1].as_f64().unwrap() - mean[k][1].as_f64().unwrap(),
            );
            let d = (dx * dx + dy * dy).sqrt();
            sum += d;
            if k == 11 {
                fde += d;
            }
            let c = &r["predictive"][k];
            let (xx, xy, yy) = (c[0].as_f64().unwrap(), c[1].as_f64().unwrap(), c[2].as_f64().unwrap());
            let det = xx * yy - xy * xy;
            let r2 = (yy * dx * dx - 2.0 * xy * dx * dy + xx * dy * dy) / det;
            inside += (r2 <= 1.0) as usize;
            points += 1;
        }
        ade += sum / 12.0;
    }
    let n = records.len() as f64;
    assert!((ade / n - eval[0]["ade"].as_f64().unwrap()).abs() < 1e-9, "{} {}", ade / n, eval[0]["ade"]);
    assert!((fde / n - eval[0]["fde"].as_f64().unwrap()).abs() < 1e-9);
    assert!((inside as f64 / points as f64 - eval[0]["picp_pred"].as_f64().unwrap()).abs() < 1e-9);
    // CSV: a header and a row per window, the truth flattened last.
    let csv = pedcast()
        .args(["forecast", "--model", "kf", "--scene", "eth", "--windows", "0..3", "--format", "csv"])
        .output()
        .unwrap();
    let text = String::from_utf8(csv.stdout).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), 5 + 24 + 5 * 36 + 24 + 5);
    assert_eq!((header[0], header[5], header[header.len() - 6]), ("scene", "mean_1_x", "truth_12_y"));
    assert_eq!(&header[header.len() - 5..], ["truth_steps", "modes", "modes_per_member", "samples", "passes"]);
    assert_eq!(lines.count(), 3);
}

/// A record's `modes` are its mixture: the filter's one Gaussian (its mean and
/// predictive covariance, weight 1), an ensemble's members (weight 1 / M each, their
/// means averaging to the mean), none for cv; `--samples N` adds N paths, the same on
/// every run.
#[test]
fn forecast_records_hold_their_modes_and_samples() {
    let records = |model: &str, samples: &str| -> Vec<Value> {
        let out = pedcast()
            .args(["forecast", "--model", model, "--scene", "eth", "--windows", "0..4", "--samples", samples])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
    };
    for r in records("kf", "0") {
        let modes = r["modes"].as_array().unwrap();
        assert_eq!(modes.len(), 1);
        assert_eq!(modes[0]["weight"], 1.0);
        assert_eq!(modes[0]["mean"], r["mean"]);
        assert_eq!(modes[0]["cov"], r["predictive"]);
        assert!(r.get("samples").is_none());
    }
    assert!(records("cv", "5").iter().all(|r| r["modes"].as_array().unwrap().is_empty() && r.get("samples").is_none()));
    let first = records("ensemble", "7");
    for r in &first {
        let modes = r["modes"].as_array().unwrap();
        assert_eq!(modes.len(), 60, "the shipped loo ensembles have M = 3 members of K = 20 modes");
        let weight = |m: &serde_json::Value| m["weight"].as_f64().unwrap();
        let total: f64 = modes.iter().map(weight).sum();
        assert!((total - 1.0).abs() < 1e-9, "the pooled weights sum to {total}");
        // Each member's 20 weights sum to 1 / M, and the weighted means are the mean.
        for member in modes.chunks(20) {
            let share: f64 = member.iter().map(weight).sum();
            assert!((share - 1.0 / 3.0).abs() < 1e-9, "a member's modes weigh {share}");
        }
        for k in 0..12 {
            for axis in 0..2 {
                let mean: f64 = modes.iter().map(|m| weight(m) * m["mean"][k][axis].as_f64().unwrap()).sum();
                assert!((mean - r["mean"][k][axis].as_f64().unwrap()).abs() < 1e-9);
            }
        }
        let paths = r["samples"].as_array().unwrap();
        assert_eq!((paths.len(), paths[0].as_array().unwrap().len()), (7, 12));
    }
    assert_eq!(first, records("ensemble", "7"));
}

/// The sampled-path keys are drawn per window from seeds of its own: the same figures
/// on one thread or two (to the rounding of the sums' order).
#[test]
fn sampled_paths_do_not_depend_on_the_threads() {
    let keys = ["min_ade", "min_fde", "miss_rate", "brier_min_fde", "nll_kde", "nll_mixture"];
    let run = |threads: &str| {
        json_rows(&["eval", "--model", "ensemble", "--scene", "eth", "--threads", threads, "--format", "json"])
    };
    let (one, two) = (run("1"), run("2"));
    for k in keys {
        // The same draws; the sums over windows differ only in their order.
        let (a, b) = (one[0][k].as_f64().unwrap(), two[0][k].as_f64().unwrap());
        assert!((a - b).abs() < 1e-12 * a.abs().max(1.0), "{k}: {a} against {b}");
    }
    // The best of 20 paths beats the mean path, and a path ends within 2 m of the truth
    // in most windows.
    assert!(one[0]["min_ade"].as_f64().unwrap() < one[0]["ade"].as_f64().unwrap());
    assert!(one[0]["miss_rate"].as_f64().unwrap() < 0.5);
    let none = json_rows(&["eval", "--model", "ensemble", "--scene", "eth", "--samples", "0", "--format", "json"]);
    assert!(none[0]["min_ade"].is_null() && none[0]["samples"].is_null() && none[0]["nll_mixture"].is_number());
    // Too many paths is a parameter error (exit 2), named as the flag, before any work.
    for command in ["eval", "forecast"] {
        let out = pedcast().args([command, "--model", "kf", "--scene", "eth", "--samples", "20000"]).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{command}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--samples must be 0 to 10000 paths per window, got 20000"), "{command}: {err}");
        assert!(out.stdout.is_empty(), "{command} wrote nothing");
    }
}

/// The tracks of a CSV replayed as a stream (scripts/replay.py: one line per sample
/// time, samples at irregular intervals) give the same forecasts as `pedcast forecast
/// --csv` on that CSV; a malformed line, a sample back in time and a non-finite one are
/// each a line on stderr, and the stream goes on.
#[test]
fn a_csv_replayed_as_a_stream_gives_the_batch_forecasts() {
    let tmp = tempfile::tempdir().unwrap();
    let csv = tmp.path().join("walk3.csv");
    let mut text = String::from("id,t,x,y\n");
    for p in 0..3 {
        let (mut x, mut y, mut h, mut t) = (0.0f64, p as f64, 0.0f64, 0.0f64);
        let mut k = 0;
        while t < 14.0 {
            text.push_str(&format!("{p},{t:.3},{x:.4},{y:.4}\n"));
            let dt = 0.05 + 0.25 * (((k * 7 + p * 3) % 11) as f64 / 10.0);
            t += dt;
            h += 0.1 * dt * (p as f64 - 1.0);
            x += 1.2 * dt * h.cos();
            y += 1.2 * dt * h.sin();
            k += 1;
        }
    }
    std::fs::write(&csv, &text).unwrap();
    let replay =
        std::process::Command::new("python3").arg(common::repo().join("scripts/replay.py")).arg(&csv).output().unwrap();
    assert!(replay.status.success());
    let mut lines = String::from_utf8(replay.stdout).unwrap();
    // Bad lines, each refused alone.
    lines.push_str("{\"t\": \"soon\"}\n{\"t\": 1.0, \"agents\": [{\"id\": \"0\", \"x\": 0, \"y\": 0}]}\n");
    lines.push_str("{\"t\": 99.0, \"agents\": [{\"id\": \"9\", \"x\": 1e999, \"y\": 0}]}\n");
    let input = tmp.path().join("in.jsonl");
    std::fs::write(&input, lines).unwrap();
    let out = tmp.path().join("out.jsonl");
    let o = pedcast()
        .args(["stream", "--model", "ensemble", "--scene", "walk3", "--in"])
        .arg(&input)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.lines().count(), 3, "{err}");
    // JSON has no infinity: 1e999 is a malformed line, named with its line number.
    assert!(
        err.contains("in.jsonl:205: not a stream line") && err.contains("in.jsonl:207: not a stream line"),
        "{err}"
    );
    assert!(err.contains("in.jsonl:206: agent 0: time 1 s does not come after"), "{err}");
    let streamed: BTreeMap<(String, i64), Value> = std::fs::read_to_string(&out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .map(|r| ((r["pedestrian"].as_str().unwrap().to_string(), r["start_frame"].as_i64().unwrap()), r))
        .collect();
    let batch = pedcast().args(["forecast", "--model", "ensemble", "--csv"]).arg(&csv).output().unwrap();
    assert!(batch.status.success());
    let batch: Vec<Value> =
        String::from_utf8_lossy(&batch.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert!(batch.len() >= 30, "{} windows", batch.len());
    for b in &batch {
        let key = (b["pedestrian"].as_str().unwrap().to_string(), b["start_frame"].as_i64().unwrap());
        let s = streamed.get(&key).unwrap_or_else(|| panic!("{key:?} not streamed"));
        assert!(s.get("truth").is_none() && s["latency_ms"].as_f64().unwrap() >= 0.0);
        assert_eq!(s["t"], b["t"]);
        for field in ["mean", "aleatoric", "epistemic", "predictive", "sensing", "total_outer"] {
            let (x, y) = (s[field].as_array().unwrap(), b[field].as_array().unwrap());
            for (u, v) in x.iter().zip(y) {
                for (p, q) in u.as_array().unwrap().iter().zip(v.as_array().unwrap()) {
                    assert!((p.as_f64().unwrap() - q.as_f64().unwrap()).abs() < 1e-6, "{key:?} {field}");
                }
            }
        }
    }
    // Every forecast of each, the last 12 grid points of each track included (the
    // batch forecasts a user's tracks to their ends, as the stream does).
    assert_eq!(streamed.len(), batch.len());
    assert_eq!(batch.iter().filter(|b| b["truth_steps"].as_u64() < Some(12)).count(), 3 * 12);
}

/// `pedcast bench` reports the stream's latency key (a measurement, not a timed
/// assertion: only its presence and sign are checked).
#[test]
fn bench_reports_the_stream_latency_key() {
    let o = pedcast().args(["bench", "--part", "infer", "--format", "json"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["stream_p99_ms_50_agents"].as_f64().unwrap() > 0.0, "{v}");
    assert!(v["train_windows_per_s_m1"].is_null());
}

/// `--combine online`: the network weighted online with the filter. On a scenario the
/// combined forecast lies between the two (its ADE no worse than the worse one), the row
/// names both, and the flags that make no sense are refused.
#[test]
fn combine_online_weights_the_network_with_the_filter() {
    let run = |args: &[&str]| -> Value {
        let out = pedcast()
            .args(["eval", "--source", "scenarios", "--scene", "turn_left", "--format", "json"])
            .args(args)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice::<Value>(&out.stdout).unwrap()[0].clone()
    };
    let kf = run(&["--model", "kf"]);
    let net = run(&["--model", "ensemble"]);
    let both = run(&["--model", "ensemble", "--combine", "online"]);
    assert_eq!(both["model"], "ensemble+kf");
    let ade = |v: &Value| v["ade"].as_f64().unwrap();
    assert!(ade(&both) <= ade(&kf).max(ade(&net)) + 1e-9, "{} {} {}", ade(&both), ade(&kf), ade(&net));
    assert_ne!(ade(&both), ade(&net));
    // `pedcast forecast --combine online` writes the forecasts whose ADE eval reports.
    let out = pedcast()
        .args([
            "forecast",
            "--source",
            "scenarios",
            "--scene",
            "turn_left",
            "--model",
            "ensemble",
            "--combine",
            "online",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let records: Vec<Value> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert!(records[0]["model"].as_str().unwrap().contains("weighted online"), "{}", records[0]["model"]);
    let per_window = |r: &Value| {
        let (m, t) = (r["mean"].as_array().unwrap(), r["truth"].as_array().unwrap());
        let d = |a: &Value, b: &Value| {
            (a[0].as_f64().unwrap() - b[0].as_f64().unwrap()).hypot(a[1].as_f64().unwrap() - b[1].as_f64().unwrap())
        };
        m.iter().zip(t).map(|(a, b)| d(a, b)).sum::<f64>() / m.len() as f64
    };
    let ade_lines = records.iter().map(per_window).sum::<f64>() / records.len() as f64;
    assert!((ade_lines - ade(&both)).abs() < 1e-9, "{ade_lines} vs {}", ade(&both));
    let slow = run(&["--model", "ensemble", "--combine", "online", "--combine-eta", "0.01"]);
    assert_ne!(ade(&slow), ade(&both), "the learning rate moves the weights");
    for (args, want) in [
        (vec!["--model", "kf", "--combine", "online"], "--combine has no effect with --model kf, which has no network"),
        (vec!["--model", "ensemble", "--combine-eta", "0.1"], "--combine-eta has no effect without --combine online"),
        (
            vec!["--model", "ensemble", "--combine", "online", "--combine-eta", "-1"],
            "--combine-eta must be a number > 0",
        ),
    ] {
        let out =
            pedcast().args(["eval", "--source", "scenarios", "--scene", "turn_left"]).args(&args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(want),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

/// Told an R level outside the range its sensing head was trained on (2 to 20 %), a
/// network serves the filter's own future sensing covariance (what the head learned to
/// predict, in closed form): no perception error at 0 and 1 %; inside the range, the
/// head's prediction where its check on the validation windows found it close (an
/// error above zero; the shipped all-scene ensemble's serves from 7 %).
#[test]
fn outside_its_training_range_the_sensing_covariance_is_the_filter_s() {
    let sensing = |r: &str| -> f64 {
        let out = pedcast()
            .args(["eval", "--model", "ensemble", "--source", "scenarios", "--scene", "turn_left"])
            .args(["--r-level", r, "--format", "json"])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice::<Value>(&out.stdout).unwrap()[0]["sensing_mse"].as_f64().unwrap()
    };
    assert!(sensing("0") < 1e-20 && sensing("1") < 1e-20, "{} {}", sensing("0"), sensing("1"));
    assert!(sensing("10") > 1e-8, "{}", sensing("10"));
}

/// `pedcast stream --calibration online` serves regions rescaled as the truths arrive
/// (the means as without it), and `--aci-gamma` alone is refused.
#[test]
fn the_stream_recalibrates_online() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("in.jsonl");
    let mut text = String::new();
    for k in 0..120 {
        let t = k as f64 * 0.2;
        let wobble = 0.3 * (k as f64 * 1.7).sin();
        text.push_str(&format!("{{\"t\": {t}, \"agents\": [{{\"id\": 1, \"x\": {}, \"y\": {wobble}}}]}}\n", 1.1 * t));
    }
    std::fs::write(&input, text).unwrap();
    let run = |extra: &[&str]| -> Vec<Value> {
        let out = pedcast().args(["stream", "--model", "kf", "--in"]).arg(&input).args(extra).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect()
    };
    let (raw, online) = (run(&[]), run(&["--calibration", "online", "--aci-gamma", "0.05"]));
    assert_eq!(raw.len(), online.len());
    assert_eq!(raw[50]["mean"], online[50]["mean"]);
    assert_eq!(raw[0]["predictive"], online[0]["predictive"], "nothing has arrived before the first forecast");
    assert_ne!(raw[50]["predictive"], online[50]["predictive"], "the regions moved with the truths");
    let out = pedcast().args(["stream", "--model", "kf", "--aci-gamma", "0.1", "--in"]).arg(&input).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--aci-gamma has no effect without --calibration online"));
}

/// A forecasts file written by `pedcast forecast` reads back to the same metrics: the
/// filter's forecasts (whose sensing is the filter's, as a file's is made) to every
/// key, in JSON lines and CSV; an ensemble's and MC dropout's (whose `passes` say that
/// its modes are copies, merged as the model's are) to every key but those of the
/// sensing, which a file takes from the filter. A duplicated and an unmatched line are counted
/// on one line of stderr, and the rows are of the windows the file has.
#[test]
fn forecasts_written_by_pedcast_read_back_to_the_same_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let write = |model: &str, format: &str, name: &str| {
        let out = pedcast()
            .args(["forecast", "--model", model, "--scene", "hotel", "--windows", "0..40", "--format", format])
            .args(["--samples", "8"])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let path = dir.path().join(name);
        std::fs::write(&path, &out.stdout).unwrap();
        path
    };
    let rows = |model: &str, file: &Path| {
        let out = pedcast()
            .args(["eval", "--model", model, "--scene", "hotel", "--samples", "8", "--format", "json"])
            .args(["--calibration", "online", "--forecasts"])
            .arg(file)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let stderr = String::from_utf8_lossy(&out.stderr).to_string();
        let rows: Vec<Value> = serde_json::from_slice(&out.stdout).unwrap();
        (rows, stderr)
    };
    let sensing_keys = [
        "model",
        "picp_total",
        "step_sigma",
        "sensing_mse",
        "sensing_rel_rmse",
        "nll_paper",
        "share_aleatoric",
        "share_epistemic",
        "share_sensing",
    ];
    for (model, format, name) in [
        ("kf", "jsonl", "kf.jsonl"),
        ("kf", "csv", "kf.csv"),
        ("ensemble", "jsonl", "e.jsonl"),
        ("dropout", "csv", "d.csv"),
    ] {
        let file = write(model, format, name);
        let (rows, stderr) = rows(model, &file);
        assert_eq!(rows.len(), 2);
        assert!(stderr.contains(": 40 lines: 40 matched to 1197 windows, 0 unmatched, 0 duplicated"), "{stderr}");
        assert_eq!((rows[0]["windows"].as_u64(), rows[1]["windows"].as_u64()), (Some(40), Some(40)));
        let (own, read) = (rows[0].as_object().unwrap(), rows[1].as_object().unwrap());
        for (key, value) in own {
            if model == "kf" && key != "model" || !sensing_keys.contains(&key.as_str()) {
                // The same figures, to the last bits that a mixture's sums in another
                // order may change.
                match (read.get(key).and_then(Value::as_f64), value.as_f64()) {
                    (Some(a), Some(b)) => assert!((a - b).abs() <= 1e-12 * (1.0 + b.abs()), "{model} {format}: {key}"),
                    _ => assert_eq!(read.get(key), Some(value), "{model} {format}: {key}"),
                }
            }
        }
        assert!(own["min_ade"].as_f64().unwrap() > 0.0 && own["mace_online"].as_f64().is_some());
    }
    // A line twice and a line of no window: counted, and the rows keep to the matched.
    let file = dir.path().join("kf.jsonl");
    let text = std::fs::read_to_string(&file).unwrap();
    let first = text.lines().next().unwrap();
    let stray = first.replace("\"pedestrian\":\"", "\"pedestrian\":\"x");
    std::fs::write(&file, format!("{text}{first}\n{stray}\n")).unwrap();
    let (rows, stderr) = rows("kf", &file);
    assert!(stderr.contains(": 42 lines: 40 matched to 1197 windows, 1 unmatched, 1 duplicated"), "{stderr}");
    assert_eq!(rows[1]["windows"].as_u64(), Some(40));
}

/// `pedcast report --forecasts FILE`: the file's model is drawn beside pedcast's in the
/// figures at R = 5 %, in a colour of its own.
#[test]
fn report_draws_a_forecasts_file_beside_the_models() {
    let dir = tempfile::tempdir().unwrap();
    let out = pedcast()
        .args(["forecast", "--model", "kf", "--source", "scenarios", "--scene", "walk_normal,turn_left"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let file = dir.path().join("outside.jsonl");
    let text = String::from_utf8(out.stdout).unwrap().replace("\"model\":\"kf\"", "\"model\":\"outside\"");
    std::fs::write(&file, text).unwrap();
    let figures = dir.path().join("figures");
    pedcast()
        .args(["report", "--source", "scenarios", "--scene", "walk_normal,turn_left", "--r-levels", "5"])
        .arg("--out")
        .arg(&figures)
        .arg("--forecasts")
        .arg(&file)
        .assert()
        .success();
    for stem in ["calibration", "scenes_ade", "horizon_error"] {
        let svg = std::fs::read_to_string(figures.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.contains(">outside<") && svg.contains(">kf<"), "{stem}");
    }
    let r_level = std::fs::read_to_string(figures.join("r_level_ade.svg")).unwrap();
    assert!(!r_level.contains(">outside<"), "a file is at one R level");
}

/// `forecast --csv` forecasts from every run of 8 observed samples, the latest
/// included: a track's last windows carry the truth that was recorded (`null` for the
/// latest), and a track of 8 samples is enough; eval scores whole truths only and says
/// how many it left out; `log --csv` records the tracks to their ends.
#[test]
fn a_users_tracks_are_forecast_to_their_ends() {
    let tmp = tempfile::tempdir().unwrap();
    let csv = tmp.path().join("mine.csv");
    let mut text = String::from("id,t,x,y\n");
    for k in 0..25 {
        text.push_str(&format!("a,{},{},0\n", k as f64 * 0.4, k as f64 * 0.5));
    }
    for k in 0..8 {
        text.push_str(&format!("b,{},0,{}\n", k as f64 * 0.4, k as f64 * 0.3));
    }
    std::fs::write(&csv, text).unwrap();
    let out = pedcast().args(["forecast", "--model", "kf", "--csv"]).arg(&csv).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let records: Vec<Value> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let of = |ped: &str| records.iter().filter(|r| r["pedestrian"] == ped).collect::<Vec<_>>();
    let (a, b) = (of("a"), of("b"));
    // a: 25 samples, windows from samples 0 to 17 (the last observed one at 9.6 s).
    assert_eq!(a.len(), 18);
    let last = a.last().unwrap();
    assert_eq!((last["t"].as_f64(), last["truth_steps"].as_u64(), last["truth"].is_null()), (Some(9.6), Some(0), true));
    let steps: Vec<u64> = a.iter().map(|r| r["truth_steps"].as_u64().unwrap()).collect();
    assert_eq!(&steps[5..], &[12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0]);
    assert!(a
        .iter()
        .all(|r| r["truth"].as_array().map_or(0, |t| t.len()) as u64 == r["truth_steps"].as_u64().unwrap()));
    assert_eq!((b.len(), b[0]["truth_steps"].as_u64()), (1, Some(0)));
    let out = pedcast().args(["eval", "--model", "kf", "--csv"]).arg(&csv).args(["--format", "json"]).output().unwrap();
    let rows: Vec<Value> = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(rows[0]["windows"].as_u64(), Some(6));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("6 windows with a whole 4.8 s truth scored; the 13 at the ends of tracks"), "{stderr}");
    let rrd = tmp.path().join("mine.rrd");
    let out = pedcast().args(["log", "--model", "kf", "--csv"]).arg(&csv).arg("--out").arg(&rrd).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("19 windows") || rrd.exists());
}

/// Hostile stream input (issue 30): an invalid UTF-8 byte is one line on stderr and the
/// stream goes on; an agent seen again at t = 1e12 s jumps the gap at once instead of
/// walking it 0.4 s at a time.
#[test]
fn a_stream_survives_bad_bytes_and_a_time_jump() {
    let mut input: Vec<u8> = Vec::new();
    for k in 0..10 {
        input.extend(
            format!(
                "{{\"t\": {}, \"agents\": [{{\"id\": \"a\", \"x\": {}, \"y\": 0}}]}}\n",
                k as f64 * 0.4,
                k as f64 * 0.5
            )
            .bytes(),
        );
    }
    input.extend(b"{\"t\": 4.2, \"agents\": [{\"id\": \"a\", \"x\": \xff, \"y\": 0}]}\n");
    // Line 12: agent b 1000 times in one line: one line on stderr with the count.
    let many: Vec<String> = (0..1000).map(|_| "{\"id\": \"b\", \"x\": 0, \"y\": 0}".to_string()).collect();
    input.extend(format!("{{\"t\": 4.4, \"agents\": [{}]}}\n", many.join(", ")).bytes());
    for k in 0..10 {
        let t = 1e12 + k as f64 * 0.4;
        input.extend(
            format!("{{\"t\": {t}, \"agents\": [{{\"id\": \"a\", \"x\": {}, \"y\": 0}}]}}\n", k as f64 * 0.5).bytes(),
        );
    }
    let out = pedcast()
        .args(["stream", "--model", "kf"])
        .write_stdin(input)
        .timeout(std::time::Duration::from_secs(60))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("<stdin>:11: not UTF-8 text"), "{err}");
    let dup: Vec<&str> = err.lines().filter(|l| l.contains("<stdin>:12:")).collect();
    assert_eq!(dup.len(), 1, "{err}");
    assert!(dup[0].contains("999 samples refused (agents b)"), "{err}");
    let lines: Vec<Value> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    // 3 windows before the bad line (at samples 8 to 10), and the stream goes on after
    // the jump (the run restarts at the grid point after its first sample back).
    let before = lines.iter().filter(|l| l["t"].as_f64().unwrap() < 10.0).count();
    assert_eq!(before, 3, "{lines:?}");
    assert!(lines.iter().any(|l| l["t"].as_f64().unwrap() > 1e11), "{lines:?}");
    // Beyond any grid (1e21 s, epoch nanoseconds): refused at once, no walk of the gap.
    let mut input = String::new();
    for (k, t) in [0.0, 0.4, 1e21, 0.8, 1.7e18].iter().enumerate() {
        input.push_str(&format!("{{\"t\": {t}, \"agents\": [{{\"id\": \"a\", \"x\": {k}, \"y\": 0}}]}}\n"));
    }
    let kf_stream = |input: String| {
        pedcast()
            .args(["stream", "--model", "kf"])
            .write_stdin(input)
            .timeout(std::time::Duration::from_secs(60))
            .output()
            .unwrap()
    };
    let out = kf_stream(input);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("<stdin>:3: agent a: time 1000000000000000000000 s is beyond 1e13 s"), "{err}");
    assert!(err.contains("<stdin>:5:") && err.contains("nanoseconds would explain this"), "{err}");
    // Times in milliseconds (10 Hz as 100 ms steps): every sample a gap; one warning.
    let mut input = String::new();
    for k in 0..80 {
        let t = k as f64 * 100.0;
        input.push_str(&format!(
            "{{\"t\": {t}, \"agents\": [{{\"id\": \"a\", \"x\": {}, \"y\": 0}}]}}\n",
            k as f64 * 0.1
        ));
    }
    let out = kf_stream(input);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && out.stdout.is_empty(), "{err}");
    let warnings: Vec<&str> = err.lines().filter(|l| l.starts_with("warning:")).collect();
    assert_eq!(warnings.len(), 1, "{err}");
    assert!(warnings[0].contains("median time step of the agents is 100 s: t must be seconds"), "{err}");
}

/// Members trained alone, one per process and on different numbers of threads, join
/// into the ensemble that one `train --stopping member` makes: the same weights byte
/// for byte, the same settings but the wall time; a merge of members of another run, or
/// with one missing, is refused.
#[test]
fn members_trained_alone_merge_into_the_ensemble_of_one_run() {
    let tmp = tempfile::tempdir().unwrap();
    let common = ["train", "--model", "ensemble", "--scene", "eth", "--protocol", "paper", "--epochs", "2"];
    let small = ["--embed", "8", "--hidden", "16", "--seed", "5"];
    let train = |extra: &[&str], out: &Path, threads: &str| {
        let o = pedcast()
            .env("RAYON_NUM_THREADS", threads)
            .args(common)
            .args(small)
            .args(extra)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let (m0, m1, m2) = (tmp.path().join("m0"), tmp.path().join("m1"), tmp.path().join("m2"));
    train(&["--member", "0", "--of", "2"], &m0, "1");
    train(&["--member", "1", "--of", "2"], &m1, "3");
    train(&["--members", "2", "--stopping", "member"], &tmp.path().join("one"), "2");
    let merged = tmp.path().join("merged");
    let o = pedcast()
        .args(["ensemble-merge"])
        .arg(&m1)
        .arg(m0.with_extension("json"))
        .arg("--out")
        .arg(&merged)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = |base: &Path, ext: &str| std::fs::read(base.with_extension(ext)).unwrap();
    let one = tmp.path().join("one");
    assert_eq!(read(&merged, "safetensors"), read(&one, "safetensors"), "the same weights, byte for byte");
    let settings = |base: &Path| {
        let mut v: Value = serde_json::from_slice(&read(base, "json")).unwrap();
        v.as_object_mut().unwrap().remove("train_seconds");
        v
    };
    assert_eq!(settings(&merged), settings(&one));
    assert_eq!(settings(&one)["train"]["net"]["members"], 2);
    assert_eq!(settings(&m0)["member_of"]["index"], 0);
    // The default run stops its members together: other weights, and no `stopping` key.
    let together = tmp.path().join("together");
    train(&["--members", "2"], &together, "2");
    assert_ne!(read(&together, "safetensors"), read(&one, "safetensors"));
    assert!(settings(&together)["train"].get("stopping").is_none());
    // Member 1 of another seed, and member 0 alone.
    train(&["--member", "1", "--of", "2", "--seed", "6"], &m2, "2");
    let refused = |files: &[&Path], words: &str| {
        let o = pedcast().arg("ensemble-merge").args(files).arg("--out").arg(tmp.path().join("bad")).output().unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains(words), "{e}");
    };
    refused(&[&m0, &m2], "was not trained as");
    refused(&[&m0], "give each of 0 to 1 once");
    refused(&[&together], "is not a member trained alone");
    // --member for dropout, or out of range.
    let o = pedcast().args(common).args(["--model", "dropout", "--member", "0", "--of", "2"]).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("for ensembles"));
    let o = pedcast().args(common).args(["--member", "2", "--of", "2"]).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("give 0 to 1"));
}
