//! Launch files: every one in launch/ runs through `padstream run --offline`, and the offline
//! pipeline's product equals the estimator's on the same data.

mod common;

use common::{data_lines, ok, padstream};

/// Every launch file's whole-span pointing bound (″) of its definitive product and its number
/// of starless intervals.
/// Each run is seeded and filtered with its scenario's own gyro noise (Table 6.1 where the
/// scenario lacks N or K), so its figure is fixed (the comment); the bound is that figure + 25 %,
/// room for a deliberate change of tuning or noise draw and none for a broken estimator or
/// splice (which give arcseconds to arcminutes more). Lower is never a failure. A new launch
/// file needs its line here.
const LAUNCH_FILES: [(&str, f64, usize); 30] = [
    ("axis_slews", 0.35, 0),              // 0.273″
    ("default", 1.29, 1),                 // 1.027″
    ("high_slew", 0.35, 0),               // 0.277″
    ("icesat_gyros", 0.35, 0),            // 0.274″
    ("latency", 0.32, 0),                 // 0.254″
    ("low_beta_day", 1.49, 15),           // 1.185″
    ("noise_case1_awn", 0.26, 0),         // 0.206″
    ("noise_case2_arw", 0.32, 0),         // 0.252″
    ("noise_case3_rrw", 0.27, 0),         // 0.215″
    ("noise_case4_all", 0.34, 0),         // 0.270″
    ("nominal", 0.35, 0),                 // 0.273″
    ("nominal_jitter", 0.71, 0),          // 0.568″
    ("one_day", 0.85, 7),                 // 0.676″
    ("replay-files", 0.35, 1),            // 0.277″
    ("rtw_scan_hrg", 0.32, 0),            // 0.255″
    ("rtw_starless_0000", 0.34, 0),       // 0.266″
    ("rtw_starless_0500", 0.61, 1),       // 0.487″
    ("rtw_starless_1000", 1.73, 1),       // 1.379″
    ("rtw_starless_1500", 5.32, 1),       // 4.255″
    ("rtw_starless_2000", 7.00, 1),       // 5.595″
    ("rtw_starless_2000_hrg", 0.81, 1),   // 0.645″
    ("star_vectors", 0.30, 0),            // 0.235″
    ("starless_800", 1.29, 1),            // 1.027″
    ("starless_800_hrg", 0.44, 1),        // 0.350″
    ("starless_sweep_0000", 0.35, 0),     // 0.273″
    ("starless_sweep_0500", 0.82, 1),     // 0.653″
    ("starless_sweep_1000", 2.47, 1),     // 1.973″
    ("starless_sweep_1500", 4.00, 1),     // 3.195″
    ("starless_sweep_2000", 8.84, 1),     // 7.066″
    ("starless_sweep_2000_hrg", 1.09, 1), // 0.865″
];

/// The definitive product's goals on the shipped launch files, whole span (issue 16).
const GOALS: [(&str, f64); 3] = [
    ("nominal", 0.30),
    ("starless_800_hrg", 0.40),
    ("rtw_starless_2000_hrg", 0.75),
];

/// Launch files with a plug-in filter, or several filters: they run only through the
/// processes (tests/plugin.rs runs adaptive, plugin_template and side_by_side, tests/plugin_python.rs
/// plugin_python); offline refuses them, saying why.
const LAUNCHED_ONLY: [&str; 4] = [
    "adaptive",
    "plugin_python",
    "plugin_template",
    "side_by_side",
];

#[test]
fn every_launch_file_runs_offline() {
    let tmp = tempfile::tempdir().unwrap();
    let mut files: Vec<_> = std::fs::read_dir("launch")
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    for stem in LAUNCHED_ONLY {
        let path = format!("launch/{stem}.toml");
        let o = padstream(&["run", "--offline", &path, "--out", "/nonexistent/x"]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{stem}");
        assert!(e.contains("only in `padstream launch`"), "{stem}: {e}");
    }
    files.retain(|f| {
        !LAUNCHED_ONLY
            .iter()
            .any(|s| f.ends_with(format!("{s}.toml")))
    });
    let stems: Vec<String> = files
        .iter()
        .map(|f| f.file_stem().unwrap().to_str().unwrap().to_string())
        .collect();
    let listed: Vec<&str> = LAUNCH_FILES.iter().map(|l| l.0).collect();
    assert_eq!(
        stems, listed,
        "launch/ and the table of launch files differ"
    );
    for (file, (stem, bound, gaps)) in files.iter().zip(LAUNCH_FILES) {
        let out = tmp.path().join(stem);
        ok(padstream(&[
            "run",
            "--offline",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]));
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        let rows = summary["product_rows"].as_u64().unwrap();
        // The simulated star tracker's first frame is at t = 0: one row per gyro sample.
        assert_eq!(rows, summary["gyro_samples"].as_u64().unwrap(), "{stem}");
        assert_eq!(summary["nodes"]["ekf"]["rejected"], 0, "{stem}");
        assert_eq!(
            data_lines(&out.join("product.csv")).len() as u64,
            rows + 1,
            "{stem}"
        );
        let pointing = summary["metrics"]["whole"]["pointing_arcsec"]
            .as_f64()
            .unwrap_or_else(|| panic!("{stem}: no pointing"));
        assert!(
            pointing > 0.0 && pointing < bound,
            "{stem}: pointing {pointing}″, bound {bound}″"
        );
        // The definitive product is the smoother's (and the splices'): never worse than the
        // quicklook's filter rows over the same span (seen: at most 0.83 of it, nominal_jitter).
        let quicklook = summary["quicklook"]["metrics"]["whole"]["pointing_arcsec"]
            .as_f64()
            .unwrap_or_else(|| panic!("{stem}: no quicklook pointing"));
        assert!(
            pointing <= 0.9 * quicklook,
            "{stem}: product {pointing}″, quicklook {quicklook}″"
        );
        assert_eq!(summary["quicklook"]["rows"], rows, "{stem}");
        assert_eq!(
            data_lines(&out.join("quicklook.csv")).len() as u64,
            rows + 1,
            "{stem}"
        );
        if let Some((_, goal)) = GOALS.iter().find(|(g, _)| *g == stem) {
            assert!(
                pointing <= *goal,
                "{stem}: {pointing}″ misses its goal {goal}″"
            );
        }
        let found = summary["gaps"].as_array().unwrap();
        assert_eq!(found.len(), gaps, "{stem}: {found:?}");
        for g in found {
            assert!(g["failure"].is_null(), "{stem}: {g}");
        }
    }
}

#[test]
fn offline_pipeline_equals_the_estimator_on_the_same_data() {
    // The default launch file simulates starless_800.toml and splices rts15 over its gap;
    // simulate it by hand and estimate with ekf15, and with ekf15 spliced by rts15 over the
    // whole history. The quicklook is the filter's rows (its starless rows flagged), and the
    // definitive product's splice rows are the offline splice's, line for line: the bounded,
    // streamed splice equals the offline one.
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    ok(padstream(&[
        "run",
        "--offline",
        "launch/default.toml",
        "--out",
        run.to_str().unwrap(),
    ]));
    let data = tmp.path().join("data");
    ok(padstream(&[
        "simulate",
        "--scenario",
        "launch/scenarios/starless_800.toml",
        "--out",
        data.to_str().unwrap(),
    ]));
    let estimate = |name: &str, extra: &[&str]| {
        let out = tmp.path().join(name);
        let mut args = vec![
            "estimate",
            "--data",
            data.to_str().unwrap(),
            "--method",
            "ekf15",
        ];
        args.extend(extra);
        args.extend(["--out", out.to_str().unwrap()]);
        ok(padstream(&args));
        data_lines(&out)
    };
    let ekf = estimate("ekf15.csv", &[]);
    let spliced = estimate("ekf15+rts15.csv", &["--splice", "rts15"]);
    let quicklook: Vec<String> = data_lines(&run.join("quicklook.csv"))
        .iter()
        .map(|l| l.replace(",starless,", ",ekf,"))
        .collect();
    assert_eq!(quicklook.len(), ekf.len());
    assert!(
        quicklook == ekf,
        "the quicklook differs from the estimator's ekf15"
    );
    let product = data_lines(&run.join("product.csv"));
    assert_eq!(product.len(), spliced.len());
    let mut splice_rows = 0;
    for (a, b) in product.iter().zip(&spliced) {
        if a.starts_with("time_ns") || a.contains(",splice:rts15,") {
            assert_eq!(a, b, "a splice row differs from the offline splice's");
            splice_rows += usize::from(!a.starts_with("time_ns"));
        } else {
            assert!(a.contains(",smoothed,"), "{a}");
        }
    }
    assert!(
        splice_rows > 7900,
        "{splice_rows} splice rows for an 800 s gap"
    );
}

#[test]
fn bad_launch_files_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("bad.toml");
    std::fs::write(
        &bad,
        "name = \"b\"\nspeed = 0\nout = \"o\"\n[source]\nscenario = \"x.toml\"\n",
    )
    .unwrap();
    let o = padstream(&["run", "--offline", bad.to_str().unwrap()]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("bad.toml: key `speed`: 0 is not a positive factor"),
        "{e}"
    );
    let missing = tmp.path().join("missing.toml");
    // `out` is relative to the working directory: a temporary one keeps the failure's
    // summary.json.partial out of the repository.
    let out = tmp.path().join("o");
    std::fs::write(
        &missing,
        format!(
            "name = \"m\"\nspeed = \"max\"\nout = \"{}\"\n[source]\nscenario = \"nope.toml\"\n{}",
            out.display(),
            common::SPLICING_NODES
        ),
    )
    .unwrap();
    let o = padstream(&["run", "--offline", missing.to_str().unwrap()]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("nope.toml: cannot read scenario"), "{e}");
    let failure = std::fs::read_to_string(out.join("summary.json.partial")).unwrap();
    assert!(failure.contains("\"complete\": false"), "{failure}");
}
