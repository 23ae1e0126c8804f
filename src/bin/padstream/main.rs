//! `padstream`: the command-line front end of the library.

mod estimate;
mod simulate;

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
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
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
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
