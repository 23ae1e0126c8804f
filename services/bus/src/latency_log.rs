//! A node's latency log (`padstream::nodes::latency` reads it): one CSV line per message
//! sent or received, with its wall-clock time, written as it goes through a buffer. Held in
//! memory until the end it would grow by a line a message for the whole run.

use std::io::Write;
use std::path::{Path, PathBuf};

/// The clock of every latency log: wall time, ns since the UNIX epoch (one machine, so one
/// clock for all the nodes).
pub fn wall_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::SystemTime::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

/// An open latency log.
pub struct LatencyLog {
    path: PathBuf,
    out: std::io::BufWriter<std::fs::File>,
}

impl LatencyLog {
    /// Creates the log at `path` (and its directory) with the CSV `header`.
    pub fn create(path: &Path, header: &str) -> Result<LatencyLog, String> {
        let io = |e: std::io::Error| format!("{}: {e}", path.display());
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let mut out = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
        writeln!(out, "{header}").map_err(io)?;
        Ok(LatencyLog {
            path: path.to_path_buf(),
            out,
        })
    }

    /// Appends one line.
    pub fn record(&mut self, line: std::fmt::Arguments<'_>) -> Result<(), String> {
        writeln!(self.out, "{line}").map_err(|e| format!("{}: {e}", self.path.display()))
    }

    /// Flushes the log.
    pub fn finish(mut self) -> Result<(), String> {
        self.out
            .flush()
            .map_err(|e| format!("{}: {e}", self.path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_follow_the_header_in_order() {
        let dir =
            std::env::temp_dir().join(format!("padstream-latency-log-{}", std::process::id()));
        let path = dir.join("sub/log.csv");
        let mut log = LatencyLog::create(&path, "time_ns,wall_ns").expect("create");
        for k in 0..3 {
            log.record(format_args!("{k},{}", 10 * k)).expect("record");
        }
        log.finish().expect("flush");
        let text = std::fs::read_to_string(&path).expect("read");
        assert_eq!(text, "time_ns,wall_ns\n0,0\n1,10\n2,20\n");
        assert!(LatencyLog::create(Path::new("/proc/no/such/dir/log.csv"), "x").is_err());
        let _ = std::fs::remove_dir_all(dir);
    }
}
