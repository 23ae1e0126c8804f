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
    let (quaternion, sigma_rad, star_count) = match &f.reading {
        StarReading::Valid(m) => (to_wire(&m.attitude), m.sigma_rad.into(), m.stars),
        StarReading::Blind(_) => ([0.0; 4], [0.0; 3], 0),
    };
    wire::StarFrame {
        time_ns: f.time.ns(),
        seq: f.seq,
        quaternion,
        sigma_rad,
        star_count,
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
            stars: m.star_count,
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

/// Why the splice that a last chunk closes is not used, in the words of `summary.json`'s
/// `gaps[].failure` (`None`: it is used).
pub fn splice_rejection(failure: u8, converged: bool, consistent: bool) -> Option<&'static str> {
    match failure {
        wire::splice_failure::METHOD => Some("method failed"),
        wire::splice_failure::BUFFER => Some("longer than the batch buffer"),
        _ if !converged => Some("did not converge"),
        _ if !consistent => Some("inconsistent"),
        _ => None,
    }
}

/// The wire code of a splice method (`None` for the EKFs, which do not splice).
pub fn method_code(m: crate::offline::Method) -> Option<u8> {
    use crate::offline::Method;
    use wire::splice_method as c;
    match m {
        Method::Rts15 => Some(c::RTS15),
        Method::Rts6 => Some(c::RTS6),
        Method::Batch15 => Some(c::BATCH15),
        Method::Batch6 => Some(c::BATCH6),
        Method::Ekf6 | Method::Ekf15 => None,
    }
}

/// The splice method of a wire code.
pub fn method_of_code(code: u8) -> Option<crate::offline::Method> {
    use crate::offline::Method;
    use wire::splice_method as c;
    match code {
        c::RTS15 => Some(Method::Rts15),
        c::RTS6 => Some(Method::Rts6),
        c::BATCH15 => Some(Method::Batch15),
        c::BATCH6 => Some(Method::Batch6),
        _ => None,
    }
}

/// A gap's splice as the chunks of its response: the replacing estimates (source `Splice`
/// rows only; the degraded ones are implied), then the report on the last chunk.
pub fn splice_to_chunks(
    request_id: u64,
    gap_id: u64,
    splice: &crate::offline::GapSplice,
    method: crate::offline::Method,
) -> Vec<wire::SplicedChunk> {
    use crate::offline::Source;
    let r = &splice.report;
    let code = method_code(method).unwrap_or(wire::splice_method::RTS15);
    let spliced: Vec<&Estimate> = splice
        .rows
        .iter()
        .filter(|row| matches!(row.source, Source::Splice(_)))
        .map(|row| &row.estimate)
        .collect();
    let head = wire::SplicedChunk {
        request_id,
        gap_id,
        gap_start_ns: r.gap.start.ns(),
        gap_end_ns: r.gap.end.ns(),
        replaced_until_ns: r.replaced_until.ns(),
        method: code,
        closed: u8::from(r.gap.closed),
        ..wire::SplicedChunk::default()
    };
    let mut chunks: Vec<wire::SplicedChunk> = spliced
        .chunks(wire::SPLICE_CHUNK_EPOCHS)
        .enumerate()
        .map(|(k, part)| {
            let mut c = head;
            c.chunk = k as u32;
            c.epochs = part.len() as u32;
            for (slot, e) in c.estimates.iter_mut().zip(part) {
                *slot = estimate_to_wire(e, 0, 64 + code, &Vector3::zeros());
            }
            c
        })
        .collect();
    if chunks.is_empty() {
        chunks.push(head);
    }
    let last = chunks.len() - 1;
    let c = &mut chunks[last];
    c.last = 1;
    c.consistent = u8::from(r.consistent);
    c.failure = match &r.failure {
        None => wire::splice_failure::NONE,
        Some(f) if f.contains("longer than the buffer") => wire::splice_failure::BUFFER,
        Some(_) => wire::splice_failure::METHOD,
    };
    let conv = r.convergence.as_ref();
    c.converged = u8::from(conv.is_none_or(|c| c.converged) && r.failure.is_none());
    c.final_cost = conv.map_or(0.0, |c| c.final_cost);
    c.iterations = conv.map_or(0, |c| c.iterations as u32);
    let rr = |check: &Option<crate::offline::EndCheck>| {
        check.map_or([-1.0; 3], |c| c.r.map(f64::abs).into())
    };
    c.consistency_start = rr(&r.start_check);
    c.consistency_end = rr(&r.end_check);
    chunks
}
