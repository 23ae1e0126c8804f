//! `padstream launch`: runs a launch file's pipeline as separate processes on the bus.
//!
//! The launcher makes a unique bus prefix for the run, starts the consumers before the
//! producers (product, ekf, then the replays, which wait for their subscribers to be
//! connected), forwards Ctrl-C, waits for every node, prints their counters, removes the run's
//! shared-memory resources, and fails if a node failed or anything was dropped or rejected.

use std::path::{Path, PathBuf};
use std::process::Stdio;

use anyhow::{Context, bail};
use padstream::formats::csv::read_csv;
use padstream::launch::{Launch, NodeKind};
use padstream::offline::ProductRow;
use padstream::pipeline::{PRODUCT_FILE, load_source, write_summary};
use padstream_messages::topics::{RunPrefix, remove_run_resources, run_shm_objects};
use tokio::io::AsyncReadExt;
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
}

fn binary(kind: NodeKind) -> &'static str {
    match kind {
        NodeKind::GyroReplay => "padstream-gyro-replay",
        NodeKind::StarReplay => "padstream-star-replay",
        NodeKind::Ekf => "padstream-ekf",
        NodeKind::Product => "padstream-product",
    }
}

/// Consumers first: a producer waits for its subscribers, so they must exist.
fn start_order(kind: NodeKind) -> u8 {
    match kind {
        NodeKind::Product => 0,
        NodeKind::Ekf => 1,
        NodeKind::StarReplay => 2,
        NodeKind::GyroReplay => 3,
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
    let launch = Launch::from_file(&args.launch)?;
    if let Some(s) = &args.speed {
        padstream::launch::parse_speed(s).map_err(anyhow::Error::msg)?;
    }
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let prefix = RunPrefix::new(&format!("r{}x{nanos}", std::process::id()))?;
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
    let outcomes = runtime.block_on(async {
        let mut children = Vec::new();
        for node in &nodes {
            let mut cmd = Command::new(locate(binary(node.kind))?);
            cmd.arg("--launch")
                .arg(&args.launch)
                .arg("--prefix")
                .arg(prefix.as_str())
                .args(&node.args)
                .stdout(Stdio::piped())
                .kill_on_drop(true);
            if let Some(s) = &args.speed {
                cmd.arg("--speed").arg(s);
            }
            if let Some(o) = &args.out {
                cmd.arg("--out").arg(o);
            }
            let child = cmd
                .spawn()
                .with_context(|| format!("starting node `{}`", node.name))?;
            children.push((node.name.clone(), child));
        }
        // Read each node's stdout (its counters) while it runs.
        let mut running = Vec::new();
        for (name, mut child) in children {
            let stdout = child.stdout.take();
            let reader = tokio::spawn(async move {
                let mut text = String::new();
                if let Some(mut out) = stdout {
                    let _ = out.read_to_string(&mut text).await;
                }
                text
            });
            running.push((name, child, reader, None::<Option<i32>>));
        }
        // Supervise: when a node fails, stop the others (they would wait for it forever).
        let mut failing: Option<String> = None;
        loop {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {
                    for (_, child, _, _) in running.iter_mut() {
                        let _ = child.start_kill();
                    }
                    bail!("interrupted: the run's nodes were stopped");
                }
                _ = tokio::time::sleep(std::time::Duration::from_millis(20)) => {}
            }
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
                for (_, child, _, exit) in running.iter_mut() {
                    if exit.is_none() {
                        let _ = child.start_kill();
                    }
                }
            }
            if running.iter().all(|r| r.3.is_some()) {
                break;
            }
        }
        let mut outcomes = Vec::new();
        for (name, _, reader, exit) in running {
            let stdout = reader.await.unwrap_or_default();
            let counters = stdout
                .lines()
                .rev()
                .find_map(|l| serde_json::from_str::<serde_json::Value>(l).ok());
            outcomes.push(Outcome {
                name,
                code: exit.flatten(),
                counters,
            });
        }
        Ok::<_, anyhow::Error>((outcomes, failing))
    });
    let removed = remove_run_resources(&prefix);
    let (outcomes, first_failure) = outcomes?;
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
    if first_failure.is_none() && failed.is_empty() {
        // The run summary: every node's counters and, with truth, the metrics.
        let out = args.out.clone().unwrap_or_else(|| launch.out.clone());
        let nodes: serde_json::Map<String, serde_json::Value> = outcomes
            .iter()
            .map(|o| (o.name.clone(), o.counters.clone().unwrap_or_default()))
            .collect();
        let rows = read_csv::<ProductRow>(&out.join(PRODUCT_FILE))?.records;
        let estimates: Vec<_> = rows.iter().map(|r| r.estimate).collect();
        let (data, _) = load_source(&launch)?;
        let summary = write_summary(&out, &launch, &data, &estimates, nodes.into())?;
        tracing::info!(summary = %summary.display(), "run summary written");
    }
    if let Some(first) = first_failure {
        bail!("{first}; the other nodes were stopped");
    }
    if !failed.is_empty() {
        bail!("node(s) failed: {}", failed.join(", "));
    }
    if lost > 0 {
        bail!("{lost} message(s) were dropped or rejected");
    }
    Ok(())
}
