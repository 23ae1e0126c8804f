//! Sensor files in: gyro and star-tracker records, validated one by one.
//!
//! Two dialects are read, told apart by their first line:
//! - `padstream-gyro/1`, `padstream-star/1`: what `padstream simulate` writes (the body-frame
//!   increments and wire-convention quaternions of docs/formats.md);
//! - `padstream-telemetry-gyro/1`, `padstream-telemetry-star/1`: mission telemetry as a
//!   spacecraft's ground system exports it, whose header declares the time form, time system,
//!   units, quaternion convention and sigma form; every record is converted on input to the
//!   library's form (TAI mission time, body-frame angle increments in rad, inertial → body
//!   quaternions, per-axis sigma in rad). The star dialect has a star-vector form, solved by
//!   QUEST on input (`formats::star_vector_file`), and the gyro dialect a gyro-package form,
//!   one column per skewed gyro, combined to the body frame on input (`formats::gyro_axes_file`).
//!
//! Every data line is checked (formats::validation): a bad one is rejected with file, line,
//! column and reason, and the policy skips it or stops the read.

use std::path::Path;

use nalgebra::Vector3;
use padstream_messages::{GyroStatus, StarStatus};

use crate::attitude::from_wire;
use crate::formats::bounded_read::read_bounded;
use crate::formats::csv::{CsvRecord, FieldError};
use crate::formats::gyro_axes_file::parse_gyro_axes;
use crate::formats::record_errors::{BadKind, ReadError};
use crate::formats::star_vector_file::parse_star_vectors;
use crate::formats::telemetry_header::{
    SensorFile, TELEMETRY_GYRO_FORMAT, TELEMETRY_STAR_FORMAT, check_span, clock, declared,
    header_err, midnight, mission, unit_scale,
};
use crate::formats::validation::{
    Collector, DataLine, Fault, InputOptions, Sections, check_order, fields, number, split_sections,
};
use crate::sensors::gyro_geometry::{AxesSample, AxisSwitch, SwitchLog};
use crate::telemetry::{GyroSample, StarFrame, StarMeasurement, StarReading};
use crate::time::calendar::{TaiNs, TimeSystem, parse_iso, parse_seconds};
use crate::time::{MissionTime, NS_PER_S};

/// A telemetry quaternion may be off unit norm by this much and is renormalised: files printed
/// with 7 or more significant digits pass; a corrupted record (a lost digit, a sign slip in a
/// component) is off by far more and is rejected.
pub const TELEMETRY_QUATERNION_TOLERANCE: f64 = 1e-6;

fn read_bytes(path: &Path, options: &InputOptions) -> Result<(Vec<u8>, String), ReadError> {
    let bytes = read_bounded(path, options.max_record_bytes)?;
    Ok((bytes, path.display().to_string()))
}

/// Reads a gyro file of either dialect.
pub fn read_gyro_input(
    path: &Path,
    options: &InputOptions,
) -> Result<SensorFile<GyroSample>, ReadError> {
    let (bytes, file) = read_bytes(path, options)?;
    parse_gyro_input(&bytes, &file, options)
}

/// Reads a star file of either dialect, its times relative to the run's `epoch`.
pub fn read_star_input(
    path: &Path,
    options: &InputOptions,
    epoch: TaiNs,
) -> Result<SensorFile<StarFrame>, ReadError> {
    let (bytes, file) = read_bytes(path, options)?;
    parse_star_input(&bytes, &file, options, epoch)
}

/// Mission time 0 of a gyro file: its declared epoch or, for an ISO-stamped telemetry file
/// that declares none, midnight TAI of its first accepted sample.
pub fn gyro_epoch(path: &Path, options: &InputOptions) -> Result<TaiNs, ReadError> {
    let (bytes, file) = read_bytes(path, options)?;
    if bytes.starts_with(TELEMETRY_GYRO_FORMAT.as_bytes()) {
        let s = split_sections(
            &bytes,
            &file,
            TELEMETRY_GYRO_FORMAT,
            options.max_record_bytes,
        )?;
        if let Some(epoch) = clock(&s, &file)?.epoch {
            return Ok(epoch);
        }
        return Ok(telemetry_gyro(&s, &file, options)?.epoch);
    }
    let s = split_sections(
        &bytes,
        &file,
        &format!("# {}", GyroSample::FORMAT),
        options.max_record_bytes,
    )?;
    internal_epoch(&s, &file)
}

/// Parses the bytes of a gyro file of either dialect; `file` names it in messages.
pub fn parse_gyro_input(
    bytes: &[u8],
    file: &str,
    options: &InputOptions,
) -> Result<SensorFile<GyroSample>, ReadError> {
    if bytes.starts_with(TELEMETRY_GYRO_FORMAT.as_bytes()) {
        let s = split_sections(bytes, file, TELEMETRY_GYRO_FORMAT, options.max_record_bytes)?;
        return telemetry_gyro(&s, file, options);
    }
    let s = split_internal(
        bytes,
        file,
        GyroSample::FORMAT,
        TELEMETRY_GYRO_FORMAT,
        options,
    )?;
    let epoch = internal_epoch(&s, file)?;
    let mut c = Collector::new(file, options.on_bad_record, options.owned.gyro());
    let mut records: Vec<GyroSample> = Vec::new();
    for l in internal_lines::<GyroSample>(&s, file)? {
        c.record();
        let g = internal_record::<GyroSample>(l).and_then(|g| {
            check_span(g.time.ns(), "time_ns")?;
            if g.interval_ns > 86_400 * NS_PER_S {
                return Err(Fault::at(
                    "interval_ns",
                    BadKind::Time,
                    "an interval longer than a day",
                ));
            }
            check_order(g.time.ns(), records.last().map(|p| p.time.ns()), "time_ns")?;
            check_rate(&g, options.max_rate_rad_s, "dtheta_x_rad")?;
            Ok(g)
        });
        match g {
            Ok(g) => {
                c.accept();
                records.push(g);
            }
            Err(f) => c.reject(l.line, f)?,
        }
    }
    Ok(SensorFile {
        records,
        epoch,
        report: c.finish()?,
    })
}

/// Parses the bytes of a star file of either dialect, times relative to `epoch`.
pub fn parse_star_input(
    bytes: &[u8],
    file: &str,
    options: &InputOptions,
    epoch: TaiNs,
) -> Result<SensorFile<StarFrame>, ReadError> {
    if bytes.starts_with(TELEMETRY_STAR_FORMAT.as_bytes()) {
        let s = split_sections(bytes, file, TELEMETRY_STAR_FORMAT, options.max_record_bytes)?;
        return telemetry_star(&s, file, options, epoch);
    }
    let s = split_internal(
        bytes,
        file,
        StarFrame::FORMAT,
        TELEMETRY_STAR_FORMAT,
        options,
    )?;
    let own = internal_epoch(&s, file)?;
    let shift = own.0 - epoch.0;
    let mut c = Collector::new(file, options.on_bad_record, options.owned.star());
    let mut records: Vec<StarFrame> = Vec::new();
    for l in internal_lines::<StarFrame>(&s, file)? {
        c.record();
        let f = internal_record::<StarFrame>(l).and_then(|mut f| {
            f.time = shift_time(f.time.ns(), shift, "time_ns")?;
            check_span(f.time.ns(), "time_ns")?;
            check_order(f.time.ns(), records.last().map(|p| p.time.ns()), "time_ns")?;
            Ok(f)
        });
        match f {
            Ok(f) => {
                c.accept();
                records.push(f);
            }
            Err(f) => c.reject(l.line, f)?,
        }
    }
    Ok(SensorFile {
        records,
        epoch,
        report: c.finish()?,
    })
}

/// The sections of a simulator-dialect file; a file of neither dialect is told both names.
fn split_internal<'a>(
    bytes: &'a [u8],
    file: &str,
    format: &str,
    telemetry: &str,
    options: &InputOptions,
) -> Result<Sections<'a>, ReadError> {
    let line = format!("# {format}");
    split_sections(bytes, file, &line, options.max_record_bytes).map_err(|e| match e {
        ReadError::Format {
            line: 1, reason, ..
        } if reason.starts_with("missing header") => header_err(
            file,
            1,
            reason.replace(
                &format!("expected `{line}`"),
                &format!("expected `{telemetry}` or `{line}`"),
            ),
        ),
        other => other,
    })
}

fn shift_time(t: i64, shift: i64, column: &str) -> Result<MissionTime, Fault> {
    t.checked_add(shift)
        .map(MissionTime)
        .ok_or_else(|| Fault::at(column, BadKind::Time, "time out of range"))
}

/// The `epoch` header of a simulator file (TAI).
fn internal_epoch(s: &Sections<'_>, file: &str) -> Result<TaiNs, ReadError> {
    let label = s.meta("epoch").ok_or_else(|| {
        header_err(
            file,
            s.columns_line,
            "missing header: no `# epoch = …` line".into(),
        )
    })?;
    parse_iso(label, TimeSystem::Tai)
        .map_err(|e| header_err(file, s.columns_line, format!("header `epoch`: {e}")))
}

fn internal_lines<'a, R: CsvRecord>(
    s: &'a Sections<'a>,
    file: &str,
) -> Result<&'a [DataLine<'a>], ReadError> {
    let expected = R::COLUMNS.join(",");
    if s.columns != expected {
        return Err(header_err(
            file,
            s.columns_line,
            format!(
                "missing header: expected the column line `{expected}`, found `{}`",
                s.columns
            ),
        ));
    }
    Ok(&s.data)
}

fn internal_record<R: CsvRecord>(l: &DataLine<'_>) -> Result<R, Fault> {
    let f = fields(l, R::COLUMNS.len())?;
    R::parse_fields(&f).map_err(|e: FieldError| Fault {
        column: Some(R::COLUMNS[e.column].to_string()),
        kind: e.kind,
        reason: e.reason,
    })
}

/// Rejects a sample whose rate about any axis is above `max` rad/s.
fn check_rate(g: &GyroSample, max: f64, column: &str) -> Result<(), Fault> {
    let dt = g.interval_ns as f64 * 1e-9;
    let rate = g.angle_increment_rad.abs().max() / dt;
    if rate > max {
        return Err(Fault::at(
            column,
            BadKind::AbsurdRate,
            format!("rate {rate:.4e} rad/s is above the limit of {max:e} rad/s"),
        ));
    }
    Ok(())
}

/// Whether the column line is `base` followed by the optional `status` columns; any other line
/// is an error of the whole file.
fn status_columns(
    s: &Sections<'_>,
    file: &str,
    base: &str,
    status: &str,
) -> Result<bool, ReadError> {
    if s.columns == base {
        Ok(false)
    } else if s.columns == format!("{base},{status}") {
        Ok(true)
    } else {
        Err(header_err(
            file,
            s.columns_line,
            format!(
                "missing header: the declarations give the column line `{base}` or \
                 `{base},{status}`, found `{}`",
                s.columns
            ),
        ))
    }
}

/// What a telemetry gyro file's three data columns hold.
#[derive(Debug, Clone, Copy, PartialEq)]
enum GyroMeasurement {
    /// Angle increment over the record's interval.
    Increment,
    /// Mean rate over the record's interval.
    Rate,
    /// Accumulated angle readout: a sample is the difference of two consecutive readouts.
    Angle,
}

fn status_of(text: &str, column: &str) -> Result<GyroStatus, Fault> {
    text.parse::<GyroStatus>()
        .map_err(|e| Fault::at(column, BadKind::Status, e.to_string()))
}

fn telemetry_gyro(
    s: &Sections<'_>,
    file: &str,
    options: &InputOptions,
) -> Result<SensorFile<GyroSample>, ReadError> {
    let clock = clock(s, file)?;
    let measurement = match declared(s, file, "measurement", &["increment", "rate", "angle"])? {
        "increment" => GyroMeasurement::Increment,
        "rate" => GyroMeasurement::Rate,
        _ => GyroMeasurement::Angle,
    };
    let units: &[&str] = if measurement == GyroMeasurement::Rate {
        &["rad/s", "deg/s", "arcsec/s"]
    } else {
        &["rad", "deg", "arcsec"]
    };
    let scale = unit_scale(declared(s, file, "unit", units)?);
    let period_text = s.meta("period").ok_or_else(|| {
        header_err(
            file,
            s.columns_line,
            "missing header: no `# period = …` declaration (the sample period, s)".into(),
        )
    })?;
    let period_ns = parse_seconds(period_text)
        .ok()
        .filter(|&p| p > 0 && p <= 86_400 * NS_PER_S)
        .ok_or_else(|| {
            header_err(
                file,
                s.columns_line,
                format!(
                    "header `period`: `{period_text}` is not a number of seconds in (0, 86400]"
                ),
            )
        })?;
    // An increment or a rate covers [t, t + period] or [t − period, t]; a readout is a point.
    let start_tagged = match measurement {
        GyroMeasurement::Angle => true,
        _ => declared(s, file, "time_tag", &["start", "end"])? == "start",
    };
    // A gyro package declares its input axes; its columns are one per gyro.
    let mounting =
        match s.meta("gyro_axes") {
            Some(text) => Some(parse_gyro_axes(text).map_err(|e| {
                header_err(file, s.columns_line, format!("header `gyro_axes`: {e}"))
            })?),
            None => None,
        };
    let n = mounting.as_ref().map_or(3, |m| m.axes().len());
    let (value_names, status_names): (Vec<String>, Vec<String>) = match &mounting {
        Some(_) => (
            (1..=n).map(|i| format!("g{i}")).collect(),
            (1..=n).map(|i| format!("status_{i}")).collect(),
        ),
        None => (
            ["x", "y", "z"].map(String::from).to_vec(),
            vec!["status".to_string()],
        ),
    };
    let base = format!("time,{}", value_names.join(","));
    let with_status = status_columns(s, file, &base, &status_names.join(","))?;
    let width = 1 + n + if with_status { status_names.len() } else { 0 };
    let mut c = Collector::new(file, options.on_bad_record, options.owned.gyro());
    // Absolute (TAI) samples first: the epoch may come from the first accepted record.
    let mut samples: Vec<GyroSample> = Vec::new();
    let mut switches = SwitchLog::default();
    let mut last_time: Option<i64> = None;
    let mut last_readout: Option<(i64, Vec<f64>, Vec<GyroStatus>)> = None;
    for l in &s.data {
        c.record();
        let parsed = (|| -> Result<Option<(GyroSample, Option<u8>)>, Fault> {
            let f = fields(l, width)?;
            let t = clock.read(f[0])?.0;
            let mut v = Vec::with_capacity(n);
            for (i, name) in value_names.iter().enumerate() {
                v.push(number(f[1 + i], name)? * scale);
            }
            let mut status = vec![GyroStatus::Valid; status_names.len()];
            if with_status {
                for (i, name) in status_names.iter().enumerate() {
                    status[i] = status_of(f[1 + n + i], name)?;
                }
            }
            check_order(t, last_time, "time")?;
            let readout_status = status.clone();
            let (t0, interval_ns, dtheta, status) = match measurement {
                GyroMeasurement::Angle => {
                    let Some((t0, v0, s0)) = last_readout.as_ref() else {
                        last_readout = Some((t, v, status));
                        last_time = Some(t);
                        return Ok(None);
                    };
                    let worst: Vec<GyroStatus> = s0
                        .iter()
                        .zip(&status)
                        .map(|(a, b)| if *a == GyroStatus::Valid { *b } else { *a })
                        .collect();
                    let d: Vec<f64> = v.iter().zip(v0).map(|(a, b)| a - b).collect();
                    (*t0, t - *t0, d, worst)
                }
                GyroMeasurement::Increment | GyroMeasurement::Rate => {
                    let d = if measurement == GyroMeasurement::Rate {
                        v.iter().map(|x| x * (period_ns as f64 * 1e-9)).collect()
                    } else {
                        v.clone()
                    };
                    let t0 = if start_tagged { t } else { t - period_ns };
                    (t0, period_ns, d, status.clone())
                }
            };
            let (sample, axes) = match &mounting {
                Some(m) => {
                    let (g, used) = m.body_sample(&AxesSample {
                        time: MissionTime(t0),
                        seq: 0,
                        interval_ns,
                        increments_rad: dtheta,
                        status,
                    });
                    (g, Some(used))
                }
                None => (
                    GyroSample {
                        time: MissionTime(t0),
                        seq: 0,
                        interval_ns,
                        angle_increment_rad: Vector3::new(dtheta[0], dtheta[1], dtheta[2]),
                        status: status[0],
                    },
                    None,
                ),
            };
            check_rate(&sample, options.max_rate_rad_s, &value_names[0])?;
            last_time = Some(t);
            if measurement == GyroMeasurement::Angle {
                last_readout = Some((t, v, readout_status));
            }
            Ok(Some((sample, axes)))
        })();
        match parsed {
            Ok(Some((g, used))) => {
                c.accept();
                if let Some(used) = used {
                    switches.note(g.time.ns(), used);
                }
                samples.push(g);
            }
            // The first readout of an angle file only starts the first interval.
            Ok(None) => c.accept(),
            Err(f) => c.reject(l.line, f)?,
        }
    }
    let epoch = clock
        .epoch
        .or_else(|| samples.first().map(|g| midnight(TaiNs(g.time.ns()))))
        .unwrap_or(TaiNs(0));
    let first = samples.first().map_or(0, |g| i128::from(g.time.ns()));
    for g in &mut samples {
        // A sample's seq counts periods from the first: a lost or rejected sample leaves a hole.
        let k =
            (i128::from(g.time.ns()) - first + i128::from(period_ns / 2)) / i128::from(period_ns);
        g.seq = u64::try_from(k).unwrap_or(0);
        // Both are within 1900–2150 (the clock's bound), so this does not overflow.
        g.time = MissionTime(g.time.ns() - epoch.0);
    }
    let mut report = c.finish()?;
    report.gyro_switches = switches
        .switches
        .into_iter()
        .map(|s| AxisSwitch {
            time_ns: s.time_ns - epoch.0,
            ..s
        })
        .collect();
    Ok(SensorFile {
        records: samples,
        epoch,
        report,
    })
}

/// The quaternion columns and their order for a declaration.
/// The star file's sigma columns for `sigma = per_axis` or `cross_boresight`.
pub fn sigma_columns(per_axis: bool) -> &'static [&'static str] {
    if per_axis {
        &["sigma_x", "sigma_y", "sigma_z"]
    } else {
        &["sigma_cross", "sigma_boresight"]
    }
}

/// The star file's quaternion columns, in file order, for `quaternion = scalar_first` or
/// `scalar_last`.
pub fn quaternion_columns(scalar_first: bool) -> &'static str {
    if scalar_first {
        "qs,qx,qy,qz"
    } else {
        "qx,qy,qz,qs"
    }
}

fn telemetry_star(
    s: &Sections<'_>,
    file: &str,
    options: &InputOptions,
    run_epoch: TaiNs,
) -> Result<SensorFile<StarFrame>, ReadError> {
    // `form` is optional: files from before the star-vector form are attitude files.
    match s.meta("form") {
        None | Some("attitude") => {}
        Some("vectors") => return parse_star_vectors(s, file, options, run_epoch),
        Some(other) => {
            return Err(header_err(
                file,
                s.columns_line,
                format!("header `form`: `{other}` is not one of attitude | vectors"),
            ));
        }
    }
    let clock = clock(s, file)?;
    let scalar_first =
        declared(s, file, "quaternion", &["scalar_last", "scalar_first"])? == "scalar_first";
    let body_to_inertial = declared(
        s,
        file,
        "rotation",
        &["inertial_to_body", "body_to_inertial"],
    )? == "body_to_inertial";
    let per_axis = declared(s, file, "sigma", &["per_axis", "cross_boresight"])? == "per_axis";
    let sigma_scale = unit_scale(declared(s, file, "sigma_unit", &["rad", "arcsec"])?);
    let sigma_columns = sigma_columns(per_axis);
    let base = format!(
        "time,{},{}",
        quaternion_columns(scalar_first),
        sigma_columns.join(",")
    );
    let with_status = status_columns(s, file, &base, "status")?;
    let width = 5 + sigma_columns.len() + usize::from(with_status);
    let q_names: Vec<&str> = quaternion_columns(scalar_first).split(',').collect();
    let mut c = Collector::new(file, options.on_bad_record, options.owned.star());
    let mut frames: Vec<StarFrame> = Vec::new();
    let mut last_time: Option<i64> = None;
    for l in &s.data {
        c.record();
        let parsed = (|| -> Result<StarFrame, Fault> {
            let f = fields(l, width)?;
            let t = mission(clock.read(f[0])?.0, run_epoch, "time")?;
            let status = if with_status {
                f[width - 1]
                    .parse::<StarStatus>()
                    .map_err(|e| Fault::at("status", BadKind::Status, e.to_string()))?
            } else {
                StarStatus::Valid
            };
            let values = &f[1..5 + sigma_columns.len()];
            let reading = if status.is_valid() {
                let mut q = [0.0; 4];
                for (i, v) in q.iter_mut().enumerate() {
                    *v = number(values[i], q_names[i])?;
                }
                // To scalar-last, inertial → body (the wire convention).
                let mut xyzw = if scalar_first {
                    [q[1], q[2], q[3], q[0]]
                } else {
                    q
                };
                if body_to_inertial {
                    xyzw = [-xyzw[0], -xyzw[1], -xyzw[2], xyzw[3]];
                }
                let attitude = from_wire(xyzw, TELEMETRY_QUATERNION_TOLERANCE).map_err(|e| {
                    let kind = if xyzw.iter().all(|v| v.is_finite()) {
                        BadKind::NonUnitQuaternion
                    } else {
                        BadKind::NotFinite
                    };
                    Fault::at(q_names[0], kind, e.to_string())
                })?;
                let mut sigma = Vec::with_capacity(3);
                for (i, name) in sigma_columns.iter().enumerate() {
                    let v = number(values[4 + i], name)?;
                    if v <= 0.0 {
                        return Err(Fault::at(
                            name,
                            BadKind::Sigma,
                            format!("sigma `{}` is not positive", values[4 + i]),
                        ));
                    }
                    sigma.push(v * sigma_scale);
                }
                let sigma_rad = if per_axis {
                    Vector3::new(sigma[0], sigma[1], sigma[2])
                } else {
                    // The boresight is body z (docs/formats.md).
                    Vector3::new(sigma[0], sigma[0], sigma[1])
                };
                StarReading::Valid(StarMeasurement {
                    attitude,
                    sigma_rad,
                    stars: 0,
                })
            } else {
                if let Some(i) = values.iter().position(|v| !v.is_empty()) {
                    let name = q_names
                        .get(i)
                        .copied()
                        .or_else(|| sigma_columns.get(i - 4).copied())
                        .unwrap_or("status");
                    return Err(Fault::at(
                        name,
                        BadKind::Status,
                        format!("a `{status}` frame carries no value"),
                    ));
                }
                StarReading::Blind(status)
            };
            check_order(t, last_time, "time")?;
            last_time = Some(t);
            Ok(StarFrame {
                time: MissionTime(t),
                seq: 0,
                reading,
            })
        })();
        match parsed {
            Ok(f) => {
                c.accept();
                frames.push(f);
            }
            Err(f) => c.reject(l.line, f)?,
        }
    }
    for (i, f) in frames.iter_mut().enumerate() {
        f.seq = i as u64;
    }
    Ok(SensorFile {
        records: frames,
        epoch: run_epoch,
        report: c.finish()?,
    })
}

/// Hand-written files with numbers worked out by hand: each declared convention read against
/// what it must mean, not against this crate's own writer.
#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::to_wire;
    use crate::telemetry::StarReading;

    const ARCSEC: f64 = 4.84813681109536e-6;

    fn tai(text: &str) -> TaiNs {
        parse_iso(text, TimeSystem::Tai).unwrap()
    }

    fn gyro(header: &str, columns: &str, lines: &[&str]) -> SensorFile<GyroSample> {
        let text = format!(
            "{TELEMETRY_GYRO_FORMAT}\n{header}{columns}\n{}\n",
            lines.join("\n")
        );
        let f = parse_gyro_input(text.as_bytes(), "g.csv", &InputOptions::default()).unwrap();
        assert_eq!(f.report.rejected, 0, "{:?}", f.report);
        f
    }

    fn star(header: &str, columns: &str, lines: &[&str], epoch: TaiNs) -> SensorFile<StarFrame> {
        let text = format!(
            "{TELEMETRY_STAR_FORMAT}\n{header}{columns}\n{}\n",
            lines.join("\n")
        );
        let f =
            parse_star_input(text.as_bytes(), "s.csv", &InputOptions::default(), epoch).unwrap();
        assert_eq!(f.report.rejected, 0, "{:?}", f.report);
        f
    }

    fn close(got: Vector3<f64>, want: [f64; 3]) {
        let want = Vector3::from(want);
        assert!(
            (got - want).amax() <= 1e-15 * want.amax(),
            "{got:?} vs {want:?}"
        );
    }

    fn valid(f: &StarFrame) -> StarMeasurement {
        match f.reading {
            StarReading::Valid(m) => m,
            StarReading::Blind(c) => panic!("blind ({c:?})"),
        }
    }

    /// Rates in deg/s stamped at the end of their interval, UTC: 1 deg/s over 0.1 s is
    /// 0.1° = π/1800 = 1.7453292519943296e-3 rad, over [t − 0.1 s, t]; in October 2003
    /// TAI − UTC = 32 s, so the UTC epoch 00:00:00 is 00:00:32 TAI.
    #[test]
    fn end_tagged_rates_in_degrees_per_second() {
        let f = gyro(
            "# time_system = UTC\n# time = iso8601\n# epoch = 2003-10-01T00:00:00\n\
             # measurement = rate\n# unit = deg/s\n# period = 0.1\n# time_tag = end\n",
            "time,x,y,z,status",
            &[
                "2003-10-01T00:00:00.200000000Z,1,-2,0.5,valid",
                "2003-10-01T00:00:00.300000000Z,0,0,36,invalid",
            ],
        );
        assert_eq!(f.epoch, tai("2003-10-01T00:00:32"));
        let [a, b] = &f.records[..] else {
            panic!("{:?}", f.records)
        };
        assert_eq!(
            (a.time.ns(), a.interval_ns, a.seq),
            (100_000_000, 100_000_000, 0)
        );
        assert_eq!(
            (b.time.ns(), b.interval_ns, b.seq),
            (200_000_000, 100_000_000, 1)
        );
        close(
            a.angle_increment_rad,
            [
                1.7453292519943296e-3,
                -3.490658503988659e-3,
                8.726646259971648e-4,
            ],
        );
        // 36 deg/s for 0.1 s: 3.6° = π/50; the status travels.
        close(
            b.angle_increment_rad,
            [0.0, 0.0, std::f64::consts::PI / 50.0],
        );
        assert_eq!(
            (a.status, b.status),
            (GyroStatus::Valid, GyroStatus::Invalid)
        );
    }

    /// Increments in arcsec stamped at the start, decimal TAI seconds from the epoch.
    #[test]
    fn start_tagged_increments_in_arcsec() {
        let f = gyro(
            "# time_system = TAI\n# time = seconds\n# epoch = 2003-10-01T00:00:00\n\
             # measurement = increment\n# unit = arcsec\n# period = 0.1\n# time_tag = start\n",
            "time,x,y,z",
            &["12.5,1,0,-3600"],
        );
        assert_eq!(f.epoch, tai("2003-10-01T00:00:00"));
        let g = &f.records[0];
        assert_eq!((g.time.ns(), g.interval_ns), (12_500_000_000, 100_000_000));
        assert_eq!(g.status, GyroStatus::Valid);
        // 1″ = π / 648 000 rad; 3600″ = 1° = π / 180.
        close(
            g.angle_increment_rad,
            [ARCSEC, 0.0, -std::f64::consts::PI / 180.0],
        );
    }

    /// Accumulated angle readouts in degrees: each sample is the difference of two readouts,
    /// over the interval between their stamps.
    #[test]
    fn angle_readouts_are_differenced() {
        let f = gyro(
            "# time_system = TAI\n# time = seconds\n# epoch = 2003-10-01T00:00:00\n\
             # measurement = angle\n# unit = deg\n# period = 0.1\n",
            "time,x,y,z",
            &["0.0,0,0,0", "0.1,3.6,0,-1", "0.2,7.2,0,-1"],
        );
        let [a, b] = &f.records[..] else {
            panic!("{:?}", f.records)
        };
        assert_eq!((a.time.ns(), a.interval_ns), (0, 100_000_000));
        assert_eq!((b.time.ns(), b.interval_ns), (100_000_000, 100_000_000));
        // 3.6° = π/50.
        close(
            a.angle_increment_rad,
            [
                std::f64::consts::PI / 50.0,
                0.0,
                -std::f64::consts::PI / 180.0,
            ],
        );
        close(
            b.angle_increment_rad,
            [std::f64::consts::PI / 50.0, 0.0, 0.0],
        );
    }

    /// Quaternion conventions against the stated canonical `[x, y, z, w]` (inertial → body,
    /// scalar last, w ≥ 0): (0.48, 0.6, 0, 0.64) is a unit quaternion (0.2304 + 0.36 + 0.4096).
    #[test]
    fn quaternion_conventions_give_the_canonical_attitude() {
        let epoch = tai("2003-10-01T00:00:32");
        let common = "# time_system = UTC\n# time = iso8601\n# epoch = 2003-10-01T00:00:00\n";
        // Scalar first, inertial → body, per-axis sigma in rad: taken as typed.
        let f = star(
            &format!(
                "{common}# quaternion = scalar_first\n# rotation = inertial_to_body\n\
                 # sigma = per_axis\n# sigma_unit = rad\n"
            ),
            "time,qs,qx,qy,qz,sigma_x,sigma_y,sigma_z,status",
            &[
                "2003-10-01T00:00:01.000000000Z,0.64,0.48,0.6,0,1e-5,2e-5,3e-5,valid",
                // The same attitude with all four signs flipped (q and −q are one rotation).
                "2003-10-01T00:00:02.000000000Z,-0.64,-0.48,-0.6,0,1e-5,2e-5,3e-5,valid",
                "2003-10-01T00:00:03.000000000Z,,,,,,,,sun",
            ],
            epoch,
        );
        let [a, b, c] = &f.records[..] else {
            panic!("{:?}", f.records)
        };
        assert_eq!(
            (a.time.ns(), b.time.ns(), c.time.ns()),
            (1_000_000_000, 2_000_000_000, 3_000_000_000)
        );
        for m in [valid(a), valid(b)] {
            let q = to_wire(&m.attitude);
            for (got, want) in q.iter().zip([0.48, 0.6, 0.0, 0.64]) {
                assert!((got - want).abs() < 1e-15, "{q:?}");
            }
            assert_eq!(m.sigma_rad, Vector3::new(1e-5, 2e-5, 3e-5));
        }
        assert_eq!(c.reading, StarReading::Blind(StarStatus::Sun));
        // Scalar last, body → inertial (conjugated on input), cross-boresight/boresight sigma
        // in arcsec: (1.32″, 19″) about (x and y, z).
        let f = star(
            &format!(
                "{common}# quaternion = scalar_last\n# rotation = body_to_inertial\n\
                 # sigma = cross_boresight\n# sigma_unit = arcsec\n"
            ),
            "time,qx,qy,qz,qs,sigma_cross,sigma_boresight,status",
            &["2003-10-01T00:00:01.000000000Z,0.48,0.6,0,0.64,1.32,19,valid"],
            epoch,
        );
        let m = valid(&f.records[0]);
        let q = to_wire(&m.attitude);
        for (got, want) in q.iter().zip([-0.48, -0.6, 0.0, 0.64]) {
            assert!((got - want).abs() < 1e-15, "{q:?}");
        }
        close(m.sigma_rad, [1.32 * ARCSEC, 1.32 * ARCSEC, 19.0 * ARCSEC]);
    }
}
