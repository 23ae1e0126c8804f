//! Gyro noise analysis: the dissertation's simulated cases, real data, and the round trip
//! through the filter configuration.

mod common;

use common::{ok, padstream};

use padstream::noise::allan::TauGrid;
use padstream::noise::input::from_samples;
use padstream::noise::report::analyse;
use padstream::scenario::Scenario;
use padstream::sensors::gyro_model::GyroNoise;
use padstream::sim::Simulation;

/// Cases 1–4 of the dissertation (13 000 s at 10 Hz, chapter 5's noise), three seeds each, the
/// raw gyro output analysed as `padstream noise` does.
///
/// Bounds from the statistics of the estimates: Q and N are fitted where hundreds of thousands
/// of second differences enter (EDF > 10⁴ at τ ≤ 10 s), so their scatter is < 1 % and 5 % is
/// loose. K rests on the longest τ: at m = 4096, 8192, 16384 the rate-random-walk EDF of the
/// overlapping estimator (NIST SP 1065 Table 5) is ≈ 29, 13 and 5, together ≈ 40–50 effective
/// degrees of freedom, so σ(K)/K ≈ ½ √(2/45) ≈ 11 % and 30 % is ≈ 2.8 σ.
#[test]
fn dissertation_cases_recover_their_noise() {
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
            let series = from_samples(&data.gyro, case);
            for a in analyse(&series, &[0, 1, 2], &TauGrid::Octave, 1 << 14) {
                let f = &a.fit;
                let check = |name: &str, got: f64, want: f64, tol: f64| {
                    if want > 0.0 {
                        let err = got / want - 1.0;
                        assert!(
                            err.abs() < tol,
                            "{case} seed {seed} {} {name}: {err:+.3}",
                            a.axis
                        );
                    }
                };
                check(
                    "Q",
                    f.angle_white_noise.value,
                    truth.angle_white_noise,
                    0.05,
                );
                check(
                    "N",
                    f.angle_random_walk.value,
                    truth.angle_random_walk,
                    0.05,
                );
                check("K", f.rate_random_walk.value, truth.rate_random_walk, 0.30);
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
    // 8 s at 285.7 Hz: octave τ up to ~4 s; a MEMS gyro at rest is white-rate dominated, with
    // N of order 1e-4 rad/s^½ (0.3°/√h).
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("coefficients.json")).unwrap())
            .unwrap();
    for axis in json["axes"].as_array().unwrap() {
        let n = axis["fit"]["angle_random_walk"]["value"].as_f64().unwrap();
        assert!((1e-5..1e-3).contains(&n), "{axis}");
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

/// simulate → noise --emit-filter-config → estimate with it: the pointing error is within
/// 10 % of the run tuned with the true noise (the EKF is insensitive to a K off by 10–20 %).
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
    assert!(
        config.contains("[noise]") && config.contains("rate_random_walk"),
        "{config}"
    );
    let cfg = tmp.path().join("filter.toml");
    std::fs::write(&cfg, &config).unwrap();
    let fitted = tmp.path().join("fitted.csv");
    let truth = tmp.path().join("true.csv");
    ok(padstream(&[
        "estimate",
        "--data",
        d,
        "--method",
        "ekf15",
        "--filter-config",
        cfg.to_str().unwrap(),
        "--out",
        fitted.to_str().unwrap(),
    ]));
    // The default tuning is the Table 6.1 noise the nominal scenario simulates.
    ok(padstream(&[
        "estimate",
        "--data",
        d,
        "--method",
        "ekf15",
        "--out",
        truth.to_str().unwrap(),
    ]));
    let table = ok(padstream(&[
        "evaluate",
        "--data",
        d,
        "--estimate",
        fitted.to_str().unwrap(),
        truth.to_str().unwrap(),
    ]));
    let (a, b) = (pointing(&table, "fitted"), pointing(&table, "true"));
    assert!(
        (a / b - 1.0).abs() < 0.10,
        "fitted {a} vs true {b}\n{table}"
    );
}
