//! `padstream soak`: a seeded random scenario of many starless intervals and injected faults,
//! run through the launched processes, watched while it runs and checked at the end.
//!
//! The plan (scenario, gaps, faults) is `padstream::launch::soak`; the invariants are
//! `padstream::launch::soak_checks`. Here: the monitor that samples every node's memory and
//! CPU each wall second and sends the faults, the `run --offline` beside it, the report.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use padstream::launch::process_stats;
use padstream::launch::soak::{FAULT_NODES, FaultKind, SOAK_RETENTION_S, SoakPlan, SoakSpec};
use padstream::launch::soak_checks::{self, InjectedFault, Invariant, ResourceSample};
use padstream::nodes::run_outputs::write_atomically;
use padstream::offline::Method;
use padstream_messages::topics::{RunPrefix, run_resources_left};

use crate::launch::{self, Monitor};

/// Arguments of `padstream soak`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Simulated hours.
    #[arg(long, default_value_t = 3.0)]
    hours: f64,
    /// Starless intervals (at least 5: one at the start, one at the end, one longer than the
    /// batch buffer, a back-to-back pair).
    #[arg(long, default_value_t = 8)]
    gaps: u32,
    /// Faults: SIGKILL or SIGSTOP of a random node at a random mission time.
    #[arg(long, default_value_t = 0)]
    faults: u32,
    /// Replay speed: `max` or a factor of real time.
    #[arg(long, default_value = "max")]
    speed: String,
    /// Seed of the scenario and the plan.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The EKF's states.
    #[arg(long, default_value_t = 15)]
    states: u8,
    /// The splice method (rts6, rts15, batch6, batch15).
    #[arg(long, default_value = "rts15")]
    splice: Method,
    /// Wall seconds a node may make no progress before the launcher names it stalled (what a
    /// SIGSTOP costs).
    #[arg(long, default_value_t = 5.0)]
    stall_timeout: f64,
    /// Output directory: the scenario, the launch file, the run, the offline run, soak.json,
    /// soak.png.
    #[arg(long)]
    out: PathBuf,
}

/// The launched run's watcher: samples and faults.
struct SoakMonitor {
    started: Instant,
    faults: Vec<padstream::launch::soak::PlannedFault>,
    next_fault: usize,
    injected: Vec<InjectedFault>,
    samples: Vec<ResourceSample>,
    next_sample_s: f64,
    attempt: u32,
    prefixes: Vec<RunPrefix>,
    gap_ends: Vec<f64>,
    /// The product's input now, s of mission time (health reports: it can trail the rows
    /// written by a heartbeat at full speed).
    input_s: f64,
    /// The furthest input of this attempt, s.
    reached_s: f64,
    /// The furthest input of the previous attempt: no fault until the pipeline is back there
    /// (the launcher measures the recovery by the same input, from where it failed).
    resume_s: f64,
}

impl SoakMonitor {
    fn sample(&mut self, running: &[(String, u32)], mission_s: f64, wall_s: f64) {
        let me = ("launcher".to_string(), std::process::id());
        for (node, pid) in running.iter().chain(std::iter::once(&me)) {
            if let Some(s) = process_stats::sample(*pid) {
                self.samples.push(ResourceSample {
                    wall_s,
                    mission_s,
                    attempt: self.attempt,
                    node: node.clone(),
                    rss_bytes: s.rss_bytes,
                    peak_rss_bytes: s.peak_rss_bytes,
                    cpu_s: s.cpu_s,
                });
            }
        }
    }

    /// Sends the due fault to its node, if that is our child.
    fn inject(&mut self, running: &[(String, u32)], mission_s: f64, wall_s: f64) {
        let Some(f) = self.faults.get(self.next_fault).cloned() else {
            return;
        };
        // One fault per attempt: the next waits until the launcher has restarted after this
        // one, and until the pipeline is back where it struck (a fault inside a recovery
        // would test the recovery of a recovery, and blur which fault a restart answers).
        let this_attempt = self
            .injected
            .iter()
            .any(|i| i.injected && i.attempt == self.attempt);
        let recovering = self.input_s < self.resume_s;
        if mission_s < f.at_s || this_attempt || recovering {
            return;
        }
        self.next_fault += 1;
        // The planned node, or if it has finished its work (a replay that sent everything
        // ends early at full speed), the next pipeline node that still runs.
        let k = FAULT_NODES.iter().position(|n| *n == f.node).unwrap_or(0);
        let target = (0..FAULT_NODES.len())
            .map(|i| FAULT_NODES[(k + i) % FAULT_NODES.len()])
            .find_map(|name| {
                running
                    .iter()
                    .find(|(n, p)| n == name && is_our_child(*p))
                    .map(|(n, p)| (n.clone(), *p))
            });
        let signal = match f.kind {
            FaultKind::Kill => nix::sys::signal::Signal::SIGKILL,
            FaultKind::Stop => nix::sys::signal::Signal::SIGSTOP,
        };
        let sent = target
            .as_ref()
            .and_then(|(_, p)| i32::try_from(*p).ok())
            .is_some_and(|p| nix::sys::signal::kill(nix::unistd::Pid::from_raw(p), signal).is_ok());
        let node = target.map_or_else(|| f.node.clone(), |(n, _)| n);
        println!(
            "fault {} of {}: {} {node} at {mission_s:.0} s of mission time{}{}",
            self.next_fault,
            self.faults.len(),
            match f.kind {
                FaultKind::Kill => "SIGKILL",
                FaultKind::Stop => "SIGSTOP",
            },
            if node == f.node {
                String::new()
            } else {
                format!(" (planned for {}, which had finished)", f.node)
            },
            if sent {
                ""
            } else {
                " — not sent: no pipeline node is running"
            }
        );
        self.injected.push(InjectedFault {
            planned: f,
            node,
            injected: sent,
            mission_s,
            wall_s,
            attempt: self.attempt,
        });
    }
}

/// Whether `pid` is a child of this process (a pid of an ended node may have been reused).
fn is_our_child(pid: u32) -> bool {
    process_stats::parent(pid) == Some(std::process::id())
}

impl Monitor for SoakMonitor {
    fn attempt(&mut self, attempt: u32, prefix: &RunPrefix) {
        self.attempt = attempt;
        // The previous attempt got this far: the launcher counts the recovery from there.
        self.resume_s = self.reached_s;
        self.reached_s = 0.0;
        self.prefixes.push(prefix.clone());
    }

    fn tick(
        &mut self,
        running: &[(String, u32)],
        mission_ns: i64,
        input_ns: i64,
    ) -> Option<String> {
        let wall_s = self.started.elapsed().as_secs_f64();
        let mission_s = mission_ns as f64 * 1e-9;
        self.input_s = input_ns as f64 * 1e-9;
        self.reached_s = self.reached_s.max(self.input_s);
        if wall_s >= self.next_sample_s {
            self.next_sample_s = wall_s.floor() + 1.0;
            self.sample(running, mission_s, wall_s);
        }
        self.inject(running, mission_s, wall_s);
        let gaps = self.gap_ends.iter().filter(|&&e| e <= mission_s).count();
        Some(format!(
            "gaps {gaps}/{}, faults {}/{}",
            self.gap_ends.len(),
            self.injected.len(),
            self.faults.len()
        ))
    }
}

/// The product files the offline run must reproduce.
const PRODUCTS: [&str; 4] = [
    "product.csv",
    "product.aem",
    "quicklook.csv",
    "quicklook.aem",
];

pub fn run(args: Args) -> anyhow::Result<()> {
    let spec = SoakSpec {
        hours: args.hours,
        gaps: args.gaps,
        faults: args.faults,
        seed: args.seed,
        states: args.states,
        splice: args.splice,
        stall_timeout_s: args.stall_timeout,
    };
    let plan = SoakPlan::draw(&spec)?;
    padstream::launch::parse_speed(&args.speed).map_err(|e| anyhow::anyhow!("--speed: {e}"))?;
    let out = args.out.clone();
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    // A previous soak's report must not pass for this one's if this one dies.
    for f in ["soak.json", "soak.png"] {
        let _ = std::fs::remove_file(out.join(f));
    }
    let scenario_path = out.join("soak-scenario.toml");
    let scenario = toml::to_string(&plan.scenario()).context("writing the soak's scenario")?;
    write_atomically(&scenario_path, &scenario)?;
    let launch_path = out.join("soak.toml");
    write_atomically(&launch_path, &plan.launch_toml("soak-scenario.toml"))?;
    let run_dir = out.join("run");
    let offline_dir = out.join("offline");
    let created = std::env::var("SOURCE_DATE_EPOCH")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs())
        });
    println!(
        "soak: {} h, {} gaps, {} faults, seed {} → {}",
        spec.hours,
        plan.gaps.len(),
        plan.faults.len(),
        spec.seed,
        out.display()
    );
    let started = Instant::now();
    let mut monitor = SoakMonitor {
        started,
        faults: plan.faults.clone(),
        next_fault: 0,
        injected: Vec::new(),
        samples: Vec::new(),
        next_sample_s: 0.0,
        attempt: 0,
        prefixes: Vec::new(),
        gap_ends: plan.gaps.iter().map(|g| f64::from(g.end_s)).collect(),
        input_s: 0.0,
        reached_s: 0.0,
        resume_s: 0.0,
    };
    let launched = launch::run_monitored(
        launch::Args::for_soak(
            launch_path.clone(),
            Some(args.speed.clone()),
            run_dir.clone(),
            created,
        ),
        &mut monitor,
    );
    let launch_wall_s = started.elapsed().as_secs_f64();
    if let Err(e) = &launched {
        println!("the launched run failed: {e:#}");
    }
    let left: Vec<PathBuf> = monitor
        .prefixes
        .iter()
        .flat_map(run_resources_left)
        .collect();
    let offline_started = Instant::now();
    let offline = run_offline(&launch_path, &offline_dir, created);
    let offline_wall_s = offline_started.elapsed().as_secs_f64();
    if let Err(e) = &offline {
        println!("the offline run failed: {e:#}");
    }

    // A launch that failed left the previous run's committed files in place (and its
    // `summary.json.partial`): nothing of them may pass for this run's.
    let summary: serde_json::Value = if launched.is_ok() {
        read_json(&run_dir.join("summary.json"))
    } else {
        read_json(&run_dir.join("summary.json.partial"))
    }
    .unwrap_or(serde_json::Value::Null);
    let not_committed = |name: &'static str| Invariant {
        name,
        pass: false,
        detail: "the launched run did not complete: it committed no product to check".into(),
        figures: serde_json::Value::Null,
    };
    let span_s = f64::from(spec.span_s());
    let period_ns = 100_000_000;
    let end_ns = (span_s * 1e9) as i64;
    // The first star fix: the first frame after the start gap (a random dropout may delay it
    // a few frames).
    let first_fix_by_ns = plan.gaps.first().map_or(0, |g| i64::from(g.end_s) + 10) * 1_000_000_000;
    let rows = |file: &str| {
        if launched.is_ok() {
            soak_checks::rows_per_epoch(&run_dir.join(file), first_fix_by_ns, period_ns, end_ns)
        } else {
            (not_committed("rows_per_epoch"), None)
        }
    };
    let (product_rows, first_row) = rows("product.csv");
    let (quicklook_rows, _) = rows("quicklook.csv");
    let mut invariants: Vec<Invariant> = vec![
        Invariant {
            name: "run_completed",
            pass: launched.is_ok() && summary["complete"].as_bool() == Some(true),
            detail: match &launched {
                Ok(()) => "the launched run completed and committed its product".into(),
                Err(e) => format!("{e:#}"),
            },
            figures: serde_json::json!({"wall_s": launch_wall_s}),
        },
        product_rows,
        quicklook_rows,
        soak_checks::no_drops(&summary),
    ];
    let (gaps_inv, gap_outcomes) = soak_checks::gaps_handled(
        &summary,
        &plan.gaps,
        first_row.map_or(0.0, |t| t as f64 * 1e-9),
        (end_ns - period_ns) as f64 * 1e-9,
    );
    invariants.push(gaps_inv);
    invariants.push(match &offline {
        _ if launched.is_err() => not_committed("identical_to_offline"),
        Ok(()) => soak_checks::identical_to_offline(&run_dir, &offline_dir, &PRODUCTS),
        Err(e) => Invariant {
            name: "identical_to_offline",
            pass: false,
            detail: format!("the offline run failed: {e:#}"),
            figures: serde_json::Value::Null,
        },
    });
    let (faults_inv, faults) = soak_checks::faults_recovered(&monitor.injected, &summary);
    invariants.push(faults_inv);
    // Full buffers: the batch node's retention, which is longer than the product's lag and
    // the definitive smoother's window. Judged until the gap at the end of the data begins
    // (its rows are held until the streams end).
    let warm_s = SOAK_RETENTION_S;
    let judged_until_s = plan.gaps.last().map_or(span_s, |g| f64::from(g.start_s));
    invariants.push(soak_checks::memory_bounded(
        &monitor.samples,
        monitor.attempt,
        warm_s,
        judged_until_s,
    ));
    invariants.push(soak_checks::no_shared_memory_left(&left));

    let nodes = node_table(&monitor.samples, monitor.attempt);
    let latency = read_json(&run_dir.join("latency.json")).unwrap_or(serde_json::Value::Null);
    let report = serde_json::json!({
        "spec": {
            "hours": spec.hours, "gaps": spec.gaps, "faults": spec.faults, "seed": spec.seed,
            "states": spec.states, "splice": spec.splice.name(), "speed": args.speed,
            "stall_timeout_s": spec.stall_timeout_s, "retention_s": SOAK_RETENTION_S,
        },
        "pass": invariants.iter().all(|i| i.pass),
        "invariants": invariants,
        "gaps": gap_outcomes,
        "faults": faults,
        "nodes": nodes,
        "drops": summary["nodes"].as_object().map(|n| n.iter()
            .map(|(k, v)| (k.clone(), v["dropped"].clone())).collect::<serde_json::Map<_, _>>()),
        "latency": latency,
        "attempts": monitor.attempt,
        "wall_s": {"launch": launch_wall_s, "offline": offline_wall_s},
        "mission_s": span_s,
        "real_time_factor": span_s / launch_wall_s.max(1e-9),
        "memory_judged_s": [warm_s, judged_until_s],
        "samples": monitor.samples,
    });
    let json_path = out.join("soak.json");
    write_atomically(&json_path, &(serde_json::to_string_pretty(&report)? + "\n"))?;
    if let Err(e) = draw(&out.join("soak.png"), &plan, &monitor, span_s) {
        println!("soak.png: {e}");
    }
    print_table(&invariants, &nodes, launch_wall_s, span_s);
    println!("soak report: {}", json_path.display());
    let broken: Vec<&str> = invariants
        .iter()
        .filter(|i| !i.pass)
        .map(|i| i.name)
        .collect();
    if !broken.is_empty() {
        bail!("soak invariant(s) broken: {}", broken.join(", "));
    }
    Ok(())
}

fn read_json(path: &Path) -> anyhow::Result<serde_json::Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

/// `padstream run --offline` of the soak's launch file, in a process of its own (its memory is
/// not the launcher's), stamped with the launched run's creation date.
fn run_offline(launch: &Path, out: &Path, created: u64) -> anyhow::Result<()> {
    let exe = std::env::current_exe().context("locating the padstream binary")?;
    let status = std::process::Command::new(exe)
        .arg("run")
        .arg("--offline")
        .arg(launch)
        .arg("--out")
        .arg(out)
        .env("SOURCE_DATE_EPOCH", created.to_string())
        .stdout(std::process::Stdio::null())
        .status()
        .context("starting `padstream run --offline`")?;
    if !status.success() {
        bail!("`padstream run --offline {}` {status}", launch.display());
    }
    Ok(())
}

/// Per node: peak resident memory (any attempt), the final attempt's last reading and CPU.
fn node_table(samples: &[ResourceSample], last: u32) -> serde_json::Value {
    let mut names: Vec<&str> = samples.iter().map(|s| s.node.as_str()).collect();
    names.sort_unstable();
    names.dedup();
    names
        .into_iter()
        .map(|n| {
            let of = || samples.iter().filter(move |s| s.node == n);
            let peak = of().map(|s| s.peak_rss_bytes).max().unwrap_or(0);
            let fin = of().rfind(|s| s.attempt == last);
            (
                n.to_string(),
                serde_json::json!({
                    "peak_rss_bytes": peak,
                    "final_rss_bytes": fin.map(|s| s.rss_bytes),
                    "final_cpu_s": fin.map(|s| s.cpu_s),
                    "samples": of().count(),
                }),
            )
        })
        .collect::<serde_json::Map<_, _>>()
        .into()
}

fn print_table(invariants: &[Invariant], nodes: &serde_json::Value, wall_s: f64, span_s: f64) {
    println!(
        "\n{span_s:.0} s of mission time in {wall_s:.1} s: {:.0}× real time",
        span_s / wall_s.max(1e-9)
    );
    println!(
        "{:<14} {:>10} {:>10} {:>8}",
        "node", "peak MB", "final MB", "CPU s"
    );
    if let Some(nodes) = nodes.as_object() {
        for (n, v) in nodes {
            let mb = |k: &str| {
                v[k].as_u64()
                    .map_or("-".into(), |b| format!("{:.1}", b as f64 / 1e6))
            };
            println!(
                "{n:<14} {:>10} {:>10} {:>8}",
                mb("peak_rss_bytes"),
                mb("final_rss_bytes"),
                v["final_cpu_s"]
                    .as_f64()
                    .map_or("-".into(), |c| format!("{c:.1}"))
            );
        }
    }
    println!();
    for i in invariants {
        println!(
            "{} {:<26} {}",
            if i.pass { "PASS" } else { "FAIL" },
            i.name,
            i.detail
        );
    }
}

fn draw(file: &Path, plan: &SoakPlan, m: &SoakMonitor, span_s: f64) -> anyhow::Result<()> {
    let mut series: Vec<padstream::plot::MemorySeries> = Vec::new();
    for s in m.samples.iter().filter(|s| s.node != "launcher") {
        let point = (s.mission_s, s.rss_bytes as f64 / 1e6);
        match series
            .iter_mut()
            .find(|(n, a, _)| *n == s.node && *a == s.attempt)
        {
            Some(x) => x.2.push(point),
            None => series.push((s.node.clone(), s.attempt, vec![point])),
        }
    }
    let gaps: Vec<(f64, f64)> = plan
        .gaps
        .iter()
        .map(|g| (f64::from(g.start_s), f64::from(g.end_s)))
        .collect();
    let faults: Vec<(f64, String)> = m
        .injected
        .iter()
        .map(|f| {
            let verb = match f.planned.kind {
                FaultKind::Kill => "kill",
                FaultKind::Stop => "stop",
            };
            (f.mission_s, format!("{verb} {}", f.node))
        })
        .collect();
    let title = format!(
        "padstream soak: {} h, {} gaps, {} faults, seed {} — resident memory per node",
        plan.spec.hours,
        plan.gaps.len(),
        plan.faults.len(),
        plan.spec.seed
    );
    padstream::plot::soak_memory(file, &title, &series, &gaps, &faults, span_s)?;
    Ok(())
}
