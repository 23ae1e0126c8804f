//! Writing the attitude product: `cargo bench --bench product_files`.
//!
//! 86 400 product rows (a tenth of a simulated day at 10 Hz) of realistic magnitudes written
//! to memory as `padstream-attitude/1` CSV and as `padstream-attitude-bin/1` records: the cost
//! of the text beside the binary form, without the disk.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use padstream::attitude::from_wire;
use padstream::estimators::{CalibrationEstimate, Estimate};
use padstream::formats::attitude_bin::AttitudeBinWriter;
use padstream::formats::csv::{CsvWriter, FileMeta};
use padstream::offline::{Method, ProductRow, Source};
use padstream::time::MissionTime;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

fn rows(n: usize) -> Vec<ProductRow> {
    let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(2);
    let mut z = || -> f64 { StandardNormal.sample(&mut rng) };
    (0..n)
        .map(|k| {
            let a = 1e-3 * k as f64;
            let q = [0.1 * a.sin(), 0.2 * a.cos(), 0.3, 0.0];
            let norm = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
            let w = (1.0 - norm * norm).sqrt();
            ProductRow {
                estimate: Estimate {
                    time: MissionTime(k as i64 * 100_000_000),
                    attitude: from_wire([q[0], q[1], q[2], w], 1e-9).expect("unit"),
                    attitude_sigma: Vector3::new(1e-6 * z().abs(), 1e-6 * z().abs(), 2e-6),
                    calibration: CalibrationEstimate {
                        bias: Vector3::new(1e-7 * z(), 1e-7 * z(), 1e-7 * z()),
                        scale_factor: Vector3::new(1e-4 * z(), 1e-4 * z(), 1e-4 * z()),
                        misalignment: [1e-5 * z(), 1e-5 * z(), 1e-5 * z(), 0.0, 0.0, 1e-5],
                    },
                    calibration_sigma: [0.0; 12],
                    flags: 0,
                },
                source: if k % 7 == 0 {
                    Source::Splice(Method::Rts15)
                } else {
                    Source::Smoothed
                },
            }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let rows = rows(86_400);
    let meta = FileMeta {
        epoch: "2003-10-01T00:00:00".into(),
        time_system: "TAI".into(),
        source: "bench".into(),
        extra: Vec::new(),
    };
    let mut group = c.benchmark_group("product_files");
    group.sample_size(20);
    group.bench_function("csv_86400_rows", |b| {
        b.iter(|| {
            let mut w =
                CsvWriter::new::<ProductRow>(Vec::with_capacity(40 << 20), &meta).expect("memory");
            for r in &rows {
                w.write(r).expect("memory");
            }
            w.finish().expect("memory").len()
        })
    });
    group.bench_function("binary_86400_rows", |b| {
        b.iter(|| {
            let mut w =
                AttitudeBinWriter::new(Vec::with_capacity(16 << 20), &meta).expect("memory");
            for r in &rows {
                w.write(r).expect("memory");
            }
            w.finish().expect("memory").len()
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
