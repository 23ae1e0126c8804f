//! `padstream noise`: Allan deviation and PSD of a gyro file, the fitted noise coefficients,
//! tables, plots, and the filter configuration they imply.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::PathBuf;

use anyhow::{Context, bail};
use padstream::noise::allan::TauGrid;
use padstream::noise::input::{InputKind, read_gyro};
use padstream::noise::report::{AXES, analyse, filter_config_toml, filter_noise};

/// How to read the data columns of a plain CSV.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Input {
    /// Angle columns (`*_rad`).
    Angle,
    /// Rate columns (`*_rad_s`).
    Rate,
}

/// Arguments of `padstream noise`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Gyro file: padstream-gyro/1, or CSV with `t_s`/`time_ns` and three rate or angle columns.
    #[arg(long)]
    gyro: PathBuf,
    /// Read a plain CSV's columns as angle or rate (default: rate if `*_rad_s` columns exist).
    #[arg(long, value_enum)]
    input: Option<Input>,
    /// Axes to analyse.
    #[arg(long, default_value = "x,y,z", value_delimiter = ',')]
    axes: Vec<String>,
    /// Output directory for allan_<axis>.csv, psd_<axis>.csv, coefficients.json, allan.png,
    /// psd.png.
    #[arg(long)]
    out: PathBuf,
    /// τ values per decade (default: an octave grid, m = 1, 2, 4, …).
    #[arg(long)]
    per_decade: Option<u32>,
    /// Welch segment length, samples (a power of two).
    #[arg(long, default_value_t = 16384)]
    psd_segment: usize,
    /// Print only the filter's `[noise]` section on stdout (for --filter-config).
    #[arg(long)]
    emit_filter_config: bool,
    #[command(flatten)]
    input_policy: padstream::launch::InputArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut axes = Vec::new();
    for a in &args.axes {
        match AXES.iter().position(|x| x == a) {
            Some(i) => axes.push(i),
            None => bail!("--axes: unknown axis `{a}` (expected x, y, z)"),
        }
    }
    if !args.psd_segment.is_power_of_two() || args.psd_segment < 16 {
        bail!(
            "--psd-segment must be a power of two ≥ 16, got {}",
            args.psd_segment
        );
    }
    let kind = args.input.map(|i| match i {
        Input::Angle => InputKind::Angle,
        Input::Rate => InputKind::Rate,
    });
    let options = args
        .input_policy
        .apply(padstream::formats::validation::InputOptions::default())
        .map_err(anyhow::Error::msg)?;
    let data = read_gyro(&args.gyro, kind, &options)?;
    let grid = match args.per_decade {
        Some(n) if n > 0 => TauGrid::PerDecade(n),
        Some(_) => bail!("--per-decade must be at least 1"),
        None => TauGrid::Octave,
    };
    let analyses = analyse(&data, &axes, &grid, args.psd_segment);
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    for a in &analyses {
        let mut csv = String::from(
            "tau_s,adev_rad_s,ci_low_rad_s,ci_high_rad_s,edf,terms,adev_clusters_rad_s,mdev_rad_s\n",
        );
        for r in &a.allan {
            let _ = writeln!(
                csv,
                "{:e},{:e},{:e},{:e},{:.1},{},{:e},{:e}",
                r.tau, r.adev, r.ci_low, r.ci_high, r.edf, r.terms, r.adev_clusters, r.mdev
            );
        }
        let path = args.out.join(format!("allan_{}.csv", a.axis));
        std::fs::write(&path, csv).with_context(|| format!("writing {}", path.display()))?;
        let mut psd = String::from("f_hz,psd_rad2_s2_hz\n");
        for (f, s) in a.psd.frequency.iter().zip(&a.psd.density) {
            let _ = writeln!(psd, "{f:e},{s:e}");
        }
        let path = args.out.join(format!("psd_{}.csv", a.axis));
        std::fs::write(&path, psd).with_context(|| format!("writing {}", path.display()))?;
    }
    let noise = filter_noise(&analyses);
    let json = serde_json::json!({
        "source": data.description,
        "tau0_s": data.tau0,
        "axes": analyses,
        "filter_noise": noise,
    });
    let path = args.out.join("coefficients.json");
    std::fs::write(&path, serde_json::to_string_pretty(&json)?)
        .with_context(|| format!("writing {}", path.display()))?;
    let title = args
        .gyro
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    // Too little data for a plot is worth a warning, not a failure: the tables are written.
    use padstream::plot::PlotError;
    let plots = [
        padstream::plot::allan_deviation(&args.out.join("allan.png"), &title, &analyses),
        padstream::plot::power_spectrum(&args.out.join("psd.png"), &title, &analyses, data.tau0),
    ];
    for result in plots {
        match result {
            Err(PlotError::NoData(what)) => tracing::warn!("plot skipped: {what}"),
            other => other?,
        }
    }

    let mut summary = format!("{}\n", data.description);
    let _ = writeln!(
        summary,
        "axis  method  Q (rad)              N (rad/s^½)          K (rad/s^3/2)        B (rad/s)"
    );
    let pm = |c: &padstream::noise::fit::Coefficient| format!("{:.3e} ± {:.1e}", c.value, c.sigma);
    let opt = |c: &Option<padstream::noise::fit::Coefficient>| {
        c.map_or_else(|| "–".to_string(), |c| format!("{:.3e}", c.value))
    };
    for a in &analyses {
        let f = &a.fit;
        let _ = writeln!(
            summary,
            "{:4}  allan   {:20} {:20} {:20} {}",
            a.axis,
            pm(&f.angle_white_noise),
            pm(&f.angle_random_walk),
            pm(&f.rate_random_walk),
            pm(&f.bias_instability)
        );
        let _ = writeln!(
            summary,
            "{:4}  region  {:20} {:20} {:20} {}",
            "",
            opt(&f.region_estimates[0]),
            opt(&f.region_estimates[1]),
            opt(&f.region_estimates[3]),
            opt(&f.region_estimates[2])
        );
        let p = &a.psd_fit;
        let _ = writeln!(
            summary,
            "{:4}  psd     {:20} {:20} {:20}",
            "",
            pm(&p.angle_white_noise),
            pm(&p.angle_random_walk),
            pm(&p.rate_random_walk)
        );
    }
    let config = filter_config_toml(&noise, &data.description);
    if args.emit_filter_config {
        eprint!("{summary}");
        print!("{config}");
    } else {
        print!("{summary}");
    }
    std::io::stdout().flush()?;
    tracing::info!(out = %args.out.display(), "noise analysis written");
    Ok(())
}
