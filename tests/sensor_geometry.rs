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
    use padstream::formats::telemetry_dir::{STAR_FILE, read_telemetry, write_simulation};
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
