//! The star-vector form of the star telemetry dialect (`# form = vectors`): per frame, the
//! matched stars a tracker reports, solved by QUEST on input (`crate::sensors::star_vectors`).
//!
//! ```text
//! # padstream-telemetry-star/1
//! # form = vectors
//! # time_system = TAI            (or UTC)
//! # time = seconds               (or iso8601)
//! # epoch = 2003-10-01T00:00:00  (needed for seconds)
//! # max_stars = 8                (1 to 16: the star columns per line)
//! # sigma_unit = rad             (or arcsec)
//! time,status,stars,b1_x,b1_y,b1_z,r1_x,r1_y,r1_z,sigma_1,…,b8_x,…,sigma_8
//! ```
//!
//! One line is one frame: its status (`valid`, `no_stars`, `sun`, `moon`), the number of stars
//! it carries, and for each star the measured unit vector in the body frame (`b`, the tracker's
//! mounting already applied), the catalog unit vector in the inertial frame (`r`, J2000) and the
//! 1-sigma of the measured direction. The columns of stars beyond `stars` are empty; a blind
//! frame carries none. A non-finite number, a direction off unit norm by more than 1e-6, a
//! sigma ≤ 0, or values where none belong reject the whole frame, naming the column. A valid
//! frame whose stars do not fix an attitude (fewer than two, or collinear) is read as a
//! `no_stars` frame and counted in the report's `quest` counts.

use std::fmt::Write as _;

use nalgebra::Vector3;
use padstream_messages::StarStatus;

use crate::formats::record_errors::{BadKind, ReadError};
use crate::formats::telemetry_header::{
    SensorFile, TELEMETRY_STAR_FORMAT, clock, declared, header_err, mission, unit_scale,
};
use crate::formats::validation::{
    Collector, Fault, InputOptions, Sections, check_order, fields, number,
};
use crate::sensors::quest::StarObservation;
use crate::sensors::star_vectors::{MAX_STARS_PER_FRAME, SolveCounts, StarVectorFrame, solve};
use crate::telemetry::StarFrame;
use crate::time::MissionTime;
use crate::time::calendar::{TaiNs, format_seconds};

/// Star directions may be off unit norm by this much (files printed with 7 or more digits).
pub const UNIT_VECTOR_TOLERANCE: f64 = 1e-6;

/// The names of star `i`'s seven columns (1-based in the file).
fn star_columns(i: usize) -> [String; 7] {
    let n = i + 1;
    [
        format!("b{n}_x"),
        format!("b{n}_y"),
        format!("b{n}_z"),
        format!("r{n}_x"),
        format!("r{n}_y"),
        format!("r{n}_z"),
        format!("sigma_{n}"),
    ]
}

/// The column line of a file with `max_stars` star column sets.
pub fn column_line(max_stars: usize) -> String {
    let mut line = String::from("time,status,stars");
    for i in 0..max_stars {
        for c in star_columns(i) {
            line.push(',');
            line.push_str(&c);
        }
    }
    line
}

fn unit(v: Vector3<f64>, column: &str) -> Result<Vector3<f64>, Fault> {
    let off = (v.norm() - 1.0).abs();
    if off > UNIT_VECTOR_TOLERANCE {
        return Err(Fault::at(
            column,
            BadKind::NonUnitVector,
            format!("the direction's norm is off 1 by {off:.3e}"),
        ));
    }
    Ok(v)
}

/// Reads the frames of a star-vector file (header already split), times relative to
/// `run_epoch`, each solved by QUEST.
pub(crate) fn parse_star_vectors(
    s: &Sections<'_>,
    file: &str,
    options: &InputOptions,
    run_epoch: TaiNs,
) -> Result<SensorFile<StarFrame>, ReadError> {
    let clock = clock(s, file)?;
    let sigma_scale = unit_scale(declared(s, file, "sigma_unit", &["rad", "arcsec"])?);
    let max_text = s.meta("max_stars").unwrap_or("");
    let max_stars = max_text
        .parse::<usize>()
        .ok()
        .filter(|n| (1..=MAX_STARS_PER_FRAME).contains(n))
        .ok_or_else(|| {
            header_err(
                file,
                s.columns_line,
                format!(
                    "header `max_stars`: `{max_text}` is not a star count in 1..={MAX_STARS_PER_FRAME}"
                ),
            )
        })?;
    let expected = column_line(max_stars);
    if s.columns != expected {
        return Err(header_err(
            file,
            s.columns_line,
            format!(
                "missing header: `max_stars = {max_stars}` gives the column line `{}…`, found `{}`",
                &expected[..expected.len().min(60)],
                s.columns.chars().take(60).collect::<String>()
            ),
        ));
    }
    let names: Vec<[String; 7]> = (0..max_stars).map(star_columns).collect();
    let width = 3 + 7 * max_stars;
    let mut c = Collector::new(file, options.on_bad_record, options.owned.star());
    let mut frames = Vec::new();
    let mut counts = SolveCounts::default();
    let mut last_time: Option<i64> = None;
    for l in &s.data {
        c.record();
        let parsed = (|| -> Result<StarVectorFrame, Fault> {
            let f = fields(l, width)?;
            let t = mission(clock.read(f[0])?.0, run_epoch, "time")?;
            let status = f[1]
                .parse::<StarStatus>()
                .map_err(|e| Fault::at("status", BadKind::Status, e.to_string()))?;
            let n = f[2]
                .parse::<usize>()
                .ok()
                .filter(|&n| n <= max_stars)
                .ok_or_else(|| {
                    Fault::at(
                        "stars",
                        BadKind::Unparseable,
                        format!("`{}` is not a star count in 0..={max_stars}", f[2]),
                    )
                })?;
            if !status.is_valid() && n > 0 {
                return Err(Fault::at(
                    "stars",
                    BadKind::Status,
                    format!("a `{status}` frame carries no stars"),
                ));
            }
            let mut stars = Vec::with_capacity(n);
            for (i, cols) in names.iter().enumerate() {
                let values = &f[3 + 7 * i..10 + 7 * i];
                if i >= n {
                    if let Some(j) = values.iter().position(|v| !v.is_empty()) {
                        return Err(Fault::at(
                            &cols[j],
                            BadKind::Status,
                            format!("the frame has {n} stars: star {} must be empty", i + 1),
                        ));
                    }
                    continue;
                }
                let mut x = [0.0; 7];
                for (k, v) in x.iter_mut().enumerate() {
                    *v = number(values[k], &cols[k])?;
                }
                let sigma = x[6];
                if sigma <= 0.0 {
                    return Err(Fault::at(
                        &cols[6],
                        BadKind::Sigma,
                        format!("sigma `{}` is not positive", values[6]),
                    ));
                }
                stars.push(StarObservation {
                    body: unit(Vector3::new(x[0], x[1], x[2]), &cols[0])?,
                    reference: unit(Vector3::new(x[3], x[4], x[5]), &cols[3])?,
                    sigma_rad: sigma * sigma_scale,
                });
            }
            check_order(t, last_time, "time")?;
            last_time = Some(t);
            Ok(StarVectorFrame {
                time: MissionTime(t),
                seq: 0,
                status,
                stars,
            })
        })();
        match parsed {
            Ok(v) => {
                c.accept();
                frames.push(v);
            }
            Err(f) => c.reject(l.line, f)?,
        }
    }
    let records = frames
        .iter_mut()
        .enumerate()
        .map(|(i, v)| {
            v.seq = i as u64;
            let (frame, how) = solve(v);
            counts.add(how);
            frame
        })
        .collect();
    let mut report = c.finish()?;
    report.quest = Some(counts);
    Ok(SensorFile {
        records,
        epoch: run_epoch,
        report,
    })
}

/// Writes frames in the star-vector form: TAI seconds from `epoch`, rad, every number in
/// shortest round-trip form, so that reading the file back solves the same attitudes bit for
/// bit.
#[derive(Debug)]
pub struct StarVectorWriter<W: std::io::Write> {
    out: W,
    max_stars: usize,
    epoch_label: String,
    line: String,
}

impl<W: std::io::Write> StarVectorWriter<W> {
    /// Writes the header of a file with `max_stars` star columns (1..=16).
    pub fn new(
        mut out: W,
        epoch_label: &str,
        max_stars: usize,
        source: &str,
    ) -> std::io::Result<Self> {
        let max_stars = max_stars.clamp(1, MAX_STARS_PER_FRAME);
        writeln!(out, "{TELEMETRY_STAR_FORMAT}")?;
        writeln!(out, "# source = {source}")?;
        writeln!(out, "# form = vectors")?;
        writeln!(out, "# time_system = TAI")?;
        writeln!(out, "# time = seconds")?;
        writeln!(out, "# epoch = {epoch_label}")?;
        writeln!(out, "# max_stars = {max_stars}")?;
        writeln!(out, "# sigma_unit = rad")?;
        writeln!(out, "{}", column_line(max_stars))?;
        Ok(StarVectorWriter {
            out,
            max_stars,
            epoch_label: epoch_label.to_string(),
            line: String::new(),
        })
    }

    /// Writes one frame (stars beyond `max_stars` are an error of the caller: the tracker
    /// reports at most that many).
    pub fn write(&mut self, f: &StarVectorFrame) -> std::io::Result<()> {
        if f.stars.len() > self.max_stars {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!(
                    "frame at {} ns has {} stars, the file {} (epoch {})",
                    f.time.ns(),
                    f.stars.len(),
                    self.max_stars,
                    self.epoch_label
                ),
            ));
        }
        self.line.clear();
        let _ = write!(
            self.line,
            "{},{},{}",
            format_seconds(f.time.ns()),
            f.status,
            f.stars.len()
        );
        for i in 0..self.max_stars {
            match f.stars.get(i) {
                Some(o) => {
                    for v in o.body.iter().chain(o.reference.iter()) {
                        let _ = write!(self.line, ",{v}");
                    }
                    let _ = write!(self.line, ",{}", o.sigma_rad);
                }
                None => self.line.push_str(",,,,,,,"),
            }
        }
        self.line.push('\n');
        self.out.write_all(self.line.as_bytes())
    }

    /// Flushes and returns the writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}
