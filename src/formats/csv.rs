//! The CSV dialect: header block, column line, records; floats in shortest round-trip form.

use std::io::{self, Write};

use nalgebra::Vector3;

use crate::attitude::{Quat, to_wire};
use crate::telemetry::{GyroSample, StarFrame, StarReading, StarlessInterval, TruthSample};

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
    fn write_fields(&self, out: &mut impl Write) -> io::Result<()>;
}

/// Writes one kind of record to a CSV file: the header once, then a line per record.
#[derive(Debug)]
pub struct CsvWriter<W: Write> {
    out: W,
    rows: u64,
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
        Ok(CsvWriter { out, rows: 0 })
    }

    /// Appends one record.
    pub fn write<R: CsvRecord>(&mut self, record: &R) -> io::Result<()> {
        record.write_fields(&mut self.out)?;
        self.out.write_all(b"\n")?;
        self.rows += 1;
        Ok(())
    }

    /// Records written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Flushes and returns the sink.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// `,a,b,c` in shortest round-trip scientific form (reads back to the same f64).
fn vec3(out: &mut impl Write, v: &Vector3<f64>) -> io::Result<()> {
    write!(out, ",{:e},{:e},{:e}", v.x, v.y, v.z)
}

fn quat(out: &mut impl Write, q: &Quat) -> io::Result<()> {
    let [x, y, z, w] = to_wire(q);
    write!(out, ",{x:e},{y:e},{z:e},{w:e}")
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

    fn write_fields(&self, out: &mut impl Write) -> io::Result<()> {
        write!(out, "{},{},{}", self.time.ns(), self.seq, self.interval_ns)?;
        vec3(out, &self.angle_increment_rad)?;
        write!(out, ",{}", self.status)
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

    fn write_fields(&self, out: &mut impl Write) -> io::Result<()> {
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

    fn write_fields(&self, out: &mut impl Write) -> io::Result<()> {
        write!(out, "{}", self.time.ns())?;
        quat(out, &self.attitude)?;
        vec3(out, &self.body_rate_rad_s)?;
        vec3(out, &self.bias_rad_s)
    }
}

impl CsvRecord for StarlessInterval {
    const FORMAT: &'static str = "padstream-starless/1";
    const COLUMNS: &'static [&'static str] = &["start_ns", "end_ns", "cause"];
    const TIME_MEANING: &'static str = "interval [start_ns, end_ns), ns since epoch";

    fn write_fields(&self, out: &mut impl Write) -> io::Result<()> {
        write!(out, "{},{},{}", self.start.ns(), self.end.ns(), self.cause)
    }
}
