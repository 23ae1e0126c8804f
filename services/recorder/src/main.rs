//! `padstream-recorder`: subscribes to every topic of the run (the sensor streams, the EKF's
//! estimates and, in a splicing run, the gap events and spliced chunks, with their watermarks
//! and ends) and writes each message as it arrives to one recording (`padstream::formats::recording`).
//! `padstream replay FILE` republishes the sensor streams of it.

use std::fmt::Debug;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use iceoryx2::prelude::ZeroCopySend;
use padstream::formats::bounded_read::{SMALL_FILE_LIMIT, read_small_text};
use padstream::formats::recording::{Header, Message, Recorder, recorded_topics};
use padstream::launch::pin_tuning;
use padstream::nodes::one_process::{launch_tuning, source_epoch};
use padstream_bus::args::NodeArgs;
use padstream_bus::{Bus, NodeCounters, Receiver, WaitGuard, WaitSet};
use padstream_messages::topics::{FilterName, Stream, Topic, qos};
use padstream_messages::wire;

/// The recording's file name in the run's output directory (unless `--file` is given).
const RECORDING_FILE: &str = "recording.padrec";

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
    /// Write the recording here instead of `<out>/recording.padrec`.
    #[arg(long)]
    file: Option<PathBuf>,
}

/// One subscription: its topic index in the recording and how its messages are wrapped.
struct Tap<T: Debug + ZeroCopySend + Copy + 'static> {
    rx: Receiver<T>,
    index: usize,
    wrap: fn(T) -> Message,
}

/// A subscription of any message type, as the loop sees it.
trait Drain {
    /// Records what is queued; returns how many messages.
    fn drain(&self, rec: &mut Recorder, counters: &mut NodeCounters) -> anyhow::Result<u64>;
    /// Waits for the topic's publisher and announces this subscriber to it.
    fn connect(&self, timeout: Duration) -> anyhow::Result<()>;
    /// Attaches the topic's data event to `ws`.
    fn attach<'w, 'a>(&'a self, ws: &'w WaitSet) -> anyhow::Result<WaitGuard<'w, 'a>>;
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Drain for Tap<T> {
    fn drain(&self, rec: &mut Recorder, counters: &mut NodeCounters) -> anyhow::Result<u64> {
        let mut n = 0;
        self.rx.clear_wakeups();
        while let Some(m) = self.rx.try_receive()? {
            counters.received += 1;
            rec.record(self.index, (self.wrap)(m))?;
            counters.published += 1;
            n += 1;
        }
        Ok(n)
    }

    fn connect(&self, timeout: Duration) -> anyhow::Result<()> {
        Ok(self.rx.wait_for_publishers(1, timeout)?)
    }

    fn attach<'w, 'a>(&'a self, ws: &'w WaitSet) -> anyhow::Result<WaitGuard<'w, 'a>> {
        Ok(self.rx.attach(ws)?)
    }
}

fn tap<T: Debug + ZeroCopySend + Copy + 'static>(
    bus: &Bus,
    topics: &[(Topic, &str)],
    topic: Topic,
    buffer: usize,
    wrap: fn(T) -> Message,
) -> anyhow::Result<Box<dyn Drain>> {
    let index = topics
        .iter()
        .position(|(t, _)| *t == topic)
        .with_context(|| format!("topic `{}` is not recorded", topic.suffix()))?;
    Ok(Box::new(Tap {
        rx: bus.receiver(topic, buffer)?,
        index,
        wrap,
    }))
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (launch, bus) = cli.node.start("recorder").map_err(anyhow::Error::msg)?;
    let filters: Vec<FilterName> = launch.filters().into_iter().map(|(f, _)| f).collect();
    let topics = recorded_topics(launch.splices(), launch.smoothes(), &filters);
    let t = &topics;
    let e = qos::EVENT_BUFFER;
    let end = |m: wire::EndOfStream| Message::End(m);
    let mark = |m: wire::Watermark| Message::Watermark(m);
    // Each stream's end marker, and the data topics.
    let mut ends = vec![
        tap(&bus, t, Topic::End(Stream::Gyro), e, end)?,
        tap(&bus, t, Topic::End(Stream::Star), e, end)?,
    ];
    let mut data = vec![
        tap(&bus, t, Topic::Gyro, qos::GYRO_BUFFER, Message::Gyro)?,
        tap(&bus, t, Topic::Star, qos::STAR_BUFFER, Message::Star)?,
        tap(&bus, t, Topic::Watermark(Stream::Star), e, mark)?,
    ];
    let mut estimates: Vec<Stream> = filters.iter().map(|f| Stream::Filter(*f)).collect();
    if launch.smoothes() {
        estimates.push(Stream::AttitudeSmoothed);
    }
    for stream in estimates {
        let topic = match stream {
            Stream::Filter(f) => Topic::Filter(f),
            _ => Topic::AttitudeSmoothed,
        };
        ends.push(tap(&bus, t, Topic::End(stream), e, end)?);
        data.push(tap(
            &bus,
            t,
            topic,
            qos::ATTITUDE_BUFFER,
            Message::Estimate,
        )?);
    }
    if launch.splices() {
        ends.push(tap(&bus, t, Topic::End(Stream::Gap), e, end)?);
        ends.push(tap(&bus, t, Topic::End(Stream::Splice), e, end)?);
        data.push(tap(&bus, t, Topic::Gap, e, Message::Gap)?);
        data.push(tap(&bus, t, Topic::Watermark(Stream::Gap), e, mark)?);
        data.push(tap(
            &bus,
            t,
            Topic::AttitudeSplice,
            qos::SPLICE_BUFFER,
            |c| Message::Chunk(Box::new(c)),
        )?);
    }

    let out = cli.node.out.clone().unwrap_or_else(|| launch.out.clone());
    let path = cli.file.clone().unwrap_or_else(|| out.join(RECORDING_FILE));
    let launch_text = read_small_text(&cli.node.launch, SMALL_FILE_LIMIT)
        .with_context(|| format!("reading {}", cli.node.launch.display()))?;
    let launch_text = pin_tuning(&launch_text, &launch_tuning(&launch)?.values)
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("{}: writing its tuning inline", cli.node.launch.display()))?;
    let header = Header {
        launch_path: cli.node.launch.display().to_string(),
        launch_text,
        epoch: source_epoch(&launch)?,
        topics: topics
            .iter()
            .map(|(t, n)| (t.suffix().to_string(), n.to_string()))
            .collect(),
    };
    // Written under a temporary name and renamed when every stream has ended: a recorder
    // that dies leaves `<file>.partial`, never a recording that looks whole.
    let writing = PathBuf::from(format!("{}.partial", path.display()));
    let mut rec = Recorder::create(&writing, &header)?;

    // Subscribed to everything before a publisher sends (the launcher starts the recorder
    // with the consumers); each publisher waits for this announcement.
    let timeout = cli.node.timeout();
    for tap in ends.iter().chain(&data) {
        tap.connect(timeout)?;
    }
    let ws = WaitSet::new()?;
    let guards = ends
        .iter()
        .chain(&data)
        .map(|tap| tap.attach(&ws))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut counters = NodeCounters::default();
    let mut ended = vec![false; ends.len()];
    loop {
        // End markers first: what was sent before them is queued and recorded just after.
        for (tap, done) in ends.iter().zip(&mut ended) {
            if tap.drain(&mut rec, &mut counters)? > 0 {
                *done = true;
            }
        }
        let mut busy = 0;
        for tap in &data {
            busy += tap.drain(&mut rec, &mut counters)?;
        }
        bus.health().counters(&counters);
        if ended.iter().all(|&d| d) {
            break;
        }
        if busy == 0 {
            ws.wait(Duration::from_millis(10))?;
        }
    }
    drop(guards);
    let counts = rec.finish()?;
    std::fs::rename(&writing, &path)
        .with_context(|| format!("renaming {} into place", writing.display()))?;
    tracing::info!(file = %path.display(), messages = counts.iter().sum::<u64>(), "recording written");
    println!("{}", counters.json_line("recorder"));
    Ok(())
}
