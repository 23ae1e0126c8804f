//! Sensor geometry through the pipeline (the sensor-geometry issue): star vectors solved by
//! QUEST in the star replay, Sun gaps that arise from the orbit's geometry, and skewed gyro
//! axes combined to the body frame with an axis taken out part-way.

mod common;

use std::path::{Path, PathBuf};

use common::{launched, offline, summary};
use nalgebra::Vector3;
use padstream::scenario::Scenario;
use padstream::sim::Simulation;

fn out_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A four-node launch file of `scenario` in `dir`.
fn launch_file(dir: &Path, name: &str, scenario: &Path) -> PathBuf {
    let text = std::fs::read_to_string("launch/star_vectors.toml")
        .unwrap()
        .replace("name = \"star_vectors\"", &format!("name = \"{name}\""))
        .replace(
            "scenario = \"scenarios/star_vectors.toml\"",
            &format!("scenario = {:?}", scenario.to_str().unwrap()),
        );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

fn pointing(s: &serde_json::Value) -> f64 {
    s["metrics"]["whole"]["pointing_arcsec"].as_f64().unwrap()
}

/// The star-vector scenario through the processes (QUEST in the star replay) against attitude
/// frames of the equivalent noise: a fixed per-axis sigma carrying the same information as
/// QUEST's, `σ_eq⁻² = mean(σ_k⁻²)` over the frames. Same seed, so the gyro noise is the same
/// draw for draw and only the star errors differ. The product's pointing error agrees within
/// 10 % (the bound; over one orbit of 5800 frames the two star-error draws differ by a
/// few percent), and the launched product equals the offline one byte for byte.
#[test]
fn star_vectors_match_attitude_frames_of_equivalent_noise() {
    let dir = out_dir("star_vectors");
    let scenario = Scenario::from_file(Path::new("launch/scenarios/star_vectors.toml")).unwrap();
    let data = Simulation::new(scenario.sim_config().unwrap()).collect_all();
    let counts = data
        .quest
        .expect("a star-vector scenario counts its QUEST solutions");
    assert_eq!(counts.solved, data.stars.len() as u64, "{counts:?}");
    let mut info = Vector3::zeros();
    let mut stars = 0u64;
    for f in &data.stars {
        let m = f.measurement().expect("every frame solved");
        info += m.sigma_rad.map(|s| s.powi(-2));
        stars += u64::from(m.stars);
    }
    let n = data.stars.len() as f64;
    let sigma_eq = (info / n).map(|i| i.powf(-0.5));
    // The narrow field: the boresight (body z) is known ~20× worse than the cross axes.
    assert!(sigma_eq.z > 10.0 * sigma_eq.x, "{sigma_eq:?}");
    assert!(
        stars as f64 / n > 6.0,
        "{} stars per frame",
        stars as f64 / n
    );

    let mut equivalent = scenario.clone();
    equivalent.name = "equivalent_attitude_frames".into();
    equivalent.star.tracker = None;
    equivalent.star.sigma = Some(sigma_eq.into());
    let eq_path = dir.join("equivalent.toml");
    std::fs::write(&eq_path, toml::to_string(&equivalent).unwrap()).unwrap();

    let vectors_launch = launch_file(
        &dir,
        "vectors",
        &std::fs::canonicalize("launch/scenarios/star_vectors.toml").unwrap(),
    );
    let frames_launch = launch_file(&dir, "frames", &eq_path);
    let streamed = launched(&vectors_launch, &dir.join("vectors"), "max");
    assert_eq!(
        streamed,
        offline(&vectors_launch, &dir.join("vectors_offline")),
        "streamed == offline"
    );
    launched(&frames_launch, &dir.join("frames"), "max");
    let (v, a) = (summary(&dir.join("vectors")), summary(&dir.join("frames")));
    assert_eq!(v["quest"]["solved"].as_u64(), Some(counts.solved));
    let (pv, pa) = (pointing(&v), pointing(&a));
    eprintln!("pointing: star vectors {pv:.4}″, attitude frames {pa:.4}″, σ_eq {sigma_eq:?}");
    assert!((pv / pa - 1.0).abs() < 0.10, "{pv} vs {pa}");
}

/// Replaces field `col` of data line `i` (0-based after the column line) of `text`.
fn set_field(text: &str, i: usize, col: usize, value: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let first = lines.iter().position(|l| l.starts_with("time,")).unwrap() + 1;
    let mut f: Vec<String> = lines[first + i].split(',').map(str::to_string).collect();
    f[col] = value.to_string();
    lines[first + i] = f.join(",");
    lines.join("\n") + "\n"
}

/// The star-vector file the simulator writes reads back to the simulator's own QUEST frames,
/// bit for bit, and each bad frame is rejected with its line, column and kind while the rest
/// are kept; a frame of one star is a `no_stars` frame, not a made-up attitude.
#[test]
fn star_vector_files_read_back_exactly_and_reject_bad_frames() {
    use padstream::formats::telemetry_dir::{
        STAR_FILE, export_telemetry_dir, read_telemetry, write_simulation,
    };
    use padstream::formats::telemetry_export::ExportLayout;
    use padstream::formats::validation::InputOptions;
    let dir = out_dir("star_vector_file");
    let mut scenario =
        Scenario::from_file(Path::new("launch/scenarios/star_vectors.toml")).unwrap();
    scenario.duration = 60.0;
    write_simulation(&scenario, &dir, &mut |_, _| {}).unwrap();
    let sim = Simulation::new(scenario.sim_config().unwrap()).collect_all();
    let read = read_telemetry(&dir, &InputOptions::default()).unwrap();
    assert_eq!(read.stars, sim.stars);
    assert_eq!(read.quest, sim.quest);
    // `simulate --telemetry` rewrites the gyro file, not the star vectors (already telemetry).
    let before = std::fs::read(dir.join(STAR_FILE)).unwrap();
    export_telemetry_dir(&dir, &ExportLayout::SAMPLE).unwrap();
    assert_eq!(std::fs::read(dir.join(STAR_FILE)).unwrap(), before);
    let gyro = std::fs::read_to_string(dir.join("gyro.csv")).unwrap();
    assert!(gyro.starts_with("# padstream-telemetry-gyro/1"));

    // Columns: 0 time, 1 status, 2 stars, then per star b_x b_y b_z r_x r_y r_z sigma.
    let star = |k: usize, c: usize| 3 + 7 * (k - 1) + c;
    let clean = std::fs::read_to_string(dir.join(STAR_FILE)).unwrap();
    let mut text = clean.clone();
    text = set_field(&text, 3, star(2, 0), "NaN");
    text = set_field(&text, 5, star(1, 3), "0.5");
    text = set_field(&text, 7, star(3, 6), "0");
    text = set_field(&text, 9, 2, "9");
    text = set_field(&text, 11, 1, "sun");
    // Frame 13 keeps one star: valid, but no attitude.
    text = set_field(&text, 13, 2, "1");
    for k in 2..=8 {
        for c in 0..7 {
            text = set_field(&text, 13, star(k, c), "");
        }
    }
    // Frame 15 says two stars but carries a third.
    text = set_field(&text, 15, 2, "2");
    for k in 4..=8 {
        for c in 0..7 {
            text = set_field(&text, 15, star(k, c), "");
        }
    }
    std::fs::write(dir.join(STAR_FILE), &text).unwrap();
    let bad = read_telemetry(&dir, &InputOptions::default()).unwrap();
    let report = &bad.inputs[1];
    let first_data = clean.lines().position(|l| l.starts_with("time,")).unwrap() + 2;
    let got: Vec<(usize, Option<&str>, &str)> = report
        .first
        .iter()
        .map(|b| (b.line, b.column.as_deref(), b.kind.name()))
        .collect();
    assert_eq!(
        got,
        vec![
            (first_data + 3, Some("b2_x"), "not_finite"),
            (first_data + 5, Some("r1_x"), "non_unit_vector"),
            (first_data + 7, Some("sigma_3"), "sigma"),
            (first_data + 9, Some("stars"), "unparseable"),
            (first_data + 11, Some("stars"), "status"),
            (first_data + 15, Some("b3_x"), "status"),
        ]
    );
    assert_eq!(report.accepted + report.rejected, report.records);
    assert_eq!(bad.stars.len(), sim.stars.len() - 6);
    let quest = bad.quest.unwrap();
    assert_eq!(quest.too_few_stars, 1);
    assert_eq!(quest.solved, bad.stars.len() as u64 - 1);
    let one_star = bad
        .stars
        .iter()
        .find(|f| f.time == sim.stars[13].time)
        .unwrap();
    assert_eq!(one_star.status(), padstream_messages::StarStatus::NoStars);
}

/// The low-beta day: nothing listed by hand, the Sun blinds the tracker once per orbit for the
/// time the exclusion geometry gives, `T/π · acos((cos E − sin e sin β)/(cos e cos β))` (E the
/// exclusion half-angle, e the boresight's elevation above the orbit plane, β the beta angle of
/// the low-precision Sun at the gap): within 1.5 s, the 1 s frame spacing plus the Sun's and
/// the node's motion over the pass (≈ 0.2 s). Through the six processes every one of them is
/// detected (its edges within one frame), spliced, and the product beats the EKF over each,
/// byte for byte as offline.
#[test]
fn a_low_beta_day_has_one_sun_gap_per_orbit_detected_and_spliced() {
    use padstream::sensors::ephemeris::beta_angle;
    use padstream::time::calendar::{TaiNs, TimeSystem, parse_iso};
    let path = Path::new("launch/scenarios/low_beta_day.toml");
    let scenario = Scenario::from_file(path).unwrap();
    assert!(
        scenario.starless.is_empty(),
        "the gaps must come from geometry"
    );
    let config = scenario.sim_config().unwrap();
    let gaps = &config.starless;
    let period = scenario.orbit.period;
    let orbits = scenario.duration / period;
    assert_eq!(gaps.len(), orbits.ceil() as usize, "{gaps:?}");
    let exclusion = scenario.star.exclusion.unwrap().sun;
    let boresight = scenario.star.boresight();
    // Body z is the orbit normal: the boresight's elevation above the orbit plane.
    let e = boresight.z.asin();
    let epoch = parse_iso(&scenario.epoch, TimeSystem::Tai).unwrap();
    let mut previous: Option<f64> = None;
    for g in gaps {
        assert_eq!(g.cause, padstream_messages::StarStatus::Sun, "{g:?}");
        let (start, end) = (g.start.as_secs_f64(), g.end.as_secs_f64());
        let mid = 0.5 * (start + end);
        let r = scenario.orbit.position_km(mid);
        let normal = r.cross(&scenario.orbit.position_km(mid + 1.0)).normalize();
        let beta = beta_angle(&normal, TaiNs(epoch.0 + (mid * 1e9) as i64));
        assert!(beta.abs() < 2f64.to_radians(), "β = {beta}");
        let x = (exclusion.cos() - e.sin() * beta.sin()) / (e.cos() * beta.cos());
        let expected = period / std::f64::consts::PI * x.acos();
        assert!(
            ((end - start) - expected).abs() < 1.5,
            "gap at {start} s: {} s, geometry {expected:.2} s",
            end - start
        );
        if let Some(p) = previous {
            assert!((start - p - period).abs() < 3.0, "{p} → {start}");
        }
        previous = Some(start);
    }

    let dir = out_dir("low_beta_day");
    let launch = std::fs::canonicalize("launch/low_beta_day.toml").unwrap();
    let streamed = launched(&launch, &dir.join("launched"), "max");
    assert_eq!(
        streamed,
        offline(&launch, &dir.join("offline")),
        "streamed == offline"
    );
    let s = summary(&dir.join("launched"));
    let found = s["gaps"].as_array().unwrap();
    assert_eq!(found.len(), gaps.len(), "{s}");
    let (mut ekf, mut product) = (0.0, 0.0);
    for (g, want) in found.iter().zip(gaps) {
        assert_eq!(g["cause"], "sun", "{g}");
        assert_eq!(g["method"], "rts15", "{g}");
        assert!(g["failure"].is_null(), "{g}");
        assert_eq!(g["degraded_rows"], 0, "{g}");
        // The detector dates a gap from the last valid frame before it to the first after.
        let start = g["start_s"].as_f64().unwrap();
        let end = g["end_s"].as_f64().unwrap();
        assert!((start - want.start.as_secs_f64()).abs() <= 1.0, "{g}");
        assert!((end - want.end.as_secs_f64()).abs() <= 1.0, "{g}");
        let e = g["metrics"]["ekf"]["pointing_arcsec"].as_f64().unwrap();
        let p = g["metrics"]["product"]["pointing_arcsec"].as_f64().unwrap();
        assert!(p < e, "gap at {start} s: product {p}″, EKF {e}″");
        ekf += e;
        product += p;
    }
    // Measured 0.22; the bound leaves room for another seed, not for a splice that is lost.
    assert!(product / ekf < 0.35, "{product} / {ekf}");
}

/// The ICESat-like package: four skewed gyros, gyro 4 taken out at 2900 s. Each body-frame
/// increment minus the true increment and the true (combined) bias is the combined gyro noise:
/// normalised by its predicted 1-sigma for the set in use (`noise_gain` of the least squares
/// times the per-gyro ARW, AWN and RRW over 0.1 s), its mean square is 1 on every axis before
/// and after the switch (±0.06: 29 000 samples, the AWN differencing correlates neighbours, so
/// the standard error is ≤ 0.015). The switch is reported by the simulator.
#[test]
fn four_skewed_gyros_combine_to_the_body_frame_through_a_switch() {
    use padstream::sensors::gyro_geometry::AxisSwitch;
    let scenario = Scenario::from_file(Path::new("launch/scenarios/icesat_gyros.toml")).unwrap();
    let sim = Simulation::new(scenario.sim_config().unwrap());
    let truth_model = sim.truth_model().clone();
    let data = sim.collect_all();
    let switch_ns = 2_900_000_000_000;
    assert_eq!(
        data.gyro_switches,
        vec![AxisSwitch {
            time_ns: switch_ns,
            from: 0b1111,
            to: 0b0111
        }]
    );
    let mounting = data.gyro_mounting.clone().unwrap();
    let n = scenario.gyro.noise;
    let dt = scenario.gyro.period;
    let per_gyro = (n.angle_random_walk.powi(2) * dt
        + 2.0 * n.angle_white_noise.powi(2)
        + n.rate_random_walk.powi(2) * dt.powi(3) / 3.0)
        .sqrt();
    let gain = |used: &[Option<f64>]| mounting.combine(used).unwrap().noise_gain;
    let all = gain(&[Some(0.0); 4]);
    let three = gain(&[Some(0.0), Some(0.0), Some(0.0), None]);
    // Three gyros measure some axis worse than four: the test can tell the sets apart.
    assert!((0..3).any(|j| three[j] > 1.2 * all[j]), "{all:?} {three:?}");
    let mut sums = [[0.0; 3]; 2];
    let mut counts = [0usize; 2];
    for (g, t) in data.gyro.iter().zip(&data.truth) {
        let (t0, t1) = (g.time.as_secs_f64(), g.time.as_secs_f64() + dt);
        let err = g.angle_increment_rad - truth_model.sensed_increment(t0, t1) - t.bias_rad_s * dt;
        let (phase, gains) = if g.time.ns() < switch_ns {
            (0, all)
        } else {
            (1, three)
        };
        for j in 0..3 {
            sums[phase][j] += (err[j] / (gains[j] * per_gyro)).powi(2);
        }
        counts[phase] += 1;
    }
    for (phase, (sum, count)) in sums.iter().zip(counts).enumerate() {
        for (j, total) in sum.iter().enumerate() {
            let ms = total / count as f64;
            eprintln!("phase {phase} axis {j}: mean square {ms:.4}");
            assert!((ms - 1.0).abs() < 0.06, "phase {phase} axis {j}: {ms}");
        }
    }
}

/// The package through the processes from its files: `padstream simulate` writes one column
/// per gyro with the mounting in the header; the gyro replay combines them, reports the switch
/// on stderr and in `summary.json`; the body increments equal the simulator's to round-off
/// (the axes are read back from their printed form), and a bad record names its gyro column.
#[test]
fn a_gyro_package_file_goes_through_the_pipeline_with_its_switch_reported() {
    use padstream::formats::telemetry_dir::{GYRO_FILE, read_telemetry};
    use padstream::formats::validation::InputOptions;
    let dir = out_dir("gyro_package");
    let data_dir = dir.join("data");
    let scenario = std::fs::canonicalize("launch/scenarios/icesat_gyros.toml").unwrap();
    common::ok(common::padstream(&[
        "simulate",
        "--scenario",
        scenario.to_str().unwrap(),
        "--out",
        data_dir.to_str().unwrap(),
    ]));
    let text = std::fs::read_to_string(data_dir.join(GYRO_FILE)).unwrap();
    assert!(text.contains("# gyro_axes = "), "{}", &text[..400]);
    assert!(text.contains("\ntime,g1,g2,g3,g4,status_1,status_2,status_3,status_4\n"));
    let read = read_telemetry(&data_dir, &InputOptions::default()).unwrap();
    let sim = Simulation::new(
        Scenario::from_file(&scenario)
            .unwrap()
            .sim_config()
            .unwrap(),
    )
    .collect_all();
    assert_eq!(read.gyro.len(), sim.gyro.len());
    for (a, b) in read.gyro.iter().zip(&sim.gyro) {
        assert_eq!((a.time, a.seq, a.status), (b.time, b.seq, b.status));
        // Round-off of an axis read back from 17 digits, on increments of ~2e-4 rad.
        assert!((a.angle_increment_rad - b.angle_increment_rad).amax() < 1e-17);
    }
    assert_eq!(read.gyro_switches, sim.gyro_switches);

    let launch = dir.join("package.toml");
    let launch_text = std::fs::read_to_string("launch/icesat_gyros.toml")
        .unwrap()
        .replace(
            "scenario = \"scenarios/icesat_gyros.toml\"  # relative to this file",
            &format!("data = {:?}", data_dir.to_str().unwrap()),
        );
    assert!(launch_text.contains("data = "));
    std::fs::write(&launch, launch_text).unwrap();
    let out = dir.join("run");
    let o = common::launch_output(&launch, &out, &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains("gyro axes in use changed: t = 2900.000 s: gyros 1 2 3 4 → 1 2 3"),
        "{stderr}"
    );
    let s = summary(&out);
    assert_eq!(
        s["gyro_switches"],
        serde_json::json!([{"time_ns": 2_900_000_000_000_i64, "from": 15, "to": 7}]),
        "{s}"
    );
    // Star frames every second keep the filter on the truth through the switch.
    let p = pointing(&s);
    assert!(p < 1.0, "{p}");

    // A bad status names its gyro's column; the rest is kept.
    let lines: Vec<&str> = text.lines().collect();
    let first = lines.iter().position(|l| l.starts_with("time,")).unwrap() + 1;
    let mut bad = lines.clone();
    let broken = lines[first + 10].replace(",valid,valid,valid,valid", ",valid,broken,valid,valid");
    bad[first + 10] = &broken;
    std::fs::write(data_dir.join(GYRO_FILE), bad.join("\n") + "\n").unwrap();
    let read = read_telemetry(&data_dir, &InputOptions::default()).unwrap();
    let r = &read.inputs[0];
    assert_eq!(r.rejected, 1);
    assert_eq!(r.first[0].line, first + 11);
    assert_eq!(r.first[0].column.as_deref(), Some("status_2"));
    assert_eq!(read.gyro.len(), sim.gyro.len() - 1);
}
