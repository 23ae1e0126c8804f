//! `padstream noise` as users of Stable32 and allantools drive it: any single- or multi-column
//! file, any data kind and unit, jittered stamps, every deviation with its table and plot; and
//! data no deviation can describe refused with the file and the reason, never turned into a
//! zero-noise filter.

mod common;

use std::path::Path;

use common::{ok, padstream};
use padstream::formats::validation::InputOptions;
use padstream::noise::input::{DataKind, ReadSpec};
use padstream::noise::read::read_input;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use serde_json::Value;

const DEVIATIONS: [&str; 9] = [
    "adev", "oadev", "mdev", "tdev", "hdev", "ohdev", "totdev", "mtotdev", "ttotdev",
];

fn table(path: &Path) -> (String, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default().to_string();
    let rows = lines
        .map(|l| l.split(',').map(|v| v.parse().expect("a number")).collect())
        .collect();
    (header, rows)
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn a_stable32_phase_file_gives_every_deviation_with_tables_and_plots() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("phase");
    ok(padstream(&[
        "noise",
        "--input",
        "../shared/testdata/allan/PHASE.DAT",
        "--kind",
        "phase",
        "--tau0",
        "1",
        "--deviations",
        "all",
        "--out",
        out.to_str().unwrap(),
    ]));
    let reference = json(Path::new("tests/data/allantools/reference.json"));
    let phase = &reference["files"][0];
    assert_eq!(phase["id"], "phase_dat");
    for dev in DEVIATIONS {
        // One channel: no axis suffix.
        let (header, rows) = table(&out.join(format!("{dev}.csv")));
        assert_eq!(header, format!("tau,{dev},ci_low,ci_high,edf,n"));
        assert!(rows.len() >= 8, "{dev}: {} rows", rows.len());
        for r in &rows {
            assert!(r[2] < r[1] && r[1] < r[3] && r[4] > 0.0, "{dev}: {r:?}");
        }
        // The table holds what allantools computes for this file (to the rounding of the
        // two implementations' sums; tests/noise_deviations.rs checks every point).
        let want = phase["deviations"][dev].as_array().unwrap();
        let mut matched = 0;
        for w in want {
            let m = w["m"].as_f64().unwrap();
            if let Some(r) = rows.iter().find(|r| r[0] == m) {
                let v = w["value"].as_f64().unwrap();
                assert!(
                    ((r[1] - v) / v).abs() < 1e-12,
                    "{dev} m {m}: {} vs {v}",
                    r[1]
                );
                matched += 1;
            }
        }
        assert!(matched >= 8, "{dev}: {matched} τ matched");
        let png = std::fs::read(out.join(format!("{dev}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{dev}.png");
        assert!(png.len() > 20_000, "{dev}.png: {} bytes", png.len());
    }
    let c = json(&out.join("coefficients.json"));
    assert_eq!(c["kind"], "phase");
    assert_eq!(c["filter_noise"], Value::Null, "phase data make no filter");
    let tables = c["deviations"].as_array().unwrap();
    assert_eq!(tables.len(), 9);
    let oadev = tables.iter().find(|t| t["deviation"] == "oadev").unwrap();
    let first = &oadev["rows"][0];
    // PHASE.DAT is white FM at short τ (allantools' lag-1 identification agrees).
    assert_eq!(first["alpha"], 0);
    assert_eq!(first["noise_source"], "identified");
    let last = oadev["rows"].as_array().unwrap().last().unwrap();
    assert_eq!(last["noise_source"], "carried", "{last}");
}

/// Rate in rad/s, rate in deg/h, increments in arcsec and angle in deg: the same data in four
/// forms give the same deviations in SI. The conversions round each value once (1e-16), so
/// 1e-10 is ample, and a wrong factor (π/180, 3600, τ0) is off by orders of magnitude.
#[test]
fn kinds_and_units_give_the_same_si_deviations() {
    let tmp = tempfile::tempdir().unwrap();
    let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(11);
    let tau0 = 0.01;
    let rate: Vec<f64> = (0..20_000)
        .map(|_| {
            let z: f64 = StandardNormal.sample(&mut rng);
            3e-5 + 1e-4 * z
        })
        .collect();
    let deg = 180.0 / std::f64::consts::PI;
    let write = |name: &str, header: &str, values: &dyn Fn(usize) -> f64| {
        let mut s = format!("# {name}\n{header}\n");
        for k in 0..rate.len() {
            s.push_str(&format!("{},{:e}\n", k as f64 * tau0, values(k)));
        }
        let p = tmp.path().join(name);
        std::fs::write(&p, s).unwrap();
        p
    };
    let si = write("si.csv", "t_s,w_rad_s", &|k| rate[k]);
    let degh = write("degh.csv", "t_s,w", &|k| rate[k] * deg * 3600.0);
    let arcsec = write("inc.csv", "t_s,dtheta", &|k| rate[k] * tau0 * deg * 3600.0);
    let mut angle = vec![0.0];
    for r in &rate {
        angle.push(angle.last().unwrap() + r * tau0);
    }
    let deg_angle = write("angle.csv", "t_s,theta", &|k| angle[k] * deg);
    let run = |file: &Path, extra: &[&str]| -> Vec<Vec<f64>> {
        let out = tmp.path().join(file.file_stem().unwrap());
        let mut args = vec![
            "noise",
            "--input",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        ok(padstream(&args));
        table(&out.join("oadev.csv")).1
    };
    let base = run(&si, &[]);
    assert!(base.len() >= 12);
    for (file, extra) in [
        (&degh, &["--kind", "rate", "--units", "deg/h"][..]),
        (&arcsec, &["--kind", "increment", "--units", "arcsec"][..]),
        (&deg_angle, &["--kind", "angle", "--units", "deg"][..]),
    ] {
        let got = run(file, extra);
        // The angle file holds the first 20 000 angle points, one rate fewer: one term less
        // per τ (≤ 1e-3 of the variance at the longest τ); the other forms are the same data.
        for (g, b) in got.iter().zip(&base) {
            assert_eq!(g[0], b[0]);
            let tol = if extra[1] == "angle" { 2e-3 } else { 1e-10 };
            assert!(
                ((g[1] - b[1]) / b[1]).abs() < tol,
                "{extra:?} τ {}: {} vs {}",
                g[0],
                g[1],
                b[1]
            );
        }
    }
}

/// A 50 Hz log whose stamps jitter by up to ±30 % of τ0 is one uniform series at the stamps'
/// mean spacing; a real hole (ten samples lost) splits it, and nothing is differenced across.
#[test]
fn jittered_stamps_are_uniform_and_a_hole_splits() {
    let tmp = tempfile::tempdir().unwrap();
    let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(3);
    let uniform = rand_distr::Uniform::new(-0.3, 0.3).unwrap();
    let n = 20_000;
    let stamps: Vec<f64> = (0..n)
        .map(|k| (k as f64 + uniform.sample(&mut rng) * 0.5) * 0.02)
        .collect();
    let write = |name: &str, keep: &dyn Fn(usize) -> bool| {
        let mut s = String::from("t_s,gx_rad_s\n");
        for (k, t) in stamps.iter().enumerate().filter(|(k, _)| keep(*k)) {
            let z: f64 = ((k * 7919) % 1000) as f64 / 1000.0 - 0.5;
            s.push_str(&format!("{t:.6},{z:e}\n"));
        }
        let p = tmp.path().join(name);
        std::fs::write(&p, s).unwrap();
        p
    };
    let spec = ReadSpec::default();
    let all = read_input(
        &write("jitter.csv", &|_| true),
        &spec,
        &InputOptions::default(),
    )
    .unwrap();
    assert_eq!(all.kind, DataKind::Rate);
    assert_eq!(all.axes[0].segments.len(), 1, "{}", all.description);
    assert!((all.tau0 / 0.02 - 1.0).abs() < 1e-4, "τ0 {}", all.tau0);
    let holed = read_input(
        &write("hole.csv", &|k| !(5000..5010).contains(&k)),
        &spec,
        &InputOptions::default(),
    )
    .unwrap();
    let lens: Vec<usize> = holed.axes[0].segments.iter().map(Vec::len).collect();
    // Rate segments of 5000 and 14 990 samples: phase has one point more each.
    assert_eq!(lens, vec![5001, 14_991], "{}", holed.description);
}

#[test]
fn data_no_deviation_can_describe_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let cases: [(&str, &str, &[&str], &str); 8] = [
        ("empty.csv", "t_s,w_rad_s\n", &[], "usable sample"),
        (
            "one.csv",
            "t_s,w_rad_s\n0,1e-3\n",
            &[],
            "1 usable sample(s)",
        ),
        (
            "constant.csv",
            "t_s,w_rad_s\n0,1e-3\n0.1,1e-3\n0.2,1e-3\n0.3,1e-3\n",
            &[],
            "constant data have no noise",
        ),
        (
            "nan.csv",
            "t_s,w_rad_s\n0,1e-3\n0.1,NaN\n0.2,1e-3\n",
            &[],
            "nan.csv:3: column `w_rad_s`: `NaN` is not finite",
        ),
        (
            "notime.txt",
            "1\n2\n4\n",
            &["--kind", "phase"],
            "give the sample interval with --tau0",
        ),
        (
            "nokind.txt",
            "1\n2\n4\n",
            &["--tau0", "1"],
            "--kind phase|frequency|rate|angle|increment",
        ),
        (
            "phase.txt",
            "1\n2\n4\n3\n",
            &["--kind", "phase", "--tau0", "1", "--emit-filter-config"],
            "--emit-filter-config needs gyro data",
        ),
        (
            "units.txt",
            "1\n2\n4\n3\n",
            &["--kind", "rate", "--tau0", "1", "--units", "deg"],
            "rate data need an angle per time",
        ),
    ];
    for (name, text, extra, want) in cases {
        let p = tmp.path().join(name);
        std::fs::write(&p, text).unwrap();
        let out = tmp.path().join(format!("{name}.out"));
        let mut args = vec![
            "noise",
            "--input",
            p.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        let o = padstream(&args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{name}: accepted");
        assert!(stderr.contains(want), "{name}: {stderr}");
        assert!(
            stderr.contains(name),
            "{name}: the file is not named: {stderr}"
        );
        assert!(
            o.stdout.is_empty(),
            "{name}: printed {}",
            String::from_utf8_lossy(&o.stdout)
        );
    }
    for (args, want) in [
        (&["--taus", "octave,3"][..], "--taus: `octave`"),
        (&["--deviations", "allan"][..], "unknown deviation `allan`"),
    ] {
        let mut a = vec![
            "noise",
            "--input",
            "../shared/testdata/allan/PHASE.DAT",
            "--kind",
            "phase",
            "--tau0",
            "1",
            "--out",
            "unused",
        ];
        a.extend(args);
        let o = padstream(&a);
        assert!(!o.status.success());
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(want),
            "{args:?}"
        );
    }
}

/// Flicker FM (allantools' pink_frequency.txt) is a bias instability the fit must report;
/// the real gyro at rest, white-rate dominated for 8 s, has none the data could show.
#[test]
fn bias_instability_only_when_significant() {
    let tmp = tempfile::tempdir().unwrap();
    let pink = tmp.path().join("pink");
    ok(padstream(&[
        "noise",
        "--input",
        "../shared/testdata/allan/pink_frequency.txt",
        "--kind",
        "frequency",
        "--tau0",
        "42",
        "--out",
        pink.to_str().unwrap(),
    ]));
    let c = json(&pink.join("coefficients.json"));
    let b = &c["axes"][0]["fit"]["bias_instability"];
    let value = b["value"].as_f64().unwrap();
    // A flat OADEV of ~1.33e-7 at τ ≤ 2700 s: B = σ / 0.664 ≈ 2e-7.
    assert!((1.5e-7..2.5e-7).contains(&value), "B {value:e}");
    let real = tmp.path().join("real");
    ok(padstream(&[
        "noise",
        "--gyro",
        "../shared/testdata/real_gyro/vqf_static_gyro.csv",
        "--out",
        real.to_str().unwrap(),
    ]));
    let c = json(&real.join("coefficients.json"));
    for axis in c["axes"].as_array().unwrap() {
        assert_eq!(
            axis["fit"]["bias_instability"],
            Value::Null,
            "{}",
            axis["axis"]
        );
    }
}
