//! The CI's throughput check: `cargo bench --profile ci --bench regression`.
//!
//! Machine speed varies from run to run and machine to machine, so no figure is compared as
//! seconds: each workload is timed beside a reference workload of plain arithmetic in the same
//! process (medians of repeated runs, alternated), and their ratio is compared with the ratio
//! `benches/regression_baseline.toml` documents. A ratio more than twice its documented value
//! fails the check (exit 1), naming the workload; `--write-baseline` records the current
//! ratios instead.

use std::hint::black_box;
use std::time::Instant;

use nalgebra::Vector3;
use padstream::attitude::from_wire;
use padstream::estimators::model::{Covariance, Transition};
use padstream::estimators::rts_kernel::rts_step_blocks;
use padstream::estimators::{CalibrationEstimate, Estimate};
use padstream::formats::attitude_bin::AttitudeBinWriter;
use padstream::formats::csv::{CsvWriter, FileMeta};
use padstream::noise::allan::{Series, TauGrid};
use padstream::noise::deviations::{Deviation, deviation};
use padstream::offline::{ProductRow, Source};
use padstream::time::MissionTime;

/// A timed closure; its result is kept from the optimiser.
type Workload<'a> = Box<dyn FnMut() -> f64 + 'a>;

const BASELINE: &str = "benches/regression_baseline.toml";
/// A workload may be this many times slower, against the reference, than documented.
const TOLERANCE: f64 = 2.0;

/// The reference: a fixed amount of scalar floating-point work and memory traffic.
fn reference() -> f64 {
    let v: Vec<f64> = (0..2_000_000).map(|k| (k as f64 * 0.37).sin()).collect();
    let mut acc = 0.0;
    for _ in 0..4 {
        for w in v.windows(3) {
            acc += (w[2] - 2.0 * w[1] + w[0]).abs().sqrt();
        }
    }
    acc
}

fn rows(n: usize) -> Vec<ProductRow> {
    (0..n)
        .map(|k| {
            let a = 1e-3 * k as f64;
            let (x, y, z) = (0.1 * a.sin(), 0.2 * a.cos(), 0.3);
            let w = (1.0 - x * x - y * y - z * z).sqrt();
            ProductRow {
                estimate: Estimate {
                    time: MissionTime(k as i64 * 100_000_000),
                    attitude: from_wire([x, y, z, w], 1e-9).expect("unit"),
                    attitude_sigma: Vector3::new(1.1e-6 + 1e-9 * a, 1.3e-6, 2e-6),
                    calibration: CalibrationEstimate {
                        bias: Vector3::new(1e-7 * a.cos(), -2.3e-7, 3.1e-7 * a),
                        scale_factor: Vector3::new(1.7e-4, -3.1e-5 * a, 9.9e-5),
                        misalignment: [1e-5 * a, 2.2e-5, -3.3e-5, 4.4e-6, 5.5e-5, 6.6e-5],
                    },
                    calibration_sigma: [0.0; 12],
                    flags: 0,
                },
                source: Source::Smoothed,
            }
        })
        .collect()
}

/// One 15-state backward step's inputs, fixed: a well-conditioned SPD filtered covariance, a
/// slow rotation, its prediction with process noise.
fn rts_inputs() -> (
    Covariance<12>,
    Covariance<12>,
    Transition<12>,
    nalgebra::SVector<f64, 15>,
    nalgebra::SMatrix<f64, 15, 15>,
) {
    use nalgebra::{Matrix3, SMatrix, SVector};
    let m = SMatrix::<f64, 15, 15>::from_fn(|i, j| ((i * 7 + j * 3) % 11) as f64 * 1e-2);
    let p = (m * m.transpose() + SMatrix::identity()) * 1e-10;
    let t = Transition::<12> {
        phi11: Matrix3::new(1.0, -1e-4, 2e-5, 1e-4, 1.0, -3e-5, -2e-5, 3e-5, 1.0),
        phi12: SMatrix::<f64, 3, 12>::from_fn(|i, j| -0.1 * ((i + j) % 3) as f64),
    };
    let mut phi = SMatrix::<f64, 15, 15>::identity();
    phi.fixed_view_mut::<3, 3>(0, 0).copy_from(&t.phi11);
    phi.fixed_view_mut::<3, 12>(0, 3).copy_from(&t.phi12);
    let predicted = phi * p * phi.transpose() + SMatrix::identity() * 1e-13;
    (
        Covariance::from_dense(&p),
        Covariance::from_dense(&predicted),
        t,
        SVector::from_fn(|i, _| 1e-7 * i as f64),
        p * 0.9,
    )
}

fn meta() -> FileMeta {
    FileMeta {
        epoch: "2003-10-01T00:00:00".into(),
        time_system: "TAI".into(),
        source: "regression".into(),
        extra: Vec::new(),
    }
}

fn median_s(f: &mut dyn FnMut() -> f64, runs: usize) -> f64 {
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let start = Instant::now();
            black_box(f());
            start.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[runs / 2]
}

fn main() {
    let write_baseline = std::env::args().any(|a| a == "--write-baseline");
    let product = rows(50_000);
    // Under one parallel chunk (2¹⁸ terms): single-threaded like the reference, so a busy
    // second core cannot halve the ratio.
    let rate: Vec<f64> = (0..200_000u64)
        .map(|k| ((k * 7919) % 1013) as f64 - 506.0)
        .collect();
    let series = Series::from_rate(0.1, &rate);
    let octave = TauGrid::Octave.factors(0.1, (series.longest() - 1) / 2);
    let (filtered, predicted, transition, delta, smoothed) = rts_inputs();
    let mut workloads: Vec<(&str, Workload)> = vec![
        (
            "product_csv_50000_rows",
            Box::new(|| {
                let mut w = CsvWriter::new::<ProductRow>(Vec::new(), &meta()).expect("memory");
                for r in &product {
                    w.write(r).expect("memory");
                }
                w.finish().expect("memory").len() as f64
            }),
        ),
        (
            "product_bin_50000_rows",
            Box::new(|| {
                let mut w = AttitudeBinWriter::new(Vec::new(), &meta()).expect("memory");
                for r in &product {
                    w.write(r).expect("memory");
                }
                w.finish().expect("memory").len() as f64
            }),
        ),
        (
            "oadev_octave_2e5_x10",
            Box::new(|| {
                // Ten passes: a workload of the reference's order, well above timer noise.
                (0..10)
                    .map(|_| deviation(&series, Deviation::Oadev, &octave).len() as f64)
                    .sum()
            }),
        ),
        (
            // The definitive smoother's step, most of a one-day run's CPU.
            "rts_block_step_15_x10000",
            Box::new(|| {
                (0..10_000)
                    .map(|_| {
                        let (c, p) = rts_step_blocks::<12, 15>(
                            black_box(&filtered),
                            black_box(&predicted),
                            black_box(&transition),
                            black_box(&delta),
                            black_box(&smoothed),
                        )
                        .expect("positive definite");
                        c[0] + p[(14, 14)]
                    })
                    .sum()
            }),
        ),
    ];
    let baseline: toml::Table = if write_baseline {
        toml::Table::new()
    } else {
        let text = std::fs::read_to_string(BASELINE)
            .unwrap_or_else(|e| panic!("{BASELINE}: {e} (make it with --write-baseline)"));
        text.parse().unwrap_or_else(|e| panic!("{BASELINE}: {e}"))
    };
    let mut out = String::from(
        "# Workload time / reference time, medians (benches/regression.rs); CI fails at more\n\
         # than twice these. Written by `cargo bench --profile ci --bench regression -- \
         --write-baseline`.\n",
    );
    let mut failed = Vec::new();
    for (name, f) in &mut workloads {
        // Alternate reference and workload so both see the same machine.
        let mut r = Vec::new();
        let mut w = Vec::new();
        for _ in 0..5 {
            r.push(median_s(&mut reference, 1));
            w.push(median_s(f.as_mut(), 1));
        }
        r.sort_by(f64::total_cmp);
        w.sort_by(f64::total_cmp);
        let ratio = w[2] / r[2];
        let _ = std::fmt::Write::write_fmt(&mut out, format_args!("{name} = {ratio:.4}\n"));
        match baseline.get(*name).and_then(toml::Value::as_float) {
            Some(documented) => {
                let verdict = if ratio > TOLERANCE * documented {
                    failed.push(format!(
                        "{name}: {ratio:.3} against {documented:.3} documented"
                    ));
                    "WORSE THAN 2×"
                } else {
                    "ok"
                };
                println!(
                    "{name}: {:.2} ms, reference {:.2} ms, ratio {ratio:.3} (documented \
                     {documented:.3}) {verdict}",
                    1e3 * w[2],
                    1e3 * r[2]
                );
            }
            None if write_baseline => println!("{name}: ratio {ratio:.3}"),
            None => failed.push(format!("{name}: no documented ratio in {BASELINE}")),
        }
    }
    if write_baseline {
        std::fs::write(BASELINE, out).unwrap_or_else(|e| panic!("{BASELINE}: {e}"));
        println!("wrote {BASELINE}");
        return;
    }
    if !failed.is_empty() {
        eprintln!("throughput regressed: {}", failed.join("; "));
        std::process::exit(1);
    }
}
