//! `padstream-gap-detector`: watches the star stream against the gyro stream's mission time
//! (`padstream::nodes::gap_detector`), publishes gap events on `<prefix>/gap` and its watermark on
//! `<prefix>/gap/watermark` (rows up to it cannot be in a gap not yet announced), and for
//! every closed or abandoned gap sends a splice request to the batch node over
//! `<prefix>/splice`, following each answer to its last chunk. A request the batch node lets go
//! unanswered, or still unanswered the peer timeout (wall clock) after the streams end, is
//! reported and counted as dropped.
//!
//! The mission-time deadline of a splice is the product node's, not this node's: the product
//! reads the filter's estimates, which cannot run ahead of the batch node's input by more than
//! one bus buffer, while this node reads the sensor streams, which at `max` speed run ahead of
//! the filter by as much as the filter buffers. A deadline on this node's clock gave up on
//! requests the batch node was about to serve, and did so only on some runs.

use std::time::{Duration, Instant};

use clap::Parser;
use padstream::launch::Launch;
use padstream::nodes::gap_detector::GapDetector;
use padstream::nodes::message_conversions::method_code;
use padstream_bus::args::NodeArgs;
use padstream_bus::rpc::{Pending, SpliceClient};
use padstream_bus::sensors::SensorInputs;
use padstream_bus::{Health, NodeCounters, Sender, WaitSet};
use padstream_messages::topics::{Stream, Topic, qos};
use padstream_messages::wire::{self, gap_kind};

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
}

struct Ports {
    inputs: SensorInputs,
    gap: Sender<wire::GapEvent>,
    gap_mark: Sender<wire::Watermark>,
    gap_end: Sender<wire::EndOfStream>,
    splice: SpliceClient,
}

/// A request being followed.
struct Request {
    gap_id: u64,
    pending: Pending,
    chunks: u32,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (launch, bus) = cli.node.start("gap-detector").map_err(anyhow::Error::msg)?;
    let p = Ports {
        inputs: SensorInputs::open(&bus)?,
        gap: bus.sender(Topic::Gap, qos::EVENT_BUFFER)?,
        gap_mark: bus.sender(Topic::Watermark(Stream::Gap), qos::EVENT_BUFFER)?,
        gap_end: bus.sender(Topic::End(Stream::Gap), qos::EVENT_BUFFER)?,
        splice: bus.splice_client()?,
    };
    let timeout = cli.node.timeout();
    p.inputs.wait_for_publishers(timeout)?;
    p.gap_mark
        .wait_for_subscribers(cli.node.consumers, timeout)?;
    p.gap.wait_for_subscribers(cli.node.consumers, timeout)?;
    p.gap_end
        .wait_for_subscribers(cli.node.consumers, timeout)?;
    p.splice.wait_for_server(timeout)?;
    let counters = run(&p, &launch, timeout, bus.health())?;
    println!("{}", counters.json_line("gap-detector"));
    Ok(())
}

fn run(
    p: &Ports,
    launch: &Launch,
    peer_timeout: Duration,
    health: &Health,
) -> anyhow::Result<NodeCounters> {
    let config = launch.splice;
    let method = method_code(config.splice.method).unwrap_or(wire::splice_method::RTS15);
    let mut detector = GapDetector::new(config.gaps);
    let mut counters = NodeCounters::default();
    let mut events = Vec::new();
    let mut requests: Vec<Request> = Vec::new();
    let mut queued = std::collections::VecDeque::new();
    let mut released = None;
    let mut marks = Vec::new();
    let (mut gyro_done, mut star_done, mut ended) = (false, false, false);
    let mut ended_at = None;
    let ws = WaitSet::new()?;
    let _inputs = p.inputs.attach(&ws)?;
    let reject = |counters: &mut NodeCounters, what: &str, seq: u64, reason: String| {
        counters.rejected += 1;
        tracing::warn!(stream = what, seq, %reason, "rejected");
    };
    loop {
        let mut busy = false;
        p.inputs.clear_wakeups();
        // As in the filter node: watermarks, then the frames they vouch for, then apply them.
        marks.clear();
        while let Some(m) = p.inputs.star_mark.try_receive()? {
            marks.push(m);
        }
        if !star_done && p.inputs.star_end.try_receive()?.is_some() {
            star_done = true;
        }
        while let Some(m) = p.inputs.star.try_receive()? {
            busy = true;
            counters.received += 1;
            if let Err(r) = detector.on_star_message(&m, &mut events) {
                reject(&mut counters, "star", m.seq, r);
            }
        }
        for m in &marks {
            counters.received += 1;
            detector.on_watermark(m.time_ns, &mut events);
        }
        if !gyro_done && p.inputs.gyro_end.try_receive()?.is_some() {
            gyro_done = true;
        }
        while let Some(m) = p.inputs.gyro.try_receive()? {
            busy = true;
            counters.received += 1;
            if let Err(r) = detector.on_gyro_message(&m, &mut events) {
                reject(&mut counters, "gyro", m.seq, r);
            }
        }
        if gyro_done && star_done && !ended {
            detector.on_end(detector.last_gyro_ns().unwrap_or(0), &mut events);
            ended = true;
            ended_at = Some(Instant::now());
        }
        for e in events.drain(..) {
            busy = true;
            send(&p.gap, e, &mut counters);
            if e.kind == gap_kind::CLOSED || e.kind == gap_kind::ABANDONED {
                tracing::info!(
                    gap = e.gap_id,
                    start_ns = e.start_ns,
                    end_ns = e.end_ns,
                    kind = e.kind,
                    "gap; requesting a splice"
                );
                let request = wire::SpliceRequest {
                    request_id: e.gap_id,
                    gap_id: e.gap_id,
                    start_ns: e.start_ns,
                    end_ns: e.end_ns,
                    method,
                    closed: u8::from(e.kind == gap_kind::CLOSED),
                    _reserved: [0; 6],
                };
                queued.push_back(request);
            }
        }
        // At most MAX_ACTIVE_SPLICE_REQUESTS in flight; the rest wait here, in order.
        while requests.len() < qos::MAX_ACTIVE_SPLICE_REQUESTS
            && let Some(request) = queued.pop_front()
        {
            match p.splice.send(request) {
                Ok(pending) => requests.push(Request {
                    gap_id: request.gap_id,
                    pending,
                    chunks: 0,
                }),
                Err(err) => {
                    counters.dropped += 1;
                    tracing::error!(gap = request.gap_id, "splice request not sent: {err}");
                }
            }
        }
        if detector.release_ns() != released
            && let Some(t) = detector.release_ns()
        {
            released = Some(t);
            send(
                &p.gap_mark,
                wire::Watermark {
                    time_ns: t,
                    seq: counters.published,
                },
                &mut counters,
            );
        }
        // Follow the answers; a request the batch node let go, or that went stale after the
        // end, is given up.
        let mut k = 0;
        while k < requests.len() {
            let r = &mut requests[k];
            let mut done = false;
            // Read before the chunks: a server that let go sent everything it would first.
            let connected = r.pending.is_connected();
            while let Some(c) = p.splice.receive(&r.pending)? {
                busy = true;
                r.chunks += 1;
                if let Err(e) = c.validate() {
                    counters.rejected += 1;
                    tracing::warn!(gap = r.gap_id, "rejected splice chunk: {e}");
                }
                if c.last == 1 {
                    let verdict = padstream::nodes::message_conversions::splice_rejection(
                        c.failure,
                        c.converged == 1,
                        c.consistent == 1,
                    );
                    tracing::info!(
                        gap = r.gap_id,
                        chunks = r.chunks,
                        "splice answered: {}",
                        verdict.map_or("used".to_string(), |v| format!("not used ({v})"))
                    );
                    done = true;
                }
            }
            let stale = ended_at.is_some_and(|t| t.elapsed() > peer_timeout);
            if !done && (!connected || stale) {
                counters.dropped += 1;
                tracing::error!(
                    gap = r.gap_id,
                    "the batch node did not answer the splice request in time"
                );
                done = true;
            }
            if done {
                requests.remove(k);
            } else {
                k += 1;
            }
        }
        if let Some(t) = detector.last_gyro_ns() {
            health.progress(t);
        }
        health.counters(&counters);
        if ended {
            health.ended();
        }
        if ended && requests.is_empty() && queued.is_empty() {
            break;
        }
        if !busy {
            ws.wait(Duration::from_millis(10))?;
        }
    }
    let last = detector.gaps.len() as u64;
    p.gap_end.send(wire::EndOfStream {
        messages: counters.published,
        last_seq: last.wrapping_sub(1),
        last_time_ns: detector.last_gyro_ns().unwrap_or(0),
    })?;
    Ok(counters)
}

fn send<T: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy>(
    tx: &Sender<T>,
    m: T,
    counters: &mut NodeCounters,
) {
    match tx.send(m) {
        Ok(_) => counters.published += 1,
        Err(e) => {
            counters.dropped += 1;
            tracing::error!("{e}");
        }
    }
}
