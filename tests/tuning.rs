//! Filter tuning through the pipeline (issue 16, item 1): a simulated scenario is filtered with
//! its own gyro noise, a `[filter] tuning` file and inline `[filter]` keys override it, every
//! node (ekf, batch) and `run --offline` use the same values, summary.json says where they
//! came from, and a recording carries them to its replay.

mod common;

use std::path::{Path, PathBuf};

use common::{data_lines, launched, offline, ok, padstream, summary};

/// launch/starless_800_hrg.toml in `dir`, its scenario path made absolute, with `filter` added
/// to its `[filter]` and `nodes` to its nodes.
fn hrg_launch(dir: &Path, name: &str, filter: &str, nodes: &str) -> PathBuf {
    let scenarios = std::path::absolute("launch/scenarios").unwrap();
    let text = std::fs::read_to_string("launch/starless_800_hrg.toml")
        .unwrap()
        .replace("\"scenarios/", &format!("\"{}/", scenarios.display()))
        .replace(
            "[filter]\nstates = 15\n",
            &format!("[filter]\nstates = 15\n{filter}"),
        )
        + nodes;
    let path = dir.join(format!("launch-{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

fn pointing(s: &serde_json::Value) -> f64 {
    s["metrics"]["whole"]["pointing_arcsec"].as_f64().unwrap()
}

/// Table 6.1's rate random walk, 50× the HRG's that the scenario simulates.
const TABLE_6_1_K: &str = "[noise]\nrate_random_walk = 7.733e-9\n";

/// The HRG scenario (K = 1.547e-10) filtered by default with its own noise, then with a file
/// that sets Table 6.1's K, then with that file and the HRG K inline over it.
///
/// The figures are seeded and fixed (0.444″ tuned, 0.541″ with Table 6.1's K, the issue's
/// finding); the bound asks the tuned run to be better by 10 %, which a tuning that did not
/// reach the filter (equal figures) cannot meet. The inline key must restore the default run
/// exactly: the same values give the same rows, bit for bit.
#[test]
fn the_scenarios_noise_is_the_default_and_a_file_and_inline_keys_override_it() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("k.toml"), TABLE_6_1_K).unwrap();
    let runs = [
        ("own", ""),
        ("file", "tuning = \"k.toml\"\n"),
        (
            "inline",
            "tuning = \"k.toml\"\n[filter.noise]\nrate_random_walk = 1.547e-10\n",
        ),
    ];
    let mut s = Vec::new();
    for (name, filter) in runs {
        let launch = hrg_launch(tmp.path(), name, filter, "");
        let out = tmp.path().join(format!("out-{name}"));
        offline(&launch, &out);
        s.push((summary(&out), data_lines(&out.join("product.csv"))));
    }
    let t: Vec<&serde_json::Value> = s.iter().map(|(s, _)| &s["tuning"]).collect();
    assert_eq!(t[0]["base"]["kind"], "scenario", "{}", t[0]);
    assert!(
        t[0]["base"]["file"]
            .as_str()
            .unwrap()
            .ends_with("starless_800_hrg.toml")
    );
    assert_eq!(t[0]["values"]["noise"]["rate_random_walk"], 1.547e-10);
    assert_eq!(t[0]["values"]["noise"]["angle_random_walk"], 2.424e-7);
    assert!(t[0]["file"].is_null() && t[0]["inline"] == serde_json::json!([]));

    assert_eq!(t[1]["values"]["noise"]["rate_random_walk"], 7.733e-9);
    assert_eq!(t[1]["values"]["noise"]["angle_random_walk"], 2.424e-7);
    assert!(t[1]["file"]["path"].as_str().unwrap().ends_with("k.toml"));
    assert_eq!(
        t[1]["file"]["keys"],
        serde_json::json!(["noise.rate_random_walk"])
    );
    let (own, table) = (pointing(&s[0].0), pointing(&s[1].0));
    assert!(
        own < 0.9 * table,
        "own noise {own}″ against Table 6.1's K {table}″"
    );

    assert_eq!(t[2]["values"], t[0]["values"]);
    assert_eq!(
        t[2]["inline"],
        serde_json::json!(["noise.rate_random_walk"])
    );
    assert!(s[2].1 == s[0].1, "the same tuning gave other rows");
}

/// A tuned run through the processes equals `run --offline` byte for byte (so the ekf and the
/// batch node filter and splice with the file's values, as the offline run does), and its
/// recording replays to the same bytes after the tuning file is gone: the recorder wrote the
/// values into the recorded launch text.
#[test]
fn a_tuned_run_streams_records_and_replays_as_offline() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("k.toml");
    std::fs::write(&file, TABLE_6_1_K).unwrap();
    let launch = hrg_launch(
        tmp.path(),
        "tuned",
        "tuning = \"k.toml\"\ninitial_attitude_sigma = 2e-5\n",
        "\n[[node]]\nname = \"recorder\"\nkind = \"recorder\"\n",
    );
    let reference = offline(&launch, &tmp.path().join("offline"));
    let run = tmp.path().join("run");
    let streamed = launched(&launch, &run, "max");
    assert!(
        streamed == reference,
        "streamed and offline products differ"
    );
    let quicklook = |dir: &Path| std::fs::read(dir.join("quicklook.csv")).unwrap();
    assert!(quicklook(&run) == quicklook(&tmp.path().join("offline")));
    let tuning = &summary(&run)["tuning"];
    assert_eq!(tuning["values"]["initial_attitude_sigma"], 2e-5);
    assert_eq!(tuning["values"]["noise"]["rate_random_walk"], 7.733e-9);

    std::fs::remove_file(&file).unwrap();
    let replay = tmp.path().join("replay");
    ok(padstream(&[
        "replay",
        run.join("recording.padrec").to_str().unwrap(),
        "--out",
        replay.to_str().unwrap(),
    ]));
    assert!(
        std::fs::read(replay.join("product.csv")).unwrap() == reference,
        "the replay did not filter with the recorded tuning"
    );
    let replayed = &summary(&replay)["tuning"];
    assert_eq!(replayed["values"], tuning["values"]);
}

/// A tuning file that is missing or holds a bad value stops the launch before any node starts,
/// naming the file (and the key); no product is written.
#[test]
fn a_bad_tuning_file_is_refused_before_any_node_starts() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(
        tmp.path().join("bad.toml"),
        "[noise]\nangle_random_walk = -2.4e-7\n",
    )
    .unwrap();
    for (name, filter, says) in [
        (
            "missing",
            "tuning = \"nope.toml\"\n",
            "nope.toml: cannot read tuning file",
        ),
        (
            "bad",
            "tuning = \"bad.toml\"\n",
            "bad.toml: key `noise.angle_random_walk`: -0.00000024 is not positive",
        ),
        (
            "inline",
            "initial_bias_sigma = 0.0\n",
            "key `filter.initial_bias_sigma`: 0 is not positive",
        ),
    ] {
        let launch = hrg_launch(tmp.path(), name, filter, "");
        let out = tmp.path().join(format!("out-{name}"));
        let o = padstream(&[
            "launch",
            launch.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{name}");
        assert!(e.contains(says), "{name}: {e}");
        assert_eq!(e.matches(says).count(), 1, "{name}: said once\n{e}");
        // Nodes log under their names and the launcher reports their counters.
        let stdout = String::from_utf8_lossy(&o.stdout);
        for node in ["gyro-replay", "star-replay", "ekf", "product"] {
            assert!(
                !e.contains(node) && !stdout.contains(node),
                "{name}: {node} ran\n{e}"
            );
        }
        assert!(!out.join("product.csv").exists(), "{name}");
    }
}
