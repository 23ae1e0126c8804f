//! Pipeline latency from wall-clock logs: how long after a gyro sample was sent its product row
//! was received. Only measurements read these clocks; nothing numerical does.
//!
//! The gyro replay logs `seq,time_ns,wall_ns` per sample sent, the product node `time_ns,wall_ns`
//! per estimate received (wall clock: ns since the UNIX epoch, one machine, so one clock). An
//! epoch's latency is the product's receive time minus the replay's send time of the sample
//! with the same mission time.

use std::path::Path;

/// Why a latency log cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum LatencyError {
    /// The file could not be read.
    #[error("{file}: {source}")]
    Io {
        /// The log.
        file: String,
        /// The error.
        source: std::io::Error,
    },
    /// A line is not what the writer writes.
    #[error("{file}:{line}: {reason}")]
    Line {
        /// The log.
        file: String,
        /// 1-based line.
        line: usize,
        /// Why.
        reason: String,
    },
}

/// Reads a log's `(time_ns, wall_ns)` pairs: the last two columns of each line after the header.
pub fn read_log(path: &Path) -> Result<Vec<(i64, i64)>, LatencyError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| LatencyError::Io {
        file: file.clone(),
        source,
    })?;
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate().skip(1) {
        let bad = |reason: &str| LatencyError::Line {
            file: file.clone(),
            line: k + 1,
            reason: reason.to_string(),
        };
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() < 2 {
            return Err(bad("fewer than 2 columns"));
        }
        let num = |s: &str| s.trim().parse::<i64>().map_err(|_| bad("not an integer"));
        out.push((
            num(fields[fields.len() - 2])?,
            num(fields[fields.len() - 1])?,
        ));
    }
    Ok(out)
}

/// The latency distribution of a run, µs.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LatencyStats {
    /// Epochs matched in both logs.
    pub epochs: usize,
    /// Median.
    pub p50_us: f64,
    /// 90th percentile.
    pub p90_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Largest.
    pub max_us: f64,
}

/// The nearest-rank `p`-quantile of sorted `v` (`0 < p ≤ 1`).
fn quantile(v: &[i64], p: f64) -> i64 {
    let rank = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[rank - 1]
}

/// Joins the send log and the receive log by mission time; `skip_ns` of mission time from the
/// first epoch are left out (start-up: connections, a replay ready late). `None` if no epoch
/// matched.
pub fn latency_stats(
    sent: &[(i64, i64)],
    received: &[(i64, i64)],
    skip_ns: i64,
) -> Option<LatencyStats> {
    let sent_at: std::collections::HashMap<i64, i64> = sent.iter().copied().collect();
    let first = received.first()?.0;
    let mut lat: Vec<i64> = received
        .iter()
        .filter(|(t, _)| *t >= first.saturating_add(skip_ns))
        .filter_map(|(t, wall)| sent_at.get(t).map(|s| wall - s))
        .collect();
    if lat.is_empty() {
        return None;
    }
    lat.sort_unstable();
    let us = |ns: i64| ns as f64 / 1e3;
    Some(LatencyStats {
        epochs: lat.len(),
        p50_us: us(quantile(&lat, 0.5)),
        p90_us: us(quantile(&lat, 0.9)),
        p99_us: us(quantile(&lat, 0.99)),
        p999_us: us(quantile(&lat, 0.999)),
        max_us: us(lat[lat.len() - 1]),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_and_join_by_mission_time() {
        // Epoch k sent at wall 1000 k, received (k + 1) µs later; epoch 7 never sent, and the
        // first two epochs are skipped as start-up.
        let sent: Vec<_> = (0..100)
            .filter(|k| *k != 7)
            .map(|k| (k * 100, k * 1000))
            .collect();
        let received: Vec<_> = (0..100)
            .map(|k| (k * 100, k * 1000 + (k + 1) * 1000))
            .collect();
        let s = latency_stats(&sent, &received, 200).unwrap();
        assert_eq!(s.epochs, 97);
        // Latencies 3..=100 µs without 8: rank r ≥ 6 holds r + 3 µs, so the median (rank 49
        // of 97) is 52 µs and the 99th percentile (rank 97) is 100 µs.
        assert_eq!(s.p50_us, 52.0);
        assert_eq!(s.p90_us, 91.0);
        assert_eq!(s.p99_us, 100.0);
        assert_eq!(s.max_us, 100.0);
        assert!(latency_stats(&sent, &[], 0).is_none());
    }

    #[test]
    fn bad_log_lines_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("log.csv");
        std::fs::write(&path, "seq,time_ns,wall_ns\n0,1,2\n1,x,3\n").unwrap();
        let e = read_log(&path).unwrap_err().to_string();
        assert!(e.ends_with("log.csv:3: not an integer"), "{e}");
    }
}
