//! What can be wrong with a telemetry file or one of its records: the error of a file that
//! cannot be read, and the classes of rejected records that `summary.json` counts.
//!
//! Both the CSV dialect ([`super::csv`]) and the record checks ([`super::validation`]) speak
//! this vocabulary, so it sits below them.

use std::io;

use serde::Serialize;

/// Why a telemetry file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be opened or read.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// The underlying error.
        source: io::Error,
    },
    /// A line is malformed.
    #[error("{file}:{line}: {}{reason}", column.as_ref().map(|c| format!("column `{c}`: ")).unwrap_or_default())]
    Format {
        /// The file.
        file: String,
        /// 1-based line number.
        line: usize,
        /// The column, when one field is at fault.
        column: Option<String>,
        /// What is wrong.
        reason: String,
    },
    /// The file was read, but not one record of it was accepted: every data line was rejected,
    /// or there was none.
    #[error("{file}: no record accepted: {}", match (records, first) {
        (0, _) => "the file has no data lines".to_string(),
        (n, Some(f)) => format!("all {n} data lines were rejected; the first: {f}"),
        (n, None) => format!("all {n} data lines were rejected"),
    })]
    NothingAccepted {
        /// The file.
        file: String,
        /// Its data lines.
        records: u64,
        /// The first rejection, `file:line: reason`.
        first: Option<String>,
    },
    /// Every record was read, but the data as a whole cannot serve (too few samples, a
    /// constant channel, an option that does not fit the file).
    #[error("{file}: {}{reason}", column.as_ref().map(|c| format!("column `{c}`: ")).unwrap_or_default())]
    Unusable {
        /// The file.
        file: String,
        /// The column, when one is at fault.
        column: Option<String>,
        /// What is wrong.
        reason: String,
    },
}

/// Why a record was rejected; the names are what `summary.json` counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BadKind {
    /// Not UTF-8 text.
    Encoding,
    /// More or fewer fields than the column line.
    ColumnCount,
    /// A field that is not a number.
    Unparseable,
    /// NaN or ±Inf.
    NotFinite,
    /// A time stamp that cannot be read.
    Time,
    /// Earlier than the record before it.
    TimeBackwards,
    /// The same time stamp as the record before it.
    DuplicateTime,
    /// A quaternion whose norm is off 1 by more than the tolerance.
    NonUnitQuaternion,
    /// A star direction whose norm is off 1 by more than the tolerance.
    NonUnitVector,
    /// A 1-sigma that is not positive.
    Sigma,
    /// A gyro rate above the configured limit.
    AbsurdRate,
    /// A status name the format does not have, or fields a blind frame must leave empty.
    Status,
    /// The last line has no line feed: the tail of an interrupted write.
    Truncated,
    /// A line longer than the record limit.
    Oversize,
}

impl BadKind {
    /// The snake-case name.
    pub fn name(self) -> &'static str {
        match self {
            BadKind::Encoding => "encoding",
            BadKind::ColumnCount => "column_count",
            BadKind::Unparseable => "unparseable",
            BadKind::NotFinite => "not_finite",
            BadKind::Time => "time",
            BadKind::TimeBackwards => "time_backwards",
            BadKind::DuplicateTime => "duplicate_time",
            BadKind::NonUnitQuaternion => "non_unit_quaternion",
            BadKind::NonUnitVector => "non_unit_vector",
            BadKind::Sigma => "sigma",
            BadKind::AbsurdRate => "absurd_rate",
            BadKind::Status => "status",
            BadKind::Truncated => "truncated",
            BadKind::Oversize => "oversize",
        }
    }
}
