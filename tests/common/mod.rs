//! Helpers shared by the CLI tests: run the `padstream` binary as a user would.

use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;

/// Runs `padstream` with `args`, logging only warnings.
#[allow(dead_code)]
pub fn padstream(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_padstream"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("run padstream")
}

/// Asserts success (showing stderr otherwise) and returns stdout.
#[allow(dead_code)]
pub fn ok(o: Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The `[[node]]` tables of a six-node splicing pipeline, for launch files written by tests.
#[allow(dead_code)]
pub const SPLICING_NODES: &str = r#"
[[node]]
name = "gyro-replay"
kind = "gyro-replay"

[[node]]
name = "star-replay"
kind = "star-replay"

[[node]]
name = "ekf"
kind = "ekf"

[[node]]
name = "gap-detector"
kind = "gap-detector"

[[node]]
name = "batch"
kind = "batch"

[[node]]
name = "product"
kind = "product"
"#;

/// The `summary.json` of a run's output directory.
#[allow(dead_code)]
pub fn summary(dir: &Path) -> Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// `padstream run --offline LAUNCH --out OUT`; the product's bytes.
#[allow(dead_code)]
pub fn offline(launch: &Path, out: &Path) -> Vec<u8> {
    ok(padstream(&[
        "run",
        "--offline",
        launch.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]));
    std::fs::read(out.join("product.csv")).unwrap()
}

/// `padstream launch LAUNCH --speed S --out OUT` through the processes; the product's bytes.
#[allow(dead_code)]
pub fn launched(launch: &Path, out: &Path, speed: &str) -> Vec<u8> {
    let o = Command::new(env!("CARGO_BIN_EXE_padstream"))
        .args([
            "launch",
            launch.to_str().unwrap(),
            "--speed",
            speed,
            "--start-delay",
            "2",
            "--out",
        ])
        .arg(out)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    ok(o);
    std::fs::read(out.join("product.csv")).unwrap()
}

/// `padstream launch LAUNCH --out OUT EXTRA…` through the processes, with warnings logged; its
/// output, to look at the exit status and stderr.
#[allow(dead_code)]
pub fn launch_output(launch: &Path, out: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_padstream"))
        .args([
            "launch",
            launch.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args(extra)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap()
}
