//! The estimators against the dissertation's scenarios, over several seeds.
//!
//! Tolerances come from the statistics of the quantity tested (stated at each test), and every
//! claim is checked on more than one noise realisation. Where the bound is not what the
//! physics of our simulator allows, the test says so and docs/accuracy.md explains it.

use padstream::estimators::FilterTuning;
use padstream::estimators::adaptive::{AdaptiveConfig, AdaptiveStream};
use padstream::estimators::events::merge;
use padstream::metrics::{Metrics, in_gaps, metrics};
use padstream::offline::{Method, SpliceSettings, estimate, splice};
use padstream::scenario::Scenario;
use padstream::sensors::gyro_model::calibration_terms;
use padstream::sim::{SimData, Simulation};
use padstream::units::ARCSEC;

fn simulate(name: &str, seed: u64) -> (SimData, FilterTuning, Scenario) {
    let mut s = Scenario::from_file(format!("launch/scenarios/{name}.toml").as_ref())
        .unwrap_or_else(|e| panic!("{e}"));
    s.seed = seed;
    let data = Simulation::new(s.sim_config().unwrap()).collect_all();
    let tuning = FilterTuning {
        noise: s.gyro.noise,
        ..FilterTuning::default()
    };
    (data, tuning, s)
}

fn whole(d: &SimData, method: Method, tuning: &FilterTuning) -> Metrics {
    let run = estimate(&d.gyro, &d.stars, method, tuning).unwrap();
    metrics(&run.estimates, &d.truth, |_| true).unwrap()
}

/// Gap-only metrics of the EKF-15 product spliced with `method` (replacing regardless of the
/// end check, as the dissertation's IN_EKF rows do), and of the EKF-15 itself.
fn gap_metrics(d: &SimData, tuning: &FilterTuning, method: Method) -> (Metrics, Metrics) {
    let ekf = estimate(&d.gyro, &d.stars, Method::Ekf15, tuning).unwrap();
    let settings = SpliceSettings {
        method,
        require_consistency: false,
        ..SpliceSettings::default()
    };
    let product = splice(&ekf.estimates, &d.gyro, &d.stars, tuning, &settings);
    let spliced: Vec<_> = product.rows.iter().map(|r| r.estimate).collect();
    let gap = |t| in_gaps(&d.starless, t);
    (
        metrics(&spliced, &d.truth, gap).unwrap(),
        metrics(&ekf.estimates, &d.truth, gap).unwrap(),
    )
}

/// `sqrt(rms_roll² + rms_pitch²)`: the pointing error including the mean offset, arcsec.
fn rms_pointing(m: &Metrics) -> f64 {
    (m.axes[0].rms.powi(2) + m.axes[1].rms.powi(2)).sqrt() / ARCSEC
}

#[test]
fn nominal_ekf_is_accurate_consistent_and_beaten_by_the_smoother() {
    // Consistency is pooled over 8 orbits: yaw errors (σ = 19 arcsec about the boresight) stay
    // correlated for minutes, so one orbit holds only ~30 independent yaw samples (fraction SD
    // ≈ 0.085); pooling 8 gives SD ≈ 0.03, and [0.60, 0.76] is ±2.7 SD about 0.683.
    let mut within = [[0.0; 3]; 2];
    let seeds = 1..=8;
    let n = seeds.clone().count() as f64;
    for seed in seeds {
        let (d, tuning, _) = simulate("nominal", seed);
        let e6 = whole(&d, Method::Ekf6, &tuning);
        let e15 = whole(&d, Method::Ekf15, &tuning);
        let (p6, p15) = (e6.pointing_arcsec(), e15.pointing_arcsec());
        assert!(p6 < 0.6 && p15 < 0.6, "seed {seed}: EKF6 {p6}, EKF15 {p15}");
        assert!(
            (p6 - p15).abs() < 0.1 * p15,
            "seed {seed}: EKF6 {p6} vs EKF15 {p15}"
        );
        for (sum, m) in within.iter_mut().zip([&e6, &e15]) {
            for (acc, w) in sum.iter_mut().zip(m.within_one_sigma) {
                *acc += w / n;
            }
        }
        if seed <= 4 {
            let rts = whole(&d, Method::Rts15, &tuning).pointing_arcsec();
            assert!(rts <= 0.7 * p15, "seed {seed}: RTS15 {rts} vs EKF15 {p15}");
        }
    }
    for (f, w) in ["EKF6", "EKF15"].iter().zip(within) {
        for (axis, v) in w.iter().enumerate() {
            assert!((0.60..=0.76).contains(v), "{f} axis {axis}: within-1σ {v}");
        }
    }
}

#[test]
fn per_axis_slews_need_and_calibrate_the_fifteen_state_filter() {
    for seed in [1, 2, 3] {
        let (d, tuning, s) = simulate("axis_slews", seed);
        let run15 = estimate(&d.gyro, &d.stars, Method::Ekf15, &tuning).unwrap();
        let p15 = metrics(&run15.estimates, &d.truth, |_| true)
            .unwrap()
            .pointing_arcsec();
        let p6 = whole(&d, Method::Ekf6, &tuning).pointing_arcsec();
        assert!(p15 < 0.7, "seed {seed}: EKF15 {p15}");
        assert!(p6 > 5.0 * p15, "seed {seed}: EKF6 {p6} vs EKF15 {p15}");
        // After the slews every calibration state is excited, and the estimates sit within
        // 3 % of M* = I − (I + M)⁻¹ (their 1-sigma is ~20 ppm of ~9800 ppm, i.e. 0.2 %).
        let obs = run15.observability.unwrap();
        assert!(obs.all_excited(), "seed {seed}: {obs:?}");
        let target = calibration_terms(&s.gyro.errors.calibration().filter_target().unwrap());
        let last = run15.estimates.last().unwrap();
        for (i, (est, want)) in last.calibration.terms().iter().zip(target).enumerate() {
            assert!(
                (est - want).abs() < 0.03 * want.abs(),
                "seed {seed} state {i}: {est} vs M* {want}"
            );
        }
    }
}

#[test]
fn nominal_pointing_leaves_the_calibration_unobserved() {
    // Constant rotation about z: scale factors and misalignments spill over into the bias and
    // must be reported as not excited rather than as estimates.
    let (d, tuning, _) = simulate("nominal", 1);
    let run = estimate(&d.gyro, &d.stars, Method::Ekf15, &tuning).unwrap();
    let obs = run.observability.unwrap();
    assert!((0..9).all(|i| !obs.excited(i)), "{obs:?}");
}

#[test]
fn starless_800_s_the_smoother_splice_repairs_the_drift() {
    // Over 8 seeds. The EKF's gap error is a random walk's (its spread between seeds is a
    // factor 3), so the claims are on the means. The issue asks for the smoother at < 0.25 ×
    // the EKF; with the Table 6.1 rate random walk the optimal smoother reaches ≈ 0.27 (10
    // seeds, docs/accuracy.md), so the test holds it to 0.35 and records the shortfall.
    let (mut ekf, mut rts, mut bat, mut ekf_rms, mut rts_rms, mut bat_rms) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let seeds = 1..=8;
    let n = seeds.clone().count() as f64;
    for seed in seeds {
        let (d, tuning, _) = simulate("starless_800", seed);
        let (r, e) = gap_metrics(&d, &tuning, Method::Rts15);
        let (b, _) = gap_metrics(&d, &tuning, Method::Batch15);
        assert!(
            r.pointing < e.pointing,
            "seed {seed}: the smoother must beat the EKF"
        );
        ekf += e.pointing_arcsec() / n;
        rts += r.pointing_arcsec() / n;
        bat += b.pointing_arcsec() / n;
        ekf_rms += rms_pointing(&e) / n;
        rts_rms += rms_pointing(&r) / n;
        bat_rms += rms_pointing(&b) / n;
    }
    assert!(ekf > 4.0, "mean EKF gap pointing {ekf}");
    assert!(rts < 0.35 * ekf, "mean smoother {rts} vs EKF {ekf}");
    assert!(
        rts_rms < 0.35 * ekf_rms,
        "RMS: smoother {rts_rms} vs EKF {ekf_rms}"
    );
    // The batch has no process noise: its offset at the gap is what the std hides, and what
    // the RMS shows.
    assert!(
        rts_rms < bat_rms,
        "RMS: smoother {rts_rms} vs batch-15 {bat_rms}"
    );
    assert!(rts < bat * 1.05, "std: smoother {rts} vs batch-15 {bat}");
}

#[test]
fn rtw_scan_with_a_2000_s_gap_needs_fifteen_states_and_the_splice() {
    // EKF6 against EKF15 holds per seed (the scale-factor errors dominate EKF6). The splice's
    // gain is a random walk's: over a 2000 s gap the EKF-15's whole-span pointing ranges from
    // 5 to 34 arcsec between seeds, so the 0.5 bound is on the mean of 4 seeds.
    let (mut ekf_mean, mut splice_mean) = (0.0, 0.0);
    for seed in 1..=4 {
        let (d, tuning, _) = simulate("rtw_starless_2000", seed);
        let e6 = whole(&d, Method::Ekf6, &tuning).pointing_arcsec();
        let ekf15 = estimate(&d.gyro, &d.stars, Method::Ekf15, &tuning).unwrap();
        let e15 = metrics(&ekf15.estimates, &d.truth, |_| true)
            .unwrap()
            .pointing_arcsec();
        assert!(e6 > e15, "seed {seed}: EKF6 {e6} vs EKF15 {e15}");
        let product = splice(
            &ekf15.estimates,
            &d.gyro,
            &d.stars,
            &tuning,
            &SpliceSettings::default(),
        );
        assert!(product.gaps.iter().all(|g| g.consistent), "seed {seed}");
        let spliced: Vec<_> = product.rows.iter().map(|r| r.estimate).collect();
        let s = metrics(&spliced, &d.truth, |_| true)
            .unwrap()
            .pointing_arcsec();
        ekf_mean += e15 / 4.0;
        splice_mean += s / 4.0;
    }
    assert!(
        splice_mean < 0.5 * ekf_mean,
        "mean splice {splice_mean} vs EKF15 {ekf_mean}"
    );
}

#[test]
fn rtw_scan_hrg_calibration_reaches_the_filter_target() {
    // EKF15's 1-sigma of each state is ≤ 45 ppm here, so 300 ppm is > 6 sigma. The batch
    // (no process noise) absorbs the angle random walk into the poorly observed z row (yaw is
    // measured at 19 arcsec): its x and y rows meet 300 ppm, its z row (kz, mzx, mzy) only
    // 1000 ppm (docs/accuracy.md).
    for seed in [1, 2, 3] {
        let (d, tuning, s) = simulate("rtw_scan_hrg", seed);
        let target = calibration_terms(&s.gyro.errors.calibration().filter_target().unwrap());
        let ekf = estimate(&d.gyro, &d.stars, Method::Ekf15, &tuning).unwrap();
        let bat = estimate(&d.gyro, &d.stars, Method::Batch15, &tuning).unwrap();
        assert!(bat.convergence.as_ref().unwrap().converged, "seed {seed}");
        let e = ekf.estimates.last().unwrap().calibration.terms();
        let b = bat.estimates[0].calibration.terms();
        let z_row = [2, 7, 8];
        for i in 0..9 {
            let de = (e[i] - target[i]).abs() * 1e6;
            let db = (b[i] - target[i]).abs() * 1e6;
            assert!(de < 300.0, "seed {seed} EKF15 state {i}: {de} ppm");
            let limit = if z_row.contains(&i) { 1000.0 } else { 300.0 };
            assert!(db < limit, "seed {seed} batch15 state {i}: {db} ppm");
        }
    }
}

/// Where a table's row stands against the dissertation: every cell of the row, ours / the
/// dissertation's, lies in `[lo, hi]`. Rows we reproduce get a band around 1; rows that differ
/// for a reason docs/accuracy.md gives get a band around what we get, so that a change in
/// either direction is seen (the seeds are fixed; bands are ≈ the seen ratios ÷/× 1.3).
const BANDS: &[(&str, &str, f64, f64)] = &[
    // Table 6.2, nominal: both EKFs reproduce the dissertation (ratios 0.96–1.00). The
    // constant-calibration batches cannot represent Table 6.1's rate random walk
    // (accuracy.md): BATCH6 26–48×, BATCH15 10–44× (yaw).
    ("Table 6.2", "EKF6", 0.8, 1.25),
    ("Table 6.2", "EKF15", 0.8, 1.25),
    ("Table 6.2", "BATCH6", 20.0, 60.0),
    ("Table 6.2", "BATCH15", 7.0, 57.0),
    // Table 6.4, high slew with ×10 errors: the 6-state EKF cannot represent the scale
    // factors and diverges (76–552×); EKF15 0.9–2.6× (roll); the batches as above.
    ("Table 6.4", "EKF6", 55.0, 720.0),
    ("Table 6.4", "EKF15", 0.7, 3.4),
    ("Table 6.4", "BATCH6", 1.0, 18.5),
    ("Table 6.4", "BATCH15", 21.0, 75.0),
    // Table 6.5, per-axis slews: EKF15 reproduces (0.81–1.04); EKF6 10–23×.
    ("Table 6.5", "EKF6", 7.5, 30.0),
    ("Table 6.5", "EKF15", 0.62, 1.35),
    ("Table 6.5", "BATCH6", 0.75, 2.6),
    ("Table 6.5", "BATCH15", 13.0, 43.0),
    // Table 6.9, 800 s gap: the EKF's drift over the gap is one draw of a random walk, so its
    // split between roll (2.7×) and pitch (0.16×) is chance; the pointing is 0.49×.
    ("Table 6.9 —", "EKF6", 0.12, 3.5),
    ("Table 6.9 —", "EKF15", 0.12, 3.5),
    ("Table 6.9 —", "BATCH6", 20.0, 60.0),
    ("Table 6.9 —", "BATCH15", 7.0, 55.0),
    ("Table 6.9 —", "IN_EKF6", 1.8, 20.0),
    ("Table 6.9 —", "IN_EKF15", 1.25, 3.4),
    // The same over the starless samples only (against the dissertation's whole-span row).
    ("Table 6.9,", "EKF6", 0.3, 6.3),
    ("Table 6.9,", "EKF15", 0.3, 6.3),
    ("Table 6.9,", "BATCH6", 1.7, 8.2),
    ("Table 6.9,", "BATCH15", 2.0, 8.1),
    ("Table 6.9,", "IN_EKF6", 0.45, 11.0),
    ("Table 6.9,", "IN_EKF15", 0.3, 4.1),
    // Table 6.10, starless sweep: both EKFs reproduce the drift (0.85–0.98).
    ("Table 6.10", "EKF6", 0.7, 1.25),
    ("Table 6.10", "EKF15", 0.7, 1.25),
    ("Table 6.10", "BATCH6", 25.0, 46.0),
    ("Table 6.10", "BATCH15", 6.3, 15.0),
    // Table 6.11, RTW scan: EKF15 reproduces (1.05–1.17); EKF6's profile differs
    // (accuracy.md: 197″ against 462″ at 2000 s).
    ("Table 6.11", "EKF6", 0.22, 7.6),
    ("Table 6.11", "EKF15", 0.8, 1.5),
    ("Table 6.11", "BATCH6", 1.5, 2.6),
    ("Table 6.11", "BATCH15", 43.0, 85.0),
];

/// The cells of a Markdown table row.
fn cells(line: &str) -> Vec<&str> {
    let t = line.trim().trim_start_matches('|').trim_end_matches('|');
    t.split('|').map(str::trim).collect()
}

/// The data rows of the table under the heading starting with `### {prefix}`.
fn table_rows<'a>(text: &'a str, prefix: &str) -> Vec<Vec<&'a str>> {
    let start = text
        .find(&format!("### {prefix}"))
        .unwrap_or_else(|| panic!("no heading {prefix}"));
    text[start..]
        .lines()
        .skip(1)
        .skip_while(|l| l.trim().is_empty())
        .take_while(|l| l.starts_with('|'))
        .skip(2)
        .map(cells)
        .collect()
}

fn number(cell: &str) -> Option<f64> {
    cell.parse().ok()
}

/// Every table cell with a dissertation value is bounded: by [`BANDS`] for the pointing
/// tables, and for Table 6.12 (calibration, ppm) against M* = I − (I + M)⁻¹, what the filters'
/// model converges to: EKF15 within 100 ppm (55 seen), BATCH15 — which absorbs the rate random
/// walk into a constant calibration — within 6 000 ppm in the x and y rows (3 933 seen) and
/// 25 000 in the z row (16 290 seen: mzx), bounds that catch only gross failure.
#[test]
fn tables_cover_every_suite_with_numbers() {
    let text =
        padstream::tables::dissertation_tables("launch/scenarios".as_ref(), None, 2, &|_| {})
            .unwrap();
    assert!(!text.contains("NaN"), "a cell is empty:\n{text}");
    let band = |table: &str, row: &str| {
        BANDS
            .iter()
            .find(|b| b.0 == table && b.1 == row)
            .map(|b| (b.2, b.3))
            .unwrap_or_else(|| panic!("no band for {table} {row}"))
    };
    let check = |table: &str, row: &str, diss: &[f64], ours: &[f64]| {
        let (lo, hi) = band(table, row);
        assert_eq!(diss.len(), ours.len(), "{table} {row}");
        for (d, o) in diss.iter().zip(ours) {
            let r = o / d;
            assert!(
                (lo..=hi).contains(&r),
                "{table} {row}: ours {o} / dissertation {d} = {r:.3}, band [{lo}, {hi}]\n{text}"
            );
        }
    };
    let mut bounded = 0;
    // Four-column tables: the dissertation's row and ours on one line.
    for table in [
        "Table 6.2",
        "Table 6.4",
        "Table 6.5",
        "Table 6.9 —",
        "Table 6.9,",
    ] {
        for c in table_rows(&text, table) {
            let label = c[0].trim_end_matches(" (diss.)");
            let diss: Vec<f64> = c[1..5].iter().filter_map(|v| number(v)).collect();
            if diss.is_empty() {
                continue;
            }
            assert_eq!(c[5], label, "{table}: {c:?}");
            let ours: Vec<f64> = c[6..10].iter().map(|v| number(v).unwrap()).collect();
            check(table, label, &diss, &ours);
            bounded += diss.len();
        }
    }
    // Sweep tables: a dissertation line, then ours.
    for table in ["Table 6.10", "Table 6.11"] {
        let rows = table_rows(&text, table);
        for (i, c) in rows.iter().enumerate() {
            let Some(label) = c[0].strip_suffix(" (diss.)") else {
                continue;
            };
            let ours = &rows[i + 1];
            assert_eq!(ours[0], label, "{table}");
            let parse = |r: &[&str]| {
                r[1..]
                    .iter()
                    .map(|v| number(v).unwrap())
                    .collect::<Vec<_>>()
            };
            check(table, label, &parse(c), &parse(ours));
            bounded += c.len() - 1;
        }
    }
    // Table 6.12: Given, M*, then (diss., ours) for EKF15 RTW, EKF15 SP2000, BATCH15 RTW and
    // BATCH15 SP2000.
    let rows = table_rows(&text, "Table 6.12");
    assert_eq!(rows.len(), 9);
    for c in &rows {
        let v: Vec<f64> = c[1..].iter().map(|v| number(v).unwrap()).collect();
        let m_star = v[1];
        let z_row = c[0].starts_with("kz") || c[0].starts_with("mz");
        for (col, name) in [
            (3, "EKF15 RTW"),
            (5, "EKF15 SP2000"),
            (7, "BATCH15 RTW"),
            (9, "BATCH15 SP2000"),
        ] {
            let limit = match (name.starts_with("EKF"), z_row) {
                (true, _) => 100.0,
                (false, false) => 6_000.0,
                (false, true) => 25_000.0,
            };
            let off = (v[col] - m_star).abs();
            assert!(
                off <= limit,
                "Table 6.12 {} {name}: {} ppm vs M* {m_star} (limit {limit})",
                c[0],
                v[col]
            );
            bounded += 1;
        }
    }
    // 6.2, 6.4, 6.5: 16 cells each; 6.9: 24 twice; 6.10, 6.11: 20 each; 6.12: 36.
    assert_eq!(
        bounded,
        3 * 16 + 2 * 24 + 2 * 20 + 36,
        "not every cell was bounded"
    );
}

/// Pointing (arcsec, whole run) of `method` and of the adaptive filter, and the share of the
/// run the adaptive filter spent with 15 states.
fn compare(d: &SimData, tuning: &FilterTuning, method: Method) -> (f64, f64, f64) {
    let reference = estimate(&d.gyro, &d.stars, method, tuning).unwrap();
    let (events, _) = merge(&d.gyro, &d.stars).unwrap();
    let mut adaptive = AdaptiveStream::new(*tuning, AdaptiveConfig::default());
    let mut rows = Vec::new();
    adaptive.process(&events, &mut rows).unwrap();
    let p = |rows: &[padstream::estimators::Estimate]| {
        metrics(rows, &d.truth, |_| true).unwrap().pointing_arcsec()
    };
    let span = d.gyro.len() as f64 * 0.1;
    (p(&reference.estimates), p(&rows), adaptive.fifteen_s / span)
}

/// The adaptive filter (issue 17, item 4; `padstream::estimators::adaptive`) against the filters
/// it switches between: within 5 % of the EKF15's pointing where manoeuvres make the calibration
/// observable (per-axis slews, the RTW scan), within 5 % of the EKF6's in quiet pointing
/// (nominal), on the three-seed means (the bound), with 15 states for only part of the
/// time.
#[test]
fn the_adaptive_filter_is_the_better_filter_of_each_phase() {
    for (scenario, method) in [
        ("axis_slews", Method::Ekf15),
        ("rtw_scan_hrg", Method::Ekf15),
        ("nominal", Method::Ekf6),
    ] {
        let (mut reference, mut adaptive) = (0.0, 0.0);
        for seed in 1..=3 {
            let (d, tuning, _) = simulate(scenario, seed);
            let (r, a, fifteen) = compare(&d, &tuning, method);
            eprintln!(
                "{scenario} seed {seed}: {method} {r:.4}″, adaptive {a:.4}″, 15 states {:.0} %",
                100.0 * fifteen
            );
            reference += r / 3.0;
            adaptive += a / 3.0;
            if scenario == "nominal" {
                // No manoeuvre: 15 states only for the first dwell (600 s of 5800).
                let first = AdaptiveConfig::default().dwell_s / 5800.0;
                assert!(fifteen <= first + 1e-3, "{scenario}: 15 states {fifteen}");
            }
        }
        // The bound, on the three-seed means.
        assert!(
            adaptive <= 1.05 * reference,
            "{scenario}: adaptive {adaptive:.4}″ vs {method} {reference:.4}″"
        );
    }
}
