//! A real learning check: a short training run on a small subset of the zara1 loo
//! training split lowers the validation NLL well below where the untrained network
//! (constant velocity with sigma 0.5 m) starts.

use pedcast::data::{windows_of, DataDir, Protocol, Scene, Split};
use pedcast::error::Check;
use pedcast::filter::RLevel;
use pedcast::forecast::Sensing;
use pedcast::model::network::{NetConfig, Params};
use pedcast::model::train::{train, validation_nll, TrainConfig};

#[test]
fn short_training_lowers_validation_nll() {
    let dir = DataDir::new(concat!(env!("CARGO_MANIFEST_DIR"), "/data"));
    let train_w: Vec<_> = windows_of(&dir.load_split(Scene::Zara1, Split::Train, Protocol::Loo).unwrap())
        .into_iter()
        .step_by(10)
        .collect();
    let val_w: Vec<_> =
        windows_of(&dir.load_split(Scene::Zara1, Split::Val, Protocol::Loo).unwrap()).into_iter().step_by(10).collect();
    let cfg = TrainConfig {
        epochs: 6,
        net: NetConfig { embed: 16, hidden: 32, members: 2, ..Default::default() },
        ..TrainConfig::ensemble(2, 0.036)
    };
    let seeds: Vec<u64> = (0..2).map(|i| cfg.member_seed(i)).collect();
    let untrained = Params::init(cfg.net, &seeds);
    let sensing = Sensing::new(cfg.q, RLevel::from_percent(5.0).unwrap(), 7).unwrap();
    let start = validation_nll(&untrained, &cfg, &val_w, &sensing);
    let (_, history) = train(&cfg.clone().check().unwrap(), &train_w, &val_w, false, |r| {
        eprintln!(
            "epoch {} loss {:.3} sensing {:.3} val NLL {:.3} ({:.1} s)",
            r.epoch, r.loss, r.sensing_mse, r.val_nll, r.seconds
        );
        true
    })
    .unwrap();
    let best = history.iter().map(|r| r.val_nll).fold(f64::INFINITY, f64::min);
    eprintln!("{} train / {} val windows: val NLL {start:.3} -> {best:.3}", train_w.len(), val_w.len());
    assert!(best < start - 0.3, "validation NLL went from {start} to {best}");
}
