//! Supervision and recovery through the launched processes: a node killed (SIGKILL) or
//! stopped (SIGSTOP) at any moment costs the run time, never data. The runs are paced, so a
//! fault lands at a chosen mission time; each ends with exit 0 and a product byte-identical to
//! the fault-free offline run's (streamed == offline is tested elsewhere, so the offline
//! product is the fault-free one).

mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime};

use common::{shm_of, wait_for_rows};

/// A launch file of the default pipeline in `dir`: the 800 s sun-blinding scenario, run for
/// `duration` s of mission time, every node restarted on failure, `extra` appended to the
/// nodes (e.g. a recorder) and `batch_args` given to the batch node.
fn launch_file(dir: &Path, duration: f64, batch_args: &str, extra: &str) -> PathBuf {
    let scenario = std::fs::canonicalize("launch/scenarios/starless_800.toml").unwrap();
    let mut text = format!(
        "name = \"recovery\"\nspeed = \"max\"\nout = \"{}\"\n[source]\nscenario = \"{}\"\n\
         duration = {duration:.1}\n[filter]\nstates = 15\n[splice]\nmethod = \"rts15\"\n",
        dir.join("out").display(),
        scenario.display()
    );
    for kind in [
        "gyro-replay",
        "star-replay",
        "ekf",
        "gap-detector",
        "batch",
        "product",
    ] {
        text += &format!(
            "[[node]]\nname = \"{kind}\"\nkind = \"{kind}\"\nrestart = \"on-failure\"\n\
             restart_delay = 0.5\n"
        );
        if kind == "batch" {
            text += &format!("args = [{batch_args}]\n");
        }
    }
    text += extra;
    let path = dir.join("recovery.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// A launcher running in the background, its stdout and stderr lines collected as they come.
struct Launched {
    child: Child,
    started: Instant,
    stdout: Arc<Mutex<Vec<String>>>,
    stderr: Arc<Mutex<Vec<(SystemTime, String)>>>,
}

const START_DELAY: f64 = 2.0;

/// The products' creation date, fixed so that two runs can be compared byte for byte.
const SOURCE_DATE_EPOCH: &str = "1797292800";

/// `padstream run --offline LAUNCH --out OUT` at [`SOURCE_DATE_EPOCH`]: the fault-free product.
fn offline(launch: &Path, out: &Path) {
    common::ok(
        Command::new(env!("CARGO_BIN_EXE_padstream"))
            .args(["run", "--offline", launch.to_str().unwrap(), "--out"])
            .arg(out)
            .env("RUST_LOG", "warn")
            .env("SOURCE_DATE_EPOCH", SOURCE_DATE_EPOCH)
            .output()
            .unwrap(),
    );
}

impl Launched {
    fn start(launch: &Path, out: &Path, speed: f64) -> Launched {
        let mut child = Command::new(env!("CARGO_BIN_EXE_padstream"))
            .args(["launch", launch.to_str().unwrap(), "--speed"])
            .arg(speed.to_string())
            .args(["--start-delay", &START_DELAY.to_string(), "--out"])
            .arg(out)
            .env("RUST_LOG", "warn")
            .env("SOURCE_DATE_EPOCH", SOURCE_DATE_EPOCH)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let started = Instant::now();
        let stdout = Arc::new(Mutex::new(Vec::new()));
        let stderr = Arc::new(Mutex::new(Vec::new()));
        let (o, e) = (stdout.clone(), stderr.clone());
        let out_pipe = child.stdout.take().unwrap();
        let err_pipe = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(out_pipe).lines().map_while(Result::ok) {
                o.lock().unwrap().push(line);
            }
        });
        std::thread::spawn(move || {
            for line in BufReader::new(err_pipe).lines().map_while(Result::ok) {
                e.lock().unwrap().push((SystemTime::now(), line));
            }
        });
        Launched {
            child,
            started,
            stdout,
            stderr,
        }
    }

    /// The wall-clock instant at which a paced run replays mission time `t` s.
    fn wall_of(&self, t: f64, speed: f64) -> Instant {
        self.started + Duration::from_secs_f64(START_DELAY + t / speed)
    }

    fn recovered(&self) -> usize {
        let out = self.stdout.lock().unwrap();
        out.iter()
            .filter(|l| l.starts_with("recovered: the pipeline is back at"))
            .count()
    }

    /// Waits (up to 60 s) until the launcher has said `n` times that the product is back
    /// where it was when a node failed.
    fn wait_for_recoveries(&self, n: usize) {
        let deadline = Instant::now() + Duration::from_secs(60);
        while self.recovered() < n {
            assert!(
                Instant::now() < deadline,
                "{n} recoveries not announced: {:?}",
                self.stdout.lock().unwrap()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Waits (up to 120 s) for a stderr line containing `text`; returns when it was read.
    fn wait_for_log(&self, text: &str) -> SystemTime {
        let deadline = Instant::now() + Duration::from_secs(120);
        loop {
            if let Some((at, _)) = self
                .stderr
                .lock()
                .unwrap()
                .iter()
                .find(|(_, l)| l.contains(text))
            {
                return *at;
            }
            assert!(Instant::now() < deadline, "no log line with `{text}`");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Sends `signal` to node `kind` of attempt `attempt` (the attempt's bus prefix ends in
    /// its number), retrying for up to 20 s while that attempt's node is not up yet.
    fn signal(&self, signal: &str, kind: &str, attempt: usize) {
        let pid = self.child.id();
        let pattern =
            format!("padstream-{kind} --launch \\S+ --prefix r{pid}x[0-9]{{9}}{attempt} ");
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            let ok = Command::new("pkill")
                .args([signal, "-f", &pattern])
                .status()
                .unwrap()
                .success();
            if ok {
                return;
            }
            assert!(
                Instant::now() < deadline,
                "no {kind} of attempt {attempt} to signal"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn finish(self) -> (std::process::ExitStatus, String, String) {
        let mut child = self.child;
        let status = child.wait().unwrap();
        // The reader threads end with the pipes.
        std::thread::sleep(Duration::from_millis(200));
        let stdout = self.stdout.lock().unwrap().join("\n");
        let stderr = self
            .stderr
            .lock()
            .unwrap()
            .iter()
            .map(|(_, l)| l.as_str())
            .collect::<Vec<_>>()
            .join("\n");
        (status, stdout, stderr)
    }
}

fn sleep_until(t: Instant) {
    if let Some(d) = t.checked_duration_since(Instant::now()) {
        std::thread::sleep(d);
    }
}

fn product_files(dir: &Path) -> (Vec<u8>, Vec<u8>) {
    let read = |name: &str| {
        std::fs::read(dir.join(name))
            .unwrap_or_else(|e| panic!("{}: {e}", dir.join(name).display()))
    };
    (read("product.csv"), read("product.aem"))
}

/// Asserts that the run in `out` committed the fault-free product, byte for byte.
fn assert_fault_free(out: &Path, csv: &[u8], aem: &[u8]) {
    let (got_csv, got_aem) = product_files(out);
    assert!(
        got_csv == csv,
        "product.csv differs from the fault-free run's"
    );
    assert!(
        got_aem == aem,
        "product.aem differs from the fault-free run's"
    );
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// A small seeded generator (64-bit LCG), so the fault times are random but the same in every
/// run of the test.
struct Seeded(u64);

impl Seeded {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        lo + (hi - lo) * ((self.0 >> 11) as f64 / (1u64 << 53) as f64)
    }
}

/// Each node kind is SIGKILLed once in a run of two orbits with an 800 s gap: the batch node
/// while it sends the splice (it pauses halfway, saying so), the others at seeded random
/// mission times after it. Every failure is recovered, the run ends with exit 0, its
/// product.csv and product.aem are byte-identical to the fault-free run's, and summary.json
/// lists the six restarts.
#[test]
fn every_node_kind_killed_once_recovers_byte_identical() {
    let tmp = tempfile::tempdir().unwrap();
    let duration = 11_700.0;
    let launch = launch_file(tmp.path(), duration, "\"--pause-mid-splice\", \"2\"", "");
    let reference = tmp.path().join("reference");
    offline(&launch, &reference);
    let (csv, aem) = product_files(&reference);
    let speed = 150.0;
    let out = tmp.path().join("run");
    let run = Launched::start(&launch, &out, speed);
    // The batch node serves the gap's splice once the post margin is in (3300 + 1500 s).
    run.wait_for_log("fault injection: pausing 2 s mid-splice");
    run.signal("-KILL", "batch", 1);
    run.wait_for_recoveries(1);
    let mut rng = Seeded(14);
    let mut faults: Vec<(f64, &str)> = [
        "gyro-replay",
        "star-replay",
        "ekf",
        "gap-detector",
        "product",
    ]
    .into_iter()
    .map(|k| (rng.uniform(5600.0, 6400.0), k))
    .collect();
    faults.sort_by(|a, b| a.0.total_cmp(&b.0));
    // At least 1100 s of mission time (7 s of wall time) between faults; and each fault waits
    // until the previous one is recovered.
    for (k, f) in faults.iter_mut().enumerate() {
        f.0 += 1100.0 * k as f64;
    }
    assert!(faults.last().unwrap().0 < duration - 300.0, "{faults:?}");
    for (i, (t, kind)) in faults.iter().enumerate() {
        sleep_until(run.wall_of(*t, speed));
        // Attempt 1 was the batch node's; the i-th fault here lands in attempt i + 2.
        run.signal("-KILL", kind, i + 2);
        run.wait_for_recoveries(i + 2);
    }
    let pid = run.child.id();
    let (status, stdout, stderr) = run.finish();
    assert!(status.success(), "{stdout}\n{stderr}");
    assert_fault_free(&out, &csv, &aem);
    let s = summary(&out);
    let restarts = s["supervision"]["restarts"].as_array().unwrap();
    let mut killed: Vec<&str> = restarts
        .iter()
        .map(|r| r["node"].as_str().unwrap())
        .collect();
    killed.sort_unstable();
    assert_eq!(
        killed,
        [
            "batch",
            "ekf",
            "gap-detector",
            "gyro-replay",
            "product",
            "star-replay"
        ],
        "{s}"
    );
    for r in restarts {
        assert!(r["cause"].as_str().unwrap().contains("SIGKILL"), "{r}");
        assert!(
            r["recovered_after_s"].as_f64().is_some(),
            "never caught up: {r}"
        );
    }
    assert_eq!(s["supervision"]["attempts"], 7, "{s}");
    assert_eq!(s["complete"], true);
    assert!(
        shm_of(pid).is_empty(),
        "shared memory left: {:?}",
        shm_of(pid)
    );
}

/// Parses the leading RFC 3339 UTC stamp of a tracing line (`2026-12-16T05:53:13.443334Z`).
fn log_time(line: &str) -> Option<SystemTime> {
    let stamp = line.trim_start_matches(|c: char| !c.is_ascii_digit());
    let (date, rest) = stamp.split_once('T')?;
    let mut ymd = date.split('-').map(|x| x.parse::<i64>());
    let (y, m, d) = (ymd.next()?.ok()?, ymd.next()?.ok()?, ymd.next()?.ok()?);
    let time = rest.split('Z').next()?;
    let mut hms = time.split(':');
    let (h, min, s) = (
        hms.next()?.parse::<f64>().ok()?,
        hms.next()?.parse::<f64>().ok()?,
        hms.next()?.parse::<f64>().ok()?,
    );
    // Days from the civil date (Howard Hinnant's algorithm).
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let doy = (153 * ((m + 9) % 12) + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    let secs = days as f64 * 86_400.0 + h * 3600.0 + min * 60.0 + s;
    Some(SystemTime::UNIX_EPOCH + Duration::from_secs_f64(secs))
}

/// SIGSTOP of the ekf for 15 s, later of the product for 15 s, each then SIGCONT: the
/// launcher names the silent node within 2 s, counts it failed after the stall timeout (10 s),
/// recovers, and the run completes with the fault-free product.
#[test]
fn a_node_stopped_for_15_s_is_named_within_2_s_and_the_run_recovers() {
    let tmp = tempfile::tempdir().unwrap();
    let launch = launch_file(tmp.path(), 5800.0, "", "");
    let reference = tmp.path().join("reference");
    offline(&launch, &reference);
    let (csv, aem) = product_files(&reference);
    let speed = 100.0;
    let out = tmp.path().join("run");
    let run = Launched::start(&launch, &out, speed);
    let mut stopped_at = Vec::new();
    for (i, (t, kind)) in [(1200.0, "ekf"), (3400.0, "product")]
        .into_iter()
        .enumerate()
    {
        sleep_until(run.wall_of(t, speed));
        run.signal("-STOP", kind, i + 1);
        stopped_at.push((kind, SystemTime::now()));
        std::thread::sleep(Duration::from_secs(15));
        // The node was killed and replaced by then; a SIGCONT to nothing is harmless. Only
        // this run's nodes are addressed.
        let pid = run.child.id();
        let _ = Command::new("pkill")
            .args([
                "-CONT",
                "-f",
                &format!("padstream-{kind} --launch \\S+ --prefix r{pid}x"),
            ])
            .status();
        run.wait_for_recoveries(i + 1);
    }
    let pid = run.child.id();
    let (status, stdout, stderr) = run.finish();
    assert!(status.success(), "{stdout}\n{stderr}");
    assert_fault_free(&out, &csv, &aem);
    for (kind, at) in stopped_at {
        let line = stderr
            .lines()
            .find(|l| {
                l.contains("stalled: no health report") && l.contains(&format!("node={kind}"))
            })
            .unwrap_or_else(|| panic!("the stopped {kind} was not named:\n{stderr}"));
        let named = log_time(line).unwrap();
        let after = named.duration_since(at).unwrap_or_default();
        // The heartbeat comes every 250 ms and a node is silent after 1.5 s without one.
        assert!(
            after <= Duration::from_secs(2),
            "{kind} named {after:?} after SIGSTOP"
        );
    }
    let s = summary(&out);
    let restarts = s["supervision"]["restarts"].as_array().unwrap();
    let nodes: Vec<&str> = restarts
        .iter()
        .map(|r| r["node"].as_str().unwrap())
        .collect();
    assert_eq!(nodes, ["ekf", "product"], "{s}");
    for r in restarts {
        assert!(
            r["cause"].as_str().unwrap().contains("stalled for 10 s"),
            "{r}"
        );
    }
    assert!(
        shm_of(pid).is_empty(),
        "shared memory left: {:?}",
        shm_of(pid)
    );
}

/// An optional recorder that dies does not end the run: the product is the fault-free one,
/// the summary lists the lost recorder, and its recording is left as `*.partial` (a recording
/// is renamed into place only when every stream ended in it).
#[test]
fn a_lost_optional_recorder_leaves_an_incomplete_recording_and_a_complete_run() {
    let tmp = tempfile::tempdir().unwrap();
    let recorder = "[[node]]\nname = \"recorder\"\nkind = \"recorder\"\noptional = true\n";
    let launch = launch_file(tmp.path(), 5800.0, "", recorder);
    let reference = tmp.path().join("reference");
    offline(&launch, &reference);
    let (csv, aem) = product_files(&reference);
    let out = tmp.path().join("run");
    let run = Launched::start(&launch, &out, 100.0);
    wait_for_rows(&out.join("quicklook.csv.partial"), 5000);
    run.signal("-KILL", "recorder", 1);
    let pid = run.child.id();
    let (status, stdout, stderr) = run.finish();
    assert!(status.success(), "{stdout}\n{stderr}");
    // A log read through a pipe has no colour codes and no iceoryx2 config warning.
    assert!(
        !stderr.contains('\u{1b}'),
        "ANSI codes in a piped log:\n{stderr}"
    );
    assert!(!stderr.contains("No config file was loaded"), "{stderr}");
    assert_fault_free(&out, &csv, &aem);
    let s = summary(&out);
    let lost = s["supervision"]["lost_optional_nodes"].as_array().unwrap();
    assert_eq!(lost.len(), 1, "{s}");
    assert_eq!(lost[0]["node"], "recorder");
    assert!(
        s["supervision"]["restarts"].as_array().unwrap().is_empty(),
        "{s}"
    );
    assert!(out.join("recording.padrec.partial").exists());
    assert!(!out.join("recording.padrec").exists());
    assert!(!stdout.contains("dropped or rejected"), "{stdout}");
    assert!(
        shm_of(pid).is_empty(),
        "shared memory left: {:?}",
        shm_of(pid)
    );
}
