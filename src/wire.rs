//! Conversions between the library's records and the bus messages of `padstream-messages`.
//!
//! Outbound conversions cannot fail; inbound ones take a message that passed its `validate`
//! and cannot fail either, except where the library is stricter than the wire (none today).

use nalgebra::Vector3;
use padstream_messages::wire;
use padstream_messages::{GyroStatus, StarStatus};

use crate::attitude::{from_wire, to_wire};
use crate::estimators::Estimate;
use crate::telemetry::{GyroSample, StarFrame, StarMeasurement, StarReading};
use crate::time::MissionTime;

/// The bus form of a gyro sample.
pub fn gyro_to_wire(g: &GyroSample) -> wire::GyroSample {
    wire::GyroSample {
        time_ns: g.time.ns(),
        seq: g.seq,
        interval_ns: g.interval_ns,
        angle_increment_rad: g.angle_increment_rad.into(),
        status: g.status.code(),
        _reserved: [0; 7],
    }
}

/// The library form of a validated gyro message (`None` only for an unknown status, which
/// `validate` rejects).
pub fn gyro_from_wire(m: &wire::GyroSample) -> Option<GyroSample> {
    Some(GyroSample {
        time: MissionTime(m.time_ns),
        seq: m.seq,
        interval_ns: m.interval_ns,
        angle_increment_rad: Vector3::from(m.angle_increment_rad),
        status: GyroStatus::from_code(m.status).ok()?,
    })
}

/// The bus form of a star frame (zeros in the attitude fields of a blind frame).
pub fn star_to_wire(f: &StarFrame) -> wire::StarFrame {
    let (quaternion, sigma_rad) = match &f.reading {
        StarReading::Valid(m) => (to_wire(&m.attitude), m.sigma_rad.into()),
        StarReading::Blind(_) => ([0.0; 4], [0.0; 3]),
    };
    wire::StarFrame {
        time_ns: f.time.ns(),
        seq: f.seq,
        quaternion,
        sigma_rad,
        star_count: 0,
        status: f.status().code(),
        _reserved: [0; 5],
    }
}

/// The library form of a validated star message (`None` if it did not pass `validate`).
pub fn star_from_wire(m: &wire::StarFrame) -> Option<StarFrame> {
    let status = StarStatus::from_code(m.status).ok()?;
    let reading = if status.is_valid() {
        StarReading::Valid(StarMeasurement {
            attitude: from_wire(m.quaternion, wire::QUATERNION_NORM_TOLERANCE).ok()?,
            sigma_rad: Vector3::from(m.sigma_rad),
        })
    } else {
        StarReading::Blind(status)
    };
    Some(StarFrame {
        time: MissionTime(m.time_ns),
        seq: m.seq,
        reading,
    })
}

/// The bus form of an estimate; `rate` is the corrected body rate (rad/s) at its epoch.
pub fn estimate_to_wire(
    e: &Estimate,
    seq: u64,
    filter_id: u8,
    rate: &Vector3<f64>,
) -> wire::AttitudeEstimate {
    let c = &e.calibration;
    wire::AttitudeEstimate {
        time_ns: e.time.ns(),
        seq,
        quaternion: to_wire(&e.attitude),
        rate_rad_s: (*rate).into(),
        bias_rad_s: c.bias.into(),
        scale_factor: c.scale_factor.into(),
        misalignment: c.misalignment,
        sigma_rad: e.attitude_sigma.into(),
        flags: e.flags,
        filter_id,
        _reserved: [0; 3],
    }
}

/// The library form of a validated attitude message (calibration sigma is not on the wire).
/// The quaternion is taken as sent (validation bounds its norm to 1 ± 1e-9): renormalising
/// would change its last bits, and the streamed product must equal the offline one exactly.
pub fn estimate_from_wire(m: &wire::AttitudeEstimate) -> Option<Estimate> {
    wire::check_quaternion(&m.quaternion).ok()?;
    let [x, y, z, w] = m.quaternion;
    Some(Estimate {
        time: MissionTime(m.time_ns),
        attitude: nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(w, x, y, z)),
        attitude_sigma: Vector3::from(m.sigma_rad),
        calibration: crate::estimators::CalibrationEstimate {
            bias: Vector3::from(m.bias_rad_s),
            scale_factor: Vector3::from(m.scale_factor),
            misalignment: m.misalignment,
        },
        calibration_sigma: [0.0; 12],
        flags: m.flags,
    })
}
