//! Noise-analysis speed: `cargo bench --bench noise`.
//!
//! On 10⁷ angle samples (white rate noise) over the octave grid (m = 1 … 2²¹, 22 τ):
//! `oadev_octave_1e7` the overlapping Allan deviation alone — the figure docs/noise.md sets
//! beside allantools' `oadev` (benches/allantools_oadev.py, same machine, same run);
//! `oadev_per_tau_1e7` the same through the one-τ entry point
//! (`overlapping_adev_from_angle`), which must cost no more; `mdev_octave_1e7` the modified
//! Allan deviation (exact sliding sums); `allan_table_1e7` the fit's combined
//! overlapping / non-overlapping / modified table. `welch_1e6` the Welch PSD of 10⁶ rate
//! samples with 2¹⁴-sample segments.

use criterion::{Criterion, criterion_group, criterion_main};
use padstream::noise::allan::{Series, TauGrid, allan, overlapping_adev_from_angle};
use padstream::noise::deviations::{Deviation, deviation};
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
    let octave = TauGrid::Octave.factors(0.1, (series.longest() - 1) / 2);
    let mut group = c.benchmark_group("noise");
    group.sample_size(10);
    group.bench_function("oadev_octave_1e7", |b| {
        b.iter(|| deviation(&series, Deviation::Oadev, &octave).len())
    });
    group.bench_function("oadev_per_tau_1e7", |b| {
        b.iter(|| {
            octave
                .iter()
                .filter_map(|&m| overlapping_adev_from_angle(&series.segments[0], 0.1, m))
                .count()
        })
    });
    let modified = TauGrid::Octave.factors(0.1, (series.longest() - 1) / 3);
    group.bench_function("mdev_octave_1e7", |b| {
        b.iter(|| deviation(&series, Deviation::Mdev, &modified).len())
    });
    group.bench_function("allan_table_1e7", |b| {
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
