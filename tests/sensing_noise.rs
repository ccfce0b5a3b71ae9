//! The sensor's noise (SPEC 7): AR(1) measurement noise has the variance and lag
//! correlation it is built with, and `fit_noise` recovers the R level of simulated
//! noise on ETH/UCY-like walks.

use pedcast::data::scenarios::Scenario;
use pedcast::data::windows_of;
use pedcast::filter::{fit_noise, simulate_ar1_measurements, MeasurementNoise, RLevel};
use pedcast::forecast::{estimate_noise, Sensing};
use rand::SeedableRng;

#[test]
fn ar1_noise_has_its_variance_and_lag_one_correlation() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    let clean = vec![[1.0, -2.0]; 200_000];
    let (sigma, rho) = (0.3, 0.8);
    let z = simulate_ar1_measurements(&clean, sigma, rho, &mut rng);
    let e: Vec<f64> = z.iter().map(|p| p[0] - 1.0).collect();
    let n = e.len() as f64;
    let var = e.iter().map(|x| x * x).sum::<f64>() / n;
    let lag1 = e.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / (n - 1.0);
    assert!((var / (sigma * sigma) - 1.0).abs() < 0.03, "variance {var}");
    assert!((lag1 / var - rho).abs() < 0.01, "lag-1 correlation {}", lag1 / var);
    // The two axes are independent.
    let cross = z.iter().map(|p| (p[0] - 1.0) * (p[1] + 2.0)).sum::<f64>() / n;
    assert!(cross.abs() < 0.01 * sigma * sigma * 3.0, "cross {cross}");
}

#[test]
fn clean_measurements_are_the_track_and_white_factor_scales_the_noise() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let clean: Vec<[f64; 2]> = (0..50_000).map(|k| [k as f64, 0.0]).collect();
    assert_eq!(MeasurementNoise::Clean.measure(&clean, 0.15, &mut rng), clean);
    let z = MeasurementNoise::White { factor: 2.0 }.measure(&clean, 0.15, &mut rng);
    let sd = (z.iter().zip(&clean).map(|(a, b)| (a[1] - b[1]).powi(2)).sum::<f64>() / clean.len() as f64).sqrt();
    assert!((sd / 0.30 - 1.0).abs() < 0.02, "{sd}");
}

#[test]
fn fit_noise_recovers_simulated_r_levels_within_ten_percent() {
    // Walks with speed changes and turns; 8 observed samples per window, as `auto` sees them.
    let windows: Vec<_> = [Scenario::WalkNormal, Scenario::TurnLeft, Scenario::WalkSlow, Scenario::TurnRight]
        .iter()
        .flat_map(|s| windows_of(&s.tracks(11)))
        .collect();
    for percent in [2.0, 5.0, 10.0] {
        let level = RLevel::from_percent(percent).unwrap();
        let mut total = 0.0;
        // Several noise seeds, so that the check is on the estimator, not one draw.
        for seed in 1..=4 {
            let sensing = Sensing::new(0.04, level, seed).unwrap();
            let est = estimate_noise(&windows, &sensing).unwrap();
            total += est.r_level().percent();
        }
        let mean = total / 4.0;
        assert!((mean / percent - 1.0).abs() < 0.10, "simulated {percent} %, estimated {mean:.3} %");
    }
}

#[test]
fn fit_noise_on_tracks_without_three_samples_is_an_error() {
    assert!(fit_noise(&[vec![[0.0, 0.0], [1.0, 1.0]]]).is_err());
}
