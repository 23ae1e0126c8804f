//! `padstream-product`: the sink. Subscribes to `<prefix>/attitude/ekf` and its end, validates
//! every estimate, and writes the product files (`product.csv` and the CCSDS AEM `product.aem`,
//! the same writer as `padstream run --offline`) to the run's output directory as rows are
//! released.

use std::time::{Duration, Instant, SystemTime};

use clap::Parser;
use std::collections::{HashMap, VecDeque};

use anyhow::Context;
use padstream::nodes::message_conversions::estimate_from_wire;
use padstream::nodes::one_process::{launch_tuning, load_source_reported, source_epoch};
use padstream::nodes::product_assembly::{ProductAssembler, SegmentBuilder};
use padstream::nodes::product_files::ProductFiles;
use padstream::nodes::quicklook::Quicklook;
use padstream::nodes::run_outputs::GAPS_FILE;
use padstream::nodes::run_summary::{SourceFacts, SummaryBuilder};
use padstream::offline::{ProductRow, Source as RowSource};
use padstream::time::MissionTime;
use padstream_bus::args::NodeArgs;
use padstream_bus::{NodeCounters, Receiver, WaitSet};
use padstream_messages::topics::{Stream, Topic, qos};
use padstream_messages::wire::{self, gap_kind};

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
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
        let (data, _, inputs) = load_source_reported(&quiet)?;
        SourceFacts::of(&data, inputs)
    };
    bus.health().busy(false);
    let rx = bus.receiver::<wire::AttitudeEstimate>(Topic::AttitudeEkf, qos::ATTITUDE_BUFFER)?;
    let end =
        bus.receiver::<wire::EndOfStream>(Topic::End(Stream::AttitudeEkf), qos::EVENT_BUFFER)?;
    let smoothed_rx =
        bus.receiver::<wire::AttitudeEstimate>(Topic::AttitudeSmoothed, qos::ATTITUDE_BUFFER)?;
    let smoothed_end =
        bus.receiver::<wire::EndOfStream>(Topic::End(Stream::AttitudeSmoothed), qos::EVENT_BUFFER)?;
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
    rx.wait_for_publishers(1, timeout)?;
    end.wait_for_publishers(1, timeout)?;
    smoothed_rx.wait_for_publishers(1, timeout)?;
    smoothed_end.wait_for_publishers(1, timeout)?;
    let mut summary = SummaryBuilder::new(facts);
    let mut quick_summary = summary.sibling();
    let mut quicklook = Quicklook::new(launch.splice.gaps.threshold_ns);
    // The filter's estimates not yet matched with a definitive row of the same epoch: the
    // summary compares the two inside gaps (at most lag + step of mission time).
    let mut ekf_held: VecDeque<padstream::estimators::Estimate> = VecDeque::new();
    let mut base_rows: Vec<padstream::estimators::Estimate> = Vec::new();
    let c = launch.splice;
    let mut assembler =
        ProductAssembler::new(c.splice.post_margin_s + c.timeout_s, RowSource::Smoothed);
    if sp.is_none() {
        assembler.on_release_all();
    }
    let mut counters = NodeCounters::default();
    let out = cli.node.out.clone().unwrap_or_else(|| launch.out.clone());
    // The epoch label of the source, as the offline run writes it.
    let epoch = source_epoch(&launch)?;
    // Rows are written as they are released: CSV and AEM from the stream.
    let mut files = ProductFiles::create(&out, &launch, &epoch)?;
    let mut quick_files = ProductFiles::create_quicklook(&out, &launch, &epoch)?;
    let mut rows: Vec<ProductRow> = Vec::new();
    let mut quick_rows: Vec<ProductRow> = Vec::new();
    let mut last = None;
    let mut last_smoothed = None;
    let mut smoothed_done = false;
    let (mut ekf_done, mut gaps_done, mut chunks_done) = (false, sp.is_none(), sp.is_none());
    let mut receipts = Vec::new();
    let mut progress = Progress::default();
    let mut segments: HashMap<u64, SegmentBuilder> = HashMap::new();
    // Wall clock of each gap: when the EKF rows reached its end (the pipeline's mission time
    // passed the close), its rows' replacement span, when they were released for writing.
    let mut gap_end: HashMap<u64, i64> = HashMap::new();
    let mut closed_at: HashMap<u64, Instant> = HashMap::new();
    let mut until: HashMap<u64, i64> = HashMap::new();
    let mut latency: HashMap<u64, f64> = HashMap::new();
    let ws = WaitSet::new()?;
    let mut attached = vec![
        rx.attach(&ws)?,
        end.attach(&ws)?,
        smoothed_rx.attach(&ws)?,
        smoothed_end.attach(&ws)?,
    ];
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
            quick_files.finish()?;
            let rows = files.finish()?;
            anyhow::bail!("stopped by a signal: {rows} rows flushed, the product is partial");
        }
        let mut busy = false;
        rx.clear_wakeups();
        end.clear_wakeups();
        smoothed_rx.clear_wakeups();
        smoothed_end.clear_wakeups();
        // End markers first: what was sent before them is queued, and is read below.
        let ekf_ending = !ekf_done && end.try_receive()?.is_some();
        let smoothed_ending = !smoothed_done && smoothed_end.try_receive()?.is_some();
        if let Some(sp) = &sp {
            sp.gap.clear_wakeups();
            sp.chunks.clear_wakeups();
            sp.gap_end.clear_wakeups();
            sp.gap_mark.clear_wakeups();
            sp.chunks_end.clear_wakeups();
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
        quick_rows.clear();
        while let Some(m) = rx.try_receive()? {
            busy = true;
            counters.received += 1;
            if cli.node.latency_log.is_some() {
                receipts.push((m.time_ns, unix_ns()));
            }
            match m.validate(last).ok().and_then(|()| estimate_from_wire(&m)) {
                Some(e) => {
                    last = Some(m.time_ns);
                    quick_rows.push(quicklook.row(&e));
                    assembler.on_filter_time(e.time);
                    ekf_held.push_back(e);
                }
                None => {
                    counters.rejected += 1;
                    tracing::warn!(seq = m.seq, "rejected estimate");
                }
            }
        }
        for row in &quick_rows {
            quick_summary.on_row(row, &row.estimate, &[]);
        }
        quick_files.push(&quick_rows)?;
        if !quick_rows.is_empty() {
            // A near-real-time consumer reads the growing file: it gets each batch at once.
            quick_files.flush()?;
        }
        while let Some(m) = smoothed_rx.try_receive()? {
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
        ekf_done |= ekf_ending;
        smoothed_done |= smoothed_ending;
        let health = bus.health();
        if let Some(t) = last {
            health.progress(t);
        }
        health.counters(&counters);
        if ekf_done && smoothed_done && gaps_done && chunks_done {
            health.ended();
        }
        if let Some(t) = last {
            for (gap, end) in &gap_end {
                if t >= *end {
                    closed_at.entry(*gap).or_insert_with(Instant::now);
                }
            }
        }
        let finished = ekf_done && smoothed_done && gaps_done && chunks_done;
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
        if !busy {
            // The longest an idle node sleeps without a wake-up (they can be lost harmlessly).
            ws.wait(Duration::from_millis(10))?;
        }
    }
    drop(attached);
    quick_files.finish()?;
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
    if let Some(path) = &cli.node.latency_log {
        write_receipts(path, &receipts)?;
    }
    // The launcher adds the nodes' counters and its supervision record, and commits it.
    let tuning = launch_tuning(&launch)?;
    let summary = summary.finish(
        &launch,
        &tuning,
        &gaps,
        serde_json::Value::Null,
        serde_json::Value::Null,
        &quick_summary,
    );
    println!("{}", serde_json::json!({ "summary": summary }));
    println!("{}", counters.json_line("product"));
    Ok(())
}

fn unix_ns() -> i64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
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

/// The receive log `time_ns,wall_ns` (see `padstream::nodes::latency`).
fn write_receipts(path: &std::path::Path, receipts: &[(i64, i64)]) -> anyhow::Result<()> {
    use std::io::Write;
    let write = || -> std::io::Result<()> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(w, "time_ns,wall_ns")?;
        for (t, wall) in receipts {
            writeln!(w, "{t},{wall}")?;
        }
        w.flush()
    };
    write().with_context(|| format!("writing the latency log {}", path.display()))
}
