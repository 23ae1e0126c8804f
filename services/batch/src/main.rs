//! `padstream-batch`: the batch/smoother node. Subscribes to the gyro and star streams (with
//! the star watermarks and both ends) and to the gap detector's events, keeps the last
//! `[splice] retention` of mission time in `padstream::nodes::splice_engine::SpliceEngine`, and
//! answers each splice request on `<prefix>/splice` once its window's data are in: the chunks
//! of the spliced segment go back to the requester and, identical, to the product on
//! `<prefix>/attitude/splice`. It ends after the streams and the gap detector have ended and
//! every request is answered.

use std::time::Duration;

use clap::Parser;
use padstream::estimators::{C6, C15};
use padstream::launch::Launch;
use padstream::nodes::message_conversions::splice_to_chunks;
use padstream::nodes::one_process::launch_tuning;
use padstream::nodes::splice_engine::{Served, SpliceEngine};
use padstream::offline::DetectedGap;
use padstream::time::MissionTime;
use padstream_bus::args::NodeArgs;
use padstream_bus::rpc::{Active, SpliceServer};
use padstream_bus::sensors::SensorInputs;
use padstream_bus::{Health, NodeCounters, Receiver, Sender, WaitSet};
use padstream_messages::topics::{Stream, Topic, qos};
use padstream_messages::wire;

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
    /// Fault injection for soak tests: take splice requests but never answer them (the gap
    /// detector and the product must time out in mission time and say so).
    #[arg(long)]
    ignore_requests: bool,
    /// Fault injection for the recovery tests: stop for this many seconds halfway through
    /// sending the first splice (saying so in a warning), so that the node can be killed while
    /// it serves one.
    #[arg(long)]
    pause_mid_splice: Option<f64>,
}

struct Ports {
    inputs: SensorInputs,
    gap: Receiver<wire::GapEvent>,
    gap_mark: Receiver<wire::Watermark>,
    gap_end: Receiver<wire::EndOfStream>,
    out: Sender<wire::SplicedChunk>,
    out_end: Sender<wire::EndOfStream>,
    server: SpliceServer,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (launch, bus) = cli.node.start("batch").map_err(anyhow::Error::msg)?;
    let p = Ports {
        inputs: SensorInputs::open(&bus)?,
        gap: bus.receiver(Topic::Gap, qos::EVENT_BUFFER)?,
        gap_mark: bus.receiver(Topic::Watermark(Stream::Gap), qos::EVENT_BUFFER)?,
        gap_end: bus.receiver(Topic::End(Stream::Gap), qos::EVENT_BUFFER)?,
        out: bus.sender(Topic::AttitudeSplice, qos::SPLICE_BUFFER)?,
        out_end: bus.sender(Topic::End(Stream::Splice), qos::EVENT_BUFFER)?,
        server: bus.splice_server()?,
    };
    let timeout = cli.node.timeout();
    p.out.wait_for_subscribers(cli.node.consumers, timeout)?;
    p.out_end
        .wait_for_subscribers(cli.node.consumers, timeout)?;
    p.gap.wait_for_publishers(1, timeout)?;
    p.gap_mark.wait_for_publishers(1, timeout)?;
    p.gap_end.wait_for_publishers(1, timeout)?;
    p.server.wait_for_clients(1, timeout)?;
    p.inputs.wait_for_publishers(timeout)?;
    let c = launch.splice;
    let tuning = launch_tuning(&launch)?.values;
    let counters = if launch.states == 6 {
        run(
            &p,
            SpliceEngine::<C6>::new(tuning, c.splice, c.retention_s),
            &launch,
            &cli,
            bus.health(),
        )?
    } else {
        run(
            &p,
            SpliceEngine::<C15>::new(tuning, c.splice, c.retention_s),
            &launch,
            &cli,
            bus.health(),
        )?
    };
    println!("{}", counters.json_line("batch"));
    Ok(())
}

fn run<const P: usize>(
    p: &Ports,
    mut engine: SpliceEngine<P>,
    launch: &Launch,
    cli: &Cli,
    health: &Health,
) -> anyhow::Result<NodeCounters> {
    let ignore_requests = cli.ignore_requests;
    let mut pause = cli.pause_mid_splice;
    let method = launch.splice.splice.method;
    let mut counters = NodeCounters::default();
    let mut active: Vec<(u64, Active)> = Vec::new();
    // Held, not dropped: dropping an active request would tell the client it ended.
    let mut ignored: Vec<Active> = Vec::new();
    let mut served: Vec<Served> = Vec::new();
    let mut marks = Vec::new();
    let (mut gyro_done, mut star_done, mut gaps_done, mut ended) = (false, false, false, false);
    let mut most_held = (0, 0);
    let ws = WaitSet::new()?;
    let _inputs = p.inputs.attach(&ws)?;
    let _attached = [p.gap.attach(&ws)?, p.gap_end.attach(&ws)?];
    loop {
        let mut busy = false;
        p.inputs.clear_wakeups();
        p.gap_end.clear_wakeups();
        p.gap.clear_wakeups();
        marks.clear();
        while let Some(m) = p.inputs.star_mark.try_receive()? {
            marks.push(m);
        }
        if !star_done && p.inputs.star_end.try_receive()?.is_some() {
            star_done = true;
        }
        while let Some(m) = p.inputs.star.try_receive()? {
            busy = true;
            engine.on_star(&m);
        }
        for m in &marks {
            engine.on_star_watermark(m);
        }
        if star_done {
            engine.on_star_end();
        }
        for _ in 0..1024 {
            let Some(m) = p.inputs.gyro.try_receive()? else {
                break;
            };
            busy = true;
            health.progress(m.time_ns);
            engine.on_gyro(&m);
        }
        if !gyro_done && p.inputs.gyro_end.try_receive()?.is_some() {
            // Samples published before the end marker may still be queued: take them first.
            while let Some(m) = p.inputs.gyro.try_receive()? {
                engine.on_gyro(&m);
            }
            gyro_done = true;
            busy = true;
        }
        if gyro_done && star_done && !ended {
            engine.on_end();
            ended = true;
        }
        // Gap events are not needed (requests carry the gap); they are read so the queue
        // never fills.
        while p.gap.try_receive()?.is_some() {}
        while p.gap_mark.try_receive()?.is_some() {}
        if !gaps_done && p.gap_end.try_receive()?.is_some() {
            gaps_done = true;
        }
        p.server.connect()?;
        while let Some(request) = p.server.receive()? {
            busy = true;
            counters.received += 1;
            let r = *request.payload();
            match r.validate() {
                Ok(()) if ignore_requests => {
                    tracing::warn!(request = r.request_id, "fault injection: request ignored");
                    ignored.push(request);
                }
                Ok(()) => {
                    engine.request(
                        r.request_id,
                        r.gap_id,
                        DetectedGap {
                            start: MissionTime(r.start_ns),
                            end: MissionTime(r.end_ns),
                            closed: r.closed == 1,
                        },
                    );
                    active.push((r.request_id, request));
                }
                Err(e) => {
                    counters.rejected += 1;
                    tracing::warn!(request = r.request_id, "rejected splice request: {e}");
                }
            }
        }
        served.clear();
        // A splice takes a while, and no input is read meanwhile: not a stall.
        health.busy(true);
        engine.poll(&mut served)?;
        health.busy(false);
        let held = engine.held();
        most_held = (most_held.0.max(held.0), most_held.1.max(held.1));
        for s in &served {
            busy = true;
            let chunks = splice_to_chunks(s.request_id, s.gap_id, &s.splice, method);
            let who = active.iter().position(|(id, _)| *id == s.request_id);
            let requester = who.map(|k| active.remove(k).1);
            let limit = launch.splice.splice.max_consistency;
            match s.splice.report.rejection(limit) {
                None => tracing::info!(gap = s.gap_id, chunks = chunks.len(), "splice served"),
                // Served all the same: the product keeps the EKF rows and says why.
                Some(why) => tracing::warn!(
                    gap = s.gap_id,
                    chunks = chunks.len(),
                    "splice served but not usable: {why}"
                ),
            }
            let half = chunks.len() / 2;
            for (k, c) in chunks.into_iter().enumerate() {
                if k == half
                    && let Some(secs) = pause.take()
                {
                    tracing::warn!(
                        gap = s.gap_id,
                        "fault injection: pausing {secs} s mid-splice"
                    );
                    health.busy(true);
                    std::thread::sleep(Duration::from_secs_f64(secs.clamp(0.0, 600.0)));
                    health.busy(false);
                }
                match p.out.send(c) {
                    Ok(_) => counters.published += 1,
                    Err(e) => {
                        counters.dropped += 1;
                        tracing::error!("{e}");
                    }
                }
                if let Some(a) = &requester
                    && let Err(e) = p.server.respond(a, c)
                {
                    tracing::warn!(gap = s.gap_id, "answer to the requester lost: {e}");
                }
            }
        }
        health.counters(&counters);
        if ended && gaps_done {
            health.ended();
        }
        if ended && gaps_done && engine.pending() == 0 {
            break;
        }
        if !busy {
            ws.wait(Duration::from_millis(10))?;
        }
    }
    p.out_end.send(wire::EndOfStream {
        messages: counters.published,
        last_seq: counters.published.wrapping_sub(1),
        last_time_ns: 0,
    })?;
    let (c, rejections) = engine.counters();
    for r in rejections {
        tracing::warn!(stream = r.stream, seq = r.seq, reason = %r.reason, "rejected");
    }
    tracing::info!(
        events = most_held.0,
        estimates = most_held.1,
        "most data held in the buffers"
    );
    counters.received += c.received;
    counters.rejected += c.rejected;
    Ok(counters)
}
