//! `padstream estimate` and `padstream evaluate`: telemetry in, attitude product out, and the
//! product against truth.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use padstream::estimators::FilterTuning;
use padstream::estimators::tuning::{Tuning, TuningKeys};
use padstream::formats::bounded_read::DEFAULT_MAX_RECORD_BYTES;
use padstream::formats::csv::{FileMeta, read_csv};
use padstream::formats::telemetry_dir::{read_telemetry, write_product};
use padstream::formats::validation::InputOptions;
use padstream::launch::InputArgs;
use padstream::metrics::{format_table, in_gaps, metrics};
use padstream::nodes::one_process::read_tuning_file;
use padstream::offline::{Method, ProductRow, Source, SpliceSettings, estimate, splice};

/// Arguments of `padstream estimate`.
#[derive(Debug, clap::Args)]
pub struct EstimateArgs {
    /// Telemetry directory (gyro.csv, star.csv).
    #[arg(long)]
    data: PathBuf,
    /// ekf6, ekf15, batch6, batch15, rts6 or rts15.
    #[arg(long)]
    method: Method,
    /// Splice this method over the starless intervals (with an EKF method).
    #[arg(long)]
    splice: Option<Method>,
    /// Keep every splice, even one whose ends disagree with the EKF (the dissertation's IN_EKF
    /// rows, for evaluation); the check is still logged. The pipeline's product never does.
    #[arg(long, requires = "splice")]
    force: bool,
    /// Output file (padstream-attitude/1 CSV); default DATA/attitude_<method>.csv.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Filter tuning file (TOML: `[noise]` and the other keys of `FilterTuning`, each optional,
    /// e.g. `padstream noise --emit-filter-config`); the keys it leaves out are Table 6.1's.
    #[arg(long)]
    filter_config: Option<PathBuf>,
    /// Data used before each starless interval by the splice, s.
    #[arg(long, default_value_t = SpliceSettings::default().pre_margin_s)]
    pre_margin: f64,
    /// Data used after each starless interval by the splice, s.
    #[arg(long, default_value_t = SpliceSettings::default().post_margin_s)]
    post_margin: f64,
    /// A starless interval is a span without a valid star frame longer than this, s.
    #[arg(long, default_value_t = SpliceSettings::default().gap_threshold_s)]
    gap_threshold: f64,
    #[command(flatten)]
    input: InputArgs,
}

/// The tuning of `estimate`: Table 6.1, with the keys of a tuning file over it (the format of
/// `[filter] tuning` in a launch file, e.g. `padstream noise --emit-filter-config`).
pub fn tuning(path: Option<&Path>) -> anyhow::Result<FilterTuning> {
    let file = match path {
        Some(p) => Some((p, read_tuning_file(p)?)),
        None => None,
    };
    let t =
        Tuning::table_6_1().layered(file.as_ref().map(|(p, k)| (*p, k)), &TuningKeys::default());
    tracing::info!(tuning = %t.to_json(), "filter tuning");
    Ok(t.values)
}

fn spinner(msg: &str) -> anyhow::Result<ProgressBar> {
    let bar = ProgressBar::new_spinner()
        .with_style(ProgressStyle::with_template("{spinner} {msg} {elapsed}").context("template")?);
    bar.enable_steady_tick(std::time::Duration::from_millis(120));
    bar.set_message(msg.to_string());
    Ok(bar)
}

pub fn run_estimate(args: EstimateArgs) -> anyhow::Result<()> {
    for (name, v) in [
        ("--pre-margin", args.pre_margin),
        ("--post-margin", args.post_margin),
        ("--gap-threshold", args.gap_threshold),
    ] {
        if !v.is_finite() || v < 0.0 {
            bail!("{name} must be a non-negative number of seconds, got {v}");
        }
    }
    if args.splice.is_some() && !matches!(args.method, Method::Ekf6 | Method::Ekf15) {
        bail!("--splice replaces EKF rows: use it with --method ekf6 or ekf15");
    }
    let tuning = tuning(args.filter_config.as_deref())?;
    let bar = spinner("reading telemetry")?;
    let data = read_telemetry(
        &args.data,
        &args
            .input
            .apply(InputOptions::default())
            .map_err(anyhow::Error::msg)?,
    )?;
    bar.set_message(format!("estimating ({})", args.method));
    let run = estimate(&data.gyro, &data.stars, args.method, &tuning)
        .with_context(|| format!("estimating with {}", args.method))?;
    if let Some(c) = &run.convergence {
        tracing::info!(
            iterations = c.iterations,
            rejected = c.rejected_steps,
            cost = c.final_cost,
            converged = c.converged,
            "batch"
        );
        if !c.converged {
            tracing::warn!("the batch did not converge; its rows are flagged NOT_CONVERGED");
        }
    }
    if let Some(obs) = &run.observability {
        const NAMES: [&str; 9] = ["kx", "ky", "kz", "mxy", "mxz", "myx", "myz", "mzx", "mzy"];
        let excited: Vec<&str> = (0..9)
            .filter(|&i| obs.excited(i))
            .map(|i| NAMES[i])
            .collect();
        let unobserved: Vec<&str> = (0..9)
            .filter(|&i| !obs.excited(i))
            .map(|i| NAMES[i])
            .collect();
        tracing::info!(
            ?excited,
            ?unobserved,
            "calibration observability (σ/σ0 < 0.1)"
        );
        if !unobserved.is_empty() {
            tracing::warn!(
                ?unobserved,
                "these calibration states were not excited (no rotation-axis change): their \
                 estimates are not separable from the bias"
            );
        }
    }
    let mut rows: Vec<ProductRow> = run
        .estimates
        .iter()
        .map(|e| ProductRow {
            estimate: *e,
            source: Source::Ekf,
        })
        .collect();
    if let Some(method) = args.splice {
        bar.set_message(format!("splicing ({method})"));
        let settings = SpliceSettings {
            method,
            pre_margin_s: args.pre_margin,
            post_margin_s: args.post_margin,
            gap_threshold_s: args.gap_threshold,
            require_consistency: !args.force,
            ..SpliceSettings::default()
        };
        let product = splice(&run.estimates, &data.gyro, &data.stars, &tuning, &settings);
        for g in &product.gaps {
            let verdict = match g.rejection(settings.max_consistency) {
                None => "spliced".to_string(),
                Some(why) if args.force && g.failure.is_none() => {
                    format!("spliced, forced: {why}")
                }
                Some(why) => format!("EKF kept: {why}"),
            };
            tracing::info!(
                start_ns = g.gap.start.ns(),
                end_ns = g.gap.end.ns(),
                epochs = g.epochs,
                "gap: {verdict}"
            );
        }
        rows = product.rows;
    }
    bar.set_message("writing");
    let out = args
        .out
        .unwrap_or_else(|| args.data.join(format!("attitude_{}.csv", args.method)));
    let meta = FileMeta {
        epoch: data.epoch.unwrap_or_default(),
        time_system: "TAI".into(),
        source: format!(
            "padstream estimate --method {}{}",
            args.method,
            args.splice
                .map(|m| format!(" --splice {m}"))
                .unwrap_or_default()
        ),
        extra: Vec::new(),
    };
    write_product(&out, &rows, &meta)?;
    bar.finish_and_clear();
    tracing::info!(
        rows = rows.len(),
        gyro_epochs = run.merge.gyro_epochs,
        star_updates = run.merge.star_updates,
        star_blind = run.merge.star_blind,
        out = %out.display(),
        "product written"
    );
    Ok(())
}

/// Arguments of `padstream evaluate`.
#[derive(Debug, clap::Args)]
pub struct EvaluateArgs {
    /// Telemetry directory with truth.csv (and starless.csv), as `padstream simulate` writes.
    #[arg(long)]
    data: PathBuf,
    /// The product to evaluate (padstream-attitude/1), one or more.
    #[arg(long, required = true, num_args = 1..)]
    estimate: Vec<PathBuf>,
    /// Evaluate from this mission time on, s.
    #[arg(long)]
    from: Option<f64>,
    /// Evaluate up to this mission time, s.
    #[arg(long)]
    to: Option<f64>,
}

pub fn run_evaluate(args: EvaluateArgs) -> anyhow::Result<()> {
    let data = read_telemetry(&args.data, &InputOptions::default())?;
    let Some(truth) = data.truth else {
        bail!(
            "{}: no truth.csv — evaluate compares against simulated truth",
            args.data.display()
        );
    };
    let gaps = data.starless.unwrap_or_default();
    let from = args.from.unwrap_or(f64::NEG_INFINITY);
    let to = args.to.unwrap_or(f64::INFINITY);
    if from.is_nan() || to.is_nan() || from > to {
        bail!("--from must not exceed --to");
    }
    let in_window = |t: padstream::time::MissionTime| (from..=to).contains(&t.as_secs_f64());
    let mut all = Vec::new();
    let mut gap_rows = Vec::new();
    for path in &args.estimate {
        let file = read_csv::<ProductRow>(path, DEFAULT_MAX_RECORD_BYTES)?;
        let est: Vec<_> = file.records.iter().map(|r| r.estimate).collect();
        let label = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        all.push((label.clone(), metrics(&est, &truth, in_window)));
        if !gaps.is_empty() {
            gap_rows.push((
                label,
                metrics(&est, &truth, |t| in_window(t) && in_gaps(&gaps, t)),
            ));
        }
    }
    let span = match (args.from, args.to) {
        (None, None) => "whole span".to_string(),
        _ => format!("{from} s to {to} s"),
    };
    println!("Attitude errors against truth, {span} (arcsec):");
    print!("{}", format_table(&all));
    if !gap_rows.is_empty() {
        println!("\nStarless samples only ({} intervals):", gaps.len());
        print!("{}", format_table(&gap_rows));
    }
    Ok(())
}

/// A run directory's estimate files: `quicklook.csv`, every `quicklook-<name>.csv` (sorted),
/// `product.csv`; the ones it has.
fn run_estimates(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut others: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading the run directory {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("quicklook-") && n.ends_with(".csv"))
        })
        .collect();
    others.sort();
    let mut files: Vec<PathBuf> = [dir.join("quicklook.csv")]
        .into_iter()
        .chain(others)
        .chain([dir.join("product.csv")])
        .filter(|p| p.is_file())
        .collect();
    if files.is_empty() {
        bail!(
            "{}: no quicklook.csv, quicklook-*.csv or product.csv (a run directory?)",
            dir.display()
        );
    }
    files.dedup();
    Ok(files)
}

/// Arguments of `padstream plot`.
#[derive(Debug, clap::Args)]
pub struct PlotArgs {
    /// Telemetry directory with truth.csv (and starless.csv).
    #[arg(long)]
    data: PathBuf,
    /// The product to plot (padstream-attitude/1); given more than once, their errors are
    /// drawn together (`compare_errors.png`).
    #[arg(long)]
    estimate: Vec<PathBuf>,
    /// A run's output directory: its quicklook (the primary filter's), every other filter's
    /// (`quicklook-<name>.csv`) and its product drawn together (`<dir name>_filters_errors.png`).
    #[arg(long)]
    run: Option<PathBuf>,
    /// Output directory for <name>_errors.png and <name>_calibration.png (default: DATA).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run_plot(args: PlotArgs) -> anyhow::Result<()> {
    let data = read_telemetry(&args.data, &InputOptions::default())?;
    let Some(truth) = data.truth else {
        bail!(
            "{}: no truth.csv — plots compare against simulated truth",
            args.data.display()
        );
    };
    let mut files = args.estimate.clone();
    if let Some(dir) = &args.run {
        files.extend(run_estimates(dir)?);
    }
    let out = args.out.clone().unwrap_or_else(|| args.data.clone());
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let gaps = data.starless.unwrap_or_default();
    let stem = |f: &Path| {
        f.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "estimate".into())
    };
    let read = |f: &Path| -> anyhow::Result<Vec<padstream::estimators::Estimate>> {
        let rows = read_csv::<ProductRow>(f, DEFAULT_MAX_RECORD_BYTES)?.records;
        Ok(rows.iter().map(|r| r.estimate).collect())
    };
    let single = match files.as_slice() {
        [] => bail!("nothing to plot: give --estimate FILE (one or more) or --run DIR"),
        [one] if args.run.is_none() => one.clone(),
        many => {
            let runs = many
                .iter()
                .map(|f| Ok((stem(f), read(f)?)))
                .collect::<anyhow::Result<Vec<_>>>()?;
            let name = match &args.run {
                Some(dir) => format!("{}_filters", stem(dir)),
                None => "compare".into(),
            };
            let png = out.join(format!("{name}_errors.png"));
            padstream::plot::compare_errors(&png, &name, &runs, &truth, &gaps)?;
            tracing::info!(file = %png.display(), estimates = runs.len(), "attitude errors plotted together");
            return Ok(());
        }
    };
    let est = read(&single)?;
    let name = stem(&single);
    let errors_png = out.join(format!("{name}_errors.png"));
    padstream::plot::attitude_errors(&errors_png, &name, &est, &truth, &gaps)?;
    tracing::info!(file = %errors_png.display(), "attitude errors plotted");
    if let Some(c) = data.true_calibration {
        let calibration = padstream::sensors::gyro_model::GyroCalibration {
            bias: nalgebra::Vector3::zeros(),
            scale_factor: nalgebra::Vector3::new(c[0], c[1], c[2]),
            misalignment: [c[3], c[4], c[5], c[6], c[7], c[8]],
        };
        let png = out.join(format!("{name}_calibration.png"));
        padstream::plot::calibration(&png, &name, &est, &calibration)?;
        tracing::info!(file = %png.display(), "calibration plotted");
    }
    Ok(())
}
