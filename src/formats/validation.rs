//! What happens to a bad record of an input file: the policy, the reasons, the report.
//!
//! Inputs are untrusted (architecture.md). Every data line of a sensor file is checked on its
//! own; a bad one is rejected with its file, line, column and reason, counted, and — under the
//! default policy — skipped, so nothing after it is lost. Under `fail` the first bad record
//! ends the read with that message.

use std::collections::BTreeMap;
use std::fmt;

use serde::Serialize;

use crate::formats::bounded_read::{DEFAULT_MAX_RECORD_BYTES, oversize, oversize_reason};
use crate::formats::record_errors::{BadKind, ReadError};
use crate::sensors::gyro_geometry::AxisSwitch;
use crate::sensors::star_vectors::SolveCounts;

/// What to do with a bad record.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum OnBadRecord {
    /// Reject it, count it, go on with the next line.
    #[default]
    Skip,
    /// Stop the read at it with an error.
    Fail,
}

impl OnBadRecord {
    /// `skip` or `fail`.
    pub fn name(self) -> &'static str {
        match self {
            OnBadRecord::Skip => "skip",
            OnBadRecord::Fail => "fail",
        }
    }
}

impl std::str::FromStr for OnBadRecord {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "skip" => Ok(OnBadRecord::Skip),
            "fail" => Ok(OnBadRecord::Fail),
            other => Err(format!("`{other}` is neither `skip` nor `fail`")),
        }
    }
}

/// The default absurd-rate limit, rad/s (≈ 57°/s): well above any attitude slew, far below what
/// a corrupted increment (a bit flip in the exponent, a unit slip of 1000) gives.
pub const DEFAULT_MAX_RATE_RAD_S: f64 = 1.0;

/// Which files a reader answers for. Each node of a run reads what it needs, but only the
/// replay of a file enforces the policy on it and logs its bad records; a file the reader does
/// not own is read with `skip` and quietly (its rejections are still counted in the report).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FilesOwned {
    /// Gyro and star files.
    #[default]
    All,
    /// The gyro file only.
    Gyro,
    /// The star file only.
    Star,
    /// Neither (the reports still count and keep them).
    Nothing,
}

impl FilesOwned {
    /// Whether the gyro file's rejections are logged.
    pub fn gyro(self) -> bool {
        matches!(self, FilesOwned::All | FilesOwned::Gyro)
    }

    /// Whether the star file's rejections are logged.
    pub fn star(self) -> bool {
        matches!(self, FilesOwned::All | FilesOwned::Star)
    }
}

/// How sensor files are read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputOptions {
    /// Skip or fail on a bad record.
    pub on_bad_record: OnBadRecord,
    /// A gyro sample whose rate about any axis exceeds this (rad/s) is rejected.
    pub max_rate_rad_s: f64,
    /// Which files this reader enforces the policy on and logs rejections of.
    pub owned: FilesOwned,
    /// The longest line a file may have, bytes without its line feed: a longer data line is
    /// a bad record, a longer header line refuses the file, and no more than this is ever held
    /// of one line ([`crate::formats::bounded_read`]).
    pub max_record_bytes: usize,
}

impl Default for InputOptions {
    fn default() -> Self {
        InputOptions {
            on_bad_record: OnBadRecord::Skip,
            max_rate_rad_s: DEFAULT_MAX_RATE_RAD_S,
            owned: FilesOwned::All,
            max_record_bytes: DEFAULT_MAX_RECORD_BYTES,
        }
    }
}

/// One rejected record.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BadRecord {
    /// 1-based line number in the file.
    pub line: usize,
    /// The column at fault, if one is.
    pub column: Option<String>,
    /// The class of fault.
    pub kind: BadKind,
    /// What exactly is wrong.
    pub reason: String,
}

/// A record's fault before its line is known: what the per-record parsers return.
#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    /// The column at fault, if one is.
    pub column: Option<String>,
    /// The class of fault.
    pub kind: BadKind,
    /// What exactly is wrong.
    pub reason: String,
}

impl Fault {
    /// A fault of `column`.
    pub fn at(column: &str, kind: BadKind, reason: impl Into<String>) -> Fault {
        Fault {
            column: Some(column.to_string()),
            kind,
            reason: reason.into(),
        }
    }

    /// A fault of the whole record.
    pub fn record(kind: BadKind, reason: impl Into<String>) -> Fault {
        Fault {
            column: None,
            kind,
            reason: reason.into(),
        }
    }
}

/// How many rejections a report keeps verbatim (the rest are only counted).
pub const REPORTED_RECORDS: usize = 20;

/// What reading one input file found.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct InputReport {
    /// The file.
    pub file: String,
    /// Data lines read (blank and comment lines aside).
    pub records: u64,
    /// Records accepted.
    pub accepted: u64,
    /// Records rejected.
    pub rejected: u64,
    /// Rejections per kind.
    pub by_kind: BTreeMap<&'static str, u64>,
    /// The first [`REPORTED_RECORDS`] rejections.
    pub first: Vec<BadRecord>,
    /// For a star-vector file, what QUEST made of the accepted frames.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub quest: Option<SolveCounts>,
    /// For a gyro-package file, every change of the gyros in use (mission time).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub gyro_switches: Vec<AxisSwitch>,
}

impl InputReport {
    /// An empty report of `file`.
    pub fn new(file: &str) -> InputReport {
        InputReport {
            file: file.to_string(),
            ..InputReport::default()
        }
    }

    /// `file:line: column `c`: reason` of a rejection.
    pub fn describe(&self, bad: &BadRecord) -> String {
        format_bad(&self.file, bad)
    }
}

fn format_bad(file: &str, bad: &BadRecord) -> String {
    let column = bad
        .column
        .as_ref()
        .map(|c| format!("column `{c}`: "))
        .unwrap_or_default();
    format!("{file}:{}: {column}{}", bad.line, bad.reason)
}

impl fmt::Display for InputReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: {} records, {} accepted, {} rejected",
            self.file, self.records, self.accepted, self.rejected
        )
    }
}

/// Applies the policy to the records of one file while they are parsed.
#[derive(Debug)]
pub struct Collector {
    policy: OnBadRecord,
    log: bool,
    report: InputReport,
}

impl Collector {
    /// A collector for `file`; `owned`: the reader answers for the file (see [`FilesOwned`]):
    /// the policy applies and each listed rejection is logged as it is found.
    pub fn new(file: &str, policy: OnBadRecord, owned: bool) -> Collector {
        Collector {
            policy: if owned { policy } else { OnBadRecord::Skip },
            log: owned,
            report: InputReport::new(file),
        }
    }

    /// Counts a data line.
    pub fn record(&mut self) {
        self.report.records += 1;
    }

    /// Counts an accepted record.
    pub fn accept(&mut self) {
        self.report.accepted += 1;
    }

    /// Rejects the record of `line`; under `fail` this is the error that ends the read.
    pub fn reject(&mut self, line: usize, fault: Fault) -> Result<(), ReadError> {
        let bad = BadRecord {
            line,
            column: fault.column,
            kind: fault.kind,
            reason: fault.reason,
        };
        if self.policy == OnBadRecord::Fail {
            return Err(ReadError::Format {
                file: self.report.file.clone(),
                line,
                column: bad.column,
                reason: bad.reason,
            });
        }
        self.report.rejected += 1;
        *self.report.by_kind.entry(bad.kind.name()).or_default() += 1;
        if self.report.first.len() < REPORTED_RECORDS {
            if self.log {
                tracing::warn!("rejected {}", format_bad(&self.report.file, &bad));
            }
            self.report.first.push(bad);
        }
        Ok(())
    }

    /// The report; a file of which no record was accepted is an error, since a run on it
    /// would end with an empty product and look like success.
    pub fn finish(self) -> Result<InputReport, ReadError> {
        if self.report.accepted == 0 {
            return Err(ReadError::NothingAccepted {
                file: self.report.file.clone(),
                records: self.report.records,
                first: self
                    .report
                    .first
                    .first()
                    .map(|b| format_bad(&self.report.file, b)),
            });
        }
        if self.log && self.report.rejected > REPORTED_RECORDS as u64 {
            tracing::warn!(
                "{}: {} more rejected records not listed",
                self.report.file,
                self.report.rejected - REPORTED_RECORDS as u64
            );
        }
        Ok(self.report)
    }
}

/// One data line of a file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DataLine<'a> {
    /// 1-based line number.
    pub line: usize,
    /// Its text, or `None` if it is not UTF-8 or is over the record limit.
    pub text: Option<&'a str>,
    /// Whether a line feed ended it.
    pub terminated: bool,
    /// The record limit it is over, if it is.
    pub over_limit: Option<usize>,
}

/// A file split into its header (the format line, `key = value` lines) and data lines.
#[derive(Debug, Clone, PartialEq)]
pub struct Sections<'a> {
    /// The header's `key = value` pairs, in order.
    pub meta: Vec<(String, String)>,
    /// The column line.
    pub columns: &'a str,
    /// Its line number.
    pub columns_line: usize,
    /// The lines after it (blank and `#` lines left out).
    pub data: Vec<DataLine<'a>>,
}

impl Sections<'_> {
    /// The value of header key `key`.
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.meta
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// Splits `bytes` into sections. A missing format line, an empty file, a header that is not
/// text, has a line over `limit` bytes or has no column line are errors of the whole file:
/// nothing in it can be trusted. A data line over `limit` is kept as a bad record.
pub fn split_sections<'a>(
    bytes: &'a [u8],
    file: &str,
    format_line: &str,
    limit: usize,
) -> Result<Sections<'a>, ReadError> {
    let err = |line: usize, reason: String| ReadError::Format {
        file: file.to_string(),
        line,
        column: None,
        reason,
    };
    if bytes.iter().all(u8::is_ascii_whitespace) {
        return Err(err(1, "the file is empty".into()));
    }
    let mut lines = bytes
        .split_inclusive(|&b| b == b'\n')
        .enumerate()
        .map(|(i, raw)| {
            let terminated = raw.last() == Some(&b'\n');
            let body = raw.strip_suffix(b"\n").unwrap_or(raw);
            let long = oversize(body, limit);
            let body = body.strip_suffix(b"\r").unwrap_or(body);
            DataLine {
                line: i + 1,
                text: if long {
                    None
                } else {
                    std::str::from_utf8(body).ok()
                },
                terminated,
                over_limit: long.then_some(limit),
            }
        });
    let first = lines.next();
    if let Some(l) = first
        && l.over_limit.is_some()
    {
        return Err(err(1, oversize_reason(limit)));
    }
    let first = first.and_then(|l| l.text).unwrap_or("");
    if first.trim_end() != format_line {
        return Err(err(
            1,
            format!(
                "missing header: expected `{format_line}` as the first line, found `{}`",
                first.chars().take(60).collect::<String>()
            ),
        ));
    }
    let mut meta = Vec::new();
    let mut declared: Vec<(String, String, usize)> = Vec::new();
    let mut columns = None;
    for l in lines.by_ref() {
        if l.over_limit.is_some() {
            return Err(err(l.line, format!("header: {}", oversize_reason(limit))));
        }
        let Some(text) = l.text else {
            return Err(err(l.line, "the header is not UTF-8 text".into()));
        };
        if let Some(h) = text.strip_prefix('#') {
            if let Some((k, v)) = h.split_once('=') {
                let (k, v) = (k.trim(), v.trim());
                // Which of two values to believe is not ours to guess: the file is refused.
                if let Some((_, first, at)) = declared.iter().find(|(key, _, _)| key == k)
                    && first != v
                {
                    return Err(err(
                        l.line,
                        format!(
                            "header `{k}` declared again as `{v}`; line {at} declared `{first}`"
                        ),
                    ));
                }
                declared.push((k.to_string(), v.to_string(), l.line));
                meta.push((k.to_string(), v.to_string()));
            }
            continue;
        }
        if text.trim().is_empty() {
            continue;
        }
        columns = Some((text.trim_end(), l.line));
        break;
    }
    let Some((columns, columns_line)) = columns else {
        return Err(err(
            bytes.split(|&b| b == b'\n').count().max(1),
            "missing header: no column line".into(),
        ));
    };
    let data = lines
        .filter(|l| {
            l.text
                .is_none_or(|t| !t.trim().is_empty() && !t.starts_with('#'))
        })
        .collect();
    Ok(Sections {
        meta,
        columns,
        columns_line,
        data,
    })
}

/// The fields of a data line, or the fault that stops it being one: not text, truncated, or
/// not `expected` fields.
pub fn fields<'a>(l: &DataLine<'a>, expected: usize) -> Result<Vec<&'a str>, Fault> {
    if let Some(limit) = l.over_limit {
        return Err(Fault::record(BadKind::Oversize, oversize_reason(limit)));
    }
    let Some(text) = l.text else {
        return Err(Fault::record(
            BadKind::Encoding,
            "the line is not UTF-8 text",
        ));
    };
    if !l.terminated {
        return Err(Fault::record(
            BadKind::Truncated,
            "truncated last line (no line feed): the tail of an interrupted write",
        ));
    }
    let f: Vec<&str> = text.split(',').map(str::trim).collect();
    if f.len() != expected {
        return Err(Fault::record(
            BadKind::ColumnCount,
            format!("{} fields, expected {expected}", f.len()),
        ));
    }
    Ok(f)
}

/// A finite number in `column`.
pub fn number(text: &str, column: &str) -> Result<f64, Fault> {
    let v: f64 = text.parse().map_err(|_| {
        Fault::at(
            column,
            BadKind::Unparseable,
            format!("`{text}` is not a number"),
        )
    })?;
    if !v.is_finite() {
        return Err(Fault::at(
            column,
            BadKind::NotFinite,
            format!("`{text}` is not finite"),
        ));
    }
    Ok(v)
}

/// Checks that `t` (ns) comes after the last accepted record's time.
pub fn check_order(t: i64, last: Option<i64>, column: &str) -> Result<(), Fault> {
    match last {
        Some(prev) if t == prev => Err(Fault::at(
            column,
            BadKind::DuplicateTime,
            format!("duplicate time stamp: {t} ns again"),
        )),
        Some(prev) if t < prev => Err(Fault::at(
            column,
            BadKind::TimeBackwards,
            format!(
                "time goes backwards: {t} ns after {prev} ns ({} ns earlier)",
                prev - t
            ),
        )),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sections_and_lines() {
        let text = b"# fmt/1\n# a = b c\n# free comment\nt,x\n1,2\n\n# note\n3,4";
        let s = split_sections(text, "f.csv", "# fmt/1", 64).unwrap();
        assert_eq!(s.meta("a"), Some("b c"));
        // The same declaration twice, with the same value, is harmless.
        let twice = b"# fmt/1\n# a = b\n# a = b\nt,x\n";
        assert_eq!(
            split_sections(twice, "f.csv", "# fmt/1", 64)
                .unwrap()
                .meta("a"),
            Some("b")
        );
        assert_eq!(s.columns, "t,x");
        assert_eq!(s.columns_line, 4);
        assert_eq!(s.data.len(), 2);
        assert_eq!(s.data[0].line, 5);
        assert!(s.data[0].terminated);
        assert_eq!(s.data[1].line, 8);
        assert!(!s.data[1].terminated);
        assert_eq!(fields(&s.data[1], 2).unwrap_err().kind, BadKind::Truncated);
        assert_eq!(
            fields(&s.data[0], 3).unwrap_err().kind,
            BadKind::ColumnCount
        );
    }

    #[test]
    fn a_line_over_the_limit_is_a_bad_record_or_a_bad_header() {
        let long = "9".repeat(65);
        let text = format!("# fmt/1\nt,x\n1,2\n{long}\n3,4\n");
        let s = split_sections(text.as_bytes(), "f.csv", "# fmt/1", 64).unwrap();
        assert_eq!(s.data.len(), 3);
        let f = fields(&s.data[1], 2).unwrap_err();
        assert_eq!(f.kind, BadKind::Oversize);
        assert_eq!(
            f.reason,
            "the line is longer than the record limit of 64 bytes"
        );
        assert!(fields(&s.data[2], 2).is_ok());
        // 64 bytes (and a CR) are within the limit.
        let at = format!("# fmt/1\nt,x\n{}\r\n", "9".repeat(64));
        let s = split_sections(at.as_bytes(), "f.csv", "# fmt/1", 64).unwrap();
        assert_eq!(s.data[0].over_limit, None);
        let header = format!("# fmt/1\n# a = {long}\nt,x\n");
        let e = split_sections(header.as_bytes(), "f.csv", "# fmt/1", 64)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "f.csv:2: header: the line is longer than the record limit of 64 bytes"
        );
    }

    #[test]
    fn a_file_with_nothing_accepted_is_an_error() {
        let c = Collector::new("f.csv", OnBadRecord::Skip, false);
        assert_eq!(
            c.finish().unwrap_err().to_string(),
            "f.csv: no record accepted: the file has no data lines"
        );
        let mut c = Collector::new("f.csv", OnBadRecord::Skip, false);
        for line in [4, 5] {
            c.record();
            c.reject(
                line,
                Fault::at("x", BadKind::NotFinite, "`NaN` is not finite"),
            )
            .unwrap();
        }
        assert_eq!(
            c.finish().unwrap_err().to_string(),
            "f.csv: no record accepted: all 2 data lines were rejected; the first: \
             f.csv:4: column `x`: `NaN` is not finite"
        );
        let mut c = Collector::new("f.csv", OnBadRecord::Skip, false);
        c.record();
        c.accept();
        assert_eq!(c.finish().unwrap().accepted, 1);
    }

    #[test]
    fn whole_file_errors() {
        for (text, want) in [
            (&b""[..], "f.csv:1: the file is empty"),
            (b"  \n\n", "the file is empty"),
            (b"t,x\n1,2\n", "f.csv:1: missing header: expected `# fmt/1`"),
            (b"# fmt/1\n# a = b\n", "missing header: no column line"),
            (b"\xff\xfe\n", "missing header"),
            (
                b"# fmt/1\n# time_system = TAI\n# epoch = 0\n# time_system = UTC\nt,x\n",
                "f.csv:4: header `time_system` declared again as `UTC`; line 2 declared `TAI`",
            ),
        ] {
            let e = split_sections(text, "f.csv", "# fmt/1", 64)
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{e}");
        }
    }

    #[test]
    fn the_policy_decides_skip_or_stop() {
        let mut c = Collector::new("f.csv", OnBadRecord::Skip, false);
        for line in 1..=25 {
            c.record();
            c.reject(
                line,
                Fault::at("x", BadKind::NotFinite, "`NaN` is not finite"),
            )
            .unwrap();
        }
        c.record();
        c.accept();
        let r = c.finish().unwrap();
        assert_eq!(r.rejected, 25);
        assert_eq!(r.first.len(), REPORTED_RECORDS);
        assert_eq!(r.by_kind["not_finite"], 25);
        assert_eq!(
            r.describe(&r.first[2]),
            "f.csv:3: column `x`: `NaN` is not finite"
        );
        let mut c = Collector::new("f.csv", OnBadRecord::Fail, true);
        let e = c
            .reject(
                7,
                Fault::record(BadKind::ColumnCount, "3 fields, expected 4"),
            )
            .unwrap_err();
        assert_eq!(e.to_string(), "f.csv:7: 3 fields, expected 4");
    }

    #[test]
    fn order_and_numbers() {
        assert_eq!(
            check_order(5, Some(5), "t").unwrap_err().kind,
            BadKind::DuplicateTime
        );
        assert_eq!(
            check_order(4, Some(5), "t").unwrap_err().kind,
            BadKind::TimeBackwards
        );
        assert!(check_order(6, Some(5), "t").is_ok());
        assert_eq!(number("NaN", "x").unwrap_err().kind, BadKind::NotFinite);
        assert_eq!(number("-inf", "x").unwrap_err().kind, BadKind::NotFinite);
        assert_eq!(number("1.2.3", "x").unwrap_err().kind, BadKind::Unparseable);
        assert_eq!(number("", "x").unwrap_err().kind, BadKind::Unparseable);
        assert_eq!(number("-1.5e-3", "x").unwrap(), -1.5e-3);
    }
}
