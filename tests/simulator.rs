//! The simulator against its physics: truth rates, exact gyro increments, noise statistics.

use nalgebra::Vector3;
use padstream::attitude::{attitude_error, propagate};
use padstream::noise::allan::overlapping_adev_from_angle;
use padstream::scenario::{GyroErrorsConfig, Scenario};
use padstream::sensors::gyro_model::GyroNoise;
use padstream::sim::Simulation;
use padstream::sim::truth::TruthModel;
use padstream::units::ARCSEC;

fn scenario(name: &str) -> Scenario {
    let path = format!("launch/scenarios/{name}.toml");
    Scenario::from_file(path.as_ref()).unwrap_or_else(|e| panic!("{e}"))
}

/// The scenario with every gyro error and noise switched off.
fn error_free(name: &str) -> Scenario {
    let mut s = scenario(name);
    s.gyro.errors = GyroErrorsConfig::default();
    s.gyro.noise = GyroNoise::default();
    s
}

/// Composite Simpson over `panels` panels: an integrator independent of the simulator's
/// Gauss–Legendre, accurate to ~h⁴ f⁗ / 180 (far below 1e-15 rad for these smooth rates).
/// The end values are the one-sided limits inside the interval (1 ns in), because the
/// dissertation's high slew steps the rate exactly at an epoch.
fn simpson(model: &TruthModel, a: f64, b: f64, panels: usize) -> Vector3<f64> {
    let h = (b - a) / panels as f64;
    let mut sum = model.sensed_rate(a + 1e-9) + model.sensed_rate(b - 1e-9);
    for i in 1..panels {
        let w = if i % 2 == 1 { 4.0 } else { 2.0 };
        sum += model.sensed_rate(a + i as f64 * h) * w;
    }
    sum * (h / 3.0)
}

#[test]
fn nominal_truth_rate_is_the_orbit_rate() {
    let sim = Simulation::new(scenario("nominal").sim_config().unwrap());
    let mut n = 0;
    for epoch in sim {
        let w = epoch.truth.body_rate_rad_s / ARCSEC;
        assert!((w.z - 223.45).abs() < 0.1, "t = {}: {w}", epoch.truth.time);
        assert!(
            w.x.abs() < 1.0 && w.y.abs() < 1.0,
            "t = {}: {w}",
            epoch.truth.time
        );
        n += 1;
    }
    assert_eq!(n, 58_000, "one orbit of 10 Hz samples");
}

#[test]
fn error_free_gyro_reproduces_the_integrated_true_rate() {
    // Breakpoints of these scenarios (slew starts, ramp ends) fall on gyro epochs, so every
    // interval is smooth and Simpson with 64 panels is exact to round-off.
    for name in ["nominal", "high_slew", "axis_slews", "rtw_starless_0000"] {
        let sim = Simulation::new(error_free(name).sim_config().unwrap());
        let model = sim.truth_model().clone();
        let mut worst = 0.0_f64;
        for epoch in sim {
            let t0 = epoch.gyro.time.as_secs_f64();
            let t1 = epoch
                .gyro
                .time
                .plus_ns(epoch.gyro.interval_ns)
                .as_secs_f64();
            let reference = simpson(&model, t0, t1, 64);
            worst = worst.max((epoch.gyro.angle_increment_rad - reference).amax());
        }
        assert!(worst < 1e-12, "{name}: worst increment error {worst:e} rad");
    }
}

#[test]
fn inverse_model_recovers_the_truth_with_systematic_errors_only() {
    for name in ["nominal", "high_slew", "axis_slews"] {
        let mut with_errors = scenario(name);
        with_errors.gyro.noise = GyroNoise::default();
        let config = with_errors.sim_config().unwrap();
        let calibration = config.calibration;
        let truth = Simulation::new(error_free(name).sim_config().unwrap());
        let measured = Simulation::new(config);
        let mut worst = 0.0_f64;
        for (t, m) in truth.zip(measured) {
            let dt = m.gyro.interval_ns as f64 * 1e-9;
            let corrected = calibration
                .correct_increment(&m.gyro.angle_increment_rad, &calibration.bias, dt)
                .unwrap();
            worst = worst.max((corrected - t.gyro.angle_increment_rad).amax());
            // Without rate random walk the bias stays what the scenario says.
            assert_eq!(m.truth.bias_rad_s, calibration.bias);
        }
        assert!(worst < 1e-12, "{name}: worst recovered error {worst:e} rad");
    }
}

#[test]
fn propagating_the_truth_with_true_increments_stays_on_the_analytic_attitude() {
    // Over one nominal orbit the body rate is nearly constant in the body frame, so the only
    // differences are round-off (58 000 products, ~1e-16 each) and the non-commutativity of a
    // rate whose direction changes at orbit rate (~Ω̇ u̇ Δt² per step, ~1e-15 rad).
    let sim = Simulation::new(error_free("nominal").sim_config().unwrap());
    let model = sim.truth_model().clone();
    let mut q = model.attitude(0.0);
    let mut worst = 0.0_f64;
    for epoch in sim {
        worst = worst.max(attitude_error(&q, &epoch.truth.attitude).norm());
        q = propagate(&q, &epoch.gyro.angle_increment_rad);
    }
    assert!(worst < 1e-9, "drift {:.3e} arcsec", worst / ARCSEC);
}

#[test]
fn star_frame_errors_have_the_configured_sigma() {
    // 10^5 frames per seed (10 Hz tracker for 10^4 s). The sample std of N normals has a
    // relative standard error of 1/√(2N) = 0.22 %; the 3 % bound is > 13 of those, so only a
    // wrong σ or a wrong error direction can fail it.
    for seed in [1, 2, 3] {
        let mut s = scenario("nominal");
        s.seed = seed;
        s.duration = 10_000.0;
        s.star.period = 0.1;
        let sigma = Vector3::from(s.star.sigma.expect("an attitude-frame scenario"));
        let mut sum_sq = Vector3::zeros();
        let mut sum = Vector3::zeros();
        let mut n = 0.0;
        for epoch in Simulation::new(s.sim_config().unwrap()) {
            let frame = epoch.star.expect("no dropouts or gaps configured");
            let m = frame.measurement().expect("valid frame");
            let e = attitude_error(&epoch.truth.attitude, &m.attitude);
            sum += e;
            sum_sq += e.component_mul(&e);
            n += 1.0;
        }
        assert!(n >= 1e5);
        for axis in 0..3 {
            let mean = sum[axis] / n;
            let std = (sum_sq[axis] / n - mean * mean).sqrt();
            let ratio = std / sigma[axis];
            assert!(
                (ratio - 1.0).abs() < 0.03,
                "seed {seed} axis {axis}: std/σ = {ratio}"
            );
            // The mean of N draws has standard error σ/√N; 6 of them is a generous bound.
            assert!(
                mean.abs() < 6.0 * sigma[axis] / n.sqrt(),
                "seed {seed} axis {axis}"
            );
        }
    }
}

#[test]
fn arw_only_gyro_has_the_arw_allan_deviation_at_one_second() {
    // 10^5 samples at 10 Hz. For white rate noise the overlapping estimator at m = 10 has
    // ≈ 1.5 N/m ≈ 1.5e4 equivalent degrees of freedom (NIST SP 1065 §5.2.5), so the ADEV
    // estimate has a relative standard error of √(1/(2·EDF)) ≈ 0.6 %; 5 % is > 8 of those.
    for seed in [11, 12, 13] {
        let mut s = error_free("nominal");
        s.seed = seed;
        s.duration = 10_000.0;
        s.gyro.noise.angle_random_walk = GyroNoise::TABLE_6_1.angle_random_walk;
        let mut noiseless = s.clone();
        noiseless.gyro.noise = GyroNoise::default();
        let truth = Simulation::new(noiseless.sim_config().unwrap());
        let sim = Simulation::new(s.sim_config().unwrap());
        assert_eq!(sim.epochs(), 100_000);
        // Angle error series θ_k (rad) per axis: the ARW alone.
        let mut acc = Vector3::zeros();
        let mut axes = [vec![0.0], vec![0.0], vec![0.0]];
        for (m, t) in sim.zip(truth) {
            acc += m.gyro.angle_increment_rad - t.gyro.angle_increment_rad;
            for (axis, series) in axes.iter_mut().enumerate() {
                series.push(acc[axis]);
            }
        }
        let expected = s.gyro.noise.rate_allan_deviation(1.0);
        for (axis, series) in axes.iter().enumerate() {
            let adev = overlapping_adev_from_angle(series, 0.1, 10).unwrap();
            let ratio = adev / expected;
            assert!(
                (ratio - 1.0).abs() < 0.05,
                "seed {seed} axis {axis}: {ratio}"
            );
        }
    }
}
