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
