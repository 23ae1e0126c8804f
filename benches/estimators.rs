//! Estimator speed: `cargo bench --bench estimators`.
//!
//! `ekf15_propagate` and `ekf15_update` time one 15-state step (a 0.1 s propagation; a star
//! update); `ekf15_one_day` runs the 15-state EKF over the merged events of the one-day
//! scenario (864 000 gyro samples, ~86 000 star frames); `ekf6_one_day` the same for 6 states;
//! `rts15_one_orbit` and `batch15_one_orbit` the smoother and the batch over its first orbit;
//! `adaptive_one_day` the adaptive filter over the same day (quiet pointing: 6 states after its
//! first 600 s). `rtw_scan/ekf15` and `rtw_scan/adaptive` run both over the RTW-like scan
//! (`rtw_scan_hrg`: 7000 s, the scan 5800 s of it; the adaptive filter runs 15 states for
//! 6067 s).

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use padstream::estimators::adaptive::{AdaptiveConfig, AdaptiveStream};
use padstream::estimators::batch::{BatchSettings, batch};
use padstream::estimators::ekf::{Ekf, run_ekf};
use padstream::estimators::events::merge;
use padstream::estimators::smoother::smooth;
use padstream::estimators::{C6, C15, FilterTuning};
use padstream::scenario::Scenario;
use padstream::sim::Simulation;
use padstream::telemetry::StarMeasurement;
use padstream::time::MissionTime;
use padstream::units::ARCSEC;

fn bench(c: &mut Criterion) {
    let tuning = FilterTuning::default();
    let star = StarMeasurement {
        attitude: padstream::attitude::rotq(&Vector3::new(0.1, 0.2, 0.3)),
        sigma_rad: Vector3::new(1.32, 1.32, 19.0) * ARCSEC,
        stars: 0,
    };
    let rate = Vector3::new(0.02, -0.01, 223.45) * ARCSEC;
    let mut ekf = Ekf::<C15>::new(MissionTime(0), &star, tuning);
    c.bench_function("ekf15_propagate", |b| {
        b.iter(|| ekf.propagate(std::hint::black_box(&rate), 0.1, MissionTime(0)))
    });
    let mut ekf = Ekf::<C15>::new(MissionTime(0), &star, tuning);
    c.bench_function("ekf15_update", |b| {
        b.iter(|| {
            ekf.update(std::hint::black_box(&star))
                .map(|i| i.residual.x)
        })
    });

    let day = Scenario::from_file("launch/scenarios/one_day.toml".as_ref()).expect("one_day");
    let data = Simulation::new(day.sim_config().expect("valid")).collect_all();
    let (events, _) = merge(&data.gyro, &data.stars).expect("ordered");
    let mut group = c.benchmark_group("one_day");
    group.sample_size(10);
    group.bench_function("ekf15_one_day", |b| {
        b.iter(|| run_ekf::<C15>(&events, tuning).map(|r| r.estimates.len()))
    });
    group.bench_function("ekf6_one_day", |b| {
        b.iter(|| run_ekf::<C6>(&events, tuning).map(|r| r.estimates.len()))
    });
    group.bench_function("merge_one_day", |b| {
        b.iter(|| merge(&data.gyro, &data.stars).map(|(e, _)| e.len()))
    });
    // One orbit (5800 s) of the same data for the smoother and the batch.
    let orbit = &events[..events
        .iter()
        .position(|e| matches!(e, padstream::estimators::events::Event::Record { time, .. } if time.ns() >= 5_800_000_000_000))
        .unwrap_or(events.len())];
    group.bench_function("rts15_one_orbit", |b| {
        b.iter(|| smooth::<C15, 15>(orbit, tuning).map(|r| r.estimates.len()))
    });
    group.bench_function("batch15_one_orbit", |b| {
        b.iter(|| {
            batch::<C15, 15>(orbit, &tuning, &BatchSettings::default()).map(|r| r.estimates.len())
        })
    });
    group.bench_function("adaptive_one_day", |b| {
        b.iter(|| {
            let mut f = AdaptiveStream::new(tuning, AdaptiveConfig::default());
            let mut out = Vec::with_capacity(data.gyro.len());
            f.process(&events, &mut out).map(|()| out.len())
        })
    });
    group.finish();

    let rtw = Scenario::from_file("launch/scenarios/rtw_scan_hrg.toml".as_ref()).expect("rtw");
    let data = Simulation::new(rtw.sim_config().expect("valid")).collect_all();
    let (events, _) = merge(&data.gyro, &data.stars).expect("ordered");
    let tuning = FilterTuning {
        noise: rtw.gyro.noise,
        ..FilterTuning::default()
    };
    let mut group = c.benchmark_group("rtw_scan");
    group.sample_size(10);
    group.bench_function("ekf15", |b| {
        b.iter(|| run_ekf::<C15>(&events, tuning).map(|r| r.estimates.len()))
    });
    group.bench_function("adaptive", |b| {
        b.iter(|| {
            let mut f = AdaptiveStream::new(tuning, AdaptiveConfig::default());
            let mut out = Vec::with_capacity(data.gyro.len());
            f.process(&events, &mut out).map(|()| out.len())
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
