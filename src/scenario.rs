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

use crate::attitude::{Quat, attitude_matrix, rotq};
use crate::sensors::ephemeris::Exclusion;
use crate::sensors::gyro_geometry::Mounting;
use crate::sensors::gyro_model::{GyroCalibration, GyroNoise};
use crate::sensors::star_vectors::MAX_STARS_PER_FRAME;
use crate::sim::blinding::{Geometry, geometric_starless};
use crate::sim::body_motion::{AxisSlew, Jitter, JitterMode};
use crate::sim::orbit::{AngleOscillation, OrbitConfig, OrbitMotion};
use crate::sim::star_tracker::{StarCatalog, StarTracker};
use crate::sim::truth::TruthModel;
use crate::sim::{GyroAxesModel, SimConfig, StarVectorModel};
use crate::telemetry::StarlessInterval;
use crate::time::MissionTime;
use crate::time::calendar::{TimeSystem, parse_iso};

fn check_axes(a: &GyroAxesConfig, errors: &GyroErrorsConfig, duration: f64) -> Check {
    if *errors != GyroErrorsConfig::default() {
        return Err(problem(
            "gyro.errors",
            "body-frame errors do not apply to a `[gyro.axes]` package: give each gyro's \
             `bias` and `scale_factor` there",
        ));
    }
    let n = a
        .mounting()
        .map_err(|e| problem("gyro.axes", e))?
        .axes()
        .len();
    for (key, v) in [("bias", &a.bias), ("scale_factor", &a.scale_factor)] {
        if !v.is_empty() && v.len() != n {
            return Err(problem(
                format!("gyro.axes.{key}"),
                format!("{} values for {n} gyros", v.len()),
            ));
        }
        each(&format!("gyro.axes.{key}"), v, finite)?;
    }
    if let Some(k) = a.scale_factor.iter().find(|k| k.abs() >= 0.1) {
        return Err(problem(
            "gyro.axes.scale_factor",
            format!("|{k}| is not a gyro calibration error (limit 0.1)"),
        ));
    }
    for (i, x) in a.exclude.iter().enumerate() {
        let key = |k: &str| format!("gyro.axes.exclude[{i}].{k}");
        if !(1..=n as u32).contains(&x.axis) {
            return Err(problem(key("axis"), format!("must lie in 1..={n}")));
        }
        non_negative(&key("start"), x.start)?;
        if let Some(end) = x.end {
            finite(&key("end"), end)?;
            if end <= x.start {
                return Err(problem(key("end"), "must be after `start`"));
            }
        }
        if x.start >= duration {
            return Err(problem(key("start"), "is after the end of the run"));
        }
    }
    Ok(())
}

fn check_tracker(t: &TrackerConfig) -> Check {
    positive("star.tracker.fov_half_angle", t.fov_half_angle)?;
    if t.fov_half_angle >= std::f64::consts::FRAC_PI_2 {
        return Err(problem(
            "star.tracker.fov_half_angle",
            "must be below π/2 (a star tracker, not a hemisphere)",
        ));
    }
    if !(2..=MAX_STARS_PER_FRAME as u32).contains(&t.max_stars) {
        return Err(problem(
            "star.tracker.max_stars",
            format!("must lie in 2..={MAX_STARS_PER_FRAME}"),
        ));
    }
    positive("star.tracker.centroid_sigma", t.centroid_sigma)?;
    finite("star.tracker.magnitude_limit", t.magnitude_limit)?;
    finite("star.tracker.reference_magnitude", t.reference_magnitude)?;
    finite("star.tracker.brightest", t.brightest)?;
    finite("star.tracker.faintest", t.faintest)?;
    if t.faintest < t.brightest {
        return Err(problem(
            "star.tracker.faintest",
            "must not be brighter (smaller) than `brightest`",
        ));
    }
    if !(1..=1_000_000).contains(&t.catalog_stars) {
        return Err(problem(
            "star.tracker.catalog_stars",
            "must lie in 1..=1000000",
        ));
    }
    Ok(())
}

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
    /// A package of single-axis gyros on skewed axes instead of a body-aligned triad.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axes: Option<GyroAxesConfig>,
}

/// The named gyro layouts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AxesLayout {
    /// ICESat-like: four gyros on a pyramid about body x, 54.7° from it, 90° apart
    /// ([`Mounting::skewed_four`]).
    SkewedFour,
    /// Three gyros on body x, y, z.
    Orthogonal,
}

/// `[gyro.axes]`: single-axis gyros on input axes fixed in the body frame, each measuring the
/// projection of the body rotation with its own errors and the `[gyro.noise]` noise; the body
/// increment is their least-squares combination. Body-frame `[gyro.errors]` do not apply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GyroAxesConfig {
    /// A named layout, or ...
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub layout: Option<AxesLayout>,
    /// ... the input axes, 3 or 4 unit vectors in the body frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub directions: Option<Vec<[f64; 3]>>,
    /// Initial bias of each gyro, rad/s (absent: zero).
    #[serde(default)]
    pub bias: Vec<f64>,
    /// Scale factor error of each gyro, dimensionless (absent: zero).
    #[serde(default)]
    pub scale_factor: Vec<f64>,
    /// Gyros taken out of use for a while (their samples flagged invalid).
    #[serde(default)]
    pub exclude: Vec<AxisExclusionConfig>,
}

/// `[[gyro.axes.exclude]]`: gyro `axis` (1-based) is flagged invalid from `start` to `end`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisExclusionConfig {
    /// Which gyro, 1-based.
    pub axis: u32,
    /// From, s of mission time.
    pub start: f64,
    /// Until (exclusive), s of mission time; absent: the end of the run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end: Option<f64>,
}

impl GyroAxesConfig {
    /// The input axes (named layout, or the directions normalised).
    pub fn mounting(&self) -> Result<Mounting, String> {
        match (&self.layout, &self.directions) {
            (Some(AxesLayout::SkewedFour), None) => Ok(Mounting::skewed_four()),
            (Some(AxesLayout::Orthogonal), None) => Ok(Mounting::orthogonal()),
            (None, Some(d)) => {
                let mut axes = Vec::with_capacity(d.len());
                for (i, a) in d.iter().enumerate() {
                    let v = Vector3::from(*a);
                    let n = v.norm();
                    if !n.is_finite() || (n - 1.0).abs() > 1e-6 {
                        return Err(format!("axis {} has norm {n}, not 1", i + 1));
                    }
                    axes.push(v / n);
                }
                Mounting::new(axes).map_err(|e| e.to_string())
            }
            _ => Err("give either `layout` or `directions`".into()),
        }
    }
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
///
/// Two forms: attitude frames with a fixed per-axis `sigma` (the dissertation's model), or,
/// with a `[star.tracker]` table, star vectors of a synthetic catalog solved by QUEST, whose
/// sigma follows from the stars seen. Exactly one of `sigma` and `tracker` is given.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StarConfig {
    /// Frame interval, s (1 Hz: 1.0); at least the gyro interval.
    pub period: f64,
    /// Attitude form: measurement 1-sigma about body x, y, z (roll, pitch, boresight), rad.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<[f64; 3]>,
    /// Probability that a frame is not delivered at all (a dropout), per frame.
    #[serde(default)]
    pub dropout_probability: f64,
    /// The tracker's mounting: the rotation from the body frame to the tracker frame as a
    /// rotation vector, rad (zero: aligned). The boresight is the tracker's +z axis.
    #[serde(default)]
    pub mounting: [f64; 3],
    /// Sun and Moon exclusion: frames are flagged blind where the geometry says so.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exclusion: Option<ExclusionConfig>,
    /// Star-vector form: the tracker and its catalog.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracker: Option<TrackerConfig>,
}

impl StarConfig {
    /// The rotation from the body frame to the tracker frame.
    pub fn mounting_rotation(&self) -> Quat {
        rotq(&Vector3::from(self.mounting))
    }

    /// The boresight (tracker +z) in the body frame.
    pub fn boresight(&self) -> Vector3<f64> {
        attitude_matrix(&self.mounting_rotation()).transpose() * Vector3::z()
    }
}

/// `[star.exclusion]`: half-angles about the boresight within which the Sun or the Moon blinds
/// the tracker (a body behind the Earth does not), rad. The Sun and Moon come from the
/// low-precision ephemerides of `ephemeris`, the spacecraft position from the circular orbit of
/// `[orbit]`, the calendar from `epoch`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExclusionConfig {
    /// Sun exclusion half-angle, rad.
    pub sun: f64,
    /// Moon exclusion half-angle, rad.
    pub moon: f64,
}

/// `[star.tracker]`: a star tracker that reports catalog stars (sim::star_tracker).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackerConfig {
    /// Half-angle of the circular field of view, rad.
    pub fov_half_angle: f64,
    /// Stars reported per frame at most, the brightest (2 to 16).
    pub max_stars: u32,
    /// Faintest magnitude detected.
    pub magnitude_limit: f64,
    /// Centroid 1-sigma of a star of `reference_magnitude`, rad.
    pub centroid_sigma: f64,
    /// The magnitude `centroid_sigma` is given for.
    pub reference_magnitude: f64,
    /// Catalog stars over the whole sky (uniform; drawn from the scenario seed).
    pub catalog_stars: u32,
    /// Catalog magnitudes are uniform in `[brightest, faintest]`.
    pub brightest: f64,
    /// See `brightest`.
    pub faintest: f64,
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
    /// A dropout burst: no frame arrives at all (a tracker reset, a telemetry outage). The
    /// interval is not in the truth's starless list (no frame says why); the gap detector finds
    /// it as a dropout gap.
    Dropout,
}

impl StarlessCause {
    /// The status of the frames this cause produces; `None` for a dropout burst, which
    /// produces none.
    pub fn status(self) -> Option<StarStatus> {
        match self {
            StarlessCause::Sun => Some(StarStatus::Sun),
            StarlessCause::Moon => Some(StarStatus::Moon),
            StarlessCause::NoStars => Some(StarStatus::NoStars),
            StarlessCause::Dropout => None,
        }
    }
}

/// `[[starless]]`: frames with `start <= t < end` are sent flagged blind (or, for
/// `cause = "dropout"`, not sent).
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

/// The largest scenario file read: 1 MiB, some hundred times the largest one shipped.
pub const MAX_SCENARIO_BYTES: u64 = 1 << 20;

impl Scenario {
    /// Reads and checks a scenario file.
    pub fn from_file(path: &Path) -> Result<Scenario, ScenarioError> {
        let file = path.display().to_string();
        let io = |source| ScenarioError::Io {
            file: file.clone(),
            source,
        };
        // Read whole, so bounded: a FIFO or an endless file must not fill the memory. (The
        // readers of `formats` have the same limit; they sit above this module.)
        let mut text = String::new();
        std::io::Read::read_to_string(
            &mut std::io::Read::take(
                std::fs::File::open(path).map_err(io)?,
                MAX_SCENARIO_BYTES + 1,
            ),
            &mut text,
        )
        .map_err(io)?;
        if text.len() as u64 > MAX_SCENARIO_BYTES {
            return Err(io(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("the file is larger than {MAX_SCENARIO_BYTES} bytes"),
            )));
        }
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
        if let Some(a) = &g.axes {
            check_axes(a, &g.errors, self.duration)?;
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
        match (&s.sigma, &s.tracker) {
            (Some(sigma), None) => each("star.sigma", sigma, positive)?,
            (None, Some(t)) => check_tracker(t)?,
            (Some(_), Some(_)) => {
                return Err(problem(
                    "star.sigma",
                    "give either `sigma` (attitude frames) or `[star.tracker]` (star vectors), \
                     not both",
                ));
            }
            (None, None) => {
                return Err(problem(
                    "star.sigma",
                    "missing: give `sigma` (attitude frames) or `[star.tracker]` (star vectors)",
                ));
            }
        }
        each("star.mounting", &s.mounting, finite)?;
        if let Some(x) = &s.exclusion {
            for (key, v) in [
                ("star.exclusion.sun", x.sun),
                ("star.exclusion.moon", x.moon),
            ] {
                non_negative(key, v)?;
                if v >= std::f64::consts::PI {
                    return Err(problem(key, format!("{v} rad is not below π")));
                }
            }
        }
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
        let mut starless = self.starless_intervals();
        let star = &self.star;
        if let Some(x) = &star.exclusion {
            let epoch =
                parse_iso(&self.epoch, TimeSystem::Tai).map_err(|e| ScenarioError::Invalid {
                    file: self.origin.clone(),
                    key: "epoch".into(),
                    reason: e.to_string(),
                })?;
            let geometry = Geometry {
                truth: &truth,
                orbit: &self.orbit,
                epoch,
                boresight: star.boresight(),
                exclusion: Exclusion {
                    sun_rad: x.sun,
                    moon_rad: x.moon,
                },
            };
            starless.extend(geometric_starless(
                &geometry,
                ns(star.period),
                ns(self.duration),
            ));
            starless.sort_by_key(|g| g.start);
        }
        let star_vectors = star.tracker.map(|t| StarVectorModel {
            catalog: StarCatalog::generate(
                self.seed,
                t.catalog_stars as usize,
                t.brightest,
                t.faintest,
            ),
            tracker: StarTracker {
                boresight: star.boresight(),
                fov_half_angle_rad: t.fov_half_angle,
                max_stars: t.max_stars as usize,
                magnitude_limit: t.magnitude_limit,
                centroid_sigma_rad: t.centroid_sigma,
                reference_magnitude: t.reference_magnitude,
            },
        });
        let gyro_axes = match &self.gyro.axes {
            Some(a) => {
                let mounting = a.mounting().map_err(|reason| ScenarioError::Invalid {
                    file: self.origin.clone(),
                    key: "gyro.axes".into(),
                    reason,
                })?;
                let n = mounting.axes().len();
                let or_zero = |v: &Vec<f64>| {
                    if v.is_empty() {
                        vec![0.0; n]
                    } else {
                        v.clone()
                    }
                };
                Some(GyroAxesModel {
                    mounting,
                    bias: or_zero(&a.bias),
                    scale_factor: or_zero(&a.scale_factor),
                    exclusions: a
                        .exclude
                        .iter()
                        .map(|x| (x.axis as usize - 1, ns(x.start), x.end.map_or(i64::MAX, ns)))
                        .collect(),
                })
            }
            None => None,
        };
        Ok(SimConfig {
            seed: self.seed,
            duration_ns: ns(self.duration),
            gyro_period_ns: ns(self.gyro.period),
            star_period_ns: ns(self.star.period),
            truth,
            calibration: self.gyro.errors.calibration(),
            noise: self.gyro.noise,
            gyro_axes,
            star_sigma: star.sigma.map_or_else(Vector3::zeros, Vector3::from),
            star_vectors,
            dropout_probability: self.star.dropout_probability,
            starless,
            dropout_bursts: self.dropout_bursts(),
        })
    }

    /// The blind starless intervals in mission time, sorted (dropout bursts are not among
    /// them: [`Scenario::dropout_bursts`]).
    pub fn starless_intervals(&self) -> Vec<StarlessInterval> {
        let mut v: Vec<StarlessInterval> = self
            .starless
            .iter()
            .filter_map(|g| {
                Some(StarlessInterval {
                    start: MissionTime(ns(g.start)),
                    end: MissionTime(ns(g.end)),
                    cause: g.cause.status()?,
                })
            })
            .collect();
        v.sort_by_key(|g| g.start);
        v
    }

    /// The dropout bursts (`cause = "dropout"`), `[start, end)` in mission time, sorted.
    pub fn dropout_bursts(&self) -> Vec<(MissionTime, MissionTime)> {
        let mut v: Vec<_> = self
            .starless
            .iter()
            .filter(|g| g.cause == StarlessCause::Dropout)
            .map(|g| (MissionTime(ns(g.start)), MissionTime(ns(g.end))))
            .collect();
        v.sort();
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `dropout` interval sends no frame (a blind one sends flagged frames), is not a blind
    /// interval of the truth, and leaves the noise of every other frame as it was.
    #[test]
    fn a_dropout_burst_sends_no_frames() {
        let mut s = Scenario::builtin_default();
        s.duration = 200.0;
        s.star.dropout_probability = 0.0;
        let plain = crate::sim::Simulation::new(s.sim_config().unwrap()).collect_all();
        s.starless = vec![
            StarlessConfig {
                start: 50.0,
                end: 80.0,
                cause: StarlessCause::Dropout,
            },
            StarlessConfig {
                start: 120.0,
                end: 130.0,
                cause: StarlessCause::Sun,
            },
        ];
        assert_eq!(s.starless_intervals().len(), 1);
        assert_eq!(
            s.dropout_bursts(),
            [(MissionTime(50_000_000_000), MissionTime(80_000_000_000))]
        );
        let d = crate::sim::Simulation::new(s.sim_config().unwrap()).collect_all();
        let secs = |f: &crate::telemetry::StarFrame| f.time.ns() / 1_000_000_000;
        assert!(d.stars.iter().all(|f| !(50..80).contains(&secs(f))));
        assert_eq!(d.stars.len(), plain.stars.len() - 30);
        assert_eq!(
            d.stars.iter().filter(|f| !f.status().is_valid()).count(),
            10,
            "the Sun interval's frames are sent, flagged"
        );
        assert_eq!(d.starless.len(), 1);
        let same = d
            .stars
            .iter()
            .filter(|f| f.status().is_valid())
            .all(|f| plain.stars.iter().any(|p| p == f));
        assert!(same, "the frames outside the intervals are unchanged");
    }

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

    /// The key a scenario text is refused on.
    fn refused_key(text: &str) -> String {
        match Scenario::from_toml(text, "t.toml") {
            Err(ScenarioError::Invalid { key, .. }) => key,
            other => panic!("not refused as invalid: {other:?}"),
        }
    }

    #[test]
    fn sensor_geometry_keys_are_checked() {
        let base = DEFAULT_SCENARIO_TOML;
        let tracker = "\n[star.tracker]\nfov_half_angle = 0.07\nmax_stars = 8\n\
            magnitude_limit = 6.0\ncentroid_sigma = 2.4e-5\nreference_magnitude = 4.0\n\
            catalog_stars = 12000\nbrightest = 1.0\nfaintest = 7.0\n";
        // Both forms of the tracker at once, or neither.
        assert_eq!(refused_key(&format!("{base}{tracker}")), "star.sigma");
        let without_sigma: String = base
            .lines()
            .filter(|l| !l.starts_with("sigma ="))
            .map(|l| format!("{l}\n"))
            .collect();
        assert_eq!(refused_key(&without_sigma), "star.sigma");
        let vectors = format!("{without_sigma}{tracker}");
        assert!(Scenario::from_toml(&vectors, "t.toml").is_ok());
        assert_eq!(
            refused_key(&vectors.replace("max_stars = 8", "max_stars = 17")),
            "star.tracker.max_stars"
        );
        assert_eq!(
            refused_key(&format!(
                "{base}\n[star.exclusion]\nsun = 4.0\nmoon = 0.1\n"
            )),
            "star.exclusion.sun"
        );
        // A gyro package carries its errors per gyro, not in body axes.
        let axes = "\n[gyro.axes]\nlayout = \"skewed_four\"\nbias = [0.0, 0.0, 0.0, 0.0]\n";
        assert_eq!(
            refused_key(&base.replace("\n[gyro.noise]", &format!("{axes}\n[gyro.noise]"))),
            "gyro.errors"
        );
        let no_errors: String = base
            .split("[gyro.errors]")
            .next()
            .map(|head| {
                let tail = &base[base.find("[gyro.noise]").unwrap_or(0)..];
                format!("{head}{axes}\n{tail}")
            })
            .unwrap_or_default();
        assert!(Scenario::from_toml(&no_errors, "t.toml").is_ok());
        assert_eq!(
            refused_key(&no_errors.replace("bias = [0.0, 0.0, 0.0, 0.0]", "bias = [0.0]")),
            "gyro.axes.bias"
        );
        let excluded = no_errors.replace(
            "\n[gyro.noise]",
            "\n[[gyro.axes.exclude]]\naxis = 5\nstart = 10.0\n\n[gyro.noise]",
        );
        assert_eq!(refused_key(&excluded), "gyro.axes.exclude[0].axis");
    }

    #[test]
    fn the_mounting_turns_the_boresight() {
        let mut s = Scenario::builtin_default();
        assert!((s.star.boresight() - Vector3::z()).norm() < 1e-15);
        // R1(90°) then R3(45°) (passive): 45° from body x toward −y, as low_beta_day.toml says.
        s.star.mounting = [
            1.482_189_820_274_255_4,
            0.613_943_125_568_936_8,
            0.613_943_125_568_936_8,
        ];
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!((s.star.boresight() - Vector3::new(h, -h, 0.0)).norm() < 1e-12);
    }
}
