//! `padstream-attitude-bin/1`: the attitude product as little-endian fixed-size records, for
//! users who process days at a time (docs/formats.md, "Binary attitude product").
//!
//! A text header the CSV's shape (`# padstream-attitude-bin/1`, `# key = value` lines, the
//! record layout and source codes as comments), ended by the line `# records`; then
//! [`RECORD_BYTES`]-byte records, all little-endian:
//!
//! | bytes | field |
//! |---|---|
//! | 0–7 | time, i64 ns since the epoch |
//! | 8–39 | quaternion x, y, z, w, f64 (scalar last, body → inertial as in the CSV) |
//! | 40–63 | attitude 1σ x, y, z, f64 rad |
//! | 64–87 | gyro bias x, y, z, f64 rad/s |
//! | 88–111 | scale factors x, y, z, f64 |
//! | 112–159 | misalignments xy, xz, yx, yz, zx, zy, f64 |
//! | 160–163 | flags, u32 |
//! | 164 | source code, u8 ([`source_code`]) |
//! | 165–167 | zero |
//!
//! The same values as the CSV, bit for bit (the CSV writes shortest round-trip text). A file
//! whose length is not the header plus whole records was cut (a writer that died): the reader
//! says so with the offset, and never returns a short product as if whole.

use std::io::{self, Write};
use std::path::Path;

use nalgebra::Vector3;

use crate::attitude::{from_wire, to_wire};
use crate::estimators::{CalibrationEstimate, Estimate};
use crate::formats::csv::{FileMeta, QUATERNION_NORM_TOLERANCE};
use crate::formats::record_errors::ReadError;
use crate::offline::{Loss, Method, ProductRow, Source};
use crate::time::MissionTime;

/// The format line.
pub const FORMAT: &str = "padstream-attitude-bin/1";
/// Bytes per record.
pub const RECORD_BYTES: usize = 168;
/// The last header line; records follow it.
const HEADER_END: &str = "# records\n";

/// The byte that stands for `source`: 0 ekf, 1 starless, 2 smoothed, 3 degraded, 16 + i
/// `splice:<Method::ALL[i]>`, 32 + i `degraded:<Loss::ALL[i]>`.
pub fn source_code(source: Source) -> u8 {
    let index = |i: Option<usize>| i.unwrap_or(0) as u8;
    match source {
        Source::Ekf => 0,
        Source::Starless => 1,
        Source::Smoothed => 2,
        Source::Degraded => 3,
        Source::Splice(m) => 16 + index(Method::ALL.iter().position(|&x| x == m)),
        Source::Lost(l) => 32 + index(Loss::ALL.iter().position(|&x| x == l)),
    }
}

/// Every source a row can have, in code order.
pub fn every_source() -> Vec<Source> {
    [
        Source::Ekf,
        Source::Starless,
        Source::Smoothed,
        Source::Degraded,
    ]
    .into_iter()
    .chain(Method::ALL.map(Source::Splice))
    .chain(Loss::ALL.map(Source::Lost))
    .collect()
}

/// The source a code stands for, `None` for a code no writer uses.
pub fn source_of(code: u8) -> Option<Source> {
    Some(match code {
        0 => Source::Ekf,
        1 => Source::Starless,
        2 => Source::Smoothed,
        3 => Source::Degraded,
        16..=31 => Source::Splice(*Method::ALL.get(usize::from(code - 16))?),
        32..=47 => Source::Lost(*Loss::ALL.get(usize::from(code - 32))?),
        _ => return None,
    })
}

/// Writes the records of a binary attitude product.
#[derive(Debug)]
pub struct AttitudeBinWriter<W: Write> {
    out: W,
    rows: u64,
}

impl<W: Write> AttitudeBinWriter<W> {
    /// Writes the header to `out`.
    pub fn new(mut out: W, meta: &FileMeta) -> io::Result<Self> {
        writeln!(out, "# {FORMAT}")?;
        writeln!(out, "# epoch = {}", meta.epoch)?;
        writeln!(out, "# time_system = {}", meta.time_system)?;
        writeln!(out, "# source = {}", meta.source)?;
        for (k, v) in &meta.extra {
            writeln!(out, "# {k} = {v}")?;
        }
        writeln!(
            out,
            "# record = {RECORD_BYTES} bytes little-endian: time_ns i64, q_x q_y q_z q_w, \
             sigma_xyz_rad, bias_xyz_rad_s, k_xyz, m_xy m_xz m_yx m_yz m_zx m_zy (f64), \
             flags u32, source u8, 3 zero bytes"
        )?;
        let codes: Vec<String> = every_source()
            .into_iter()
            .map(|s| format!("{}={s}", source_code(s)))
            .collect();
        writeln!(out, "# source_codes = {}", codes.join(" "))?;
        out.write_all(HEADER_END.as_bytes())?;
        Ok(AttitudeBinWriter { out, rows: 0 })
    }

    /// Appends one record.
    pub fn write(&mut self, row: &ProductRow) -> io::Result<()> {
        let e = &row.estimate;
        let c = &e.calibration;
        let mut r = [0u8; RECORD_BYTES];
        r[0..8].copy_from_slice(&e.time.ns().to_le_bytes());
        let floats = to_wire(&e.attitude)
            .into_iter()
            .chain(e.attitude_sigma.iter().copied())
            .chain(c.bias.iter().copied())
            .chain(c.scale_factor.iter().copied())
            .chain(c.misalignment);
        for (i, v) in floats.enumerate() {
            r[8 + 8 * i..16 + 8 * i].copy_from_slice(&v.to_le_bytes());
        }
        r[160..164].copy_from_slice(&e.flags.to_le_bytes());
        r[164] = source_code(row.source);
        self.out.write_all(&r)?;
        self.rows += 1;
        Ok(())
    }

    /// Records written.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Hands what is written to the operating system.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Flushes and returns the sink.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

fn bad(file: &str, offset: usize, reason: String) -> ReadError {
    ReadError::Unusable {
        file: file.to_string(),
        column: None,
        reason: format!("byte {offset}: {reason}"),
    }
}

/// A binary attitude product read whole: its header metadata and its rows.
#[derive(Debug, Clone)]
pub struct AttitudeBin {
    /// Header `key = value` lines in file order (without the format line).
    pub meta: Vec<(String, String)>,
    /// The rows.
    pub rows: Vec<ProductRow>,
}

/// Parses the bytes of a binary attitude product named `file`. Every record is checked: a
/// time that does not increase, a quaternion off unit norm, a non-finite value, an unknown
/// source code, or a cut last record are errors naming the byte offset.
pub fn parse_attitude_bin(bytes: &[u8], file: &str) -> Result<AttitudeBin, ReadError> {
    let first = format!("# {FORMAT}\n");
    if !bytes.starts_with(first.as_bytes()) {
        return Err(bad(
            file,
            0,
            format!("expected `# {FORMAT}` as the first line"),
        ));
    }
    let end = bytes
        .windows(HEADER_END.len())
        .position(|w| w == HEADER_END.as_bytes())
        .ok_or_else(|| bad(file, 0, format!("no `{}` line", HEADER_END.trim_end())))?;
    let header = String::from_utf8_lossy(&bytes[first.len()..end]);
    let meta = header
        .lines()
        .filter_map(|l| l.strip_prefix("# ")?.split_once(" = "))
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    let start = end + HEADER_END.len();
    let body = &bytes[start..];
    if !body.len().is_multiple_of(RECORD_BYTES) {
        let whole = body.len() / RECORD_BYTES;
        return Err(bad(
            file,
            start + whole * RECORD_BYTES,
            format!(
                "{} bytes after the last whole record ({whole} records): the file was cut \
                 (a writer that died?)",
                body.len() % RECORD_BYTES
            ),
        ));
    }
    let mut rows = Vec::with_capacity(body.len() / RECORD_BYTES);
    let mut last: Option<i64> = None;
    for (k, r) in body.chunks_exact(RECORD_BYTES).enumerate() {
        let at = start + k * RECORD_BYTES;
        let f = |i: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&r[8 + 8 * i..16 + 8 * i]);
            f64::from_le_bytes(b)
        };
        let mut t = [0u8; 8];
        t.copy_from_slice(&r[0..8]);
        let time = i64::from_le_bytes(t);
        if last.is_some_and(|p| time <= p) {
            return Err(bad(file, at, format!("time {time} ns does not increase")));
        }
        last = Some(time);
        let values: Vec<f64> = (0..19).map(f).collect();
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(bad(file, at + 8 + 8 * i, "a value is not finite".into()));
        }
        let attitude = from_wire(
            [values[0], values[1], values[2], values[3]],
            QUATERNION_NORM_TOLERANCE,
        )
        .map_err(|e| bad(file, at + 8, e.to_string()))?;
        let v3 = |i: usize| Vector3::new(values[i], values[i + 1], values[i + 2]);
        let mut misalignment = [0.0; 6];
        misalignment.copy_from_slice(&values[13..19]);
        let mut fl = [0u8; 4];
        fl.copy_from_slice(&r[160..164]);
        let source = source_of(r[164])
            .ok_or_else(|| bad(file, at + 164, format!("unknown source code {}", r[164])))?;
        rows.push(ProductRow {
            estimate: Estimate {
                time: MissionTime(time),
                attitude,
                attitude_sigma: v3(4),
                calibration: CalibrationEstimate {
                    bias: v3(7),
                    scale_factor: v3(10),
                    misalignment,
                },
                calibration_sigma: [0.0; 12],
                flags: u32::from_le_bytes(fl),
            },
            source,
        });
    }
    Ok(AttitudeBin { meta, rows })
}

/// Reads a binary attitude product from `path`.
pub fn read_attitude_bin(path: &Path) -> Result<AttitudeBin, ReadError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
        file: file.clone(),
        source,
    })?;
    parse_attitude_bin(&bytes, &file)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_source_has_a_code_that_reads_back() {
        let all = every_source();
        let mut codes: Vec<u8> = all.iter().map(|&s| source_code(s)).collect();
        for (&s, &c) in all.iter().zip(&codes) {
            assert_eq!(source_of(c), Some(s));
        }
        codes.sort_unstable();
        codes.dedup();
        assert_eq!(codes.len(), all.len(), "codes are distinct");
        assert_eq!(source_of(200), None);
    }

    #[test]
    fn a_cut_or_corrupt_file_is_named_never_short() {
        let meta = FileMeta {
            epoch: "2003-03-01T00:00:00".into(),
            time_system: "TAI".into(),
            source: "test".into(),
            extra: Vec::new(),
        };
        let row = |t: i64| ProductRow {
            estimate: Estimate {
                time: MissionTime(t),
                attitude: from_wire([0.0, 0.0, 0.6, 0.8], 1e-9).unwrap(),
                attitude_sigma: Vector3::new(1e-6, 2e-6, 3e-6),
                calibration: CalibrationEstimate {
                    bias: Vector3::new(1e-7, -2e-7, 3e-7),
                    scale_factor: Vector3::new(1e-4, 0.0, -1e-4),
                    misalignment: [1e-5, 2e-5, 3e-5, 4e-5, 5e-5, 6e-5],
                },
                calibration_sigma: [0.0; 12],
                flags: 5,
            },
            source: Source::Splice(Method::Rts15),
        };
        let mut w = AttitudeBinWriter::new(Vec::new(), &meta).unwrap();
        for t in 0..3 {
            w.write(&row(t * 100_000_000)).unwrap();
        }
        let bytes = w.finish().unwrap();
        let back = parse_attitude_bin(&bytes, "p.bin").unwrap();
        assert_eq!(
            back.rows,
            (0..3).map(|t| row(t * 100_000_000)).collect::<Vec<_>>()
        );
        assert!(
            back.meta
                .iter()
                .any(|(k, v)| k == "epoch" && v == "2003-03-01T00:00:00")
        );
        let cut = parse_attitude_bin(&bytes[..bytes.len() - 5], "p.bin").unwrap_err();
        assert!(cut.to_string().contains("the file was cut"), "{cut}");
        let mut bad_q = bytes.clone();
        let first = bytes.len() - 3 * RECORD_BYTES;
        bad_q[first + 8..first + 16].copy_from_slice(&0.5f64.to_le_bytes());
        let e = parse_attitude_bin(&bad_q, "p.bin").unwrap_err().to_string();
        assert!(e.contains(&format!("byte {}", first + 8)), "{e}");
        let mut back_in_time = bytes.clone();
        let last = bytes.len() - RECORD_BYTES;
        back_in_time[last..last + 8].copy_from_slice(&0i64.to_le_bytes());
        let e = parse_attitude_bin(&back_in_time, "p.bin")
            .unwrap_err()
            .to_string();
        assert!(e.contains("does not increase"), "{e}");
    }
}
