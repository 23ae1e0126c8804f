//! `padstream run --offline`: a launch file's pipeline in one process.

use std::path::PathBuf;

use padstream::launch::Launch;
use padstream::nodes::offline_run::run_offline;
use padstream::nodes::run_outputs::record_failure;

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
    let out = match run_offline(&launch, args.out.as_deref()) {
        Ok(out) => out,
        Err(e) => {
            // Like a failed launch: the previous product stays, and the failure says why.
            let dir = args.out.clone().unwrap_or_else(|| launch.out.clone());
            let details = serde_json::json!({
                "launch": launch.name,
                "launch_file": launch.file.display().to_string(),
                "offline": true,
            });
            let path = record_failure(&dir, &e.to_string(), details)?;
            tracing::warn!(summary = %path.display(), "the offline run did not complete; the previous product, if any, is untouched");
            return Err(e.into());
        }
    };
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
