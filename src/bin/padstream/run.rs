//! `padstream run --offline`: a launch file's pipeline in one process.

use std::path::PathBuf;

use padstream::launch::Launch;
use padstream::nodes::one_process::run_offline;

/// Arguments of `padstream run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The launch file.
    launch: PathBuf,
    /// Run every node in this process, through the same library calls as the bus pipeline
    /// (the streamed run is `padstream launch`, which comes with the bus services).
    #[arg(long, required = true)]
    offline: bool,
    /// Output directory (overrides the launch file's `out`).
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    input: padstream::launch::InputArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut launch = Launch::from_file(&args.launch)?;
    launch.input = args.input.apply(launch.input).map_err(anyhow::Error::msg)?;
    let out = run_offline(&launch, args.out.as_deref())?;
    tracing::info!(
        launch = %launch.name,
        rows = out.rows,
        received = out.filter.received,
        rejected = out.filter.rejected,
        product = %out.product.display(),
        summary = %out.summary.display(),
        "offline run written"
    );
    Ok(())
}
