//! The command line every service shares.

use std::path::PathBuf;
use std::time::Duration;

/// Arguments common to all nodes.
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    /// The launch file of the run.
    #[arg(long)]
    pub launch: PathBuf,
    /// The run's bus prefix (the launcher makes a unique one).
    #[arg(long)]
    pub prefix: String,
    /// The node's name in the launch file (its bus and health name; a filter publishes on
    /// `attitude/<name>`). Absent when a node is started by hand: the node kind's name.
    #[arg(long)]
    pub name: Option<String>,
    /// Replay speed: `max` or a factor of real time (overrides the launch file).
    #[arg(long)]
    pub speed: Option<String>,
    /// Output directory (overrides the launch file).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The run's resolved filter tuning (a JSON `FilterTuning`, SI units), which the launcher
    /// gives external nodes; padstream's own nodes resolve it from the launch file.
    #[arg(long)]
    pub tuning: Option<PathBuf>,
    /// Consumers a publisher waits for before it sends.
    #[arg(long, default_value_t = 1)]
    pub consumers: usize,
    /// How long to wait for peers, s.
    #[arg(long, default_value_t = 30.0)]
    pub peer_timeout: f64,
    /// Wall-clock time (ns since the UNIX epoch) at which paced replays send the run's first
    /// gyro epoch; the launcher gives every replay the same one.
    #[arg(long)]
    pub wall_start: Option<u64>,
    /// Wall seconds a send waits for a full subscriber before it gives up naming it: the
    /// run's stall timeout (`[supervision] stall_timeout`), given by the launcher.
    #[arg(long, default_value_t = 10.0)]
    pub stall_timeout: f64,
    /// Write the wall-clock time of every message sent (replays, filters) or received
    /// (product) here, for latency measurements.
    #[arg(long)]
    pub latency_log: Option<PathBuf>,
    /// The run's overrides of the launch file's input policy.
    #[command(flatten)]
    pub input: padstream::launch::InputArgs,
}

impl NodeArgs {
    /// The run's launch file with the command line's input overrides.
    pub fn load_launch(&self) -> Result<padstream::launch::Launch, String> {
        let mut launch =
            padstream::launch::Launch::from_file(&self.launch).map_err(|e| e.to_string())?;
        launch.input = self.input.apply(launch.input)?;
        Ok(launch)
    }

    /// The node's name: `--name`, else `kind` (the name every shipped launch file gives it).
    pub fn name_or<'a>(&'a self, kind: &'a str) -> &'a str {
        self.name.as_deref().unwrap_or(kind)
    }

    /// What every node does first: log to stderr, read its launch file, start its heartbeat
    /// (`health`), join its run's bus as its name ([`NodeArgs::name_or`] `kind`).
    pub fn start(&self, kind: &str) -> Result<(padstream::launch::Launch, crate::Bus), String> {
        let name = self.name_or(kind);
        crate::init_logging();
        die_with_launcher()?;
        crate::sched::tight_timers();
        let launch = self.load_launch()?;
        // Before the node starts its threads, which inherit it.
        if matches!(
            speed(self.speed.as_deref(), launch.speed),
            Ok(padstream::launch::Speed::Factor(_))
        ) && let Err(e) = crate::sched::short_slice()
        {
            tracing::warn!("asking for a short scheduler slice: {e}; only latency suffers");
        }
        let prefix =
            padstream_messages::topics::RunPrefix::new(&self.prefix).map_err(|e| e.to_string())?;
        let health = crate::Health::start(&prefix, name);
        let patience = Duration::from_secs_f64(self.stall_timeout.clamp(0.1, 3600.0));
        let bus = crate::Bus::join(&prefix, name)
            .map_err(|e| e.to_string())?
            .supervised(health, patience);
        Ok((launch, bus))
    }

    /// The latency log of `--latency-log`, created with the CSV `header`, if asked for.
    pub fn open_latency_log(
        &self,
        header: &str,
    ) -> Result<Option<crate::latency_log::LatencyLog>, String> {
        self.latency_log
            .as_deref()
            .map(|p| crate::latency_log::LatencyLog::create(p, header))
            .transpose()
    }

    /// The peer timeout.
    pub fn timeout(&self) -> Duration {
        Duration::from_secs_f64(self.peer_timeout.clamp(0.0, 3600.0))
    }

    /// The common start of paced replays.
    pub fn wall_start(&self) -> Option<std::time::SystemTime> {
        self.wall_start
            .map(|ns| std::time::SystemTime::UNIX_EPOCH + Duration::from_nanos(ns))
    }
}

pub use padstream::nodes::supervision::LAUNCHER_PID_ENV;

/// A node ends with its launcher: the kernel sends it SIGTERM when the launcher dies, and a
/// node whose launcher died before that was armed finds its parent changed and stops. Without
/// this an orphaned pipeline ran on for minutes and then panicked on a broken pipe. A node
/// started by hand (no [`LAUNCHER_PID_ENV`]) has no launcher to follow.
fn die_with_launcher() -> Result<(), String> {
    let Ok(expected) = std::env::var(LAUNCHER_PID_ENV) else {
        return Ok(());
    };
    nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM)
        .map_err(|e| format!("arming the parent-death signal: {e}"))?;
    let parent = std::os::unix::process::parent_id();
    if expected.trim() != parent.to_string() {
        return Err(format!(
            "the launcher (pid {expected}) is gone (parent is now {parent}): not starting"
        ));
    }
    Ok(())
}

/// A flag raised by SIGTERM or SIGINT, for a node that must drain before it stops (the
/// product node flushes what it has written): the signals then no longer end the process at
/// once, and the node polls the flag. The launcher gives such a node a grace period, then
/// SIGKILL.
pub fn stop_requested() -> Result<std::sync::Arc<std::sync::atomic::AtomicBool>, String> {
    let flag = STOP.get_or_init(Default::default).clone();
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(signal, flag.clone())
            .map_err(|e| format!("handling signal {signal}: {e}"))?;
    }
    Ok(flag)
}

/// The flag of [`stop_requested`], once a node asked for it.
static STOP: std::sync::OnceLock<std::sync::Arc<std::sync::atomic::AtomicBool>> =
    std::sync::OnceLock::new();

/// Whether a node that handles SIGTERM itself has been asked to stop: the bus's waits for
/// peers give up on it (a node whose launcher died while it waited for its peers would
/// otherwise wait out the whole peer timeout).
pub fn stopping() -> bool {
    STOP.get()
        .is_some_and(|f| f.load(std::sync::atomic::Ordering::Relaxed))
}

/// The replay speed: `--speed` if given, else the launch file's.
pub fn speed(
    arg: Option<&str>,
    launch: padstream::launch::Speed,
) -> Result<padstream::launch::Speed, String> {
    match arg {
        None => Ok(launch),
        Some(s) => padstream::launch::parse_speed(s),
    }
}
