//! `padstream-faulty-filter`: padstream's EKF run as a plug-in filter that breaks the bus
//! contract (messages/README.md) where it is told to, so that the product's checks
//! (`padstream::nodes::filter_intake`) and the launcher's supervision can be shown to catch
//! every way a user's filter can misbehave. `--fault KIND@T` (repeatable) applies to the
//! first row at or after mission time `T` s:
//!
//! - `nan`: a NaN in its sigma; `unnormalized`: its quaternion scaled by 1.01;
//! - `duplicate`: sent twice; `backward`: followed by the previous row again;
//! - `skip`: not sent; `offgrid`: stamped 1 ns late;
//! - `stop`: the stream ends there (end marker, exit 0); `crash`: the process aborts there;
//! - `hang`: the process stops working there (and publishing, and taking input) for good.

use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use padstream::estimators::{C6, C15};
use padstream::nodes::filter_node::FilterNode;
use padstream::nodes::message_conversions::estimate_to_wire;
use padstream::nodes::one_process::launch_tuning;
use padstream_bus::args::NodeArgs;
use padstream_bus::sensors::{FeedState, SensorInputs};
use padstream_bus::{NodeCounters, Sender, WaitSet};
use padstream_messages::topics::{FilterName, Stream, Topic, qos};
use padstream_messages::wire::{self, filter_id};

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
    /// `KIND@T`: a fault at the first row at or after mission time T s (see the crate doc).
    #[arg(long = "fault", value_parser = parse_fault)]
    faults: Vec<(Fault, f64)>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Fault {
    Nan,
    Unnormalized,
    Duplicate,
    Backward,
    Skip,
    OffGrid,
    Stop,
    Crash,
    Hang,
}

fn parse_fault(s: &str) -> Result<(Fault, f64), String> {
    let (kind, at) = s
        .split_once('@')
        .ok_or_else(|| format!("`{s}`: a fault is KIND@SECONDS"))?;
    let at: f64 = at
        .parse()
        .map_err(|e| format!("`{s}`: the time `{at}`: {e}"))?;
    let fault = match kind {
        "nan" => Fault::Nan,
        "unnormalized" => Fault::Unnormalized,
        "duplicate" => Fault::Duplicate,
        "backward" => Fault::Backward,
        "skip" => Fault::Skip,
        "offgrid" => Fault::OffGrid,
        "stop" => Fault::Stop,
        "crash" => Fault::Crash,
        "hang" => Fault::Hang,
        _ => return Err(format!("`{kind}` is not a fault")),
    };
    Ok((fault, at))
}

struct Ports {
    inputs: SensorInputs,
    out: Sender<wire::AttitudeEstimate>,
    end: Sender<wire::EndOfStream>,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let name = cli.node.name_or("faulty").to_string();
    let (launch, bus) = cli.node.start(&name).map_err(anyhow::Error::msg)?;
    let me = FilterName::new(&name)?;
    let ports = Ports {
        inputs: SensorInputs::open(&bus)?,
        out: bus.sender(Topic::Filter(me), qos::ATTITUDE_BUFFER)?,
        end: bus.sender(Topic::End(Stream::Filter(me)), qos::EVENT_BUFFER)?,
    };
    let timeout = cli.node.timeout();
    ports.inputs.wait_for_publishers(timeout)?;
    ports
        .out
        .wait_for_subscribers(cli.node.consumers, timeout)?;
    ports
        .end
        .wait_for_subscribers(cli.node.consumers, timeout)?;
    let tuning = launch_tuning(&launch).context("the run's tuning")?.values;
    let mut faults = cli.faults.clone();
    faults.sort_by(|a, b| a.1.total_cmp(&b.1));
    let counters = if launch.states == 6 {
        run(&ports, &bus, FilterNode::<C6>::new(tuning), faults)?
    } else {
        run(&ports, &bus, FilterNode::<C15>::new(tuning), faults)?
    };
    println!("{}", counters.json_line(&name));
    Ok(())
}

fn run<const C: usize>(
    p: &Ports,
    bus: &padstream_bus::Bus,
    mut node: FilterNode<C>,
    mut faults: Vec<(Fault, f64)>,
) -> anyhow::Result<NodeCounters> {
    let health = bus.health();
    let mut state = FeedState::default();
    let mut counters = NodeCounters::default();
    let (mut estimates, mut seq, mut previous) = (Vec::new(), 0u64, None);
    let ws = WaitSet::new()?;
    let _wakeups = p.inputs.attach(&ws)?;
    'run: loop {
        let busy = p.inputs.feed(&mut node, &mut state, health, 256)?;
        estimates.clear();
        node.poll_with_rates(&mut estimates)?;
        for (e, rate) in &estimates {
            let mut m = estimate_to_wire(e, seq, filter_id::EXTERNAL, rate);
            seq += 1;
            let mut sends = vec![m];
            if let Some(&(fault, _)) = faults.first().filter(|f| m.time_ns as f64 >= f.1 * 1e9) {
                faults.remove(0);
                tracing::warn!(?fault, time_ns = m.time_ns, "injecting a fault");
                match fault {
                    Fault::Nan => m.sigma_rad[1] = f64::NAN,
                    Fault::Unnormalized => m.quaternion = m.quaternion.map(|v| v * 1.01),
                    Fault::OffGrid => m.time_ns += 1,
                    Fault::Duplicate => sends.push(m),
                    Fault::Backward => sends.extend(previous),
                    Fault::Skip => sends.clear(),
                    Fault::Stop => break 'run,
                    Fault::Crash => std::process::abort(),
                    Fault::Hang => loop {
                        std::thread::sleep(Duration::from_secs(3600));
                    },
                }
                if matches!(fault, Fault::Nan | Fault::Unnormalized | Fault::OffGrid) {
                    sends = vec![m];
                }
            }
            for s in sends {
                match p.out.send(s) {
                    Ok(_) => counters.published += 1,
                    Err(_) => counters.dropped += 1,
                }
            }
            previous = Some(m);
        }
        counters.received = node.counters.received;
        counters.rejected = node.counters.rejected;
        health.counters(&counters);
        if state.ended() && node.pending() == 0 {
            break;
        }
        if !busy && estimates.is_empty() {
            ws.wait(Duration::from_millis(10))?;
        }
    }
    p.end.send(wire::EndOfStream {
        messages: counters.published,
        last_seq: seq.wrapping_sub(1),
        last_time_ns: 0,
    })?;
    health.ended();
    Ok(counters)
}
