//! `padstream-product`: the sink. Subscribes to `<prefix>/attitude/ekf` and its end, validates
//! every estimate, and writes the product file (`product.csv`, the same writer as
//! `padstream run --offline`) to the run's output directory.

use std::time::{Duration, Instant, SystemTime};

use clap::Parser;
use padstream::launch::Launch;
use padstream::pipeline::{PRODUCT_FILE, source_epoch, write_run_product};
use padstream::wire::estimate_from_wire;
use padstream_bus::args::NodeArgs;
use padstream_bus::{Bus, NodeCounters, WaitSet};
use padstream_messages::topics::{RunPrefix, Stream, Topic, qos};
use padstream_messages::wire;

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let launch = Launch::from_file(&cli.node.launch)?;
    let prefix = RunPrefix::new(&cli.node.prefix)?;
    let bus = Bus::join(&prefix, "product")?;
    let rx = bus.receiver::<wire::AttitudeEstimate>(Topic::AttitudeEkf, qos::ATTITUDE_BUFFER)?;
    let end =
        bus.receiver::<wire::EndOfStream>(Topic::End(Stream::AttitudeEkf), qos::EVENT_BUFFER)?;
    rx.wait_for_publishers(1, cli.node.timeout())?;
    end.wait_for_publishers(1, cli.node.timeout())?;
    let mut counters = NodeCounters::default();
    let mut estimates = Vec::new();
    let mut last = None;
    let mut ended = false;
    let mut receipts = Vec::new();
    let mut progress = Progress::default();
    let ws = WaitSet::new()?;
    let _attached = [rx.attach(&ws)?, end.attach(&ws)?];
    loop {
        let mut busy = false;
        rx.clear_wakeups();
        end.clear_wakeups();
        while let Some(m) = rx.try_receive()? {
            busy = true;
            counters.received += 1;
            if cli.node.latency_log.is_some() {
                receipts.push((m.time_ns, unix_ns()));
            }
            match m.validate(last).ok().and_then(|()| estimate_from_wire(&m)) {
                Some(e) => {
                    last = Some(m.time_ns);
                    estimates.push(e);
                }
                None => {
                    counters.rejected += 1;
                    tracing::warn!(seq = m.seq, "rejected estimate");
                }
            }
        }
        if let Some(t) = last {
            progress.report(t);
        }
        if ended {
            break;
        }
        if end.try_receive()?.is_some() {
            // One more pass: estimates sent before the end marker may still be queued.
            ended = true;
            continue;
        }
        if !busy {
            // The longest an idle node sleeps without a wake-up (they can be lost harmlessly).
            ws.wait(Duration::from_millis(10))?;
        }
    }
    let out = cli.node.out.clone().unwrap_or_else(|| launch.out.clone());
    std::fs::create_dir_all(&out)?;
    // The epoch label of the source, as the offline run writes it.
    let epoch = source_epoch(&launch)?;
    counters.published =
        write_run_product(&out.join(PRODUCT_FILE), &launch, &epoch, &estimates)? as u64;
    if let Some(path) = &cli.node.latency_log {
        write_receipts(path, &receipts)?;
    }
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

/// The receive log `time_ns,wall_ns` (see `padstream::latency`).
fn write_receipts(path: &std::path::Path, receipts: &[(i64, i64)]) -> anyhow::Result<()> {
    use anyhow::Context;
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
