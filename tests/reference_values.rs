//! The numeric core against reference values from independent implementations
//! (filterpy and numpy): the project's fixtures in tests/fixtures (made by
//! scripts/make-fixtures.py) and ../shared/golden.

mod common;

use common::*;
use pedcast::filter::CvFilter;
use pedcast::forecast::{Forecast, StepForecast};
use pedcast::metrics::MetricsAccumulator;
use pedcast::uncertainty::{
    minkowski_boundary_point, minkowski_contains, minkowski_support, mixture_moments, outer_ellipse,
};

#[test]
fn kalman_filter_smoother_and_prediction() {
    let mut cases = 0;
    for dir in reference_dirs() {
        let doc = load_json(&dir.join("kalman.json"));
        for case in doc["cases"].as_array().unwrap() {
            let name = case["name"].as_str().unwrap();
            let filter = CvFilter { dt_s: f(&case["dt_s"]), q: f(&case["q"]), sigma_r_m: f(&case["sigma_r_m"]) };
            let z = points(&case["measurements"]);
            let run = filter.run(&z);
            for (k, s) in run.posterior.iter().enumerate() {
                let m = vecn(&case["posterior_mean"][k]);
                let p = mat(&case["posterior_cov"][k]);
                let ours = s.cov4();
                for i in 0..4 {
                    assert_close(s.mean[i], m[i], 1e-9, &format!("{name} mean[{k}][{i}]"));
                    for j in 0..4 {
                        assert_close(ours[i][j], p[i][j], 1e-9, &format!("{name} cov[{k}][{i}][{j}]"));
                    }
                }
            }
            assert_close(run.log_likelihood, f(&case["log_likelihood_steps_1_to_19"]), 1e-9, &format!("{name} loglik"));
            let smoothed = filter.smooth(&run);
            for (k, s) in smoothed.iter().enumerate() {
                let m = vecn(&case["smoothed_mean"][k]);
                let p = mat(&case["smoothed_cov"][k]);
                let ours = s.cov4();
                for i in 0..4 {
                    assert_close(s.mean[i], m[i], 1e-9, &format!("{name} smoothed mean[{k}][{i}]"));
                    for j in 0..4 {
                        assert_close(ours[i][j], p[i][j], 1e-9, &format!("{name} smoothed cov[{k}][{i}][{j}]"));
                    }
                }
            }
            let first8 = filter.run(&z[..8]);
            let pred = filter.predict_n(first8.posterior.last().unwrap(), 12);
            for (k, s) in pred.iter().enumerate() {
                let m = vec2(&case["predict12_from_step8_mean"][k]);
                let p = cov2(&case["predict12_from_step8_pos_cov"][k]);
                assert_close(s.mean[0], m[0], 1e-9, &format!("{name} pred x[{k}]"));
                assert_close(s.mean[1], m[1], 1e-9, &format!("{name} pred y[{k}]"));
                let c = s.position_cov();
                assert_close(c.xx, p.xx, 1e-9, &format!("{name} pred cov xx[{k}]"));
                assert_close(c.xy, p.xy, 1e-9, &format!("{name} pred cov xy[{k}]"));
                assert_close(c.yy, p.yy, 1e-9, &format!("{name} pred cov yy[{k}]"));
            }
            cases += 1;
        }
    }
    assert!(cases >= 4, "only {cases} reference cases");
}

#[test]
fn minkowski_support_boundary_outer_and_membership() {
    let mut probes = 0;
    for dir in reference_dirs() {
        let doc = load_json(&dir.join("minkowski.json"));
        for case in doc["cases"].as_array().unwrap() {
            let (s, p) = (cov2(&case["sensing"]), cov2(&case["predictive"]));
            for (i, t) in vecn(&case["directions_rad"]).iter().enumerate() {
                let u = [t.cos(), t.sin()];
                assert_close(minkowski_support(s, p, u), f(&case["support"][i]), 1e-9, "support");
                let b = minkowski_boundary_point(s, p, u);
                let want = vec2(&case["boundary_points"][i]);
                assert_close(b[0], want[0], 1e-9, "boundary x");
                assert_close(b[1], want[1], 1e-9, "boundary y");
            }
            let outer = outer_ellipse(s, p);
            let want = cov2(&case["outer_ellipse_cov"]);
            assert_close(outer.xx, want.xx, 1e-9, "outer xx");
            assert_close(outer.xy, want.xy, 1e-9, "outer xy");
            assert_close(outer.yy, want.yy, 1e-9, "outer yy");
            for probe in case["membership_probes"].as_array().into_iter().flatten() {
                let inside = probe["inside"].as_bool().unwrap();
                assert_eq!(minkowski_contains(s, p, vec2(&probe["point"])), inside, "probe {probe}");
                probes += 1;
            }
        }
    }
    assert!(probes > 0);
}

#[test]
fn metrics_of_fixed_forecasts() {
    for dir in reference_dirs() {
        let doc = load_json(&dir.join("metrics.json"));
        let mut acc = MetricsAccumulator::new();
        let n = doc["ground_truth"].as_array().unwrap().len();
        for w in 0..n {
            let truth = points(&doc["ground_truth"][w]);
            let means = points(&doc["mean"][w]);
            let steps = (0..truth.len())
                .map(|k| {
                    StepForecast::gaussian(
                        means[k],
                        cov2(&doc["predictive_cov"][w][k]),
                        cov2(&doc["sensing_cov"][w][k]),
                    )
                })
                .collect();
            acc.add(&Forecast::new(steps, true), &truth);
        }
        let m = acc.finish();
        let at = |k: &str| f(&doc[k]);
        assert_close(m.ade, at("ade"), 1e-9, "ade");
        assert_close(m.fde, at("fde"), 1e-9, "fde");
        assert_close(m.picp_pred.unwrap(), at("picp_pred"), 1e-9, "picp_pred");
        // picp_total of the reference used a 3,600-direction polygon: allow one point.
        let points_total = (n * 12) as f64;
        assert!(
            (m.picp_total.unwrap() - at("picp_total")).abs() <= 1.0 / points_total + 1e-12,
            "picp_total {:?}",
            m.picp_total
        );
        assert_close(m.mpiw_x.unwrap(), at("mpiw_x"), 1e-6, "mpiw_x");
        assert_close(m.mpiw_y.unwrap(), at("mpiw_y"), 1e-6, "mpiw_y");
        assert_close(m.mpiw.unwrap(), at("mpiw"), 1e-6, "mpiw");
        assert_close(m.nll.unwrap(), at("nll"), 1e-6, "nll");
        let cal = m.calibration.unwrap();
        for (i, c) in vecn(&doc["calibration_coverage"]).iter().enumerate() {
            assert_close(cal[i], *c, 1e-9, "calibration");
        }
        assert_close(m.mace.unwrap(), at("mace"), 1e-6, "mace");
    }
}

#[test]
fn ensemble_mixture_moments() {
    for dir in reference_dirs() {
        let doc = load_json(&dir.join("ensemble.json"));
        let members = doc["member_means"].as_array().unwrap().len();
        let steps = doc["mean"].as_array().unwrap().len();
        for k in 0..steps {
            let means: Vec<[f64; 2]> = (0..members).map(|i| vec2(&doc["member_means"][i][k])).collect();
            let covs: Vec<_> = (0..members).map(|i| cov2(&doc["member_covs"][i][k])).collect();
            let mm = mixture_moments(&means, &covs);
            let want_mean = vec2(&doc["mean"][k]);
            assert_close(mm.mean[0], want_mean[0], 1e-9, "mean x");
            assert_close(mm.mean[1], want_mean[1], 1e-9, "mean y");
            for (key, got) in [("aleatoric", mm.aleatoric), ("epistemic", mm.epistemic), ("predictive", mm.predictive)]
            {
                let want = cov2(&doc[key][k]);
                assert_close(got.xx, want.xx, 1e-9, key);
                assert_close(got.xy, want.xy, 1e-9, key);
                assert_close(got.yy, want.yy, 1e-9, key);
            }
        }
    }
}
