//! Simulator throughput: `cargo bench --bench simulate`.
//!
//! `epochs_one_hour` times the simulation alone (36 000 gyro samples with truth and star
//! frames); `one_day_to_csv` times what `padstream simulate` does for the one-day scenario
//! (864 000 samples, four CSV files).

use criterion::{Criterion, criterion_group, criterion_main};
use padstream::formats::telemetry_dir::write_simulation;
use padstream::scenario::Scenario;
use padstream::sim::Simulation;

fn one_day() -> Scenario {
    Scenario::from_file("launch/scenarios/one_day.toml".as_ref()).expect("one_day scenario")
}

fn bench(c: &mut Criterion) {
    let mut hour = one_day();
    hour.duration = 3600.0;
    let config = hour.sim_config().expect("valid");
    c.bench_function("epochs_one_hour", |b| {
        b.iter(|| Simulation::new(config.clone()).fold(0u64, |n, e| n + e.gyro.seq % 2))
    });

    let day = one_day();
    let dir = tempfile::tempdir().expect("temp dir");
    let mut group = c.benchmark_group("simulate");
    group.sample_size(10);
    group.bench_function("one_day_to_csv", |b| {
        b.iter(|| write_simulation(&day, dir.path(), &mut |_, _| {}).expect("written"))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
