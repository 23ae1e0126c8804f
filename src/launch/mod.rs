//! Launch files: which nodes a run has, where its data come from, how fast it runs, where its
//! output goes. `padstream run --offline` executes one in a single process; the launcher of the
//! bus pipeline starts the same nodes as processes.
//!
//! ```toml
//! name = "default"
//! speed = "max"                 # or a factor of real time, e.g. 1 or 100
//! out = "out/default"
//! [source]
//! scenario = "scenarios/starless_800.toml"   # relative to the launch file; or data = "DIR",
//!                                            # or gyro = "FILE" with star = "FILE"
//! # duration = 300.0          # optional: simulate this many s instead of the scenario's own
//! # on_bad_record = "skip"    # or "fail": what a bad record of a telemetry file does
//! # max_rate = 1.0            # rad/s: a gyro sample above this is rejected
//! # max_record_bytes = 65536  # a longer line of an input file is a bad record
//! [filter]
//! states = 15                   # 6 or 15
//! # tuning = "tuning/hrg.toml"  # a tuning file, e.g. `padstream noise --emit-filter-config`
//! # initial_attitude_sigma = 1e-5   # and any FilterTuning key inline (over the file's):
//! # [filter.noise]                  # the default is the scenario's own gyro noise, or
//! # rate_random_walk = 1.547e-10    # Table 6.1 for telemetry files and recordings
//! [[node]]
//! name = "ekf"
//! kind = "ekf"                  # gyro-replay, star-replay, ekf, gap-detector, batch, product, recorder
//! restart = "never"
//! ```

pub mod process_stats;
pub mod soak;
pub mod soak_checks;

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::estimators::FilterTuning;
use crate::estimators::tuning::{TuningError, TuningKeys};
use crate::formats::bounded_read::{MAX_MAX_RECORD_BYTES, MIN_MAX_RECORD_BYTES};
use crate::formats::telemetry_dir::TelemetryPaths;
use crate::formats::validation::InputOptions;
use padstream_messages::topics::FilterName;

/// Why a launch file cannot be used; each variant names the file and the key.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The file could not be read.
    #[error("{file}: cannot read launch file: {source}")]
    Io {
        /// The launch file.
        file: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Not valid TOML, or an unknown, missing or mistyped key.
    #[error("{file}: {reason}")]
    Parse {
        /// The launch file.
        file: String,
        /// What the parser said, with line and column.
        reason: String,
    },
    /// A key has an unusable value.
    #[error("{file}: key `{key}`: {reason}")]
    Invalid {
        /// The launch file.
        file: String,
        /// Dotted key.
        key: String,
        /// Why.
        reason: String,
    },
}

/// How fast the replays send.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// As fast as the pipeline takes the data (lossless backpressure paces it).
    Max,
    /// This multiple of real time (1 = real time).
    Factor(f64),
}

/// Reads a speed given on the command line: `max` or a positive factor of real time.
pub fn parse_speed(text: &str) -> Result<Speed, String> {
    if text == "max" {
        return Ok(Speed::Max);
    }
    match text.parse::<f64>() {
        Ok(f) if f.is_finite() && f > 0.0 => Ok(Speed::Factor(f)),
        _ => Err(format!(
            "speed `{text}` is neither `max` nor a positive factor"
        )),
    }
}

/// Command-line overrides of the `[source]` input policy (`padstream launch`, `run`,
/// `estimate`, `noise` and every node take them).
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct InputArgs {
    /// What a bad record of a telemetry file does: `skip` (reject it with file:line and reason,
    /// count it, go on) or `fail` (stop at it).
    #[arg(long)]
    pub on_bad_record: Option<crate::formats::validation::OnBadRecord>,
    /// A gyro sample whose rate about any axis is above this is rejected, rad/s.
    #[arg(long)]
    pub max_rate: Option<f64>,
    /// A line of an input file longer than this many bytes is a bad record (default 65536).
    #[arg(long)]
    pub max_record_bytes: Option<usize>,
}

/// Checks a configured record limit: between [`MIN_MAX_RECORD_BYTES`] and
/// [`MAX_MAX_RECORD_BYTES`].
fn record_limit(bytes: usize) -> Result<usize, String> {
    if (MIN_MAX_RECORD_BYTES..=MAX_MAX_RECORD_BYTES).contains(&bytes) {
        Ok(bytes)
    } else {
        Err(format!(
            "{bytes} is not between {MIN_MAX_RECORD_BYTES} and {MAX_MAX_RECORD_BYTES} bytes"
        ))
    }
}

impl InputArgs {
    /// `base` with these overrides.
    pub fn apply(&self, base: InputOptions) -> Result<InputOptions, String> {
        let mut o = base;
        if let Some(p) = self.on_bad_record {
            o.on_bad_record = p;
        }
        if let Some(m) = self.max_rate {
            if !(m.is_finite() && m > 0.0) {
                return Err(format!("--max-rate {m} is not a positive rate in rad/s"));
            }
            o.max_rate_rad_s = m;
        }
        if let Some(b) = self.max_record_bytes {
            o.max_record_bytes = record_limit(b).map_err(|e| format!("--max-record-bytes {e}"))?;
        }
        Ok(o)
    }

    /// The same overrides as command-line arguments, for the nodes of a run.
    pub fn to_args(&self) -> Vec<String> {
        let mut a = Vec::new();
        if let Some(p) = self.on_bad_record {
            a.extend(["--on-bad-record".to_string(), p.name().to_string()]);
        }
        if let Some(m) = self.max_rate {
            a.extend(["--max-rate".to_string(), format!("{m:e}")]);
        }
        if let Some(b) = self.max_record_bytes {
            a.extend(["--max-record-bytes".to_string(), b.to_string()]);
        }
        a
    }
}

/// Where a run's telemetry comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// Simulated from a scenario file.
    Scenario(PathBuf),
    /// Read from telemetry files: `data = DIR` (gyro.csv, star.csv and, if present, truth.csv,
    /// starless.csv) or `gyro = FILE`, `star = FILE`.
    Files(TelemetryPaths),
    /// The sensor streams of a recording (`recording = FILE`), republished as recorded.
    Recording(PathBuf),
}

/// The kind of a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NodeKind {
    /// Publishes the gyro stream.
    GyroReplay,
    /// Publishes the star stream.
    StarReplay,
    /// The filter.
    Ekf,
    /// Finds starless intervals and asks the batch node to splice them.
    GapDetector,
    /// Buffers the streams and splices over gaps on request.
    Batch,
    /// Writes the attitude product.
    Product,
    /// Writes every topic of the run to one recording (`padstream replay` plays it back).
    Recorder,
    /// A program of the user's (`command`), in the role `role`: started, supervised and read
    /// like padstream's own nodes (messages/README.md, "What a plug-in filter must do").
    External,
}

/// What an external node stands in for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Role {
    /// The filter: takes the gyro and star streams, publishes `attitude/ekf` and
    /// `attitude/smoothed` and their ends, in place of the `ekf` node.
    Filter,
}

/// `a, b, c`: the nodes' names, for messages.
fn names(nodes: &[&NodeSpec]) -> String {
    let names: Vec<&str> = nodes.iter().map(|n| n.name.as_str()).collect();
    names.join(", ")
}

impl NodeSpec {
    /// Whether the node is one of the run's filters: the `ekf` node or an external one in that role.
    pub fn is_filter(&self) -> bool {
        self.kind == NodeKind::Ekf
            || (self.kind == NodeKind::External && self.role == Some(Role::Filter))
    }
}

/// What the launcher does when a node fails (exits non-zero, is killed, or stalls past
/// [`Supervision::stall_timeout_s`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Restart {
    /// A failed node fails the run.
    #[default]
    Never,
    /// The run is recovered (services/README.md, "Recovery"), at most
    /// [`NodeSpec::max_restarts`] times for this node; then it fails.
    OnFailure,
}

impl std::str::FromStr for Restart {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "never" => Ok(Restart::Never),
            "on-failure" => Ok(Restart::OnFailure),
            _ => Err(format!("`{s}` is not a restart policy (never, on-failure)")),
        }
    }
}

/// One node of the run.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeSpec {
    /// Unique name in the run.
    pub name: String,
    /// What it is.
    pub kind: NodeKind,
    /// Extra command-line arguments.
    #[serde(default)]
    pub args: Vec<String>,
    /// An external node's program and its arguments (`command = ["prog", "arg", …]`); an
    /// element starting with `./` or `../` is a path relative to the launch file, resolved when
    /// the file is loaded. The launcher appends its own arguments, as to its nodes.
    #[serde(default)]
    pub command: Vec<String>,
    /// An external node's role (`role = "filter"`).
    #[serde(default)]
    pub role: Option<Role>,
    /// Restart policy (`restart = "never" | "on-failure"`, default never).
    #[serde(default)]
    pub restart: Restart,
    /// How often this node's failure may be recovered before the run fails (default 3).
    #[serde(default = "default_max_restarts")]
    pub max_restarts: u32,
    /// Wall seconds between a failure and the recovery (default 1).
    #[serde(default = "default_restart_delay")]
    pub restart_delay: f64,
    /// A node whose loss must not end the run (a recorder): its failure is logged and listed
    /// in the summary, what it wrote is left marked incomplete, and the run goes on without
    /// it. It is never restarted.
    #[serde(default)]
    pub optional: bool,
}

fn default_max_restarts() -> u32 {
    3
}

fn default_restart_delay() -> f64 {
    1.0
}

/// How the launcher watches its nodes (`[supervision]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Supervision {
    /// Wall seconds a node may make no progress while its inputs wait (or send no health at
    /// all) before it counts as failed (`stall_timeout`, default 10). It is also how long a
    /// publisher waits for a full subscriber before it gives up naming it.
    pub stall_timeout_s: f64,
}

impl Default for Supervision {
    fn default() -> Self {
        Supervision {
            stall_timeout_s: 10.0,
        }
    }
}

#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawSupervision {
    stall_timeout: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSource {
    scenario: Option<PathBuf>,
    data: Option<PathBuf>,
    gyro: Option<PathBuf>,
    star: Option<PathBuf>,
    truth: Option<PathBuf>,
    recording: Option<PathBuf>,
    duration: Option<f64>,
    on_bad_record: Option<String>,
    max_rate: Option<f64>,
    max_record_bytes: Option<usize>,
}

/// The tuning a launch file asks for (`[filter]`): a tuning file and keys written inline,
/// laid over the source's base by [`crate::nodes::one_process::launch_tuning`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TuningSpec {
    /// `tuning = "FILE"`, resolved against the launch file's directory.
    pub file: Option<PathBuf>,
    /// Every other `FilterTuning` key of `[filter]`; they override the file's.
    pub keys: TuningKeys,
}

#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawGaps {
    threshold: Option<f64>,
    close_after: Option<u32>,
}

#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawSplice {
    method: Option<String>,
    pre_margin: Option<f64>,
    post_margin: Option<f64>,
    retention: Option<f64>,
    timeout: Option<f64>,
}

/// How starless intervals are found and spliced (`[gaps]`, `[splice]`); used when the run has
/// a gap-detector and a batch node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpliceConfig {
    /// Gap detection (`[gaps] threshold` s, default 10; `close_after` frames, default 1).
    pub gaps: crate::offline::GapSettings,
    /// The splice (`[splice] method` = rts15|rts6|batch15|batch6, `pre_margin`/`post_margin`
    /// s, default 1500 each).
    pub splice: crate::offline::SpliceSettings,
    /// Mission time the batch node keeps (`[splice] retention` s, default 3 orbits = 17400).
    pub retention_s: f64,
    /// The product gives up on a splice when its rows reach the gap's end + post margin +
    /// this (`[splice] timeout` s of mission time, default 1800).
    pub timeout_s: f64,
}

impl Default for SpliceConfig {
    fn default() -> Self {
        SpliceConfig {
            gaps: crate::offline::GapSettings::default(),
            splice: crate::offline::SpliceSettings::default(),
            retention_s: 17_400.0,
            timeout_s: 1800.0,
        }
    }
}

/// What the product says of itself (`[product]`): the AEM's `OBJECT_NAME` and `OBJECT_ID`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProductConfig {
    /// `OBJECT_NAME` (default `ICESAT`, the simulator's spacecraft).
    #[serde(default = "default_object_name")]
    pub object_name: String,
    /// `OBJECT_ID`, the international designator (default `2003-002A`, ICESat's).
    #[serde(default = "default_object_id")]
    pub object_id: String,
    /// The definitive product's smoother gives every row at least this much data after it, s
    /// of mission time (default 1500; [`crate::estimators::windowed`]).
    #[serde(default = "default_lag")]
    pub lag: f64,
    /// It releases rows in blocks of this many s of mission time (default 1500): a row leaves
    /// between `lag` and `lag + step` after its epoch, and the smoother's work is
    /// `(lag + step) / step` times a whole-span smoother's.
    #[serde(default = "default_lag")]
    pub step: f64,
    /// The filter node (by name) the products are built from, when a run has several filters
    /// side by side; after [`Launch::from_file`] always the name of one (the only one, when
    /// the file names none).
    #[serde(default)]
    pub primary: Option<String>,
    /// Also write the definitive product as `product.bin` (`padstream-attitude-bin/1`,
    /// little-endian records; [`crate::formats::attitude_bin`]): less than half the CSV's
    /// size, read without parsing text. Default false.
    #[serde(default)]
    pub binary: bool,
}

fn default_lag() -> f64 {
    crate::estimators::windowed::DEFAULT_LAG_S
}

fn default_object_name() -> String {
    "ICESAT".to_string()
}

fn default_object_id() -> String {
    "2003-002A".to_string()
}

impl Default for ProductConfig {
    fn default() -> Self {
        ProductConfig {
            object_name: default_object_name(),
            object_id: default_object_id(),
            lag: default_lag(),
            step: default_lag(),
            primary: None,
            binary: false,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum RawSpeed {
    Word(String),
    Number(f64),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLaunch {
    name: String,
    speed: RawSpeed,
    out: PathBuf,
    source: RawSource,
    #[serde(default)]
    filter: toml::Table,
    #[serde(default)]
    gaps: RawGaps,
    #[serde(default)]
    splice: RawSplice,
    #[serde(default)]
    product: ProductConfig,
    #[serde(default)]
    supervision: RawSupervision,
    #[serde(default)]
    node: Vec<NodeSpec>,
}

/// A checked launch file, paths resolved against its directory.
#[derive(Debug, Clone, PartialEq)]
pub struct Launch {
    /// The run's name.
    pub name: String,
    /// Replay speed.
    pub speed: Speed,
    /// Output directory.
    pub out: PathBuf,
    /// Telemetry source.
    pub source: Source,
    /// Mission seconds to simulate of a scenario source (`[source] duration`), in place of the
    /// scenario's own duration; e.g. a short run for a real-time benchmark.
    pub duration: Option<f64>,
    /// How the telemetry files' bad records are handled (`[source] on_bad_record` = skip|fail,
    /// `max_rate` rad/s, `max_record_bytes`).
    pub input: InputOptions,
    /// Filter states: 6 or 15.
    pub states: u8,
    /// Filter tuning asked for in `[filter]`.
    pub tuning: TuningSpec,
    /// Gap detection and splicing.
    pub splice: SpliceConfig,
    /// The product's object names.
    pub product: ProductConfig,
    /// How the nodes are watched.
    pub supervision: Supervision,
    /// The nodes.
    pub nodes: Vec<NodeSpec>,
    /// The launch file.
    pub file: PathBuf,
}

impl Launch {
    /// The run's filter nodes, in launch-file order, with their names (checked by
    /// [`Launch::from_file`]: each is a valid [`FilterName`]).
    pub fn filters(&self) -> Vec<(FilterName, &NodeSpec)> {
        self.nodes
            .iter()
            .filter(|n| n.is_filter())
            .filter_map(|n| FilterName::new(&n.name).ok().map(|f| (f, n)))
            .collect()
    }

    /// The filter the products are built from (`[product] primary`, or the only filter).
    pub fn primary_filter(&self) -> Option<(FilterName, &NodeSpec)> {
        let filters = self.filters();
        match &self.product.primary {
            Some(p) => filters.into_iter().find(|(f, _)| f.as_str() == p),
            None => filters.into_iter().next(),
        }
    }

    /// How files and summaries name the filter node `name`: `ekf15` (padstream's, with its
    /// states: `[filter] states` or its own `--states`), `external filter `name``.
    pub fn filter_label(&self, name: &str) -> String {
        let Some(node) = self.nodes.iter().find(|n| n.name == name) else {
            return format!("filter `{name}`");
        };
        if node.kind != NodeKind::Ekf {
            return format!("external filter `{name}`");
        }
        let states = node
            .args
            .windows(2)
            .find(|w| w[0] == "--states")
            .map_or(self.states.to_string(), |w| w[1].clone());
        format!("ekf{states}")
    }

    /// Whether the definitive product comes from padstream's windowed smoother: the primary
    /// filter is padstream's `ekf`, which hosts it. A plug-in's product is its own rows,
    /// spliced.
    pub fn smoothes(&self) -> bool {
        self.primary_filter()
            .is_some_and(|(_, n)| n.kind == NodeKind::Ekf)
    }

    /// Whether the run splices: it has a gap-detector and a batch node.
    pub fn splices(&self) -> bool {
        let has = |k: NodeKind| self.nodes.iter().any(|n| n.kind == k);
        has(NodeKind::GapDetector) && has(NodeKind::Batch)
    }

    /// Reads and checks a launch file.
    pub fn from_file(path: &Path) -> Result<Launch, LaunchError> {
        let limit = crate::formats::bounded_read::SMALL_FILE_LIMIT;
        let text =
            crate::formats::bounded_read::read_small_text(path, limit).map_err(|source| {
                LaunchError::Io {
                    file: path.display().to_string(),
                    source,
                }
            })?;
        Launch::from_text(&text, path)
    }

    /// Checks the text of a launch file; `path` names it and its directory is the one its
    /// relative paths are resolved against (nothing is read from it).
    pub fn from_text(text: &str, path: &Path) -> Result<Launch, LaunchError> {
        let file = path.display().to_string();
        let raw: RawLaunch = toml::from_str(text).map_err(|e| LaunchError::Parse {
            file: file.clone(),
            reason: e.to_string().trim_end().to_string(),
        })?;
        let invalid = |key: &str, reason: String| LaunchError::Invalid {
            file: file.clone(),
            key: key.to_string(),
            reason,
        };
        let speed = match raw.speed {
            RawSpeed::Word(w) if w == "max" => Speed::Max,
            RawSpeed::Word(w) => {
                return Err(invalid(
                    "speed",
                    format!("`{w}` is neither `max` nor a number"),
                ));
            }
            RawSpeed::Number(f) if f.is_finite() && f > 0.0 => Speed::Factor(f),
            RawSpeed::Number(f) => {
                return Err(invalid("speed", format!("{f} is not a positive factor")));
            }
        };
        let base = path.parent().unwrap_or(Path::new("."));
        let r = &raw.source;
        let source = match (&r.scenario, &r.data, &r.gyro, &r.star, &r.recording) {
            (Some(s), None, None, None, None) => Source::Scenario(base.join(s)),
            (None, Some(d), None, None, None) => {
                Source::Files(TelemetryPaths::of_dir(&base.join(d)))
            }
            (None, None, Some(g), Some(st), None) => Source::Files(TelemetryPaths {
                gyro: base.join(g),
                star: base.join(st),
                truth: r.truth.as_ref().map(|t| base.join(t)),
                starless: None,
            }),
            (None, None, None, None, Some(rec)) => Source::Recording(base.join(rec)),
            _ => {
                return Err(invalid(
                    "source",
                    "give exactly one of `scenario`, `data`, `recording` or the pair `gyro`, \
                     `star`"
                        .into(),
                ));
            }
        };
        if r.truth.is_some() && r.gyro.is_none() {
            return Err(invalid(
                "source.truth",
                "a truth file goes with `gyro` and `star` files".into(),
            ));
        }
        let mut input = InputOptions::default();
        if let Some(p) = &r.on_bad_record {
            input.on_bad_record = p.parse().map_err(|e| invalid("source.on_bad_record", e))?;
        }
        if let Some(m) = r.max_rate {
            if !(m.is_finite() && m > 0.0) {
                return Err(invalid(
                    "source.max_rate",
                    format!("{m} is not a positive rate in rad/s"),
                ));
            }
            input.max_rate_rad_s = m;
        }
        if let Some(b) = r.max_record_bytes {
            input.max_record_bytes =
                record_limit(b).map_err(|e| invalid("source.max_record_bytes", e))?;
        }
        let duration = raw.source.duration;
        if let Some(d) = duration {
            if !(d.is_finite() && d > 0.0) {
                return Err(invalid(
                    "source.duration",
                    format!("{d} is not a positive number of seconds"),
                ));
            }
            if !matches!(source, Source::Scenario(_)) {
                return Err(invalid(
                    "source.duration",
                    "only a scenario source has a duration to override".into(),
                ));
            }
        }
        let positive = |key: &str, v: Option<f64>, default: f64| match v {
            None => Ok(default),
            Some(x) if x.is_finite() && x > 0.0 => Ok(x),
            Some(x) => Err(invalid(
                key,
                format!("{x} is not a positive number of seconds"),
            )),
        };
        let mut splice = SpliceConfig::default();
        splice.gaps.threshold_ns =
            (positive("gaps.threshold", raw.gaps.threshold, 10.0)? * 1e9) as i64;
        splice.gaps.close_after = match raw.gaps.close_after {
            None => 1,
            Some(0) => return Err(invalid("gaps.close_after", "must be at least 1".into())),
            Some(n) => n,
        };
        if let Some(m) = &raw.splice.method {
            let method: crate::offline::Method =
                m.parse().map_err(|e: String| invalid("splice.method", e))?;
            if !method.splices() {
                return Err(invalid(
                    "splice.method",
                    format!("`{m}` does not splice (rts15, rts6, batch15, batch6)"),
                ));
            }
            splice.splice.method = method;
        }
        splice.splice.pre_margin_s = positive("splice.pre_margin", raw.splice.pre_margin, 1500.0)?;
        splice.splice.post_margin_s =
            positive("splice.post_margin", raw.splice.post_margin, 1500.0)?;
        splice.splice.gap_threshold_s = splice.gaps.threshold_ns as f64 * 1e-9;
        splice.retention_s = positive("splice.retention", raw.splice.retention, 17_400.0)?;
        splice.timeout_s = positive("splice.timeout", raw.splice.timeout, 1800.0)?;
        let mut filter = raw.filter;
        let states = match filter.remove("states") {
            None => 15,
            Some(toml::Value::Integer(n @ (6 | 15))) => n as u8,
            Some(v) => return Err(invalid("filter.states", format!("{v} is not 6 or 15"))),
        };
        let tuning_file = match filter.remove("tuning") {
            None => None,
            Some(toml::Value::String(f)) if !f.is_empty() => Some(base.join(f)),
            Some(v) => {
                return Err(invalid(
                    "filter.tuning",
                    format!("{v} is not the path of a tuning file"),
                ));
            }
        };
        let keys = TuningKeys::from_text(&toml::to_string(&filter).unwrap_or_default(), "")
            .map_err(|e| match e {
                TuningError::Invalid { key, reason, .. } => {
                    invalid(&format!("filter.{key}"), reason)
                }
                TuningError::Parse { reason, .. } => invalid("filter", reason),
                e @ TuningError::Io { .. } => invalid("filter", e.to_string()),
            })?;
        for (i, n) in raw.node.iter().enumerate() {
            if raw.node[..i].iter().any(|m| m.name == n.name) {
                return Err(invalid(
                    &format!("node[{i}].name"),
                    format!("`{}` is used twice", n.name),
                ));
            }
        }
        for (i, n) in raw.node.iter().enumerate() {
            // Names end up in process arguments, bus port names and JSON lines.
            let plain = |b: u8| b.is_ascii_alphanumeric() || b"-_.".contains(&b);
            if n.name.is_empty() || n.name.len() > 32 || !n.name.bytes().all(plain) {
                return Err(invalid(
                    &format!("node[{i}].name"),
                    format!(
                        "`{}` is not 1 to 32 characters of A-Z a-z 0-9 - _ .",
                        n.name.escape_debug()
                    ),
                ));
            }
            if n.max_restarts > 100 {
                return Err(invalid(
                    &format!("node[{i}].max_restarts"),
                    format!("{} is more than 100", n.max_restarts),
                ));
            }
            if !(n.restart_delay.is_finite() && (0.0..=600.0).contains(&n.restart_delay)) {
                return Err(invalid(
                    &format!("node[{i}].restart_delay"),
                    format!("{} is not between 0 and 600 s", n.restart_delay),
                ));
            }
            let external = n.kind == NodeKind::External;
            if external && (n.command.is_empty() || n.command[0].is_empty()) {
                return Err(invalid(
                    &format!("node[{i}].command"),
                    "an external node needs `command = [\"program\", …]`".into(),
                ));
            }
            if external && n.role.is_none() {
                return Err(invalid(
                    &format!("node[{i}].role"),
                    "an external node needs a role (`role = \"filter\"`)".into(),
                ));
            }
            if !external && (!n.command.is_empty() || n.role.is_some()) {
                return Err(invalid(
                    &format!("node[{i}].command"),
                    format!(
                        "only an external node has a command and a role; `{}` is padstream's own",
                        n.name
                    ),
                ));
            }
            if n.optional && n.kind != NodeKind::Recorder && !n.is_filter() {
                return Err(invalid(
                    &format!("node[{i}].optional"),
                    format!(
                        "only a recorder or a filter may be optional: the product needs `{}`",
                        n.name
                    ),
                ));
            }
        }
        for (key, v) in [
            ("product.lag", raw.product.lag),
            ("product.step", raw.product.step),
        ] {
            if !(v.is_finite() && (1.0..=86_400.0).contains(&v)) {
                return Err(invalid(key, format!("{v} is not between 1 and 86400 s")));
            }
        }
        let stall_timeout_s = match raw.supervision.stall_timeout {
            None => 10.0,
            Some(t) if t.is_finite() && (1.0..=3600.0).contains(&t) => t,
            Some(t) => {
                return Err(invalid(
                    "supervision.stall_timeout",
                    format!("{t} is not between 1 and 3600 s"),
                ));
            }
        };
        let count = |k: NodeKind| raw.node.iter().filter(|n| n.kind == k).count();
        // A run that cannot end in a product is refused now, not when it has run to the end.
        for (kind, name, role) in [
            (
                NodeKind::GyroReplay,
                "gyro-replay",
                "publishes the gyro stream",
            ),
            (
                NodeKind::StarReplay,
                "star-replay",
                "publishes the star stream",
            ),
            (NodeKind::Product, "product", "writes the product"),
        ] {
            match count(kind) {
                1 => {}
                0 => {
                    return Err(invalid(
                        "node",
                        format!("no `{name}` node: the run needs one (it {role})"),
                    ));
                }
                n => {
                    return Err(invalid(
                        "node",
                        format!("{n} `{name}` nodes: a run has exactly one (it {role})"),
                    ));
                }
            }
        }
        let mut product = raw.product;
        let filters: Vec<&NodeSpec> = raw.node.iter().filter(|n| n.is_filter()).collect();
        if filters.is_empty() {
            return Err(invalid(
                "node",
                "no filter node: the run needs one (it makes the attitude estimates: an `ekf` \
                 node, or an `external` node with `role = \"filter\"`)"
                    .into(),
            ));
        }
        for n in &filters {
            if let Err(e) = FilterName::new(&n.name) {
                return Err(invalid("node.name", e.to_string()));
            }
        }
        match &product.primary {
            Some(p) if !filters.iter().any(|n| &n.name == p) => {
                return Err(invalid(
                    "product.primary",
                    format!(
                        "`{p}` is not a filter node of this run (filters: {})",
                        names(&filters)
                    ),
                ));
            }
            Some(_) => {}
            None if filters.len() > 1 => {
                return Err(invalid(
                    "product.primary",
                    format!(
                        "the run has {} filters ({}): name the one the products are built from",
                        filters.len(),
                        names(&filters)
                    ),
                ));
            }
            None => product.primary = Some(filters[0].name.clone()),
        }
        // The primary ekf hosts the definitive product's smoother: without it there is none.
        if let Some(n) = filters.iter().find(|n| {
            n.optional && n.kind == NodeKind::Ekf && product.primary.as_ref() == Some(&n.name)
        }) {
            return Err(invalid(
                "node.optional",
                format!(
                    "`{}` is the primary filter and hosts the definitive product's smoother: it \
                     cannot be optional",
                    n.name
                ),
            ));
        }
        for (kind, name) in [
            (NodeKind::GapDetector, "gap-detector"),
            (NodeKind::Batch, "batch"),
            (NodeKind::Recorder, "recorder"),
        ] {
            if count(kind) > 1 {
                return Err(invalid(
                    "node",
                    format!("{} `{name}` nodes: a run has at most one", count(kind)),
                ));
            }
        }
        let has = |k: NodeKind| count(k) > 0;
        if has(NodeKind::GapDetector) != has(NodeKind::Batch) {
            return Err(invalid(
                "node",
                "a gap-detector node and a batch node go together (one asks, the other splices)"
                    .into(),
            ));
        }
        Ok(Launch {
            name: raw.name,
            speed,
            out: raw.out,
            source,
            duration,
            input,
            states,
            tuning: TuningSpec {
                file: tuning_file,
                keys,
            },
            splice,
            product,
            supervision: Supervision { stall_timeout_s },
            nodes: raw
                .node
                .into_iter()
                .map(|mut n| {
                    for part in &mut n.command {
                        if let Some(rest) = part.strip_prefix("./") {
                            *part = base.join(rest).display().to_string();
                        } else if part.starts_with("../") {
                            *part = base.join(&*part).display().to_string();
                        }
                    }
                    n
                })
                .collect(),
            file: path.to_path_buf(),
        })
    }
}

/// `text`, a launch file, with its `[filter]` tuning replaced by every key of `tuning` written
/// inline and no tuning file: what a recorder stores, so that a replay of the recording filters
/// with the recorded run's tuning wherever its scenario or tuning file went.
pub fn pin_tuning(text: &str, tuning: &FilterTuning) -> Result<String, String> {
    let mut table: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
    let mut filter =
        toml::Table::try_from(TuningKeys::all_of(tuning)).map_err(|e| e.to_string())?;
    if let Some(states) = table.get("filter").and_then(|f| f.get("states")).cloned() {
        filter.insert("states".into(), states);
    }
    table.insert("filter".into(), toml::Value::Table(filter));
    toml::to_string(&table).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The nodes every run needs (a product needs a filter fed by both streams).
    const NODES: &str = "[[node]]\nname = \"g\"\nkind = \"gyro-replay\"\n\
        [[node]]\nname = \"s\"\nkind = \"star-replay\"\n\
        [[node]]\nname = \"e\"\nkind = \"ekf\"\n\
        [[node]]\nname = \"p\"\nkind = \"product\"\n";

    /// A minimal launch file: further tables and `[source]` keys can be appended to it (its
    /// nodes come at the end of the text that [`parse`] is given).
    const GOOD: &str =
        "name = \"t\"\nspeed = \"max\"\nout = \"o\"\n[source]\nscenario = \"s.toml\"\n";

    fn parse(text: &str) -> Result<Launch, LaunchError> {
        Launch::from_text(&format!("{text}\n{NODES}"), Path::new("dir/x.toml"))
    }

    #[test]
    fn a_run_that_cannot_make_a_product_is_refused() {
        let bare = |text: &str| {
            Launch::from_text(text, Path::new("x.toml"))
                .unwrap_err()
                .to_string()
        };
        let e = bare(GOOD);
        assert_eq!(
            e,
            "x.toml: key `node`: no `gyro-replay` node: the run needs one (it publishes the \
             gyro stream)"
        );
        let e = bare(&format!(
            "{GOOD}{}",
            NODES.replace("kind = \"product\"", "kind = \"recorder\"")
        ));
        assert!(e.contains("no `product` node"), "{e}");
        let two = format!("{NODES}[[node]]\nname = \"e2\"\nkind = \"ekf\"\n");
        let e = bare(&format!("{GOOD}{two}"));
        assert!(
            e.contains("key `product.primary`: the run has 2 filters (e, e2): name the one"),
            "{e}"
        );
        let e = bare(&format!("{GOOD}[product]\nprimary = \"g\"\n{two}"));
        assert!(
            e.contains("`g` is not a filter node of this run (filters: e, e2)"),
            "{e}"
        );
        let side = Launch::from_text(
            &format!("{GOOD}[product]\nprimary = \"e2\"\n{two}"),
            Path::new("x.toml"),
        )
        .unwrap();
        let names: Vec<String> = side.filters().iter().map(|(f, _)| f.to_string()).collect();
        assert_eq!(names, ["e", "e2"]);
        assert_eq!(
            side.primary_filter().map(|(f, _)| f.to_string()).as_deref(),
            Some("e2")
        );
        assert!(side.smoothes());
        let e = bare(&format!("{GOOD}{}", NODES.replace("\"e\"", "\"smoothed\"")));
        assert!(e.contains("filter name `smoothed` is reserved"), "{e}");
        let e = bare(&format!(
            "{GOOD}{NODES}[[node]]\nname = \"r1\"\nkind = \"recorder\"\n\
             [[node]]\nname = \"r2\"\nkind = \"recorder\"\n"
        ));
        assert!(
            e.contains("2 `recorder` nodes: a run has at most one"),
            "{e}"
        );
        assert!(parse(GOOD).is_ok());
    }

    #[test]
    fn launch_files_are_checked() {
        let l = parse(GOOD).unwrap();
        assert_eq!(l.speed, Speed::Max);
        assert_eq!(l.states, 15);
        assert!(matches!(&l.source, Source::Scenario(p) if p.ends_with("s.toml")));
        let e = parse(&GOOD.replace("\"max\"", "\"fast\""))
            .unwrap_err()
            .to_string();
        assert!(e.contains("key `speed`") && e.contains("`fast`"), "{e}");
        let e = parse(&GOOD.replace("\"max\"", "-2"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a positive factor"), "{e}");
        let e = parse(&(GOOD.to_string() + "data = \"d\"\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("exactly one"), "{e}");
        let short = parse(&(GOOD.to_string() + "duration = 300.0\n")).unwrap();
        assert_eq!(short.duration, Some(300.0));
        let e = parse(&(GOOD.to_string() + "duration = -1.0\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("source.duration"), "{e}");
        let spl = parse(
            &(GOOD.to_string()
                + "[splice]\nmethod = \"batch6\"\nretention = 9000.0\n[gaps]\nclose_after = 3\n"),
        )
        .unwrap();
        assert_eq!(spl.splice.splice.method, crate::offline::Method::Batch6);
        assert_eq!(spl.splice.retention_s, 9000.0);
        assert_eq!(spl.splice.gaps.close_after, 3);
        let e = parse(&(GOOD.to_string() + "[splice]\nmethod = \"ekf15\"\n"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("splice.method") && e.contains("does not splice"),
            "{e}"
        );
        let e = parse(&GOOD.replace("out =", "ouput ="))
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown field `ouput`"), "{e}");
        let e = parse(&(GOOD.to_string() + "[filter]\nstates = 9\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("filter.states"), "{e}");
        for (filter, says) in [
            (
                "[filter.noise]\nangle_random_walk = -1.0\n",
                "key `filter.noise.angle_random_walk`: -1 is not positive",
            ),
            (
                "[filter]\nscale_factor_wlak = 1e-9\n",
                "`scale_factor_wlak`",
            ),
            (
                "[filter]\ntuning = 3\n",
                "key `filter.tuning`: 3 is not the path",
            ),
        ] {
            let e = parse(&(GOOD.to_string() + filter)).unwrap_err().to_string();
            assert!(e.contains(says), "{e}");
        }
        let l = parse(
            &(GOOD.to_string()
                + "[filter]\nstates = 6\ntuning = \"t/k.toml\"\ninitial_attitude_sigma = 1e-5\n"),
        )
        .unwrap();
        assert_eq!(l.states, 6);
        assert!(l.tuning.file.as_ref().unwrap().ends_with("t/k.toml"));
        assert_eq!(l.tuning.keys.given(), vec!["initial_attitude_sigma"]);
        let lonely = GOOD.to_string() + "[[node]]\nname = \"gd\"\nkind = \"gap-detector\"\n";
        let e = parse(&lonely).unwrap_err().to_string();
        assert!(e.contains("go together"), "{e}");
        let node = |extra: &str| {
            GOOD.to_string() + "[[node]]\nname = \"r\"\nkind = \"recorder\"\n" + extra
        };
        let r = parse(&node("")).unwrap();
        let n = &r.nodes[0];
        assert_eq!(
            (n.restart, n.max_restarts, n.restart_delay, n.optional),
            (Restart::Never, 3, 1.0, false)
        );
        assert_eq!(r.supervision.stall_timeout_s, 10.0);
        let r = parse(&node(
            "restart = \"on-failure\"\nmax_restarts = 5\nrestart_delay = 0.5\noptional = true\n",
        ))
        .unwrap();
        let n = &r.nodes[0];
        assert_eq!(
            (n.restart, n.max_restarts, n.restart_delay, n.optional),
            (Restart::OnFailure, 5, 0.5, true)
        );
        for (extra, key) in [
            ("restart = \"always\"\n", "unknown variant `always`"),
            ("max_restarts = 101\n", "node[0].max_restarts"),
            ("restart_delay = -1.0\n", "node[0].restart_delay"),
        ] {
            let e = parse(&node(extra)).unwrap_err().to_string();
            assert!(e.contains(key), "{extra}: {e}");
        }
        let e = parse(
            &(GOOD.to_string()
                + "[[node]]\nname = \"d\"\nkind = \"gap-detector\"\noptional = true\n"),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("only a recorder or a filter may be optional"),
            "{e}"
        );
        // A filter beside the primary may be optional; the primary ekf (the smoother's host)
        // may not.
        let beside = "[[node]]\nname = \"e9\"\nkind = \"ekf\"\noptional = true\n";
        assert!(parse(&format!("{GOOD}[product]\nprimary = \"e\"\n{beside}")).is_ok());
        let e = parse(&format!("{GOOD}[product]\nprimary = \"e9\"\n{beside}"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("`e9` is the primary filter and hosts"), "{e}");
        let e = parse(&(GOOD.to_string() + "[[node]]\nname = \"a\\\"b\"\nkind = \"ekf\"\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("node[0].name"), "{e}");
        let e = parse(&(GOOD.to_string() + "[supervision]\nstall_timeout = 0.5\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("supervision.stall_timeout"), "{e}");
        assert_eq!("on-failure".parse::<Restart>(), Ok(Restart::OnFailure));
        assert!("sometimes".parse::<Restart>().is_err());
        let twice = GOOD.to_string()
            + "[[node]]\nname = \"a\"\nkind = \"ekf\"\n[[node]]\nname = \"a\"\nkind = \"product\"\n";
        assert!(
            parse(&twice)
                .unwrap_err()
                .to_string()
                .contains("used twice")
        );
    }
}
