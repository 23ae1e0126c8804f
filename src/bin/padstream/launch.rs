//! `padstream launch`: runs a launch file's pipeline as separate processes on the bus.
//!
//! The launcher makes a unique bus prefix for the run (first removing what runs with a dead
//! launcher left), starts the consumers before the producers (product, ekf, then the replays,
//! which wait for their subscribers to be connected), stops the nodes on Ctrl-C or SIGTERM
//! (and they stop by themselves if it dies), waits for every node, prints their counters,
//! commits the run's product and summary or records why it did not complete, removes the run's
//! shared-memory resources, and fails if a node failed or anything was dropped or rejected.

use std::path::{Path, PathBuf};
use std::process::Stdio;

use anyhow::{Context, bail};
use padstream::formats::csv::read_csv;
use padstream::launch::{Launch, NodeKind};
use padstream::nodes::one_process::{load_source_reported, write_summary};
use padstream::nodes::run_outputs::{GAPS_FILE, PRODUCT_FILE, partial, record_failure};
use padstream::offline::ProductRow;
use padstream_messages::topics::{
    RunPrefix, remove_run_resources, remove_stale_runs, run_shm_objects,
};
use tokio::io::AsyncBufReadExt;
use tokio::process::Command;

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
    #[command(flatten)]
    input: padstream::launch::InputArgs,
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
            input: padstream::launch::InputArgs::default(),
        }
    }
}

fn binary(kind: NodeKind) -> &'static str {
    match kind {
        NodeKind::GyroReplay => "padstream-gyro-replay",
        NodeKind::StarReplay => "padstream-star-replay",
        NodeKind::Ekf => "padstream-ekf",
        NodeKind::GapDetector => "padstream-gap-detector",
        NodeKind::Batch => "padstream-batch",
        NodeKind::Product => "padstream-product",
        NodeKind::Recorder => "padstream-recorder",
    }
}

/// Consumers first: a producer waits for its subscribers, so they must exist.
fn start_order(kind: NodeKind) -> u8 {
    match kind {
        NodeKind::Product | NodeKind::Recorder => 0,
        NodeKind::Batch => 1,
        NodeKind::GapDetector => 2,
        NodeKind::Ekf => 3,
        NodeKind::StarReplay => 4,
        NodeKind::GyroReplay => 5,
    }
}

/// How many subscribers of a node's output stream its publishers wait for.
fn consumers(kind: NodeKind, nodes: &[padstream::launch::NodeSpec]) -> usize {
    let count = |ks: &[NodeKind]| nodes.iter().filter(|n| ks.contains(&n.kind)).count();
    // A recorder subscribes to every published topic.
    let recorders = count(&[NodeKind::Recorder]);
    match kind {
        NodeKind::GyroReplay | NodeKind::StarReplay => {
            count(&[NodeKind::Ekf, NodeKind::GapDetector, NodeKind::Batch]) + recorders
        }
        NodeKind::Ekf | NodeKind::GapDetector | NodeKind::Batch => {
            count(&[NodeKind::Product]) + recorders
        }
        NodeKind::Product | NodeKind::Recorder => 0,
    }
}

/// The service binaries live beside this one (cargo builds the workspace's binaries into one
/// directory).
fn locate(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the padstream binary")?;
    let dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    let path = dir.join(name);
    if !path.exists() {
        bail!(
            "{}: service binary not found (build them with `cargo build --workspace`)",
            path.display()
        );
    }
    Ok(path)
}

struct Outcome {
    name: String,
    code: Option<i32>,
    counters: Option<serde_json::Value>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut launch = Launch::from_file(&args.launch)?;
    launch.input = args.input.apply(launch.input).map_err(anyhow::Error::msg)?;
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let prefix = RunPrefix::new(&format!("r{}x{nanos}", std::process::id()))?;
    // Runs whose launcher was killed left their shared memory behind: remove it now.
    let (stale, files) = remove_stale_runs();
    if stale > 0 {
        tracing::info!(
            runs = stale,
            files,
            "removed the resources of runs whose launcher is gone"
        );
    }
    let mut nodes = launch.nodes.clone();
    if nodes.is_empty() {
        bail!("{}: the launch file has no [[node]]", args.launch.display());
    }
    nodes.sort_by_key(|n| start_order(n.kind));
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
    let wall_start = (std::time::SystemTime::now()
        + std::time::Duration::from_secs_f64(args.start_delay.clamp(0.0, 600.0)))
    .duration_since(std::time::UNIX_EPOCH)
    .map_or(0, |d| d.as_nanos());
    let latency_dir = out_dir.join("latency");
    // Mission time starts at the replays' common start in a paced run.
    let clock_start = if paced {
        started + std::time::Duration::from_secs_f64(args.start_delay.clamp(0.0, 600.0))
    } else {
        started
    };
    let mission = mission_span(&launch);
    let grace = std::time::Duration::from_secs_f64(args.grace.clamp(0.0, 600.0));
    let bar = progress_bar(mission);
    let done_ns = std::sync::Arc::new(std::sync::atomic::AtomicI64::new(0));
    let outcomes = runtime.block_on(async {
        let mut children = Vec::new();
        for node in &nodes {
            let mut cmd = Command::new(locate(binary(node.kind))?);
            cmd.arg("--launch")
                .arg(&args.launch)
                .arg("--prefix")
                .arg(prefix.as_str())
                .arg("--consumers")
                .arg(consumers(node.kind, &nodes).to_string())
                .args(&node.args)
                .args(args.input.to_args())
                .env("PADSTREAM_LAUNCHER_PID", std::process::id().to_string())
                .stdout(Stdio::piped())
                .kill_on_drop(true);
            if let Some(s) = &args.speed {
                cmd.arg("--speed").arg(s);
            }
            if let Some(o) = &args.out {
                cmd.arg("--out").arg(o);
            }
            if paced && matches!(node.kind, NodeKind::GyroReplay | NodeKind::StarReplay) {
                cmd.arg("--wall-start").arg(wall_start.to_string());
            }
            if args.latency && matches!(node.kind, NodeKind::GyroReplay | NodeKind::Product) {
                cmd.arg("--latency-log")
                    .arg(latency_dir.join(format!("{}.csv", node.name)));
            }
            let child = cmd
                .spawn()
                .with_context(|| format!("starting node `{}`", node.name))?;
            children.push((node.name.clone(), child));
        }
        // Read each node's stdout while it runs: progress lines, then its counters line.
        let mut running = Vec::new();
        for (name, mut child) in children {
            let stdout = child.stdout.take();
            let done_ns = done_ns.clone();
            let reader = tokio::spawn(async move {
                let mut counters = None;
                if let Some(out) = stdout {
                    let mut lines = tokio::io::BufReader::new(out).lines();
                    while let Ok(Some(line)) = lines.next_line().await {
                        let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) else {
                            continue;
                        };
                        if let Some(t) = v["progress_ns"].as_i64() {
                            done_ns.store(t, std::sync::atomic::Ordering::Relaxed);
                        } else if v.get("node").is_some() {
                            counters = Some(v);
                        }
                    }
                }
                counters
            });
            running.push((name, child, reader, None::<Option<i32>>));
        }
        let mut terminate =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                .context("listening for SIGTERM")?;
        // Supervise: when a node fails, stop the others (they would wait for it forever).
        let mut failing: Option<String> = None;
        loop {
            tokio::select! {
                _ = terminate.recv() => {
                    stop_nodes(&mut running, grace).await;
                    bail!("terminated (SIGTERM): the run's nodes were stopped");
                }
                _ = tokio::signal::ctrl_c() => {
                    stop_nodes(&mut running, grace).await;
                    bail!("interrupted: the run's nodes were stopped");
                }
                _ = tokio::time::sleep(std::time::Duration::from_millis(20)) => {}
            }
            update_bar(
                &bar,
                &mission,
                done_ns.load(std::sync::atomic::Ordering::Relaxed),
                clock_start,
            );
            for (name, child, _, exit) in running.iter_mut() {
                if exit.is_none()
                    && let Ok(Some(status)) = child.try_wait()
                {
                    *exit = Some(status.code());
                    if !status.success() && failing.is_none() {
                        failing = Some(format!("node `{name}` failed ({status})"));
                        tracing::error!(node = %name, %status, "node failed; stopping the run");
                    }
                }
            }
            if failing.is_some() {
                stop_nodes(&mut running, grace).await;
                for (_, child, _, exit) in running.iter_mut() {
                    if exit.is_none() {
                        *exit = Some(child.wait().await.ok().and_then(|s| s.code()));
                    }
                }
            }
            if running.iter().all(|r| r.3.is_some()) {
                break;
            }
        }
        let mut outcomes = Vec::new();
        for (name, _, reader, exit) in running {
            let counters = reader.await.ok().flatten();
            outcomes.push(Outcome {
                name,
                code: exit.flatten(),
                counters,
            });
        }
        Ok::<_, anyhow::Error>((outcomes, failing))
    });
    bar.finish_and_clear();
    let removed = remove_run_resources(&prefix);
    // How far the product got, for the status line and a failed run's summary.
    let reached_s = done_ns.load(std::sync::atomic::Ordering::Relaxed) as f64 * 1e-9;
    let span_s = mission.map(|(t0, t1)| (t1 - t0) as f64 * 1e-9);
    let stopped = |cause: &str, nodes: serde_json::Value| -> anyhow::Result<()> {
        let details = serde_json::json!({
            "launch": launch.name,
            "launch_file": launch.file.display().to_string(),
            "mission_time_reached_s": reached_s,
            "mission_span_s": span_s,
            "nodes": nodes,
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
    let (outcomes, first_failure) = match outcomes {
        Ok(o) => o,
        Err(e) => {
            stopped(&e.to_string(), serde_json::Value::Null)?;
            return Err(e);
        }
    };
    println!(
        "{:<14} {:>5} {:>10} {:>9} {:>8} {:>10}",
        "node", "exit", "received", "rejected", "dropped", "published"
    );
    let mut failed = Vec::new();
    let mut lost = 0;
    for o in &outcomes {
        let c = |k: &str| o.counters.as_ref().and_then(|v| v[k].as_u64()).unwrap_or(0);
        println!(
            "{:<14} {:>5} {:>10} {:>9} {:>8} {:>10}",
            o.name,
            o.code.map_or("kill".to_string(), |c| c.to_string()),
            c("received"),
            c("rejected"),
            c("dropped"),
            c("published")
        );
        if o.code != Some(0) {
            failed.push(o.name.clone());
        }
        lost += c("dropped") + c("rejected");
    }
    tracing::info!(
        prefix = %prefix,
        seconds = format!("{:.2}", started.elapsed().as_secs_f64()),
        removed_resources = removed,
        left_in_shm = run_shm_objects(&prefix),
        "run finished"
    );
    // A paced run's clock starts at the replays' common start, after the start delay.
    let wall = clock_start.elapsed().as_secs_f64().max(1e-9);
    let complete = first_failure.is_none() && failed.is_empty();
    if let (Some((t0, t1)), true) = (mission, complete) {
        let span = (t1 - t0) as f64 * 1e-9;
        println!(
            "{span:.0} s of mission time in {wall:.2} s{}: {:.1}× real time",
            if paced { " from the common start" } else { "" },
            span / wall
        );
    }
    if complete {
        // The run summary: every node's counters and, with truth, the metrics.
        let out = out_dir.clone();
        let nodes: serde_json::Map<String, serde_json::Value> = outcomes
            .iter()
            .map(|o| (o.name.clone(), o.counters.clone().unwrap_or_default()))
            .collect();
        let rows = read_csv::<ProductRow>(&partial(&out, PRODUCT_FILE))?.records;
        // The replays logged their files' rejections; here they are only summed up.
        let mut quiet = launch.clone();
        quiet.input.owned = padstream::formats::validation::FilesOwned::Nothing;
        let (data, _, inputs) = load_source_reported(&quiet)?;
        for report in inputs.iter().filter(|r| r.rejected > 0) {
            tracing::warn!("{report} (listed in summary.json)");
        }
        // The EKF's own rows for the gap-only comparison: the ekf node computes exactly these.
        let (ekf, _) = padstream::nodes::one_process::run_filter(&launch, &data)?;
        let gaps_path = partial(&out, GAPS_FILE);
        let gaps: Vec<padstream::nodes::product_assembly::GapSummary> = if launch.splices() {
            let text = std::fs::read_to_string(&gaps_path)
                .with_context(|| format!("reading {}", gaps_path.display()))?;
            serde_json::from_str(&text)
                .with_context(|| format!("parsing {}", gaps_path.display()))?
        } else {
            Vec::new()
        };
        let counts = padstream::nodes::one_process::RunCounts {
            nodes: nodes.into(),
            inputs,
        };
        let summary = write_summary(&out, &launch, &data, &ekf, &rows, &gaps, &counts)?;
        tracing::info!(summary = %summary.display(), "run summary written");
        if args.latency {
            report_latency(&latency_dir, &out, &nodes_of(&launch))?;
        }
    }
    if !complete {
        let nodes: serde_json::Map<String, serde_json::Value> = outcomes
            .iter()
            .map(|o| {
                let v = serde_json::json!({"exit": o.code, "counters": o.counters});
                (o.name.clone(), v)
            })
            .collect();
        let cause = match &first_failure {
            Some(first) => format!("{first}; the other nodes were stopped"),
            None => format!("node(s) failed: {}", failed.join(", ")),
        };
        stopped(&cause, nodes.into())?;
        bail!("{cause}");
    }
    if lost > 0 {
        bail!("{lost} message(s) were dropped or rejected");
    }
    Ok(())
}

/// A node being supervised: its name, process, stdout reader, and exit code once it ended
/// (`Some(None)`: ended by a signal).
type Running = (
    String,
    tokio::process::Child,
    tokio::task::JoinHandle<Option<serde_json::Value>>,
    Option<Option<i32>>,
);

/// Stops the nodes still running: SIGTERM, up to `grace` for them to drain and flush (the
/// product node writes out what it has), then SIGKILL. All are reaped before it returns, so
/// none re-creates the run's shared memory after it is removed.
async fn stop_nodes(running: &mut [Running], grace: std::time::Duration) {
    for (_, child, _, exit) in running.iter() {
        if exit.is_none()
            && let Some(pid) = child.id().and_then(|p| i32::try_from(p).ok())
        {
            let _ = nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(pid),
                nix::sys::signal::Signal::SIGTERM,
            );
        }
    }
    let deadline = tokio::time::Instant::now() + grace;
    for (name, child, _, exit) in running.iter_mut() {
        if exit.is_some() {
            continue;
        }
        match tokio::time::timeout_at(deadline, child.wait()).await {
            Ok(status) => *exit = Some(status.ok().and_then(|s| s.code())),
            Err(_) => {
                tracing::warn!(node = %name, "did not stop within the grace period; killing it");
                let _ = child.start_kill();
                *exit = Some(child.wait().await.ok().and_then(|s| s.code()));
            }
        }
    }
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
            ProgressStyle::with_template("{spinner} mission {pos}/{len} s {bar:40} {msg} ({eta})")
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
        bar.set_message(format!("{:.1}× real time", done / wall));
    }
}

/// The names of the gyro replay and the product node, whose logs are joined.
fn nodes_of(launch: &Launch) -> (Option<String>, Option<String>) {
    let find = |k: NodeKind| {
        launch
            .nodes
            .iter()
            .find(|n| n.kind == k)
            .map(|n| n.name.clone())
    };
    (find(NodeKind::GyroReplay), find(NodeKind::Product))
}

/// Joins the latency logs, prints the distribution and writes `latency.json`. The first 10 s
/// of mission time are start-up (connections, a replay ready late) and left out.
fn report_latency(
    dir: &Path,
    out: &Path,
    (gyro, product): &(Option<String>, Option<String>),
) -> anyhow::Result<()> {
    let (Some(gyro), Some(product)) = (gyro, product) else {
        bail!("--latency needs a gyro-replay and a product node");
    };
    let sent = padstream::nodes::latency::read_log(&dir.join(format!("{gyro}.csv")))?;
    let received = padstream::nodes::latency::read_log(&dir.join(format!("{product}.csv")))?;
    let Some(stats) = padstream::nodes::latency::latency_stats(&sent, &received, 10_000_000_000)
    else {
        bail!("latency: no epoch was both sent and received after the first 10 s");
    };
    println!(
        "gyro → product latency over {} epochs: p50 {:.0} µs, p90 {:.0} µs, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs",
        stats.epochs, stats.p50_us, stats.p90_us, stats.p99_us, stats.p999_us, stats.max_us
    );
    let path = out.join("latency.json");
    std::fs::write(&path, serde_json::to_string_pretty(&stats)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
