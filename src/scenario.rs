//! Scenario files: the TOML description of a simulated run, checked before anything runs.
//!
//! Every key is in SI units (s, rad, rad/s; noise in the vocabulary of [`GyroNoise`]). Unknown
//! keys, NaN/Inf, negative sigmas, gaps that end before they start and the like are rejected
//! with an error naming the file, the key and the reason ([`ScenarioError`]). The format is
//! documented in `docs/formats.md`; `launch/scenarios/` holds the dissertation's set-ups.

use std::path::Path;

use nalgebra::Vector3;
use padstream_messages::StarStatus;
use serde::{Deserialize, Serialize};

use crate::gyro_model::{GyroCalibration, GyroNoise};
use crate::sim::SimConfig;
use crate::sim::body_motion::{AxisSlew, Jitter, JitterMode};
use crate::sim::orbit::{AngleOscillation, OrbitConfig, OrbitMotion};
use crate::sim::truth::TruthModel;
use crate::telemetry::StarlessInterval;
use crate::time::MissionTime;

/// The built-in default scenario (`launch/scenarios/nominal.toml`).
pub const DEFAULT_SCENARIO_TOML: &str = include_str!("../launch/scenarios/nominal.toml");

/// Name under which the built-in default is reported in errors and file headers.
pub const DEFAULT_SCENARIO_NAME: &str = "<built-in nominal.toml>";

/// Most gyro samples one scenario may ask for (about 3 years at 10 Hz): a guard against a
/// mistyped duration, not a limit of the simulator, which streams.
pub const MAX_EPOCHS: i64 = 1_000_000_000;

/// Why a scenario cannot be used. Each variant names the file; parse and validation errors
/// also name the key.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: cannot read scenario: {source}")]
    Io {
        /// The scenario file.
        file: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The text is not valid TOML, or a key is unknown, missing or has the wrong type.
    #[error("{file}: {}{reason}", key_prefix(.key))]
    Parse {
        /// The scenario file.
        file: String,
        /// Dotted path of the key (empty for a syntax error outside any key).
        key: String,
        /// What the parser said, with line and column.
        reason: String,
    },
    /// A key has a value the simulator cannot use.
    #[error("{file}: key `{key}`: {reason}")]
    Invalid {
        /// The scenario file.
        file: String,
        /// Dotted path of the key, e.g. `starless[1].end`.
        key: String,
        /// Why the value is rejected.
        reason: String,
    },
}

fn key_prefix(key: &str) -> String {
    if key.is_empty() {
        String::new()
    } else {
        format!("key `{key}`: ")
    }
}

/// A simulated run: orbit, maneuvers, gyro and star-tracker models, starless intervals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name, written into the telemetry file headers.
    pub name: String,
    /// What the scenario reproduces (free text).
    #[serde(default)]
    pub description: String,
    /// Seed of every random stream.
    pub seed: u64,
    /// Simulated span from mission time 0, s.
    pub duration: f64,
    /// Calendar label of mission time 0, ISO-8601 `YYYY-MM-DDTHH:MM:SS[.fff]`, TAI.
    #[serde(default = "default_epoch")]
    pub epoch: String,
    /// The nominal orbit.
    pub orbit: OrbitConfig,
    /// The gyro.
    pub gyro: GyroConfig,
    /// The star tracker.
    pub star: StarConfig,
    /// Intervals in which the star tracker is blind.
    #[serde(default)]
    pub starless: Vec<StarlessConfig>,
    /// Maneuvers, applied in order of start time.
    #[serde(default)]
    pub maneuver: Vec<ManeuverConfig>,
    /// Optional jitter (the dissertation's 1 Hz solar-array motion).
    #[serde(default)]
    pub jitter: Option<JitterConfig>,
    /// Where the scenario came from, for error messages.
    #[serde(skip)]
    pub origin: String,
}

fn default_epoch() -> String {
    "2003-10-01T00:00:00".to_string()
}

/// `[gyro]`: sampling and the error model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GyroConfig {
    /// Sample interval, s (10 Hz: 0.1); a whole number of nanoseconds.
    pub period: f64,
    /// Systematic errors (absent: none).
    #[serde(default)]
    pub errors: GyroErrorsConfig,
    /// Random noise (absent: none).
    #[serde(default)]
    pub noise: GyroNoise,
}

/// `[gyro.errors]`: bias, scale factors, misalignments.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GyroErrorsConfig {
    /// Initial bias per body axis, rad/s.
    pub bias: [f64; 3],
    /// Scale factor errors `[kx, ky, kz]`, dimensionless.
    pub scale_factor: [f64; 3],
    /// Misalignments `[mxy, mxz, myx, myz, mzx, mzy]`, dimensionless.
    pub misalignment: [f64; 6],
}

impl GyroErrorsConfig {
    /// The model's form of these errors.
    pub fn calibration(&self) -> GyroCalibration {
        GyroCalibration {
            bias: Vector3::from(self.bias),
            scale_factor: Vector3::from(self.scale_factor),
            misalignment: self.misalignment,
        }
    }
}

/// `[star]`: the star tracker.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StarConfig {
    /// Frame interval, s (1 Hz: 1.0); at least the gyro interval.
    pub period: f64,
    /// Measurement 1-sigma about body x, y, z (roll, pitch, boresight), rad.
    pub sigma: [f64; 3],
    /// Probability that a frame is not delivered at all (a dropout), per frame.
    #[serde(default)]
    pub dropout_probability: f64,
}

/// Why the tracker is blind in a `[[starless]]` interval.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StarlessCause {
    /// Sun in or near the field of view.
    Sun,
    /// Moon in or near the field of view.
    Moon,
    /// Too few identifiable stars.
    NoStars,
}

impl StarlessCause {
    /// The frame status this cause produces.
    pub fn status(self) -> StarStatus {
        match self {
            StarlessCause::Sun => StarStatus::Sun,
            StarlessCause::Moon => StarStatus::Moon,
            StarlessCause::NoStars => StarStatus::NoStars,
        }
    }
}

/// `[[starless]]`: frames with `start <= t < end` are sent flagged blind.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StarlessConfig {
    /// Start, s of mission time.
    pub start: f64,
    /// End (exclusive), s of mission time.
    pub end: f64,
    /// Why the tracker is blind.
    pub cause: StarlessCause,
}

/// `[[maneuver]]`, selected by `kind`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ManeuverConfig {
    /// A sinusoidal offset on an orbit angle (the §6.3 high slew is two of them; the RTW-like
    /// scan is Hann-windowed ones).
    OrbitOscillation(AngleOscillation),
    /// A constant-rate slew about one body axis with raised-cosine ramps (§6.3.3).
    AxisSlew(AxisSlew),
}

/// `[jitter]`: `φ(t) = amplitude sin(2π frequency t)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JitterConfig {
    /// Hz.
    pub frequency: f64,
    /// Rotation-vector amplitude per body axis, rad.
    pub amplitude: [f64; 3],
    /// `gyro_only` (the dissertation's set-up) or `body`.
    #[serde(default)]
    pub mode: JitterMode,
}

/// A rejected value: where and why (the file is added by the caller).
struct Problem {
    key: String,
    reason: String,
}

type Check = Result<(), Problem>;

fn problem(key: impl Into<String>, reason: impl Into<String>) -> Problem {
    Problem {
        key: key.into(),
        reason: reason.into(),
    }
}

fn finite(key: &str, v: f64) -> Check {
    if v.is_finite() {
        Ok(())
    } else {
        Err(problem(key, format!("must be a finite number, got {v}")))
    }
}

fn non_negative(key: &str, v: f64) -> Check {
    finite(key, v)?;
    if v < 0.0 {
        return Err(problem(key, format!("must not be negative, got {v}")));
    }
    Ok(())
}

fn positive(key: &str, v: f64) -> Check {
    finite(key, v)?;
    if v <= 0.0 {
        return Err(problem(key, format!("must be positive, got {v}")));
    }
    Ok(())
}

fn each(key: &str, values: &[f64], check: fn(&str, f64) -> Check) -> Check {
    values
        .iter()
        .enumerate()
        .try_for_each(|(i, &v)| check(&format!("{key}[{i}]"), v))
}

/// Integer nanoseconds of a checked, finite time in seconds.
fn ns(secs: f64) -> i64 {
    MissionTime::from_secs_f64(secs).map_or(i64::MAX, MissionTime::ns)
}

/// Sample periods are exact in integer nanoseconds, so epochs never drift.
fn whole_ns(key: &str, secs: f64) -> Check {
    let ns = secs * 1e9;
    if (ns - ns.round()).abs() > 1e-6 * ns.max(1.0) {
        return Err(problem(
            key,
            format!("{secs} s is not a whole number of nanoseconds"),
        ));
    }
    Ok(())
}

/// `YYYY-MM-DDTHH:MM:SS` with an optional fraction, fields in range. No `Z`: that designates
/// UTC, and mission time is TAI.
fn check_epoch(text: &str) -> Check {
    if text.ends_with('Z') {
        return Err(problem(
            "epoch",
            format!("`{text}`: the epoch is TAI, but `Z` designates UTC; drop the `Z`"),
        ));
    }
    let bad = || {
        problem(
            "epoch",
            format!("must be ISO-8601 `YYYY-MM-DDTHH:MM:SS[.fff]` (TAI), got `{text}`"),
        )
    };
    let (main, frac) = text.split_once('.').unwrap_or((text, "0"));
    let b = main.as_bytes();
    let digits = |r: std::ops::Range<usize>| -> Option<u32> {
        let s = main.get(r)?;
        s.bytes()
            .all(|c| c.is_ascii_digit())
            .then(|| s.parse().ok())?
    };
    if b.len() != 19 || b[4] != b'-' || b[7] != b'-' || b[10] != b'T' {
        return Err(bad());
    }
    let frac_ok = !frac.is_empty() && frac.bytes().all(|c| c.is_ascii_digit());
    if b[13] != b':' || b[16] != b':' || !frac_ok {
        return Err(bad());
    }
    let fields = [
        (digits(5..7), 1..=12),
        (digits(8..10), 1..=31),
        (digits(11..13), 0..=23),
        (digits(14..16), 0..=59),
        (digits(17..19), 0..=60),
    ];
    let year_ok = digits(0..4).is_some();
    let in_range = fields
        .iter()
        .all(|(v, range)| v.is_some_and(|v| range.contains(&v)));
    if !year_ok || !in_range {
        return Err(bad());
    }
    Ok(())
}

impl Scenario {
    /// Reads and checks a scenario file.
    pub fn from_file(path: &Path) -> Result<Scenario, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            file: file.clone(),
            source,
        })?;
        Scenario::from_toml(&text, &file)
    }

    /// The built-in default scenario (nominal pointing, Table 6.1 errors).
    pub fn builtin_default() -> Scenario {
        match Scenario::from_toml(DEFAULT_SCENARIO_TOML, DEFAULT_SCENARIO_NAME) {
            Ok(s) => s,
            // A test pins the built-in file; it cannot fail at run time.
            Err(e) => panic!("the built-in scenario is invalid: {e}"),
        }
    }

    /// Parses and checks scenario text; `file` names it in errors.
    pub fn from_toml(text: &str, file: &str) -> Result<Scenario, ScenarioError> {
        let parse_error = |key: String, reason: String| ScenarioError::Parse {
            file: file.to_string(),
            key,
            reason,
        };
        let de = toml::Deserializer::parse(text)
            .map_err(|e| parse_error(String::new(), e.to_string().trim_end().to_string()))?;
        let mut scenario: Scenario = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            parse_error(
                if key == "." { String::new() } else { key },
                e.inner().to_string().trim_end().to_string(),
            )
        })?;
        scenario.origin = file.to_string();
        scenario.validate()?;
        Ok(scenario)
    }

    /// Checks every value; the error names the first offending key.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        self.check().map_err(|p| ScenarioError::Invalid {
            file: self.origin.clone(),
            key: p.key,
            reason: p.reason,
        })
    }

    fn check(&self) -> Check {
        // The name goes into file headers: one printable line.
        if self.name.trim().is_empty() || self.name.chars().any(char::is_control) {
            return Err(problem(
                "name",
                "must be a non-empty line without control characters",
            ));
        }
        check_epoch(&self.epoch)?;
        positive("duration", self.duration)?;

        let o = &self.orbit;
        positive("orbit.period", o.period)?;
        finite("orbit.inclination", o.inclination)?;
        finite("orbit.raan", o.raan)?;
        finite("orbit.raan_rate", o.raan_rate)?;
        finite("orbit.argument_of_latitude", o.argument_of_latitude)?;

        let g = &self.gyro;
        positive("gyro.period", g.period)?;
        whole_ns("gyro.period", g.period)?;
        if ns(g.period) < 1000 {
            return Err(problem("gyro.period", "must be at least 1 µs"));
        }
        if ns(self.duration) < ns(g.period) {
            return Err(problem("duration", "must cover at least one gyro sample"));
        }
        if ns(self.duration) / ns(g.period) > MAX_EPOCHS {
            return Err(problem(
                "duration",
                format!("asks for more than {MAX_EPOCHS} gyro samples"),
            ));
        }
        each("gyro.errors.bias", &g.errors.bias, finite)?;
        let calibration_limit = |key: &str, v: f64| -> Check {
            finite(key, v)?;
            if v.abs() >= 0.1 {
                return Err(problem(
                    key,
                    format!("|{v}| is not a gyro calibration error (limit 0.1 = 100000 ppm)"),
                ));
            }
            Ok(())
        };
        for (i, &v) in g.errors.scale_factor.iter().enumerate() {
            calibration_limit(&format!("gyro.errors.scale_factor[{i}]"), v)?;
        }
        for (i, &v) in g.errors.misalignment.iter().enumerate() {
            calibration_limit(&format!("gyro.errors.misalignment[{i}]"), v)?;
        }
        non_negative("gyro.noise.angle_white_noise", g.noise.angle_white_noise)?;
        non_negative("gyro.noise.angle_random_walk", g.noise.angle_random_walk)?;
        non_negative("gyro.noise.rate_random_walk", g.noise.rate_random_walk)?;

        let s = &self.star;
        positive("star.period", s.period)?;
        whole_ns("star.period", s.period)?;
        if ns(s.period) < ns(g.period) {
            return Err(problem(
                "star.period",
                "must not be shorter than gyro.period (one frame per gyro interval at most)",
            ));
        }
        each("star.sigma", &s.sigma, positive)?;
        let p = s.dropout_probability;
        if !(0.0..=1.0).contains(&p) {
            return Err(problem(
                "star.dropout_probability",
                format!("must lie in [0, 1], got {p}"),
            ));
        }

        for (i, gap) in self.starless.iter().enumerate() {
            let key = |k: &str| format!("starless[{i}].{k}");
            non_negative(&key("start"), gap.start)?;
            finite(&key("end"), gap.end)?;
            if gap.end <= gap.start {
                return Err(problem(
                    key("end"),
                    format!(
                        "the interval ends ({}) before it starts ({})",
                        gap.end, gap.start
                    ),
                ));
            }
            for (j, other) in self.starless.iter().enumerate().take(i) {
                if gap.start < other.end && other.start < gap.end {
                    return Err(problem(key("start"), format!("overlaps starless[{j}]")));
                }
            }
        }

        for (i, m) in self.maneuver.iter().enumerate() {
            let key = |k: &str| format!("maneuver[{i}].{k}");
            match m {
                ManeuverConfig::OrbitOscillation(o) => {
                    finite(&key("amplitude"), o.amplitude)?;
                    positive(&key("period"), o.period)?;
                    non_negative(&key("start"), o.start)?;
                    positive(&key("duration"), o.duration)?;
                    finite(&key("phase"), o.phase)?;
                }
                ManeuverConfig::AxisSlew(slew) => {
                    finite(&key("rate"), slew.rate)?;
                    non_negative(&key("start"), slew.start)?;
                    positive(&key("duration"), slew.duration)?;
                    non_negative(&key("ramp"), slew.ramp)?;
                    if 2.0 * slew.ramp > slew.duration {
                        return Err(problem(
                            key("ramp"),
                            format!(
                                "two ramps ({} s each) do not fit in {} s",
                                slew.ramp, slew.duration
                            ),
                        ));
                    }
                }
            }
        }

        if let Some(j) = &self.jitter {
            positive("jitter.frequency", j.frequency)?;
            each("jitter.amplitude", &j.amplitude, finite)?;
        }
        Ok(())
    }

    /// The simulator's configuration of this scenario (checked again first, since the fields
    /// are public and may have been changed since loading).
    pub fn sim_config(&self) -> Result<SimConfig, ScenarioError> {
        self.validate()?;
        let mut oscillations = Vec::new();
        let mut slews = Vec::new();
        for m in &self.maneuver {
            match *m {
                ManeuverConfig::OrbitOscillation(o) => oscillations.push(o),
                ManeuverConfig::AxisSlew(slew) => slews.push(slew),
            }
        }
        let jitter = self.jitter.map(|j| Jitter {
            amplitude: Vector3::from(j.amplitude),
            frequency: j.frequency,
            mode: j.mode,
        });
        let truth = TruthModel::new(
            OrbitMotion {
                orbit: self.orbit,
                oscillations,
            },
            slews,
            jitter,
        );
        let starless = self.starless_intervals();
        Ok(SimConfig {
            seed: self.seed,
            duration_ns: ns(self.duration),
            gyro_period_ns: ns(self.gyro.period),
            star_period_ns: ns(self.star.period),
            truth,
            calibration: self.gyro.errors.calibration(),
            noise: self.gyro.noise,
            star_sigma: Vector3::from(self.star.sigma),
            dropout_probability: self.star.dropout_probability,
            starless,
        })
    }

    /// The starless intervals in mission time, sorted.
    pub fn starless_intervals(&self) -> Vec<StarlessInterval> {
        let mut v: Vec<StarlessInterval> = self
            .starless
            .iter()
            .map(|g| StarlessInterval {
                start: MissionTime(ns(g.start)),
                end: MissionTime(ns(g.end)),
                cause: g.cause.status(),
            })
            .collect();
        v.sort_by_key(|g| g.start);
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_default_is_valid() {
        let s = Scenario::builtin_default();
        assert_eq!(s.name, "nominal");
        assert!(s.sim_config().is_ok());
    }

    #[test]
    fn epoch_format() {
        assert!(check_epoch("2003-10-01T00:00:00").is_ok());
        assert!(check_epoch("2003-10-01T23:59:60.125").is_ok());
        for bad in [
            "2003-13-01T00:00:00",
            "2003-10-01 00:00:00",
            "yesterday",
            "2003-10-01T00:00",
            "2003-10-01T00:00:00Z",
            "2003-10-01T00:00:00.",
        ] {
            assert!(check_epoch(bad).is_err(), "{bad}");
        }
    }
}
