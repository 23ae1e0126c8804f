//! One attempt of a launched run: its nodes started on a bus prefix of their own, watched —
//! exits, health reports, stalls (`padstream::nodes::supervision`) — until they have all
//! ended, a required node failed or stalled, or a signal stopped the run.
//!
//! An optional node that fails is let go: its dead ports are removed from the bus at once (a
//! lossless publisher would otherwise wait on its full queue) and the others go on.

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::Arc;
use std::sync::atomic::{AtomicI64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use padstream::launch::{NodeKind, NodeSpec};
use padstream::nodes::supervision::{HealthReport, Watch};
use padstream_messages::topics::{RunPrefix, remove_dead_nodes};
use tokio::io::AsyncBufReadExt;
use tokio::process::Command;

/// How a node ended.
#[derive(Debug, Clone)]
pub struct NodeOutcome {
    /// Its name.
    pub name: String,
    /// Exit code; `None`: ended by a signal (or never reaped).
    pub code: Option<i32>,
    /// Its counters line, if it printed one.
    pub counters: Option<serde_json::Value>,
    /// The run summary it accumulated (the product node's `{"summary": …}` line).
    pub summary: Option<serde_json::Value>,
}

/// An optional node the run went on without.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Lost {
    /// Its name.
    pub node: String,
    /// Why.
    pub cause: String,
    /// Wall seconds since the launch.
    pub wall_time_s: f64,
    /// Mission time the product had reached, s.
    pub mission_time_s: f64,
}

/// How an attempt ended.
pub enum AttemptEnd {
    /// Every node ended (optional ones may have been lost on the way).
    Finished(Vec<NodeOutcome>),
    /// A required node failed or stalled; the others were stopped.
    Failed {
        /// The node.
        node: String,
        /// What happened, in words.
        cause: String,
        /// The other nodes' ends.
        outcomes: Vec<NodeOutcome>,
    },
    /// SIGINT or SIGTERM stopped the run.
    Stopped {
        /// Which, in words.
        cause: String,
        /// The nodes' ends.
        outcomes: Vec<NodeOutcome>,
    },
}

/// What an attempt needs to know.
pub struct Attempt<'a> {
    /// The launch file, as given to the nodes.
    pub launch_file: &'a Path,
    /// The nodes, in start order.
    pub nodes: &'a [NodeSpec],
    /// This attempt's bus prefix.
    pub prefix: &'a RunPrefix,
    /// Arguments every node gets (speed, out, input policy).
    pub common_args: Vec<String>,
    /// The replays' common start (ns since the UNIX epoch), in a paced run.
    pub wall_start: Option<u128>,
    /// Where the latency logs go, if measured.
    pub latency_dir: Option<PathBuf>,
    /// A node stalled this long counts as failed.
    pub stall_timeout: Duration,
    /// What a stopped node gets to drain and flush.
    pub grace: Duration,
    /// Whether a failure of this node, for this cause, will be recovered (then the
    /// attempt's nodes are killed at once: their outputs are recomputed).
    pub recoverable: &'a dyn Fn(&str, &str) -> bool,
    /// The product's progress (mission ns written), updated from its stdout.
    pub done_ns: Arc<AtomicI64>,
    /// The product's input progress (mission ns of the latest estimate it took), from its
    /// health reports: unlike the rows written, it does not wait inside a gap for the splice.
    pub input_ns: Arc<AtomicI64>,
    /// When the launch started.
    pub launched: Instant,
    /// When the launch started, s since the UNIX epoch: the product's creation date.
    pub created_unix_s: u64,
    /// The run's resolved filter tuning (JSON, `FilterTuning`), given to external nodes as
    /// `--tuning FILE`: a plug-in filters with the values padstream's own filter would.
    pub tuning_file: &'a Path,
    /// The nodes running now, `(name, pid)`, for a monitor of the launch (the soak).
    pub running: Arc<std::sync::Mutex<Vec<(String, u32)>>>,
}

/// The nodes' glibc allocator setting: blocks of 128 KiB and more are mapped on their own.
pub const GLIBC_TUNABLES: &str = "glibc.malloc.mmap_threshold=131072";

fn binary(kind: NodeKind) -> &'static str {
    match kind {
        // Its own program (`program`); the name only for messages.
        NodeKind::External => "external",
        NodeKind::GyroReplay => "padstream-gyro-replay",
        NodeKind::StarReplay => "padstream-star-replay",
        NodeKind::Ekf => "padstream-ekf",
        NodeKind::GapDetector => "padstream-gap-detector",
        NodeKind::Batch => "padstream-batch",
        NodeKind::Product => "padstream-product",
        NodeKind::Recorder => "padstream-recorder",
    }
}

/// How many subscribers of a node's output stream its publishers wait for.
fn consumers(node: &NodeSpec, nodes: &[NodeSpec]) -> usize {
    let count = |ks: &[NodeKind]| nodes.iter().filter(|n| ks.contains(&n.kind)).count();
    let filters = nodes.iter().filter(|n| n.is_filter()).count();
    // A recorder subscribes to every published topic.
    let recorders = count(&[NodeKind::Recorder]);
    match node.kind {
        NodeKind::GyroReplay | NodeKind::StarReplay => {
            filters + count(&[NodeKind::GapDetector, NodeKind::Batch]) + recorders
        }
        NodeKind::Ekf | NodeKind::GapDetector | NodeKind::Batch | NodeKind::External => {
            count(&[NodeKind::Product]) + recorders
        }
        NodeKind::Product | NodeKind::Recorder => 0,
    }
}

/// The program a node runs: padstream's service binary, or an external node's command.
fn program(node: &NodeSpec) -> anyhow::Result<PathBuf> {
    if node.kind != NodeKind::External {
        return locate(binary(node.kind));
    }
    let name = node.command.first().map(String::as_str).unwrap_or_default();
    let path = PathBuf::from(name);
    if name.contains('/') {
        if !path.is_file() {
            bail!("node `{}`: {name}: no such program", node.name);
        }
        return Ok(path);
    }
    // A bare name: padstream's own plug-ins (the template) beside its binaries, then the
    // PATH.
    let beside = locate(name).ok().into_iter();
    beside
        .chain(
            std::env::var_os("PATH")
                .iter()
                .flat_map(std::env::split_paths)
                .map(|dir| dir.join(name)),
        )
        .find(|p| p.is_file())
        .with_context(|| {
            format!(
                "node `{}`: `{name}` is neither beside padstream nor on the PATH",
                node.name
            )
        })
}

/// The service binaries live beside this one (cargo builds the workspace's binaries into one
/// directory).
pub fn locate(name: &str) -> anyhow::Result<PathBuf> {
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

/// Every binary the nodes need, found before anything starts.
pub fn locate_all(nodes: &[NodeSpec]) -> anyhow::Result<()> {
    nodes.iter().try_for_each(|n| program(n).map(|_| ()))
}

/// What a node's stdout ended with: its counters line and, from the product, the summary.
type Lines = (Option<serde_json::Value>, Option<serde_json::Value>);

/// A node being supervised.
struct Running {
    spec: NodeSpec,
    child: tokio::process::Child,
    reader: tokio::task::JoinHandle<Lines>,
    /// Exit code once it ended (`Some(None)`: by a signal).
    exit: Option<Option<i32>>,
}

impl Attempt<'_> {
    fn command(&self, node: &NodeSpec) -> anyhow::Result<Command> {
        let mut cmd = Command::new(program(node)?);
        cmd.args(node.command.iter().skip(1));
        // Sends wait a little longer than the supervisor does: a stall is the supervisor's
        // to handle, before a producer gives up and counts a drop.
        let patience = self.stall_timeout + padstream::nodes::supervision::WAITED_ON;
        cmd.arg("--launch")
            .arg(self.launch_file)
            .arg("--prefix")
            .arg(self.prefix.as_str())
            .arg("--name")
            .arg(&node.name)
            .arg("--consumers")
            .arg(consumers(node, self.nodes).to_string())
            .arg("--stall-timeout")
            .arg(patience.as_secs_f64().to_string())
            .args(&node.args)
            .args(&self.common_args)
            .args(
                (node.kind == NodeKind::External)
                    .then_some(["--tuning".as_ref(), self.tuning_file.as_os_str()])
                    .into_iter()
                    .flatten(),
            )
            .env(
                padstream::nodes::supervision::LAUNCHER_PID_ENV,
                std::process::id().to_string(),
            )
            .stdout(Stdio::piped())
            .kill_on_drop(true);
        // glibc raises its mmap threshold each time a large mapped block is freed, so that
        // later large buffers come from the heap and stay resident after they are freed: a
        // node's memory would stay at the peak of its largest splice for the rest of the run.
        // A fixed threshold keeps large buffers mapped and given back when freed.
        if std::env::var_os("GLIBC_TUNABLES").is_none() {
            cmd.env("GLIBC_TUNABLES", GLIBC_TUNABLES);
        }
        // Every attempt stamps the product with the launch's creation date: a recovered run
        // writes what the fault-free run would have (unless the user fixed the date).
        if std::env::var_os("SOURCE_DATE_EPOCH").is_none() {
            cmd.env("SOURCE_DATE_EPOCH", self.created_unix_s.to_string());
        }
        let replay = matches!(node.kind, NodeKind::GyroReplay | NodeKind::StarReplay);
        if let (Some(w), true) = (self.wall_start, replay) {
            cmd.arg("--wall-start").arg(w.to_string());
        }
        if let Some(dir) = &self.latency_dir
            && matches!(
                node.kind,
                NodeKind::GyroReplay | NodeKind::Ekf | NodeKind::Product
            )
        {
            cmd.arg("--latency-log")
                .arg(dir.join(format!("{}.csv", node.name)));
        }
        Ok(cmd)
    }

    /// Runs the attempt to its end.
    pub async fn run(&self, lost: &mut Vec<Lost>) -> anyhow::Result<AttemptEnd> {
        let (health_tx, health_rx) = std::sync::mpsc::channel();
        let mut running = Vec::new();
        for (index, node) in self.nodes.iter().enumerate() {
            let mut child = self
                .command(node)?
                .spawn()
                .with_context(|| format!("starting node `{}`", node.name))?;
            // Read the node's stdout while it runs: health and progress lines, then its
            // counters line.
            let stdout = child.stdout.take();
            let (done_ns, health) = (self.done_ns.clone(), health_tx.clone());
            let input_ns = (node.kind == NodeKind::Product).then(|| self.input_ns.clone());
            let reader = tokio::spawn(async move {
                let (mut counters, mut summary) = (None, None);
                let Some(out) = stdout else {
                    return (None, None);
                };
                let mut lines = tokio::io::BufReader::new(out).lines();
                while let Ok(Some(line)) = lines.next_line().await {
                    if let Some(r) = HealthReport::from_line(&line) {
                        if let (Some(input), Some(t)) = (&input_ns, r.progress_ns) {
                            input.store(t, Ordering::Relaxed);
                        }
                        let _ = health.send((index, r, Instant::now()));
                        continue;
                    }
                    let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) else {
                        continue;
                    };
                    if let Some(t) = v["progress_ns"].as_i64() {
                        done_ns.store(t, Ordering::Relaxed);
                    } else if v.get("node").is_some() {
                        counters = Some(v);
                    } else if let Some(s) = v.get("summary") {
                        summary = Some(s.clone());
                    }
                }
                (counters, summary)
            });
            if let (Ok(mut live), Some(pid)) = (self.running.lock(), child.id()) {
                live.push((node.name.clone(), pid));
            }
            running.push(Running {
                spec: node.clone(),
                child,
                reader,
                exit: None,
            });
        }
        let names: Vec<String> = self.nodes.iter().map(|n| n.name.clone()).collect();
        let mut watch = Watch::new(&names, Instant::now());
        let mut named = vec![false; names.len()];
        let mut terminate =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                .context("listening for SIGTERM")?;
        let failure = loop {
            tokio::select! {
                _ = terminate.recv() => {
                    stop_nodes(&mut running, self.grace).await;
                    let outcomes = collect(running).await;
                    return Ok(AttemptEnd::Stopped {
                        cause: "terminated (SIGTERM): the run's nodes were stopped".into(),
                        outcomes,
                    });
                }
                _ = tokio::signal::ctrl_c() => {
                    stop_nodes(&mut running, self.grace).await;
                    let outcomes = collect(running).await;
                    return Ok(AttemptEnd::Stopped {
                        cause: "interrupted: the run's nodes were stopped".into(),
                        outcomes,
                    });
                }
                _ = tokio::time::sleep(Duration::from_millis(20)) => {}
            }
            while let Ok((i, r, at)) = health_rx.try_recv() {
                watch.report(i, r, at);
            }
            let mut failure = None;
            for (i, r) in running.iter_mut().enumerate() {
                if r.exit.is_some() {
                    continue;
                }
                let Ok(Some(status)) = r.child.try_wait() else {
                    continue;
                };
                r.exit = Some(status.code());
                self.gone(&r.spec.name);
                watch.exited(i, Instant::now());
                if status.success() {
                    continue;
                }
                let cause = format!("node `{}` failed ({status})", r.spec.name);
                if r.spec.optional {
                    self.let_go(&r.spec, &cause, lost);
                } else if failure.is_none() {
                    failure = Some((r.spec.name.clone(), cause));
                }
            }
            let now = Instant::now();
            for stall in watch.stalls(now) {
                let r = &mut running[stall.node];
                if !named[stall.node] {
                    named[stall.node] = true;
                    tracing::warn!(node = %r.spec.name, "stalled: {}", stall.why);
                }
                if now.saturating_duration_since(stall.since) < self.stall_timeout {
                    continue;
                }
                let cause = format!(
                    "node `{}` stalled for {:.0} s: {}",
                    r.spec.name,
                    self.stall_timeout.as_secs_f64(),
                    stall.why
                );
                // A stopped or hung process is past asking: it is killed.
                let _ = r.child.start_kill();
                r.exit = Some(r.child.wait().await.ok().and_then(|s| s.code()));
                self.gone(&r.spec.name);
                watch.exited(stall.node, Instant::now());
                if r.spec.optional {
                    self.let_go(&r.spec, &cause, lost);
                } else if failure.is_none() {
                    failure = Some((r.spec.name.clone(), cause));
                }
            }
            if failure.is_some() || running.iter().all(|r| r.exit.is_some()) {
                break failure;
            }
        };
        let Some((node, cause)) = failure else {
            return Ok(AttemptEnd::Finished(collect(running).await));
        };
        if (self.recoverable)(&node, &cause) {
            tracing::warn!("{cause}; recovering the run");
            kill_nodes(&mut running).await;
        } else {
            tracing::error!("{cause}; stopping the run");
            stop_nodes(&mut running, self.grace).await;
        }
        Ok(AttemptEnd::Failed {
            node,
            cause,
            outcomes: collect(running).await,
        })
    }

    /// Node `name` has ended: no longer offered to the monitor (its pid may be reused).
    fn gone(&self, name: &str) {
        if let Ok(mut live) = self.running.lock() {
            live.retain(|(n, _)| n != name);
        }
    }

    /// Goes on without optional node `spec`.
    fn let_go(&self, spec: &NodeSpec, cause: &str, lost: &mut Vec<Lost>) {
        let removed = remove_dead_nodes(self.prefix);
        tracing::warn!(
            removed_bus_nodes = removed,
            "{cause}; the node is optional: the run goes on without it"
        );
        lost.push(Lost {
            node: spec.name.clone(),
            cause: cause.to_string(),
            wall_time_s: self.launched.elapsed().as_secs_f64(),
            mission_time_s: self.done_ns.load(Ordering::Relaxed) as f64 * 1e-9,
        });
    }
}

async fn collect(running: Vec<Running>) -> Vec<NodeOutcome> {
    let mut outcomes = Vec::new();
    for r in running {
        let (counters, summary) = r.reader.await.unwrap_or_default();
        outcomes.push(NodeOutcome {
            name: r.spec.name,
            code: r.exit.flatten(),
            counters,
            summary,
        });
    }
    outcomes
}

/// Kills the nodes still running at once and reaps them.
async fn kill_nodes(running: &mut [Running]) {
    for r in running.iter_mut().filter(|r| r.exit.is_none()) {
        let _ = r.child.start_kill();
        r.exit = Some(r.child.wait().await.ok().and_then(|s| s.code()));
    }
}

/// Stops the nodes still running: SIGTERM, up to `grace` for them to drain and flush (the
/// product node writes out what it has), then SIGKILL. All are reaped before it returns, so
/// none re-creates the run's shared memory after it is removed.
async fn stop_nodes(running: &mut [Running], grace: Duration) {
    for r in running.iter().filter(|r| r.exit.is_none()) {
        if let Some(pid) = r.child.id().and_then(|p| i32::try_from(p).ok()) {
            let _ = nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(pid),
                nix::sys::signal::Signal::SIGTERM,
            );
        }
    }
    let deadline = tokio::time::Instant::now() + grace;
    for r in running.iter_mut().filter(|r| r.exit.is_none()) {
        match tokio::time::timeout_at(deadline, r.child.wait()).await {
            Ok(status) => r.exit = Some(status.ok().and_then(|s| s.code())),
            Err(_) => {
                tracing::warn!(node = %r.spec.name, "did not stop within the grace period; killing it");
                let _ = r.child.start_kill();
                r.exit = Some(r.child.wait().await.ok().and_then(|s| s.code()));
            }
        }
    }
}
