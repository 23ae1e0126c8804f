//! Helpers shared by the CLI tests: run the `padstream` binary as a user would.

use std::path::Path;
use std::process::{Command, Output};
use std::time::Duration;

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

/// The complete product rows (data lines ending in a line feed) in `path` so far.
#[allow(dead_code)]
pub fn complete_rows(path: &Path) -> usize {
    let Ok(bytes) = std::fs::read(path) else {
        return 0;
    };
    let complete = match bytes.iter().rposition(|&b| b == b'\n') {
        Some(i) => &bytes[..=i],
        None => return 0,
    };
    // The header's comment lines and the column line are not rows.
    complete
        .split(|&b| b == b'\n')
        .filter(|l| !l.is_empty() && !l.starts_with(b"#") && !l.starts_with(b"time"))
        .count()
}

/// Waits (up to 60 s) until the run's product holds at least `n` complete rows: proof that
/// streaming is under way, not a guess by a fixed sleep. Returns the count seen.
#[allow(dead_code)]
pub fn wait_for_rows(path: &Path, n: usize) -> usize {
    for _ in 0..600 {
        let rows = complete_rows(path);
        if rows >= n {
            return rows;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    panic!("{}: fewer than {n} rows after 60 s", path.display());
}

/// How many node processes of the launcher `pid`'s run are running.
#[allow(dead_code)]
pub fn nodes_running(pid: u32) -> usize {
    Command::new("pgrep")
        .args(["-f", &format!("prefix r{pid}x")])
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).lines().count())
        .unwrap_or(0)
}

/// Whether a process whose command line contains `pattern` runs.
#[allow(dead_code)]
pub fn process_running(pattern: &str) -> bool {
    Command::new("pgrep")
        .args(["-f", pattern])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Waits up to 5 s for the nodes of the launcher `pid`'s run to be gone; returns how many are
/// left.
#[allow(dead_code)]
pub fn nodes_left_after_5_s(pid: u32) -> usize {
    let mut left = nodes_running(pid);
    for _ in 0..50 {
        if left == 0 {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
        left = nodes_running(pid);
    }
    left
}

/// The shared-memory objects of the launcher `pid`'s run.
#[allow(dead_code)]
pub fn shm_of(pid: u32) -> Vec<std::ffi::OsString> {
    let prefix = format!("ps_r{pid}x");
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| e.file_name())
        .collect()
}

/// Starts `padstream launch launch/default.toml` into `out` at 10× real time (a run of about
/// ten minutes, long enough to be signalled mid-stream), logging only warnings, with stdout
/// and stderr piped; `extra` arguments after the rest.
#[allow(dead_code)]
pub fn launch_default_paced(out: &Path, extra: &[&str]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_padstream"))
        .args(["launch", "launch/default.toml", "--speed", "10", "--out"])
        .arg(out)
        .args(extra)
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start padstream launch")
}

/// The lines of a product-format file without its `#` header lines (the column line stays).
#[allow(dead_code)]
pub fn data_lines(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(str::to_string)
        .collect()
}
