//! The CSV dialect: header block, column line, records; floats in shortest round-trip form.

use std::io::{self, Write};

use nalgebra::Vector3;

use padstream_messages::{GyroStatus, StarStatus};

use crate::attitude::{Quat, from_wire, to_wire};
use crate::estimators::{CalibrationEstimate, Estimate};
use crate::formats::float_text::TextLine;
use crate::formats::record_errors::{BadKind, ReadError};
use crate::offline::{Loss, Method, ProductRow, Source};
use crate::telemetry::{
    GyroSample, StarFrame, StarMeasurement, StarReading, StarlessInterval, TruthSample,
};
use crate::time::MissionTime;

/// The metadata written above the column line of every telemetry file.
#[derive(Debug, Clone, PartialEq)]
pub struct FileMeta {
    /// Calendar label of mission time 0 (ISO-8601).
    pub epoch: String,
    /// Time system of the epoch and the time stamps (`TAI`).
    pub time_system: String,
    /// What produced the file (command, scenario, seed).
    pub source: String,
    /// Further `key = value` lines, in order.
    pub extra: Vec<(String, String)>,
}

/// A record type with a file form.
pub trait CsvRecord {
    /// Format name and version, first header line, e.g. `padstream-gyro/1`.
    const FORMAT: &'static str;
    /// Column names, with units.
    const COLUMNS: &'static [&'static str];
    /// What the `time_ns` column means for this record.
    const TIME_MEANING: &'static str;
    /// Writes one record as a line (without the newline).
    fn write_fields(&self, out: &mut TextLine) -> io::Result<()>;
    /// Parses one record from its fields (exactly `COLUMNS.len()` of them).
    fn parse_fields(fields: &[&str]) -> Result<Self, FieldError>
    where
        Self: Sized;
}

/// A field that could not be read: which column, what class of fault and why.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldError {
    /// Index of the column.
    pub column: usize,
    /// The class of fault.
    pub kind: BadKind,
    /// Why it was rejected.
    pub reason: String,
}

fn field_err(column: usize, kind: BadKind, reason: impl Into<String>) -> FieldError {
    FieldError {
        column,
        kind,
        reason: reason.into(),
    }
}

fn int(fields: &[&str], i: usize) -> Result<i64, FieldError> {
    fields[i].trim().parse().map_err(|_| {
        field_err(
            i,
            BadKind::Unparseable,
            format!("`{}` is not an integer", fields[i]),
        )
    })
}

fn float(fields: &[&str], i: usize) -> Result<f64, FieldError> {
    let v: f64 = fields[i].trim().parse().map_err(|_| {
        field_err(
            i,
            BadKind::Unparseable,
            format!("`{}` is not a number", fields[i]),
        )
    })?;
    if !v.is_finite() {
        return Err(field_err(
            i,
            BadKind::NotFinite,
            format!("`{}` is not finite", fields[i]),
        ));
    }
    Ok(v)
}

fn vec3_at(fields: &[&str], i: usize) -> Result<Vector3<f64>, FieldError> {
    Ok(Vector3::new(
        float(fields, i)?,
        float(fields, i + 1)?,
        float(fields, i + 2)?,
    ))
}

/// Quaternions read from files may differ from unit norm by this much (they carry ~16 digits;
/// anything larger is a corrupted record, not round-off) and are renormalised.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-9;

fn quat_at(fields: &[&str], i: usize) -> Result<Quat, FieldError> {
    let q = [
        float(fields, i)?,
        float(fields, i + 1)?,
        float(fields, i + 2)?,
        float(fields, i + 3)?,
    ];
    from_wire(q, QUATERNION_NORM_TOLERANCE)
        .map_err(|e| field_err(i, BadKind::NonUnitQuaternion, e.to_string()))
}

/// A parsed file: its `key = value` header metadata and its records.
#[derive(Debug, Clone)]
pub struct CsvFile<R> {
    /// Header metadata in file order (without the format line).
    pub meta: Vec<(String, String)>,
    /// The records.
    pub records: Vec<R>,
}

impl<R> CsvFile<R> {
    /// The value of header key `key`.
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.meta
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// Reads a file of `R` records; the first malformed line, or one longer than `limit` bytes,
/// stops the read with an error naming file, line, column and reason.
pub fn read_csv<R: CsvRecord>(
    path: &std::path::Path,
    limit: usize,
) -> Result<CsvFile<R>, ReadError> {
    let file = path.display().to_string();
    let text = crate::formats::bounded_read::read_bounded_text(path, limit)?;
    parse_csv(&text, &file, limit)
}

/// Parses the text of a file of `R` records; `file` names it in errors.
pub fn parse_csv<R: CsvRecord>(
    text: &str,
    file: &str,
    limit: usize,
) -> Result<CsvFile<R>, ReadError> {
    let err = |line: usize, column: Option<String>, reason: String| ReadError::Format {
        file: file.to_string(),
        line,
        column,
        reason,
    };
    if let Some((n, _)) = text
        .lines()
        .enumerate()
        .find(|(_, l)| crate::formats::bounded_read::oversize(l.as_bytes(), limit))
    {
        return Err(err(
            n + 1,
            None,
            crate::formats::bounded_read::oversize_reason(limit),
        ));
    }
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
    let format_line = format!("# {}", R::FORMAT);
    match lines.next() {
        Some((_, l)) if l.trim_end() == format_line => {}
        Some((n, l)) => {
            return Err(err(
                n,
                None,
                format!("expected `{format_line}` as the first line, found `{l}`"),
            ));
        }
        None => return Err(err(1, None, "the file is empty".to_string())),
    }
    let mut meta = Vec::new();
    let mut columns_seen = false;
    let mut records = Vec::new();
    let expected = R::COLUMNS.join(",");
    for (n, line) in lines {
        if !columns_seen {
            if let Some(h) = line.strip_prefix('#') {
                if let Some((k, v)) = h.split_once('=') {
                    meta.push((k.trim().to_string(), v.trim().to_string()));
                }
                continue;
            }
            if line.trim_end() != expected {
                return Err(err(
                    n,
                    None,
                    format!("expected the column line `{expected}`, found `{line}`"),
                ));
            }
            columns_seen = true;
            continue;
        }
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != R::COLUMNS.len() {
            return Err(err(
                n,
                None,
                format!(
                    "{} fields, expected {} ({expected})",
                    fields.len(),
                    R::COLUMNS.len()
                ),
            ));
        }
        let record = R::parse_fields(&fields)
            .map_err(|e| err(n, Some(R::COLUMNS[e.column].to_string()), e.reason))?;
        records.push(record);
    }
    if !columns_seen {
        return Err(err(
            text.lines().count().max(1),
            None,
            format!("no column line `{expected}`"),
        ));
    }
    Ok(CsvFile { meta, records })
}

/// Writes one kind of record to a CSV file: the header once, then a line per record.
#[derive(Debug)]
pub struct CsvWriter<W: Write> {
    out: W,
    rows: u64,
    /// The line being written, kept from one record to the next.
    line: TextLine,
}

impl<W: Write> CsvWriter<W> {
    /// Writes the header block of `R` to `out`.
    pub fn new<R: CsvRecord>(mut out: W, meta: &FileMeta) -> io::Result<Self> {
        writeln!(out, "# {}", R::FORMAT)?;
        writeln!(out, "# epoch = {}", meta.epoch)?;
        writeln!(out, "# time_system = {}", meta.time_system)?;
        writeln!(out, "# time_ns = {}", R::TIME_MEANING)?;
        writeln!(out, "# source = {}", meta.source)?;
        for (k, v) in &meta.extra {
            writeln!(out, "# {k} = {v}")?;
        }
        writeln!(out, "{}", R::COLUMNS.join(","))?;
        Ok(CsvWriter {
            out,
            rows: 0,
            line: TextLine::new(),
        })
    }

    /// Appends one record.
    pub fn write<R: CsvRecord>(&mut self, record: &R) -> io::Result<()> {
        self.line.clear();
        record.write_fields(&mut self.line)?;
        self.line.push_byte(b'\n');
        self.out.write_all(self.line.as_bytes())?;
        self.rows += 1;
        Ok(())
    }

    /// Records written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Hands the records written so far to the sink.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Flushes and returns the sink.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// `,a,b,c` in shortest round-trip scientific form (reads back to the same f64; the text
/// `{:e}` writes, faster: [`super::float_text`]).
fn vec3(out: &mut TextLine, v: &Vector3<f64>) -> io::Result<()> {
    fields(out, &[v.x, v.y, v.z])
}

fn quat(out: &mut TextLine, q: &Quat) -> io::Result<()> {
    fields(out, &to_wire(q))
}

/// An integer as `Display` writes it, without `core::fmt` (two per product row).
fn write_int(out: &mut TextLine, v: impl itoa::Integer) -> io::Result<()> {
    out.write_all(itoa::Buffer::new().format(v).as_bytes())
}

/// `,a,b,…` as [`vec3`] writes them.
fn fields(out: &mut TextLine, values: &[f64]) -> io::Result<()> {
    for &x in values {
        out.push_float(b',', x);
    }
    Ok(())
}

impl CsvRecord for GyroSample {
    const FORMAT: &'static str = "padstream-gyro/1";
    const COLUMNS: &'static [&'static str] = &[
        "time_ns",
        "seq",
        "interval_ns",
        "dtheta_x_rad",
        "dtheta_y_rad",
        "dtheta_z_rad",
        "status",
    ];
    const TIME_MEANING: &'static str = "start of the sample interval, ns since epoch";

    fn write_fields(&self, out: &mut TextLine) -> io::Result<()> {
        write!(out, "{},{},{}", self.time.ns(), self.seq, self.interval_ns)?;
        vec3(out, &self.angle_increment_rad)?;
        write!(out, ",{}", self.status)
    }

    fn parse_fields(f: &[&str]) -> Result<Self, FieldError> {
        let seq = int(f, 1)?;
        let interval_ns = int(f, 2)?;
        if interval_ns <= 0 {
            return Err(field_err(
                2,
                BadKind::Time,
                format!("interval {interval_ns} ns is not positive"),
            ));
        }
        Ok(GyroSample {
            time: MissionTime(int(f, 0)?),
            seq: u64::try_from(seq)
                .map_err(|_| field_err(1, BadKind::Unparseable, "negative sequence number"))?,
            interval_ns,
            angle_increment_rad: vec3_at(f, 3)?,
            status: f[6]
                .trim()
                .parse::<GyroStatus>()
                .map_err(|e| field_err(6, BadKind::Status, e.to_string()))?,
        })
    }
}

impl CsvRecord for StarFrame {
    const FORMAT: &'static str = "padstream-star/1";
    const COLUMNS: &'static [&'static str] = &[
        "time_ns",
        "seq",
        "q_x",
        "q_y",
        "q_z",
        "q_w",
        "sigma_x_rad",
        "sigma_y_rad",
        "sigma_z_rad",
        "status",
    ];
    const TIME_MEANING: &'static str = "time of validity of the frame, ns since epoch";

    fn write_fields(&self, out: &mut TextLine) -> io::Result<()> {
        write!(out, "{},{}", self.time.ns(), self.seq)?;
        match &self.reading {
            StarReading::Valid(m) => {
                quat(out, &m.attitude)?;
                vec3(out, &m.sigma_rad)?;
            }
            // A blind frame has no attitude: empty fields, never made-up numbers.
            StarReading::Blind(_) => out.write_all(b",,,,,,,")?,
        }
        write!(out, ",{}", self.status())
    }

    fn parse_fields(f: &[&str]) -> Result<Self, FieldError> {
        let status = f[9]
            .trim()
            .parse::<StarStatus>()
            .map_err(|e| field_err(9, BadKind::Status, e.to_string()))?;
        let reading = if status.is_valid() {
            let sigma_rad = vec3_at(f, 6)?;
            if let Some(i) = (0..3).find(|&i| sigma_rad[i] <= 0.0) {
                return Err(field_err(6 + i, BadKind::Sigma, "sigma must be positive"));
            }
            StarReading::Valid(StarMeasurement {
                attitude: quat_at(f, 2)?,
                sigma_rad,
                stars: 0,
            })
        } else {
            if let Some(i) = (2..9).find(|&i| !f[i].trim().is_empty()) {
                return Err(field_err(
                    i,
                    BadKind::Status,
                    format!("a `{status}` frame carries no value"),
                ));
            }
            StarReading::Blind(status)
        };
        let seq = int(f, 1)?;
        Ok(StarFrame {
            time: MissionTime(int(f, 0)?),
            seq: u64::try_from(seq)
                .map_err(|_| field_err(1, BadKind::Unparseable, "negative sequence number"))?,
            reading,
        })
    }
}

impl CsvRecord for TruthSample {
    const FORMAT: &'static str = "padstream-truth/1";
    const COLUMNS: &'static [&'static str] = &[
        "time_ns",
        "q_x",
        "q_y",
        "q_z",
        "q_w",
        "omega_x_rad_s",
        "omega_y_rad_s",
        "omega_z_rad_s",
        "bias_x_rad_s",
        "bias_y_rad_s",
        "bias_z_rad_s",
    ];
    const TIME_MEANING: &'static str = "gyro epoch, ns since epoch";

    fn write_fields(&self, out: &mut TextLine) -> io::Result<()> {
        write!(out, "{}", self.time.ns())?;
        quat(out, &self.attitude)?;
        vec3(out, &self.body_rate_rad_s)?;
        vec3(out, &self.bias_rad_s)
    }

    fn parse_fields(f: &[&str]) -> Result<Self, FieldError> {
        Ok(TruthSample {
            time: MissionTime(int(f, 0)?),
            attitude: quat_at(f, 1)?,
            body_rate_rad_s: vec3_at(f, 5)?,
            bias_rad_s: vec3_at(f, 8)?,
        })
    }
}

impl CsvRecord for StarlessInterval {
    const FORMAT: &'static str = "padstream-starless/1";
    const COLUMNS: &'static [&'static str] = &["start_ns", "end_ns", "cause"];
    const TIME_MEANING: &'static str = "interval [start_ns, end_ns), ns since epoch";

    fn write_fields(&self, out: &mut TextLine) -> io::Result<()> {
        write!(out, "{},{},{}", self.start.ns(), self.end.ns(), self.cause)
    }

    fn parse_fields(f: &[&str]) -> Result<Self, FieldError> {
        let start = MissionTime(int(f, 0)?);
        let end = MissionTime(int(f, 1)?);
        if end <= start {
            return Err(field_err(
                1,
                BadKind::Time,
                "the interval ends before it starts",
            ));
        }
        let cause = f[2]
            .trim()
            .parse::<StarStatus>()
            .map_err(|e| field_err(2, BadKind::Status, e.to_string()))?;
        if cause.is_valid() {
            return Err(field_err(
                2,
                BadKind::Status,
                "`valid` is not a cause of a starless interval",
            ));
        }
        Ok(StarlessInterval { start, end, cause })
    }
}

impl CsvRecord for ProductRow {
    const FORMAT: &'static str = "padstream-attitude/1";
    const COLUMNS: &'static [&'static str] = &[
        "time_ns",
        "q_x",
        "q_y",
        "q_z",
        "q_w",
        "sigma_x_rad",
        "sigma_y_rad",
        "sigma_z_rad",
        "bias_x_rad_s",
        "bias_y_rad_s",
        "bias_z_rad_s",
        "k_x",
        "k_y",
        "k_z",
        "m_xy",
        "m_xz",
        "m_yx",
        "m_yz",
        "m_zx",
        "m_zy",
        "source",
        "flags",
    ];
    const TIME_MEANING: &'static str = "gyro epoch, ns since epoch";

    fn write_fields(&self, out: &mut TextLine) -> io::Result<()> {
        let e = &self.estimate;
        let c = &e.calibration;
        write_int(out, e.time.ns())?;
        quat(out, &e.attitude)?;
        vec3(out, &e.attitude_sigma)?;
        vec3(out, &c.bias)?;
        vec3(out, &c.scale_factor)?;
        fields(out, &c.misalignment)?;
        write!(out, ",{},", self.source)?;
        write_int(out, e.flags)
    }

    fn parse_fields(f: &[&str]) -> Result<Self, FieldError> {
        let mut misalignment = [0.0; 6];
        for (i, m) in misalignment.iter_mut().enumerate() {
            *m = float(f, 14 + i)?;
        }
        let source = match f[20].trim() {
            "ekf" => Source::Ekf,
            "starless" => Source::Starless,
            "smoothed" => Source::Smoothed,
            "degraded" => Source::Degraded,
            other if other.starts_with("degraded:") => {
                match Loss::ALL
                    .into_iter()
                    .find(|l| other.strip_prefix("degraded:") == Some(l.name()))
                {
                    Some(l) => Source::Lost(l),
                    None => {
                        return Err(field_err(
                            20,
                            BadKind::Status,
                            format!("unknown source `{other}`"),
                        ));
                    }
                }
            }
            other => match other.strip_prefix("splice:") {
                Some(m) => Source::Splice(
                    m.parse::<Method>()
                        .map_err(|e| field_err(20, BadKind::Status, e))?,
                ),
                None => {
                    return Err(field_err(
                        20,
                        BadKind::Status,
                        format!("unknown source `{other}`"),
                    ));
                }
            },
        };
        let flags = u32::try_from(int(f, 21)?)
            .map_err(|_| field_err(21, BadKind::Unparseable, "flags out of range"))?;
        Ok(ProductRow {
            estimate: Estimate {
                time: MissionTime(int(f, 0)?),
                attitude: quat_at(f, 1)?,
                attitude_sigma: vec3_at(f, 5)?,
                calibration: CalibrationEstimate {
                    bias: vec3_at(f, 8)?,
                    scale_factor: vec3_at(f, 11)?,
                    misalignment,
                },
                calibration_sigma: [0.0; 12],
                flags,
            },
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn written<R: CsvRecord>(records: &[R]) -> String {
        let meta = FileMeta {
            epoch: "2003-10-01T00:00:00".into(),
            time_system: "TAI".into(),
            source: "test".into(),
            extra: vec![("k".into(), "v w".into())],
        };
        let mut w = CsvWriter::new::<R>(Vec::new(), &meta).unwrap();
        for r in records {
            w.write(r).unwrap();
        }
        String::from_utf8(w.finish().unwrap()).unwrap()
    }

    #[test]
    fn records_round_trip_exactly() {
        let q = crate::attitude::rotq(&Vector3::new(0.3, -2.0, 1.234_567_890_123));
        let frames = vec![
            StarFrame {
                time: MissionTime(1_000_000_000),
                seq: 1,
                reading: StarReading::Valid(StarMeasurement {
                    attitude: q,
                    sigma_rad: Vector3::new(6.4e-6, 6.4e-6, 9.2e-5),
                    stars: 0,
                }),
            },
            StarFrame {
                time: MissionTime(2_000_000_000),
                seq: 3,
                reading: StarReading::Blind(StarStatus::Moon),
            },
        ];
        let text = written(&frames);
        let back = parse_csv::<StarFrame>(&text, "star.csv", 1 << 16).unwrap();
        assert_eq!(back.meta("k"), Some("v w"));
        assert_eq!(back.records.len(), 2);
        assert_eq!(back.records[1], frames[1]);
        let (StarReading::Valid(a), StarReading::Valid(b)) =
            (back.records[0].reading, frames[0].reading)
        else {
            panic!("valid frame expected")
        };
        assert_eq!(a.sigma_rad, b.sigma_rad);
        assert_eq!(to_wire(&a.attitude), to_wire(&b.attitude));
    }

    #[test]
    fn bad_lines_name_file_line_and_column() {
        let gyro = GyroSample {
            time: MissionTime(0),
            seq: 0,
            interval_ns: 100_000_000,
            angle_increment_rad: Vector3::new(1e-4, 2e-4, 3e-4),
            status: GyroStatus::Valid,
        };
        let good = written(&[gyro]);
        let cases = [
            (
                good.replace("valid", "broken"),
                "column `status`: unknown gyro status",
            ),
            (
                good.replace("2e-4", "NaN"),
                "column `dtheta_y_rad`: `NaN` is not finite",
            ),
            (
                good.replace("2e-4", "x"),
                "column `dtheta_y_rad`: `x` is not a number",
            ),
            (good.replace(",valid", ""), "6 fields, expected 7"),
            (
                good.replace("# padstream-gyro/1", "# padstream-star/1"),
                "gyro.csv:1:",
            ),
            (
                good.replace("interval_ns", "interval"),
                "expected the column line",
            ),
        ];
        for (text, want) in cases {
            let e = parse_csv::<GyroSample>(&text, "gyro.csv", 1 << 16)
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{e}");
            assert!(e.starts_with("gyro.csv:"), "{e}");
        }
        let e = parse_csv::<GyroSample>(&good.replace("2e-4", "x"), "gyro.csv", 1 << 16)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("gyro.csv:8:"), "{e}");
    }
}
