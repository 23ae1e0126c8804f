//! Isolation of a run from other processes of the same user (issue 15): a publisher, a
//! subscriber and a splice client the run did not start, on its services, are named and
//! counted, the publisher's messages and the client's request are rejected, the subscriber
//! that takes nothing is dropped after the stall timeout, and the run ends complete with the
//! product it has without them. Every
//! shared-memory object of the run is owner-only.

mod common;

use std::io::{BufRead, BufReader};
use std::os::unix::fs::PermissionsExt as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use padstream_messages::topics::{FilterName, RunPrefix, Topic, run_config};
use padstream_messages::wire;

/// Fixed so that the two runs' products compare byte for byte.
const SOURCE_DATE_EPOCH: &str = "1797292800";

/// The intruder's messages: garbage a node would reject as bad input if it took them.
const INJECTED: u64 = 50;

/// The default pipeline on 600 s of the sun-blinding scenario, stall timeout 2 s (so a stuck
/// subscriber is dropped 4 s after it stops taking: the nodes' patience is 2 s more).
fn launch_file(dir: &Path) -> PathBuf {
    let scenario = std::fs::canonicalize("launch/scenarios/starless_800.toml").unwrap();
    let mut text = format!(
        "name = \"isolation\"\nspeed = \"max\"\nout = \"{}\"\n[source]\nscenario = \"{}\"\n\
         duration = 600.0\n[supervision]\nstall_timeout = 2.0\n",
        dir.join("out").display(),
        scenario.display()
    );
    text += common::SPLICING_NODES;
    let path = dir.join("isolation.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The `--prefix` of a node of the launcher `pid`, once one runs (within 10 s).
fn run_prefix(pid: u32) -> String {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        for e in std::fs::read_dir("/proc").unwrap().flatten() {
            let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
                continue;
            };
            let args: Vec<String> = cmd
                .split(|&b| b == 0)
                .map(|a| String::from_utf8_lossy(a).into_owned())
                .collect();
            if let Some(i) = args.iter().position(|a| a == "--prefix")
                && let Some(p) = args.get(i + 1)
                && p.starts_with(&format!("r{pid}x"))
            {
                return p.clone();
            }
        }
        assert!(Instant::now() < deadline, "no node of the run after 10 s");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Opens `topic` of the run as a stranger, retrying until the run has created it.
fn open<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    prefix: &RunPrefix,
    topic: Topic,
) -> iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()> {
    let name = ServiceName::new(&prefix.service(topic)).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        if let Ok(s) = node.service_builder(&name).publish_subscribe::<T>().open() {
            return s;
        }
        assert!(Instant::now() < deadline, "{name} not there after 10 s");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn strangers_on_a_runs_bus_are_named_rejected_dropped_and_change_nothing() {
    // The stranger's own iceoryx2 log: its ports outlive the run's resources, which the
    // launcher removes at its end, and it would warn of that.
    set_log_level(LogLevel::Fatal);
    let dir = tempfile::tempdir().unwrap();
    let launch = launch_file(dir.path());
    let reference = dir.path().join("reference");
    common::ok(
        Command::new(env!("CARGO_BIN_EXE_padstream"))
            .args(["run", "--offline", launch.to_str().unwrap(), "--out"])
            .arg(&reference)
            .env("RUST_LOG", "warn")
            .env("SOURCE_DATE_EPOCH", SOURCE_DATE_EPOCH)
            .output()
            .unwrap(),
    );

    let out = dir.path().join("out");
    let mut child = Command::new(env!("CARGO_BIN_EXE_padstream"))
        .args(["launch", launch.to_str().unwrap(), "--speed", "100"])
        .args(["--start-delay", "3", "--out"])
        .arg(&out)
        .env("RUST_LOG", "warn")
        .env("SOURCE_DATE_EPOCH", SOURCE_DATE_EPOCH)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let stderr_pipe = child.stderr.take().unwrap();
    let stderr = std::thread::spawn(move || {
        BufReader::new(stderr_pipe)
            .lines()
            .map_while(Result::ok)
            .collect::<Vec<_>>()
            .join("\n")
    });
    let stdout_pipe = child.stdout.take().unwrap();
    let stdout = std::thread::spawn(move || std::io::read_to_string(stdout_pipe).unwrap());

    // This test process is none of the run's: it joins the run's bus by its prefix, as any
    // process of the user could, read off a node's command line.
    let prefix = RunPrefix::new(&run_prefix(pid)).unwrap();
    let node = NodeBuilder::new()
        .name(&NodeName::new("intruder").unwrap())
        .config(&run_config(&prefix).unwrap())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let gyro = open::<wire::GyroSample>(&node, &prefix, Topic::Gyro);
    let estimates = open::<wire::AttitudeEstimate>(&node, &prefix, Topic::Filter(FilterName::EKF));
    // A subscriber that never takes anything: frozen, as if stopped with SIGSTOP.
    let frozen = estimates
        .subscriber_builder()
        .buffer_size(1)
        .create()
        .unwrap();
    // It connects to the ekf's publisher, as a subscriber does when it first receives, then
    // takes nothing more.
    let deadline = Instant::now() + Duration::from_secs(10);
    while estimates.dynamic_config().number_of_publishers() == 0 {
        assert!(Instant::now() < deadline, "no ekf publisher after 10 s");
        std::thread::sleep(Duration::from_millis(20));
    }
    use iceoryx2::port::update_connections::UpdateConnections as _;
    frozen.update_connections().unwrap();
    let publisher = gyro.publisher_builder().create().unwrap();
    // A stranger asks the batch node for a splice: it would cost a splice and block the
    // batch node on a client that need not read the answer.
    let splice = ServiceName::new(&prefix.service(Topic::Splice)).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    let splice = loop {
        if let Ok(s) = node
            .service_builder(&splice)
            .request_response::<wire::SpliceRequest, wire::SplicedChunk>()
            .open()
        {
            break s;
        }
        assert!(Instant::now() < deadline, "no splice service after 10 s");
        std::thread::sleep(Duration::from_millis(20));
    };
    // Sent once the batch node serves, so that the request reaches it.
    let deadline = Instant::now() + Duration::from_secs(10);
    while splice.dynamic_config().number_of_servers() == 0 {
        assert!(Instant::now() < deadline, "no splice server after 10 s");
        std::thread::sleep(Duration::from_millis(20));
    }
    let client = splice.client_builder().create().unwrap();
    let pending = client
        .send_copy(wire::SpliceRequest {
            request_id: 1,
            gap_id: 1,
            start_ns: 100_000_000_000,
            end_ns: 200_000_000_000,
            ..Default::default()
        })
        .unwrap();
    // Every shared-memory object of the run is the owner's alone.
    let resource = prefix.resource_prefix();
    let mut objects = 0;
    for e in std::fs::read_dir("/dev/shm").unwrap().flatten() {
        if e.file_name().to_string_lossy().starts_with(&resource) {
            let mode = e.metadata().unwrap().permissions().mode();
            assert_eq!(mode & 0o077, 0, "{:?} is mode {mode:o}", e.file_name());
            objects += 1;
        }
    }
    assert!(
        objects > 10,
        "only {objects} shared-memory objects of the run"
    );
    // Garbage that would be counted as rejected input, and fail the run, if it were taken.
    for seq in 0..INJECTED {
        let sample = wire::GyroSample {
            time_ns: i64::MAX - seq as i64,
            seq,
            interval_ns: -1,
            angle_increment_rad: [f64::NAN; 3],
            ..Default::default()
        };
        publisher.send_copy(sample).unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }

    let status = child.wait().unwrap();
    let stderr = stderr.join().unwrap();
    let stdout = stdout.join().unwrap();
    assert!(
        pending.receive().unwrap().is_none(),
        "the stranger's request was answered"
    );
    drop((
        pending, client, splice, frozen, publisher, gyro, estimates, node,
    ));
    assert!(status.success(), "{status}\n{stdout}\n{stderr}");
    for name in ["product.csv", "product.aem"] {
        assert!(
            std::fs::read(out.join(name)).unwrap() == std::fs::read(reference.join(name)).unwrap(),
            "{name} differs from the run without strangers"
        );
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["complete"], true, "{summary}");
    // The ekf saw both strangers and took none of the 50 samples; so did the batch node,
    // which also takes the gyro stream.
    let ekf = &summary["nodes"]["ekf"];
    assert_eq!(ekf["foreign_rejected"], INJECTED, "{ekf}");
    assert_eq!(ekf["rejected"], 0, "{ekf}");
    assert_eq!(ekf["foreign_ports"], 2, "{ekf}");
    // The batch node also refused the stranger's splice request.
    assert_eq!(summary["nodes"]["batch"]["foreign_rejected"], INJECTED + 1);
    let nodes = summary["nodes"].as_object().unwrap();
    let total = |k: &str| nodes.values().map(|n| n[k].as_u64().unwrap()).sum::<u64>();
    assert_eq!(
        summary["isolation"]["foreign_ports"],
        total("foreign_ports")
    );
    assert_eq!(
        summary["isolation"]["foreign_messages_rejected"],
        total("foreign_rejected")
    );
    assert!(
        stderr.contains("a publisher `") && stderr.contains("which this run did not start"),
        "{stderr}"
    );
    assert!(stderr.contains("dropped subscriber"), "{stderr}");
    assert!(!stdout.contains("recovering"), "{stdout}");
    assert!(common::shm_of(pid).is_empty(), "{:?}", common::shm_of(pid));
}
