//! Plug-in filter nodes (issue 17, item 1): `kind = "external"` with a `command` and `role =
//! "filter"` runs in place of the ekf node, started with the same arguments and supervised the
//! same way.

mod common;

use std::path::{Path, PathBuf};

use common::{launched, offline, summary, wait_for_rows};

/// padstream's own filter binary, beside the `padstream` binary: a program that follows the
/// plug-in contract (messages/README.md) to the letter, so the run must equal the built-in one.
fn ekf_binary() -> PathBuf {
    Path::new(env!("CARGO_BIN_EXE_padstream")).with_file_name("padstream-ekf")
}

/// launch/default.toml in `dir` with its ekf node replaced by `node`, its scenario path made
/// absolute.
fn plugin_launch(dir: &Path, node: &str) -> PathBuf {
    plugin_launch_with(dir, node, "")
}

/// [`plugin_launch`] with `source` added to its `[source]`.
fn plugin_launch_with(dir: &Path, node: &str, source: &str) -> PathBuf {
    let scenarios = std::path::absolute("launch/scenarios").unwrap();
    let text = std::fs::read_to_string("launch/default.toml")
        .unwrap()
        .replace("\"scenarios/", &format!("\"{}/", scenarios.display()))
        .replace(
            "[[node]]\nname = \"ekf\"\nkind = \"ekf\"\nrestart = \"on-failure\"\n",
            node,
        )
        .replace("[source]\n", &format!("[source]\n{source}"));
    assert!(text.contains(node), "the ekf node was not replaced");
    let path = dir.join("plugin.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The filter as an external program, named by a path relative to the launch file: the
/// product, the quicklook and the node's counters are the built-in run's.
#[test]
fn an_external_filter_runs_in_place_of_the_ekf() {
    let tmp = tempfile::tempdir().unwrap();
    let bin = tmp.path().join("bin");
    std::fs::create_dir(&bin).unwrap();
    std::os::unix::fs::symlink(ekf_binary(), bin.join("my-filter")).unwrap();
    let launch = plugin_launch(
        tmp.path(),
        "[[node]]\nname = \"mine\"\nkind = \"external\"\nrole = \"filter\"\n\
         command = [\"./bin/my-filter\"]\nrestart = \"on-failure\"\n",
    );
    let reference = offline(
        Path::new("launch/default.toml"),
        &tmp.path().join("builtin"),
    );
    let run = tmp.path().join("run");
    let product = launched(&launch, &run, "max");
    assert!(product == reference, "the plug-in run's product differs");
    assert!(
        std::fs::read(run.join("quicklook.csv")).unwrap()
            == std::fs::read(tmp.path().join("builtin/quicklook.csv")).unwrap()
    );
    let s = summary(&run);
    let mine = &s["nodes"]["mine"];
    assert_eq!(mine["published"], s["gyro_samples"], "{mine}");
    assert_eq!(mine["rejected"], 0, "{mine}");
    assert!(s["nodes"].get("ekf").is_none(), "{}", s["nodes"]);
}

/// An external node whose program is missing, or that has no role, is refused before anything
/// starts, naming the node.
#[test]
fn a_bad_external_node_is_refused_at_once() {
    let tmp = tempfile::tempdir().unwrap();
    for (node, says) in [
        (
            "[[node]]\nname = \"mine\"\nkind = \"external\"\nrole = \"filter\"\n\
             command = [\"./nope/filter\"]\n",
            "node `mine`: ",
        ),
        (
            "[[node]]\nname = \"mine\"\nkind = \"external\"\nrole = \"filter\"\n\
             command = [\"no-such-filter-on-the-path\"]\n",
            "`no-such-filter-on-the-path` is not on the PATH",
        ),
        (
            "[[node]]\nname = \"mine\"\nkind = \"external\"\ncommand = [\"x\"]\n",
            "an external node needs a role",
        ),
    ] {
        let launch = plugin_launch(tmp.path(), node);
        let o = common::launch_output(&launch, &tmp.path().join("out"), &[]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success());
        assert!(e.contains(says), "{says}: {e}");
        assert!(!tmp.path().join("out/product.csv").exists());
    }
}

/// The external filter killed mid-stream: the launcher names it, recovers the run as it
/// would its own node's failure (`restart = "on-failure"`), and the product is the fault-free
/// one, byte for byte.
#[test]
fn a_killed_external_filter_is_recovered_like_the_ekf() {
    let tmp = tempfile::tempdir().unwrap();
    let bin = tmp.path().join("bin");
    std::fs::create_dir(&bin).unwrap();
    std::os::unix::fs::symlink(ekf_binary(), bin.join("killed-filter")).unwrap();
    let launch = plugin_launch_with(
        tmp.path(),
        "[[node]]\nname = \"mine\"\nkind = \"external\"\nrole = \"filter\"\n\
         command = [\"./bin/killed-filter\"]\nrestart = \"on-failure\"\nrestart_delay = 0.5\n",
        "duration = 1200.0\n",
    );
    let reference = offline(&launch, &tmp.path().join("offline"));
    let run = tmp.path().join("run");
    // 40× real time: 30 s of wall time, and the kill lands once quicklook rows exist.
    let launcher = std::process::Command::new(env!("CARGO_BIN_EXE_padstream"))
        .args(["launch", launch.to_str().unwrap(), "--speed", "40", "--out"])
        .arg(&run)
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_rows(&run.join("quicklook.csv.partial"), 200);
    let status = std::process::Command::new("pkill")
        .args([
            "-9",
            "-f",
            &format!("{}/killed-filter --launch", bin.display()),
        ])
        .status()
        .unwrap();
    assert!(
        status.success(),
        "no process of the external filter was found"
    );
    let out = launcher.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("node `mine` failed"), "{stderr}");
    assert!(
        std::fs::read(run.join("product.csv")).unwrap() == reference,
        "the recovered product differs from the fault-free one"
    );
    let s = summary(&run);
    let restarts = s["supervision"]["restarts"].as_array().unwrap();
    assert_eq!(restarts.len(), 1, "{s}");
    assert_eq!(restarts[0]["node"], "mine", "{s}");
}
