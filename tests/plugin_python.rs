//! The Python plug-in (services/py-filter, issue 17 item 3): a 6-state MEKF on iceoryx2's own
//! Python binding, run beside padstream's EKF6 on one stream. It needs the venv
//! `target/py-venv` that `services/py-filter/setup` makes (the README's test command runs it);
//! without it the test fails saying so, it does not skip.

mod common;

use std::path::Path;

use common::{data_lines, launched, summary};

/// One arcsecond, rad.
const ARCSEC: f64 = std::f64::consts::PI / (180.0 * 3600.0);

/// The attitude columns `q_x … q_w` of every data row.
fn quaternions(path: &Path) -> Vec<[f64; 4]> {
    data_lines(path)
        .iter()
        .skip(1)
        .map(|l| {
            let f: Vec<f64> = l
                .split(',')
                .skip(1)
                .take(4)
                .map(|v| v.parse().unwrap())
                .collect();
            [f[0], f[1], f[2], f[3]]
        })
        .collect()
}

/// The angle between two attitudes, rad: 2 asin |vec(p⁻¹ ⊗ q)|.
fn angle(p: &[f64; 4], q: &[f64; 4]) -> f64 {
    let [px, py, pz, pw] = *p;
    let [qx, qy, qz, qw] = *q;
    // Vector part of conj(p) ⊗ q (scalar last, Hamilton product).
    let v = [
        pw * qx - px * qw - py * qz + pz * qy,
        pw * qy - py * qw - pz * qx + px * qz,
        pw * qz - pz * qw - px * qy + py * qx,
    ];
    2.0 * (v.iter().map(|c| c * c).sum::<f64>().sqrt())
        .min(1.0)
        .asin()
}

#[test]
fn the_python_filter_equals_the_rust_ekf6() {
    let python = std::path::absolute("target/py-venv/bin/python").unwrap();
    assert!(
        python.is_file(),
        "{} is missing: run services/py-filter/setup (the README's test command does)",
        python.display()
    );
    let tmp = tempfile::tempdir().unwrap();
    let abs = |p: &str| std::path::absolute(p).unwrap().display().to_string();
    // launch/plugin_python.toml with padstream's EKF6 beside the Python filter, which stays
    // the primary one.
    let text = std::fs::read_to_string("launch/plugin_python.toml")
        .unwrap()
        .replace("\"scenarios/", &format!("\"{}/", abs("launch/scenarios")))
        .replace("\"../target/", &format!("\"{}/", abs("target")))
        .replace("\"../services/", &format!("\"{}/", abs("services")))
        .replacen(
            "[[node]]",
            "[product]\nprimary = \"py-filter\"\n\n[[node]]\nname = \"ekf6\"\nkind = \"ekf\"\n\n[[node]]",
            1,
        );
    let launch = tmp.path().join("python.toml");
    std::fs::write(&launch, text).unwrap();
    let run = tmp.path().join("run");
    launched(&launch, &run, "max");
    let s = summary(&run);
    let n = s["gyro_samples"].as_u64().unwrap() as usize;
    let py = quaternions(&run.join("quicklook.csv"));
    let rust = quaternions(&run.join("quicklook-ekf6.csv"));
    assert_eq!((py.len(), rust.len()), (n, n));
    // The same algorithm, operation by operation: what differs is round-off (measured at most
    // 4.4e-10 arcsec per axis). 1e-6 arcsec is far below any difference of algorithm or
    // tuning (those show as tenths of an arcsecond) and far above round-off.
    let worst = py
        .iter()
        .zip(&rust)
        .map(|(p, q)| angle(p, q))
        .fold(0.0_f64, f64::max);
    assert!(
        worst < 1e-6 * ARCSEC,
        "worst difference {} arcsec",
        worst / ARCSEC
    );
    // The bar: pointing within 0.05 arcsec of the Rust EKF6.
    let f = &s["filters"];
    let pointing = |name: &str| {
        f[name]["metrics"]["whole"]["pointing_arcsec"]
            .as_f64()
            .unwrap()
    };
    assert!(
        (pointing("py-filter") - pointing("ekf6")).abs() < 0.05,
        "{f}"
    );
    let mine = &f["py-filter"];
    assert_eq!(mine["kind"], "external");
    assert_eq!(mine["accepted"], n, "{mine}");
    assert_eq!(mine["rejected"], serde_json::json!({}), "{mine}");
    assert!(
        mine["lost"].as_object().unwrap().values().all(|v| v == 0),
        "{mine}"
    );
}
