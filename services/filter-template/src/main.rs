//! `padstream-filter-template`: the smallest plug-in filter that keeps the bus contract
//! (messages/README.md, "What a plug-in filter must do"). Copy this crate to start your own:
//! the plumbing below is the contract, numbered as there; the filter inside is a placeholder
//! (gyro propagation, reset to every star attitude) — yours goes in [`Filter`].
//!
//! Run it from a launch file in place of the `ekf` node (launch/plugin_template.toml):
//! `kind = "external"`, `role = "filter"`, `command = ["padstream-filter-template"]` (a bare
//! name is looked up beside padstream's own binaries, then on the PATH).

use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use nalgebra::Vector3;
use padstream::attitude::{Quat, propagate, to_wire};
use padstream::estimators::events::{Event, StreamMerger};
use padstream::nodes::message_conversions::{gyro_from_wire, star_from_wire};
use padstream::telemetry::StarMeasurement;
use padstream::time::MissionTime;
use padstream_bus::args::NodeArgs;
use padstream_bus::cadence::Cadence;
use padstream_bus::latency_log::wall_ns;
use padstream_bus::sensors::SensorInputs;
use padstream_bus::{NodeCounters, WaitSet};
use padstream_messages::topics::{FilterName, Stream, Topic, qos};
use padstream_messages::wire::{self, filter_id};

#[derive(Parser)]
struct Cli {
    /// What the launcher gives every node: launch file, bus prefix, name, consumers, the
    /// run's resolved tuning (`--tuning FILE`: JSON, SI units), …
    #[command(flatten)]
    node: NodeArgs,
}

/// YOUR FILTER GOES HERE. The placeholder takes each valid star attitude as it is and
/// propagates it with the measured rate in between; its 1-sigma grows from the star's by the
/// gyro's angle random walk. Replace the three methods (and the state) with your estimator.
struct Filter {
    attitude: Option<Quat>,
    /// 1-sigma about body x, y, z, rad.
    sigma: Vector3<f64>,
    /// Angle random walk, rad/√s.
    arw: f64,
    /// The measured rate of the latest sample, rad/s (reported with the estimate).
    rate: Vector3<f64>,
}

impl Filter {
    /// A valid star measurement, at the filter's current time.
    fn update(&mut self, m: &StarMeasurement) {
        self.attitude = Some(m.attitude);
        self.sigma = m.sigma_rad;
    }

    /// Propagation over `dt` s with the measured (uncorrected) body rate `rate`, rad/s.
    fn propagate(&mut self, rate: &Vector3<f64>, dt: f64) {
        if let Some(q) = &mut self.attitude {
            *q = propagate(q, &(rate * dt));
        }
        self.sigma = self
            .sigma
            .map(|s| (s * s + self.arw * self.arw * dt).sqrt());
        self.rate = *rate;
    }

    /// The estimate at gyro epoch `time`, once the filter has an attitude.
    fn estimate(&self, time: MissionTime, seq: u64) -> Option<wire::AttitudeEstimate> {
        Some(wire::AttitudeEstimate {
            time_ns: time.ns(),
            seq,
            quaternion: to_wire(&self.attitude?),
            rate_rad_s: self.rate.into(),
            sigma_rad: self.sigma.into(),
            filter_id: filter_id::EXTERNAL,
            ..Default::default()
        })
    }
}

/// The angle random walk of the run's tuning, rad/√s (0 without one).
fn angle_random_walk(tuning: Option<&PathBuf>) -> anyhow::Result<f64> {
    let Some(path) = tuning else { return Ok(0.0) };
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path)?)?;
    Ok(v["noise"]["angle_random_walk"].as_f64().unwrap_or(0.0))
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let name = cli.node.name_or("filter-template").to_string();
    // Logging to stderr, health lines on stdout and `<prefix>/health` every 250 ms (item 7).
    let (launch, bus) = cli.node.start(&name).map_err(anyhow::Error::msg)?;
    let me = FilterName::new(&name)?;
    // 1. Subscribe; announce readiness once connected (the replays wait for it).
    let inputs = SensorInputs::open(&bus)?;
    let out = bus.sender(Topic::Filter(me), qos::ATTITUDE_BUFFER)?;
    let out_end = bus.sender(Topic::End(Stream::Filter(me)), qos::EVENT_BUFFER)?;
    let timeout = cli.node.timeout();
    inputs.wait_for_publishers(timeout)?;
    out.wait_for_subscribers(cli.node.consumers, timeout)?;
    out_end.wait_for_subscribers(cli.node.consumers, timeout)?;
    let mut filter = Filter {
        attitude: None,
        sigma: Vector3::zeros(),
        arw: angle_random_walk(cli.node.tuning.as_ref())?,
        rate: Vector3::zeros(),
    };
    // 3. The merge by mission time: a gyro sample's events are released once the star
    // watermark says no frame stamped inside it can still come.
    let mut merger = StreamMerger::new();
    let mut counters = NodeCounters::default();
    let (mut last_gyro, mut last_star, mut last_mark) = (None, None, None);
    let (mut gyro_done, mut star_done) = (false, false);
    let (mut events, mut marks, mut seq) = (Vec::new(), Vec::new(), 0u64);
    let health = bus.health();
    let ws = WaitSet::new()?;
    let _wakeups = inputs.attach(&ws)?;
    // Optional, for the quicklook's latency in a paced run: the gyro samples' schedule, so
    // that the wait below polls from just before each is due (services/README.md).
    let speed = padstream_bus::args::speed(cli.node.speed.as_deref(), launch.speed)
        .map_err(anyhow::Error::msg)?;
    let mut cadence = Cadence::new(speed);
    loop {
        inputs.clear_wakeups();
        let mut busy = false;
        // End markers and watermarks before the queues: what they vouch for is queued.
        let star_ending = !star_done && inputs.star_end.try_receive()?.is_some();
        let gyro_ending = !gyro_done && inputs.gyro_end.try_receive()?.is_some();
        marks.clear();
        while let Some(m) = inputs.star_mark.try_receive()? {
            marks.push(m);
        }
        // 2. Validate everything; a rejected message is counted and changes nothing.
        while let Some(m) = inputs.star.try_receive()? {
            counters.received += 1;
            busy = true;
            match m.validate(last_star).ok().and_then(|()| star_from_wire(&m)) {
                Some(f) if merger.push_star(f).is_ok() => last_star = Some(m.time_ns),
                _ => counters.rejected += 1,
            }
        }
        for m in &marks {
            counters.received += 1;
            if m.validate(last_mark).is_ok() {
                last_mark = Some(m.time_ns);
                merger.advance_stars(MissionTime(m.time_ns));
            } else {
                counters.rejected += 1;
            }
        }
        while let Some(m) = inputs.gyro.try_receive()? {
            counters.received += 1;
            busy = true;
            health.progress(m.time_ns);
            match m.validate(last_gyro).ok().and_then(|()| gyro_from_wire(&m)) {
                Some(g) => {
                    last_gyro = Some(m.time_ns);
                    merger.push_gyro(g);
                    if let Some(c) = &mut cadence {
                        c.arrived(m.time_ns.saturating_add(m.interval_ns), wall_ns());
                    }
                }
                None => counters.rejected += 1,
            }
        }
        if star_ending {
            merger.close_stars();
        }
        (star_done, gyro_done) = (star_done || star_ending, gyro_done || gyro_ending);
        // 4. At each gyro epoch: the star frame stamped there, the estimate, the propagation.
        events.clear();
        merger.drain(&mut events)?;
        for e in &events {
            match e {
                Event::Star { measurement, .. } => filter.update(measurement),
                Event::Record { time, .. } => {
                    let Some(m) = filter.estimate(*time, seq) else {
                        continue;
                    };
                    seq += 1;
                    match out.send(m) {
                        Ok(_) => counters.published += 1,
                        Err(_) => counters.dropped += 1,
                    }
                }
                Event::Propagate { rate, dt, .. } => filter.propagate(rate, *dt),
            }
        }
        health.counters(&counters);
        if gyro_done && star_done && merger.pending_gyro() == 0 {
            break;
        }
        if !busy {
            // The next gyro sample, or the star watermark that releases the one waiting.
            let due = cadence
                .as_ref()
                .and_then(|c| c.next_input(merger.pending_gyro() > 0));
            if ws.wait_due(Duration::from_millis(10), due, || inputs.has_data())?
                && let Some(c) = &mut cadence
            {
                c.late();
            }
        }
    }
    // 5. The end of the stream, with what was sent.
    out_end.send(wire::EndOfStream {
        messages: counters.published,
        last_seq: seq.wrapping_sub(1),
        last_time_ns: 0,
    })?;
    health.ended();
    // 6. The counters line the launcher's table reads.
    println!("{}", counters.json_line(&name));
    Ok(())
}
