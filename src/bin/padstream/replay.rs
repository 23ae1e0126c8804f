//! `padstream replay FILE`: a recording's sensor streams through the recorded run's pipeline
//! (or another launch file's), at any speed. The recorded gyro and star messages go out as
//! they were recorded, so the product is the recorded run's, byte for byte.

use std::path::{Path, PathBuf};

use anyhow::Context;
use padstream::formats::bounded_read::{SMALL_FILE_LIMIT, read_small_text};
use padstream::formats::recording::Recording;

/// Arguments of `padstream replay`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording (written by a `recorder` node).
    file: PathBuf,
    /// Replay speed: `max` or a factor of real time (default: the launch file's).
    #[arg(long)]
    speed: Option<String>,
    /// Output directory (default: `out/replay-<launch name>`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Run these nodes and settings instead of the recorded launch file's (e.g. another
    /// filter on recorded telemetry); its `[source]` is replaced by the recording.
    #[arg(long)]
    launch: Option<PathBuf>,
}

/// The launch text of the replay: `text` with the source replaced by `recording`, the output
/// directory by `out`, and no recorder node (the replay would record itself).
fn replay_launch(text: &str, recording: &Path, out: &Path) -> anyhow::Result<String> {
    let mut table: toml::Table = toml::from_str(text).context("the recorded launch file")?;
    let mut source = toml::Table::new();
    source.insert(
        "recording".into(),
        toml::Value::String(recording.display().to_string()),
    );
    table.insert("source".into(), toml::Value::Table(source));
    table.insert("out".into(), toml::Value::String(out.display().to_string()));
    if let Some(toml::Value::Array(nodes)) = table.get_mut("node") {
        nodes.retain(|n| n.get("kind").and_then(|k| k.as_str()) != Some("recorder"));
    }
    Ok(toml::to_string(&table)?)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // The whole file is checked before any node starts: a cut-off or corrupt recording is
    // refused here with its reason, not by a replay node half-way.
    let header = Recording::read(&args.file)?.header;
    let text = match &args.launch {
        Some(p) => read_small_text(p, SMALL_FILE_LIMIT)
            .with_context(|| format!("reading {}", p.display()))?,
        None => header.launch_text.clone(),
    };
    let name = toml::from_str::<toml::Table>(&text)
        .ok()
        .and_then(|t| t.get("name").and_then(|n| n.as_str()).map(str::to_string))
        .unwrap_or_else(|| "run".into());
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(format!("replay-{name}")));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let recording = std::path::absolute(&args.file)?;
    let out_abs = std::path::absolute(&out)?;
    let launch_path = out.join("replay.toml");
    std::fs::write(&launch_path, replay_launch(&text, &recording, &out_abs)?)
        .with_context(|| format!("writing {}", launch_path.display()))?;
    tracing::info!(
        recording = %args.file.display(),
        recorded_launch = %header.launch_path,
        launch = %launch_path.display(),
        "replaying"
    );
    crate::launch::run(crate::launch::Args::for_file(launch_path, args.speed))
}
