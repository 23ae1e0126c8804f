//! `padstream launch`: runs a launch file's pipeline as separate processes on the bus.
//!
//! The launcher makes a unique bus prefix for the run (first removing what runs with a dead
//! launcher left), starts the consumers before the producers (product, ekf, then the replays,
//! which wait for their subscribers to be connected), stops the nodes on Ctrl-C or SIGTERM
//! (and they stop by themselves if it dies), waits for every node, prints their counters,
//! commits the run's product and summary or records why it did not complete, removes the run's
//! shared-memory resources, and fails if a node failed or anything was dropped or rejected.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use padstream::launch::{Launch, NodeKind, Restart};
use padstream::nodes::run_outputs::{commit, record_failure};
use padstream_messages::topics::{
    RunPrefix, remove_run_resources, remove_stale_runs, run_shm_objects,
};

use crate::supervise;

/// Arguments of `padstream launch`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The launch file.
    launch: PathBuf,
    /// Replay speed: `max` or a factor of real time (overrides the launch file).
    #[arg(long)]
    speed: Option<String>,
    /// Output directory (overrides the launch file).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Measure the gyro → product latency: the replays and the product log wall-clock times,
    /// and the distribution is printed and written to `latency.json` in the output directory.
    #[arg(long)]
    latency: bool,
    /// Paced runs: seconds between the launch and the replays' common start (time for the
    /// nodes to load their data and connect).
    #[arg(long, default_value_t = 5.0)]
    start_delay: f64,
    /// Seconds the nodes get to drain and flush when the run is stopped (Ctrl-C, SIGTERM, a
    /// failed node) before they are killed.
    #[arg(long, default_value_t = 5.0)]
    grace: f64,
    /// Restart policy of every node, over the launch file's (`never`, `on-failure`).
    #[arg(long)]
    restart: Option<Restart>,
    /// Run the launcher and every node on these CPUs only (`0`, `0,1`, `0-3`; Linux affinity,
    /// which the nodes inherit). For a paced run's quicklook latency on a VM: on one CPU each
    /// hop wakes a process on the CPU that is already awake instead of an idle virtual CPU
    /// (README, "Throughput and latency"). At `max` speed it costs throughput.
    #[arg(long, value_parser = parse_cpus)]
    cpus: Option<CpuList>,
    #[command(flatten)]
    input: padstream::launch::InputArgs,
    /// The product's creation date (s since 1970) over the launch's own start: the soak
    /// stamps its launched and its offline run alike.
    #[arg(skip)]
    created_unix_s: Option<u64>,
}

impl Args {
    /// A launch of `launch` at `speed` (else the file's), everything else by default.
    pub fn for_file(launch: PathBuf, speed: Option<String>) -> Args {
        Args {
            launch,
            speed,
            out: None,
            latency: false,
            start_delay: 5.0,
            grace: 5.0,
            restart: None,
            cpus: None,
            input: padstream::launch::InputArgs::default(),
            created_unix_s: None,
        }
    }

    /// The soak's launch: `launch` at `speed` into `out`, latency measured.
    pub fn for_soak(launch: PathBuf, speed: Option<String>, out: PathBuf, created: u64) -> Args {
        Args {
            out: Some(out),
            latency: true,
            created_unix_s: Some(created),
            ..Args::for_file(launch, speed)
        }
    }
}

/// What watches a launch from the outside while it runs (the soak: samples, faults).
pub trait Monitor {
    /// Attempt `attempt` (from 1) starts on bus prefix `prefix`.
    fn attempt(&mut self, attempt: u32, prefix: &RunPrefix);
    /// Every 50 ms: the attempt's running nodes `(name, pid)`, the mission time the pipeline
    /// has reached (ns: the product's rows or input, whichever is further) and the product's
    /// input from its health reports (ns: what a recovery is measured by). Returns a note for
    /// the progress line.
    fn tick(&mut self, running: &[(String, u32)], mission_ns: i64, input_ns: i64)
    -> Option<String>;
}

/// No monitor: `padstream launch` itself.
struct Unwatched;

impl Monitor for Unwatched {
    fn attempt(&mut self, _: u32, _: &RunPrefix) {}
    fn tick(&mut self, _: &[(String, u32)], _: i64, _: i64) -> Option<String> {
        None
    }
}

/// Consumers first: a producer waits for its subscribers, so they must exist.
fn start_order(kind: NodeKind) -> u8 {
    match kind {
        NodeKind::Product | NodeKind::Recorder => 0,
        NodeKind::Batch => 1,
        NodeKind::GapDetector => 2,
        NodeKind::Ekf | NodeKind::External => 3,
        NodeKind::StarReplay => 4,
        NodeKind::GyroReplay => 5,
    }
}

/// A recovered failure, as summary.json lists it.
#[derive(Debug, Clone, serde::Serialize)]
struct Recovery {
    /// The node that failed or stalled.
    node: String,
    /// What happened.
    cause: String,
    /// The attempt that failed (from 1).
    attempt: u32,
    /// Mission time the product had written, s.
    mission_time_s: f64,
    /// Mission time of the latest estimate the product had taken, s: how far the pipeline
    /// had got.
    pipeline_time_s: f64,
    /// Wall seconds since the launch, at the failure.
    wall_time_s: f64,
    /// Wall seconds from the failure until the next attempt's pipeline was back where it was.
    recovered_after_s: Option<f64>,
    /// How it resumed.
    resumed: String,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    run_monitored(args, &mut Unwatched)
}

/// `padstream launch` with `monitor` watching.
pub fn run_monitored(args: Args, monitor: &mut dyn Monitor) -> anyhow::Result<()> {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let mut launch = Launch::from_file(&args.launch)?;
    launch.input = args.input.apply(launch.input).map_err(anyhow::Error::msg)?;
    if let Some(policy) = args.restart {
        for n in &mut launch.nodes {
            n.restart = policy;
        }
    }
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    // Runs whose launcher was killed left their shared memory behind: remove it now.
    let (stale, files) = remove_stale_runs();
    if stale > 0 {
        tracing::info!(
            runs = stale,
            files,
            "removed the resources of runs whose launcher is gone"
        );
    }
    if let Some(CpuList(cpus)) = &args.cpus {
        pin_to(cpus)?;
    }
    let mut nodes = launch.nodes.clone();
    nodes.sort_by_key(|n| start_order(n.kind));
    supervise::locate_all(&nodes)?;
    // A missing or bad input is found here, once, before any node starts.
    let checked = padstream::nodes::one_process::check_source(&launch)?;
    tracing::info!(inputs = %checked, "inputs checked");
    let tuning = TuningFile::write(&launch)?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the supervisor")?;
    let started = std::time::Instant::now();
    let out_dir = args.out.clone().unwrap_or_else(|| launch.out.clone());
    let speed = match &args.speed {
        Some(s) => padstream::launch::parse_speed(s).map_err(anyhow::Error::msg)?,
        None => launch.speed,
    };
    let paced = matches!(speed, padstream::launch::Speed::Factor(_));
    let start_delay = std::time::Duration::from_secs_f64(args.start_delay.clamp(0.0, 600.0));
    // Every attempt keeps the first one's clock: a recovered paced run catches up at full
    // speed, then goes on at its pace, as if nothing had happened.
    let wall_start = (std::time::SystemTime::now() + start_delay)
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let latency_dir = out_dir.join("latency");
    // Mission time starts at the replays' common start in a paced run.
    let clock_start = if paced {
        started + start_delay
    } else {
        started
    };
    let mission = mission_span(&launch);
    let grace = std::time::Duration::from_secs_f64(args.grace.clamp(0.0, 600.0));
    let stall_timeout = std::time::Duration::from_secs_f64(launch.supervision.stall_timeout_s);
    let bar = progress_bar(mission);
    let done_ns = std::sync::Arc::new(std::sync::atomic::AtomicI64::new(0));
    let input_ns = std::sync::Arc::new(std::sync::atomic::AtomicI64::new(0));
    let running = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let mut common_args = args.input.to_args();
    if let Some(s) = &args.speed {
        common_args.extend(["--speed".to_string(), s.clone()]);
    }
    if let Some(o) = &args.out {
        common_args.extend(["--out".to_string(), o.display().to_string()]);
    }
    let created_unix_s = args.created_unix_s.unwrap_or_else(|| {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs())
    });
    let mut recoveries: Vec<Recovery> = Vec::new();
    let mut lost = Vec::new();
    let mut prefixes = Vec::new();
    let used = |recoveries: &[Recovery], name: &str| {
        recoveries.iter().filter(|r| r.node == name).count() as u32
    };
    // A failure that comes back the same way, from the same node, no further into the
    // mission, is the data's (a bad input file), not the process's: it is not retried.
    let can_recover = |recoveries: &[Recovery], name: &str, cause: &str, reached_s: f64| {
        let repeated = recoveries
            .last()
            .is_some_and(|r| r.node == name && r.cause == cause && reached_s <= r.mission_time_s);
        !repeated
            && nodes.iter().any(|n| {
                n.name == name
                    && n.restart == Restart::OnFailure
                    && used(recoveries, name) < n.max_restarts
            })
    };
    let reached_s = |done: &std::sync::atomic::AtomicI64| {
        done.load(std::sync::atomic::Ordering::Relaxed) as f64 * 1e-9
    };
    // What else ran on the host while the latency was measured (one look of /proc each side).
    let host_before = args
        .latency
        .then(padstream::nodes::host_tasks::Snapshot::take)
        .flatten()
        .map(|s| (s, std::time::Instant::now()));
    // Each attempt runs on a bus prefix of its own: nothing of a failed attempt (a dead
    // node's ports, a message in a queue) can reach the next.
    let ended = loop {
        let attempt = prefixes.len() as u32 + 1;
        let prefix = RunPrefix::new(&format!("r{}x{nanos:09}{attempt}", std::process::id()))?;
        prefixes.push(prefix.clone());
        monitor.attempt(attempt, &prefix);
        // Before any node: the one object iceoryx2 opens to every user becomes the owner's.
        padstream_messages::topics::claim_run_resources(&prefix)
            .map_err(|e| anyhow::anyhow!("preparing the run's shared memory: {e}"))?;
        done_ns.store(0, std::sync::atomic::Ordering::Relaxed);
        input_ns.store(0, std::sync::atomic::Ordering::Relaxed);
        let recoverable =
            |name: &str, cause: &str| can_recover(&recoveries, name, cause, reached_s(&done_ns));
        let spec = supervise::Attempt {
            launch_file: &args.launch,
            nodes: &nodes,
            prefix: &prefix,
            common_args: common_args.clone(),
            wall_start: paced.then_some(wall_start),
            latency_dir: args.latency.then(|| latency_dir.clone()),
            stall_timeout,
            grace,
            recoverable: &recoverable,
            done_ns: done_ns.clone(),
            input_ns: input_ns.clone(),
            launched: started,
            created_unix_s,
            tuning_file: &tuning.0,
            running: running.clone(),
        };
        let last = recoveries.last().map(|r| r.pipeline_time_s);
        let failed_at = recoveries.last().map_or(0.0, |r| r.wall_time_s);
        let watched = runtime.block_on(async {
            let run = spec.run(&mut lost);
            tokio::pin!(run);
            let mut back = None;
            loop {
                tokio::select! {
                    end = &mut run => break end.map(|e| (e, back)),
                    _ = tokio::time::sleep(std::time::Duration::from_millis(50)) => {
                        // The bar follows the pipeline (the product's input), which does not
                        // stop inside a gap while the rows wait for the splice.
                        let t = done_ns
                            .load(std::sync::atomic::Ordering::Relaxed)
                            .max(input_ns.load(std::sync::atomic::Ordering::Relaxed));
                        update_bar(&bar, &mission, t, clock_start);
                        let live = running.lock().map(|r| r.clone()).unwrap_or_default();
                        let input = input_ns.load(std::sync::atomic::Ordering::Relaxed);
                        if let Some(note) = monitor.tick(&live, t, input) {
                            bar.set_message(format!("{} · {note}", bar.message()));
                        }
                        let input = reached_s(&input_ns);
                        if back.is_none() && let Some(m) = last.filter(|m| input >= *m) {
                            let at = std::time::Instant::now();
                            back = Some(at);
                            println!(
                                "recovered: the pipeline is back at {m:.0} s of mission time, \
                                 {:.1} s after the failure",
                                at.duration_since(started).as_secs_f64() - failed_at
                            );
                        }
                    }
                }
            }
        });
        if let Ok(mut r) = running.lock() {
            r.clear();
        }
        let removed = remove_run_resources(&prefix);
        tracing::debug!(prefix = %prefix, removed, "attempt's resources removed");
        let (end, back) = match watched {
            Ok(e) => e,
            Err(e) => break Err(e),
        };
        if let (Some(r), Some(at)) = (recoveries.last_mut(), back) {
            r.recovered_after_s = Some(at.duration_since(started).as_secs_f64() - r.wall_time_s);
        }
        match end {
            supervise::AttemptEnd::Failed { node, cause, .. }
                if can_recover(&recoveries, &node, &cause, reached_s(&done_ns)) =>
            {
                let spec = nodes.iter().find(|n| n.name == node);
                let delay = spec.map_or(0.0, |n| n.restart_delay);
                let reached = done_ns.load(std::sync::atomic::Ordering::Relaxed) as f64 * 1e-9;
                println!(
                    "{cause} at {reached:.0} s of mission time; recovering (restart {} of {})",
                    used(&recoveries, &node) + 1,
                    spec.map_or(0, |n| n.max_restarts)
                );
                recoveries.push(Recovery {
                    node,
                    cause,
                    attempt,
                    mission_time_s: reached,
                    pipeline_time_s: reached_s(&input_ns),
                    wall_time_s: started.elapsed().as_secs_f64(),
                    recovered_after_s: None,
                    resumed: "every node restarted on a new bus prefix; the replays resent \
                              from the first sample, the others recomputed from their \
                              initial state and the product was rewritten from its first \
                              row (identical by determinism)"
                        .into(),
                });
                std::thread::sleep(std::time::Duration::from_secs_f64(delay));
            }
            other => break Ok(other),
        }
    };
    bar.finish_and_clear();
    let host = host_before.and_then(|(before, looked)| {
        let after = padstream::nodes::host_tasks::Snapshot::take()?;
        let others = padstream::nodes::host_tasks::other_tasks(
            &before,
            &after,
            std::process::id(),
            HOST_TASKS_LISTED,
        );
        Some((others, looked.elapsed().as_secs_f64()))
    });
    // How far the product got, for the status line and a failed run's summary.
    let reached_s = done_ns.load(std::sync::atomic::Ordering::Relaxed) as f64 * 1e-9;
    let span_s = mission.map(|(t0, t1)| (t1 - t0) as f64 * 1e-9);
    let supervision = serde_json::json!({
        "attempts": prefixes.len(),
        "restarts": recoveries,
        "lost_optional_nodes": lost,
        "stall_timeout_s": launch.supervision.stall_timeout_s,
    });
    let stopped = |cause: &str, nodes: serde_json::Value| -> anyhow::Result<()> {
        let details = serde_json::json!({
            "launch": launch.name,
            "launch_file": launch.file.display().to_string(),
            "mission_time_reached_s": reached_s,
            "mission_span_s": span_s,
            "nodes": nodes,
            "supervision": supervision,
        });
        let path = record_failure(&out_dir, cause, details)?;
        match span_s {
            Some(span) => {
                println!("processed {reached_s:.0} of {span:.0} s of mission time before: {cause}")
            }
            None => println!("processed {reached_s:.0} s of mission time before: {cause}"),
        }
        tracing::warn!(summary = %path.display(), "the run did not complete; the previous product, if any, is untouched");
        Ok(())
    };
    let failed_nodes = |outcomes: &[supervise::NodeOutcome]| -> serde_json::Value {
        outcomes
            .iter()
            .map(|o| {
                let v = serde_json::json!({"exit": o.code, "counters": o.counters});
                (o.name.clone(), v)
            })
            .collect::<serde_json::Map<_, _>>()
            .into()
    };
    let outcomes = match ended {
        Err(e) => {
            stopped(&e.to_string(), serde_json::Value::Null)?;
            return Err(e);
        }
        Ok(supervise::AttemptEnd::Stopped { cause, outcomes }) => {
            stopped(&cause, failed_nodes(&outcomes))?;
            bail!("{cause}");
        }
        Ok(supervise::AttemptEnd::Failed {
            cause, outcomes, ..
        }) => {
            let cause = format!("{cause}; the other nodes were stopped");
            print_counters(&outcomes);
            stopped(&cause, failed_nodes(&outcomes))?;
            bail!("{cause}");
        }
        Ok(supervise::AttemptEnd::Finished(outcomes)) => outcomes,
    };
    let lost_messages = print_counters(&outcomes);
    let foreign = |k: &str| -> u64 {
        outcomes
            .iter()
            .filter_map(|o| o.counters.as_ref().and_then(|v| v[k].as_u64()))
            .sum()
    };
    let (foreign_ports, foreign_rejected) = (foreign("foreign_ports"), foreign("foreign_rejected"));
    if foreign_ports > 0 {
        tracing::warn!(
            ports = foreign_ports,
            messages_rejected = foreign_rejected,
            "ports this run did not start were on its bus (each node named them); none of their \
             messages was taken"
        );
    }
    tracing::info!(
        prefixes = prefixes.len(),
        seconds = format!("{:.2}", started.elapsed().as_secs_f64()),
        left_in_shm = prefixes.iter().map(run_shm_objects).sum::<usize>(),
        "run finished"
    );
    // A paced run's clock starts at the replays' common start, after the start delay.
    let wall = clock_start.elapsed().as_secs_f64().max(1e-9);
    if let Some((t0, t1)) = mission {
        let span = (t1 - t0) as f64 * 1e-9;
        println!(
            "{span:.0} s of mission time in {wall:.2} s{}: {:.1}× real time",
            if paced { " from the common start" } else { "" },
            span / wall
        );
    }
    // The run summary, accumulated by the product node as it wrote; here the nodes' counters
    // and the supervision record go in, and the run is committed.
    let node_counters: serde_json::Map<String, serde_json::Value> = outcomes
        .iter()
        .map(|o| (o.name.clone(), o.counters.clone().unwrap_or_default()))
        .collect();
    let Some(mut summary) = outcomes.iter().find_map(|o| o.summary.clone()) else {
        bail!("the product node ended without its summary line: the run is not committed");
    };
    summary["nodes"] = node_counters.into();
    summary["supervision"] = supervision;
    summary["isolation"] = serde_json::json!({
        "foreign_ports": foreign_ports,
        "foreign_messages_rejected": foreign_rejected,
    });
    let path = commit(&out_dir, &summary)?;
    tracing::info!(summary = %path.display(), "run summary written");
    if args.latency {
        report_latency(&latency_dir, &out_dir, &nodes_of(&launch), host.as_ref())?;
    }
    if lost_messages > 0 {
        bail!("{lost_messages} message(s) were dropped or rejected");
    }
    Ok(())
}

/// Prints the nodes' counter table; returns the messages dropped or rejected.
fn print_counters(outcomes: &[supervise::NodeOutcome]) -> u64 {
    println!(
        "{:<14} {:>5} {:>10} {:>9} {:>8} {:>10} {:>8}",
        "node", "exit", "received", "rejected", "dropped", "published", "foreign"
    );
    let mut lost = 0;
    for o in outcomes {
        let c = |k: &str| o.counters.as_ref().and_then(|v| v[k].as_u64()).unwrap_or(0);
        println!(
            "{:<14} {:>5} {:>10} {:>9} {:>8} {:>10} {:>8}",
            o.name,
            o.code.map_or("kill".to_string(), |c| c.to_string()),
            c("received"),
            c("rejected"),
            c("dropped"),
            c("published"),
            c("foreign_rejected")
        );
        lost += c("dropped") + c("rejected");
    }
    lost
}

/// The mission span `(first, last)` gyro epoch of a scenario source, ns; `None` for a telemetry
/// directory (the bar then shows mission time without a length).
fn mission_span(launch: &Launch) -> Option<(i64, i64)> {
    let s = padstream::nodes::one_process::launch_scenario(launch).ok()??;
    Some((0, (s.duration * 1e9) as i64))
}

fn progress_bar(mission: Option<(i64, i64)>) -> indicatif::ProgressBar {
    use indicatif::{ProgressBar, ProgressStyle};
    match mission {
        Some((t0, t1)) => ProgressBar::new(((t1 - t0) / 1_000_000_000).max(1) as u64).with_style(
            ProgressStyle::with_template("{spinner} mission {pos}/{len} s {bar:40} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        ),
        None => ProgressBar::new_spinner().with_style(
            ProgressStyle::with_template("{spinner} mission {pos} s {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
        ),
    }
}

fn update_bar(
    bar: &indicatif::ProgressBar,
    mission: &Option<(i64, i64)>,
    done_ns: i64,
    started: std::time::Instant,
) {
    let t0 = mission.map_or(0, |m| m.0);
    let done = (done_ns - t0).max(0) as f64 * 1e-9;
    bar.set_position(done as u64);
    // Zero before a paced run's common start (`elapsed` saturates).
    let wall = started.elapsed().as_secs_f64();
    if wall > 0.0 && done > 0.0 {
        let rate = done / wall;
        // The time left at the pace so far, mission time being the work: indicatif's own
        // estimate, from the bar's recent steps, read about twice too long here.
        let left = mission.map(|(t0, t1)| ((t1 - t0) as f64 * 1e-9 - done).max(0.0) / rate);
        bar.set_message(match left {
            Some(s) => format!("{rate:.1}× real time, {s:.0} s left"),
            None => format!("{rate:.1}× real time"),
        });
    }
}

/// The CPUs of `--cpus`.
#[derive(Debug, Clone, PartialEq)]
struct CpuList(Vec<usize>);

/// `--cpus`: a list of CPU numbers and ranges, `0,2-3`.
fn parse_cpus(s: &str) -> Result<CpuList, String> {
    let number = |t: &str| {
        t.trim()
            .parse::<usize>()
            .map_err(|_| format!("`{t}` is not a CPU number (a list like 0,2-3)"))
    };
    let mut cpus = Vec::new();
    for part in s.split(',') {
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (number(a)?, number(b)?);
                if a > b {
                    return Err(format!("`{part}`: the range runs backwards"));
                }
                cpus.extend(a..=b);
            }
            None => cpus.push(number(part)?),
        }
    }
    Ok(CpuList(cpus))
}

/// Restricts this process, and so every node it starts, to `cpus`.
fn pin_to(cpus: &[usize]) -> anyhow::Result<()> {
    let mut set = nix::sched::CpuSet::new();
    for &c in cpus {
        set.set(c).map_err(|e| {
            anyhow::anyhow!(
                "--cpus: CPU {c}: {e} (at most {})",
                nix::sched::CpuSet::count()
            )
        })?;
    }
    nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set).map_err(|e| {
        anyhow::anyhow!("--cpus {cpus:?}: {e} (is each of them online? `nproc` counts them)")
    })?;
    tracing::info!(?cpus, "launcher and nodes pinned");
    Ok(())
}

/// The gyro replay, the primary filter (when it is padstream's, which logs its sends) and the
/// product node of a launch, by name.
struct LatencyNodes {
    gyro: Option<String>,
    filter: Option<String>,
    product: Option<String>,
}

fn nodes_of(launch: &Launch) -> LatencyNodes {
    let find = |k: NodeKind| {
        launch
            .nodes
            .iter()
            .find(|n| n.kind == k)
            .map(|n| n.name.clone())
    };
    LatencyNodes {
        gyro: find(NodeKind::GyroReplay),
        filter: launch
            .primary_filter()
            .filter(|(_, n)| n.kind == NodeKind::Ekf)
            .map(|(f, _)| f.as_str().to_string()),
        product: find(NodeKind::Product),
    }
}

/// The other threads of the host `latency.json` lists (those that took the most CPU), and the
/// processes whose ended children took the most; the first [`HOST_TASKS_PRINTED`] of each are
/// printed.
const HOST_TASKS_LISTED: usize = 20;
const HOST_TASKS_PRINTED: usize = 5;

/// Joins the latency logs, prints the distribution and writes `latency.json`; with the
/// primary filter's log also the two hops, gyro → filter (the filter's wake-up, merge and
/// update, up to its send) and filter → product (the product's wake-up), to show which one
/// the tail is in. The first 10 s of mission time are start-up (connections, a replay ready
/// late) and left out. `host`: the CPU the host's other tasks took during the launch, what may
/// have delayed the nodes, and the wall time between the two looks, s.
fn report_latency(
    dir: &Path,
    out: &Path,
    nodes: &LatencyNodes,
    host: Option<&(padstream::nodes::host_tasks::OtherTasks, f64)>,
) -> anyhow::Result<()> {
    use padstream::nodes::latency::{LatencyStats, latency_stats, read_log};
    let (Some(gyro), Some(product)) = (&nodes.gyro, &nodes.product) else {
        bail!("--latency needs a gyro-replay and a product node");
    };
    const SKIP_NS: i64 = 10_000_000_000;
    let sent = read_log(&dir.join(format!("{gyro}.csv")))?;
    let received = read_log(&dir.join(format!("{product}.csv")))?;
    let Some(stats) = latency_stats(&sent, &received, SKIP_NS) else {
        bail!("latency: no epoch was both sent and received after the first 10 s");
    };
    let line = |what: &str, s: &LatencyStats| {
        println!(
            "{what} latency over {} epochs: p50 {:.0} µs, p90 {:.0} µs, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs",
            s.epochs, s.p50_us, s.p90_us, s.p99_us, s.p999_us, s.max_us
        )
    };
    line("gyro → product", &stats);
    let mut json = serde_json::to_value(stats)?;
    if let Some(filter) = &nodes.filter {
        let published = read_log(&dir.join(format!("{filter}.csv")))?;
        let hops = [
            ("gyro_to_filter", "  gyro → filter", &sent, &published),
            (
                "filter_to_product",
                "  filter → product",
                &published,
                &received,
            ),
        ];
        for (key, what, from, to) in hops {
            if let Some(s) = latency_stats(from, to, SKIP_NS) {
                line(what, &s);
                json["hops"][key] = serde_json::to_value(s)?;
            }
        }
    }
    match host {
        Some((others, wall_s)) => {
            println!(
                "  other threads of this host, alive at the end: {:.3} s of CPU in {wall_s:.1} s, \
                 {} threads; the most:",
                others.cpu_s, others.threads
            );
            for t in others.top.iter().take(HOST_TASKS_PRINTED) {
                println!(
                    "    {:<20} pid {:>7} tid {:>7}: {:>9.1} ms in {:>7} runs ({:.0} µs a run)",
                    t.name, t.pid, t.tid, t.cpu_ms, t.runs, t.mean_run_us
                );
            }
            if !others.reapers.is_empty() {
                println!(
                    "  their ended children: {:.2} s of CPU; by the process that reaped them:",
                    others.reaped_s
                );
                for r in others.reapers.iter().take(HOST_TASKS_PRINTED) {
                    println!("    {:<20} pid {:>7}: {:>9.0} ms", r.name, r.pid, r.cpu_ms);
                }
            }
            json["other_tasks"] = serde_json::to_value(others)?;
            json["other_tasks"]["wall_s"] = (*wall_s).into();
        }
        None => {
            println!("  other tasks of this host: not known (no /proc/<pid>/task/<tid>/schedstat)")
        }
    }
    let path = out.join("latency.json");
    std::fs::write(&path, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// The run's resolved filter tuning in a file of the launcher's, for external nodes
/// (`--tuning FILE`); removed when the launch ends.
struct TuningFile(std::path::PathBuf);

impl TuningFile {
    fn write(launch: &padstream::launch::Launch) -> anyhow::Result<TuningFile> {
        let values = padstream::nodes::one_process::launch_tuning(launch)?.values;
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let path = std::env::temp_dir().join(format!(
            "padstream-{}-{nanos}-tuning.json",
            std::process::id()
        ));
        let text = serde_json::to_string_pretty(&values)? + "\n";
        padstream::nodes::run_outputs::write_atomically(&path, &text)?;
        Ok(TuningFile(path))
    }
}

impl Drop for TuningFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

#[cfg(test)]
mod tests {
    use super::{CpuList, parse_cpus};

    #[test]
    fn cpu_lists_parse_and_bad_ones_say_why() {
        assert_eq!(parse_cpus("0"), Ok(CpuList(vec![0])));
        assert_eq!(parse_cpus("0,2-4"), Ok(CpuList(vec![0, 2, 3, 4])));
        assert!(parse_cpus("3-1").unwrap_err().contains("backwards"));
        assert!(parse_cpus("x").unwrap_err().contains("`x`"));
        assert!(parse_cpus("1,").is_err());
    }
}
