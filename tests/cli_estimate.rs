//! `padstream estimate`, `evaluate` and `plot` as a user runs them, on a short starless run.

mod common;

use common::{ok, padstream};

use std::path::{Path, PathBuf};

/// 1500 s of nominal pointing with a 300 s sun interval from 600 s.
fn simulated(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string("launch/scenarios/nominal.toml").unwrap();
    let text = text.replace("duration = 5800.0", "duration = 1500.0")
        + "\n[[starless]]\nstart = 600.0\nend = 900.0\ncause = \"sun\"\n";
    let scn = dir.join("short_gap.toml");
    std::fs::write(&scn, text).unwrap();
    let data = dir.join("data");
    ok(padstream(&[
        "simulate",
        "--scenario",
        scn.to_str().unwrap(),
        "--out",
        data.to_str().unwrap(),
    ]));
    data
}

/// Rows of `path` whose source is `source`.
fn rows_from(path: &Path, source: &str) -> usize {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .filter(|l| l.rsplit(',').nth(1) == Some(source))
        .count()
}

/// A 6-state batch cannot follow the 1000 ppm calibration errors: its splice disagrees with
/// the EKF at the ends and is refused, saying why; `--force` keeps it (the dissertation's
/// IN_EKF rows) and says that too.
#[test]
fn an_inconsistent_splice_is_refused_unless_forced() {
    let tmp = tempfile::tempdir().unwrap();
    let data = simulated(tmp.path());
    let d = data.to_str().unwrap();
    let run = |out: &Path, extra: &[&str]| {
        let mut args = vec!["estimate", "--data", d, "--method", "ekf15"];
        args.extend_from_slice(&["--splice", "batch6", "--out", out.to_str().unwrap()]);
        args.extend_from_slice(extra);
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_padstream"))
            .args(&args)
            .env("RUST_LOG", "info")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let refused = tmp.path().join("refused.csv");
    let log = run(&refused, &[]);
    assert!(
        log.contains("gap: EKF kept: inconsistent: at the gap's start the splice and the EKF differ by |R| = ["),
        "{log}"
    );
    assert_eq!(rows_from(&refused, "splice:batch6"), 0);
    let forced = tmp.path().join("forced.csv");
    let log = run(&forced, &["--force"]);
    assert!(
        log.contains("gap: spliced, forced: inconsistent: "),
        "{log}"
    );
    // The 300 s gap at 10 Hz, and the re-convergence after it.
    assert!(rows_from(&forced, "splice:batch6") >= 2999, "{log}");
    // --force means nothing without a splice.
    let o = padstream(&["estimate", "--data", d, "--method", "ekf15", "--force"]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--splice"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn estimate_evaluate_and_plot_a_spliced_run() {
    let tmp = tempfile::tempdir().unwrap();
    let data = simulated(tmp.path());
    let d = data.to_str().unwrap();
    let ekf = tmp.path().join("ekf15.csv");
    let spliced = tmp.path().join("ekf15_rts15.csv");
    ok(padstream(&[
        "estimate",
        "--data",
        d,
        "--method",
        "ekf15",
        "--out",
        ekf.to_str().unwrap(),
    ]));
    ok(padstream(&[
        "estimate",
        "--data",
        d,
        "--method",
        "ekf15",
        "--splice",
        "rts15",
        "--out",
        spliced.to_str().unwrap(),
    ]));
    // One row per gyro epoch; the gap's rows come from the splice.
    let text = std::fs::read_to_string(&spliced).unwrap();
    let rows: Vec<&str> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .collect();
    assert_eq!(rows.len(), 15_000);
    let spliced_rows = rows.iter().filter(|l| l.contains(",splice:rts15,")).count();
    assert!(
        (3000..3500).contains(&spliced_rows),
        "{spliced_rows} spliced rows for a 300 s gap"
    );

    let table = ok(padstream(&[
        "evaluate",
        "--data",
        d,
        "--estimate",
        ekf.to_str().unwrap(),
        spliced.to_str().unwrap(),
    ]));
    assert!(
        table.contains("Starless samples only (1 intervals)"),
        "{table}"
    );
    // The gap-only pointing (4th number) of the spliced product beats the EKF's.
    let pointing = |label: &str| -> f64 {
        table
            .lines()
            .filter(|l| l.starts_with(label))
            .nth(1)
            .and_then(|l| l.split_whitespace().nth(4))
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no gap row for {label} in {table}"))
    };
    assert!(pointing("ekf15_rts15") < pointing("ekf15 "), "{table}");

    let plots = tmp.path().join("plots");
    ok(padstream(&[
        "plot",
        "--data",
        d,
        "--estimate",
        spliced.to_str().unwrap(),
        "--out",
        plots.to_str().unwrap(),
    ]));
    for name in ["ekf15_rts15_errors.png", "ekf15_rts15_calibration.png"] {
        let png = std::fs::read(plots.join(name)).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{name}");
        // IHDR width and height, big-endian at bytes 16..24.
        let w = u32::from_be_bytes(png[16..20].try_into().unwrap());
        let h = u32::from_be_bytes(png[20..24].try_into().unwrap());
        assert_eq!((w, h), (1600, 1100), "{name}");
        // A blank canvas compresses to a few kB; curves, bands and text do not.
        assert!(png.len() > 30_000, "{name}: {} bytes", png.len());
    }
    // Two estimates together: one picture of both (the filters of a run side by side).
    ok(padstream(&[
        "plot",
        "--data",
        d,
        "--estimate",
        ekf.to_str().unwrap(),
        "--estimate",
        spliced.to_str().unwrap(),
        "--out",
        plots.to_str().unwrap(),
    ]));
    let png = std::fs::read(plots.join("compare_errors.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(
        png.len() > 30_000,
        "compare_errors.png: {} bytes",
        png.len()
    );
    // A directory that is not a run says so.
    let o = padstream(&["plot", "--data", d, "--run", d]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr)
            .contains("no quicklook.csv, quicklook-*.csv or product.csv"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn bad_estimate_invocations_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let data = simulated(tmp.path());
    let d = data.to_str().unwrap();
    let fails = |args: &[&str], want: &str| {
        let o = padstream(args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(stderr.contains(want), "{args:?}: {stderr}");
    };
    fails(
        &["estimate", "--data", d, "--method", "kalman"],
        "unknown method `kalman`",
    );
    fails(
        &[
            "estimate", "--data", d, "--method", "rts15", "--splice", "rts15",
        ],
        "--splice replaces EKF rows",
    );
    fails(
        &[
            "estimate",
            "--data",
            d,
            "--method",
            "ekf6",
            "--gap-threshold=-1",
        ],
        "--gap-threshold must be a non-negative",
    );
    fails(
        &["estimate", "--data", "no/such/dir", "--method", "ekf6"],
        "no/such/dir/gyro.csv",
    );
    // A corrupted record is reported with file, line and column: skipped by default, the
    // end of the run under `--on-bad-record fail`.
    let gyro = data.join("gyro.csv");
    let text = std::fs::read_to_string(&gyro).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    lines[100] = lines[100].replacen(",valid", ",bogus", 1);
    std::fs::write(&gyro, lines.join("\n") + "\n").unwrap();
    let want = "gyro.csv:101: column `status`: unknown gyro status `bogus`";
    let o = padstream(&["estimate", "--data", d, "--method", "ekf6"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains(want), "{stderr}");
    fails(
        &[
            "estimate",
            "--data",
            d,
            "--method",
            "ekf6",
            "--on-bad-record",
            "fail",
        ],
        want,
    );
}
