//! Noise-analysis speed: `cargo bench --bench noise`.
//!
//! `adev_octave_1e7` computes the overlapping (and non-overlapping and modified) Allan
//! deviations of 10⁷ angle samples on an octave grid (m = 1 … 2²¹); `welch_1e6` the Welch PSD
//! of 10⁶ rate samples with 2¹⁴-sample segments.

use criterion::{Criterion, criterion_group, criterion_main};
use padstream::noise::allan::{Series, TauGrid, allan};
use padstream::noise::psd::welch;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

fn bench(c: &mut Criterion) {
    let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(1);
    let rate: Vec<f64> = (0..10_000_000)
        .map(|_| {
            let z: f64 = StandardNormal.sample(&mut rng);
            2.4e-7 / 0.1f64.sqrt() * z
        })
        .collect();
    let series = Series::from_rate(0.1, &rate);
    let mut group = c.benchmark_group("noise");
    group.sample_size(10);
    group.bench_function("adev_octave_1e7", |b| {
        b.iter(|| allan(&series, &TauGrid::Octave).len())
    });
    let short = vec![rate[..1_000_000].to_vec()];
    group.bench_function("welch_1e6", |b| {
        b.iter(|| welch(&short, 0.1, 1 << 14).segments)
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
