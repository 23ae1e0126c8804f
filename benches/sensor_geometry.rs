//! Sensor-geometry speed: `cargo bench --bench sensor_geometry`.
//!
//! `quest_8_stars` and `q_method_8_stars` solve the first frame of the `star_vectors` scenario
//! (8 stars); `tracker_observe` is one frame of its tracker over the 12 000-star catalog;
//! `gyro_package_combine` is one least-squares combination of four skewed gyros;
//! `star_vectors_one_orbit` simulates that scenario's orbit (5800 QUEST frames, 58 000 gyro
//! samples) against `nominal_one_orbit`, the same orbit with attitude frames.

use criterion::{Criterion, criterion_group, criterion_main};
use padstream::scenario::Scenario;
use padstream::sensors::gyro_geometry::{AxesSample, Mounting};
use padstream::sensors::quest::{q_method, quest};
use padstream::sim::Simulation;
use padstream::time::MissionTime;
use padstream_messages::GyroStatus;
use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;

fn scenario(name: &str) -> Scenario {
    Scenario::from_file(format!("launch/scenarios/{name}.toml").as_ref()).expect("scenario")
}

fn bench(c: &mut Criterion) {
    let vectors = scenario("star_vectors");
    let config = vectors.sim_config().expect("valid");
    let model = config.star_vectors.clone().expect("a star-vector scenario");
    let truth = config.truth.attitude(0.0);
    let mut rng = ChaCha20Rng::seed_from_u64(1);
    let stars = model.tracker.observe(&model.catalog, &truth, &mut rng);
    assert_eq!(stars.len(), 8);
    c.bench_function("quest_8_stars", |b| b.iter(|| quest(&stars)));
    c.bench_function("q_method_8_stars", |b| b.iter(|| q_method(&stars)));
    c.bench_function("tracker_observe", |b| {
        b.iter(|| model.tracker.observe(&model.catalog, &truth, &mut rng))
    });
    let mounting = Mounting::skewed_four();
    let sample = AxesSample {
        time: MissionTime(0),
        seq: 0,
        interval_ns: 100_000_000,
        increments_rad: vec![1e-5, -2e-5, 3e-5, 4e-6],
        status: vec![GyroStatus::Valid; 4],
    };
    c.bench_function("gyro_package_combine", |b| {
        b.iter(|| mounting.body_sample(&sample))
    });
    let nominal = scenario("nominal").sim_config().expect("valid");
    let mut group = c.benchmark_group("one_orbit");
    group.sample_size(10);
    group.bench_function("star_vectors_one_orbit", |b| {
        b.iter(|| Simulation::new(config.clone()).collect_all().stars.len())
    });
    group.bench_function("nominal_one_orbit", |b| {
        b.iter(|| Simulation::new(nominal.clone()).collect_all().stars.len())
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
