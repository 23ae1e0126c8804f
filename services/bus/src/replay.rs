//! Replaying a run's telemetry onto the bus, paced by mission time. Wall-clock pacing lives
//! here and only here: the numbers downstream depend on mission time alone.
//!
//! A message is sent when it would exist on board: a gyro sample covering `[t, t + Δ)` at
//! `t + Δ`, a star frame at its time of validity. All replays of a run map mission time to the
//! same wall clock (`--wall-start`, set by the launcher), so at 1× the streams arrive together
//! as they would from the spacecraft. Between its frames a paced star replay publishes a
//! [`Watermark`] at every gyro period, so the filter finishes each gyro epoch as soon as its
//! interval is covered instead of waiting for the next frame.

use crate::latency_log::LatencyLog;
use std::fmt::Debug;
use std::time::{Duration, SystemTime};

use iceoryx2::prelude::ZeroCopySend;
use padstream::launch::Speed;
use padstream_messages::topics::{Stream, Topic, qos};
use padstream_messages::wire::{EndOfStream, GyroSample, StarFrame, Watermark};

use crate::{BusError, NodeCounters, Sender, args};

/// A message a replay can pace.
pub trait Replayed: Debug + ZeroCopySend + Copy + 'static {
    /// Its time stamp, mission time, ns.
    fn time_ns(&self) -> i64;
    /// When it exists on board, mission time, ns.
    fn available_ns(&self) -> i64;
    /// Its sequence number.
    fn seq(&self) -> u64;
}

impl Replayed for GyroSample {
    fn time_ns(&self) -> i64 {
        self.time_ns
    }
    /// The end of the interval: the increment is known only then.
    fn available_ns(&self) -> i64 {
        self.time_ns.saturating_add(self.interval_ns)
    }
    fn seq(&self) -> u64 {
        self.seq
    }
}

impl Replayed for StarFrame {
    fn time_ns(&self) -> i64 {
        self.time_ns
    }
    fn available_ns(&self) -> i64 {
        self.time_ns
    }
    fn seq(&self) -> u64 {
        self.seq
    }
}

/// How a replay runs.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplaySettings {
    /// Pace: max, or a factor of real time.
    pub speed: Speed,
    /// Connected subscribers to wait for before sending.
    pub consumers: usize,
    /// How long to wait for them.
    pub timeout: Duration,
    /// The mission time (ns) replayed at `wall_start`: the run's first gyro epoch.
    pub origin_ns: i64,
    /// The wall-clock time of `origin_ns`; `None`: when the subscribers are connected.
    pub wall_start: Option<SystemTime>,
    /// Mission-time period of the watermarks between messages (the gyro period), if any.
    pub watermark_period_ns: Option<i64>,
}

/// What a replay did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReplayReport {
    /// The counters.
    pub counters: NodeCounters,
    /// Watermarks published.
    pub watermarks: u64,
    /// How late the first send was after `wall_start` (a node that became ready late).
    pub late_start: Duration,
}

/// The last part of a wait is spent yielding rather than sleeping: a sleep overshoots by its
/// wake-up (the nodes' timer slack is 1 µs, `args::TIMER_SLACK_NS`; a VM's wake-up from idle
/// takes tens of µs), and the replays of a run must send what is due at the same instant
/// together (a gyro sample and the star watermark that releases it). It was 200 µs with the
/// default 50 µs slack: at 100× a gyro sample and a watermark are due every 1 ms, so the two
/// replays spun 40 % of a core, and `perf sched` showed the filter node runnable behind them for
/// up to 4 ms.
const SPIN: Duration = Duration::from_micros(60);

/// Waits until `due` (wall clock); returns at once if it has passed.
fn sleep_until(due: SystemTime) {
    if let Ok(wait) = due.duration_since(SystemTime::now()) {
        if let Some(sleep) = wait.checked_sub(SPIN) {
            std::thread::sleep(sleep);
        }
        while SystemTime::now() < due {
            std::thread::yield_now();
        }
    }
}

/// Publishes `messages` (in mission-time order) on `data`, paced by `settings`, with watermarks
/// on `watermark` between them, then an `EndOfStream` on `end`; first waits until
/// `settings.consumers` subscribers of each are connected. Each send is recorded in `log`, if
/// given (a log that cannot be written is reported once and then left).
pub fn replay<T: Replayed>(
    data: &Sender<T>,
    end: &Sender<EndOfStream>,
    watermark: Option<&Sender<Watermark>>,
    messages: &[T],
    settings: &ReplaySettings,
    mut log: Option<&mut LatencyLog>,
) -> Result<ReplayReport, BusError> {
    data.wait_for_subscribers(settings.consumers, settings.timeout)?;
    end.wait_for_subscribers(settings.consumers, settings.timeout)?;
    if let Some(w) = watermark {
        w.wait_for_subscribers(settings.consumers, settings.timeout)?;
    }
    let mut report = ReplayReport::default();
    let wall_start = settings.wall_start.unwrap_or_else(SystemTime::now);
    report.late_start = SystemTime::now()
        .duration_since(wall_start)
        .unwrap_or_default();
    let factor = match settings.speed {
        Speed::Max => None,
        Speed::Factor(f) => Some(f),
    };
    let wall_of = |mission_ns: i64| {
        let f = factor.unwrap_or(1.0);
        wall_start
            + Duration::from_secs_f64(
                ((mission_ns - settings.origin_ns) as f64 * 1e-9 / f).max(0.0),
            )
    };
    // Watermarks only help a paced run: at `max` the frames themselves come fast enough.
    let period = settings
        .watermark_period_ns
        .filter(|&p| p > 0 && factor.is_some());
    let mut next_mark = settings.origin_ns;
    for m in messages {
        if factor.is_some() {
            let due = m.available_ns();
            if let (Some(p), Some(w)) = (period, watermark) {
                // Every message before `m` is sent, so each mark up to `m`'s time is true.
                while next_mark <= m.time_ns() {
                    sleep_until(wall_of(next_mark));
                    w.send(Watermark {
                        time_ns: next_mark,
                        seq: report.watermarks,
                    })?;
                    report.watermarks += 1;
                    next_mark += p;
                }
            }
            sleep_until(wall_of(due));
        }
        // The latency starts when the sample is available, just before it is sent.
        let available = log.is_some().then(crate::latency_log::wall_ns);
        match data.send(*m) {
            Ok(_) => report.counters.published += 1,
            Err(e) => {
                report.counters.dropped += 1;
                tracing::error!("{e}");
            }
        }
        data.health.counters(&report.counters);
        data.health.progress(m.time_ns());
        if let Some(l) = log.as_deref_mut()
            && let Err(e) = l.record(format_args!(
                "{},{},{}",
                m.seq(),
                m.time_ns(),
                available.unwrap_or(0)
            ))
        {
            tracing::error!("latency log: {e}; no longer logged");
            log = None;
        }
    }
    data.health.ended();
    let last = messages.last();
    end.send(EndOfStream {
        messages: report.counters.published,
        last_seq: last.map_or(u64::MAX, Replayed::seq),
        last_time_ns: last.map_or(0, Replayed::time_ns),
    })?;
    Ok(report)
}

/// What a replay node sends of its run's telemetry.
#[derive(Debug, Clone, Copy)]
pub enum Pick<T> {
    /// Messages of the gyro measurements: the whole source is loaded.
    Whole(fn(&padstream::sim::SimData) -> Vec<T>),
    /// Messages of what [`padstream::sim::SimFacts`] holds (the star frames): a scenario is
    /// simulated without its gyros, at a fraction of the cost.
    Facts(fn(&padstream::sim::SimFacts) -> Vec<T>),
}

#[derive(clap::Parser)]
struct ReplayCli {
    #[command(flatten)]
    node: args::NodeArgs,
}

/// A whole replay node: parses the command line, loads the run's telemetry, publishes
/// what `pick` takes of the telemetry on `topic`, paced by mission time (with watermarks on
/// `<stream>/watermark` if `watermarks`), ends it on `<stream>/end`, and prints the counters
/// line. A recording source is replayed with `recorded(recording)`: the messages as recorded.
/// The gyro and star replays are this with their own topic and messages.
pub fn replay_node<T: Replayed>(
    name: &str,
    topic: Topic,
    stream: Stream,
    buffer: usize,
    pick: Pick<T>,
    recorded: fn(&padstream::formats::recording::Recording) -> Vec<T>,
    watermarks: bool,
) -> Result<(), String> {
    use clap::Parser;
    let cli = ReplayCli::parse();
    let (mut launch, bus) = cli.node.start(name)?;
    // Each replay reports the bad records of its own file only.
    launch.input.owned = match stream {
        Stream::Gyro => padstream::formats::validation::FilesOwned::Gyro,
        _ => padstream::formats::validation::FilesOwned::Star,
    };
    let speed = args::speed(cli.node.speed.as_deref(), launch.speed)?;
    let data = bus.sender(topic, buffer).map_err(|e| e.to_string())?;
    let end = bus
        .sender(Topic::End(stream), qos::EVENT_BUFFER)
        .map_err(|e| e.to_string())?;
    let mark = if watermarks {
        Some(
            bus.sender(Topic::Watermark(stream), qos::EVENT_BUFFER)
                .map_err(|e| e.to_string())?,
        )
    } else {
        None
    };
    // A recording's messages go out as recorded; other sources through the wire conversion.
    let (messages, first_gyro) = match &launch.source {
        padstream::launch::Source::Recording(path) => {
            let r =
                padstream::formats::recording::Recording::read(path).map_err(|e| e.to_string())?;
            let first = r.gyro().first().map(|g| (g.time_ns, g.interval_ns));
            (recorded(&r), first)
        }
        _ => match pick {
            Pick::Whole(pick) => {
                let (source, _) = padstream::nodes::one_process::load_source(&launch)
                    .map_err(|e| format!("loading the run's telemetry: {e}"))?;
                let first = source.gyro.first().map(|g| (g.time.ns(), g.interval_ns));
                (pick(&source), first)
            }
            Pick::Facts(pick) => {
                let (facts, _) = padstream::nodes::one_process::load_source_facts(&launch)
                    .map_err(|e| format!("loading the run's telemetry: {e}"))?;
                let first = facts.gyro_epochs.first().map(|t| t.ns());
                (pick(&facts), first.zip(facts.first_interval_ns))
            }
        },
    };
    let settings = ReplaySettings {
        speed,
        consumers: cli.node.consumers,
        timeout: cli.node.timeout(),
        origin_ns: first_gyro.map_or(0, |g| g.0),
        wall_start: cli.node.wall_start(),
        watermark_period_ns: first_gyro.map(|g| g.1),
    };
    let mut log = cli.node.open_latency_log("seq,time_ns,wall_ns")?;
    let report = replay(
        &data,
        &end,
        mark.as_ref(),
        &messages,
        &settings,
        log.as_mut(),
    )
    .map_err(|e| e.to_string())?;
    if report.late_start > Duration::from_millis(1) && settings.wall_start.is_some() {
        tracing::warn!(
            late_ms = report.late_start.as_millis() as u64,
            "ready after the run's common start; the first messages went out at once"
        );
    }
    if let Some(l) = log {
        l.finish()?;
    }
    tracing::info!(
        published = report.counters.published,
        watermarks = report.watermarks,
        "replay done"
    );
    println!("{}", report.counters.json_line(name));
    Ok(())
}
