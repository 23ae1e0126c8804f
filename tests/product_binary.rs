//! The binary attitude product (`[product] binary = true`): `product.bin` holds the CSV
//! product's rows bit for bit, the streamed run's file is the offline run's, it is less than
//! half the CSV's size, and a later run without it leaves no stale copy.

mod common;

use std::path::{Path, PathBuf};

use common::{launched, offline};
use padstream::formats::attitude_bin::read_attitude_bin;
use padstream::formats::csv::read_csv;
use padstream::formats::validation::InputOptions;
use padstream::offline::ProductRow;

/// `launch/default.toml` with the binary product switched on (`binary`) in `dir`.
fn launch_file(dir: &Path, binary: bool) -> PathBuf {
    let text = std::fs::read_to_string("launch/default.toml").unwrap();
    let scenario = std::fs::canonicalize("launch/scenarios/starless_800.toml").unwrap();
    let text = text.replace(
        "scenario = \"scenarios/starless_800.toml\"",
        &format!("scenario = {:?}", scenario.display().to_string()),
    );
    assert!(text.contains(&scenario.display().to_string()));
    let p = dir.join(format!("binary_{binary}.toml"));
    std::fs::write(&p, format!("{text}\n[product]\nbinary = {binary}\n")).unwrap();
    p
}

#[test]
fn the_binary_product_is_the_csv_product_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let on = launch_file(tmp.path(), true);
    let off_dir = tmp.path().join("offline");
    offline(&on, &off_dir);
    let csv = read_csv::<ProductRow>(
        &off_dir.join("product.csv"),
        InputOptions::default().max_record_bytes,
    )
    .unwrap()
    .records;
    let bin = read_attitude_bin(&off_dir.join("product.bin")).unwrap();
    assert!(csv.len() > 10_000, "{} rows", csv.len());
    assert_eq!(bin.rows.len(), csv.len());
    for (b, c) in bin.rows.iter().zip(&csv) {
        // The CSV writes shortest round-trip text: both are the same f64s.
        assert_eq!(b, c, "row at {} ns", c.estimate.time.ns());
    }
    assert!(bin.meta.iter().any(|(k, _)| k == "epoch"));
    let (bin_size, csv_size) = (
        std::fs::metadata(off_dir.join("product.bin"))
            .unwrap()
            .len(),
        std::fs::metadata(off_dir.join("product.csv"))
            .unwrap()
            .len(),
    );
    assert!(2 * bin_size < csv_size, "{bin_size} vs {csv_size} bytes");

    let streamed = tmp.path().join("streamed");
    launched(&on, &streamed, "max");
    assert_eq!(
        std::fs::read(streamed.join("product.bin")).unwrap(),
        std::fs::read(off_dir.join("product.bin")).unwrap(),
        "the streamed run's binary product is the offline run's"
    );

    // A run into the same directory without it removes the old one.
    offline(&launch_file(tmp.path(), false), &off_dir);
    assert!(
        !off_dir.join("product.bin").exists(),
        "a stale product.bin was left"
    );
}
