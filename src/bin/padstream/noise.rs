//! `padstream noise`: frequency-stability deviations of any phase, frequency or gyro file
//! with confidence intervals, the PSD, the fitted noise coefficients, tables, plots, and the
//! filter configuration they imply.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use padstream::noise::allan::TauGrid;
use padstream::noise::deviations::Deviation;
use padstream::noise::input::{DataKind, ReadSpec};
use padstream::noise::read::read_input;
use padstream::noise::report::{
    AxisAnalysis, analyse, deviation_tables, filter_config_toml, filter_noise,
};

/// What the data values are.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Kind {
    /// Phase (time, or any unit).
    Phase,
    /// Fractional frequency.
    Frequency,
    /// Angular rate (gyro).
    Rate,
    /// Angle readouts (gyro).
    Angle,
    /// Angle increments per sample (gyro).
    Increment,
}

/// Arguments of `padstream noise`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("file").required(true).args(["input", "gyro"])))]
pub struct Args {
    /// Data file: padstream-gyro/1 or telemetry gyro, or a column file (`#` comments, comma
    /// or white-space separated, optional column line, optional time column `t_s`/`time_ns`).
    #[arg(long)]
    input: Option<PathBuf>,
    /// The same as --input (the older form).
    #[arg(long)]
    gyro: Option<PathBuf>,
    /// What the values are (default: rate for `*_rad_s` columns, angle for `*_rad`).
    #[arg(long, value_enum)]
    kind: Option<Kind>,
    /// Data columns, by name or 1-based index (default: the `*_rad_s` or `*_rad` columns, or
    /// the only non-time column).
    #[arg(long, value_delimiter = ',', num_args = 1..)]
    column: Vec<String>,
    /// Sample interval, s (required without a time column; with one, overrides the stamps'
    /// mean spacing).
    #[arg(long)]
    tau0: Option<f64>,
    /// Unit of gyro values: rad|deg|arcsec for angle and increment data, with /s or /h for
    /// rate data (e.g. deg/h). Results are in SI (rad, rad/s).
    #[arg(long)]
    units: Option<String>,
    /// Averaging times: octave, decade (1, 2, 4, 10, …), all, or a comma list of τ in s.
    #[arg(long, default_value = "octave")]
    taus: String,
    /// τ values per decade, log-spaced (overrides --taus).
    #[arg(long)]
    per_decade: Option<u32>,
    /// Deviations to tabulate and plot: any of adev, oadev, mdev, tdev, hdev, ohdev, totdev,
    /// mtotdev, ttotdev, or `all`.
    #[arg(long, value_delimiter = ',', default_value = "oadev")]
    deviations: Vec<String>,
    /// Gyro axes (or columns, by name) to analyse (default: all).
    #[arg(long, value_delimiter = ',')]
    axes: Vec<String>,
    /// Output directory: <dev>[_<axis>].csv and .png per deviation, allan_<axis>.csv,
    /// psd_<axis>.csv, coefficients.json, allan.png, psd.png.
    #[arg(long)]
    out: PathBuf,
    /// Welch segment length, samples (a power of two).
    #[arg(long, default_value_t = 16384)]
    psd_segment: usize,
    /// Print only the filter's `[noise]` section on stdout (for --filter-config).
    #[arg(long)]
    emit_filter_config: bool,
    #[command(flatten)]
    input_policy: padstream::launch::InputArgs,
}

fn grid(args: &Args) -> anyhow::Result<TauGrid> {
    if let Some(n) = args.per_decade {
        if n == 0 {
            bail!("--per-decade must be at least 1");
        }
        return Ok(TauGrid::PerDecade(n));
    }
    Ok(match args.taus.as_str() {
        "octave" => TauGrid::Octave,
        "decade" => TauGrid::Decade,
        "all" => TauGrid::All,
        list => {
            let mut taus = Vec::new();
            for t in list.split(',') {
                let v: f64 = t.trim().parse().map_err(|_| {
                    anyhow::anyhow!(
                        "--taus: `{t}` is neither octave, decade, all nor a number of seconds"
                    )
                })?;
                if !(v.is_finite() && v > 0.0) {
                    bail!("--taus: {v} is not a positive number of seconds");
                }
                taus.push(v);
            }
            TauGrid::Explicit(taus)
        }
    })
}

fn deviations(args: &Args) -> anyhow::Result<Vec<Deviation>> {
    let mut out = Vec::new();
    for name in &args.deviations {
        if name.trim() == "all" {
            out.extend(Deviation::ALL);
            continue;
        }
        match Deviation::parse(name) {
            Some(d) => out.push(d),
            None => bail!(
                "--deviations: unknown deviation `{name}` (adev, oadev, mdev, tdev, hdev, ohdev, \
                 totdev, mtotdev, ttotdev, all)"
            ),
        }
    }
    out.sort();
    out.dedup();
    Ok(out)
}

fn write(path: &Path, text: &str) -> anyhow::Result<()> {
    // The run outputs' own writer: the old table or the whole new one, never a short one.
    padstream::nodes::run_outputs::write_atomically(path, text)
        .with_context(|| format!("writing {}", path.display()))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let Some(file) = args.input.clone().or_else(|| args.gyro.clone()) else {
        bail!("give the data file with --input FILE");
    };
    if !args.psd_segment.is_power_of_two() || args.psd_segment < 16 {
        bail!(
            "--psd-segment must be a power of two ≥ 16, got {}",
            args.psd_segment
        );
    }
    let grid = grid(&args)?;
    let devs = deviations(&args)?;
    let spec = ReadSpec {
        kind: args.kind.map(|k| match k {
            Kind::Phase => DataKind::Phase,
            Kind::Frequency => DataKind::Frequency,
            Kind::Rate => DataKind::Rate,
            Kind::Angle => DataKind::Angle,
            Kind::Increment => DataKind::Increment,
        }),
        columns: args.column.clone(),
        tau0: args.tau0,
        units: args.units.clone(),
    };
    let options = args
        .input_policy
        .apply(padstream::formats::validation::InputOptions::default())
        .map_err(anyhow::Error::msg)?;
    let data = read_input(&file, &spec, &options)?;
    let mut axes = Vec::new();
    if args.axes.is_empty() {
        axes.extend(0..data.names.len());
    }
    for a in &args.axes {
        match data.names.iter().position(|x| x == a) {
            Some(i) => axes.push(i),
            None => bail!(
                "--axes: unknown axis `{a}` (the data have {})",
                data.names.join(", ")
            ),
        }
    }
    if args.emit_filter_config && !data.kind.is_gyro() {
        bail!(
            "{}: --emit-filter-config needs gyro data (--kind rate, angle or increment), not \
             {:?} data",
            file.display(),
            data.kind
        );
    }
    let analyses = analyse(&data, &axes, &grid, args.psd_segment);
    let tables = deviation_tables(&data, &axes, &devs, &grid);
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let single = data.names.len() == 1;
    let stem = |dev: &str, axis: &str| {
        if single {
            dev.to_string()
        } else {
            format!("{dev}_{axis}")
        }
    };
    let (rate_unit, phase_unit) = if data.kind.is_gyro() {
        ("rad/s", "rad")
    } else {
        ("fractional frequency", "phase unit")
    };
    let file_name = file
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    use padstream::plot::PlotError;
    let mut skipped = Vec::new();
    for t in &tables {
        let name = t.deviation.name();
        if let Some(first) = t.skipped_tau.first() {
            tracing::warn!(
                "{name} of {}: τ ≥ {first} s left out ({} τ): O(N m) would take more than \
                 {:e} steps each; choose them with --taus to compute them anyway",
                t.axis,
                t.skipped_tau.len(),
                padstream::noise::report::MTOTDEV_BUDGET
            );
        }
        let mut csv = format!("tau,{name},ci_low,ci_high,edf,n\n");
        for r in &t.rows {
            let _ = writeln!(
                csv,
                "{:e},{:e},{:e},{:e},{:.4},{}",
                r.tau, r.value, r.ci_low, r.ci_high, r.edf, r.n
            );
        }
        write(&args.out.join(format!("{}.csv", stem(name, &t.axis))), &csv)?;
        let fit = analyses
            .iter()
            .find(|a| a.axis == t.axis)
            .map(|a| &a.fit)
            .filter(|_| {
                matches!(
                    t.deviation,
                    Deviation::Adev | Deviation::Oadev | Deviation::Totdev
                )
            });
        let unit = if t.deviation.is_time_deviation() {
            phase_unit
        } else {
            rate_unit
        };
        let title = format!(
            "{} of {file_name}, {} {}",
            name.to_uppercase(),
            if data.kind.is_gyro() {
                "axis"
            } else {
                "column"
            },
            t.axis
        );
        let png = args.out.join(format!("{}.png", stem(name, &t.axis)));
        match padstream::plot::deviation_plot(&png, &title, t, fit, unit) {
            Err(PlotError::NoData(what)) => skipped.push(format!("{}: {what}", png.display())),
            other => other?,
        }
    }
    write_allan_tables(&args.out, &analyses)?;
    let noise = filter_noise(&analyses);
    let json = serde_json::json!({
        "source": data.description,
        "kind": data.kind,
        "tau0_s": data.tau0,
        "units": { "rate": rate_unit, "phase": phase_unit },
        "axes": analyses,
        "deviations": tables,
        "filter_noise": data.kind.is_gyro().then_some(noise),
    });
    write(
        &args.out.join("coefficients.json"),
        &serde_json::to_string_pretty(&json)?,
    )?;
    // Too little data for a plot is worth a warning, not a failure: the tables are written.
    let plots = [
        padstream::plot::allan_deviation(&args.out.join("allan.png"), &file_name, &analyses),
        padstream::plot::power_spectrum(
            &args.out.join("psd.png"),
            &file_name,
            &analyses,
            data.tau0,
        ),
    ];
    for result in plots {
        match result {
            Err(PlotError::NoData(what)) => skipped.push(what.to_string()),
            other => other?,
        }
    }
    for s in &skipped {
        tracing::warn!("plot skipped: {s}");
    }
    let summary = summary(&data.description, &analyses);
    if args.emit_filter_config {
        if noise.angle_white_noise == 0.0
            && noise.angle_random_walk == 0.0
            && noise.rate_random_walk == 0.0
        {
            bail!(
                "the fit found no noise in {}: no filter configuration",
                file.display()
            );
        }
        eprint!("{summary}");
        print!("{}", filter_config_toml(&noise, &data.description));
    } else {
        print!("{summary}");
    }
    std::io::stdout().flush()?;
    tracing::info!(out = %args.out.display(), "noise analysis written");
    Ok(())
}

/// The combined OADEV/ADEV/MDEV table per channel and the PSD (the noise fit's inputs).
fn write_allan_tables(out: &Path, analyses: &[AxisAnalysis]) -> anyhow::Result<()> {
    for a in analyses {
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
        write(&out.join(format!("allan_{}.csv", a.axis)), &csv)?;
        let mut psd = String::from("f_hz,psd_rad2_s2_hz\n");
        for (f, s) in a.psd.frequency.iter().zip(&a.psd.density) {
            let _ = writeln!(psd, "{f:e},{s:e}");
        }
        write(&out.join(format!("psd_{}.csv", a.axis)), &psd)?;
    }
    Ok(())
}

fn summary(description: &str, analyses: &[AxisAnalysis]) -> String {
    let mut summary = format!("{description}\n");
    let _ = writeln!(
        summary,
        "axis  method  Q (rad)              N (rad/s^½)          K (rad/s^3/2)        B (rad/s)"
    );
    let pm = |c: &padstream::noise::fit::Coefficient| format!("{:.3e} ± {:.1e}", c.value, c.sigma);
    let opt = |c: &Option<padstream::noise::fit::Coefficient>| {
        c.map_or_else(|| "–".to_string(), |c| format!("{:.3e}", c.value))
    };
    for a in analyses {
        let f = &a.fit;
        let b = match (f.bias_instability, f.bias_instability_rejected) {
            (Some(b), _) => pm(&b),
            (None, Some(r)) => format!("– (not significant: {:.1e})", r.value),
            (None, None) => "–".to_string(),
        };
        let _ = writeln!(
            summary,
            "{:4}  allan   {:20} {:20} {:20} {b}",
            a.axis,
            pm(&f.angle_white_noise),
            pm(&f.angle_random_walk),
            pm(&f.rate_random_walk),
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
    summary
}
