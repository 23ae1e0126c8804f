//! Recording and replay (the telemetry issue): a recorder node writes every topic of a run to
//! one file; `padstream replay` of it reproduces the product byte for byte; a recording of
//! another format version is refused with a message saying so.

use std::path::Path;
use std::process::{Command, Output};

use padstream::formats::recording::Recording;

fn padstream_env(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_padstream"))
        .args(args)
        .env("RUST_LOG", "warn")
        .env("SOURCE_DATE_EPOCH", "1797292800")
        .output()
        .unwrap()
}

fn success(o: Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// `launch/replay-files.toml` with a recorder node, its paths made absolute.
fn recording_launch(dir: &Path) -> std::path::PathBuf {
    let sample = std::path::absolute("launch/telemetry/sample").unwrap();
    let text = std::fs::read_to_string("launch/replay-files.toml")
        .unwrap()
        .replace("\"telemetry/sample", &format!("\"{}", sample.display()))
        + "\n[[node]]\nname = \"recorder\"\nkind = \"recorder\"\n";
    let path = dir.join("record.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Launches the sample run with a recorder into `dir/run`; returns that directory.
fn recorded_run(dir: &Path) -> std::path::PathBuf {
    let launch = recording_launch(dir);
    let run = dir.join("run");
    success(padstream_env(&[
        "launch",
        launch.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
    ]));
    run
}

#[test]
fn record_then_replay_reproduces_the_product() {
    let dir = tempfile::tempdir().unwrap();
    let run = recorded_run(dir.path());
    let file = run.join("recording.padrec");
    let rec = Recording::read(&file).unwrap();
    // Every topic of the run, each message once: the replays' and the EKF's counts.
    let counts: std::collections::BTreeMap<String, u64> = rec.counts().into_iter().collect();
    assert_eq!(counts["gyro"], 6000);
    assert_eq!(counts["star"], 599);
    assert_eq!(counts["attitude/ekf"], 6000);
    assert_eq!(counts["gyro/end"], 1);
    assert_eq!(counts["star/end"], 1);
    assert_eq!(counts["attitude/ekf/end"], 1);
    assert_eq!(counts["gap"], 2, "one gap: opened and closed");
    assert!(counts["attitude/splice"] >= 11, "{counts:?}");
    assert!(rec.header.launch_text.contains("kind = \"recorder\""));

    let product = std::fs::read(run.join("product.csv")).unwrap();
    let aem = std::fs::read(run.join("product.aem")).unwrap();
    for speed in ["max", "200"] {
        let out = dir.path().join(format!("replay-{speed}"));
        success(padstream_env(&[
            "replay",
            file.to_str().unwrap(),
            "--speed",
            speed,
            "--out",
            out.to_str().unwrap(),
        ]));
        assert!(
            std::fs::read(out.join("product.csv")).unwrap() == product,
            "replay at {speed}: the product differs"
        );
        assert!(std::fs::read(out.join("product.aem")).unwrap() == aem);
        // The replay does not record itself.
        assert!(!out.join("recording.padrec").exists());
    }
}

#[test]
fn a_recording_of_another_version_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let run = recorded_run(dir.path());
    let mut bytes = std::fs::read(run.join("recording.padrec")).unwrap();
    bytes[8..12].copy_from_slice(&3u32.to_le_bytes());
    let other = dir.path().join("v3.padrec");
    std::fs::write(&other, &bytes).unwrap();
    let o = padstream_env(&[
        "replay",
        other.to_str().unwrap(),
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        stderr.contains("recording format version 3; this padstream reads version 2"),
        "{stderr}"
    );
    // A cut-off file says so too.
    let cut = dir.path().join("cut.padrec");
    let good = std::fs::read(run.join("recording.padrec")).unwrap();
    std::fs::write(&cut, &good[..good.len() / 2]).unwrap();
    let o = padstream_env(&[
        "replay",
        cut.to_str().unwrap(),
        "--out",
        dir.path().join("y").to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(stderr.contains("cut off"), "{stderr}");
}

/// One flipped bit in a recorded gyro sample (the case: it replayed with exit 0 and
/// changed 3009 product rows) is refused before any node starts, naming the entry and its
/// byte offset, and no product is written.
#[test]
fn a_flipped_bit_is_refused_naming_the_entry() {
    let dir = tempfile::tempdir().unwrap();
    let run = recorded_run(dir.path());
    let mut bytes = std::fs::read(run.join("recording.padrec")).unwrap();
    // Frames after the 12-byte magic and version: length, CRC, payload.
    let frame_len =
        |at: usize| 8 + u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
    let first = 12 + frame_len(12);
    let second = first + frame_len(first);
    // Entry 1 is the first recorded message; flip a bit in the middle of its payload.
    bytes[first + 8 + (second - first - 8) / 2] ^= 0x04;
    let bad = dir.path().join("flipped.padrec");
    std::fs::write(&bad, &bytes).unwrap();
    let out = dir.path().join("z");
    let o = padstream_env(&[
        "replay",
        bad.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        stderr.contains(&format!("entry 1 at byte {first}: its checksum is")),
        "{stderr}"
    );
    assert!(!out.join("product.csv").exists());
}
