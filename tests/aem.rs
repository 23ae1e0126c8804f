//! The CCSDS AEM product (the telemetry issue): written from the stream by the product node, read
//! back by an independent parser (the `ccsds-ndm` crate), its numbers the CSV product's.

mod common;

use std::path::Path;
use std::process::Command;

use ccsds_ndm::MessageType;
use ccsds_ndm::common::AemAttitudeState;
use common::{ok, padstream};

/// 2026-12-15T00:00:00 UTC, as seconds since 1970: the creation date the runs are given.
const SOURCE_DATE_EPOCH: &str = "1797292800";

struct CsvRow {
    time_ns: i64,
    q: [f64; 4],
    source: String,
}

fn csv_rows(path: &Path) -> Vec<CsvRow> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("time_ns"))
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            CsvRow {
                time_ns: f[0].parse().unwrap(),
                q: [1, 2, 3, 4].map(|i| f[i].parse().unwrap()),
                source: f[20].to_string(),
            }
        })
        .collect()
}

/// `2003-10-01T` + the clock of `ns` after midnight (the sample's epoch is midnight TAI and it
/// lasts ten minutes): written out here, not with the library's formatter.
fn expected_epoch(ns: i64) -> String {
    let s = ns / 1_000_000_000;
    format!(
        "2003-10-01T{:02}:{:02}:{:02}.{:09}",
        s / 3600,
        s / 60 % 60,
        s % 60,
        ns % 1_000_000_000
    )
}

/// Reads `dir/stem.aem` with the independent parser and checks it against `dir/stem.csv`: one
/// segment per run of equal source (`want`), each row's epoch and quaternion bit for bit.
/// Returns the AEM's text.
fn check_aem(dir: &Path, stem: &str, want: &[&str]) -> String {
    let text = std::fs::read_to_string(dir.join(format!("{stem}.aem"))).unwrap();
    assert!(
        text.contains("\nCREATION_DATE = 2026-12-15T00:00:00.000\n"),
        "{}",
        &text[..300]
    );

    let Ok(MessageType::Aem(aem)) = ccsds_ndm::from_str(&text) else {
        panic!(
            "ccsds-ndm does not read the product as an AEM: {:?}",
            ccsds_ndm::from_str(&text).err()
        );
    };
    assert_eq!(aem.version, "2.0");
    assert_eq!(aem.header.originator, "padstream");

    let rows = csv_rows(&dir.join(format!("{stem}.csv")));
    // One segment per run of equal source in the CSV (an hour of rows at most; ten minutes here).
    let mut runs: Vec<&str> = Vec::new();
    for r in &rows {
        if runs.last() != Some(&r.source.as_str()) {
            runs.push(&r.source);
        }
    }
    assert_eq!(runs, want);
    assert_eq!(aem.body.segment.len(), runs.len());

    let mut k = 0;
    let mut last_epoch = String::new();
    for (segment, source) in aem.body.segment.iter().zip(&runs) {
        let m = &segment.metadata;
        assert_eq!(m.object_name, "ICESAT");
        assert_eq!(m.object_id, "2003-002A");
        assert_eq!(m.ref_frame_a, "EME2000");
        assert_eq!(m.ref_frame_b, "SC_BODY_1");
        assert_eq!(m.time_system, "TAI");
        assert!(
            m.comment
                .iter()
                .any(|c| c.contains(&format!("source = {source}"))),
            "{:?}",
            m.comment
        );
        let states = &segment.data.attitude_states;
        assert_eq!(m.start_time.as_str(), expected_epoch(rows[k].time_ns));
        assert_eq!(
            m.stop_time.as_str(),
            expected_epoch(rows[k + states.len() - 1].time_ns)
        );
        for s in states {
            let Some(AemAttitudeState::QuaternionEphemeris(e)) = s.content() else {
                panic!("not a quaternion line");
            };
            let row = &rows[k];
            let epoch = e.epoch.as_str().to_string();
            assert_eq!(epoch, expected_epoch(row.time_ns));
            // Fixed-width calendar stamps: string order is time order.
            assert!(epoch > last_epoch, "{epoch} after {last_epoch}");
            last_epoch = epoch;
            let q = [
                e.quaternion.q1,
                e.quaternion.q2,
                e.quaternion.q3,
                e.quaternion.qc,
            ];
            // Shortest round-trip numbers on both sides: the same f64, bit for bit.
            assert_eq!(q, row.q, "row {k}");
            let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            // Unit to round-off: the filters renormalise at every step; the components and
            // this sum each round at 1.1e-16.
            assert!((norm - 1.0).abs() < 1e-15, "norm {norm}");
            k += 1;
        }
    }
    assert_eq!(k, rows.len(), "every {stem} row is in the AEM");

    text
}

#[test]
fn aem_product_parses_and_equals_the_csv_product() {
    let dir = tempfile::tempdir().unwrap();
    let streamed = dir.path().join("streamed");
    let o = Command::new(env!("CARGO_BIN_EXE_padstream"))
        .args([
            "launch",
            "launch/replay-files.toml",
            "--out",
            streamed.to_str().unwrap(),
        ])
        .env("RUST_LOG", "warn")
        .env("SOURCE_DATE_EPOCH", SOURCE_DATE_EPOCH)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The definitive product: the smoother's rows around the splice; the quicklook: the
    // filter's, starless past the gap threshold.
    let text = check_aem(
        &streamed,
        "product",
        &["smoothed", "splice:rts15", "smoothed"],
    );
    check_aem(&streamed, "quicklook", &["ekf", "starless", "ekf"]);

    // The offline run writes the same AEM, byte for byte.
    let offline = dir.path().join("offline");
    let o = Command::new(env!("CARGO_BIN_EXE_padstream"))
        .args([
            "run",
            "--offline",
            "launch/replay-files.toml",
            "--out",
            offline.to_str().unwrap(),
        ])
        .env("RUST_LOG", "warn")
        .env("SOURCE_DATE_EPOCH", SOURCE_DATE_EPOCH)
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(std::fs::read(offline.join("product.aem")).unwrap() == text.as_bytes());
    assert!(
        std::fs::read(offline.join("quicklook.aem")).unwrap()
            == std::fs::read(streamed.join("quicklook.aem")).unwrap()
    );
    // Without SOURCE_DATE_EPOCH the creation date is now; the rest is unchanged.
    let now = dir.path().join("now");
    ok(padstream(&[
        "run",
        "--offline",
        "launch/replay-files.toml",
        "--out",
        now.to_str().unwrap(),
    ]));
    let now_text = std::fs::read_to_string(now.join("product.aem")).unwrap();
    let strip = |t: &str| {
        t.lines()
            .filter(|l| !l.starts_with("CREATION_DATE"))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(strip(&now_text), strip(&text));
    assert!(!now_text.contains("CREATION_DATE = 2026-12-15T00:00:00.000"));
}
