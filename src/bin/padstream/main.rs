//! `padstream`: the command-line front end of the library.

mod clean;
mod estimate;
mod launch;
mod noise;
mod replay;
mod run;
mod simulate;
mod soak;
mod supervise;
mod tables;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Precision attitude determination for spacecraft.
#[derive(Debug, Parser)]
#[command(name = "padstream", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Simulate gyro, star-tracker and truth telemetry from a scenario file.
    Simulate(simulate::Args),
    /// Estimate the attitude from a telemetry directory (EKF, batch or smoother; splice).
    Estimate(estimate::EstimateArgs),
    /// Compare attitude products against the simulated truth (the dissertation's metrics).
    Evaluate(estimate::EvaluateArgs),
    /// Plot attitude errors (±1σ/±3σ, starless shaded) and calibration against truth (PNG).
    Plot(estimate::PlotArgs),
    /// Run a launch file's pipeline as separate processes on the iceoryx2 bus.
    Launch(launch::Args),
    /// Run a launch file's pipeline (`--offline`: in this process).
    Run(run::Args),
    /// Soak: a seeded random scenario of many gaps and injected faults through the launched
    /// processes, its invariants checked (`soak.json`, `soak.png`).
    Soak(soak::Args),
    /// Remove the shared memory of runs whose launcher is gone.
    Clean(clean::Args),
    /// Replay a recording's sensor streams through its run's pipeline (or another's).
    Replay(replay::Args),
    /// Gyro noise analysis: Allan deviation, PSD, coefficients, plots, filter config.
    Noise(noise::Args),
    /// Recompute the dissertation's simulated-data tables 6.2, 6.4, 6.5, 6.9–6.12.
    Tables(tables::Args),
}

fn main() -> ExitCode {
    use std::io::IsTerminal as _;
    // Colour only on a terminal: a redirected log is read by programs and people with less.
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(args) => simulate::run(args),
        Command::Estimate(args) => estimate::run_estimate(args),
        Command::Evaluate(args) => estimate::run_evaluate(args),
        Command::Tables(args) => tables::run(args),
        Command::Plot(args) => estimate::run_plot(args),
        Command::Noise(args) => noise::run(args),
        Command::Run(args) => run::run(args),
        Command::Launch(args) => launch::run(args),
        Command::Replay(args) => replay::run(args),
        Command::Clean(args) => clean::run(args),
        Command::Soak(args) => soak::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
