//! `padstream-star-replay`: publishes the run's star-tracker frames on `<prefix>/star`, paced by
//! mission time, then an end of stream on `<prefix>/star/end`.

use padstream::wire::star_to_wire;
use padstream_messages::topics::{Stream, Topic, qos};

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .init();
    padstream_bus::replay_node(
        "star-replay",
        Topic::Star,
        Stream::Star,
        qos::STAR_BUFFER,
        |d| d.stars.iter().map(star_to_wire).collect(),
        |m| m.time_ns,
        |m| m.seq,
    )
    .map_err(anyhow::Error::msg)
}
