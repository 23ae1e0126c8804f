//! `padstream simulate`: scenario file in, telemetry directory out.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use padstream::formats::telemetry_dir::{export_telemetry_dir, write_simulation};
use padstream::formats::telemetry_export::ExportLayout;
use padstream::scenario::Scenario;

/// Arguments of `padstream simulate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scenario file (TOML); default: the built-in nominal scenario.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Output directory (created if missing) for gyro.csv, star.csv, truth.csv, starless.csv.
    #[arg(long)]
    out: PathBuf,
    /// Replace the scenario's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Replace the scenario's duration, s.
    #[arg(long)]
    duration: Option<f64>,
    /// Write gyro.csv and star.csv as mission telemetry (`padstream-telemetry-*/1`: UTC
    /// ISO-8601 stamps, rates in deg/s, scalar-first body → inertial quaternions,
    /// cross-boresight/boresight sigma in arcsec) instead of the simulator's own dialect. Star
    /// vectors and gyro packages are always written in the dialect's own forms.
    #[arg(long)]
    telemetry: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut scenario = match &args.scenario {
        Some(path) => Scenario::from_file(path)?,
        None => Scenario::builtin_default(),
    };
    if let Some(seed) = args.seed {
        scenario.seed = seed;
    }
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            anyhow::bail!("--duration {d} is not a positive number of seconds");
        }
        scenario.duration = d;
    }
    let bar = ProgressBar::new(0).with_style(
        ProgressStyle::with_template("{spinner} simulating {bar:40} {pos}/{len} samples ({eta})")
            .context("progress bar template")?,
    );
    let started = Instant::now();
    let summary = write_simulation(&scenario, &args.out, &mut |done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })
    .with_context(|| format!("simulating scenario `{}`", scenario.name))?;
    bar.finish_and_clear();
    if args.telemetry {
        export_telemetry_dir(&args.out, &ExportLayout::SAMPLE)
            .context("rewriting the files as mission telemetry")?;
    }
    tracing::info!(
        scenario = %scenario.name,
        seed = scenario.seed,
        gyro_samples = summary.gyro_samples,
        star_valid = summary.star_valid,
        star_blind = summary.star_blind,
        star_dropouts = summary.star_dropouts,
        seconds = format!("{:.2}", started.elapsed().as_secs_f64()),
        out = %args.out.display(),
        "simulation written"
    );
    Ok(())
}
