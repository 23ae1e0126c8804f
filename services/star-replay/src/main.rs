//! `padstream-star-replay`: publishes the run's star-tracker frames on `<prefix>/star`, paced by
//! mission time, with a watermark on `<prefix>/star/watermark` at every gyro period between
//! frames, then an end of stream on `<prefix>/star/end`. Star-vector sources (a `form = vectors`
//! file, a scenario with `[star.tracker]`) reach it already solved by QUEST as the run's
//! telemetry is loaded: the frames carry the QUEST attitude, per-axis sigma and star count.

use padstream::nodes::message_conversions::star_to_wire;
use padstream_messages::topics::{Stream, Topic, qos};

fn main() -> anyhow::Result<()> {
    padstream_bus::replay_node(
        "star-replay",
        Topic::Star,
        Stream::Star,
        qos::STAR_BUFFER,
        padstream_bus::Pick::Facts(|f| f.stars.iter().map(star_to_wire).collect()),
        padstream::formats::recording::Recording::stars,
        true,
    )
    .map_err(anyhow::Error::msg)
}
