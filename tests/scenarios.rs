//! Every scenario in `launch/scenarios/` loads, runs, and sets up what its name promises.

use std::collections::BTreeMap;
use std::path::PathBuf;

use padstream::scenario::Scenario;
use padstream::sensors::gyro_model::GyroNoise;
use padstream::sim::Simulation;
use padstream::units::ARCSEC;
use padstream_messages::StarStatus;

fn scenario_files() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir("launch/scenarios")
        .expect("launch/scenarios")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    files
}

/// Per-run facts gathered from the simulated stream.
#[derive(Debug, Default)]
struct Facts {
    epochs: u64,
    valid: u64,
    blind: BTreeMap<&'static str, u64>,
    dropouts: u64,
    /// Largest |ω − ω_nominal| per axis, arcsec/s.
    max_rate_excursion: [f64; 3],
}

fn run(s: &Scenario) -> Facts {
    let mut nominal = s.clone();
    nominal.maneuver.clear();
    nominal.jitter = None;
    let reference = Simulation::new(nominal.sim_config().unwrap())
        .truth_model()
        .clone();
    let mut f = Facts::default();
    for epoch in Simulation::new(s.sim_config().unwrap()) {
        f.epochs += 1;
        if let Some(frame) = epoch.star {
            match frame.status() {
                StarStatus::Valid => f.valid += 1,
                other => *f.blind.entry(other.name()).or_default() += 1,
            }
        }
        f.dropouts += u64::from(epoch.dropped_star.is_some());
        // Rates sampled once a second keep the test cheap.
        if epoch.gyro.seq % 10 == 0 {
            let t = epoch.truth.time.as_secs_f64();
            let d = (epoch.truth.body_rate_rad_s - reference.body_rate(t)) / ARCSEC;
            for axis in 0..3 {
                f.max_rate_excursion[axis] = f.max_rate_excursion[axis].max(d[axis].abs());
            }
        }
    }
    f
}

#[test]
fn every_scenario_loads_runs_and_matches_its_set_up() {
    let files = scenario_files();
    assert!(
        files.len() >= 18,
        "expected the dissertation's suites, found {files:?}"
    );
    for path in files {
        let s = Scenario::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
        let stem = path.file_stem().unwrap().to_str().unwrap().to_string();
        assert_eq!(s.name, stem, "{}: name must match the file", path.display());
        let f = run(&s);
        let label = path.display();

        assert_eq!(
            f.epochs as f64,
            (s.duration / s.gyro.period).round(),
            "{label}"
        );
        let frames_due = (s.duration / s.star.period).round() as u64;
        assert_eq!(
            f.valid + f.blind.values().sum::<u64>() + f.dropouts,
            frames_due,
            "{label}"
        );
        // Blind frames: one per frame period of each starless interval, listed or from the
        // exclusion geometry, with its cause.
        let mut expected_blind: BTreeMap<&'static str, u64> = BTreeMap::new();
        for gap in &s.sim_config().unwrap().starless {
            *expected_blind.entry(gap.cause.name()).or_default() +=
                ((gap.end.ns() - gap.start.ns()) as f64 / (s.star.period * 1e9)).round() as u64;
        }
        if s.star.dropout_probability == 0.0 {
            assert_eq!(f.blind, expected_blind, "{label}");
            assert_eq!(f.dropouts, 0, "{label}");
        } else {
            // Dropouts also remove blind frames; the blind counts can only be lower.
            for (cause, n) in &expected_blind {
                assert!(f.blind.get(cause).copied().unwrap_or(0) <= *n, "{label}");
            }
            // Binomial count: mean p·n, 6 standard deviations of slack.
            let (n, p) = (frames_due as f64, s.star.dropout_probability);
            let sd = (n * p * (1.0 - p)).sqrt();
            assert!(
                (f.dropouts as f64 - n * p).abs() < 6.0 * sd,
                "{label}: {f:?}"
            );
        }
        if stem.starts_with("noise_case") {
            // The noise-analysis cases: chapter 5's noise, no systematic errors.
            let n = s.gyro.noise;
            let present = [n.angle_white_noise, n.angle_random_walk, n.rate_random_walk];
            assert!(present.iter().any(|&v| v > 0.0), "{label}");
            assert_eq!(s.gyro.errors.scale_factor, [0.0; 3], "{label}");
            assert_eq!(s.duration, 13_000.0, "{label}");
            continue;
        }
        if stem.ends_with("_hrg") {
            assert_eq!(
                s.gyro.noise.rate_random_walk,
                GyroNoise::HRG_RATE_RANDOM_WALK,
                "{label}"
            );
        } else {
            assert_eq!(s.gyro.noise, GyroNoise::TABLE_6_1, "{label}");
        }

        let ex = f.max_rate_excursion;
        let ppm = |v: f64| (v * 1e6).round();
        let sf = ppm(s.gyro.errors.scale_factor[0]);
        if stem.starts_with("high_slew") {
            // i̇ peaks at 126° · 2π / 500 s ≈ 5700 arcsec/s.
            assert!(ex[0].max(ex[1]) > 5000.0, "{label}: {ex:?}");
            assert_eq!(sf, 10_000.0, "{label}");
        } else if stem.starts_with("axis_slews") {
            // Each slew adds 500 arcsec/s about its axis; the orbit rate (223 arcsec/s) is
            // carried along in the turned body, so the excursion lies within 500 ± 224.
            for (axis, &v) in ex.iter().enumerate() {
                assert!((276.0..=724.0).contains(&v), "{label} axis {axis}: {v}");
            }
            assert_eq!(sf, 10_000.0, "{label}");
        } else if stem.starts_with("rtw") {
            // Peak rates of the scan: 200 arcsec/s per oscillation; i and Ω add in x/y.
            assert!(
                ex.iter().all(|&v| (150.0..=450.0).contains(&v)),
                "{label}: {ex:?}"
            );
            assert_eq!(sf, 2000.0, "{label}");
        } else if s.gyro.axes.is_some() {
            // A gyro package carries its errors per gyro; the body-frame ones are refused.
            assert_eq!(ex, [0.0; 3], "{label}");
            assert_eq!(sf, 0.0, "{label}");
        } else {
            assert_eq!(ex, [0.0; 3], "{label}");
            assert_eq!(sf, 1000.0, "{label}");
        }
    }
}

#[test]
fn starless_sweep_shares_noise_outside_the_gap() {
    // Common random numbers: the sweep's scenarios differ only inside their gaps.
    let load =
        |n: &str| Scenario::from_file(format!("launch/scenarios/{n}.toml").as_ref()).unwrap();
    let a = Simulation::new(load("starless_sweep_0000").sim_config().unwrap());
    let b = Simulation::new(load("starless_sweep_2000").sim_config().unwrap());
    let mut blind = 0;
    for (x, y) in a.zip(b) {
        assert_eq!(x.gyro, y.gyro);
        match (x.star, y.star) {
            (Some(fx), Some(fy)) if fy.status() == StarStatus::Valid => assert_eq!(fx, fy),
            (Some(fx), Some(fy)) => {
                blind += 1;
                assert!(fx.status().is_valid() && fy.status() == StarStatus::Sun);
                assert!((2000.0..4000.0).contains(&fy.time.as_secs_f64()));
            }
            (None, None) => {}
            other => panic!("frame presence differs: {other:?}"),
        }
    }
    assert_eq!(blind, 2000);
}

#[test]
fn axis_slew_rate_about_its_axis() {
    // During the first (x) slew nothing lies between it and the orbit, and a rotation about x
    // keeps the x component: ω_x = 500 arcsec/s + ω_nominal,x exactly on the plateau.
    let s = Scenario::from_file("launch/scenarios/axis_slews.toml".as_ref()).unwrap();
    let mut nominal = s.clone();
    nominal.maneuver.clear();
    let model = Simulation::new(s.sim_config().unwrap())
        .truth_model()
        .clone();
    let reference = Simulation::new(nominal.sim_config().unwrap())
        .truth_model()
        .clone();
    for t in [520.0, 800.0, 1480.0] {
        let wx = (model.body_rate(t).x - reference.body_rate(t).x) / ARCSEC;
        assert!((wx - 500.0).abs() < 1e-9, "t = {t}: {wx}");
    }
    // Outside the slews' ramps the rate magnitude is that of 500 arcsec/s combined with the
    // orbit rate, never more than their sum.
    for k in 0..580 {
        let t = k as f64 * 10.0;
        let w = model.body_rate(t).norm() / ARCSEC;
        assert!(w <= 500.0 + 223.5, "t = {t}: {w}");
    }
}

/// Every scenario's facts simulated without the gyros (the star replay's and the product's
/// load) are the whole simulation's, bit for bit: star frames with their dropouts and QUEST
/// solutions, truth attitude, epochs, starless intervals, QUEST's counts and the gyro
/// package's switches. Exact equality: the same operations on the same random streams.
/// The first 900 s of each (a star-vector scenario solves QUEST at every frame), or the whole
/// of one whose events lie later (the gyro package's).
#[test]
fn facts_without_the_gyros_are_the_whole_simulation_s() {
    use padstream::sim::SimFacts;
    for path in scenario_files() {
        let whole_run = Scenario::from_file(&path).unwrap();
        let mut s = whole_run.clone();
        s.duration = s.duration.min(900.0);
        let config = s.sim_config().or_else(|_| whole_run.sim_config()).unwrap();
        let whole = SimFacts::of(&Simulation::new(config.clone()).collect_all());
        let facts = Simulation::new(config).collect_facts();
        assert!(!facts.stars.is_empty(), "{}", path.display());
        assert_eq!(facts.gyro_epochs.len(), facts.truth_attitude.len());
        assert_eq!(facts, whole, "{}", path.display());
    }
}
