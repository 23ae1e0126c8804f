//! Helpers shared by the CLI tests: run the `padstream` binary as a user would.

use std::process::{Command, Output};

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
