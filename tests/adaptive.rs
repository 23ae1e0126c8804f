//! The adaptive filter (issue 17, item 4; `padstream::estimators::adaptive`) against the
//! filters it switches between, on the dissertation's scenarios over three seeds: within 5 % of
//! the EKF15's pointing where manoeuvres make the calibration observable (per-axis slews, the
//! RTW scan), within 5 % of the EKF6's in quiet pointing (nominal), and with 15 states for
//! only part of the time.

use padstream::estimators::FilterTuning;
use padstream::estimators::adaptive::{AdaptiveConfig, AdaptiveStream};
use padstream::estimators::events::merge;
use padstream::metrics::metrics;
use padstream::offline::{Method, estimate};
use padstream::scenario::Scenario;
use padstream::sim::{SimData, Simulation};

fn simulate(name: &str, seed: u64) -> (SimData, FilterTuning) {
    let mut s = Scenario::from_file(format!("launch/scenarios/{name}.toml").as_ref())
        .unwrap_or_else(|e| panic!("{e}"));
    s.seed = seed;
    let data = Simulation::new(s.sim_config().unwrap()).collect_all();
    let tuning = FilterTuning {
        noise: s.gyro.noise,
        ..FilterTuning::default()
    };
    (data, tuning)
}

/// Pointing (arcsec, whole run) of `method` and of the adaptive filter, and the share of the
/// run the adaptive filter spent with 15 states.
fn compare(d: &SimData, tuning: &FilterTuning, method: Method) -> (f64, f64, f64) {
    let reference = estimate(&d.gyro, &d.stars, method, tuning).unwrap();
    let (events, _) = merge(&d.gyro, &d.stars).unwrap();
    let mut adaptive = AdaptiveStream::new(*tuning, AdaptiveConfig::default());
    let mut rows = Vec::new();
    adaptive.process(&events, &mut rows).unwrap();
    let p = |rows: &[padstream::estimators::Estimate]| {
        metrics(rows, &d.truth, |_| true).unwrap().pointing_arcsec()
    };
    let span = d.gyro.len() as f64 * 0.1;
    (p(&reference.estimates), p(&rows), adaptive.fifteen_s / span)
}

#[test]
fn the_adaptive_filter_is_the_better_filter_of_each_phase() {
    for (scenario, method) in [
        ("axis_slews", Method::Ekf15),
        ("rtw_scan_hrg", Method::Ekf15),
        ("nominal", Method::Ekf6),
    ] {
        let (mut reference, mut adaptive) = (0.0, 0.0);
        for seed in 1..=3 {
            let (d, tuning) = simulate(scenario, seed);
            let (r, a, fifteen) = compare(&d, &tuning, method);
            eprintln!(
                "{scenario} seed {seed}: {method} {r:.4}″, adaptive {a:.4}″, 15 states {:.0} %",
                100.0 * fifteen
            );
            reference += r / 3.0;
            adaptive += a / 3.0;
            if scenario == "nominal" {
                // No manoeuvre: 15 states only for the first dwell (600 s of 5800).
                let first = AdaptiveConfig::default().dwell_s / 5800.0;
                assert!(fifteen <= first + 1e-3, "{scenario}: 15 states {fifteen}");
            }
        }
        // The bound, on the three-seed means.
        assert!(
            adaptive <= 1.05 * reference,
            "{scenario}: adaptive {adaptive:.4}″ vs {method} {reference:.4}″"
        );
    }
}
