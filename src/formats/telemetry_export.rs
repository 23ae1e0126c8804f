//! Writing gyro and star records in the mission-telemetry dialect (`padstream-telemetry-*/1`),
//! in any of the declarations the reader accepts: the sample telemetry set, and the tests that
//! feed one data set through every convention.

use std::fmt::Write as _;

use crate::attitude::to_wire;
use crate::formats::sensor_input::{quaternion_columns, sigma_columns};
use crate::telemetry::{GyroSample, StarFrame, StarReading};
use crate::time::calendar::{TaiNs, TimeSystem, format_seconds, format_tai, format_utc};

/// How time stamps are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeForm {
    /// ISO-8601 calendar stamps in this time system.
    Iso(TimeSystem),
    /// Decimal seconds from the declared epoch (the epoch in this time system).
    Seconds(TimeSystem),
}

/// What a gyro file's data columns hold, and in which unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GyroForm {
    /// Angle increment over `[t, t + period]`, rad.
    IncrementRad,
    /// Mean rate over `[t, t + period]`, deg/s.
    RateDegS,
    /// Accumulated angle readout, arcsec.
    AngleArcsec,
}

/// The declarations of an exported pair of files.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExportLayout {
    /// Time stamps.
    pub time: TimeForm,
    /// Gyro data columns.
    pub gyro: GyroForm,
    /// Gyro stamps at the end of each interval (else at its start).
    pub end_tagged: bool,
    /// Quaternion scalar first (else last).
    pub scalar_first: bool,
    /// Quaternion body → inertial (else inertial → body).
    pub body_to_inertial: bool,
    /// Cross-boresight/boresight sigma (needs equal x and y sigma), else per axis.
    pub cross_boresight: bool,
    /// Sigma in arcsec (else rad).
    pub sigma_arcsec: bool,
}

impl ExportLayout {
    /// The layout of the committed sample set: every conversion the reader makes is exercised.
    pub const SAMPLE: ExportLayout = ExportLayout {
        time: TimeForm::Iso(TimeSystem::Utc),
        gyro: GyroForm::RateDegS,
        end_tagged: true,
        scalar_first: true,
        body_to_inertial: true,
        cross_boresight: true,
        sigma_arcsec: true,
    };
}

const ARCSEC: f64 = std::f64::consts::PI / (180.0 * 3600.0);

fn system(t: TimeForm) -> TimeSystem {
    match t {
        TimeForm::Iso(s) | TimeForm::Seconds(s) => s,
    }
}

fn stamp(layout: &ExportLayout, epoch: TaiNs, mission_ns: i64) -> String {
    let t = TaiNs(epoch.0 + mission_ns);
    match layout.time {
        TimeForm::Iso(TimeSystem::Tai) => format_tai(t),
        TimeForm::Iso(TimeSystem::Utc) => format_utc(t).unwrap_or_else(|| format_tai(t)),
        TimeForm::Seconds(_) => format_seconds(mission_ns),
    }
}

fn header(out: &mut String, format: &str, layout: &ExportLayout, epoch: TaiNs, source: &str) {
    let sys = system(layout.time);
    let _ = writeln!(out, "# {format}");
    let _ = writeln!(out, "# source = {source}");
    let _ = writeln!(out, "# time_system = {sys}");
    let iso = matches!(layout.time, TimeForm::Iso(_));
    let _ = writeln!(out, "# time = {}", if iso { "iso8601" } else { "seconds" });
    let epoch_text = match sys {
        TimeSystem::Tai => format_tai(epoch),
        TimeSystem::Utc => format_utc(epoch).unwrap_or_else(|| format_tai(epoch)),
    };
    let _ = writeln!(out, "# epoch = {}", epoch_text.trim_end_matches('Z'));
}

/// The text of a gyro file of `samples` (mission time relative to `epoch`); `period_ns` is the
/// nominal sample period.
pub fn export_gyro(
    samples: &[GyroSample],
    epoch: TaiNs,
    period_ns: i64,
    layout: &ExportLayout,
    source: &str,
) -> String {
    let mut out = String::new();
    header(
        &mut out,
        "padstream-telemetry-gyro/1",
        layout,
        epoch,
        source,
    );
    let (measurement, unit) = match layout.gyro {
        GyroForm::IncrementRad => ("increment", "rad"),
        GyroForm::RateDegS => ("rate", "deg/s"),
        GyroForm::AngleArcsec => ("angle", "arcsec"),
    };
    let _ = writeln!(out, "# measurement = {measurement}");
    let _ = writeln!(out, "# unit = {unit}");
    let _ = writeln!(out, "# period = {}", stamp_seconds(period_ns));
    if layout.gyro != GyroForm::AngleArcsec {
        let tag = if layout.end_tagged { "end" } else { "start" };
        let _ = writeln!(out, "# time_tag = {tag}");
    }
    let _ = writeln!(out, "time,x,y,z,status");
    let mut angle = nalgebra::Vector3::zeros();
    if layout.gyro == GyroForm::AngleArcsec
        && let Some(first) = samples.first()
    {
        let _ = writeln!(
            out,
            "{},0e0,0e0,0e0,valid",
            stamp(layout, epoch, first.time.ns())
        );
    }
    for g in samples {
        let (t, v) = match layout.gyro {
            GyroForm::IncrementRad => (
                if layout.end_tagged {
                    g.time.ns() + g.interval_ns
                } else {
                    g.time.ns()
                },
                g.angle_increment_rad,
            ),
            GyroForm::RateDegS => (
                if layout.end_tagged {
                    g.time.ns() + g.interval_ns
                } else {
                    g.time.ns()
                },
                g.angle_increment_rad / (g.interval_ns as f64 * 1e-9)
                    * (180.0 / std::f64::consts::PI),
            ),
            GyroForm::AngleArcsec => {
                angle += g.angle_increment_rad;
                (g.time.ns() + g.interval_ns, angle / ARCSEC)
            }
        };
        let _ = writeln!(
            out,
            "{},{:e},{:e},{:e},{}",
            stamp(layout, epoch, t),
            v.x,
            v.y,
            v.z,
            g.status
        );
    }
    out
}

fn stamp_seconds(ns: i64) -> String {
    format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
}

/// The text of a star file of `frames` (mission time relative to `epoch`).
pub fn export_star(
    frames: &[StarFrame],
    epoch: TaiNs,
    layout: &ExportLayout,
    source: &str,
) -> String {
    let mut out = String::new();
    header(
        &mut out,
        "padstream-telemetry-star/1",
        layout,
        epoch,
        source,
    );
    let order = if layout.scalar_first {
        "scalar_first"
    } else {
        "scalar_last"
    };
    let rotation = if layout.body_to_inertial {
        "body_to_inertial"
    } else {
        "inertial_to_body"
    };
    let sigma = if layout.cross_boresight {
        "cross_boresight"
    } else {
        "per_axis"
    };
    let _ = writeln!(out, "# quaternion = {order}");
    let _ = writeln!(out, "# rotation = {rotation}");
    let _ = writeln!(out, "# sigma = {sigma}");
    let _ = writeln!(
        out,
        "# sigma_unit = {}",
        if layout.sigma_arcsec { "arcsec" } else { "rad" }
    );
    // The reader's column names, so that what is written is what is read.
    let q_cols = quaternion_columns(layout.scalar_first);
    let s_cols = sigma_columns(!layout.cross_boresight).join(",");
    let _ = writeln!(out, "time,{q_cols},{s_cols},status");
    let scale = if layout.sigma_arcsec {
        1.0 / ARCSEC
    } else {
        1.0
    };
    for f in frames {
        let t = stamp(layout, epoch, f.time.ns());
        match &f.reading {
            StarReading::Valid(m) => {
                let [mut x, mut y, mut z, w] = to_wire(&m.attitude);
                if layout.body_to_inertial {
                    (x, y, z) = (-x, -y, -z);
                }
                let q = if layout.scalar_first {
                    [w, x, y, z]
                } else {
                    [x, y, z, w]
                };
                let s = m.sigma_rad * scale;
                let sig = if layout.cross_boresight {
                    format!("{:e},{:e}", s.x, s.z)
                } else {
                    format!("{:e},{:e},{:e}", s.x, s.y, s.z)
                };
                let _ = writeln!(
                    out,
                    "{t},{:e},{:e},{:e},{:e},{sig},valid",
                    q[0], q[1], q[2], q[3]
                );
            }
            StarReading::Blind(cause) => {
                let empty = if layout.cross_boresight { ",," } else { ",,," };
                let _ = writeln!(out, "{t},,,,{empty},{cause}");
            }
        }
    }
    out
}

/// The writer against hand-worked lines, not against this crate's reader.
#[cfg(test)]
mod tests {
    use nalgebra::Vector3;
    use padstream_messages::GyroStatus;

    use super::*;
    use crate::attitude::from_wire;
    use crate::telemetry::StarMeasurement;
    use crate::time::MissionTime;
    use crate::time::calendar::parse_iso;

    fn numbers(line: &str, from: usize, to: usize) -> Vec<f64> {
        line.split(',').collect::<Vec<_>>()[from..to]
            .iter()
            .map(|v| v.parse().unwrap())
            .collect()
    }

    fn close(got: &[f64], want: &[f64]) {
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(want) {
            assert!(
                (g - w).abs() <= 1e-15 * w.abs().max(1e-300),
                "{got:?} vs {want:?}"
            );
        }
    }

    fn layout(gyro: GyroForm, end_tagged: bool) -> ExportLayout {
        ExportLayout {
            gyro,
            end_tagged,
            ..ExportLayout::SAMPLE
        }
    }

    /// π/1800 rad over [0.1 s, 0.2 s] is 1 deg/s, stamped at 0.2 s: in UTC, 32 s before the
    /// TAI epoch 2003-10-01T00:00:32 is 00:00:00 UTC.
    #[test]
    fn gyro_lines_carry_the_declared_units_and_stamps() {
        let epoch = parse_iso("2003-10-01T00:00:32", TimeSystem::Tai).unwrap();
        let sample = GyroSample {
            time: MissionTime(100_000_000),
            seq: 0,
            interval_ns: 100_000_000,
            angle_increment_rad: Vector3::new(std::f64::consts::PI / 1800.0, 0.0, -ARCSEC),
            status: GyroStatus::Valid,
        };
        let rate = export_gyro(
            &[sample],
            epoch,
            100_000_000,
            &layout(GyroForm::RateDegS, true),
            "t",
        );
        assert!(
            rate.contains("# epoch = 2003-10-01T00:00:00.000000000\n"),
            "{rate}"
        );
        assert!(
            rate.contains("# measurement = rate\n# unit = deg/s\n"),
            "{rate}"
        );
        assert!(rate.contains("# time_tag = end\n"), "{rate}");
        let line = rate.lines().last().unwrap();
        assert!(
            line.starts_with("2003-10-01T00:00:00.200000000Z,"),
            "{line}"
        );
        assert!(line.ends_with(",valid"), "{line}");
        // −1″ over 0.1 s is −10″/s = −1/360 deg/s.
        close(&numbers(line, 1, 4), &[1.0, 0.0, -1.0 / 360.0]);

        let start = export_gyro(
            &[sample],
            epoch,
            100_000_000,
            &layout(GyroForm::IncrementRad, false),
            "t",
        );
        let line = start.lines().last().unwrap();
        assert!(
            line.starts_with("2003-10-01T00:00:00.100000000Z,"),
            "{line}"
        );
        close(
            &numbers(line, 1, 4),
            &[std::f64::consts::PI / 1800.0, 0.0, -ARCSEC],
        );

        // Angle readouts: a zero readout at the first start, then the running sum in arcsec.
        let angle = export_gyro(
            &[sample],
            epoch,
            100_000_000,
            &layout(GyroForm::AngleArcsec, true),
            "t",
        );
        let lines: Vec<&str> = angle.lines().filter(|l| !l.starts_with('#')).collect();
        assert_eq!(lines.len(), 3, "{angle}");
        assert!(lines[1].starts_with("2003-10-01T00:00:00.100000000Z,0e0,0e0,0e0"));
        assert!(lines[2].starts_with("2003-10-01T00:00:00.200000000Z,"));
        close(&numbers(lines[2], 1, 4), &[360.0, 0.0, -1.0]);
    }

    /// The inertial → body attitude (0.48, 0.6, 0, 0.64) written body → inertial and scalar
    /// first is `0.64, −0.48, −0.6, −0`; sigma (1.32″, 1.32″, 19″) as cross/boresight.
    #[test]
    fn star_lines_carry_the_declared_quaternion_and_sigma() {
        let epoch = parse_iso("2003-10-01T00:00:32", TimeSystem::Tai).unwrap();
        let frame = StarFrame {
            time: MissionTime(1_000_000_000),
            seq: 0,
            reading: StarReading::Valid(StarMeasurement {
                attitude: from_wire([0.48, 0.6, 0.0, 0.64], 1e-12).unwrap(),
                sigma_rad: Vector3::new(1.32, 1.32, 19.0) * ARCSEC,
                stars: 0,
            }),
        };
        let text = export_star(&[frame], epoch, &ExportLayout::SAMPLE, "t");
        assert!(
            text.contains("time,qs,qx,qy,qz,sigma_cross,sigma_boresight,status\n"),
            "{text}"
        );
        let line = text.lines().last().unwrap();
        assert!(
            line.starts_with("2003-10-01T00:00:01.000000000Z,"),
            "{line}"
        );
        close(&numbers(line, 1, 5), &[0.64, -0.48, -0.6, 0.0]);
        close(&numbers(line, 5, 7), &[1.32, 19.0]);
        let plain = ExportLayout {
            scalar_first: false,
            body_to_inertial: false,
            cross_boresight: false,
            sigma_arcsec: false,
            time: TimeForm::Seconds(TimeSystem::Tai),
            ..ExportLayout::SAMPLE
        };
        let text = export_star(&[frame], epoch, &plain, "t");
        assert!(
            text.contains("time,qx,qy,qz,qs,sigma_x,sigma_y,sigma_z,status\n"),
            "{text}"
        );
        let line = text.lines().last().unwrap();
        assert!(line.starts_with("1.000000000,"), "{line}");
        close(&numbers(line, 1, 5), &[0.48, 0.6, 0.0, 0.64]);
        close(
            &numbers(line, 5, 8),
            &[1.32 * ARCSEC, 1.32 * ARCSEC, 19.0 * ARCSEC],
        );
    }
}
