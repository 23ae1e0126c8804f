//! `padstream tables`: the dissertation's tables with our numbers beside them.

use std::path::PathBuf;

use anyhow::Context;
use padstream::tables::dissertation_tables;

/// Arguments of `padstream tables`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Directory of the scenario files.
    #[arg(long, default_value = "launch/scenarios")]
    scenarios: PathBuf,
    /// Replace every scenario's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Scenarios simulated at once.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Also write the Markdown to this file.
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let text = dissertation_tables(&args.scenarios, args.seed, args.threads, &|name| {
        tracing::info!(scenario = name, "running")
    })?;
    print!("{text}");
    if let Some(out) = &args.out {
        std::fs::write(out, &text).with_context(|| format!("writing {}", out.display()))?;
    }
    Ok(())
}
