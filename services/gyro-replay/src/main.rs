//! `padstream-gyro-replay`: publishes the run's gyro samples on `<prefix>/gyro`, paced by
//! mission time, then an end of stream.

use anyhow::Context;
use clap::Parser;
use padstream::launch::Launch;
use padstream::pipeline::load_source;
use padstream::wire::gyro_to_wire;
use padstream_bus::args::NodeArgs;
use padstream_bus::{Bus, ReplaySettings, replay};
use padstream_messages::topics::{RunPrefix, Stream, Topic, qos};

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
    let speed = padstream_bus::args::speed(cli.node.speed.as_deref(), launch.speed)
        .map_err(anyhow::Error::msg)?;
    let prefix = RunPrefix::new(&cli.node.prefix)?;
    let bus = Bus::join(&prefix, "gyro-replay")?;
    let data = bus.sender(Topic::Gyro, qos::GYRO_BUFFER)?;
    let end = bus.sender(Topic::End(Stream::Gyro), qos::EVENT_BUFFER)?;
    let (source, _) = load_source(&launch).context("loading the run's telemetry")?;
    let messages: Vec<_> = source.gyro.iter().map(gyro_to_wire).collect();
    let counters = replay(
        &data,
        &end,
        &messages,
        |m| m.time_ns,
        |m| m.seq,
        &ReplaySettings {
            speed,
            consumers: cli.node.consumers,
            timeout: cli.node.timeout(),
        },
    )?;
    println!("{}", counters.json_line("gyro-replay"));
    Ok(())
}
