//! The bus pipeline as real processes: streamed == offline byte for byte at any speed, runs
//! isolated from each other, and a killed node or Ctrl-C fails the run without leaving shared
//! memory or touching the previous run's product.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use common::{
    complete_rows, launch_default_paced, nodes_left_after_5_s, nodes_running, ok, padstream,
    shm_of, wait_for_rows,
};

/// Rows of the default launch's complete product (5800 s at 10 Hz).
const FULL_ROWS: usize = 58_000;

fn offline(out: &Path) -> Vec<u8> {
    ok(padstream(&[
        "run",
        "--offline",
        "launch/default.toml",
        "--out",
        out.to_str().unwrap(),
    ]));
    std::fs::read(out.join("product.csv")).unwrap()
}

fn launched(out: &Path, speed: &str) -> Vec<u8> {
    let stdout = ok(padstream(&[
        "launch",
        "launch/default.toml",
        "--speed",
        speed,
        "--out",
        out.to_str().unwrap(),
    ]));
    // The launcher exits non-zero on any drop or reject; its table shows the counts.
    assert!(
        stdout.contains("ekf") && stdout.contains("58000"),
        "{stdout}"
    );
    std::fs::read(out.join("product.csv")).unwrap()
}

#[test]
fn streamed_product_equals_offline_at_max_and_at_a_fixed_speed_up() {
    let tmp = tempfile::tempdir().unwrap();
    let reference = offline(&tmp.path().join("offline"));
    // 5800 s of mission time: at 2000× real time the run paces itself over ~2.9 s.
    for speed in ["max", "2000"] {
        let product = launched(&tmp.path().join(format!("launch_{speed}")), speed);
        assert!(
            product == reference,
            "speed {speed}: streamed product differs from offline"
        );
    }
}

#[test]
fn two_pipelines_at_once_do_not_see_each_other() {
    let tmp = tempfile::tempdir().unwrap();
    let reference = offline(&tmp.path().join("offline"));
    let spawn = |name: &str| {
        Command::new(env!("CARGO_BIN_EXE_padstream"))
            .args(["launch", "launch/default.toml", "--out"])
            .arg(tmp.path().join(name))
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn("a"), spawn("b"));
    for (name, child) in [("a", a), ("b", b)] {
        let out = child.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let product = std::fs::read(tmp.path().join(name).join("product.csv")).unwrap();
        assert!(product == reference, "run {name} differs from offline");
    }
}

/// The files a completed run commits, and their bytes.
fn committed(out: &Path) -> Vec<(&'static str, Vec<u8>)> {
    ["product.csv", "product.aem", "gaps.json", "summary.json"]
        .into_iter()
        .map(|name| {
            let bytes = std::fs::read(out.join(name))
                .unwrap_or_else(|e| panic!("{}: {e}", out.join(name).display()));
            (name, bytes)
        })
        .collect()
}

/// A rerun into the directory of a good run, its ekf SIGKILLed mid-stream: the run fails
/// naming the node, leaves the good run's product, AEM, gaps and summary byte for byte as
/// they were, keeps what it wrote as `*.partial` and says in `summary.json.partial` that it
/// did not complete, how far it got and why; no shared memory of it is left. A completed run
/// afterwards commits again and removes the stale failure summary.
#[test]
fn a_killed_node_fails_the_run_and_leaves_the_previous_product_untouched() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    launched(&dir, "max");
    let good = committed(&dir);
    // 10× real time: the run would take ~10 minutes; the ekf is killed once rows exist.
    // Without recovery: the failure must end the run (recovery is tests/supervision.rs's).
    let launcher = launch_default_paced(&dir, &["--restart", "never"]);
    let pid = launcher.id();
    // The kill lands mid-stream: quicklook rows (the filter's, written as they come) exist
    // before it is sent.
    let partial = dir.join("quicklook.csv.partial");
    let before = wait_for_rows(&partial, 200);
    let pattern = format!("padstream-ekf --launch launch/default.toml --prefix r{pid}x");
    let status = Command::new("pkill")
        .args(["-9", "-f", &pattern])
        .status()
        .unwrap();
    assert!(status.success(), "no ekf process of the run was found");
    let out = launcher.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        !out.status.success(),
        "the launcher succeeded after a node was killed"
    );
    assert!(stderr.contains("node `ekf` failed"), "{stderr}");
    assert!(
        stdout.contains("s of mission time before: node `ekf` failed"),
        "{stdout}"
    );
    for (name, bytes) in &good {
        assert!(
            std::fs::read(dir.join(name)).unwrap() == *bytes,
            "{name} of the good run was changed by the failed one"
        );
    }
    // What was written stays, as a partial product, flushed whole by the product node in
    // its grace period: no row is cut.
    let bytes = std::fs::read(&partial).unwrap();
    assert_eq!(
        bytes.last(),
        Some(&b'\n'),
        "the partial product ends in a cut row"
    );
    let after = complete_rows(&partial);
    assert!(
        (before..FULL_ROWS).contains(&after),
        "{before} rows before the kill, {after} after"
    );
    let failure: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json.partial")).unwrap())
            .unwrap();
    assert_eq!(failure["complete"], false, "{failure}");
    assert!(
        failure["cause"]
            .as_str()
            .unwrap()
            .contains("node `ekf` failed"),
        "{failure}"
    );
    let reached = failure["mission_time_reached_s"].as_f64().unwrap();
    assert!(reached > 0.0 && reached < 5800.0, "{failure}");
    assert!(
        failure["nodes"]["ekf"]["exit"].is_null(),
        "killed: {failure}"
    );
    let left = shm_of(pid);
    assert!(left.is_empty(), "shared memory left behind: {left:?}");
    // A completed run commits over the good one and drops the failure's summary.
    launched(&dir, "max");
    assert!(!dir.join("summary.json.partial").exists());
    assert!(!partial.exists());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["complete"], true);
}

/// Ctrl-C (SIGINT) to the launcher stops the run: it exits non-zero saying so, its nodes are
/// gone and no shared memory of the run is left.
#[test]
fn ctrl_c_stops_the_run_and_cleans_up() {
    let tmp = tempfile::tempdir().unwrap();
    // 10× real time: the run would take ~10 minutes.
    let launcher = launch_default_paced(&tmp.path().join("interrupted"), &[]);
    let pid = launcher.id();
    let mut started = false;
    for _ in 0..100 {
        std::thread::sleep(Duration::from_millis(100));
        if nodes_running(pid) == 6 {
            started = true;
            break;
        }
    }
    assert!(started, "the run's six nodes did not start");
    // The signal lands mid-stream: quicklook rows exist before it is sent.
    let product = tmp.path().join("interrupted").join("quicklook.csv.partial");
    let before = wait_for_rows(&product, 200);
    let status = Command::new("kill")
        .args(["-INT", &pid.to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = launcher.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "the launcher succeeded after Ctrl-C");
    assert!(stderr.contains("interrupted"), "{stderr}");
    let bytes = std::fs::read(&product).unwrap();
    assert_eq!(
        bytes.last(),
        Some(&b'\n'),
        "the partial product ends in a cut row"
    );
    let after = complete_rows(&product);
    assert!(
        (before..FULL_ROWS).contains(&after),
        "{before} rows before Ctrl-C, {after} after"
    );
    let failure: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(tmp.path().join("interrupted").join("summary.json.partial"))
            .unwrap(),
    )
    .unwrap();
    assert_eq!(failure["complete"], false, "{failure}");
    assert!(
        failure["cause"]
            .as_str()
            .unwrap()
            .starts_with("interrupted"),
        "{failure}"
    );
    assert!(!tmp.path().join("interrupted").join("summary.json").exists());
    // The nodes are killed before the launcher exits; give the kernel a moment to reap them.
    assert_eq!(
        nodes_left_after_5_s(pid),
        0,
        "nodes of the run are still running"
    );
    let shm = shm_of(pid);
    assert!(shm.is_empty(), "shared memory left behind: {shm:?}");
}

/// The affinity of a process (`Cpus_allowed_list` of its `/proc/<pid>/status`).
fn cpus_allowed(pid: &str) -> String {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .map(|v| v.trim().to_string())
        .unwrap_or_default()
}

/// The scheduler slice of a process's main thread, ns (`se.slice` of `/proc/<pid>/sched`; none
/// on a kernel before 6.6).
fn slice_of(pid: &str) -> Option<u64> {
    std::fs::read_to_string(format!("/proc/{pid}/sched"))
        .ok()?
        .lines()
        .find(|l| l.starts_with("se.slice"))
        .and_then(|l| l.rsplit(':').next())
        .and_then(|v| v.trim().parse().ok())
}

/// `--cpus 0` puts the launcher and each of the six nodes on CPU 0 (their affinity, read while
/// they run); a list the machine cannot honour is refused, naming `--cpus`, before any node
/// starts. Paced, every node runs with the short scheduler slice (`padstream_bus::sched`).
#[test]
fn cpus_pins_the_launcher_and_every_node() {
    let tmp = tempfile::tempdir().unwrap();
    let launcher = launch_default_paced(&tmp.path().join("pinned"), &["--cpus", "0"]);
    let pid = launcher.id();
    wait_for_rows(
        &tmp.path().join("pinned").join("quicklook.csv.partial"),
        100,
    );
    let nodes = Command::new("pgrep")
        .args(["-f", &format!("prefix r{pid}x")])
        .output()
        .unwrap();
    let nodes: Vec<String> = String::from_utf8_lossy(&nodes.stdout)
        .lines()
        .map(str::to_string)
        .collect();
    let affinity: Vec<String> = nodes.iter().map(|p| cpus_allowed(p)).collect();
    let slices: Vec<Option<u64>> = nodes.iter().map(|p| slice_of(p)).collect();
    let launcher_affinity = cpus_allowed(&pid.to_string());
    Command::new("kill")
        .args(["-INT", &pid.to_string()])
        .status()
        .unwrap();
    let _ = launcher.wait_with_output().unwrap();
    assert_eq!(nodes.len(), 6, "{nodes:?}");
    assert_eq!(launcher_affinity, "0");
    assert!(affinity.iter().all(|a| a == "0"), "{affinity:?}");
    if slice_of(&std::process::id().to_string()).is_some() {
        assert!(
            // 100 µs: `PACED_SLICE_NS` of services/bus/src/sched.rs.
            slices.iter().all(|s| *s == Some(100_000)),
            "{slices:?}"
        );
    } else {
        eprintln!("this kernel shows no se.slice: the nodes' slices were not checked");
    }

    for (cpus, why) in [("4095", "--cpus"), ("2-1", "backwards"), ("one", "`one`")] {
        let o = padstream(&[
            "launch",
            "launch/default.toml",
            "--cpus",
            cpus,
            "--out",
            tmp.path().join("refused").to_str().unwrap(),
        ]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "--cpus {cpus} was accepted");
        assert!(stderr.contains(why), "--cpus {cpus}: {stderr}");
    }
    assert!(
        !tmp.path().join("refused").exists(),
        "a refused launch wrote output"
    );
}

/// A paced `launch --latency` names the host's threads that took CPU beside it: a shell
/// spinning through the run is listed with the CPU it took then, a shell whose short-lived
/// commands spin with theirs, the launcher (and so its nodes) is not.
#[test]
fn a_latency_report_names_the_threads_beside_the_pipeline() {
    let tmp = tempfile::tempdir().unwrap();
    // launch/latency.toml shortened to 30 s of mission time (the first 10 s are not measured).
    let scenario = std::fs::canonicalize("launch/scenarios/nominal.toml").unwrap();
    let text = std::fs::read_to_string("launch/latency.toml")
        .unwrap()
        .replace("duration = 300.0", "duration = 30.0")
        .replace("\"scenarios/nominal.toml\"", &format!("{scenario:?}"));
    assert!(text.contains("duration = 30.0"), "{text}");
    let file = tmp.path().join("latency.toml");
    std::fs::write(&file, text).unwrap();
    let out = tmp.path().join("out");
    let mut spinner = Command::new("sh")
        .args(["-c", "while :; do :; done"])
        .spawn()
        .unwrap();
    // Each command counts to 20 000 (a few ms of CPU) and ends.
    let mut forker = Command::new("sh")
        .args([
            "-c",
            "while :; do sh -c 'i=0; while [ $i -lt 20000 ]; do i=$((i+1)); done'; done",
        ])
        .spawn()
        .unwrap();
    let launcher = Command::new(env!("CARGO_BIN_EXE_padstream"))
        .arg("launch")
        .arg(&file)
        .args(["--speed", "4", "--latency", "--out"])
        .arg(&out)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let launcher_pid = launcher.id();
    let o = launcher.wait_with_output().unwrap();
    for child in [&mut spinner, &mut forker] {
        child.kill().unwrap();
        child.wait().unwrap();
    }
    ok(o);
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("latency.json")).unwrap()).unwrap();
    let others = &report["other_tasks"];
    let wall_s = others["wall_s"].as_f64().unwrap();
    // `other_tasks[list]`'s entry of process `pid`, its CPU time in s; none of the launcher's.
    let cpu_s_of = |list: &str, pid: u32, what: &str| {
        let entries = others[list].as_array().expect(list);
        assert!(
            entries.iter().all(|t| t["pid"] != launcher_pid),
            "the launcher is in {list}: {others}"
        );
        let entry = entries
            .iter()
            .find(|t| t["pid"] == pid)
            .unwrap_or_else(|| panic!("{what} is not in {list}: {others}"));
        (entry.clone(), entry["cpu_ms"].as_f64().unwrap() * 1e-3)
    };
    let (spun, spun_s) = cpu_s_of("top", spinner.id(), "the spinning shell");
    // It can run all along on one of two CPUs; a tenth of it is left to it even when the
    // other tests of this file run beside it.
    assert!(
        spun_s > 0.1 * wall_s && spun_s <= 1.01 * wall_s,
        "{spun}, {wall_s} s"
    );
    assert_eq!(spun["name"], "sh");
    assert_eq!(others["excluded_root"], launcher_pid);
    // The launcher reaps its nodes: not counted either.
    let (forked, forked_s) = cpu_s_of("reapers", forker.id(), "the forking shell");
    // Its commands share the CPUs with the spinner and the tests beside; in 10 ms steps.
    assert!(
        forked_s > 0.05 * wall_s && forked_s <= 1.01 * wall_s,
        "{forked}, {wall_s} s"
    );
}

/// `run --offline` SIGKILLed while it writes the definitive product a block at a time (the
/// one-day launch rerun into the directory of a good run): the good run's five files stay
/// byte for byte, what the killed run wrote is only in `*.partial` files, cut short, and no
/// summary of it claims anything.
#[test]
fn an_offline_run_killed_mid_product_leaves_the_previous_product_untouched() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    offline(&dir);
    let names = [
        "product.csv",
        "product.aem",
        "quicklook.csv",
        "quicklook.aem",
        "summary.json",
    ];
    let good: Vec<Vec<u8>> = names
        .iter()
        .map(|n| std::fs::read(dir.join(n)).unwrap())
        .collect();
    let mut run = Command::new(env!("CARGO_BIN_EXE_padstream"))
        .args(["run", "--offline", "launch/one_day.toml", "--out"])
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Definitive rows exist: the kill lands while the smoother's blocks are being written.
    let partial = dir.join("product.csv.partial");
    let before = wait_for_rows(&partial, 1000);
    run.kill().unwrap();
    assert!(!run.wait().unwrap().success(), "the killed run succeeded");
    for (name, bytes) in names.iter().zip(&good) {
        assert!(
            std::fs::read(dir.join(name)).unwrap() == *bytes,
            "{name} of the good run was changed by the killed one"
        );
    }
    let after = complete_rows(&partial);
    assert!(
        (before..864_000).contains(&after),
        "{before} rows before the kill, {after} after, of a day's 864 000"
    );
    assert!(
        !dir.join("summary.json.partial").exists(),
        "a SIGKILLed run wrote a summary"
    );
}
