//! The dissertation's simulated-data tables (6.2, 6.4, 6.5, 6.9–6.12), recomputed.
//!
//! Each table simulates its scenario suite from `launch/scenarios/`, runs the four estimators
//! of the dissertation plus our smoother splice, and prints the dissertation's numbers beside
//! ours, in Markdown. `padstream tables` prints them; docs/accuracy.md discusses them.

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::estimators::{Estimate, EstimateError, FilterTuning};
use crate::metrics::{Metrics, in_gaps, metrics};
use crate::offline::{Method, SpliceSettings, estimate, splice};
use crate::scenario::{Scenario, ScenarioError};
use crate::sensors::gyro_model::calibration_terms;
use crate::sim::{SimData, Simulation};

/// Why the tables could not be made.
#[derive(Debug, thiserror::Error)]
pub enum TablesError {
    /// A scenario file is missing or invalid.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// An estimator failed.
    #[error("{scenario}: {source}")]
    Estimate {
        /// The scenario.
        scenario: String,
        /// The failure.
        source: EstimateError,
    },
    /// The pipeline's product could not be computed.
    #[error("{scenario}: pipeline: {reason}")]
    Pipeline {
        /// The scenario.
        scenario: String,
        /// The failure.
        reason: String,
    },
}

/// Table 6.2 (nominal), dissertation values: roll, pitch, yaw, pointing (arcsec).
const T6_2: [(&str, [f64; 4]); 4] = [
    ("EKF6", [0.328, 0.327, 2.175, 0.463]),
    ("EKF15", [0.328, 0.324, 2.068, 0.462]),
    ("BATCH6", [1.730, 1.309, 0.844, 2.172]),
    ("BATCH15", [0.390, 0.415, 0.223, 0.574]),
];
/// Table 6.4 (sinusoidal high slew).
const T6_4: [(&str, [f64; 4]); 4] = [
    ("EKF6", [0.607, 0.707, 16.039, 0.932]),
    ("EKF15", [0.337, 0.335, 2.781, 0.475]),
    ("BATCH6", [352.318, 190.950, 1692.536, 403.110]),
    ("BATCH15", [1.090, 1.082, 2.124, 1.536]),
];
/// Table 6.5 (per-axis slews).
const T6_5: [(&str, [f64; 4]); 4] = [
    ("EKF6", [0.607, 0.610, 11.243, 0.861]),
    ("EKF15", [0.343, 0.340, 3.548, 0.483]),
    ("BATCH6", [1791.648, 1138.886, 4957.585, 2414.636]),
    ("BATCH15", [0.427, 0.420, 1.590, 0.609]),
];
/// Table 6.9 (800 s starless interval), including the dissertation's spliced IN_EKF rows.
const T6_9: [(&str, [f64; 4]); 6] = [
    ("EKF6", [1.297, 6.815, 4.726, 7.328]),
    ("EKF15", [1.296, 6.817, 4.679, 7.331]),
    ("BATCH6", [1.751, 1.348, 0.832, 2.247]),
    ("BATCH15", [0.390, 0.430, 0.239, 0.584]),
    ("IN_EKF6", [0.738, 0.796, 2.135, 1.142]),
    ("IN_EKF15", [0.343, 0.364, 1.987, 0.504]),
];
/// Table 6.10 (starless sweep, pointing for 0/500/1000/1500/2000 s).
const T6_10: [(&str, [f64; 5]); 4] = [
    ("EKF6", [0.500, 4.552, 12.650, 22.292, 32.130]),
    ("EKF15", [0.473, 4.551, 12.653, 22.300, 32.146]),
    ("BATCH6", [2.213, 2.224, 2.265, 2.452, 2.658]),
    ("BATCH15", [0.512, 0.521, 0.560, 0.748, 0.819]),
];
/// Table 6.11 (RTW scan with starless sweep).
const T6_11: [(&str, [f64; 5]); 4] = [
    ("EKF6", [0.500, 88.888, 203.489, 329.132, 462.082]),
    ("EKF15", [0.462, 3.585, 9.704, 18.112, 28.077]),
    ("BATCH6", [69.475, 69.503, 69.557, 69.894, 69.859]),
    ("BATCH15", [1.116, 1.123, 1.170, 1.211, 1.222]),
];
/// Table 6.12 (ppm): given, EKF15 RTW, EKF15 SP2000, BATCH15 RTW, BATCH15 SP2000.
const T6_12: [(&str, [f64; 5]); 9] = [
    ("kx", [2000.0, 1802.0, 1291.0, 2005.0, 2015.0]),
    ("ky", [2000.0, 2257.0, 789.0, 2010.0, 2000.0]),
    ("kz", [2000.0, 1307.0, 1312.0, 1867.0, 1905.0]),
    ("mxy", [2000.0, 2204.0, 2594.0, 1992.0, 1973.0]),
    ("mxz", [-2000.0, -558.0, -579.0, -2023.0, -2067.0]),
    ("myx", [2000.0, 1730.0, 3827.0, 1972.0, 1978.0]),
    ("myz", [-2000.0, -227.0, 86.0, -1915.0, -1923.0]),
    ("mzx", [2000.0, 1862.0, 1751.0, 2021.0, 2077.0]),
    ("mzy", [-2000.0, -1851.0, -1897.0, -1976.0, -1974.0]),
];

const SWEEP: [&str; 5] = ["0000", "0500", "1000", "1500", "2000"];

/// Everything computed for one scenario.
struct Outcome {
    name: String,
    seed: u64,
    /// Whole-span metrics of EKF6, EKF15, BATCH6, BATCH15 and the full-span RTS15.
    plain: [Metrics; 5],
    /// Gap-only metrics of the same (when the scenario has gaps).
    plain_gap: Option<[Metrics; 5]>,
    /// Whole-span and gap-only metrics of the splices IN_EKF6 (batch6), IN_EKF15 (batch15) and
    /// IN_RTS15 (EKF15 + RTS15).
    spliced: [(Metrics, Option<Metrics>); 3],
    /// Whole-span and gap-only metrics of the pipeline's product (what `padstream launch`
    /// writes: EKF15, the RTS15 splice where consistent, bounded batch buffer).
    streamed: (Metrics, Option<Metrics>),
    /// Final EKF15 calibration and BATCH15 calibration, `[k(3), m(6)]`.
    calibration: [[f64; 9]; 2],
    /// The filter target M* of the scenario.
    target: [f64; 9],
}

fn run_scenario(dir: &Path, name: &str, seed: Option<u64>) -> Result<Outcome, TablesError> {
    let mut s = Scenario::from_file(&dir.join(format!("{name}.toml")))?;
    if let Some(seed) = seed {
        s.seed = seed;
    }
    let d: SimData = Simulation::new(s.sim_config()?).collect_all();
    let tuning = FilterTuning {
        noise: s.gyro.noise,
        ..FilterTuning::default()
    };
    let fail = |source| TablesError::Estimate {
        scenario: name.to_string(),
        source,
    };
    let gap = |t| in_gaps(&d.starless, t);
    let has_gaps = !d.starless.is_empty();
    let mut runs = Vec::new();
    for m in [
        Method::Ekf6,
        Method::Ekf15,
        Method::Batch6,
        Method::Batch15,
        Method::Rts15,
    ] {
        runs.push(estimate(&d.gyro, &d.stars, m, &tuning).map_err(fail)?);
    }
    let whole = |e: &[Estimate]| metrics(e, &d.truth, |_| true).unwrap_or_default();
    let gap_only = |e: &[Estimate]| metrics(e, &d.truth, gap).unwrap_or_default();
    let plain = [0, 1, 2, 3, 4].map(|i| whole(&runs[i].estimates));
    let plain_gap = has_gaps.then(|| [0, 1, 2, 3, 4].map(|i| gap_only(&runs[i].estimates)));
    let mut spliced = Vec::new();
    for (base, method) in [
        (0, Method::Batch6),
        (1, Method::Batch15),
        (1, Method::Rts15),
    ] {
        let settings = SpliceSettings {
            method,
            require_consistency: false,
            ..SpliceSettings::default()
        };
        let p = splice(&runs[base].estimates, &d.gyro, &d.stars, &tuning, &settings);
        let e: Vec<Estimate> = p.rows.iter().map(|r| r.estimate).collect();
        spliced.push((whole(&e), has_gaps.then(|| gap_only(&e))));
    }
    let product = crate::nodes::one_process::product_rows(
        &d,
        15,
        &crate::launch::SpliceConfig::default(),
        tuning,
        &crate::launch::ProductConfig::default(),
    )
    .map_err(|e| TablesError::Pipeline {
        scenario: name.to_string(),
        reason: e.to_string(),
    })?;
    let e: Vec<Estimate> = product.rows.iter().map(|r| r.estimate).collect();
    let streamed = (whole(&e), has_gaps.then(|| gap_only(&e)));
    let target = s
        .gyro
        .errors
        .calibration()
        .filter_target()
        .map(|m| calibration_terms(&m))
        .unwrap_or([f64::NAN; 9]);
    let last = |i: usize| {
        runs[i]
            .estimates
            .last()
            .map(|e| e.calibration.terms())
            .unwrap_or([f64::NAN; 9])
    };
    Ok(Outcome {
        name: name.to_string(),
        seed: s.seed,
        plain,
        plain_gap,
        spliced: [spliced[0], spliced[1], spliced[2]],
        streamed,
        calibration: [last(1), last(3)],
        target,
    })
}

/// Runs `jobs` on up to `threads` threads, keeping their order.
fn parallel<T: Send>(
    jobs: &[String],
    threads: usize,
    f: impl Fn(&str) -> T + Sync,
    progress: &(dyn Fn(&str) + Sync),
) -> Vec<T> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<T>>> = Mutex::new((0..jobs.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(job) = jobs.get(i) else { break };
                    progress(job);
                    let r = f(job);
                    if let Ok(mut v) = results.lock() {
                        v[i] = Some(r);
                    }
                }
            });
        }
    });
    results
        .into_inner()
        .unwrap_or_default()
        .into_iter()
        .flatten()
        .collect()
}

fn cells(v: &[f64]) -> String {
    v.iter().map(|x| format!(" {x:.3} |")).collect()
}

fn ours(m: &Metrics) -> [f64; 4] {
    let s = m.std_arcsec();
    [s[0], s[1], s[2], m.pointing_arcsec()]
}

fn four_column_table(
    out: &mut String,
    title: &str,
    reference: &[(&str, [f64; 4])],
    rows: &[(&str, [f64; 4])],
) {
    let _ = writeln!(out, "\n{title}\n");
    let _ = writeln!(
        out,
        "| | Roll | Pitch | Yaw | Pointing | | Roll | Pitch | Yaw | Pointing |"
    );
    let _ = writeln!(out, "|---|---:|---:|---:|---:|---|---:|---:|---:|---:|");
    for (label, v) in rows {
        let diss = reference
            .iter()
            .find(|(l, _)| l == label)
            .map(|(_, d)| cells(d))
            .unwrap_or_else(|| " – | – | – | – |".to_string());
        let _ = writeln!(out, "| {label} (diss.) |{diss} {label} |{}", cells(v));
    }
}

/// The tables as Markdown. `dir` is the scenario directory (`launch/scenarios`); `seed`
/// replaces every scenario's seed; `progress` is told each scenario as it starts.
pub fn dissertation_tables(
    dir: &Path,
    seed: Option<u64>,
    threads: usize,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<String, TablesError> {
    let mut names: Vec<String> = ["nominal", "high_slew", "axis_slews", "starless_800"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    names.extend(SWEEP.iter().map(|l| format!("starless_sweep_{l}")));
    names.extend(SWEEP.iter().map(|l| format!("rtw_starless_{l}")));
    let outcomes: Vec<Outcome> =
        parallel(&names, threads, |n| run_scenario(dir, n, seed), progress)
            .into_iter()
            .collect::<Result<_, _>>()?;
    let find = |n: &str| outcomes.iter().find(|o| o.name == n);
    let mut out = String::new();
    let _ = writeln!(
        out,
        "All values in arcseconds (Table 6.12: ppm). Each row pairs the dissertation's value \
         (diss.) with padstream's on the same set-up. IN_EKF6/IN_EKF15: EKF with the batch \
         6/15 splice inside the starless intervals (the dissertation's rows); RTS15: our smoother over the \
         whole span; IN_RTS15: EKF15 with the RTS15 smoother splice. Splices replace regardless of the |R| ≤ 3 check here. \
         STREAMED: the definitive product of the bus pipeline (`padstream launch`: EKF15 smoothed by its windowed RTS15, lag and step 1500 s, the gap detector, the batch node's RTS15 splice where it passes the check, bounded buffers; equal byte for byte to `padstream run --offline`)."
    );
    let labels = ["EKF6", "EKF15", "BATCH6", "BATCH15", "RTS15"];
    for (name, title, reference) in [
        ("nominal", "Table 6.2 — nominal pointing", &T6_2),
        (
            "high_slew",
            "Table 6.4 — sinusoidal high slew, ×10 errors",
            &T6_4,
        ),
        (
            "axis_slews",
            "Table 6.5 — per-axis slews, ×10 errors",
            &T6_5,
        ),
    ] {
        if let Some(o) = find(name) {
            let rows: Vec<(&str, [f64; 4])> = labels
                .iter()
                .zip(&o.plain)
                .map(|(l, m)| (*l, ours(m)))
                .collect();
            four_column_table(
                &mut out,
                &format!("### {title} (`{name}.toml`, seed {})", o.seed),
                reference,
                &rows,
            );
        }
    }
    if let Some(o) = find("starless_800") {
        let mut rows: Vec<(&str, [f64; 4])> = labels
            .iter()
            .zip(&o.plain)
            .map(|(l, m)| (*l, ours(m)))
            .collect();
        for (l, (m, _)) in ["IN_EKF6", "IN_EKF15", "IN_RTS15"].iter().zip(&o.spliced) {
            rows.push((l, ours(m)));
        }
        rows.push(("STREAMED", ours(&o.streamed.0)));
        four_column_table(
            &mut out,
            &format!(
                "### Table 6.9 — 800 s starless interval, whole span (`starless_800.toml`, seed {})",
                o.seed
            ),
            &T6_9,
            &rows,
        );
        if let Some(g) = &o.plain_gap {
            let mut rows: Vec<(&str, [f64; 4])> =
                labels.iter().zip(g).map(|(l, m)| (*l, ours(m))).collect();
            for (l, (_, m)) in ["IN_EKF6", "IN_EKF15", "IN_RTS15"].iter().zip(&o.spliced) {
                rows.push((l, m.as_ref().map(ours).unwrap_or([f64::NAN; 4])));
            }
            let streamed = o.streamed.1.as_ref().map(ours).unwrap_or([f64::NAN; 4]);
            rows.push(("STREAMED", streamed));
            four_column_table(
                &mut out,
                "### Table 6.9, padstream's rows over the starless samples only",
                &T6_9,
                &rows,
            );
        }
    }
    for (prefix, title, reference) in [
        (
            "starless_sweep",
            "Table 6.10 — starless sweep, nominal pointing",
            &T6_10,
        ),
        (
            "rtw_starless",
            "Table 6.11 — starless sweep during the RTW scan, ×2 errors",
            &T6_11,
        ),
    ] {
        let row = |f: &dyn Fn(&Outcome) -> f64| -> Vec<f64> {
            SWEEP
                .iter()
                .map(|l| find(&format!("{prefix}_{l}")).map_or(f64::NAN, f))
                .collect()
        };
        let _ = writeln!(out, "\n### {title} (pointing, whole span)\n");
        let _ = writeln!(out, "| | 0 s | 500 s | 1000 s | 1500 s | 2000 s |");
        let _ = writeln!(out, "|---|---:|---:|---:|---:|---:|");
        for (i, (label, diss)) in reference.iter().enumerate() {
            let _ = writeln!(out, "| {label} (diss.) |{}", cells(diss));
            let _ = writeln!(
                out,
                "| {label} |{}",
                cells(&row(&|o: &Outcome| o.plain[i].pointing_arcsec()))
            );
        }
        let _ = writeln!(
            out,
            "| RTS15 |{}",
            cells(&row(&|o: &Outcome| o.plain[4].pointing_arcsec()))
        );
        let _ = writeln!(
            out,
            "| IN_RTS15 |{}",
            cells(&row(&|o: &Outcome| o.spliced[2].0.pointing_arcsec()))
        );
        let _ = writeln!(
            out,
            "| STREAMED |{}",
            cells(&row(&|o: &Outcome| o.streamed.0.pointing_arcsec()))
        );
    }
    if let (Some(a), Some(b)) = (find("rtw_starless_0000"), find("rtw_starless_2000")) {
        let _ = writeln!(
            out,
            "\n### Table 6.12 — RTW scan calibration, ppm (M* = I − (I + M)⁻¹ is what the \
             filters' model converges to)\n"
        );
        let _ = writeln!(
            out,
            "| | Given | M* | EKF15 RTW (diss.) | EKF15 RTW | EKF15 SP2000 (diss.) | EKF15 \
             SP2000 | BATCH15 RTW (diss.) | BATCH15 RTW | BATCH15 SP2000 (diss.) | BATCH15 \
             SP2000 |"
        );
        let _ = writeln!(
            out,
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
        );
        for (i, (label, d)) in T6_12.iter().enumerate() {
            let p = |v: f64| format!("{:.0}", v * 1e6);
            let _ = writeln!(
                out,
                "| {label} | {:.0} | {} | {:.0} | {} | {:.0} | {} | {:.0} | {} | {:.0} | {} |",
                d[0],
                p(a.target[i]),
                d[1],
                p(a.calibration[0][i]),
                d[2],
                p(b.calibration[0][i]),
                d[3],
                p(a.calibration[1][i]),
                d[4],
                p(b.calibration[1][i]),
            );
        }
    }
    let _ = writeln!(out);
    Ok(out)
}
