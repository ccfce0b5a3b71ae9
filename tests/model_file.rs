//! Model files: save then load gives identical forecasts; corrupt or mismatched files
//! get a clear error.

mod common;

use pedcast::data::scenarios::Scenario;
use pedcast::data::windows_of;
use pedcast::error::Check;
use pedcast::filter::RLevel;
use pedcast::forecast::{Forecaster, Sensing};
use pedcast::model::file::{load, save, weights_bytes, ModelSettings, FORMAT_VERSION};
use pedcast::model::forecaster::{Method, NetworkForecaster};
use pedcast::model::network::NetConfig;
use pedcast::model::train::{train, TrainConfig};

fn trained(method: Method) -> (NetworkForecaster, ModelSettings) {
    let w = windows_of(&Scenario::WalkNormal.tracks(3));
    let members = if matches!(method, Method::Ensemble) { 3 } else { 1 };
    let cfg = TrainConfig {
        epochs: 2,
        method,
        net: NetConfig { embed: 8, hidden: 16, members, ..Default::default() },
        ..TrainConfig::ensemble(members, 0.036)
    };
    let (params, history) = train(&cfg.clone().check().unwrap(), &w, &w[..8], false, |_| true).unwrap();
    let settings = ModelSettings {
        format_version: FORMAT_VERSION,
        pedcast_version: env!("CARGO_PKG_VERSION").into(),
        train: cfg.clone(),
        r_range_percent: [2.0, 20.0],
        scope: pedcast::model::store::ModelScope::AllScenes,
        data_fingerprint: "test".into(),
        train_windows: w.len(),
        val_windows: 8,
        epochs_run: history.len(),
        best_val_nll: history[0].val_nll,
        train_seconds: 0.0,
        shrink: None,
        sensing_check: None,
        member_of: None,
    };
    (NetworkForecaster::new(params, method, "m", cfg.seed), settings)
}

#[test]
fn save_then_load_gives_identical_forecasts() {
    let dir = tempfile::tempdir().unwrap();
    for method in [Method::Ensemble, Method::Dropout { p: 0.5, passes: 5 }] {
        let (f, settings) = trained(method);
        let base = dir.path().join("models/m");
        save(&base, &f.params, &settings).unwrap();
        let (g, s2) = load(&base.with_extension("json")).unwrap();
        assert_eq!(s2, settings);
        let sensing = Sensing::new(0.036, RLevel::from_percent(5.0).unwrap(), 1).unwrap();
        let obs: Vec<_> =
            windows_of(&Scenario::TurnLeft.tracks(1)).iter().take(4).map(|w| sensing.observe(w)).collect();
        assert_eq!(f.forecast_batch(&obs), g.forecast_batch(&obs));
        assert_eq!(common::temp_leftovers(dir.path()), Vec::<std::path::PathBuf>::new());
    }
    // The check sees a writer's temporary file where one is left.
    let left = pedcast::atomic::own_temp(&dir.path().join("models/m.safetensors"));
    std::fs::write(&left, b"partial").unwrap();
    assert_eq!(common::temp_leftovers(dir.path()), vec![left]);
}

/// A settings file may claim any size: it is checked against the file's tensors (and
/// bounded) before anything of that size is allocated, with an error, not a panic.
#[test]
fn a_settings_file_claiming_a_huge_network_is_refused_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let (f, settings) = trained(Method::Ensemble);
    let base = dir.path().join("m");
    for (what, set) in [
        ("hidden = 1000000000", (|s: &mut ModelSettings| s.train.net.hidden = 1_000_000_000) as fn(&mut ModelSettings)),
        ("modes = 1000000000", |s| s.train.net.modes = 1_000_000_000),
        ("members = 1099511627776", |s| s.train.net.members = 1 << 40),
        ("embed = 0", |s| s.train.net.embed = 0),
        ("do not match", |s| s.train.net.hidden = 64),
    ] {
        save(&base, &f.params, &settings).unwrap();
        let mut claim = settings.clone();
        set(&mut claim);
        std::fs::write(base.with_extension("json"), serde_json::to_string(&claim).unwrap()).unwrap();
        let e = load(&base).err().unwrap().to_string();
        assert!(e.contains("m.safetensors") && e.contains("retrain") && e.contains(what), "{what}: {e}");
    }
}

#[test]
fn corrupt_or_mismatched_model_files_get_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (f, settings) = trained(Method::Ensemble);
    let base = dir.path().join("m");
    save(&base, &f.params, &settings).unwrap();
    // Corrupt weights.
    std::fs::write(base.with_extension("safetensors"), b"not a safetensors file").unwrap();
    let e = load(&base).err().unwrap().to_string();
    assert!(e.contains("m.safetensors") && e.contains("corrupt"), "{e}");
    // Weights of another size.
    save(&base, &f.params, &settings).unwrap();
    let mut other = settings.clone();
    other.train.net.hidden = 32;
    std::fs::write(base.with_extension("json"), serde_json::to_string(&other).unwrap()).unwrap();
    let e = load(&base).err().unwrap().to_string();
    assert!(e.contains("do not match") && e.contains("retrain"), "{e}");
    // Broken settings JSON.
    std::fs::write(base.with_extension("json"), "{ \"format_version\": 1,\n oops").unwrap();
    let e = load(&base).err().unwrap().to_string();
    assert!(e.contains("m.json:2") && e.contains("not a pedcast model settings file"), "{e}");
    // Missing.
    let e = load(&dir.path().join("nothing")).err().unwrap().to_string();
    assert!(e.contains("nothing.json") && e.contains("pedcast train"), "{e}");
}

/// A model with a NaN weight is never written, and one on disk (written by an earlier
/// build) is refused at load, naming its file, instead of evaluating to NaN metrics.
#[test]
fn non_finite_weights_are_neither_written_nor_loaded() {
    let dir = tempfile::tempdir().unwrap();
    let (f, settings) = trained(Method::Ensemble);
    let base = dir.path().join("m");
    save(&base, &f.params, &settings).unwrap();
    let good = std::fs::read(base.with_extension("safetensors")).unwrap();
    // NaN in one weight: the save is refused and the good files stay as they were.
    let mut params = f.params.clone();
    params.fill("head.b", f32::NAN).unwrap();
    let err = save(&base, &params, &settings).unwrap_err().to_string();
    assert!(err.contains("not finite") && err.contains("nothing written"), "{err}");
    assert_eq!(std::fs::read(base.with_extension("safetensors")).unwrap(), good);
    // The same weights written around the check (as a diverging run of an earlier
    // build did): loading names the file.
    std::fs::write(base.with_extension("safetensors"), weights_bytes(&params).unwrap()).unwrap();
    let err = load(&base).map(|_| ()).unwrap_err().to_string();
    assert!(err.contains("m.safetensors") && err.contains("not finite"), "{err}");
    // A settings file whose best validation NLL is not finite is not written either.
    let (g, mut bad) = trained(Method::Ensemble);
    bad.best_val_nll = f64::INFINITY;
    let other = dir.path().join("other");
    assert!(save(&other, &g.params, &bad).unwrap_err().to_string().contains("nothing written"));
    assert!(!other.with_extension("json").exists() && !other.with_extension("safetensors").exists());
}
