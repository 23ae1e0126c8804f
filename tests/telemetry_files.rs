//! Mission telemetry files in (the telemetry issue): bad records are reported with file:line and
//! reason, skipped without losing anything else, or stop the run under `fail`; every declared
//! convention of the same data gives the same product.

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use common::{SPLICING_NODES, ok, padstream};
use padstream::formats::telemetry_export::{
    ExportLayout, GyroForm, TimeForm, export_gyro, export_star,
};
use padstream::time::calendar::{TaiNs, TimeSystem, parse_iso};
use serde_json::Value;

const SAMPLE: &str = "launch/telemetry/sample";

/// A launch file in `dir` over `dir/gyro.csv` and `dir/star.csv` (the sample's splice set-up).
fn launch_file(dir: &Path) -> PathBuf {
    let text = format!(
        r#"name = "files"
speed = "max"
out = "out"
[source]
gyro = "gyro.csv"
star = "star.csv"
[splice]
pre_margin = 240.0
post_margin = 200.0
timeout = 300.0
{SPLICING_NODES}"#
    );
    let path = dir.join("files.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn offline(launch: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "run",
        "--offline",
        launch.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    padstream(&args)
}

fn launched(launch: &Path, out: &Path, extra: &[&str]) -> Output {
    common::launch_output(launch, out, extra)
}

fn summary(out: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

/// The sample files, with `gyro` and `star` rewritten by the closures.
fn sample_dir(
    gyro: impl FnOnce(&mut Vec<String>),
    star: impl FnOnce(&mut Vec<String>),
) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for (name, edit) in [
        (
            "gyro.csv",
            Box::new(gyro) as Box<dyn FnOnce(&mut Vec<String>)>,
        ),
        ("star.csv", Box::new(star)),
    ] {
        let text = std::fs::read_to_string(Path::new(SAMPLE).join(name)).unwrap();
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        edit(&mut lines);
        let mut joined = lines.join("\n");
        // A last line that is a cut-off record stays without its line feed.
        if !joined.ends_with("<cut>") {
            joined.push('\n');
        }
        std::fs::write(dir.path().join(name), joined.replace("<cut>", "")).unwrap();
    }
    dir
}

/// The index of the first data line (after the column line).
fn first_data(lines: &[String]) -> usize {
    lines.iter().position(|l| l.starts_with("time,")).unwrap() + 1
}

fn fields(line: &str) -> Vec<String> {
    line.split(',').map(str::to_string).collect()
}

/// Inserts `bad` lines after data lines, returning the 1-based line numbers they end up on.
fn insert_after(lines: &mut Vec<String>, bad: Vec<(usize, String)>) -> Vec<usize> {
    let start = first_data(lines);
    let mut numbers = Vec::new();
    // Insert from the end so the earlier indices stay valid, then compute the final numbers.
    let mut sorted = bad;
    sorted.sort_by_key(|(i, _)| *i);
    for (k, (i, _)) in sorted.iter().enumerate() {
        numbers.push(start + i + 1 + k + 1);
    }
    for (i, text) in sorted.into_iter().rev() {
        lines.insert(start + i + 1, text);
    }
    numbers
}

/// Data line `i` of `lines` with field `col` set to `v`.
fn edited(lines: &[String], i: usize, col: usize, v: &str) -> String {
    let mut f = fields(&lines[first_data(lines) + i]);
    f[col] = v.to_string();
    f.join(",")
}

/// One bad gyro record of each kind, built from the good lines around it (inserted after data
/// line `i`, most carry line `i + 1`'s time).
fn bad_gyro(lines: &[String]) -> Vec<(usize, String, &'static str)> {
    let d = first_data(lines);
    let line = |i: usize| fields(&lines[d + i]);
    let with = |i: usize, col: usize, v: &str| edited(lines, i + 1, col, v);
    vec![
        (100, with(100, 1, "NaN"), "not_finite"),
        (200, with(200, 2, "inf"), "not_finite"),
        (
            300,
            {
                let f = line(301);
                f[..4].join(",")
            },
            "column_count",
        ),
        (400, with(400, 3, "1.2.3"), "unparseable"),
        (
            500,
            {
                let mut f = line(450);
                f[1] = "1e-4".into();
                f.join(",")
            },
            "time_backwards",
        ),
        (600, with(599, 1, "2e-4"), "duplicate_time"),
        (700, with(700, 1, "100.0"), "absurd_rate"),
        (800, with(800, 0, "2003-13-01T00:00:00Z"), "time"),
        (900, with(900, 4, "broken"), "status"),
        // A line of a megabyte, with a valid record at its start: over the 64 KiB limit.
        (
            950,
            format!("{}{}", with(950, 1, "1e-6"), " ".repeat(1 << 20)),
            "oversize",
        ),
    ]
}

fn bad_star(lines: &[String]) -> Vec<(usize, String, &'static str)> {
    let with = |i: usize, col: usize, v: &str| edited(lines, i + 1, col, v);
    vec![
        (20, with(20, 1, "0.9"), "non_unit_quaternion"),
        (40, with(40, 5, "0"), "sigma"),
        (60, with(60, 6, "-19"), "sigma"),
        (80, with(80, 2, "NaN"), "not_finite"),
        (100, with(99, 5, "1.3"), "duplicate_time"),
    ]
}

#[test]
fn bad_records_are_reported_skipped_and_lose_nothing() {
    let clean = sample_dir(|_| {}, |_| {});
    let clean_out = clean.path().join("out");
    ok(offline(&launch_file(clean.path()), &clean_out, &[]));
    let reference = std::fs::read(clean_out.join("product.csv")).unwrap();

    let mut want_gyro = Vec::new();
    let mut want_star = Vec::new();
    let bad = sample_dir(
        |lines| {
            let b = bad_gyro(lines);
            let kinds: Vec<&str> = b.iter().map(|x| x.2).collect();
            let numbers = insert_after(lines, b.into_iter().map(|(i, t, _)| (i, t)).collect());
            // A record cut off by an interrupted write: the file's last line, no line feed.
            let last = lines.last().unwrap().clone();
            lines.push(format!("{}<cut>", &last[..20]));
            want_gyro = numbers.into_iter().zip(kinds).collect::<Vec<_>>();
            want_gyro.push((lines.len(), "truncated"));
        },
        |lines| {
            let b = bad_star(lines);
            let kinds: Vec<&str> = b.iter().map(|x| x.2).collect();
            let numbers = insert_after(lines, b.into_iter().map(|(i, t, _)| (i, t)).collect());
            want_star = numbers.into_iter().zip(kinds).collect();
        },
    );
    let launch = launch_file(bad.path());

    // Offline and through the processes: the same product as the clean files.
    let off = bad.path().join("off");
    let o = offline(&launch, &off, &[]);
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{stderr}");
    assert!(
        std::fs::read(off.join("product.csv")).unwrap() == reference,
        "the product of the files with bad records differs from the clean product"
    );
    let on = bad.path().join("on");
    let o = launched(&launch, &on, &[]);
    let launch_err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{launch_err}");
    assert!(std::fs::read(on.join("product.csv")).unwrap() == reference);

    for (out, stderr) in [(&off, &stderr), (&on, &launch_err)] {
        let s = summary(out);
        let inputs = s["inputs"].as_array().unwrap();
        for (input, want, file) in [
            (&inputs[0], &want_gyro, "gyro.csv"),
            (&inputs[1], &want_star, "star.csv"),
        ] {
            assert_eq!(input["rejected"], want.len(), "{input}");
            let got: Vec<(usize, String)> = input["first"]
                .as_array()
                .unwrap()
                .iter()
                .map(|b| {
                    (
                        b["line"].as_u64().unwrap() as usize,
                        b["kind"].as_str().unwrap().to_string(),
                    )
                })
                .collect();
            let want: Vec<(usize, String)> =
                want.iter().map(|(l, k)| (*l, k.to_string())).collect();
            assert_eq!(got, want, "{file}");
            // Each rejection is on stderr as file:line: [column: ]reason.
            for (line, _) in &want {
                let tag = format!("{file}:{line}: ");
                assert!(stderr.contains(&tag), "{tag} not reported:\n{stderr}");
            }
            assert_eq!(
                input["accepted"].as_u64().unwrap() + input["rejected"].as_u64().unwrap(),
                input["records"].as_u64().unwrap()
            );
        }
    }
    assert!(
        stderr.contains("column `x`: `NaN` is not finite"),
        "{stderr}"
    );
    assert!(stderr.contains("duplicate time stamp"), "{stderr}");
    assert!(stderr.contains("time goes backwards"), "{stderr}");
    assert!(stderr.contains("above the limit of 1e0 rad/s"), "{stderr}");
    assert!(stderr.contains("truncated last line"), "{stderr}");
    assert!(
        stderr.contains("the line is longer than the record limit of 65536 bytes"),
        "{stderr}"
    );
    assert!(stderr.contains("column `qs`: quaternion norm"), "{stderr}");
    assert!(
        stderr.contains("column `sigma_cross`: sigma `0` is not positive"),
        "{stderr}"
    );
}

#[test]
fn fail_policy_stops_at_the_first_bad_record() {
    let mut first = 0;
    let bad = sample_dir(
        |lines| {
            let b = bad_gyro(lines);
            let numbers = insert_after(lines, b.into_iter().map(|(i, t, _)| (i, t)).collect());
            first = numbers[0];
        },
        |_| {},
    );
    let launch = launch_file(bad.path());
    let want = format!("gyro.csv:{first}: column `x`: `NaN` is not finite");
    let o = offline(
        &launch,
        &bad.path().join("off"),
        &["--on-bad-record", "fail"],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(stderr.contains(&want), "{stderr}");
    assert!(!bad.path().join("off/product.csv").exists());
    // The failure is recorded as the launcher records one: not complete, and why.
    let failure: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(bad.path().join("off/summary.json.partial")).unwrap(),
    )
    .unwrap();
    assert_eq!(failure["complete"], false, "{failure}");
    assert!(
        failure["cause"].as_str().unwrap().contains(&want),
        "{failure}"
    );
    assert!(!bad.path().join("off/summary.json").exists());

    // Through the processes, even with recovery on, the launcher finds the bad record before
    // any node starts: one message, no node, no recovery.
    let o = launched(
        &launch,
        &bad.path().join("on"),
        &["--on-bad-record", "fail", "--restart", "on-failure"],
    );
    refused_before_any_node(&o, &want);
}

/// The launch failed with `want` said once, before any node started.
fn refused_before_any_node(o: &Output, want: &str) {
    let stderr = String::from_utf8_lossy(&o.stderr);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(!o.status.success());
    assert_eq!(stderr.matches(want).count(), 1, "{want}: {stderr}");
    // Nodes log under their names and the launcher reports their counters; neither is there.
    for node in ["gyro-replay", "star-replay", "ekf", "product"] {
        assert!(!stderr.contains(node), "{node} ran: {stderr}");
        assert!(!stdout.contains(node), "{node} ran: {stdout}");
    }
    assert!(!stdout.contains("recovering"), "{stdout}");
}

/// The issue's silent successes and late errors: a missing file, a gyro file of a header
/// only, one whose every record is rejected. Each is one message at once, through the
/// launcher as offline.
#[test]
fn inputs_that_cannot_make_a_product_are_refused_at_once() {
    let header_only = sample_dir(|l| l.truncate(first_data(l)), |_| {});
    let all_bad = sample_dir(
        |l| {
            let d = first_data(l);
            for i in d..l.len() {
                l[i] = edited(l, i - d, 1, "NaN");
            }
        },
        |_| {},
    );
    let missing = sample_dir(|_| {}, |_| {});
    std::fs::remove_file(missing.path().join("star.csv")).unwrap();
    let first_bad = {
        let text = std::fs::read_to_string(all_bad.path().join("gyro.csv")).unwrap();
        text.lines().position(|l| l.contains("NaN")).unwrap() + 1
    };
    for (dir, want) in [
        (
            &header_only,
            "gyro.csv: no record accepted: the file has no data lines".to_string(),
        ),
        (
            &all_bad,
            format!(
                "data lines were rejected; the first: {}:{first_bad}: column `x`: `NaN` is not finite",
                all_bad.path().join("gyro.csv").display()
            ),
        ),
        (&missing, "star.csv: No such file or directory".to_string()),
    ] {
        let launch = launch_file(dir.path());
        let o = launched(&launch, &dir.path().join("on"), &[]);
        refused_before_any_node(&o, &want);
        let o = offline(&launch, &dir.path().join("off"), &[]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success());
        assert!(stderr.contains(&want), "{want}: {stderr}");
        assert!(!dir.path().join("off/product.csv").exists());
    }
}

#[test]
fn unreadable_files_are_refused_whole() {
    for (edit, want) in [
        (
            Box::new(|l: &mut Vec<String>| l.clear()) as Box<dyn Fn(&mut Vec<String>)>,
            "gyro.csv:1: the file is empty",
        ),
        (
            Box::new(|l: &mut Vec<String>| {
                l.remove(0);
            }),
            "gyro.csv:1: missing header: expected `# padstream-telemetry-gyro/1` or `# padstream-gyro/1`",
        ),
        (
            Box::new(|l: &mut Vec<String>| l.retain(|x| !x.starts_with("# unit"))),
            "missing header: no `# unit = …` declaration",
        ),
        (
            Box::new(|l: &mut Vec<String>| {
                for x in l.iter_mut().filter(|x| x.starts_with("time,")) {
                    *x = "time,x,y".into();
                }
            }),
            "the declarations give the column line `time,x,y,z` or `time,x,y,z,status`, found `time,x,y`",
        ),
    ] {
        let dir = sample_dir(|l| edit(l), |_| {});
        let o = offline(&launch_file(dir.path()), &dir.path().join("out"), &[]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success());
        assert!(stderr.contains(want), "{want}: {stderr}");
    }
}

/// The sample scenario simulated in this process: the data the conventions are written from.
fn sample_data() -> padstream::sim::SimData {
    let s =
        padstream::scenario::Scenario::from_file(&Path::new(SAMPLE).join("scenario.toml")).unwrap();
    padstream::sim::Simulation::new(s.sim_config().unwrap()).collect_all()
}

fn write_layout(
    data: &padstream::sim::SimData,
    epoch: TaiNs,
    layout: &ExportLayout,
) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let gyro = export_gyro(&data.gyro, epoch, 100_000_000, layout, "test");
    let star = export_star(&data.stars, epoch, layout, "test");
    std::fs::write(dir.path().join("gyro.csv"), gyro).unwrap();
    std::fs::write(dir.path().join("star.csv"), star).unwrap();
    dir
}

#[test]
fn every_declared_convention_gives_the_same_product() {
    let data = sample_data();
    let epoch = parse_iso("2003-10-01T00:00:00", TimeSystem::Tai).unwrap();
    let base = ExportLayout {
        time: TimeForm::Seconds(TimeSystem::Tai),
        gyro: GyroForm::IncrementRad,
        end_tagged: false,
        scalar_first: false,
        body_to_inertial: false,
        cross_boresight: false,
        sigma_arcsec: false,
    };
    // Each line changes declarations whose conversion is exact (reordering, conjugation, time
    // forms): the products must be identical to the bit.
    let exact = [
        base,
        ExportLayout {
            scalar_first: true,
            ..base
        },
        ExportLayout {
            body_to_inertial: true,
            ..base
        },
        ExportLayout {
            scalar_first: true,
            body_to_inertial: true,
            ..base
        },
        ExportLayout {
            cross_boresight: true,
            ..base
        },
        ExportLayout {
            time: TimeForm::Iso(TimeSystem::Utc),
            ..base
        },
        ExportLayout {
            time: TimeForm::Iso(TimeSystem::Tai),
            end_tagged: true,
            ..base
        },
        ExportLayout {
            time: TimeForm::Seconds(TimeSystem::Utc),
            ..base
        },
    ];
    let mut products = Vec::new();
    for layout in &exact {
        let dir = write_layout(&data, epoch, layout);
        let out = dir.path().join("out");
        ok(offline(&launch_file(dir.path()), &out, &[]));
        let p = std::fs::read_to_string(out.join("product.csv")).unwrap();
        // The epoch header is the same TAI instant whatever the files' time system.
        assert!(p.contains("# epoch = 2003-10-01T00:00:00\n"), "{layout:?}");
        products.push(p);
    }
    for (layout, p) in exact.iter().zip(&products) {
        assert!(*p == products[0], "{layout:?} gives a different product");
    }
    assert_eq!(
        products[0].lines().filter(|l| !l.starts_with('#')).count(),
        6001
    );

    // Unit conversions (deg/s, arcsec) round in the last bit: the attitude agrees to 1e-9 rad
    // (0.2 mas), a million times below the star tracker's noise.
    let converted = [
        ExportLayout {
            gyro: GyroForm::RateDegS,
            sigma_arcsec: true,
            ..base
        },
        ExportLayout {
            gyro: GyroForm::AngleArcsec,
            ..base
        },
        ExportLayout::SAMPLE,
    ];
    let reference = quaternions(&products[0]);
    for layout in &converted {
        let dir = write_layout(&data, epoch, layout);
        let out = dir.path().join("out");
        ok(offline(&launch_file(dir.path()), &out, &[]));
        let q = quaternions(&std::fs::read_to_string(out.join("product.csv")).unwrap());
        assert_eq!(q.len(), reference.len(), "{layout:?}");
        let worst = q
            .iter()
            .zip(&reference)
            .map(|(a, b)| (0..4).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "{layout:?}: {worst:e}");
    }
}

fn quaternions(product: &str) -> Vec<[f64; 4]> {
    product
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("time_ns"))
        .map(|l| {
            let f: Vec<f64> = l
                .split(',')
                .skip(1)
                .take(4)
                .map(|x| x.parse().unwrap())
                .collect();
            [f[0], f[1], f[2], f[3]]
        })
        .collect()
}

#[test]
fn noise_reads_the_telemetry_gyro_file() {
    // The sample set's gyro file (rates in deg/s, UTC stamps) against the same simulation in
    // the simulator's dialect (increments in rad): the same Allan deviations, to the rounding of
    // the unit conversion (1e-9 relative is ~10⁶ times that rounding).
    let dir = tempfile::tempdir().unwrap();
    let sim = dir.path().join("sim");
    ok(padstream(&[
        "simulate",
        "--scenario",
        &format!("{SAMPLE}/scenario.toml"),
        "--out",
        sim.to_str().unwrap(),
    ]));
    let mut tables = Vec::new();
    for (gyro, name) in [
        (format!("{SAMPLE}/gyro.csv"), "telemetry"),
        (sim.join("gyro.csv").display().to_string(), "simulator"),
    ] {
        let out = dir.path().join(name);
        ok(padstream(&[
            "noise",
            "--gyro",
            &gyro,
            "--out",
            out.to_str().unwrap(),
        ]));
        tables.push(std::fs::read_to_string(out.join("allan_z.csv")).unwrap());
    }
    let numbers = |t: &str| -> Vec<f64> {
        t.lines()
            .filter(|l| !l.starts_with('#'))
            .skip(1)
            .flat_map(|l| {
                l.split(',')
                    .map(|x| x.parse::<f64>().unwrap())
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    let (a, b) = (numbers(&tables[0]), numbers(&tables[1]));
    assert!(a.len() > 20, "{}", tables[0]);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        // NaN where a column has no value at the longest τ, in both.
        assert!(
            (x.is_nan() && y.is_nan()) || (x - y).abs() <= 1e-9 * x.abs().max(y.abs()),
            "{x} vs {y}"
        );
    }
}
