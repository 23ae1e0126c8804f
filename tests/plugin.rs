//! Plug-in filter nodes (issue 17, item 1): `kind = "external"` with a `command` and `role =
//! "filter"` runs in place of the ekf node, started with the same arguments and supervised the
//! same way.

mod common;

use std::path::{Path, PathBuf};

use common::{data_lines, launched, offline, summary, wait_for_rows};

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

/// A plug-in's product is its own rows, spliced: every row of `run`'s product the splice did
/// not replace is its quicklook row at that epoch (source `ekf`), every spliced one is the
/// built-in run's (`builtin`: the same batch node on the same data). Returns the spliced rows.
fn assert_spliced_filter_rows(run: &Path, builtin: &Path) -> usize {
    let product = data_lines(&run.join("product.csv"));
    let quicklook = data_lines(&run.join("quicklook.csv"));
    let reference = data_lines(&builtin.join("product.csv"));
    assert_eq!(product.len(), quicklook.len());
    assert_eq!(product.len(), reference.len());
    // The columns before `source,flags`, and the source.
    let fields = |l: &str| l.rsplitn(3, ',').nth(2).unwrap_or_default().to_string();
    let source = |l: &str| l.rsplit(',').nth(1).unwrap_or_default().to_string();
    let mut spliced = 0;
    for ((p, q), r) in product.iter().zip(&quicklook).zip(&reference).skip(1) {
        if source(p).starts_with("splice:") {
            assert_eq!(p, r, "a spliced row differs from the built-in run's");
            spliced += 1;
        } else {
            assert_eq!(source(p), "ekf", "{p}");
            assert_eq!(fields(p), fields(q), "a product row is not the filter's");
        }
    }
    spliced
}

/// The filter as an external program, named by a path relative to the launch file: the
/// quicklook and the node's counters are the built-in run's, the product is its rows spliced
/// as the built-in run splices.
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
    launched(&launch, &run, "max");
    assert!(!reference.is_empty());
    assert!(assert_spliced_filter_rows(&run, &tmp.path().join("builtin")) > 0);
    // The rows; the header names the filter (`external filter `mine``).
    assert!(
        data_lines(&run.join("quicklook.csv"))
            == data_lines(&tmp.path().join("builtin/quicklook.csv"))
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
            "`no-such-filter-on-the-path` is neither beside padstream nor on the PATH",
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
    let reference = launched(&launch, &tmp.path().join("fault-free"), "max");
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

/// The faulty filter (services/faulty-filter: padstream's EKF breaking the contract where
/// told), as a node of a launch file.
fn faulty_node(name: &str, faults: &[&str], extra: &str) -> String {
    let faults: Vec<String> = faults
        .iter()
        .map(|f| format!("\"--fault\", \"{f}\""))
        .collect();
    format!(
        "[[node]]\nname = \"{name}\"\nkind = \"external\"\nrole = \"filter\"\n\
         command = [\"padstream-faulty-filter\", {}]\n{extra}",
        faults.join(", ")
    )
}

/// launch/default.toml in `dir` with `node` beside its ekf (the primary filter) and, if given,
/// `stall` in place of its `[supervision]` stall timeout line.
fn beside_the_ekf(dir: &Path, node: &str, stall: &str) -> PathBuf {
    let scenarios = std::path::absolute("launch/scenarios").unwrap();
    let mut text = std::fs::read_to_string("launch/default.toml")
        .unwrap()
        .replace("\"scenarios/", &format!("\"{}/", scenarios.display()))
        .replace("[gaps]", "[product]\nprimary = \"ekf\"\n\n[gaps]");
    if !stall.is_empty() {
        text = text.replace("stall_timeout = 10.0", stall);
    }
    let launch = dir.join("side.toml");
    std::fs::write(&launch, text + "\n" + node).unwrap();
    launch
}

/// The `source` column of every data row of a product-format file, by epoch index.
fn sources(path: &Path) -> Vec<String> {
    data_lines(path)
        .iter()
        .skip(1)
        .map(|l| l.rsplit(',').nth(1).unwrap_or_default().to_string())
        .collect()
}

/// The plug-in template (launch/plugin_template.toml) keeps the contract: one accepted row
/// per gyro epoch, nothing rejected or lost, and its product is its rows spliced.
#[test]
fn the_template_plugin_keeps_the_contract() {
    let tmp = tempfile::tempdir().unwrap();
    offline(
        Path::new("launch/default.toml"),
        &tmp.path().join("builtin"),
    );
    let run = tmp.path().join("run");
    launched(Path::new("launch/plugin_template.toml"), &run, "max");
    let s = summary(&run);
    let n = s["gyro_samples"].as_u64().unwrap();
    let t = &s["filters"]["template"];
    assert_eq!(
        (t["kind"].as_str(), t["primary"].as_bool()),
        (Some("external"), Some(true))
    );
    assert_eq!(
        (t["rows"].as_u64(), t["accepted"].as_u64()),
        (Some(n), Some(n)),
        "{t}"
    );
    assert_eq!(t["rejected"], serde_json::json!({}), "{t}");
    assert!(
        t["lost"].as_object().unwrap().values().all(|v| v == 0),
        "{t}"
    );
    assert_eq!(s["nodes"]["template"]["published"], n, "{}", s["nodes"]);
    assert!(assert_spliced_filter_rows(&run, &tmp.path().join("builtin")) > 0);
    // The placeholder resets to every star attitude and propagates between frames: its
    // product is the star tracker's noise outside the gap (measured 2.01 arcsec pointing over
    // the run) and the splice inside. 2.5 arcsec is that + 25 %; a propagation off by a sign
    // or a frame would be hundreds.
    let pointing = s["metrics"]["whole"]["pointing_arcsec"].as_f64().unwrap();
    assert!(
        pointing < 2.5,
        "template product pointing {pointing} arcsec"
    );
}

/// Three filters on one stream (launch/side_by_side.toml): the products are the primary's,
/// as if it ran alone; every other filter's quicklook is what it makes alone; the summary has
/// each one's figures.
#[test]
fn filters_run_side_by_side() {
    let tmp = tempfile::tempdir().unwrap();
    let alone = tmp.path().join("alone");
    offline(Path::new("launch/default.toml"), &alone);
    let six = tmp.path().join("default6.toml");
    let text = std::fs::read_to_string("launch/default.toml")
        .unwrap()
        .replace("states = 15", "states = 6")
        .replace(
            "\"scenarios/",
            &format!(
                "\"{}/",
                std::path::absolute("launch/scenarios").unwrap().display()
            ),
        );
    std::fs::write(&six, text).unwrap();
    let alone6 = tmp.path().join("alone6");
    offline(&six, &alone6);
    let run = tmp.path().join("run");
    launched(Path::new("launch/side_by_side.toml"), &run, "max");
    for file in ["product.csv", "quicklook.csv"] {
        assert!(
            data_lines(&run.join(file)) == data_lines(&alone.join(file)),
            "{file}"
        );
    }
    assert!(
        data_lines(&run.join("quicklook-ekf6.csv")) == data_lines(&alone6.join("quicklook.csv")),
        "the EKF6 beside the EKF15 is not the EKF6 alone"
    );
    let s = summary(&run);
    assert_eq!(s["primary"], "ekf");
    let f = s["filters"].as_object().unwrap();
    let names: Vec<&str> = f.keys().map(String::as_str).collect();
    assert_eq!(names, ["ekf", "ekf6", "template"]);
    assert_eq!(f["ekf"]["metrics"], s["quicklook"]["metrics"]);
    assert_eq!(
        f["ekf6"]["metrics"],
        summary(&alone6)["quicklook"]["metrics"]
    );
    assert_eq!(f["template"]["primary"], false);
    let n = s["gyro_samples"].as_u64().unwrap();
    assert_eq!(sources(&run.join("quicklook-template.csv")).len() as u64, n);
}

/// A primary plug-in that breaks every rule once: each bad row is rejected and counted by
/// reason, each epoch it failed becomes a `degraded:<why>` row of the quicklook and of the
/// product, and every epoch still has exactly one row.
#[test]
fn a_misbehaving_plugin_is_caught_row_by_row() {
    let tmp = tempfile::tempdir().unwrap();
    let faults = [
        "nan@1000",
        "unnormalized@1100",
        "duplicate@1200",
        "backward@1300",
        "skip@1400",
        "offgrid@1500",
        "stop@5000",
    ];
    let launch = plugin_launch(
        tmp.path(),
        &faulty_node("faulty", &faults, "restart = \"never\"\n"),
    );
    let run = tmp.path().join("run");
    // The run completes and says it lost messages (exit status 1): loss is explicit.
    let o = common::launch_output(&launch, &run, &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{stderr}");
    assert!(
        stderr.contains("5 message(s) were dropped or rejected"),
        "{stderr}"
    );
    let s = summary(&run);
    assert_eq!(s["complete"], true);
    let n = s["gyro_samples"].as_u64().unwrap() as usize;
    let f = &s["filters"]["faulty"];
    let want_rejected = serde_json::json!({
        "not_finite": 1, "not_unit_quaternion": 1, "duplicate": 1, "backward": 1,
        "not_a_gyro_epoch": 1,
    });
    assert_eq!(f["rejected"], want_rejected, "{f}");
    // 10 Hz epochs from 0 s: index = 10 × seconds. The stream stops at 5000 s.
    let ended = n - 50_000;
    assert_eq!(
        f["lost"],
        serde_json::json!({"rejected": 2, "missing": 2, "ended": ended, "failed": 0}),
        "{f}"
    );
    for file in ["quicklook.csv", "product.csv"] {
        let src = sources(&run.join(file));
        assert_eq!(src.len(), n, "{file}: one row per epoch");
        for (k, why) in [
            (10_000, "degraded:rejected"),
            (11_000, "degraded:rejected"),
            (14_000, "degraded:missing"),
            (15_000, "degraded:missing"),
            (50_000, "degraded:ended"),
            (n - 1, "degraded:ended"),
        ] {
            assert_eq!(src[k], why, "{file}: epoch {k}");
        }
        for k in [
            9_999, 10_001, 12_000, 12_001, 13_000, 13_001, 14_001, 15_001, 49_999,
        ] {
            assert!(
                !src[k].starts_with("degraded"),
                "{file}: epoch {k}: {}",
                src[k]
            );
        }
    }
    // A flagged row holds the last good estimate: the attitude of the epoch before.
    let q = data_lines(&run.join("quicklook.csv"));
    let attitude = |l: &str| l.split(',').skip(1).take(4).collect::<Vec<_>>().join(",");
    assert_eq!(attitude(&q[1 + 14_000]), attitude(&q[1 + 13_999]));
    assert_eq!(s["nodes"]["product"]["rejected"], 5, "{}", s["nodes"]);
}

/// An optional filter beside the primary that crashes: the launcher lets it go, the run
/// completes with the primary's products untouched, and the crashed filter's epochs left are
/// `degraded:failed` in its quicklook, counted in the summary.
#[test]
fn a_crashed_optional_filter_is_let_go_and_its_epochs_flagged() {
    let tmp = tempfile::tempdir().unwrap();
    let alone = tmp.path().join("alone");
    offline(Path::new("launch/default.toml"), &alone);
    let node = faulty_node("faulty", &["crash@3000"], "optional = true\n");
    let launch = beside_the_ekf(tmp.path(), &node, "");
    let run = tmp.path().join("run");
    launched(&launch, &run, "max");
    assert!(data_lines(&run.join("product.csv")) == data_lines(&alone.join("product.csv")));
    let s = summary(&run);
    let n = s["gyro_samples"].as_u64().unwrap() as usize;
    assert_eq!(
        s["filters"]["faulty"]["lost"]["failed"],
        n - 30_000,
        "{}",
        s["filters"]
    );
    assert_eq!(
        s["supervision"]["lost_optional_nodes"][0]["node"], "faulty",
        "{}",
        s["supervision"]
    );
    let src = sources(&run.join("quicklook-faulty.csv"));
    assert_eq!(src.len(), n);
    assert!(src[..30_000].iter().all(|s| s == "ekf" || s == "starless"));
    assert!(src[30_000..].iter().all(|s| s == "degraded:failed"));
}

/// The adaptive filter as a plug-in (launch/adaptive.toml: primary, with padstream's EKF15
/// and EKF6 beside it on the RTW scan): its rows are the library's adaptive filter on the same
/// data, bit for bit, it switches to 6 states after the scan, and it points within 5 % of the EKF15 (issue 17, item 4;
/// tests/estimators.rs holds it to that over three seeds of three scenarios).
#[test]
fn the_adaptive_plugin_is_the_library_filter() {
    use padstream::estimators::adaptive::{AdaptiveConfig, AdaptiveStream};
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let file = Path::new("launch/adaptive.toml");
    launched(file, &run, "max");
    let launch = padstream::launch::Launch::from_file(file).unwrap();
    let tuning = padstream::nodes::one_process::launch_tuning(&launch)
        .unwrap()
        .values;
    let (data, _, _) = padstream::nodes::one_process::load_source_reported(&launch).unwrap();
    let (events, _) = padstream::estimators::events::merge(&data.gyro, &data.stars).unwrap();
    let mut adaptive = AdaptiveStream::new(tuning, AdaptiveConfig::default());
    let mut rows = Vec::new();
    adaptive.process(&events, &mut rows).unwrap();
    let streamed: Vec<Vec<f64>> = data_lines(&run.join("quicklook.csv"))
        .iter()
        .skip(1)
        .map(|l| {
            l.split(',')
                .skip(1)
                .take(4)
                .map(|v| v.parse().unwrap())
                .collect()
        })
        .collect();
    assert_eq!(streamed.len(), rows.len());
    for (s, e) in streamed.iter().zip(&rows) {
        assert_eq!(
            s[..],
            padstream::attitude::to_wire(&e.attitude)[..],
            "{:?}",
            e.time
        );
    }
    let s = summary(&run);
    assert_eq!(
        s["nodes"]["adaptive"]["switches"],
        adaptive.switches.len(),
        "{}",
        s["nodes"]
    );
    // 15 states through the scan (0 to 5800 s) and the dwell, 6 in the quiet 1200 s after.
    assert_eq!(adaptive.switches.len(), 1, "{:?}", adaptive.switches);
    assert_eq!(adaptive.states(), Some(6));
    let pointing = |f: &str| {
        s["filters"][f]["metrics"]["whole"]["pointing_arcsec"]
            .as_f64()
            .unwrap()
    };
    assert!(
        pointing("adaptive") <= 1.05 * pointing("ekf15"),
        "adaptive {} vs ekf15 {}",
        pointing("adaptive"),
        pointing("ekf15")
    );
}

/// An optional filter that hangs (alive, heartbeat going, taking nothing): the launcher names
/// it stalled, kills it after the stall timeout and lets it go; the product flags its epochs
/// left `degraded:failed` once its heartbeat stopped; the run completes with the primary's
/// product untouched.
#[test]
fn a_hung_optional_filter_is_stopped_let_go_and_its_epochs_flagged() {
    let tmp = tempfile::tempdir().unwrap();
    let alone = tmp.path().join("alone");
    offline(Path::new("launch/default.toml"), &alone);
    let node = faulty_node("faulty", &["hang@3000"], "optional = true\n");
    let launch = beside_the_ekf(tmp.path(), &node, "stall_timeout = 2.0");
    let run = tmp.path().join("run");
    let o = common::launch_output(&launch, &run, &["--speed", "max"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("node `faulty` stalled"), "{stderr}");
    assert!(data_lines(&run.join("product.csv")) == data_lines(&alone.join("product.csv")));
    let s = summary(&run);
    let n = s["gyro_samples"].as_u64().unwrap() as usize;
    let lost = &s["supervision"]["lost_optional_nodes"][0];
    assert_eq!(lost["node"], "faulty", "{}", s["supervision"]);
    assert!(
        lost["cause"].as_str().unwrap().contains("stalled"),
        "{lost}"
    );
    let src = sources(&run.join("quicklook-faulty.csv"));
    assert_eq!(src.len(), n);
    // It hung before publishing the row of 3000 s; every later epoch is flagged.
    assert!(src[..30_000].iter().all(|s| s == "ekf" || s == "starless"));
    assert!(src[30_000..].iter().all(|s| s == "degraded:failed"));
    assert_eq!(s["filters"]["faulty"]["lost"]["failed"], n - 30_000);
}
