//! The header of the mission-telemetry dialect, shared by its gyro and star files and by their
//! gyro-package and star-vector forms: the format lines, `key = value` declarations, the clock
//! a file stamps its records with, and the units of its angle columns.
//!
//! Every form's reader builds on these, and the dispatcher ([`super::sensor_input`]) on the
//! readers, so this sits below both.

use crate::formats::record_errors::{BadKind, ReadError};
use crate::formats::validation::{Fault, InputReport, Sections};
use crate::time::NS_PER_S;
use crate::time::calendar::{TaiNs, TimeSystem, parse_iso, parse_seconds};

/// First line of a mission-telemetry gyro file.
pub const TELEMETRY_GYRO_FORMAT: &str = "# padstream-telemetry-gyro/1";
/// First line of a mission-telemetry star file.
pub const TELEMETRY_STAR_FORMAT: &str = "# padstream-telemetry-star/1";

/// The records of one sensor file, their epoch and what the read found.
#[derive(Debug, Clone)]
pub struct SensorFile<R> {
    /// Accepted records, mission time relative to `epoch`.
    pub records: Vec<R>,
    /// Mission time 0 of the records, on the TAI scale.
    pub epoch: TaiNs,
    /// Counts and the first rejections.
    pub report: InputReport,
}

pub(crate) fn header_err(file: &str, line: usize, reason: String) -> ReadError {
    ReadError::Format {
        file: file.to_string(),
        line,
        column: None,
        reason,
    }
}

/// A header declaration: `key = value` with the value one of `allowed`.
pub(crate) fn declared<'a>(
    s: &'a Sections<'_>,
    file: &str,
    key: &str,
    allowed: &[&str],
) -> Result<&'a str, ReadError> {
    let v = s.meta(key).ok_or_else(|| {
        header_err(
            file,
            s.columns_line,
            format!(
                "missing header: no `# {key} = …` declaration ({})",
                allowed.join(" | ")
            ),
        )
    })?;
    if !allowed.contains(&v) {
        return Err(header_err(
            file,
            s.columns_line,
            format!(
                "header `{key}`: `{v}` is not one of {}",
                allowed.join(" | ")
            ),
        ));
    }
    Ok(v)
}

/// How a telemetry file stamps its records.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Clock {
    system: TimeSystem,
    iso: bool,
    /// The declared epoch, if any (required for seconds).
    pub(crate) epoch: Option<TaiNs>,
}

pub(crate) fn clock(s: &Sections<'_>, file: &str) -> Result<Clock, ReadError> {
    let system: TimeSystem = declared(s, file, "time_system", &["TAI", "UTC"])?
        .parse()
        .map_err(|e: String| header_err(file, s.columns_line, e))?;
    let iso = declared(s, file, "time", &["iso8601", "seconds"])? == "iso8601";
    let epoch = match s.meta("epoch") {
        Some(label) => Some(
            parse_iso(label, system)
                .map_err(|e| header_err(file, s.columns_line, format!("header `epoch`: {e}")))?,
        ),
        None if !iso => {
            return Err(header_err(
                file,
                s.columns_line,
                "missing header: `time = seconds` needs `# epoch = YYYY-MM-DDTHH:MM:SS`".into(),
            ));
        }
        None => None,
    };
    Ok(Clock { system, iso, epoch })
}

/// The largest |mission time| (ns from the epoch) a record may carry, about 73 years: the
/// difference of any two stays far inside `i64`.
pub const MAX_MISSION_NS: i64 = 1 << 61;

/// Rejects a mission time beyond [`MAX_MISSION_NS`].
pub(crate) fn check_span(t: i64, column: &str) -> Result<(), Fault> {
    if t.unsigned_abs() > MAX_MISSION_NS as u64 {
        return Err(Fault::at(
            column,
            BadKind::Time,
            "more than 73 years from the epoch",
        ));
    }
    Ok(())
}

/// Mission time `t − epoch`, if within [`MAX_MISSION_NS`].
pub(crate) fn mission(t: i64, epoch: TaiNs, column: &str) -> Result<i64, Fault> {
    t.checked_sub(epoch.0)
        .filter(|m| m.unsigned_abs() <= MAX_MISSION_NS as u64)
        .ok_or_else(|| Fault::at(column, BadKind::Time, "more than 73 years from the epoch"))
}

impl Clock {
    /// The TAI instant of a time field (within the years 1900–2150).
    pub(crate) fn read(&self, text: &str) -> Result<TaiNs, Fault> {
        let bad =
            |e: crate::time::calendar::TimeError| Fault::at("time", BadKind::Time, e.to_string());
        if self.iso {
            parse_iso(text, self.system).map_err(bad)
        } else {
            let ns = parse_seconds(text).map_err(bad)?;
            let epoch = self.epoch.unwrap_or(TaiNs(0));
            ns.checked_add(epoch.0)
                .filter(|_| ns.unsigned_abs() <= MAX_MISSION_NS as u64)
                .map(TaiNs)
                .ok_or_else(|| {
                    Fault::at("time", BadKind::Time, "more than 73 years from the epoch")
                })
        }
    }
}

/// Midnight (TAI) of the day of `t`: the epoch of an ISO-stamped file that declares none.
pub(crate) fn midnight(t: TaiNs) -> TaiNs {
    const DAY: i64 = 86_400 * NS_PER_S;
    TaiNs(t.0.div_euclid(DAY) * DAY)
}

/// The factor from a declared angle unit (`rad`, `deg`, `arcsec`, optionally `/s`) to rad.
pub(crate) fn unit_scale(unit: &str) -> f64 {
    let arcsec = std::f64::consts::PI / (180.0 * 3600.0);
    match unit.split('/').next().unwrap_or("") {
        "deg" => std::f64::consts::PI / 180.0,
        "arcsec" => arcsec,
        _ => 1.0,
    }
}
