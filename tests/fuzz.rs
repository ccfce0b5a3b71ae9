//! Fuzzed parsers of untrusted input: every reader gets generated inputs (random
//! bytes, and mutations of a valid file: flipped and inserted bytes, tokens such as
//! `1e308`, `nan`, `-`, separators, cut and repeated lines) and must return a result
//! or an error for each, never panic, within bounded time per input. A seeded
//! generator, so a failure reproduces; `PEDCAST_FUZZ_CASES` sets the inputs per parser
//! (100,000 by default, as in CI; `scripts/fuzz.sh` runs longer), and
//! `PEDCAST_FUZZ_SHOW=I` prints input I before it is parsed (one that hangs).

use pedcast::data::{parse_eth_ucy, parse_user_csv, parse_vru, Behaviour, PRED_LEN};
use pedcast::filter::RLevel;
use pedcast::forecast::{KalmanBaseline, Sensing};
use pedcast::stream::{Frame, Streamer, MAX_RUN_SAMPLES};
use rand::{Rng, SeedableRng};
use std::path::Path;
use std::time::{Duration, Instant};

fn cases() -> usize {
    std::env::var("PEDCAST_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(100_000)
}

/// Added to every parser's seed (`PEDCAST_FUZZ_SEED`, default 0: CI's inputs), so that
/// long runs can explore inputs that CI does not.
fn seed_offset() -> u64 {
    std::env::var("PEDCAST_FUZZ_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or(0)
}

const TOKENS: &[&str] = &[
    "0",
    "1",
    "-1",
    "10",
    "0.4",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "1e12",
    "99999999999999999999",
    ".",
    "-",
    "e",
    ",",
    "\t",
    " ",
    "\n",
    "\r\n",
    "\"",
    "[",
    "]",
    "{",
    "}",
    "=",
    ":",
    "#",
    "..",
    "\u{feff}",
    "\u{0}",
    "é",
    "job",
    "[[job]]",
    "scene",
    "out",
    "true",
    "null",
];

/// One generated input: random bytes, or a mutation of `seed`.
fn generate(rng: &mut rand::rngs::StdRng, seed: &[u8]) -> Vec<u8> {
    if rng.random_ratio(1, 5) {
        let n = rng.random_range(0..200);
        return (0..n).map(|_| rng.random()).collect();
    }
    let mut b = seed.to_vec();
    for _ in 0..rng.random_range(1..6) {
        let at = if b.is_empty() { 0 } else { rng.random_range(0..=b.len()) };
        match rng.random_range(0..5) {
            0 if at < b.len() => b[at] = rng.random(),
            1 => {
                let t = TOKENS[rng.random_range(0..TOKENS.len())];
                b.splice(at..at, t.bytes());
            }
            2 if at < b.len() => {
                let end = (at + rng.random_range(1..20)).min(b.len());
                b.drain(at..end);
            }
            3 => {
                // Repeat a line.
                let text = String::from_utf8_lossy(&b).into_owned();
                let lines: Vec<&str> = text.lines().collect();
                if !lines.is_empty() {
                    let l = lines[rng.random_range(0..lines.len())].to_string();
                    b.splice(at..at, format!("{l}\n").into_bytes());
                }
            }
            _ => b.truncate(at),
        }
    }
    b
}

/// Runs `parse` on generated inputs; fails on a panic or on an input slower than 2 s.
fn fuzz(name: &str, seed_input: impl AsRef<[u8]>, seed: u64, parse: impl Fn(&[u8]) -> bool) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed.wrapping_add(seed_offset().wrapping_mul(1_000_003)));
    let (mut ok, mut err) = (0usize, 0usize);
    let mut slowest = Duration::ZERO;
    let n = cases();
    let show: Option<usize> = std::env::var("PEDCAST_FUZZ_SHOW").ok().and_then(|v| v.parse().ok());
    for i in 0..n {
        let input = generate(&mut rng, seed_input.as_ref());
        if show == Some(i) {
            // An input that hangs never reaches the time check: this prints it first.
            eprintln!("{name}: input {i}: {:?}", String::from_utf8_lossy(&input));
        }
        let t = Instant::now();
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| parse(&input)));
        let dt = t.elapsed();
        slowest = slowest.max(dt);
        match r {
            Ok(true) => ok += 1,
            Ok(false) => err += 1,
            Err(_) => panic!("{name}: input {i} panicked: {:?}", String::from_utf8_lossy(&input)),
        }
        assert!(dt < Duration::from_secs(2), "{name}: input {i} took {dt:?}: {:?}", String::from_utf8_lossy(&input));
    }
    eprintln!("{name}: {n} inputs, {ok} parsed, {err} errors, slowest {slowest:?}");
    assert_eq!(ok + err, n);
}

fn eth_ucy_text() -> String {
    (0..25).map(|k| format!("{}\t{}.0\t{:.2}\t{:.2}\n", k * 10, 1 + k % 2, k as f64 * 0.5, 0.3 * k as f64)).collect()
}

#[test]
fn eth_ucy_txt() {
    fuzz("eth_ucy", eth_ucy_text(), 1, |b| {
        parse_eth_ucy(Path::new("biwi_eth.txt"), &String::from_utf8_lossy(b)).is_ok()
    });
}

#[test]
fn user_csv() {
    let mut text = String::from("id,t,x,y,u,v\n");
    for k in 0..30 {
        text.push_str(&format!("a,{},{},0.5,1,0\nb,{},0,{},0,1\n", k as f64 * 0.4, k as f64 * 0.5, k as f64 * 0.4, k));
    }
    fuzz("user_csv", &text, 2, |b| parse_user_csv(Path::new("walk.csv"), b).is_ok());
}

#[test]
fn vru_csv() {
    let mut text = String::from(",timestamp,x,y\n");
    for k in 0..60 {
        text.push_str(&format!("{k},{},{},{}\n", 1.7e9 + k as f64 * 0.02, k as f64 * 0.03, 0.1));
    }
    fuzz("vru_csv", &text, 3, |b| parse_vru(Path::new("moving/0001.csv"), Behaviour::Moving, b).is_ok());
}

#[test]
fn plan_files_toml_and_json() {
    let toml = "[[job]]\nscene = \"eth\"\nmodel = \"ensemble\"\nr_level = 5\nwindows = \"0..100\"\nout = \"a.rrd\"\n\n\
                [[job]]\nsource = \"scenarios\"\nscene = \"turn_left\"\nmodel = \"kf\"\nout = \"b.rrd\"\n";
    fuzz("plan_toml", toml, 4, |b| {
        pedcast::cli::log::parse_plan(Path::new("plan.toml"), &String::from_utf8_lossy(b)).is_ok()
    });
    let json = r#"[{"scene": "eth", "model": "ensemble", "r_level": 5, "windows": "0..100", "out": "a.rrd"},
                   {"source": "vru", "scene": "moving", "model": "kf", "out": "b.rrd"}]"#;
    fuzz("plan_json", json, 5, |b| {
        pedcast::cli::log::parse_plan(Path::new("plan.json"), &String::from_utf8_lossy(b)).is_ok()
    });
}

#[test]
fn windows_syntax() {
    fuzz("windows", "0..50,3,7,10..20,..5,8..", 6, |b| {
        pedcast::request::parse_indices(&String::from_utf8_lossy(b), 1000).is_ok()
    });
}

/// A small model's settings JSON and safetensors bytes.
fn small_model() -> (String, Vec<u8>) {
    use pedcast::model::file::{save, ModelSettings, FORMAT_VERSION};
    use pedcast::model::forecaster::Method;
    use pedcast::model::network::{NetConfig, Params};
    use pedcast::model::train::TrainConfig;
    let net = NetConfig { embed: 4, hidden: 4, members: 1, nis_input: true, ..Default::default() };
    let params = Params::init(net, &[1]);
    let settings = ModelSettings {
        format_version: FORMAT_VERSION,
        pedcast_version: "test".into(),
        train: TrainConfig { net, method: Method::Ensemble, ..TrainConfig::ensemble(1, 0.036) },
        r_range_percent: [2.0, 20.0],
        scope: pedcast::model::store::ModelScope::Scene {
            protocol: pedcast::data::Protocol::Loo,
            scene: pedcast::data::Scene::Eth,
        },
        data_fingerprint: "x".into(),
        train_windows: 1,
        val_windows: 1,
        epochs_run: 1,
        best_val_nll: 1.0,
        train_seconds: 0.0,
        shrink: Some(pedcast::model::forecaster::Shrink::uniform([0.5; 12])),
        sensing_check: None,
        member_of: None,
    };
    let dir = tempfile::tempdir().unwrap();
    let base = dir.path().join("m");
    save(&base, &params, &settings).unwrap();
    (
        std::fs::read_to_string(base.with_extension("json")).unwrap(),
        std::fs::read(base.with_extension("safetensors")).unwrap(),
    )
}

#[test]
fn model_settings_json_and_safetensors() {
    let (json, weights) = small_model();
    let (jp, wp) = (Path::new("m.json"), Path::new("m.safetensors"));
    assert!(pedcast::model::file::from_parts(&json, &weights, jp, wp).is_ok());
    fuzz("settings_json", &json, 7, |b| {
        pedcast::model::file::from_parts(&String::from_utf8_lossy(b), &weights, jp, wp).is_ok()
    });
    // The safetensors header (a length, then JSON) and the bytes after it, mutated as
    // text of the header part: the lossy text round trip keeps the tensor bytes for
    // most inputs and breaks them for the rest.
    let header_len = u64::from_le_bytes(weights[..8].try_into().unwrap()) as usize;
    let header = String::from_utf8_lossy(&weights[8..8 + header_len]).into_owned();
    let body = weights[8 + header_len..].to_vec();
    fuzz("safetensors_header", &header, 8, |b| {
        let mut bytes = (b.len() as u64).to_le_bytes().to_vec();
        bytes.extend_from_slice(b);
        bytes.extend_from_slice(&body);
        pedcast::model::file::from_parts(&json, &bytes, jp, wp).is_ok()
    });
    fuzz("safetensors_bytes", "", 9, |b| pedcast::model::file::from_parts(&json, b, jp, wp).is_ok());
}

/// The stream's JSON lines, the one parser fed from outside while it runs: each input is
/// a stream (its lines parsed and fed to the engine with online weighting and
/// recalibration on), and whatever the lines hold (times of 1e308, going back, NaN,
/// ids of every kind, cut objects) there is no panic, each input is done in bounded
/// time, and what the engine holds stays bounded: per agent the last samples of its
/// run and the forecasts of the last 4.8 s, whatever the times. The seed stream is
/// 19 s long, so that runs are cut back and truths arrive.
#[test]
fn stream_lines() {
    let mut text = String::new();
    for k in 0..48 {
        let t = k as f64 * 0.4;
        text.push_str(&format!(
            "{{\"t\": {t}, \"agents\": [{{\"id\": \"a\", \"x\": {}, \"y\": 0.5}}, {{\"id\": 7, \"x\": 3.0, \"y\": {}}}]}}\n",
            1.2 * t,
            -0.9 * t
        ));
    }
    let sensing = Sensing::new(0.036, RLevel::DEFAULT, 1).unwrap();
    let most = std::cell::Cell::new((0, 0));
    fuzz("stream", &text, 4, |b| {
        let mut s = Streamer::new(std::sync::Arc::new(KalmanBaseline), sensing, "fuzz")
            .with_online_combination(0.1)
            .with_online_calibration(0.03);
        let mut all_read = true;
        for line in b.split(|&c| c == b'\n').filter(|l| !l.iter().all(u8::is_ascii_whitespace)) {
            let frame = std::str::from_utf8(line).map_err(|e| e.to_string()).and_then(Frame::parse);
            match frame {
                Ok(f) => {
                    s.frame(f.t, &f.samples());
                }
                Err(_) => all_read = false,
            }
        }
        let held = s.held();
        assert!(held.samples_per_agent <= MAX_RUN_SAMPLES, "{held:?}");
        // A forecast a grid step, for the 12 steps of its truths (and the one made now).
        assert!(held.awaiting_per_agent <= PRED_LEN + 1, "{held:?}");
        let m = most.get();
        most.set((m.0.max(held.samples_per_agent), m.1.max(held.awaiting_per_agent)));
        all_read
    });
    let m = most.get();
    eprintln!("stream: the most held per agent: {} samples, {} forecasts awaiting truths", m.0, m.1);
}

/// spencer's TrackedPersons schema as a bag carries it (what rosbags writes).
const TRACKED_PERSONS: &str = "std_msgs/Header header\nspencer_tracking_msgs/TrackedPerson[] tracks\n\
    ================================================================================\n\
    MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
    ================================================================================\n\
    MSG: spencer_tracking_msgs/TrackedPerson\nuint64 track_id\nbool is_occluded\nbool is_matched\n\
    uint64 detection_id\nbuiltin_interfaces/Duration age\ngeometry_msgs/PoseWithCovariance pose\n\
    geometry_msgs/TwistWithCovariance twist\n\
    ================================================================================\n\
    MSG: geometry_msgs/PoseWithCovariance\ngeometry_msgs/Pose pose\nfloat64[36] covariance\n\
    ================================================================================\n\
    MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n\
    ================================================================================\n\
    MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n\
    ================================================================================\n\
    MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n\
    ================================================================================\n\
    MSG: geometry_msgs/TwistWithCovariance\ngeometry_msgs/Twist twist\nfloat64[36] covariance\n\
    ================================================================================\n\
    MSG: geometry_msgs/Twist\ngeometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n\
    ================================================================================\n\
    MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n";

/// A TrackedPersons message of two people in CDR (little-endian, aligned from the
/// payload's start), as a ROS 2 middleware writes it.
fn tracked_persons(k: u32) -> Vec<u8> {
    let mut m = vec![0u8, 1, 0, 0];
    let align = |m: &mut Vec<u8>, n: usize| {
        while !(m.len() - 4).is_multiple_of(n) {
            m.push(0);
        }
    };
    m.extend(1_700_000_000i32.to_le_bytes());
    m.extend((k * 100_000_000).to_le_bytes());
    m.extend(4u32.to_le_bytes());
    m.extend(b"map\0");
    m.extend(2u32.to_le_bytes());
    for id in [7u64, 9] {
        align(&mut m, 8);
        m.extend(id.to_le_bytes());
        m.extend([0u8, 1]);
        align(&mut m, 8);
        m.extend(0u64.to_le_bytes());
        m.extend([0u8; 8]); // age: sec, nanosec
                            // pose (position, orientation), its covariance, then the twist and its covariance.
        let values = [0.1 * k as f64 + id as f64, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0];
        for v in values.iter().chain([0.0f64; 36].iter()).chain([0.0f64; 6 + 36].iter()) {
            m.extend(v.to_le_bytes());
        }
    }
    m
}

/// A small MCAP file of TrackedPersons on `/people`, as the `mcap` crate writes it
/// (chunks uncompressed and without CRCs, which MCAP allows, so that mutations reach
/// the records instead of failing the checksum).
fn small_bag() -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    let options = mcap::WriteOptions::new()
        .compression(None)
        .chunk_size(Some(2048))
        .calculate_chunk_crcs(false)
        .calculate_data_section_crc(false)
        .calculate_summary_section_crc(false);
    let mut w = options.create(&mut out).unwrap();
    let schema =
        w.add_schema("spencer_tracking_msgs/msg/TrackedPersons", "ros2msg", TRACKED_PERSONS.as_bytes()).unwrap();
    let channel = w.add_channel(schema, "/people", "cdr", &Default::default()).unwrap();
    for k in 0..30u32 {
        let t = 1_700_000_000_000_000_000 + k as u64 * 100_000_000;
        let header = mcap::records::MessageHeader { channel_id: channel, sequence: k, log_time: t, publish_time: t };
        w.write_to_known_channel(&header, &tracked_persons(k)).unwrap();
    }
    w.finish().unwrap();
    drop(w);
    out.into_inner()
}

#[test]
fn ros2_messages_by_their_schema() {
    use pedcast::data::bag::cdr::Schema;
    let schema = Schema::parse("spencer_tracking_msgs/msg/TrackedPersons", TRACKED_PERSONS).unwrap();
    let valid = tracked_persons(3);
    assert!(schema.decode(&valid).is_ok());
    fuzz("cdr_message", &valid, 8, |b| schema.decode(b).is_ok());
    // Schemas mutated, each decoding the valid message.
    fuzz("ros2msg_schema", TRACKED_PERSONS, 9, |b| match Schema::parse("a/B", &String::from_utf8_lossy(b)) {
        Ok(s) => s.decode(&valid).is_ok(),
        Err(_) => false,
    });
}

#[test]
fn mcap_bags() {
    let bag = small_bag();
    let read = |b: &[u8]| {
        let files = [(std::path::PathBuf::from("walk.mcap"), b.to_vec())];
        pedcast::data::bag::parse_bag(Path::new("walk.mcap"), &files, None).is_ok()
    };
    assert!(read(&bag), "the valid bag reads");
    fuzz("mcap_bag", &bag, 10, read);
}
