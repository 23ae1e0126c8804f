//! `padstream-adaptive-filter`: the adaptive filter (`padstream::estimators::adaptive`: the
//! 6-state EKF in quiet pointing, the 15-state one while slews or scans make the calibration
//! observable, with a covariance hand-over at each switch) as a plug-in filter node: the bus
//! contract of messages/README.md, with padstream's validation and star-watermark merge
//! (`padstream::nodes::filter_node`) in front of it. launch/adaptive.toml runs it.

use std::time::Duration;

use clap::Parser;
use padstream::estimators::C6;
use padstream::estimators::adaptive::{AdaptiveConfig, AdaptiveStream};
use padstream::estimators::events::Event;
use padstream::nodes::filter_node::FilterNode;
use padstream::nodes::message_conversions::estimate_to_wire;
use padstream::nodes::one_process::launch_tuning;
use padstream_bus::args::NodeArgs;
use padstream_bus::sensors::{FeedState, SensorInputs};
use padstream_bus::{NodeCounters, WaitSet};
use padstream_messages::topics::{FilterName, Stream, Topic, qos};
use padstream_messages::wire::{self, filter_id};

/// The filter id of the adaptive filter's rows (a plug-in's, ≥ 128).
const ADAPTIVE: u8 = filter_id::EXTERNAL + 1;

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
    /// A change of the body rate by more than this is a manoeuvre (rad/s; its 10 s mean off
    /// its 600 s mean).
    #[arg(long, default_value_t = AdaptiveConfig::default().excite_rate)]
    excite_rate: f64,
    /// The 15-state filter keeps running this long after the last manoeuvre (s).
    #[arg(long, default_value_t = AdaptiveConfig::default().dwell_s)]
    dwell: f64,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    if !(cli.excite_rate.is_finite() && cli.excite_rate > 0.0) {
        anyhow::bail!("--excite-rate {}: not a positive rate", cli.excite_rate);
    }
    if !(cli.dwell.is_finite() && cli.dwell >= 0.0) {
        anyhow::bail!("--dwell {}: not a duration", cli.dwell);
    }
    let name = cli.node.name_or("adaptive").to_string();
    let (launch, bus) = cli.node.start(&name).map_err(anyhow::Error::msg)?;
    let me = FilterName::new(&name)?;
    let inputs = SensorInputs::open(&bus)?;
    let out = bus.sender(Topic::Filter(me), qos::ATTITUDE_BUFFER)?;
    let end = bus.sender(Topic::End(Stream::Filter(me)), qos::EVENT_BUFFER)?;
    let timeout = cli.node.timeout();
    inputs.wait_for_publishers(timeout)?;
    out.wait_for_subscribers(cli.node.consumers, timeout)?;
    end.wait_for_subscribers(cli.node.consumers, timeout)?;
    let tuning = launch_tuning(&launch)?.values;
    let config = AdaptiveConfig {
        excite_rate: cli.excite_rate,
        dwell_s: cli.dwell,
        ..AdaptiveConfig::default()
    };
    // The node's merge and validation; its own filter is not run.
    let mut node = FilterNode::<C6>::new(tuning);
    let mut filter = AdaptiveStream::new(tuning, config);
    let health = bus.health();
    let mut state = FeedState::default();
    let mut counters = NodeCounters::default();
    let (mut events, mut estimates, mut seq) = (Vec::new(), Vec::new(), 0u64);
    let mut rate = nalgebra::Vector3::zeros();
    let ws = WaitSet::new()?;
    let _wakeups = inputs.attach(&ws)?;
    loop {
        let busy = inputs.feed(&mut node, &mut state, health, 256)?;
        events.clear();
        estimates.clear();
        node.drain_events(&mut events)?;
        filter.process(&events, &mut estimates)?;
        // The rate a row carries: the corrected rate of the sample after it is not known when
        // it is published; the measured rate of the latest piece is.
        let mut rows = estimates.iter();
        for e in &events {
            match e {
                Event::Propagate { rate: r, .. } => rate = *r,
                Event::Record { .. } => {
                    let Some(row) = rows.next() else { continue };
                    match out.send(estimate_to_wire(row, seq, ADAPTIVE, &rate)) {
                        Ok(_) => counters.published += 1,
                        Err(err) => {
                            counters.dropped += 1;
                            tracing::error!("{err}");
                        }
                    }
                    seq += 1;
                }
                Event::Star { .. } => {}
            }
        }
        counters.received = node.counters.received;
        counters.rejected = node.counters.rejected;
        health.counters(&counters);
        if state.ended() && node.pending() == 0 {
            break;
        }
        if !busy && events.is_empty() {
            ws.wait(Duration::from_millis(10))?;
        }
    }
    end.send(wire::EndOfStream {
        messages: counters.published,
        last_seq: seq.wrapping_sub(1),
        last_time_ns: 0,
    })?;
    health.ended();
    tracing::info!(
        switches = filter.switches.len(),
        fifteen_state_s = filter.fifteen_s,
        "adaptive filter done"
    );
    for r in &node.rejections {
        tracing::warn!(stream = r.stream, seq = r.seq, reason = %r.reason, "rejected");
    }
    println!(
        "{}",
        counters.json_line_with(
            &name,
            &[
                ("switches", filter.switches.len() as u64),
                ("fifteen_state_s", filter.fifteen_s.round() as u64),
            ]
        )
    );
    Ok(())
}
