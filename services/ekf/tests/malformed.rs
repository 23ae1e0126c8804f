//! The ekf node as a real process, fed by this test over the bus with malformed messages (NaN
//! rate, time going backwards, non-unit quaternion, a watermark going back) mixed into clean
//! streams: it rejects and counts each one, keeps running, and its estimates of the
//! rest equal the offline filter's on the clean data, bit for bit.

use std::process::{Command, Stdio};
use std::time::Duration;

use padstream::estimators::{C15, FilterTuning};
use padstream::nodes::filter_node::FilterNode;
use padstream::nodes::message_conversions::{estimate_to_wire, gyro_to_wire, star_to_wire};
use padstream::scenario::Scenario;
use padstream::sim::Simulation;
use padstream_bus::Bus;
use padstream_messages::topics::{FilterName, RunPrefix, Stream, Topic, qos, run_shm_objects};
use padstream_messages::wire;

const PEER_TIMEOUT: Duration = Duration::from_secs(30);

#[test]
fn malformed_messages_are_rejected_counted_and_the_rest_is_processed() {
    let mut s = Scenario::builtin_default();
    s.duration = 300.0;
    let d = Simulation::new(s.sim_config().unwrap()).collect_all();
    let gyro: Vec<_> = d.gyro.iter().map(gyro_to_wire).collect();
    let stars: Vec<_> = d.stars.iter().map(star_to_wire).collect();

    // The reference: the node logic fed the clean streams.
    let mut reference = FilterNode::<C15>::new(FilterTuning::default());
    stars.iter().for_each(|m| reference.on_star(m));
    reference.on_star_end();
    gyro.iter().for_each(|m| reference.on_gyro(m));
    let mut with_rates = Vec::new();
    reference.poll_with_rates(&mut with_rates).unwrap();
    let expected: Vec<wire::AttitudeEstimate> = with_rates
        .iter()
        .enumerate()
        .map(|(k, (e, rate))| estimate_to_wire(e, k as u64, wire::filter_id::EKF15, rate))
        .collect();

    // The bad ones, one of each kind, inserted after a clean message.
    let mut nan_rate = gyro[100];
    nan_rate.angle_increment_rad[2] = f64::NAN;
    let backwards = gyro[150];
    let mut non_unit = stars[41];
    non_unit.quaternion[0] += 0.01;
    let mut gyro_sent = gyro.clone();
    gyro_sent.insert(201, backwards);
    gyro_sent.insert(101, nan_rate);
    let mut stars_sent = stars.clone();
    stars_sent.insert(41, non_unit);

    let prefix = RunPrefix::new(&format!("tmal{}", std::process::id())).unwrap();
    let sink_prefix = prefix.clone();
    let n = expected.len();
    // The consumer side runs in its own thread (its ports belong to it) so that the node's
    // publisher never blocks on this test.
    type Rows = Vec<wire::AttitudeEstimate>;
    let sink = std::thread::spawn(move || -> Result<(Rows, Rows), String> {
        let bus = Bus::join(&sink_prefix, "sink").map_err(|e| e.to_string())?;
        let e = |e: padstream_bus::BusError| e.to_string();
        let mut streams = Vec::new();
        for (topic, stream) in [
            (
                Topic::Filter(FilterName::EKF),
                Stream::Filter(FilterName::EKF),
            ),
            (Topic::AttitudeSmoothed, Stream::AttitudeSmoothed),
        ] {
            let rx = bus
                .receiver::<wire::AttitudeEstimate>(topic, qos::ATTITUDE_BUFFER)
                .map_err(e)?;
            let end = bus
                .receiver::<wire::EndOfStream>(Topic::End(stream), qos::EVENT_BUFFER)
                .map_err(e)?;
            rx.wait_for_publishers(1, PEER_TIMEOUT).map_err(e)?;
            end.wait_for_publishers(1, PEER_TIMEOUT).map_err(e)?;
            streams.push((rx, end, Vec::new(), false));
        }
        loop {
            for (rx, end, got, ended) in &mut streams {
                // The end marker first: what was sent before it is queued already.
                let ending = end.try_receive().map_err(e)?.is_some();
                while let Some(m) = rx.try_receive().map_err(e)? {
                    got.push(m);
                }
                *ended |= ending || got.len() > n;
            }
            if streams.iter().all(|s| s.3) {
                let mut it = streams.into_iter().map(|s| s.2);
                return Ok((it.next().unwrap_or_default(), it.next().unwrap_or_default()));
            }
            std::thread::sleep(Duration::from_micros(100));
        }
    });

    let node = Command::new(env!("CARGO_BIN_EXE_padstream-ekf"))
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
        .args([
            "--launch",
            "launch/default.toml",
            "--prefix",
            prefix.as_str(),
        ])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();

    let bus = Bus::join(&prefix, "feeder").unwrap();
    let gyro_tx = bus
        .sender::<wire::GyroSample>(Topic::Gyro, qos::GYRO_BUFFER)
        .unwrap();
    let star_tx = bus
        .sender::<wire::StarFrame>(Topic::Star, qos::STAR_BUFFER)
        .unwrap();
    let gyro_end = bus
        .sender::<wire::EndOfStream>(Topic::End(Stream::Gyro), qos::EVENT_BUFFER)
        .unwrap();
    let star_end = bus
        .sender::<wire::EndOfStream>(Topic::End(Stream::Star), qos::EVENT_BUFFER)
        .unwrap();
    let star_mark = bus
        .sender::<wire::Watermark>(Topic::Watermark(Stream::Star), qos::EVENT_BUFFER)
        .unwrap();
    for tx in [&gyro_end, &star_end] {
        tx.wait_for_subscribers(1, PEER_TIMEOUT).unwrap();
    }
    star_mark.wait_for_subscribers(1, PEER_TIMEOUT).unwrap();
    gyro_tx.wait_for_subscribers(1, PEER_TIMEOUT).unwrap();
    star_tx.wait_for_subscribers(1, PEER_TIMEOUT).unwrap();
    // Interleaved as replays would send them: stars up to each gyro epoch first, and a
    // watermark at every tenth epoch; one watermark goes back in time.
    let mut si = 0;
    let mut marks = 0u64;
    for (k, g) in gyro_sent.iter().enumerate() {
        while si < stars_sent.len() && stars_sent[si].time_ns <= g.time_ns {
            assert_eq!(star_tx.send(stars_sent[si]).unwrap(), 1);
            si += 1;
        }
        if k % 10 == 5 {
            let time_ns = if k == 505 { 0 } else { g.time_ns };
            star_mark
                .send(wire::Watermark {
                    time_ns,
                    seq: marks,
                })
                .unwrap();
            marks += 1;
        }
        assert_eq!(gyro_tx.send(*g).unwrap(), 1);
    }
    for f in &stars_sent[si..] {
        star_tx.send(*f).unwrap();
    }
    let eos = |messages: usize| wire::EndOfStream {
        messages: messages as u64,
        last_seq: 0,
        last_time_ns: 0,
    };
    star_end.send(eos(stars_sent.len())).unwrap();
    gyro_end.send(eos(gyro_sent.len())).unwrap();

    let (got, smoothed) = sink.join().unwrap().unwrap();
    let out = node.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "ekf failed: {stderr}");
    let counters: serde_json::Value = stdout
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        // Health lines come and go; the counters line is the one with a top-level `node`.
        .find(|v| v.get("node").is_some())
        .unwrap_or_else(|| panic!("no counters line in {stdout:?}"));
    assert_eq!(counters["rejected"], 4, "{counters}");
    assert_eq!(
        counters["received"],
        gyro_sent.len() as u64 + stars_sent.len() as u64 + marks,
        "{counters}"
    );
    assert_eq!(counters["dropped"], 0, "{counters}");
    assert_eq!(counters["published"], n as u64, "{counters}");
    // Each rejection is logged with its reason.
    for reason in [
        "not finite",
        "not after the previous",
        "norm",
        "before the previous one",
    ] {
        assert!(
            stderr.contains(reason),
            "no `{reason}` in the log: {stderr}"
        );
    }
    assert_eq!(got.len(), n);
    // Bit for bit: the wire messages are compared field by field, NaN-free by validation.
    if let Some(k) = (0..n).find(|&k| got[k] != expected[k]) {
        panic!(
            "estimate {k} differs from the clean offline run:\n{:?}\n{:?}",
            got[k], expected[k]
        );
    }
    // The smoother's rows: one per epoch of the filter's, published after them.
    let epochs = |v: &[wire::AttitudeEstimate]| v.iter().map(|m| m.time_ns).collect::<Vec<_>>();
    assert_eq!(epochs(&smoothed), epochs(&expected));
    assert!(
        smoothed
            .iter()
            .all(|m| m.filter_id == wire::filter_id::RTS15)
    );
    drop((gyro_tx, star_tx, gyro_end, star_end, star_mark, bus));
    padstream_messages::topics::remove_run_resources(&prefix);
    assert_eq!(run_shm_objects(&prefix), 0);
}
