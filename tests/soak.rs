//! The soak harness through the launched processes: the CI's short soak (3 simulated hours,
//! 8 gaps of every kind, 2 faults) passes every invariant, and says so in `soak.json` with its
//! figures; a plan that cannot be drawn is refused before anything runs. The 24 h soak of the
//! README is the same command with more hours, gaps and faults (too long for CI).

mod common;

use common::padstream;

/// Every invariant the issue names, as `soak.json` calls them.
const INVARIANTS: [&str; 9] = [
    "run_completed",
    "rows_per_epoch",
    "rows_per_epoch",
    "no_drops",
    "gaps_spliced_or_degraded",
    "identical_to_offline",
    "faults_recovered",
    "memory_bounded",
    "no_shared_memory_left",
];

#[test]
fn the_short_soak_passes_every_invariant_with_its_faults_recovered() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("soak");
    let o = padstream(&[
        "soak",
        "--hours",
        "3",
        "--gaps",
        "8",
        "--faults",
        "2",
        "--speed",
        "200",
        "--seed",
        "1",
        "--out",
        out.to_str().expect("utf-8 path"),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("soak.json")).expect("soak.json"))
            .expect("soak.json parses");
    assert_eq!(report["pass"], true);
    let names: Vec<&str> = report["invariants"]
        .as_array()
        .expect("invariants")
        .iter()
        .map(|i| {
            assert_eq!(i["pass"], true, "{i}");
            i["name"].as_str().expect("name")
        })
        .collect();
    assert_eq!(names, INVARIANTS);
    // Both faults were sent and each recovered by one restart of the node it hit.
    let faults = report["faults"].as_array().expect("faults");
    assert_eq!(faults.len(), 2);
    for f in faults {
        assert_eq!(f["recovered"], true, "{f}");
        assert!(
            f["recovered_after_s"].as_f64().is_some_and(|s| s > 0.0),
            "{f}"
        );
    }
    assert_eq!(report["attempts"], 3);
    // Every kind of gap was in the run, and each has its outcome: the long one degraded
    // (longer than the batch buffer), the others spliced, the first before the first fix.
    let gaps = report["gaps"].as_array().expect("gaps");
    assert_eq!(gaps.len(), 8);
    let outcome = |role: &str| -> Vec<String> {
        gaps.iter()
            .filter(|g| g["role"] == role)
            .map(|g| g["outcome"].as_str().unwrap_or("").to_string())
            .collect()
    };
    assert_eq!(outcome("long"), ["degraded: longer than the batch buffer"]);
    assert_eq!(outcome("back_to_back"), ["spliced", "spliced"]);
    assert_eq!(outcome("at_end"), ["spliced"]);
    assert!(outcome("at_start")[0].starts_with("before the first star fix"));
    // Memory sampled every wall second for every node and the launcher, with peak and final.
    let nodes = report["nodes"].as_object().expect("nodes");
    for n in [
        "gyro-replay",
        "star-replay",
        "ekf",
        "gap-detector",
        "batch",
        "product",
        "launcher",
    ] {
        let v = &nodes[n];
        assert!(v["samples"].as_u64().is_some_and(|s| s >= 20), "{n}: {v}");
        assert!(
            v["peak_rss_bytes"].as_u64().is_some_and(|b| b > 1_000_000),
            "{n}: {v}"
        );
    }
    assert!(report["latency"]["p99_us"].as_f64().is_some());
    // The two hops of the primary filter: each stamped just before its send, so every hop's
    // median is positive (stamps taken after the send made filter → product negative).
    for hop in ["gyro_to_filter", "filter_to_product"] {
        let h = &report["latency"]["hops"][hop];
        assert!(h["epochs"].as_u64().is_some_and(|n| n > 1000), "{hop}: {h}");
        assert!(h["p50_us"].as_f64().is_some_and(|p| p > 0.0), "{hop}: {h}");
    }
    // The plot is a PNG.
    let png = std::fs::read(out.join("soak.png")).expect("soak.png");
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    // The final table names every invariant's verdict.
    assert_eq!(stdout.matches("PASS ").count(), 9, "{stdout}");
}

#[test]
fn a_plan_that_does_not_fit_is_refused_naming_why() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("soak");
    let o = padstream(&[
        "soak",
        "--hours",
        "1",
        "--gaps",
        "60",
        "--out",
        out.to_str().expect("utf-8 path"),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("60 gaps do not fit 1 h"), "{err}");
    assert!(!out.join("soak.json").exists());
    let o = padstream(&[
        "soak",
        "--states",
        "9",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--states: 9 is neither 6 nor 15"));
}
