//! The attitude product as a CCSDS Attitude Ephemeris Message (ADM v2, CCSDS 504.0-B-2), KVN.
//!
//! What ground systems read. The writer is fed rows as the product releases them: a segment is
//! held until the row source changes (EKF / splice / degraded), or until it holds an hour of
//! rows, and is then written with its metadata (START_TIME and STOP_TIME are known only then).
//! Memory is bounded by one segment.
//!
//! Quaternions are `Q1 Q2 Q3 QC` (scalar last) of the rotation from REF_FRAME_A (EME2000) to
//! REF_FRAME_B (SC_BODY_1): the padstream convention `A(q)` inertial → body, which is AEM v2's
//! only direction. Numbers are in shortest round-trip form, so a reader gets the CSV's f64s.

use std::io::{self, Write};

use crate::attitude::to_wire;
use crate::formats::float_text::TextLine;
use crate::offline::{ProductRow, Source};
use crate::time::calendar::{TaiNs, format_tai, write_tai};

/// Rows per segment at most: one hour of 10 Hz data (a segment is buffered until written).
pub const SEGMENT_ROWS: usize = 36_000;

/// The message-level fields of an AEM.
#[derive(Debug, Clone, PartialEq)]
pub struct AemHeader {
    /// `CREATION_DATE` (UTC calendar): from `SOURCE_DATE_EPOCH` when set, so a product can be
    /// reproduced byte for byte.
    pub creation_date: String,
    /// `ORIGINATOR`.
    pub originator: String,
    /// `OBJECT_NAME` of every segment.
    pub object_name: String,
    /// `OBJECT_ID` (international designator) of every segment.
    pub object_id: String,
    /// Mission time 0 (TAI): epochs are this plus each row's `time_ns`.
    pub epoch: TaiNs,
    /// A `COMMENT` line of the header: what made the product.
    pub comment: String,
}

/// The creation date to stamp: `SOURCE_DATE_EPOCH` (s since 1970, the reproducible-builds
/// convention) if set, else now; UTC calendar with milliseconds.
pub fn creation_date() -> String {
    let secs = std::env::var("SOURCE_DATE_EPOCH")
        .ok()
        .and_then(|s| s.trim().parse::<i64>().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs() as i64)
        });
    // The calendar of a UTC count is the TAI formatter's on the same count (no leap-second
    // shift: the count is UTC already).
    let full = format_tai(TaiNs(secs.saturating_mul(1_000_000_000)));
    full[..23].to_string()
}

/// What a segment's rows are, in words, for its COMMENT.
fn describe(source: &Source) -> String {
    match source {
        Source::Ekf => "source = ekf: the extended Kalman filter".to_string(),
        Source::Starless => "source = starless: extended Kalman filter rows more than the gap \
                             threshold past the last star update (a starless interval: they \
                             drift)"
            .to_string(),
        Source::Smoothed => {
            "source = smoothed: the windowed Rauch-Tung-Striebel smoother over the filter"
                .to_string()
        }
        Source::Splice(m) => {
            format!("source = splice:{m}: replaced inside a starless interval by the {m} solution")
        }
        Source::Degraded => {
            "source = degraded: EKF rows inside a starless interval whose splice failed or did \
             not arrive"
                .to_string()
        }
        Source::Lost(why) => format!(
            "source = degraded:{}: epochs the filter did not deliver a usable row for; its last \
             good estimate, held",
            why.name()
        ),
    }
}

/// A streaming AEM writer.
#[derive(Debug)]
pub struct AemWriter<W: Write> {
    out: W,
    header: AemHeader,
    source: Option<Source>,
    rows: Vec<(i64, [f64; 4])>,
    segments: u64,
    written: u64,
}

impl<W: Write> AemWriter<W> {
    /// Writes the message header to `out`.
    pub fn new(mut out: W, header: AemHeader) -> io::Result<Self> {
        writeln!(out, "CCSDS_AEM_VERS = 2.0")?;
        writeln!(out, "COMMENT {}", header.comment)?;
        writeln!(out, "CREATION_DATE = {}", header.creation_date)?;
        writeln!(out, "ORIGINATOR = {}", header.originator)?;
        Ok(AemWriter {
            out,
            header,
            source: None,
            rows: Vec::new(),
            segments: 0,
            written: 0,
        })
    }

    /// Appends one product row (rows come in time order).
    pub fn push(&mut self, row: &ProductRow) -> io::Result<()> {
        if self.source.as_ref() != Some(&row.source) || self.rows.len() >= SEGMENT_ROWS {
            self.flush_segment()?;
            self.source = Some(row.source);
        }
        self.rows
            .push((row.estimate.time.ns(), to_wire(&row.estimate.attitude)));
        Ok(())
    }

    fn epoch(&self, t: i64) -> String {
        format_tai(TaiNs(self.header.epoch.0 + t))
    }

    fn flush_segment(&mut self) -> io::Result<()> {
        let (Some(source), Some(first), Some(last)) =
            (self.source, self.rows.first(), self.rows.last())
        else {
            return Ok(());
        };
        let h = &self.header;
        let (start, stop) = (self.epoch(first.0), self.epoch(last.0));
        let out = &mut self.out;
        writeln!(out)?;
        writeln!(out, "META_START")?;
        writeln!(out, "COMMENT {}", describe(&source))?;
        writeln!(out, "OBJECT_NAME = {}", h.object_name)?;
        writeln!(out, "OBJECT_ID = {}", h.object_id)?;
        writeln!(out, "CENTER_NAME = EARTH")?;
        writeln!(out, "REF_FRAME_A = EME2000")?;
        writeln!(out, "REF_FRAME_B = SC_BODY_1")?;
        writeln!(out, "TIME_SYSTEM = TAI")?;
        writeln!(out, "START_TIME = {start}")?;
        writeln!(out, "STOP_TIME = {stop}")?;
        writeln!(out, "ATTITUDE_TYPE = QUATERNION")?;
        writeln!(out, "META_STOP")?;
        writeln!(out)?;
        writeln!(out, "DATA_START")?;
        let rows = std::mem::take(&mut self.rows);
        let mut line = TextLine::new();
        for (t, [x, y, z, w]) in &rows {
            line.clear();
            write_tai(&mut line, TaiNs(self.header.epoch.0 + t))?;
            for v in [x, y, z, w] {
                line.push_float(b' ', *v);
            }
            line.push_byte(b'\n');
            self.out.write_all(line.as_bytes())?;
        }
        writeln!(self.out, "DATA_STOP")?;
        self.written += rows.len() as u64;
        self.segments += 1;
        Ok(())
    }

    /// Hands the segments written so far to the sink (the open segment's rows wait for its
    /// end: its header names its stop time).
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Writes the last segment, flushes and returns the sink with `(segments, rows)` written.
    pub fn finish(mut self) -> io::Result<(W, u64, u64)> {
        self.flush_segment()?;
        self.out.flush()?;
        Ok((self.out, self.segments, self.written))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimators::{CalibrationEstimate, Estimate};
    use crate::offline::Method;
    use crate::time::MissionTime;

    fn row(t: i64, source: Source) -> ProductRow {
        ProductRow {
            estimate: Estimate {
                time: MissionTime(t),
                attitude: crate::attitude::rotq(&nalgebra::Vector3::new(
                    0.1,
                    0.2,
                    t as f64 * 1e-10,
                )),
                attitude_sigma: nalgebra::Vector3::new(1e-6, 1e-6, 1e-5),
                calibration: CalibrationEstimate {
                    bias: nalgebra::Vector3::zeros(),
                    scale_factor: nalgebra::Vector3::zeros(),
                    misalignment: [0.0; 6],
                },
                calibration_sigma: [0.0; 12],
                flags: 0,
            },
            source,
        }
    }

    #[test]
    fn segments_split_where_the_source_changes() {
        let header = AemHeader {
            creation_date: "2026-12-15T00:00:00.000".into(),
            originator: "padstream".into(),
            object_name: "ICESAT".into(),
            object_id: "2003-002A".into(),
            epoch: TaiNs(0),
            comment: "test".into(),
        };
        let mut w = AemWriter::new(Vec::new(), header).unwrap();
        let sources = [
            Source::Ekf,
            Source::Ekf,
            Source::Splice(Method::Rts15),
            Source::Degraded,
            Source::Ekf,
        ];
        for (i, s) in sources.iter().enumerate() {
            w.push(&row(i as i64 * 100_000_000, *s)).unwrap();
        }
        let (bytes, segments, rows) = w.finish().unwrap();
        assert_eq!((segments, rows), (4, 5));
        let text = String::from_utf8(bytes).unwrap();
        assert_eq!(text.matches("META_START").count(), 4);
        assert!(text.contains("COMMENT source = splice:rts15"));
        assert!(text.contains("START_TIME = 1970-01-01T00:00:00.200000000"));
        assert!(text.contains("STOP_TIME = 1970-01-01T00:00:00.100000000"));
    }
}
