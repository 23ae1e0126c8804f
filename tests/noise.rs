//! Gyro noise analysis: the dissertation's simulated cases, real data, and the round trip
//! through the filter configuration.

mod common;

use common::{data_lines, ok, padstream};

use padstream::noise::allan::TauGrid;
use padstream::noise::input::from_samples;
use padstream::noise::report::analyse;
use padstream::scenario::Scenario;
use padstream::sensors::gyro_model::GyroNoise;
use padstream::sim::Simulation;

/// Cases 1–4 of the dissertation (13 000 s at 10 Hz, chapter 5's noise), three seeds each:
/// the gyro's error (its output minus the true increments of the same scenario simulated
/// without noise) analysed as `padstream noise` analyses a file — a lab test of the gyro. The
/// raw output would not do for the absent terms: the nominal pointing's orbit-rate changes
/// read as a rate ramp on x and y above τ ≈ 100 s, which the fit rightly takes for K.
///
/// Present terms, from the statistics of the estimates: Q and N are fitted where hundreds of
/// thousands of second differences enter (EDF > 10⁴ at τ ≤ 10 s), so their scatter is < 1 %
/// and 5 % is loose. K rests on the longest τ: at m = 4096, 8192, 16384 the rate-random-walk
/// EDF of the overlapping estimator (NIST SP 1065 Table 5) is ≈ 29, 13 and 5, together ≈ 40–50
/// effective degrees of freedom, so σ(K)/K ≈ ½ √(2/45) ≈ 11 % and 30 % is ≈ 2.8 σ.
///
/// Absent terms (zero in the scenario; bias instability in all four) must not dominate
/// anywhere the data pin the Allan variance (EDF ≥ 20, σ² known to √(2/20) ≈ 32 %): there the
/// fitted term carries less than half of the true variance — "dominates" in the fit's own
/// sense (src/noise/fit.rs: more than half of σ²), the question a user asks of the fit. A
/// share up to ~0.3 is the data's own scatter at EDF 20; a fit that invents a term carries
/// far more (K = 1e-9 rad/s^{3/2} on Case 1 would carry 200× the white noise's variance at
/// τ = 400 s). Seen: at most 0.26 (B on Case 2, seed 2, y), Q and N below 0.01, K exactly 0.
/// A noise term: name, fitted and true coefficient, tolerance if present, and its basis
/// `σ²(τ) = c² g(τ)`.
type Term<'a> = (&'a str, f64, f64, f64, &'a dyn Fn(f64) -> f64);

#[test]
fn dissertation_cases_recover_their_noise() {
    const ABSENT_SHARE: f64 = 0.5;
    const PINNED_EDF: f64 = 20.0;
    for case in [
        "noise_case1_awn",
        "noise_case2_arw",
        "noise_case3_rrw",
        "noise_case4_all",
    ] {
        for seed in [1, 2, 3] {
            let mut s =
                Scenario::from_file(format!("launch/scenarios/{case}.toml").as_ref()).unwrap();
            s.seed = seed;
            let truth: GyroNoise = s.gyro.noise;
            let data = Simulation::new(s.sim_config().unwrap()).collect_all();
            let mut ideal = s.clone();
            ideal.gyro.noise = GyroNoise::default();
            let ideal = Simulation::new(ideal.sim_config().unwrap()).collect_all();
            let errors: Vec<_> = data
                .gyro
                .iter()
                .zip(&ideal.gyro)
                .map(|(m, t)| {
                    assert_eq!(m.time, t.time);
                    let mut e = *m;
                    e.angle_increment_rad -= t.angle_increment_rad;
                    e
                })
                .collect();
            let series = from_samples(&errors, case);
            for a in analyse(&series, &[0, 1, 2], &TauGrid::Octave, 1 << 14) {
                let f = &a.fit;
                let ctx = format!("{case} seed {seed} {}", a.axis);
                // No case has a bias instability: the significance rule must not report one
                // (src/noise/fit.rs: a flat floor that carries half of σ² somewhere).
                assert_eq!(f.bias_instability, None, "{ctx}: B reported");
                let present = |name: &str, got: f64, want: f64, tol: f64| {
                    let err = got / want - 1.0;
                    assert!(err.abs() < tol, "{ctx} {name}: {err:+.3}");
                };
                // The largest share of the true Allan variance a term of σ² = c² g(τ) carries
                // at the pinned τ.
                let share = |c: f64, g: &dyn Fn(f64) -> f64| {
                    a.allan
                        .iter()
                        .filter(|r| r.edf >= PINNED_EDF)
                        .map(|r| c * c * g(r.tau) / truth.rate_allan_deviation(r.tau).powi(2))
                        .fold(0.0, f64::max)
                };
                let pinned = a.allan.iter().filter(|r| r.edf >= PINNED_EDF).count();
                assert!(pinned >= 8, "{ctx}: only {pinned} pinned τ");
                let terms: [Term; 4] = [
                    (
                        "Q",
                        f.angle_white_noise.value,
                        truth.angle_white_noise,
                        0.05,
                        &|t| 3.0 / (t * t),
                    ),
                    (
                        "N",
                        f.angle_random_walk.value,
                        truth.angle_random_walk,
                        0.05,
                        &|t| 1.0 / t,
                    ),
                    (
                        "B",
                        f.bias_instability.map_or(0.0, |b| b.value),
                        0.0,
                        0.0,
                        &|_| 2.0 * std::f64::consts::LN_2 / std::f64::consts::PI,
                    ),
                    (
                        "K",
                        f.rate_random_walk.value,
                        truth.rate_random_walk,
                        0.30,
                        &|t| t / 3.0,
                    ),
                ];
                for (name, got, want, tol, g) in terms {
                    if want > 0.0 {
                        present(name, got, want, tol);
                    } else {
                        let share = share(got, g);
                        assert!(
                            share < ABSENT_SHARE,
                            "{ctx}: absent {name} = {got:e} carries {share:.3} of the variance"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn real_gyro_recording_runs_through_noise_with_plots() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("real");
    let summary = ok(padstream(&[
        "noise",
        "--gyro",
        "../shared/testdata/real_gyro/vqf_static_gyro.csv",
        "--out",
        out.to_str().unwrap(),
    ]));
    assert!(summary.contains("2300 samples"), "{summary}");
    for f in [
        "allan_x.csv",
        "allan_y.csv",
        "allan_z.csv",
        "psd_z.csv",
        "coefficients.json",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    for png in ["allan.png", "psd.png"] {
        let bytes = std::fs::read(out.join(png)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{png}");
        assert!(bytes.len() > 20_000, "{png}: {} bytes", bytes.len());
    }
    // 8 s at 285.7 Hz: octave τ up to ~4 s. A MEMS gyro at rest is white-rate dominated, and
    // for white rate noise of density N sampled every τ0 the samples' standard deviation is
    // N / √τ0: so N must be σ_rate √τ0 of the same file. 10 %: the fit hands a part of the
    // variance at the shortest τ to angle white noise Q (x: ~15 % of σ², so N −7 %), and the
    // σ of σ_rate itself from 2300 samples is 1.5 %.
    let text = std::fs::read_to_string("../shared/testdata/real_gyro/vqf_static_gyro.csv").unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .map(|l| l.split(',').map(|v| v.trim().parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 2300);
    let tau0 = rows[1][0] - rows[0][0];
    assert!((tau0 - 0.0035).abs() < 1e-9, "{tau0}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("coefficients.json")).unwrap())
            .unwrap();
    let axes = json["axes"].as_array().unwrap();
    assert_eq!(axes.len(), 3);
    for (i, axis) in axes.iter().enumerate() {
        let rate: Vec<f64> = rows.iter().map(|r| r[i + 1]).collect();
        let mean = rate.iter().sum::<f64>() / rate.len() as f64;
        let sigma =
            (rate.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / rate.len() as f64).sqrt();
        let expected = sigma * tau0.sqrt();
        let n = axis["fit"]["angle_random_walk"]["value"].as_f64().unwrap();
        assert!(
            (n / expected - 1.0).abs() < 0.10,
            "axis {i}: N = {n:e}, σ_rate √τ0 = {expected:e}"
        );
        let taus = axis["allan"].as_array().unwrap().len();
        assert!((9..=12).contains(&taus), "{taus} averaging times");
    }
}

#[test]
fn bad_noise_input_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("bad.csv");
    std::fs::write(
        &bad,
        "# x\nt_s,a_rad_s,b_rad_s,c_rad_s\n0,1,2,3\n0.1,1,x,3\n0.2,1,2,3\n",
    )
    .unwrap();
    let o = padstream(&["noise", "--gyro", bad.to_str().unwrap(), "--out", "unused"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("bad.csv:4: column `b_rad_s`: `x` is not a number"),
        "{e}"
    );
    let back = tmp.path().join("back.csv");
    std::fs::write(
        &back,
        "t_s,a_rad_s,b_rad_s,c_rad_s\n0,1,2,3\n0.1,1,2,3\n0.05,1,2,3\n",
    )
    .unwrap();
    let o = padstream(&["noise", "--gyro", back.to_str().unwrap(), "--out", "unused"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("back.csv:4: column `t_s`: time 0.05 s does not increase"),
        "{e}"
    );
}

fn pointing(table: &str, label: &str) -> f64 {
    table
        .lines()
        .find(|l| l.starts_with(label))
        .and_then(|l| l.split_whitespace().nth(4))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no row {label} in {table}"))
}

/// simulate → noise --emit-filter-config → estimate with it.
///
/// The emitted config carries the fitted noise: on the nominal scenario (Table 6.1 noise,
/// 5800 s) Q and N within 5 % and K within 30 % (the bounds of the dissertation cases above;
/// seen −0.6 %, +0.05 %, −14 %). Estimating with it gives the pointing of the run tuned with
/// the true noise within 10 % (the EKF is insensitive to a K off by 10–20 %), and the flag is
/// really read: a config with N and K ten times too large gives a clearly worse pointing
/// (0.87″ against 0.46″ seen; bound 1.5×), which an ignored `--filter-config` could not.
#[test]
fn filter_config_round_trip() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let d = data.to_str().unwrap();
    ok(padstream(&["simulate", "--out", d]));
    let config = ok(padstream(&[
        "noise",
        "--gyro",
        data.join("gyro.csv").to_str().unwrap(),
        "--out",
        tmp.path().join("noise").to_str().unwrap(),
        "--emit-filter-config",
    ]));
    let parsed: toml::Table = toml::from_str(&config).unwrap_or_else(|e| panic!("{e}\n{config}"));
    let noise = parsed["noise"].as_table().unwrap();
    let truth = GyroNoise::TABLE_6_1;
    for (key, want, tol) in [
        ("angle_white_noise", truth.angle_white_noise, 0.05),
        ("angle_random_walk", truth.angle_random_walk, 0.05),
        ("rate_random_walk", truth.rate_random_walk, 0.30),
    ] {
        let got = noise[key].as_float().unwrap();
        assert!(
            (got / want - 1.0).abs() < tol,
            "{key} = {got:e}, want {want:e}\n{config}"
        );
    }
    let estimate = |name: &str, config: Option<&str>| {
        let cfg = tmp.path().join(format!("{name}.toml"));
        let out = tmp.path().join(format!("{name}.csv"));
        let mut args = vec!["estimate", "--data", d, "--method", "ekf15"];
        if let Some(text) = config {
            std::fs::write(&cfg, text).unwrap();
            args.extend(["--filter-config", cfg.to_str().unwrap()]);
        }
        args.extend(["--out", out.to_str().unwrap()]);
        ok(padstream(&args));
        out
    };
    let detuned = format!(
        "[noise]\nangle_white_noise = {:e}\nangle_random_walk = {:e}\nrate_random_walk = {:e}\n",
        truth.angle_white_noise,
        10.0 * truth.angle_random_walk,
        10.0 * truth.rate_random_walk
    );
    let fitted = estimate("fitted", Some(&config));
    // The same file as a launch file's `[filter] tuning`: the pipeline over the same data
    // (telemetry files: the base is Table 6.1, as for `estimate`) makes the same rows.
    let launch = tmp.path().join("launch.toml");
    let text = std::fs::read_to_string("launch/nominal.toml")
        .unwrap()
        .replace(
            "scenario = \"scenarios/nominal.toml\"",
            &format!("data = \"{d}\""),
        )
        .replace("[filter]\n", "[filter]\ntuning = \"fitted.toml\"\n");
    std::fs::write(&launch, text).unwrap();
    let run = tmp.path().join("run");
    ok(padstream(&[
        "run",
        "--offline",
        launch.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
    ]));
    assert!(
        data_lines(&run.join("quicklook.csv")) == data_lines(&fitted),
        "the launched tuning file gave other rows than estimate --filter-config"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(
        summary["tuning"]["file"]["keys"].as_array().unwrap().len(),
        3,
        "{summary}"
    );
    let detuned = estimate("detuned", Some(&detuned));
    // The default tuning is the Table 6.1 noise the nominal scenario simulates.
    let truth = estimate("true", None);
    let table = ok(padstream(&[
        "evaluate",
        "--data",
        d,
        "--estimate",
        fitted.to_str().unwrap(),
        detuned.to_str().unwrap(),
        truth.to_str().unwrap(),
    ]));
    let (a, bad, b) = (
        pointing(&table, "fitted"),
        pointing(&table, "detuned"),
        pointing(&table, "true"),
    );
    assert!(
        (a / b - 1.0).abs() < 0.10,
        "fitted {a} vs true {b}\n{table}"
    );
    assert!(
        bad > 1.5 * b,
        "detuned {bad} vs true {b}: the config was not used\n{table}"
    );
}
