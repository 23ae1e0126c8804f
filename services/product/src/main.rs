//! `padstream-product`: the sink. Subscribes to `<prefix>/attitude/ekf` and its end, validates
//! every estimate, and writes the product file (`product.csv`, the same writer as
//! `padstream run --offline`) to the run's output directory.

use std::time::Duration;

use clap::Parser;
use padstream::launch::Launch;
use padstream::pipeline::{PRODUCT_FILE, source_epoch, write_run_product};
use padstream::wire::estimate_from_wire;
use padstream_bus::args::NodeArgs;
use padstream_bus::{Bus, NodeCounters};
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
    loop {
        let mut busy = false;
        while let Some(m) = rx.try_receive()? {
            busy = true;
            counters.received += 1;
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
        if ended {
            break;
        }
        if end.try_receive()?.is_some() {
            // One more pass: estimates sent before the end marker may still be queued.
            ended = true;
            continue;
        }
        if !busy {
            std::thread::sleep(Duration::from_micros(50));
        }
    }
    let out = cli.node.out.clone().unwrap_or_else(|| launch.out.clone());
    std::fs::create_dir_all(&out)?;
    // The epoch label of the source, as the offline run writes it.
    let epoch = source_epoch(&launch)?;
    counters.published =
        write_run_product(&out.join(PRODUCT_FILE), &launch, &epoch, &estimates)? as u64;
    println!("{}", counters.json_line("product"));
    Ok(())
}
