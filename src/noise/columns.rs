//! Plain column files for the noise analysis, as frequency-stability and IMU tools write them:
//! `#` comment lines; fields separated by commas or white space; an optional column line (a
//! first line that is not all numbers); an optional time column `t_s` (s) or `time_ns` (ns).
//! Columns are picked by name or 1-based index. Values are converted to SI by the
//! [`Units`] of gyro data. Every rejection names the file, line and column.

use super::input::{DataKind, GyroSeries, ReadSpec, Units, build, check_channels, runs, unusable};
use crate::formats::record_errors::ReadError;

fn err(file: &str, line: usize, column: Option<&str>, reason: String) -> ReadError {
    ReadError::Format {
        file: file.to_string(),
        line,
        column: column.map(str::to_string),
        reason,
    }
}

fn fields(line: &str, comma: bool) -> Vec<&str> {
    if comma {
        line.split(',').map(str::trim).collect()
    } else {
        line.split_whitespace().collect()
    }
}

/// The data kind a column name implies (`*_rad_s` rate, `*_rad` angle).
fn kind_of_name(name: &str) -> Option<DataKind> {
    if name.ends_with("_rad_s") {
        Some(DataKind::Rate)
    } else if name.ends_with("_rad") {
        Some(DataKind::Angle)
    } else {
        None
    }
}

/// Reads a plain column file (the bytes of `file`) by `spec`.
pub fn read_columns(
    bytes: &[u8],
    file: &str,
    spec: &ReadSpec,
    limit: usize,
) -> Result<GyroSeries, ReadError> {
    let text = String::from_utf8_lossy(bytes);
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l))
        .filter(|(_, l)| !l.trim_start().starts_with('#') && !l.trim().is_empty())
        .peekable();
    if let Some((i, _)) = text
        .lines()
        .enumerate()
        .find(|(_, l)| crate::formats::bounded_read::oversize(l.as_bytes(), limit))
    {
        return Err(err(
            file,
            i + 1,
            None,
            crate::formats::bounded_read::oversize_reason(limit),
        ));
    }
    let Some(&(first_line, first)) = lines.peek() else {
        return Err(err(file, 1, None, "no data lines".into()));
    };
    let comma = first.contains(',');
    let first_fields = fields(first, comma);
    let has_header = first_fields.iter().any(|f| f.parse::<f64>().is_err());
    let names: Vec<String> = if has_header {
        lines.next();
        first_fields.iter().map(|s| s.to_string()).collect()
    } else {
        (1..=first_fields.len()).map(|i| i.to_string()).collect()
    };
    let find = |want: &str| -> Result<usize, ReadError> {
        if let Some(i) = names.iter().position(|n| n == want) {
            return Ok(i);
        }
        match want.parse::<usize>() {
            Ok(i) if (1..=names.len()).contains(&i) => Ok(i - 1),
            _ => Err(err(
                file,
                first_line,
                None,
                format!(
                    "--column `{want}`: no such column (columns: {})",
                    names.join(", ")
                ),
            )),
        }
    };
    let time_col = names.iter().position(|n| n == "t_s" || n == "time_ns");
    let time_scale = match time_col.map(|c| names[c].as_str()) {
        Some("time_ns") => 1e-9,
        _ => 1.0,
    };
    let cols: Vec<usize> = if spec.columns.is_empty() {
        let by_kind = |k: DataKind| -> Vec<usize> {
            (0..names.len())
                .filter(|&i| kind_of_name(&names[i]) == Some(k))
                .collect()
        };
        let rate = by_kind(DataKind::Rate);
        let angle = by_kind(DataKind::Angle);
        let others: Vec<usize> = (0..names.len()).filter(|&i| Some(i) != time_col).collect();
        match spec.kind {
            Some(DataKind::Rate) if !rate.is_empty() => rate,
            Some(DataKind::Angle) if !angle.is_empty() => angle,
            None if !rate.is_empty() => rate,
            None if !angle.is_empty() => angle,
            _ if others.len() == 1 => others,
            _ => {
                return Err(err(
                    file,
                    first_line,
                    None,
                    format!(
                        "{} data columns ({}): choose with --column",
                        others.len(),
                        others
                            .iter()
                            .map(|&i| names[i].as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            }
        }
    } else {
        let mut c = Vec::new();
        for want in &spec.columns {
            let i = find(want)?;
            if Some(i) == time_col {
                return Err(err(
                    file,
                    first_line,
                    Some(&names[i]),
                    "is the time column, not data".into(),
                ));
            }
            c.push(i);
        }
        c
    };
    let kind = match spec.kind {
        Some(k) => k,
        None => {
            let implied: Vec<Option<DataKind>> =
                cols.iter().map(|&c| kind_of_name(&names[c])).collect();
            match implied.first().copied().flatten() {
                Some(k) if implied.iter().all(|&i| i == Some(k)) => k,
                _ => {
                    return Err(err(
                        file,
                        first_line,
                        Some(&names[cols[0]]),
                        "say what the values are: --kind phase|frequency|rate|angle|increment"
                            .into(),
                    ));
                }
            }
        }
    };
    let units = match &spec.units {
        Some(u) => Units::parse(u, kind).map_err(|e| unusable(file, None, e))?,
        None => Units::SI,
    };
    let unit_text = match (spec.units.is_some(), kind) {
        (true, _) => units.text,
        (false, DataKind::Rate) => "rad/s",
        (false, DataKind::Angle | DataKind::Increment) => "rad",
        (false, _) => "as given",
    };
    let si = units.angle / units.time;
    if let Some(t) = spec.tau0
        && !(t.is_finite() && t > 0.0)
    {
        return Err(unusable(
            file,
            None,
            format!("--tau0 {t}: must be a positive number of seconds"),
        ));
    }
    let mut times: Vec<f64> = Vec::new();
    let mut values: Vec<Vec<f64>> = vec![Vec::new(); cols.len()];
    for (line, l) in lines {
        let f = fields(l, comma);
        if f.len() != names.len() {
            return Err(err(
                file,
                line,
                None,
                format!("{} fields, expected {}", f.len(), names.len()),
            ));
        }
        let num = |c: usize| -> Result<f64, ReadError> {
            let v: f64 = f[c].parse().map_err(|_| {
                err(
                    file,
                    line,
                    Some(&names[c]),
                    format!("`{}` is not a number", f[c]),
                )
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(err(
                    file,
                    line,
                    Some(&names[c]),
                    format!("`{}` is not finite", f[c]),
                ))
            }
        };
        if let Some(tc) = time_col {
            let t = num(tc)? * time_scale;
            if let Some(&prev) = times.last()
                && t <= prev
            {
                return Err(err(
                    file,
                    line,
                    Some(&names[tc]),
                    format!("time {t} s does not increase (previous {prev} s)"),
                ));
            }
            times.push(t);
        }
        for (a, &c) in cols.iter().enumerate() {
            values[a].push(num(c)? * si);
        }
    }
    let n = values.first().map_or(0, Vec::len);
    let (tau0, ranges, timing) = match (time_col, spec.tau0) {
        (None, None) => {
            return Err(err(
                file,
                first_line,
                None,
                "no time column (`t_s` or `time_ns`): give the sample interval with --tau0".into(),
            ));
        }
        (None, Some(t)) => (
            t,
            std::iter::once(0..n).collect(),
            format!("τ0 = {t} s (--tau0)"),
        ),
        (Some(_), given) => {
            let r = runs(&times, given);
            let how = if given.is_some() {
                "--tau0"
            } else {
                "the stamps' mean spacing"
            };
            let timing = format!(
                "τ0 = {} s ({how}; spacing within ±{:.1} % of τ0 inside segments)",
                r.tau0,
                100.0 * r.max_jitter
            );
            (r.tau0, r.ranges, timing)
        }
    };
    let segments: Vec<Vec<Vec<f64>>> = ranges
        .iter()
        .filter(|r| r.len() >= 2)
        .map(|r| values.iter().map(|v| v[r.clone()].to_vec()).collect())
        .collect();
    let mut chosen: Vec<String> = cols.iter().map(|&c| names[c].clone()).collect();
    let gyro_triple = spec.columns.is_empty()
        && chosen.len() == 3
        && cols.iter().all(|&c| kind_of_name(&names[c]).is_some());
    if gyro_triple {
        // The three rate (or angle) columns of an IMU log are its body axes, in order: the
        // same names as a padstream gyro file's, so outputs read alike.
        chosen = ["x", "y", "z"].map(String::from).to_vec();
    }
    let what = format!(
        "{file}: {} column(s) {} of {kind:?} data ({unit_text}), {n} samples, {timing}, {} \
         segment(s)",
        chosen.len(),
        chosen.join(", "),
        segments.len()
    );
    let data = build(tau0, chosen, segments, kind, what);
    check_channels(&data, file, n)?;
    Ok(data)
}
