//! `padstream clean`: removes the shared memory and iceoryx2 files of runs whose launcher is
//! gone (killed before it could remove them). Runs whose launcher is alive are left alone;
//! every `padstream launch` does the same sweep when it starts.

use padstream_messages::topics::remove_stale_runs;

/// Arguments of `padstream clean` (none).
#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    let (runs, files) = remove_stale_runs();
    println!("removed {files} file(s) of {runs} run(s) whose launcher is gone");
    Ok(())
}
