//! Launch files: every one in launch/ runs through `padstream run --offline`, and the offline
//! pipeline's product equals the estimator's on the same data.

mod common;

use common::{ok, padstream};

use std::path::Path;

fn data_lines(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(str::to_string)
        .collect()
}

#[test]
fn every_launch_file_runs_offline() {
    let tmp = tempfile::tempdir().unwrap();
    let mut files: Vec<_> = std::fs::read_dir("launch")
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 23, "{files:?}");
    for file in files {
        let stem = file.file_stem().unwrap().to_str().unwrap().to_string();
        let out = tmp.path().join(&stem);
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
        assert!(
            summary["metrics"]["whole"]["pointing_arcsec"]
                .as_f64()
                .is_some(),
            "{stem}"
        );
    }
}

#[test]
fn offline_pipeline_equals_the_estimator_on_the_same_data() {
    // The default launch file simulates starless_800.toml and splices rts15 over its gap;
    // simulate it by hand, estimate with ekf15 spliced by rts15 over the whole history, and
    // compare the product records (the headers name different commands): the bounded,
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
    let est = tmp.path().join("ekf15.csv");
    ok(padstream(&[
        "estimate",
        "--data",
        data.to_str().unwrap(),
        "--method",
        "ekf15",
        "--splice",
        "rts15",
        "--out",
        est.to_str().unwrap(),
    ]));
    let a = data_lines(&run.join("product.csv"));
    let b = data_lines(&est);
    assert_eq!(a.len(), b.len());
    assert!(
        a == b,
        "the offline pipeline's product differs from the estimator's"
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
    std::fs::write(
        &missing,
        "name = \"m\"\nspeed = \"max\"\nout = \"o\"\n[source]\nscenario = \"nope.toml\"\n",
    )
    .unwrap();
    let o = padstream(&["run", "--offline", missing.to_str().unwrap()]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("nope.toml: cannot read scenario"), "{e}");
}
