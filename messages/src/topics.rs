//! Service (topic) names under a per-run prefix, and the quality of service of each.
//!
//! Every run, and every test, uses its own prefix, so pipelines on one machine never see each
//! other's data (architecture.md, principle 5). A prefix is 1–48 characters of `a–z`, `0–9`,
//! `-` and `_`; names are `<prefix>/<topic>`.

use std::fmt;

/// The services of a pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// [`crate::wire::GyroSample`]s from a gyro replay.
    Gyro,
    /// [`crate::wire::StarFrame`]s from a star-tracker replay.
    Star,
    /// [`crate::wire::AttitudeEstimate`]s of the filter node of this name (padstream's `ekf`
    /// or a plug-in): `attitude/<name>`.
    Filter(FilterName),
    /// [`crate::wire::AttitudeEstimate`]s of the filter node's windowed smoother: one per gyro
    /// epoch, a fixed lag of mission time behind the filter's (the definitive product's rows).
    AttitudeSmoothed,
    /// [`crate::wire::SplicedChunk`]s of the batch node (the segments it answered).
    AttitudeSplice,
    /// [`crate::wire::GapEvent`]s of the gap detector.
    Gap,
    /// Request-response: [`crate::wire::SpliceRequest`] → [`crate::wire::SplicedChunk`]s.
    Splice,
    /// [`crate::wire::NodeHealth`] of every node.
    Health,
    /// [`crate::wire::EndOfStream`] of a data stream.
    End(Stream),
    /// [`crate::wire::Watermark`]s of a data stream.
    Watermark(Stream),
}

/// The data streams that end with an [`crate::wire::EndOfStream`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stream {
    /// The gyro stream.
    Gyro,
    /// The star stream.
    Star,
    /// The estimates of the filter of this name.
    Filter(FilterName),
    /// The smoother's estimates.
    AttitudeSmoothed,
    /// The gap detector's events (its watermark: no gap not yet announced starts before it).
    Gap,
    /// The batch node's spliced segments.
    Splice,
}

impl Topic {
    /// The topic's part of the service name.
    pub fn suffix(self) -> String {
        let stream = |s: Stream| match s {
            Stream::Gyro => "gyro".to_string(),
            Stream::Star => "star".to_string(),
            Stream::Filter(name) => format!("attitude/{}", name.as_str()),
            Stream::AttitudeSmoothed => "attitude/smoothed".to_string(),
            Stream::Gap => "gap".to_string(),
            Stream::Splice => "attitude/splice".to_string(),
        };
        match self {
            Topic::Gyro => stream(Stream::Gyro),
            Topic::Star => stream(Stream::Star),
            Topic::Filter(name) => stream(Stream::Filter(name)),
            Topic::AttitudeSmoothed => stream(Stream::AttitudeSmoothed),
            Topic::AttitudeSplice => stream(Stream::Splice),
            Topic::Gap => stream(Stream::Gap),
            Topic::Splice => "splice".to_string(),
            Topic::Health => "health".to_string(),
            Topic::End(s) => format!("{}/end", stream(s)),
            Topic::Watermark(s) => format!("{}/watermark", stream(s)),
        }
    }
}

/// Longest filter name (a launch file's node names are at most this long too).
pub const MAX_FILTER_NAME_LEN: usize = 32;

/// Names a filter may not have: their services are other streams' (`attitude/smoothed`,
/// `attitude/splice`).
pub const RESERVED_FILTER_NAMES: [&str; 2] = ["smoothed", "splice"];

/// The name of a filter node — its launch file node name — which names its output services
/// `attitude/<name>`: 1 to [`MAX_FILTER_NAME_LEN`] characters of `A–Z a–z 0–9 - _ .`, not one
/// of [`RESERVED_FILTER_NAMES`]. Fixed-size so that [`Topic`] stays `Copy`.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct FilterName {
    bytes: [u8; MAX_FILTER_NAME_LEN],
    len: u8,
}

/// Why a filter name is not usable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("filter name `{name}` {reason}")]
pub struct FilterNameError {
    /// The name, as given.
    pub name: String,
    /// What is wrong with it.
    pub reason: &'static str,
}

impl FilterName {
    /// The name of padstream's own filter node in every shipped launch file.
    pub const EKF: FilterName = FilterName::known(b"ekf");

    const fn known(name: &[u8]) -> FilterName {
        let mut bytes = [0u8; MAX_FILTER_NAME_LEN];
        let mut i = 0;
        while i < name.len() {
            bytes[i] = name[i];
            i += 1;
        }
        FilterName {
            bytes,
            len: name.len() as u8,
        }
    }

    /// Checks `name`.
    pub fn new(name: &str) -> Result<FilterName, FilterNameError> {
        let bad = |reason| FilterNameError {
            name: name.to_string(),
            reason,
        };
        if name.is_empty() || name.len() > MAX_FILTER_NAME_LEN {
            return Err(bad("must have 1 to 32 characters"));
        }
        let plain = |b: u8| b.is_ascii_alphanumeric() || b"-_.".contains(&b);
        if !name.bytes().all(plain) {
            return Err(bad("may only have the characters A-Z a-z 0-9 - _ ."));
        }
        if RESERVED_FILTER_NAMES.contains(&name) {
            return Err(bad(
                "is reserved (attitude/smoothed and attitude/splice are other streams)",
            ));
        }
        Ok(FilterName::known(name.as_bytes()))
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        // Only ever built from a checked ASCII `&str`.
        std::str::from_utf8(&self.bytes[..self.len as usize]).unwrap_or_default()
    }
}

impl fmt::Debug for FilterName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "FilterName({:?})", self.as_str())
    }
}

impl fmt::Display for FilterName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Why a run prefix is not usable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PrefixError {
    /// Empty or longer than [`MAX_PREFIX_LEN`].
    #[error("prefix `{0}` must have 1 to {MAX_PREFIX_LEN} characters")]
    Length(String),
    /// A character outside `a–z 0–9 - _`.
    #[error("prefix `{prefix}` has the character `{bad}` (allowed: a-z 0-9 - _)")]
    Character {
        /// The prefix.
        prefix: String,
        /// The first bad character.
        bad: char,
    },
}

/// Longest accepted prefix.
pub const MAX_PREFIX_LEN: usize = 48;

/// A checked run prefix.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunPrefix(String);

impl RunPrefix {
    /// Checks `prefix`.
    pub fn new(prefix: &str) -> Result<RunPrefix, PrefixError> {
        if prefix.is_empty() || prefix.len() > MAX_PREFIX_LEN {
            return Err(PrefixError::Length(prefix.to_string()));
        }
        if let Some(bad) = prefix
            .chars()
            .find(|c| !(c.is_ascii_lowercase() || c.is_ascii_digit() || *c == '-' || *c == '_'))
        {
            return Err(PrefixError::Character {
                prefix: prefix.to_string(),
                bad,
            });
        }
        Ok(RunPrefix(prefix.to_string()))
    }

    /// The service name of `topic` in this run: `<prefix>/<topic>`.
    pub fn service(&self, topic: Topic) -> String {
        format!("{}/{}", self.0, topic.suffix())
    }

    /// The prefix itself.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The iceoryx2 global prefix of the run: every shared-memory object and iceoryx2 file of
    /// the run starts with it.
    pub fn resource_prefix(&self) -> String {
        format!("ps_{}_", self.0)
    }
}

/// Every file iceoryx2 may keep a run's resources in: those in shared memory and below its
/// root path, as (path, file name).
fn resource_files() -> Vec<(std::path::PathBuf, String)> {
    let root = iceoryx2::prelude::Config::global_config()
        .global
        .root_path()
        .to_string();
    let mut stack = vec![
        std::path::PathBuf::from("/dev/shm"),
        std::path::PathBuf::from(root),
    ];
    let mut files = Vec::new();
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in entries.flatten() {
            let path = e.path();
            if path.is_dir() {
                stack.push(path);
            } else {
                files.push((path, e.file_name().to_string_lossy().into_owned()));
            }
        }
    }
    files
}

/// Whether the launcher with process id `pid` is alive: a process of that id whose command
/// name is `padstream` (a reused id of another program does not keep a run alive).
fn launcher_alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/comm"))
        .is_ok_and(|comm| comm.trim_end() == "padstream")
}

/// The run prefix `r<pid>x<nanos>` a launcher made, from a resource's file name
/// `ps_r<pid>x<nanos>_…`, with the launcher's pid.
fn launcher_run(name: &str) -> Option<(&str, u32)> {
    let run = name.strip_prefix("ps_")?.split('_').next()?;
    let (pid, nanos) = run.strip_prefix('r')?.split_once('x')?;
    let digits = !nanos.is_empty() && nanos.bytes().all(|b| b.is_ascii_digit());
    Some((run, pid.parse().ok().filter(|_| digits)?))
}

/// The runs whose resources are left but whose launcher is gone (killed before it could
/// remove them).
pub fn stale_runs() -> Vec<RunPrefix> {
    let runs: std::collections::BTreeSet<String> = resource_files()
        .iter()
        .filter_map(|(_, name)| launcher_run(name))
        .filter(|(_, pid)| !launcher_alive(*pid))
        .map(|(run, _)| run.to_string())
        .collect();
    runs.iter().filter_map(|r| RunPrefix::new(r).ok()).collect()
}

/// Removes the resources of every [`stale_runs`] run. Returns the runs and the files removed.
pub fn remove_stale_runs() -> (usize, usize) {
    let runs = stale_runs();
    let files = runs.iter().map(remove_run_resources).sum();
    (runs.len(), files)
}

/// Removes every shared-memory object and iceoryx2 file of run `prefix` (after all its nodes
/// have ended, or died): what the launcher does at the end of a run. Returns how many were
/// removed.
pub fn remove_run_resources(prefix: &RunPrefix) -> usize {
    let start = prefix.resource_prefix();
    resource_files()
        .iter()
        .filter(|(path, name)| name.starts_with(&start) && std::fs::remove_file(path).is_ok())
        .count()
}

/// Every shared-memory object and iceoryx2 file of run `prefix` that exists now (a finished
/// run's launcher removed them all: the soak checks that nothing is left).
pub fn run_resources_left(prefix: &RunPrefix) -> Vec<std::path::PathBuf> {
    let start = prefix.resource_prefix();
    resource_files()
        .into_iter()
        .filter(|(_, name)| name.starts_with(&start))
        .map(|(path, _)| path)
        .collect()
}

/// Makes every shared-memory object of run `prefix` owner-only, creating first the one that
/// iceoryx2 makes world-readable and -writable (its node counter `…global_mgmt`, created with
/// global access by the first node of a prefix). The launcher calls this before it starts any
/// node of the run, so that object is never open to other users while the run uses it; every
/// other object of a run is owner-only from its creation. Returns how many were changed.
pub fn claim_run_resources(prefix: &RunPrefix) -> Result<usize, String> {
    use std::os::unix::fs::PermissionsExt as _;
    let cfg = run_config(prefix)?;
    // Creating (and dropping) a node creates the counter; it outlives the node. The
    // launcher handles its own signals: iceoryx2 must not take SIGINT and SIGTERM from it.
    drop(
        iceoryx2::prelude::NodeBuilder::new()
            .config(&cfg)
            .signal_handling_mode(iceoryx2::prelude::SignalHandlingMode::Disabled)
            .create::<iceoryx2::prelude::ipc::Service>()
            .map_err(|e| format!("creating the run's first bus node: {e:?}"))?,
    );
    let start = prefix.resource_prefix();
    let entries = std::fs::read_dir("/dev/shm").map_err(|e| format!("listing /dev/shm: {e}"))?;
    let mut changed = 0;
    for e in entries.flatten() {
        if !e.file_name().to_string_lossy().starts_with(&start) {
            continue;
        }
        let Ok(meta) = e.metadata() else { continue };
        if meta.permissions().mode() & 0o077 != 0 {
            std::fs::set_permissions(e.path(), std::fs::Permissions::from_mode(0o600))
                .map_err(|err| format!("{}: {err}", e.path().display()))?;
            changed += 1;
        }
    }
    Ok(changed)
}

/// The iceoryx2 configuration of run `prefix`: its shared-memory names start with
/// [`RunPrefix::resource_prefix`], so runs cannot see (or clean up) each other's resources.
pub fn run_config(prefix: &RunPrefix) -> Result<iceoryx2::config::Config, String> {
    let mut cfg = iceoryx2::config::Config::global_config().clone();
    let name = prefix.resource_prefix();
    use iceoryx2::prelude::SemanticString as _;
    cfg.global.prefix = iceoryx2::prelude::FileName::new(name.as_bytes())
        .map_err(|e| format!("prefix `{name}`: {e:?}"))?;
    Ok(cfg)
}

/// Removes the bus resources of run `prefix`'s dead nodes (killed processes), while the rest
/// of the run goes on: a lossless publisher blocked on a dead subscriber's full queue stays
/// blocked until someone does this (docs/iceoryx2.md). Returns how many nodes were removed.
pub fn remove_dead_nodes(prefix: &RunPrefix) -> usize {
    use iceoryx2::node::{Node, NodeState};
    use iceoryx2::prelude::{CallbackProgression, ipc};
    let Ok(cfg) = run_config(prefix) else {
        return 0;
    };
    let mut removed = 0;
    let _ = Node::<ipc::Service>::list(&cfg, |state| {
        if let NodeState::Dead(view) = state
            && view
                .blocking_remove_stale_resources(std::time::Duration::from_secs(1))
                .is_ok()
        {
            removed += 1;
        }
        CallbackProgression::Continue
    });
    removed
}

/// Shared-memory objects of run `prefix` still present in `/dev/shm`.
pub fn run_shm_objects(prefix: &RunPrefix) -> usize {
    let start = prefix.resource_prefix();
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(&start))
                .count()
        })
        .unwrap_or(0)
}

impl fmt::Display for RunPrefix {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// Quality of service, in one place. Creators set these; openers rely on them (iceoryx2: the
/// creator's QoS is authoritative).
pub mod qos {
    use std::time::Duration;

    /// Filter inputs and the product path are lossless: no safe overflow, publishers block
    /// (with [`BACKPRESSURE_TIMEOUT`]) when a subscriber is full.
    pub const SAFE_OVERFLOW: bool = false;
    /// A publisher blocked longer than this on a full subscriber gives up, counts the message as
    /// dropped and names the subscriber (a dead one would block it forever). A launched node
    /// waits its run's stall timeout instead (`[supervision] stall_timeout`, default 10 s), the
    /// same in every node, so a stuck consumer is caught by the supervisor first.
    pub const BACKPRESSURE_TIMEOUT: Duration = Duration::from_secs(10);
    /// Per-subscriber queue of the gyro stream (10 Hz: 100 s of data).
    pub const GYRO_BUFFER: usize = 1024;
    /// Per-subscriber queue of the star stream.
    pub const STAR_BUFFER: usize = 256;
    /// Per-subscriber queue of the attitude streams.
    pub const ATTITUDE_BUFFER: usize = 1024;
    /// Per-subscriber queue of gap events and health messages.
    pub const EVENT_BUFFER: usize = 64;
    /// Per-subscriber queue of spliced chunks (64 epochs each: 1000 s of 10 Hz data).
    pub const SPLICE_BUFFER: usize = 160;
    /// Responses a splice request may have in flight to its client.
    pub const SPLICE_RESPONSE_BUFFER: usize = 160;
    /// Late joiners get no history: a consumer must be connected before data flows.
    pub const HISTORY: usize = 0;
    /// Subscribers per service (product, recorder, gap detector, batch, plug-ins).
    pub const MAX_SUBSCRIBERS: usize = 8;
    /// Publishers per service.
    pub const MAX_PUBLISHERS: usize = 2;
    /// Publishers of `<prefix>/health`: one per node.
    pub const MAX_HEALTH_PUBLISHERS: usize = 16;
    /// Samples a subscriber may hold at once.
    pub const MAX_BORROWED: usize = 4;
    /// Active splice requests per client.
    pub const MAX_ACTIVE_SPLICE_REQUESTS: usize = 4;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn launcher_runs_are_read_from_resource_names() {
        assert_eq!(
            launcher_run("ps_r123x456_0354a2_1109.data"),
            Some(("r123x456", 123))
        );
        for name in [
            "ps_t1_x",
            "ps_r12x_a",
            "ps_rabcx1_a",
            "r1x2_a",
            "ps_r1x2y_a",
            "iox2_x",
        ] {
            assert_eq!(launcher_run(name), None, "{name}");
        }
        // The launcher of this test is this process, not `padstream`: not alive as one.
        assert!(!launcher_alive(std::process::id()));
    }

    #[test]
    fn prefixes_and_names() {
        let p = RunPrefix::new("run-42_a").unwrap();
        assert_eq!(p.service(Topic::Gyro), "run-42_a/gyro");
        assert_eq!(
            p.service(Topic::End(Stream::Filter(FilterName::EKF))),
            "run-42_a/attitude/ekf/end"
        );
        let mine = FilterName::new("My-filter.2").unwrap();
        assert_eq!(
            p.service(Topic::Filter(mine)),
            "run-42_a/attitude/My-filter.2"
        );
        assert_eq!(mine.as_str(), "My-filter.2");
        assert_eq!(
            p.service(Topic::Watermark(Stream::AttitudeSmoothed)),
            "run-42_a/attitude/smoothed/watermark"
        );
        for bad in ["", "smoothed", "splice", "a/b", &"x".repeat(33)] {
            assert!(FilterName::new(bad).is_err(), "{bad:?}");
        }
        assert!(FilterName::new(&"x".repeat(32)).is_ok());
        assert!(matches!(RunPrefix::new(""), Err(PrefixError::Length(_))));
        assert!(matches!(
            RunPrefix::new("Run/1"),
            Err(PrefixError::Character { bad: 'R', .. })
        ));
        assert!(RunPrefix::new(&"a".repeat(49)).is_err());
    }
}
