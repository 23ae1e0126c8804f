//! Launch files: which nodes a run has, where its data come from, how fast it runs, where its
//! output goes. `padstream run --offline` executes one in a single process; the launcher of the
//! bus pipeline starts the same nodes as processes.
//!
//! ```toml
//! name = "default"
//! speed = "max"                 # or a factor of real time, e.g. 1 or 100
//! out = "out/default"
//! [source]
//! scenario = "scenarios/starless_800.toml"   # relative to the launch file; or data = "DIR"
//! # duration = 300.0          # optional: simulate this many s instead of the scenario's own
//! [filter]
//! states = 15                   # 6 or 15
//! [[node]]
//! name = "ekf"
//! kind = "ekf"                  # gyro-replay, star-replay, ekf, product
//! restart = "never"
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;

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

/// Where a run's telemetry comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// Simulated from a scenario file.
    Scenario(PathBuf),
    /// Read from a telemetry directory (gyro.csv, star.csv).
    Data(PathBuf),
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
    /// Writes the attitude product.
    Product,
}

/// What to do when a node dies (only `never` for now).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Restart {
    /// A dead node fails the run.
    #[default]
    Never,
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
    /// Restart policy.
    #[serde(default)]
    pub restart: Restart,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSource {
    scenario: Option<PathBuf>,
    data: Option<PathBuf>,
    duration: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFilter {
    #[serde(default = "default_states")]
    states: u8,
}

fn default_states() -> u8 {
    15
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
    filter: Option<RawFilter>,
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
    /// Filter states: 6 or 15.
    pub states: u8,
    /// The nodes.
    pub nodes: Vec<NodeSpec>,
    /// The launch file.
    pub file: PathBuf,
}

impl Launch {
    /// Reads and checks a launch file.
    pub fn from_file(path: &Path) -> Result<Launch, LaunchError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| LaunchError::Io {
            file: file.clone(),
            source,
        })?;
        let raw: RawLaunch = toml::from_str(&text).map_err(|e| LaunchError::Parse {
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
        let source = match (raw.source.scenario, raw.source.data) {
            (Some(s), None) => Source::Scenario(base.join(s)),
            (None, Some(d)) => Source::Data(base.join(d)),
            _ => {
                return Err(invalid(
                    "source",
                    "give exactly one of `scenario` and `data`".into(),
                ));
            }
        };
        let duration = raw.source.duration;
        if let Some(d) = duration {
            if !(d.is_finite() && d > 0.0) {
                return Err(invalid(
                    "source.duration",
                    format!("{d} is not a positive number of seconds"),
                ));
            }
            if matches!(source, Source::Data(_)) {
                return Err(invalid(
                    "source.duration",
                    "only a scenario source has a duration to override".into(),
                ));
            }
        }
        let states = raw.filter.map_or(15, |f| f.states);
        if states != 6 && states != 15 {
            return Err(invalid("filter.states", format!("{states} is not 6 or 15")));
        }
        for (i, n) in raw.node.iter().enumerate() {
            if raw.node[..i].iter().any(|m| m.name == n.name) {
                return Err(invalid(
                    &format!("node[{i}].name"),
                    format!("`{}` is used twice", n.name),
                ));
            }
        }
        Ok(Launch {
            name: raw.name,
            speed,
            out: raw.out,
            source,
            duration,
            states,
            nodes: raw.node,
            file: path.to_path_buf(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Launch, LaunchError> {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.toml");
        std::fs::write(&p, text).unwrap();
        Launch::from_file(&p)
    }

    const GOOD: &str =
        "name = \"t\"\nspeed = \"max\"\nout = \"o\"\n[source]\nscenario = \"s.toml\"\n";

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
        let e = parse(&GOOD.replace("out =", "ouput ="))
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown field `ouput`"), "{e}");
        let e = parse(&(GOOD.to_string() + "[filter]\nstates = 9\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("filter.states"), "{e}");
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
