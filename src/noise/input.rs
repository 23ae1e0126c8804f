//! Gyro data for the noise analysis, from the telemetry files.
//!
//! Three layouts are read: `padstream-gyro/1` and `padstream-telemetry-gyro/1` files
//! (docs/formats.md), and plain
//! CSV with `#` comment lines, a column line, a time column `t_s` (s) or `time_ns` (ns), and
//! three rate columns named `*_rad_s` or three angle columns named `*_rad` (the layout of
//! recorded IMU data such as `../shared/testdata/real_gyro/`). Samples must be evenly spaced;
//! a hole in time (or an invalid sample) starts a new segment, so no difference spans it.

use std::path::Path;

use padstream_messages::GyroStatus;

use super::allan::{Series, integrate};
use crate::formats::record_errors::ReadError;
use crate::formats::sensor_input::parse_gyro_input;
use crate::formats::validation::InputOptions;
use crate::telemetry::GyroSample;

/// How the three data columns are to be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    /// Angle (rad): readouts, or increments in a `padstream-gyro/1` file.
    Angle,
    /// Rate (rad/s).
    Rate,
}

/// Three axes of gyro data in contiguous segments.
#[derive(Debug, Clone, PartialEq)]
pub struct GyroSeries {
    /// Sample interval, s.
    pub tau0: f64,
    /// Per axis, the angle (phase) segments.
    pub axes: [Series; 3],
    /// Per axis, the rate segments (rad/s), for the PSD.
    pub rates: [Vec<Vec<f64>>; 3],
    /// Where the data came from, and how many samples and segments.
    pub description: String,
}

fn format_err(file: &str, line: usize, column: Option<&str>, reason: String) -> ReadError {
    ReadError::Format {
        file: file.to_string(),
        line,
        column: column.map(str::to_string),
        reason,
    }
}

/// Splits sample times into runs of `tau0` spacing (tolerance 1 % of τ0) and returns the runs'
/// index ranges and τ0 (the median spacing).
fn runs(times_s: &[f64]) -> (f64, Vec<std::ops::Range<usize>>) {
    let mut d: Vec<f64> = times_s.windows(2).map(|w| w[1] - w[0]).collect();
    d.sort_by(f64::total_cmp);
    let tau0 = d.get(d.len() / 2).copied().unwrap_or(0.0);
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..times_s.len() {
        if ((times_s[i] - times_s[i - 1]) - tau0).abs() > 0.01 * tau0 {
            out.push(start..i);
            start = i;
        }
    }
    if !times_s.is_empty() {
        out.push(start..times_s.len());
    }
    (tau0, out)
}

fn build(tau0: f64, segments: Vec<[Vec<f64>; 3]>, kind: InputKind, what: String) -> GyroSeries {
    let mut axes: [Series; 3] = std::array::from_fn(|_| Series {
        tau0,
        segments: Vec::new(),
    });
    let mut rates: [Vec<Vec<f64>>; 3] = Default::default();
    for seg in segments {
        for (axis, values) in seg.into_iter().enumerate() {
            match kind {
                InputKind::Rate => {
                    axes[axis].segments.push(integrate(tau0, &values));
                    rates[axis].push(values);
                }
                InputKind::Angle => {
                    rates[axis].push(values.windows(2).map(|w| (w[1] - w[0]) / tau0).collect());
                    axes[axis].segments.push(values);
                }
            }
        }
    }
    GyroSeries {
        tau0,
        axes,
        rates,
        description: what,
    }
}

/// Reads gyro data from `path` (any layout); `kind` overrides the column interpretation of
/// a plain CSV. padstream gyro files (simulator or mission telemetry) are validated record by
/// record under `options`.
pub fn read_gyro(
    path: &Path,
    kind: Option<InputKind>,
    options: &InputOptions,
) -> Result<GyroSeries, ReadError> {
    let file = path.display().to_string();
    let limit = options.max_record_bytes;
    let bytes = crate::formats::bounded_read::read_bounded(path, limit)?;
    if bytes.starts_with(b"# padstream-gyro/") || bytes.starts_with(b"# padstream-telemetry-gyro/")
    {
        let input = parse_gyro_input(&bytes, &file, options)?;
        return Ok(from_samples(&input.records, &file));
    }
    let text = String::from_utf8_lossy(&bytes);
    if let Some((i, _)) = text
        .lines()
        .enumerate()
        .find(|(_, l)| crate::formats::bounded_read::oversize(l.as_bytes(), limit))
    {
        return Err(format_err(
            &file,
            i + 1,
            None,
            crate::formats::bounded_read::oversize_reason(limit),
        ));
    }
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.starts_with('#'));
    let Some((hline, header)) = lines.next() else {
        return Err(format_err(&file, 1, None, "no column line".into()));
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let time_col = names
        .iter()
        .position(|n| *n == "t_s" || *n == "time_ns")
        .ok_or_else(|| {
            format_err(
                &file,
                hline + 1,
                None,
                "no time column `t_s` or `time_ns`".into(),
            )
        })?;
    let time_scale = if names[time_col] == "time_ns" {
        1e-9
    } else {
        1.0
    };
    let rate_cols: Vec<usize> = (0..names.len())
        .filter(|&i| names[i].ends_with("_rad_s"))
        .collect();
    let angle_cols: Vec<usize> = (0..names.len())
        .filter(|&i| names[i].ends_with("_rad") && !names[i].ends_with("_rad_s"))
        .collect();
    let (cols, kind) = match kind {
        Some(InputKind::Rate) => (rate_cols, InputKind::Rate),
        Some(InputKind::Angle) => (angle_cols, InputKind::Angle),
        None if rate_cols.len() == 3 => (rate_cols, InputKind::Rate),
        None => (angle_cols, InputKind::Angle),
    };
    if cols.len() != 3 {
        return Err(format_err(
            &file,
            hline + 1,
            None,
            format!(
                "expected three {} columns, found {} in `{header}`",
                if kind == InputKind::Rate {
                    "`*_rad_s` rate"
                } else {
                    "`*_rad` angle"
                },
                cols.len()
            ),
        ));
    }
    let mut times = Vec::new();
    let mut values: [Vec<f64>; 3] = Default::default();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != names.len() {
            return Err(format_err(
                &file,
                i + 1,
                None,
                format!("{} fields, expected {}", fields.len(), names.len()),
            ));
        }
        let num = |c: usize| -> Result<f64, ReadError> {
            let v: f64 = fields[c].trim().parse().map_err(|_| {
                format_err(
                    &file,
                    i + 1,
                    Some(names[c]),
                    format!("`{}` is not a number", fields[c]),
                )
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format_err(
                    &file,
                    i + 1,
                    Some(names[c]),
                    format!("`{}` is not finite", fields[c]),
                ))
            }
        };
        let t = num(time_col)? * time_scale;
        if let Some(&prev) = times.last()
            && t <= prev
        {
            return Err(format_err(
                &file,
                i + 1,
                Some(names[time_col]),
                format!("time {t} s does not increase (previous {prev} s)"),
            ));
        }
        times.push(t);
        for (a, &c) in cols.iter().enumerate() {
            values[a].push(num(c)?);
        }
    }
    if times.len() < 3 {
        return Err(format_err(
            &file,
            text.lines().count(),
            None,
            "fewer than 3 samples".into(),
        ));
    }
    let (tau0, ranges) = runs(&times);
    let n = times.len();
    let segments: Vec<[Vec<f64>; 3]> = ranges
        .iter()
        .map(|r| std::array::from_fn(|a| values[a][r.clone()].to_vec()))
        .collect();
    let what = format!(
        "{file}: {n} samples, τ0 = {tau0} s, {} segment(s)",
        segments.len()
    );
    Ok(build(tau0, segments, kind, what))
}

/// The angle series of `padstream-gyro/1` samples: increments summed per contiguous run of
/// valid samples.
pub fn from_samples(samples: &[GyroSample], file: &str) -> GyroSeries {
    let mut segments: Vec<[Vec<f64>; 3]> = Vec::new();
    let mut current: Option<[Vec<f64>; 3]> = None;
    let mut expected_start = None;
    let mut intervals: Vec<i64> = samples.iter().map(|s| s.interval_ns).collect();
    intervals.sort_unstable();
    let interval = intervals.get(intervals.len() / 2).copied().unwrap_or(1);
    for s in samples {
        let contiguous = expected_start == Some(s.time.ns()) && s.interval_ns == interval;
        if s.status != GyroStatus::Valid || !contiguous {
            segments.extend(current.take());
        }
        if s.status == GyroStatus::Valid && s.interval_ns == interval {
            let seg = current.get_or_insert_with(|| [vec![0.0], vec![0.0], vec![0.0]]);
            for (a, axis) in seg.iter_mut().enumerate() {
                let last = axis[axis.len() - 1];
                axis.push(last + s.angle_increment_rad[a]);
            }
        }
        expected_start = Some(s.time.ns() + s.interval_ns);
    }
    segments.extend(current);
    let tau0 = interval as f64 / 1e9;
    let what = format!(
        "{file}: {} samples, τ0 = {tau0} s, {} segment(s)",
        samples.len(),
        segments.len()
    );
    build(tau0, segments, InputKind::Angle, what)
}
