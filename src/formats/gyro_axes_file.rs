//! The gyro-package form of the gyro telemetry dialect (`# gyro_axes = …`): one column per
//! single-axis gyro, combined to the body frame on input (`crate::sensors::gyro_geometry`).
//!
//! ```text
//! # padstream-telemetry-gyro/1
//! # measurement = increment   (or rate, angle: as for the body form)
//! # unit = rad
//! # period = 0.1
//! # time_tag = start
//! # gyro_axes = 0.577 0.816 0; 0.577 0 0.816; 0.577 -0.816 0; 0.577 0 -0.816
//! time,g1,g2,g3,g4,status_1,status_2,status_3,status_4
//! ```
//!
//! `gyro_axes` lists each gyro's unit input axis in the body frame (`x y z`, separated by `;`,
//! 3 or 4 of them). The status columns are optional; a gyro `invalid` in a record (failed, or
//! taken out of use) is left out of that record's least-squares combination, and with fewer than
//! three usable gyros the body sample is flagged invalid. The reader reports every change of
//! the gyros in use (`gyro_switches` of the file's report).

use std::io::Write;

use nalgebra::Vector3;

use crate::formats::telemetry_header::TELEMETRY_GYRO_FORMAT;
use crate::sensors::gyro_geometry::{AxesSample, Mounting};
use crate::time::calendar::format_seconds;

/// The `gyro_axes` declaration: 3 or 4 unit vectors in the body frame, `x y z` each,
/// separated by `;`.
pub fn parse_gyro_axes(text: &str) -> Result<Mounting, String> {
    let mut axes = Vec::new();
    for (i, group) in text.split(';').enumerate() {
        let v: Vec<f64> = group
            .split_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()
            .map_err(|_| format!("axis {}: `{}` is not three numbers", i + 1, group.trim()))?;
        let [x, y, z] = v[..] else {
            return Err(format!(
                "axis {}: `{}` is not three numbers",
                i + 1,
                group.trim()
            ));
        };
        let a = Vector3::new(x, y, z);
        let norm = a.norm();
        // Printed axes carry a few digits: accept them off unit norm by up to 1e-6.
        if !norm.is_finite() || (norm - 1.0).abs() > 1e-6 {
            return Err(format!("axis {} has norm {norm}, not 1", i + 1));
        }
        axes.push(a / norm);
    }
    Mounting::new(axes).map_err(|e| e.to_string())
}

/// The `gyro_axes` declaration of `mounting`, in shortest round-trip form.
pub fn gyro_axes_declaration(mounting: &Mounting) -> String {
    mounting
        .axes()
        .iter()
        .map(|a| format!("{} {} {}", a.x, a.y, a.z))
        .collect::<Vec<_>>()
        .join("; ")
}

/// Writes gyro-package samples: increments in rad, TAI seconds from the epoch, start-tagged,
/// shortest round-trip numbers.
#[derive(Debug)]
pub struct GyroAxesWriter<W: Write> {
    out: W,
    gyros: usize,
}

impl<W: Write> GyroAxesWriter<W> {
    /// Writes the header of a file of `mounting`'s gyros sampled every `period_ns`.
    pub fn new(
        mut out: W,
        epoch_label: &str,
        mounting: &Mounting,
        period_ns: i64,
        source: &str,
    ) -> std::io::Result<Self> {
        let n = mounting.axes().len();
        writeln!(out, "{TELEMETRY_GYRO_FORMAT}")?;
        writeln!(out, "# source = {source}")?;
        writeln!(out, "# time_system = TAI")?;
        writeln!(out, "# time = seconds")?;
        writeln!(out, "# epoch = {epoch_label}")?;
        writeln!(out, "# measurement = increment")?;
        writeln!(out, "# unit = rad")?;
        writeln!(out, "# period = {}", format_seconds(period_ns))?;
        writeln!(out, "# time_tag = start")?;
        writeln!(out, "# gyro_axes = {}", gyro_axes_declaration(mounting))?;
        let g: Vec<String> = (1..=n).map(|i| format!("g{i}")).collect();
        let st: Vec<String> = (1..=n).map(|i| format!("status_{i}")).collect();
        writeln!(out, "time,{},{}", g.join(","), st.join(","))?;
        Ok(GyroAxesWriter { out, gyros: n })
    }

    /// Writes one sample (of as many gyros as the header).
    pub fn write(&mut self, s: &AxesSample) -> std::io::Result<()> {
        if s.increments_rad.len() != self.gyros || s.status.len() != self.gyros {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!(
                    "a sample of {} gyros for a file of {}",
                    s.increments_rad.len(),
                    self.gyros
                ),
            ));
        }
        let t = s.time.ns();
        let sign = if t < 0 { "-" } else { "" };
        let a = t.unsigned_abs();
        write!(
            self.out,
            "{sign}{}.{:09}",
            a / 1_000_000_000,
            a % 1_000_000_000
        )?;
        for v in &s.increments_rad {
            write!(self.out, ",{v}")?;
        }
        for st in &s.status {
            write!(self.out, ",{st}")?;
        }
        writeln!(self.out)
    }

    /// Flushes and returns the writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}
