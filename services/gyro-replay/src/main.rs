//! `padstream-gyro-replay`: publishes the run's gyro samples on `<prefix>/gyro`, paced by
//! mission time, then an end of stream on `<prefix>/gyro/end`. A gyro package's samples arrive
//! here already combined to the body frame; each change of the gyros in use is logged.

use padstream::nodes::message_conversions::gyro_to_wire;
use padstream_messages::topics::{Stream, Topic, qos};

fn main() -> anyhow::Result<()> {
    padstream_bus::replay_node(
        "gyro-replay",
        Topic::Gyro,
        Stream::Gyro,
        qos::GYRO_BUFFER,
        padstream_bus::Pick::Whole(|d| {
            // A gyro package's changes of the gyros in use are this node's to report.
            for s in &d.gyro_switches {
                tracing::warn!("gyro axes in use changed: {s}");
            }
            d.gyro.iter().map(gyro_to_wire).collect()
        }),
        padstream::formats::recording::Recording::gyro,
        false,
    )
    .map_err(anyhow::Error::msg)
}
