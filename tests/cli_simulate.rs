//! `padstream simulate` as a user runs it: reproducible files, clear errors on bad scenarios.

mod common;

use common::padstream;
use std::process::Output;

use std::path::{Path, PathBuf};

const NOMINAL: &str = "launch/scenarios/nominal.toml";

/// A short copy of the nominal scenario (600 s) with `edit` applied to its text.
fn scenario_file(dir: &Path, name: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let text = std::fs::read_to_string(NOMINAL).unwrap();
    let text = text.replace("duration = 5800.0", "duration = 600.0");
    let path = dir.join(name);
    std::fs::write(&path, edit(text)).unwrap();
    path
}

fn simulate(scenario: &Path, out: &Path, seed: Option<&str>) -> Output {
    let mut args = vec![
        "simulate",
        "--scenario",
        scenario.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    if let Some(seed) = seed {
        args.extend(["--seed", seed]);
    }
    padstream(&args)
}

fn read(dir: &Path, file: &str) -> Vec<u8> {
    std::fs::read(dir.join(file)).unwrap_or_else(|e| panic!("{}: {e}", dir.join(file).display()))
}

#[test]
fn same_seed_gives_identical_files_and_another_seed_only_other_noise() {
    let tmp = tempfile::tempdir().unwrap();
    let scn = scenario_file(tmp.path(), "short.toml", |t| {
        // Exercise every random stream: dropouts too.
        t.replace(
            "period = 1.0  # s\n",
            "period = 1.0  # s\ndropout_probability = 0.05\n",
        )
    });
    let (a, b, c) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("c"),
    );
    for (out, seed) in [(&a, None), (&b, None), (&c, Some("7"))] {
        let o = simulate(&scn, out, seed);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    for file in ["gyro.csv", "star.csv", "truth.csv", "starless.csv"] {
        assert_eq!(
            read(&a, file),
            read(&b, file),
            "{file} differs between equal seeds"
        );
    }
    // Truth rows carry the true bias, which follows the rate random walk of the seed; the
    // attitude and rate columns (the motion) must be identical.
    let motion = |dir: &Path| -> Vec<String> {
        String::from_utf8(read(dir, "truth.csv"))
            .unwrap()
            .lines()
            .filter(|l| !l.starts_with('#') && !l.contains("seed"))
            .map(|l| l.split(',').take(8).collect::<Vec<_>>().join(","))
            .collect()
    };
    assert_eq!(
        motion(&a),
        motion(&c),
        "another seed changed the true motion"
    );
    assert_ne!(read(&a, "gyro.csv"), read(&c, "gyro.csv"));
    assert_ne!(read(&a, "star.csv"), read(&c, "star.csv"));
    let rows = |dir: &Path, file: &str| {
        String::from_utf8(read(dir, file))
            .unwrap()
            .lines()
            .filter(|l| !l.starts_with('#'))
            .count()
            - 1
    };
    assert_eq!(rows(&a, "gyro.csv"), 6000);
    assert_eq!(rows(&a, "truth.csv"), 6000);
    // 600 frames due, 5 % dropped: the count is binomial(600, 0.05) = 30 ± 5.3.
    let frames = rows(&a, "star.csv");
    assert!((540..=590).contains(&frames), "{frames} star frames");
}

#[test]
fn default_scenario_runs_without_arguments() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("default");
    let o = padstream(&["simulate", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let gyro = String::from_utf8(read(&out, "gyro.csv")).unwrap();
    assert!(gyro.starts_with("# padstream-gyro/1\n"));
    assert!(gyro.contains("scenario `nominal`"));
    assert_eq!(gyro.lines().filter(|l| !l.starts_with('#')).count(), 58_001);
}

#[test]
fn bad_scenarios_fail_naming_file_key_and_reason() {
    let tmp = tempfile::tempdir().unwrap();
    type Edit = fn(String) -> String;
    let cases: &[(&str, Edit, &str, &str)] = &[
        (
            "unknown_key.toml",
            |t| t.replace("angle_random_walk =", "angle_random_wlak ="),
            "gyro.noise.angle_random_wlak",
            "unknown field `angle_random_wlak`",
        ),
        (
            "negative_sigma.toml",
            |t| t.replace("sigma = [6.399540590645876e-06", "sigma = [-6.4e-06"),
            "star.sigma[0]",
            "must be positive",
        ),
        (
            "negative_noise.toml",
            |t| {
                t.replace(
                    "angle_random_walk = 2.424e-7",
                    "angle_random_walk = -2.424e-7",
                )
            },
            "gyro.noise.angle_random_walk",
            "must not be negative",
        ),
        (
            "gap_backwards.toml",
            |t| t + "\n[[starless]]\nstart = 300.0\nend = 200.0\ncause = \"sun\"\n",
            "starless[0].end",
            "ends (200) before it starts (300)",
        ),
        (
            "nan.toml",
            |t| t.replace("duration = 600.0", "duration = nan"),
            "duration",
            "must be a finite number, got NaN",
        ),
        (
            "inf_bias.toml",
            |t| t.replace("bias = [1.9208318045559817e-07", "bias = [inf"),
            "gyro.errors.bias[0]",
            "must be a finite number",
        ),
        (
            "unknown_cause.toml",
            |t| t + "\n[[starless]]\nstart = 100.0\nend = 200.0\ncause = \"eclipse\"\n",
            "starless[0].cause",
            "unknown variant `eclipse`",
        ),
        (
            "missing_seed.toml",
            |t| t.replace("seed = 20031001\n", ""),
            "",
            "missing field `seed`",
        ),
        (
            "wrong_type.toml",
            |t| t.replace("period = 0.1", "period = \"fast\""),
            "gyro.period",
            "invalid type",
        ),
        (
            "overlapping_gaps.toml",
            |t| {
                t + "\n[[starless]]\nstart = 100.0\nend = 300.0\ncause = \"sun\"\n\
                     \n[[starless]]\nstart = 200.0\nend = 400.0\ncause = \"moon\"\n"
            },
            "starless[1].start",
            "overlaps starless[0]",
        ),
        (
            "ramp_too_long.toml",
            |t| {
                t + "\n[[maneuver]]\nkind = \"axis_slew\"\naxis = \"x\"\nrate = 1e-3\n\
                     start = 10.0\nduration = 100.0\nramp = 60.0\n"
            },
            "maneuver[0].ramp",
            "do not fit",
        ),
    ];
    for &(file, edit, key, reason) in cases {
        let scn = scenario_file(tmp.path(), file, edit);
        let out = tmp.path().join(format!("out_{file}"));
        let o = simulate(&scn, &out, None);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{file}: accepted");
        assert!(
            stderr.contains(&scn.display().to_string()),
            "{file}: {stderr}"
        );
        if !key.is_empty() {
            assert!(stderr.contains(&format!("key `{key}`")), "{file}: {stderr}");
        }
        assert!(stderr.contains(reason), "{file}: {stderr}");
        assert!(!out.exists(), "{file}: wrote output despite the error");
    }
}

#[test]
fn missing_scenario_file_is_named() {
    let o = padstream(&["simulate", "--scenario", "no/such.toml", "--out", "unused"]);
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("no/such.toml: cannot read scenario"),
        "{stderr}"
    );
}
