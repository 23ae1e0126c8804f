//! `padstream-ekf`: the filter node. Subscribes to `<prefix>/gyro` and `<prefix>/star` (and
//! their ends, and the star watermarks), validates every message (rejects are counted and
//! logged), merges the streams by mission time with the star watermark, runs the 6- or
//! 15-state EKF and publishes one estimate per gyro epoch on `<prefix>/attitude/<name>` (its
//! launch file name); the run's primary filter also publishes its windowed smoother's,
//! `[product] lag` s of mission time later, on `<prefix>/attitude/smoothed`; then an end of
//! each stream.

use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use padstream::estimators::{C6, C15, FilterTuning};
use padstream::nodes::definitive::{DefinitiveSmoother, RatedEstimate, SmootherThread};
use padstream::nodes::filter_node::FilterNode;
use padstream::nodes::message_conversions::estimate_to_wire;
use padstream::nodes::one_process::launch_tuning;
use padstream_bus::args::NodeArgs;
use padstream_bus::latency_log::{LatencyLog, wall_ns};
use padstream_bus::sensors::{FeedState, SensorInputs};
use padstream_bus::{Health, NodeCounters, Sender, WaitSet};
use padstream_messages::topics::{FilterName, Stream, Topic, qos};
use padstream_messages::wire::{self, filter_id};

/// The longest an idle node sleeps without a wake-up (wake-ups can be lost harmlessly).
const IDLE_WAIT: Duration = Duration::from_millis(10);

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
    /// The filter's states, 6 or 15, over the launch file's `[filter] states` (so that one
    /// run can compare both side by side: `args = ["--states", "6"]`).
    #[arg(long, value_parser = ["6", "15"])]
    states: Option<String>,
}

struct Ports {
    inputs: SensorInputs,
    out: Sender<wire::AttitudeEstimate>,
    out_end: Sender<wire::EndOfStream>,
    /// The smoother's stream, when this is the primary filter.
    smoothed: Option<(Sender<wire::AttitudeEstimate>, Sender<wire::EndOfStream>)>,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let name = cli.node.name_or("ekf").to_string();
    let (launch, bus) = cli.node.start(&name).map_err(anyhow::Error::msg)?;
    let me = FilterName::new(&name)?;
    let primary = launch.smoothes() && launch.primary_filter().map(|(f, _)| f) == Some(me);
    let states = match cli.states.as_deref() {
        Some("6") => 6,
        Some(_) => 15,
        None => launch.states,
    };
    let ports = Ports {
        inputs: SensorInputs::open(&bus)?,
        out: bus.sender(Topic::Filter(me), qos::ATTITUDE_BUFFER)?,
        out_end: bus.sender(Topic::End(Stream::Filter(me)), qos::EVENT_BUFFER)?,
        smoothed: if primary {
            Some((
                bus.sender(Topic::AttitudeSmoothed, qos::ATTITUDE_BUFFER)?,
                bus.sender(Topic::End(Stream::AttitudeSmoothed), qos::EVENT_BUFFER)?,
            ))
        } else {
            None
        },
    };
    let timeout = cli.node.timeout();
    ports.inputs.wait_for_publishers(timeout)?;
    ports
        .out
        .wait_for_subscribers(cli.node.consumers, timeout)?;
    ports
        .out_end
        .wait_for_subscribers(cli.node.consumers, timeout)?;
    if let Some((rows, end)) = &ports.smoothed {
        rows.wait_for_subscribers(cli.node.consumers, timeout)?;
        end.wait_for_subscribers(cli.node.consumers, timeout)?;
    }
    let health = bus.health();
    let tuning = launch_tuning(&launch)?.values;
    let smoother = primary
        .then(|| DefinitiveSmoother::new(states, tuning, launch.product.lag, launch.product.step));
    let log = cli
        .node
        .open_latency_log("time_ns,wall_ns")
        .map_err(anyhow::Error::msg)?;
    // Paced, the filter is awake for each gyro sample's due time (padstream_bus::cadence).
    let speed = padstream_bus::args::speed(cli.node.speed.as_deref(), launch.speed)
        .map_err(anyhow::Error::msg)?;
    let state = FeedState::new(speed);
    let counters = if states == 6 {
        run::<C6>(&ports, health, tuning, smoother, log, state)?
    } else {
        run::<C15>(&ports, health, tuning, smoother, log, state)?
    };
    println!(
        "{}",
        counters
            .0
            .json_line_with(&name, &[("unused_stars", counters.1)])
    );
    Ok(())
}

fn run<const C: usize>(
    p: &Ports,
    health: &Health,
    tuning: FilterTuning,
    smoother: Option<DefinitiveSmoother>,
    mut log: Option<LatencyLog>,
    mut state: FeedState,
) -> anyhow::Result<(NodeCounters, u64)> {
    // The smoother's blocks run beside the stream, which never waits for them.
    let mut smoother = smoother
        .map(SmootherThread::spawn)
        .transpose()
        .context("starting the definitive smoother's thread")?;
    let mut node = FilterNode::<C>::new(tuning);
    if smoother.is_some() {
        // The smoother starts its intervals from the filter's states after its star updates.
        node.keep_updates();
    }
    let mut estimates = Vec::new();
    let mut events = Vec::new();
    let mut smoothed = Vec::new();
    let mut smoothed_seq = 0u64;
    let (filter, smoother_id) = if C == 12 {
        (filter_id::EKF15, filter_id::RTS15)
    } else {
        (filter_id::EKF6, filter_id::RTS6)
    };
    let mut counters = NodeCounters::default();
    let mut seq = 0u64;
    let ws = WaitSet::new()?;
    let _inputs = p.inputs.attach(&ws)?;
    loop {
        // The wake-ups are consumed after the estimates are out (below).
        let mut busy = p.inputs.drain(&mut node, &mut state, health, 256)?;
        estimates.clear();
        events.clear();
        node.poll_measured(&mut estimates, &mut events)?;
        for (e, measured) in &estimates {
            let rate = e.calibration.corrected_rate(measured);
            let leaving = log.is_some().then(wall_ns);
            match p.out.send(estimate_to_wire(e, seq, filter, &rate)) {
                Ok(_) => counters.published += 1,
                Err(err) => {
                    counters.dropped += 1;
                    tracing::error!("{err}");
                }
            }
            seq += 1;
            // `launch --latency`: when each estimate left (just before its send), to split
            // the pipeline's latency in two hops.
            if let (Some(l), Some(at)) = (&mut log, leaving)
                && let Err(err) = l.record(format_args!("{},{at}", e.time.ns()))
            {
                tracing::error!("latency log: {err}; no longer logged");
                log = None;
            }
        }
        if state.paced() && !estimates.is_empty() {
            // The product may be waiting for this CPU to read what was just sent: the rest of
            // the pass (the wake-ups, the smoother) is off the quicklook's path and can wait.
            std::thread::yield_now();
        }
        // Consumed now, off the estimates' path; then the queues are drained again before
        // any wait.
        busy |= p.inputs.clear_wakeups();
        let produced = !estimates.is_empty();
        if let Some(smoother) = &mut smoother {
            smoother.push(
                std::mem::take(&mut estimates),
                std::mem::take(&mut events),
                Some(Box::new(node.take_updates())),
            )?;
            smoothed.clear();
            smoother.take_rows(&mut smoothed)?;
            send_smoothed(p, &smoothed, smoother_id, &mut smoothed_seq, &mut counters);
        }
        counters.received = node.counters.received;
        counters.rejected = node.counters.rejected;
        health.counters(&counters);
        if state.ended() {
            health.ended();
        }
        if state.ended() && node.pending() == 0 {
            node.report_unused_stars();
            break;
        }
        if !busy
            && !produced
            && ws.wait_due(IDLE_WAIT, state.next_due(node.pending() > 0), || {
                p.inputs.has_data()
            })?
        {
            state.late();
        }
    }
    p.out_end.send(wire::EndOfStream {
        messages: counters.published,
        last_seq: seq.wrapping_sub(1),
        last_time_ns: 0,
    })?;
    // The smoother's last rows need every datum: they go after the filter's end.
    if let (Some(smoother), Some((_, end))) = (smoother.take(), &p.smoothed) {
        smoothed.clear();
        smoother.finish(&mut smoothed)?;
        send_smoothed(p, &smoothed, smoother_id, &mut smoothed_seq, &mut counters);
        end.send(wire::EndOfStream {
            messages: smoothed_seq,
            last_seq: smoothed_seq.wrapping_sub(1),
            last_time_ns: 0,
        })?;
        tracing::info!(rows = smoothed_seq, "smoothed rows published");
    }
    if let Some(Err(err)) = log.map(LatencyLog::finish) {
        tracing::error!("latency log: {err}");
    }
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
    let Some((out, _)) = &p.smoothed else {
        return;
    };
    for (e, rate) in rows {
        if let Err(err) = out.send(estimate_to_wire(e, *seq, filter, rate)) {
            counters.dropped += 1;
            tracing::error!("{err}");
        }
        *seq += 1;
    }
}
