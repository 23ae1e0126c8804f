//! `padstream-product`: the sink. Subscribes to every filter's `<prefix>/attitude/<name>` and
//! its end, checks every estimate (`nodes::filter_intake`: a plug-in is untrusted), writes each
//! filter's quicklook as its rows come (the primary's `quicklook.csv`, the others'
//! `quicklook-<name>.csv`), and the definitive product files (`product.csv` and the CCSDS AEM
//! `product.aem`, the same writer as `padstream run --offline`) from the smoother's rows
//! (`attitude/smoothed`) — or, when the primary filter is a plug-in, from its own rows —
//! spliced, as rows are released.

use std::time::{Duration, Instant};

use clap::Parser;
use std::collections::{HashMap, VecDeque};

use padstream::nodes::buffers::Shrinkable;
use padstream_bus::latency_log::{LatencyLog, wall_ns};

use anyhow::Context;
use padstream::launch::NodeKind;
use padstream::nodes::filter_intake::FilterIntake;
use padstream::nodes::filter_stream::{FilterStream, StreamState};
use padstream::nodes::message_conversions::estimate_from_wire;
use padstream::nodes::one_process::{launch_tuning, load_source_facts, source_epoch};
use padstream::nodes::product_assembly::{ProductAssembler, SegmentBuilder};
use padstream::nodes::product_files::ProductFiles;
use padstream::nodes::run_outputs::GAPS_FILE;
use padstream::nodes::run_summary::{SourceFacts, SummaryBuilder};
use padstream::offline::{ProductRow, Source as RowSource};
use padstream::time::MissionTime;
use padstream_bus::args::NodeArgs;
use padstream_bus::cadence::Cadence;
use padstream_bus::health::Liveness;
use padstream_bus::{NodeCounters, Receiver, WaitSet};
use padstream_messages::topics::{Stream, Topic, qos};
use padstream_messages::wire::{self, gap_kind};

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
}

/// A filter's subscriptions (apart from its [`FilterStream`]: the wait set borrows them).
struct FilterPorts {
    rx: Receiver<wire::AttitudeEstimate>,
    end: Receiver<wire::EndOfStream>,
}

impl FilterPorts {
    /// What the filter sent since the last call, its end marker first (what was sent
    /// before it is queued), and whether it is `gone` (its heartbeat stopped): the batch and
    /// the stream's state after it. `receipts` logs each message's wall-clock arrival.
    fn receive(
        &self,
        done: bool,
        gone: bool,
        batch: &mut Vec<wire::AttitudeEstimate>,
        mut receipts: Option<&mut LatencyLog>,
    ) -> anyhow::Result<StreamState> {
        let ending = !done && self.end.try_receive()?.is_some();
        batch.clear();
        while let Some(m) = self.rx.try_receive()? {
            if let Some(r) = receipts.as_deref_mut() {
                r.record(format_args!("{},{}", m.time_ns, wall_ns()))
                    .map_err(anyhow::Error::msg)?;
            }
            batch.push(m);
        }
        Ok(match (ending, gone) {
            (true, _) => StreamState::Ended,
            (false, true) => StreamState::Gone,
            (false, false) => StreamState::Open,
        })
    }
}

/// Consumes the pending wake-ups of every input; whether any were
/// ([`Receiver::clear_wakeups`]).
fn clear_wakeups(
    filters: &[FilterPorts],
    smoothed: Option<&(
        Receiver<wire::AttitudeEstimate>,
        Receiver<wire::EndOfStream>,
    )>,
    sp: Option<&SplicePorts>,
) -> bool {
    let mut any = false;
    for p in filters {
        any |= p.rx.clear_wakeups();
        any |= p.end.clear_wakeups();
    }
    if let Some((rows, end)) = smoothed {
        any |= rows.clear_wakeups();
        any |= end.clear_wakeups();
    }
    if let Some(sp) = sp {
        any |= sp.gap.clear_wakeups();
        any |= sp.gap_mark.clear_wakeups();
        any |= sp.gap_end.clear_wakeups();
        any |= sp.chunks.clear_wakeups();
        any |= sp.chunks_end.clear_wakeups();
    }
    any
}

/// The inputs of a splicing run besides the EKF stream.
struct SplicePorts {
    gap: Receiver<wire::GapEvent>,
    gap_mark: Receiver<wire::Watermark>,
    gap_end: Receiver<wire::EndOfStream>,
    chunks: Receiver<wire::SplicedChunk>,
    chunks_end: Receiver<wire::EndOfStream>,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (launch, bus) = cli.node.start("product").map_err(anyhow::Error::msg)?;
    let stop = padstream_bus::args::stop_requested().map_err(anyhow::Error::msg)?;
    let timeout = cli.node.timeout();
    // What the summary needs of the source (truth, starless intervals, counts), kept as the
    // rows are written: nobody reads the product back. Loaded before subscribing, so that
    // no producer waits on it meanwhile; the replays logged the files' rejections, here they
    // are only counted.
    let mut quiet = launch.clone();
    quiet.input.owned = padstream::formats::validation::FilesOwned::Nothing;
    bus.health().busy(true);
    let facts = {
        let (facts, inputs) = load_source_facts(&quiet)?;
        SourceFacts::of_sim_facts(facts, inputs)
    };
    bus.health().busy(false);
    let smoothes = launch.smoothes();
    let smoothed = if smoothes {
        Some((
            bus.receiver::<wire::AttitudeEstimate>(Topic::AttitudeSmoothed, qos::ATTITUDE_BUFFER)?,
            bus.receiver::<wire::EndOfStream>(
                Topic::End(Stream::AttitudeSmoothed),
                qos::EVENT_BUFFER,
            )?,
        ))
    } else {
        None
    };
    let sp = if launch.splices() {
        Some(SplicePorts {
            gap: bus.receiver(Topic::Gap, qos::EVENT_BUFFER)?,
            gap_mark: bus.receiver(Topic::Watermark(Stream::Gap), qos::EVENT_BUFFER)?,
            gap_end: bus.receiver(Topic::End(Stream::Gap), qos::EVENT_BUFFER)?,
            chunks: bus.receiver(Topic::AttitudeSplice, qos::SPLICE_BUFFER)?,
            chunks_end: bus.receiver(Topic::End(Stream::Splice), qos::EVENT_BUFFER)?,
        })
    } else {
        None
    };
    if let Some(sp) = &sp {
        sp.chunks.wait_for_publishers(1, timeout)?;
        sp.chunks_end.wait_for_publishers(1, timeout)?;
        sp.gap.wait_for_publishers(1, timeout)?;
        sp.gap_mark.wait_for_publishers(1, timeout)?;
        sp.gap_end.wait_for_publishers(1, timeout)?;
    }
    if let Some((rows, end)) = &smoothed {
        rows.wait_for_publishers(1, timeout)?;
        end.wait_for_publishers(1, timeout)?;
    }
    let mut summary = SummaryBuilder::new(facts);
    let out = cli.node.out.clone().unwrap_or_else(|| launch.out.clone());
    // The epoch label of the source, as the offline run writes it.
    let epoch = source_epoch(&launch)?;
    let primary = launch
        .primary_filter()
        .map(|(f, _)| f)
        .context("the launch file has no filter")?;
    let mut filters = Vec::new();
    let mut ports = Vec::new();
    // The primary filter first: its rows are the product's.
    let mut named = launch.filters();
    named.sort_by_key(|(f, _)| *f != primary);
    for (name, node) in named {
        let rx =
            bus.receiver::<wire::AttitudeEstimate>(Topic::Filter(name), qos::ATTITUDE_BUFFER)?;
        let end =
            bus.receiver::<wire::EndOfStream>(Topic::End(Stream::Filter(name)), qos::EVENT_BUFFER)?;
        rx.wait_for_publishers(1, timeout)?;
        end.wait_for_publishers(1, timeout)?;
        let files = if name == primary {
            ProductFiles::create_quicklook(&out, &launch, &epoch)?
        } else {
            ProductFiles::create_filter_quicklook(&out, &launch, &epoch, name.as_str())?
        };
        ports.push(FilterPorts { rx, end });
        let kind = if node.kind == NodeKind::Ekf {
            "ekf"
        } else {
            "external"
        };
        filters.push(FilterStream::new(
            name.as_str(),
            kind,
            FilterIntake::new(summary.epochs()),
            launch.splice.gaps.threshold_ns,
            summary.sibling(),
            files,
        ));
    }

    // The filter's estimates not yet matched with a definitive row of the same epoch: the
    // summary compares the two inside gaps (at most lag + step of mission time).
    let mut ekf_held: VecDeque<padstream::estimators::Estimate> = VecDeque::new();
    let mut base_rows: Vec<padstream::estimators::Estimate> = Vec::new();
    let c = launch.splice;
    let base = if smoothes {
        RowSource::Smoothed
    } else {
        RowSource::Ekf
    };
    let mut assembler = ProductAssembler::new(c.splice.post_margin_s + c.timeout_s, base);
    if sp.is_none() {
        assembler.on_release_all();
    }
    let mut counters = NodeCounters::default();
    // Rows are written as they are released: CSV and AEM from the stream.
    let mut files = ProductFiles::create(&out, &launch, &epoch)?;
    let mut rows: Vec<ProductRow> = Vec::new();
    let mut last = None;
    let mut last_smoothed = None;
    let mut smoothed_done = !smoothes;
    let (mut gaps_done, mut chunks_done) = (sp.is_none(), sp.is_none());
    let mut receipts = cli
        .node
        .open_latency_log("time_ns,wall_ns")
        .map_err(anyhow::Error::msg)?;
    let mut batch = Vec::new();
    let mut progress = Progress::default();
    let mut segments: HashMap<u64, SegmentBuilder> = HashMap::new();
    // Wall clock of each gap: when the EKF rows reached its end (the pipeline's mission time
    // passed the close), its rows' replacement span, when they were released for writing.
    let mut gap_end: HashMap<u64, i64> = HashMap::new();
    let mut closed_at: HashMap<u64, Instant> = HashMap::new();
    let mut until: HashMap<u64, i64> = HashMap::new();
    let mut latency: HashMap<u64, f64> = HashMap::new();
    let ws = WaitSet::new()?;
    // Paced, the node is awake when the primary filter's next row is due
    // (padstream_bus::cadence): that row's latency is the quicklook's.
    let speed = padstream_bus::args::speed(cli.node.speed.as_deref(), launch.speed)
        .map_err(anyhow::Error::msg)?;
    let mut cadence = Cadence::new(speed);
    // A filter silent this long (no heartbeat) is gone: the launcher's stall timeout, and
    // then some.
    let mut liveness = Liveness::new(&bus)?;
    let patience = Duration::from_secs_f64(cli.node.stall_timeout.max(1.0));
    let mut attached = Vec::new();
    for p in &ports {
        attached.extend([p.rx.attach(&ws)?, p.end.attach(&ws)?]);
    }
    if let Some((rows, end)) = &smoothed {
        attached.extend([rows.attach(&ws)?, end.attach(&ws)?]);
    }
    if let Some(sp) = &sp {
        attached.extend([
            sp.gap.attach(&ws)?,
            sp.gap_end.attach(&ws)?,
            sp.gap_mark.attach(&ws)?,
            sp.chunks.attach(&ws)?,
            sp.chunks_end.attach(&ws)?,
        ]);
    }
    loop {
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            // Stopped from outside (the launcher's grace period): what was released is
            // written out whole, and stays `*.partial`.
            for f in filters {
                f.finish()?;
            }
            let rows = files.finish()?;
            anyhow::bail!("stopped by a signal: {rows} rows flushed, the product is partial");
        }
        let mut busy = false;
        // End markers first: what was sent before them is queued, and is read below.
        let mut smoothed_ending = false;
        if let Some((_, end)) = &smoothed {
            smoothed_ending = !smoothed_done && end.try_receive()?.is_some();
        }
        if let Some(sp) = &sp {
            let gaps_ending = !gaps_done && sp.gap_end.try_receive()?.is_some();
            let chunks_ending = !chunks_done && sp.chunks_end.try_receive()?.is_some();
            while let Some(e) = sp.gap.try_receive()? {
                busy = true;
                counters.received += 1;
                match e.validate() {
                    Ok(()) => {
                        if e.kind != gap_kind::OPENED {
                            gap_end.insert(e.gap_id, e.end_ns);
                        }
                        assembler.on_gap_event(&e);
                    }
                    Err(err) => {
                        counters.rejected += 1;
                        tracing::warn!(seq = e.seq, "rejected gap event: {err}");
                    }
                }
            }
            while let Some(m) = sp.gap_mark.try_receive()? {
                counters.received += 1;
                assembler.on_release(MissionTime(m.time_ns));
            }
            while let Some(chunk) = sp.chunks.try_receive()? {
                busy = true;
                counters.received += 1;
                let builder = segments.entry(chunk.request_id).or_default();
                match builder.push(&chunk) {
                    Ok(Some(outcome)) => {
                        segments.remove(&chunk.request_id);
                        until.insert(outcome.gap_id, outcome.until.ns());
                        assembler.on_outcome(outcome);
                    }
                    Ok(None) => {}
                    Err(err) => {
                        counters.rejected += 1;
                        segments.remove(&chunk.request_id);
                        tracing::warn!(
                            request = chunk.request_id,
                            "rejected splice segment: {err}"
                        );
                    }
                }
            }
            if gaps_ending {
                gaps_done = true;
                assembler.on_release_all();
            }
            chunks_done |= chunks_ending;
        }
        liveness.refresh();
        for (k, (f, p)) in filters.iter_mut().zip(&ports).enumerate() {
            let log = receipts.as_mut().filter(|_| k == 0);
            let gone = liveness
                .silent_for(f.name.as_str())
                .is_some_and(|d| d > patience);
            let state = p.receive(f.done, gone, &mut batch, log)?;
            busy |= !batch.is_empty() || (state != StreamState::Open && !f.done);
            f.take(&batch, state)?;
            if k > 0 {
                continue;
            }
            if let (Some(c), Some(row)) = (&mut cadence, f.rows.last()) {
                c.arrived(row.estimate.time.ns(), wall_ns());
            }
            for row in &f.rows {
                last = Some(row.estimate.time.ns());
                assembler.on_filter_time(row.estimate.time);
                ekf_held.push_back(row.estimate);
                if !smoothes {
                    // The plug-in's rows are the product's (flagged epochs included).
                    assembler.on_row(ProductRow {
                        estimate: row.estimate,
                        source: match row.source {
                            RowSource::Lost(_) => row.source,
                            _ => RowSource::Ekf,
                        },
                    });
                }
            }
        }
        while let Some(m) = smoothed
            .as_ref()
            .map(|(rows, _)| rows.try_receive())
            .transpose()?
            .flatten()
        {
            busy = true;
            counters.received += 1;
            match m
                .validate(last_smoothed)
                .ok()
                .and_then(|()| estimate_from_wire(&m))
            {
                Some(e) => {
                    last_smoothed = Some(m.time_ns);
                    assembler.on_estimate(e);
                }
                None => {
                    counters.rejected += 1;
                    tracing::warn!(seq = m.seq, "rejected smoothed estimate");
                }
            }
        }
        smoothed_done |= smoothed_ending;
        let filters_done = filters.iter().all(|f| f.done);
        let health = bus.health();
        if let Some(t) = last {
            health.progress(t);
        }
        health.counters(&with_filters(&counters, &filters));
        if filters_done && smoothed_done && gaps_done && chunks_done {
            health.ended();
        }
        if let Some(t) = last {
            for (gap, end) in &gap_end {
                if t >= *end {
                    closed_at.entry(*gap).or_insert_with(Instant::now);
                }
            }
        }
        let finished = filters_done && smoothed_done && gaps_done && chunks_done;
        if finished {
            assembler.finish();
        }
        rows.clear();
        base_rows.clear();
        assembler.drain_with_ekf(&mut rows, &mut |e| base_rows.push(*e));
        if !rows.is_empty() {
            let bounds = assembler.gap_bounds();
            for (row, base) in rows.iter().zip(&base_rows) {
                let t = row.estimate.time;
                while ekf_held.front().is_some_and(|e| e.time < t) {
                    ekf_held.pop_front();
                }
                let ekf = ekf_held.front().filter(|e| e.time == t).unwrap_or(base);
                summary.on_row(row, ekf, &bounds);
            }
            ekf_held.release_excess();
        }
        files.push(&rows)?;
        if let Some(t) = last {
            progress.report(t);
        }
        if let Some(t) = rows.last().map(|r| r.estimate.time.ns()) {
            for (gap, u) in &until {
                if !latency.contains_key(gap)
                    && (t.saturating_add(1) >= *u || finished)
                    && let Some(at) = closed_at.get(gap)
                {
                    latency.insert(*gap, at.elapsed().as_secs_f64());
                }
            }
        }
        if finished {
            break;
        }
        // The wake-ups are consumed here, once the rows they brought are in (the receipts
        // logged): then the queues are drained again before any wait.
        busy |= clear_wakeups(&ports, smoothed.as_ref(), sp.as_ref());
        if !busy {
            // The longest an idle node sleeps without a wake-up (they can be lost harmlessly).
            let due = cadence.as_ref().and_then(Cadence::next_due);
            if ws.wait_due(Duration::from_millis(10), due, || {
                ports.first().is_some_and(|p| p.rx.has_data())
            })? && let Some(c) = &mut cadence
            {
                c.late();
            }
        }
    }
    drop(attached);
    let counters = with_filters(&counters, &filters);
    let mut reports = serde_json::Map::new();
    for f in &filters {
        reports.insert(f.name.clone(), f.report(f.name == primary.as_str()));
    }
    let quicklook = filters.remove(0);
    let quick_summary = quicklook.summary.clone();
    quicklook.finish()?;
    for f in filters {
        f.finish()?;
    }
    let mut counters = counters;
    counters.published = files.finish()? as u64;
    let mut gaps = Vec::new();
    if sp.is_some() {
        gaps = assembler.summaries();
        for g in &mut gaps {
            g.latency_wall_s = latency.get(&g.id).copied();
            tracing::info!(gap = g.id, cause = %g.cause, spliced = g.spliced_rows, degraded = g.degraded_rows, latency_wall_s = ?g.latency_wall_s, "gap in the product");
        }
        let path = padstream::nodes::run_outputs::partial(&out, GAPS_FILE);
        std::fs::write(&path, serde_json::to_string_pretty(&gaps)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(r) = receipts {
        r.finish().map_err(anyhow::Error::msg)?;
    }
    // The launcher adds the nodes' counters and its supervision record, and commits it.
    let tuning = launch_tuning(&launch)?;
    let mut summary = summary.finish(
        &launch,
        &tuning,
        &gaps,
        serde_json::Value::Null,
        serde_json::Value::Null,
        &quick_summary,
    );
    summary["filters"] = reports.into();
    summary["primary"] = primary.as_str().into();
    println!("{}", serde_json::json!({ "summary": summary }));
    println!("{}", counters.json_line("product"));
    Ok(())
}

/// The node's counters with every filter stream's messages in them.
fn with_filters(counters: &NodeCounters, filters: &[FilterStream]) -> NodeCounters {
    let mut c = *counters;
    for f in filters {
        c.received += f.intake.received;
        c.rejected += f.intake.rejected_total();
    }
    c
}

/// The launcher's progress bar reads `{"progress_ns": …}` lines (mission time written); a few
/// per second are enough.
#[derive(Default)]
struct Progress {
    last: Option<Instant>,
}

impl Progress {
    fn report(&mut self, mission_ns: i64) {
        if self
            .last
            .is_none_or(|t| t.elapsed() > Duration::from_millis(200))
        {
            println!("{{\"progress_ns\":{mission_ns}}}");
            self.last = Some(Instant::now());
        }
    }
}
