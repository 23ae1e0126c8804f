//! `padstream-gyro-replay`: publishes the run's gyro samples on `<prefix>/gyro`, paced by
//! mission time, then an end of stream on `<prefix>/gyro/end`.

use padstream::wire::gyro_to_wire;
use padstream_messages::topics::{Stream, Topic, qos};

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .init();
    padstream_bus::replay_node(
        "gyro-replay",
        Topic::Gyro,
        Stream::Gyro,
        qos::GYRO_BUFFER,
        |d| d.gyro.iter().map(gyro_to_wire).collect(),
        padstream::recording::Recording::gyro,
        false,
    )
    .map_err(anyhow::Error::msg)
}
