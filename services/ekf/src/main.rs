//! `padstream-ekf`: the filter node. Subscribes to `<prefix>/gyro` and `<prefix>/star` (and
//! their ends, and the star watermarks), validates every message (rejects are counted and logged), merges the streams by
//! mission time with the star watermark, runs the 6- or 15-state EKF and publishes one estimate
//! per gyro epoch on `<prefix>/attitude/ekf`, and its windowed smoother's, `[product] lag` s of
//! mission time later, on `<prefix>/attitude/smoothed`; then an end of each stream.

use std::time::Duration;

use clap::Parser;
use padstream::estimators::{C6, C15, FilterTuning};
use padstream::nodes::definitive::{DefinitiveSmoother, RatedEstimate};
use padstream::nodes::filter_node::FilterNode;
use padstream::nodes::message_conversions::estimate_to_wire;
use padstream::nodes::one_process::launch_tuning;
use padstream_bus::args::NodeArgs;
use padstream_bus::sensors::SensorInputs;
use padstream_bus::{Health, NodeCounters, Sender, WaitSet};
use padstream_messages::topics::{Stream, Topic, qos};
use padstream_messages::wire::{self, filter_id};

/// The longest an idle node sleeps without a wake-up (wake-ups can be lost harmlessly).
const IDLE_WAIT: Duration = Duration::from_millis(10);

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
}

struct Ports {
    inputs: SensorInputs,
    out: Sender<wire::AttitudeEstimate>,
    out_end: Sender<wire::EndOfStream>,
    smoothed: Sender<wire::AttitudeEstimate>,
    smoothed_end: Sender<wire::EndOfStream>,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (launch, bus) = cli.node.start("ekf").map_err(anyhow::Error::msg)?;
    let ports = Ports {
        inputs: SensorInputs::open(&bus)?,
        out: bus.sender(Topic::AttitudeEkf, qos::ATTITUDE_BUFFER)?,
        out_end: bus.sender(Topic::End(Stream::AttitudeEkf), qos::EVENT_BUFFER)?,
        smoothed: bus.sender(Topic::AttitudeSmoothed, qos::ATTITUDE_BUFFER)?,
        smoothed_end: bus.sender(Topic::End(Stream::AttitudeSmoothed), qos::EVENT_BUFFER)?,
    };
    let timeout = cli.node.timeout();
    ports.inputs.wait_for_publishers(timeout)?;
    ports
        .out
        .wait_for_subscribers(cli.node.consumers, timeout)?;
    for s in [&ports.out_end, &ports.smoothed_end] {
        s.wait_for_subscribers(cli.node.consumers, timeout)?;
    }
    ports
        .smoothed
        .wait_for_subscribers(cli.node.consumers, timeout)?;
    let health = bus.health();
    let tuning = launch_tuning(&launch)?.values;
    let smoother = DefinitiveSmoother::new(
        launch.states,
        tuning,
        launch.product.lag,
        launch.product.step,
    );
    let counters = if launch.states == 6 {
        run::<C6>(&ports, health, tuning, smoother)?
    } else {
        run::<C15>(&ports, health, tuning, smoother)?
    };
    println!(
        "{}",
        counters
            .0
            .json_line_with("ekf", &[("unused_stars", counters.1)])
    );
    Ok(())
}

fn run<const C: usize>(
    p: &Ports,
    health: &Health,
    tuning: FilterTuning,
    mut smoother: DefinitiveSmoother,
) -> anyhow::Result<(NodeCounters, u64)> {
    let mut node = FilterNode::<C>::new(tuning);
    let mut estimates = Vec::new();
    let mut events = Vec::new();
    let mut smoothed = Vec::new();
    let mut smoothed_seq = 0u64;
    let (filter, smoother_id) = if C == 12 {
        (filter_id::EKF15, filter_id::RTS15)
    } else {
        (filter_id::EKF6, filter_id::RTS6)
    };
    let (mut gyro_done, mut star_done) = (false, false);
    let mut counters = NodeCounters::default();
    let mut seq = 0u64;
    let mut marks = Vec::new();
    let ws = WaitSet::new()?;
    let _inputs = p.inputs.attach(&ws)?;
    loop {
        let mut busy = false;
        p.inputs.clear_wakeups();
        // A watermark promises the frames stamped before it were sent, so they are queued
        // already: take the watermarks, then the frames, then apply the watermarks.
        marks.clear();
        while let Some(m) = p.inputs.star_mark.try_receive()? {
            marks.push(m);
        }
        while let Some(m) = p.inputs.star.try_receive()? {
            busy = true;
            node.on_star(&m);
        }
        for m in &marks {
            busy = true;
            node.on_star_watermark(m);
        }
        if !star_done && p.inputs.star_end.try_receive()?.is_some() {
            // Frames published before the end marker may still be queued: drain them first.
            while let Some(m) = p.inputs.star.try_receive()? {
                node.on_star(&m);
            }
            node.on_star_end();
            star_done = true;
            busy = true;
        }
        for _ in 0..256 {
            let Some(m) = p.inputs.gyro.try_receive()? else {
                break;
            };
            busy = true;
            health.progress(m.time_ns);
            node.on_gyro(&m);
        }
        if !gyro_done && p.inputs.gyro_end.try_receive()?.is_some() {
            // Samples published before the end marker may still be queued: drain them first.
            while let Some(m) = p.inputs.gyro.try_receive()? {
                node.on_gyro(&m);
            }
            gyro_done = true;
            busy = true;
        }
        estimates.clear();
        events.clear();
        node.poll_measured(&mut estimates, &mut events)?;
        for (e, measured) in &estimates {
            let rate = e.calibration.corrected_rate(measured);
            match p.out.send(estimate_to_wire(e, seq, filter, &rate)) {
                Ok(_) => counters.published += 1,
                Err(err) => {
                    counters.dropped += 1;
                    tracing::error!("{err}");
                }
            }
            seq += 1;
        }
        smoothed.clear();
        smoother.push(&estimates, &events, &mut smoothed)?;
        send_smoothed(p, &smoothed, smoother_id, &mut smoothed_seq, &mut counters);
        counters.received = node.counters.received;
        counters.rejected = node.counters.rejected;
        health.counters(&counters);
        if gyro_done && star_done {
            health.ended();
        }
        if gyro_done && star_done && node.pending() == 0 {
            node.report_unused_stars();
            break;
        }
        if !busy && estimates.is_empty() {
            ws.wait(IDLE_WAIT)?;
        }
    }
    p.out_end.send(wire::EndOfStream {
        messages: counters.published,
        last_seq: seq.wrapping_sub(1),
        last_time_ns: 0,
    })?;
    // The smoother's last rows need every datum: they go after the filter's end.
    smoothed.clear();
    smoother.finish(&mut smoothed)?;
    send_smoothed(p, &smoothed, smoother_id, &mut smoothed_seq, &mut counters);
    p.smoothed_end.send(wire::EndOfStream {
        messages: smoothed_seq,
        last_seq: smoothed_seq.wrapping_sub(1),
        last_time_ns: 0,
    })?;
    tracing::info!(rows = smoothed_seq, "smoothed rows published");
    for r in &node.rejections {
        tracing::warn!(stream = r.stream, seq = r.seq, reason = %r.reason, "rejected");
    }
    counters.received = node.counters.received;
    counters.rejected = node.counters.rejected;
    Ok((counters, node.counters.unused_stars))
}

/// Publishes the smoother's rows; one that cannot be sent is counted as dropped.
fn send_smoothed(
    p: &Ports,
    rows: &[RatedEstimate],
    filter: u8,
    seq: &mut u64,
    counters: &mut NodeCounters,
) {
    for (e, rate) in rows {
        if let Err(err) = p.smoothed.send(estimate_to_wire(e, *seq, filter, rate)) {
            counters.dropped += 1;
            tracing::error!("{err}");
        }
        *seq += 1;
    }
}
