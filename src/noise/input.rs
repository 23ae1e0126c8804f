//! Data for the noise analysis: the types every reader fills, padstream gyro files, and the
//! splitting of sample times into contiguous runs.
//!
//! Layouts: `padstream-gyro/1` and `padstream-telemetry-gyro/1` files (docs/formats.md), and
//! plain column files ([`super::columns`]: Stable32-style single columns such as PHASE.DAT,
//! whitespace or CSV tables with a column line, with or without a time column). Jittered time
//! stamps count as uniform samples; a hole of more than [`HOLE`] τ0 (or an invalid sample)
//! starts a new segment, so no difference spans it.

use padstream_messages::GyroStatus;

use serde::Serialize;

use super::series::{Series, integrate};
use crate::formats::record_errors::ReadError;
use crate::telemetry::GyroSample;

/// What the data values are (the gyro analogy: angle ↔ phase, rate ↔ fractional frequency).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DataKind {
    /// Phase (time deviation, s, or any unit): analysed as given.
    Phase,
    /// Fractional frequency (dimensionless): integrated to phase.
    Frequency,
    /// Angular rate (`--units`, default rad/s): integrated to angle.
    Rate,
    /// Angle readouts (`--units`, default rad).
    Angle,
    /// Angle increments per sample (`--units`, default rad): summed to angle.
    Increment,
}

impl DataKind {
    /// Whether the data are a gyro's, so that the fit is a filter's noise in SI units.
    pub fn is_gyro(self) -> bool {
        matches!(self, DataKind::Rate | DataKind::Angle | DataKind::Increment)
    }
}

/// The unit of gyro values: SI value = value × `angle` / `time`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Units {
    /// Radians per unit of angle.
    pub angle: f64,
    /// Seconds per unit of time (1 for angle or increment data).
    pub time: f64,
    /// As written, e.g. `deg/h`.
    pub text: &'static str,
}

impl Units {
    /// Parses `rad|deg|arcsec` (angle, increment) or `rad|deg|arcsec` `/s|/h` (rate).
    pub fn parse(text: &str, kind: DataKind) -> Result<Units, String> {
        let (a, t) = match text.trim().split_once('/') {
            Some((a, t)) => (a.trim(), Some(t.trim())),
            None => (text.trim(), None),
        };
        let (angle, aname) = match a {
            "rad" => (1.0, "rad"),
            "deg" => (std::f64::consts::PI / 180.0, "deg"),
            "arcsec" => (std::f64::consts::PI / 648_000.0, "arcsec"),
            _ => {
                return Err(format!(
                    "unknown angle unit `{a}` in `{text}` (rad, deg, arcsec)"
                ));
            }
        };
        let (time, tname) = match t {
            None => (1.0, ""),
            Some("s") => (1.0, "/s"),
            Some("h") => (3600.0, "/h"),
            Some(t) => return Err(format!("unknown time unit `{t}` in `{text}` (s, h)")),
        };
        match (kind, t.is_some()) {
            (DataKind::Rate, false) => Err(format!(
                "`{text}` is an angle; rate data need an angle per time, e.g. deg/h"
            )),
            (DataKind::Angle | DataKind::Increment, true) => Err(format!(
                "`{text}` is a rate; {} data need an angle unit (rad, deg, arcsec)",
                if kind == DataKind::Angle {
                    "angle"
                } else {
                    "increment"
                }
            )),
            (DataKind::Phase | DataKind::Frequency, _) => Err(format!(
                "--units applies to gyro data (rate, angle, increment), not to {} data",
                if kind == DataKind::Phase {
                    "phase"
                } else {
                    "frequency"
                }
            )),
            _ => {
                let text: &'static str = match (aname, tname) {
                    ("rad", "") => "rad",
                    ("deg", "") => "deg",
                    ("arcsec", "") => "arcsec",
                    ("rad", "/s") => "rad/s",
                    ("deg", "/s") => "deg/s",
                    ("arcsec", "/s") => "arcsec/s",
                    ("rad", _) => "rad/h",
                    ("deg", _) => "deg/h",
                    _ => "arcsec/h",
                };
                Ok(Units { angle, time, text })
            }
        }
    }

    /// Radians (per second).
    pub const SI: Units = Units {
        angle: 1.0,
        time: 1.0,
        text: "rad, rad/s",
    };
}

/// Channels of data (the axes of a gyro, or the columns of a file) in contiguous segments.
#[derive(Debug, Clone, PartialEq)]
pub struct GyroSeries {
    /// Sample interval, s.
    pub tau0: f64,
    /// The channels' names: `x`, `y`, `z` for gyro files, the column names otherwise.
    pub names: Vec<String>,
    /// Per channel, the phase segments (rad for gyro data).
    pub axes: Vec<Series>,
    /// Per channel, the rate (frequency) segments (rad/s for gyro data), for the PSD.
    pub rates: Vec<Vec<Vec<f64>>>,
    /// What the values were.
    pub kind: DataKind,
    /// Where the data came from, and how many samples and segments.
    pub description: String,
}

/// Sample times split into runs: a spacing more than [`HOLE`] × τ0 is a hole; anything less
/// (jittered stamps of a logged rate) counts as the next uniform sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Runs {
    /// The sample interval: `--tau0`, or the mean spacing within runs.
    pub tau0: f64,
    /// Index ranges of the runs.
    pub ranges: Vec<std::ops::Range<usize>>,
    /// The largest |spacing − τ0| / τ0 inside a run.
    pub max_jitter: f64,
}

/// A spacing above this many τ0 splits the data.
pub const HOLE: f64 = 1.5;

fn split(times_s: &[f64], tau0: f64) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..times_s.len() {
        if times_s[i] - times_s[i - 1] > HOLE * tau0 {
            out.push(start..i);
            start = i;
        }
    }
    if !times_s.is_empty() {
        out.push(start..times_s.len());
    }
    out
}

/// Splits increasing sample times into runs. Without `tau0` it is the mean spacing inside the
/// runs (a first split at 1.5 × the median spacing): the median of jittered stamps is not the
/// rate they were logged at, their mean is.
pub fn runs(times_s: &[f64], tau0: Option<f64>) -> Runs {
    let tau0 = tau0.unwrap_or_else(|| {
        let mut d: Vec<f64> = times_s.windows(2).map(|w| w[1] - w[0]).collect();
        d.sort_by(f64::total_cmp);
        let median = d.get(d.len() / 2).copied().unwrap_or(0.0);
        let (span, steps) = split(times_s, median)
            .iter()
            .filter(|r| r.len() > 1)
            .fold((0.0, 0usize), |(s, k), r| {
                (s + times_s[r.end - 1] - times_s[r.start], k + r.len() - 1)
            });
        if steps > 0 {
            span / steps as f64
        } else {
            median
        }
    });
    let ranges = split(times_s, tau0);
    let max_jitter = ranges
        .iter()
        .flat_map(|r| times_s[r.clone()].windows(2))
        .map(|w| ((w[1] - w[0]) - tau0).abs() / tau0)
        .fold(0.0, f64::max);
    Runs {
        tau0,
        ranges,
        max_jitter,
    }
}

/// Builds the channels from their values per segment: phase-like values are the phase,
/// frequency-like values are integrated (see [`super::allan::integrate`]), increments summed.
pub(crate) fn build(
    tau0: f64,
    names: Vec<String>,
    segments: Vec<Vec<Vec<f64>>>,
    kind: DataKind,
    what: String,
) -> GyroSeries {
    let k = names.len();
    let mut axes: Vec<Series> = (0..k)
        .map(|_| Series {
            tau0,
            segments: Vec::new(),
        })
        .collect();
    let mut rates: Vec<Vec<Vec<f64>>> = vec![Vec::new(); k];
    for seg in segments {
        for (axis, values) in seg.into_iter().enumerate().take(k) {
            match kind {
                DataKind::Rate | DataKind::Frequency => {
                    axes[axis].segments.push(integrate(tau0, &values));
                    rates[axis].push(values);
                }
                DataKind::Increment => {
                    let rate: Vec<f64> = values.iter().map(|v| v / tau0).collect();
                    axes[axis].segments.push(integrate(tau0, &rate));
                    rates[axis].push(rate);
                }
                DataKind::Angle | DataKind::Phase => {
                    rates[axis].push(values.windows(2).map(|w| (w[1] - w[0]) / tau0).collect());
                    axes[axis].segments.push(values);
                }
            }
        }
    }
    GyroSeries {
        tau0,
        names,
        axes,
        rates,
        kind,
        description: what,
    }
}

/// How a plain column file is to be read (`padstream noise` options).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReadSpec {
    /// What the values are; inferred from `*_rad_s` / `*_rad` column names if absent.
    pub kind: Option<DataKind>,
    /// Data columns by name or 1-based index; all `*_rad_s` (else `*_rad`) columns, or the
    /// only non-time column, if empty.
    pub columns: Vec<String>,
    /// Sample interval, s; required without a time column.
    pub tau0: Option<f64>,
    /// Unit of gyro values (default rad, rad/s).
    pub units: Option<String>,
}

/// The angle series of `padstream-gyro/1` samples: increments summed per contiguous run of
/// valid samples.
pub fn from_samples(samples: &[GyroSample], file: &str) -> GyroSeries {
    let mut segments: Vec<Vec<Vec<f64>>> = Vec::new();
    let mut current: Option<Vec<Vec<f64>>> = None;
    let mut expected_start = None;
    let mut intervals: Vec<i64> = samples.iter().map(|s| s.interval_ns).collect();
    intervals.sort_unstable();
    let interval = intervals.get(intervals.len() / 2).copied().unwrap_or(1);
    for s in samples {
        let contiguous = expected_start == Some(s.time.ns()) && s.interval_ns == interval;
        if s.status != GyroStatus::Valid || !contiguous {
            segments.extend(current.take());
        }
        if s.status == GyroStatus::Valid && s.interval_ns == interval {
            let seg = current.get_or_insert_with(|| vec![vec![0.0], vec![0.0], vec![0.0]]);
            for (a, axis) in seg.iter_mut().enumerate() {
                let last = axis[axis.len() - 1];
                axis.push(last + s.angle_increment_rad[a]);
            }
        }
        expected_start = Some(s.time.ns() + s.interval_ns);
    }
    segments.extend(current);
    let tau0 = interval as f64 / 1e9;
    let what = format!(
        "{file}: {} samples, τ0 = {tau0} s, {} segment(s)",
        samples.len(),
        segments.len()
    );
    let names = ["x", "y", "z"].map(String::from).to_vec();
    build(tau0, names, segments, DataKind::Angle, what)
}

/// A whole-file rejection (no one line at fault).
pub(crate) fn unusable(file: &str, column: Option<&str>, reason: String) -> ReadError {
    ReadError::Unusable {
        file: file.to_string(),
        column: column.map(str::to_string),
        reason,
    }
}

/// Rejects data a deviation cannot describe: fewer than three samples, or every sample of a
/// channel equal (a dead or saturated sensor gives zero noise, which is not a noise figure).
pub fn check_channels(data: &GyroSeries, file: &str, samples: usize) -> Result<(), ReadError> {
    if data.axes.iter().all(|a| a.longest() < 3) {
        return Err(unusable(
            file,
            None,
            format!("{samples} usable sample(s): a deviation needs at least 3 contiguous samples"),
        ));
    }
    for (name, rates) in data.names.iter().zip(&data.rates) {
        let mut values = rates.iter().flatten();
        if let Some(&first) = values.next()
            && values.all(|&v| v == first)
        {
            return Err(unusable(
                file,
                Some(name),
                format!(
                    "every sample's rate (frequency) is {first}: constant data have no noise \
                     to analyse (a dead or saturated sensor?)"
                ),
            ));
        }
    }
    Ok(())
}
