//! Reading a text file whose lines may be endless: every reader of an input file goes through
//! here, so no line of a file can make a node allocate more than the record limit.
//!
//! A line longer than the limit keeps only its first `limit + 1` bytes: the rest is read and
//! dropped as it streams past. The kept prefix is still over the limit, so the parser that
//! splits the lines ([`super::validation::split_sections`], [`super::csv::parse_csv`]) sees an
//! oversize line at its own line number and rejects it as a bad record (or, in a header,
//! refuses the file). Memory stays bounded by the well-formed part of the file.

use std::io::{BufRead, BufReader, Read};
use std::path::Path;

use crate::formats::record_errors::ReadError;

/// The default per-record limit, bytes of one line without its line feed: 64 KiB, some 300
/// times the longest line padstream writes (a star-vector frame with every slot filled).
pub const DEFAULT_MAX_RECORD_BYTES: usize = 64 * 1024;

/// The smallest limit one may configure: below it a telemetry header line would not fit.
pub const MIN_MAX_RECORD_BYTES: usize = 256;

/// The largest limit one may configure (16 MiB).
pub const MAX_MAX_RECORD_BYTES: usize = 16 << 20;

/// The largest configuration file read whole (a launch file, a scenario, a filter tuning):
/// 1 MiB, some hundred times the largest one shipped.
pub const SMALL_FILE_LIMIT: usize = 1 << 20;

/// Whether `line` (its bytes without the line feed) is over `limit`.
pub fn oversize(line: &[u8], limit: usize) -> bool {
    line.strip_suffix(b"\r").unwrap_or(line).len() > limit
}

/// The sentence a reader gives for an oversize line.
pub fn oversize_reason(limit: usize) -> String {
    format!("the line is longer than the record limit of {limit} bytes")
}

/// Reads `path`, cutting each line longer than `limit` bytes to `limit + 1` bytes.
pub fn read_bounded(path: &Path, limit: usize) -> Result<Vec<u8>, ReadError> {
    let file = path.display().to_string();
    let f = std::fs::File::open(path).map_err(|source| ReadError::Io {
        file: file.clone(),
        source,
    })?;
    read_bounded_from(BufReader::with_capacity(1 << 16, f), limit)
        .map_err(|source| ReadError::Io { file, source })
}

/// [`read_bounded`] on any reader.
pub fn read_bounded_from(mut r: impl BufRead, limit: usize) -> std::io::Result<Vec<u8>> {
    let mut out = Vec::new();
    // Bytes of the current line kept so far (its line feed not counted).
    let mut kept = 0usize;
    loop {
        let buf = match r.fill_buf() {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        if buf.is_empty() {
            return Ok(out);
        }
        let (chunk, ends_line) = match buf.iter().position(|&b| b == b'\n') {
            Some(i) => (&buf[..=i], true),
            None => (buf, false),
        };
        let body = chunk.len() - usize::from(ends_line);
        let room = (limit + 1).saturating_sub(kept);
        out.extend_from_slice(&chunk[..body.min(room)]);
        if ends_line {
            out.push(b'\n');
            kept = 0;
        } else {
            kept += body.min(room);
        }
        let used = chunk.len();
        r.consume(used);
    }
}

/// Reads `path` as text, lines bounded as [`read_bounded`] bounds them; bytes that are not
/// UTF-8 are replaced (the parsers report the line).
pub fn read_bounded_text(path: &Path, limit: usize) -> Result<String, ReadError> {
    let bytes = read_bounded(path, limit)?;
    Ok(match String::from_utf8(bytes) {
        Ok(s) => s,
        Err(e) => String::from_utf8_lossy(e.as_bytes()).into_owned(),
    })
}

/// Reads at most `limit` bytes of a small file that is read whole (a launch file, a
/// scenario): a larger one is refused rather than loaded.
pub fn read_small_text(path: &Path, limit: usize) -> std::io::Result<String> {
    let f = std::fs::File::open(path)?;
    let mut bytes = Vec::new();
    f.take(limit as u64 + 1).read_to_end(&mut bytes)?;
    if bytes.len() > limit {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("the file is larger than {limit} bytes"),
        ));
    }
    String::from_utf8(bytes)
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reader that yields `n` bytes of `x` with no line feed, in small reads, then a line.
    struct Endless {
        left: usize,
        tail: &'static [u8],
    }

    impl Read for Endless {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            if self.left > 0 {
                let n = self.left.min(buf.len()).min(4096);
                buf[..n].fill(b'x');
                self.left -= n;
                return Ok(n);
            }
            let n = self.tail.len().min(buf.len());
            buf[..n].copy_from_slice(&self.tail[..n]);
            self.tail = &self.tail[n..];
            Ok(n)
        }
    }

    #[test]
    fn a_long_line_keeps_one_byte_over_the_limit() {
        let r = std::io::BufReader::with_capacity(
            512,
            Endless {
                left: 50_000_000,
                tail: b"\nok,1\n",
            },
        );
        let out = read_bounded_from(r, 1000).unwrap();
        assert_eq!(out.len(), 1001 + 1 + 5);
        assert!(oversize(&out[..1001], 1000));
        assert!(out.ends_with(b"\nok,1\n"));
    }

    #[test]
    fn short_lines_pass_unchanged() {
        let text = b"# a\r\nb,c\n\nlast";
        let out = read_bounded_from(&text[..], 4).unwrap();
        assert_eq!(out, text);
        assert!(!oversize(b"1234\r", 4));
        assert!(oversize(b"12345", 4));
    }

    #[test]
    fn a_small_file_over_its_limit_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("big.toml");
        std::fs::write(&p, vec![b'a'; 101]).unwrap();
        let e = read_small_text(&p, 100).unwrap_err().to_string();
        assert!(e.contains("larger than 100 bytes"), "{e}");
        std::fs::write(&p, vec![b'a'; 100]).unwrap();
        assert_eq!(read_small_text(&p, 100).unwrap().len(), 100);
    }
}
