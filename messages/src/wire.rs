//! The zero-copy message types of the bus, with their validation.
//!
//! Every type is `#[repr(C)]`, fixed-size, `ZeroCopySend` and carries a versioned type name
//! (`padstream/<Type>/v1`): two processes agree on a service only if they agree on it. Fields
//! are ordered largest first with explicit `_reserved` padding, so the layout is the same in
//! every language that reads the contract. Mission time is `i64` ns since the run's epoch
//! (TAI); angles rad, rates rad/s; quaternions `[x, y, z, w]`, scalar last, unit norm, `w ≥ 0`,
//! with `A(q)` mapping inertial (J2000) to body coordinates.
//!
//! A receiver calls `validate` on every message before using it: a message from another process
//! is untrusted input (NaN, non-unit quaternion, time going backwards, unknown codes).

use iceoryx2::prelude::*;

use crate::status::{GyroStatus, StarStatus};

/// Tolerance on |q| − 1 for a wire quaternion (producers write ~16 digits; more than this is a
/// corrupted or unnormalised attitude, not round-off).
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-9;

/// Epochs of a spliced segment carried by one [`SplicedChunk`].
pub const SPLICE_CHUNK_EPOCHS: usize = 64;

/// Bytes of a node name in [`NodeHealth`] (ASCII, zero padded).
pub const NODE_NAME_BYTES: usize = 32;

fn finite<const N: usize>(values: &[f64; N]) -> Option<(usize, f64)> {
    values
        .iter()
        .copied()
        .enumerate()
        .find(|(_, v)| !v.is_finite())
}

/// The versioned type name a message type carries on the bus (`padstream/GyroSample/v1`):
/// what recordings store to refuse a file of another message version.
pub fn type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: `type_name` is an unsafe trait function only because an implementor vouches for
    // the name; every padstream type's name comes from its derive, and reading it does nothing
    // else.
    unsafe { <T as ZeroCopySend>::type_name() }
}

/// Why a quaternion is not a wire attitude.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum QuaternionError {
    /// A component is NaN or infinite.
    #[error("quaternion component {index} is not finite ({value})")]
    NotFinite {
        /// Index in `[x, y, z, w]`.
        index: usize,
        /// The value.
        value: f64,
    },
    /// The norm is off unity by more than [`QUATERNION_NORM_TOLERANCE`].
    #[error("quaternion norm {norm} is not 1")]
    NotUnit {
        /// The norm.
        norm: f64,
    },
    /// The scalar part is negative (the wire form is canonical, `w ≥ 0`).
    #[error("quaternion scalar part {w} is negative (wire quaternions have w ≥ 0)")]
    NotCanonical {
        /// The scalar part.
        w: f64,
    },
}

/// Checks a wire quaternion `[x, y, z, w]`.
pub fn check_quaternion(q: &[f64; 4]) -> Result<(), QuaternionError> {
    if let Some((index, value)) = finite(q) {
        return Err(QuaternionError::NotFinite { index, value });
    }
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(QuaternionError::NotUnit { norm });
    }
    if q[3] < 0.0 {
        return Err(QuaternionError::NotCanonical { w: q[3] });
    }
    Ok(())
}

/// One gyro sample: the angle increment over `[time_ns, time_ns + interval_ns]`.
/// Topic `<prefix>/gyro`; published by gyro replays, one per sample, in time order.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("padstream/GyroSample/v1")]
pub struct GyroSample {
    /// Start of the interval, mission time, ns.
    pub time_ns: i64,
    /// Publisher's sequence number, from 0, +1 per message.
    pub seq: u64,
    /// Length of the interval, ns (> 0).
    pub interval_ns: i64,
    /// Measured angle increment about body x, y, z over the interval, rad.
    pub angle_increment_rad: [f64; 3],
    /// [`GyroStatus`] code.
    pub status: u8,
    /// Zero.
    pub _reserved: [u8; 7],
}

/// Why a [`GyroSample`] is rejected.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum GyroSampleError {
    /// An increment component is NaN or infinite.
    #[error("angle increment component {axis} is not finite ({value})")]
    NotFinite {
        /// Axis index.
        axis: usize,
        /// The value.
        value: f64,
    },
    /// The interval is not positive.
    #[error("interval {interval_ns} ns is not positive")]
    NonPositiveInterval {
        /// The interval.
        interval_ns: i64,
    },
    /// The sample starts before the previous one.
    #[error("time {time_ns} ns is not after the previous sample's {previous_ns} ns")]
    TimeNotIncreasing {
        /// The previous sample's time.
        previous_ns: i64,
        /// This sample's time.
        time_ns: i64,
    },
    /// The status code is not a [`GyroStatus`].
    #[error("status code {code} is not a gyro status")]
    UnknownStatus {
        /// The code.
        code: u8,
    },
}

impl GyroSample {
    /// Checks the sample; `previous_ns` is the time of the previous accepted sample.
    pub fn validate(&self, previous_ns: Option<i64>) -> Result<(), GyroSampleError> {
        if let Some((axis, value)) = finite(&self.angle_increment_rad) {
            return Err(GyroSampleError::NotFinite { axis, value });
        }
        if self.interval_ns <= 0 {
            return Err(GyroSampleError::NonPositiveInterval {
                interval_ns: self.interval_ns,
            });
        }
        if let Some(p) = previous_ns
            && self.time_ns <= p
        {
            return Err(GyroSampleError::TimeNotIncreasing {
                previous_ns: p,
                time_ns: self.time_ns,
            });
        }
        GyroStatus::from_code(self.status)
            .map_err(|_| GyroSampleError::UnknownStatus { code: self.status })?;
        Ok(())
    }
}

/// One star-tracker frame. A blind frame (status ≠ valid) carries zeros in `quaternion` and
/// `sigma_rad`, never a made-up attitude. Topic `<prefix>/star`.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("padstream/StarFrame/v1")]
pub struct StarFrame {
    /// Time of validity, mission time, ns.
    pub time_ns: i64,
    /// Publisher's sequence number; a dropout leaves no message and no hole is filled.
    pub seq: u64,
    /// Measured attitude `[x, y, z, w]` (wire convention); zeros when blind.
    pub quaternion: [f64; 4],
    /// 1-sigma about body x, y, z (roll, pitch, boresight), rad; zeros when blind.
    pub sigma_rad: [f64; 3],
    /// Stars used (0 when unknown or blind).
    pub star_count: u16,
    /// [`StarStatus`] code.
    pub status: u8,
    /// Zero.
    pub _reserved: [u8; 5],
}

/// Why a [`StarFrame`] is rejected.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum StarFrameError {
    /// The quaternion of a valid frame is not a wire attitude.
    #[error(transparent)]
    Quaternion(#[from] QuaternionError),
    /// A sigma of a valid frame is not positive and finite.
    #[error("sigma about axis {axis} is {value} (must be positive and finite)")]
    NonPositiveSigma {
        /// Axis index.
        axis: usize,
        /// The value.
        value: f64,
    },
    /// A blind frame carries numbers in its attitude fields.
    #[error("a `{status}` frame carries an attitude")]
    BlindFrameCarriesAttitude {
        /// The frame's status.
        status: StarStatus,
    },
    /// The frame is not after the previous one.
    #[error("time {time_ns} ns is not after the previous frame's {previous_ns} ns")]
    TimeNotIncreasing {
        /// The previous frame's time.
        previous_ns: i64,
        /// This frame's time.
        time_ns: i64,
    },
    /// The status code is not a [`StarStatus`].
    #[error("status code {code} is not a star status")]
    UnknownStatus {
        /// The code.
        code: u8,
    },
}

impl StarFrame {
    /// Checks the frame; `previous_ns` is the time of the previous accepted frame.
    pub fn validate(&self, previous_ns: Option<i64>) -> Result<(), StarFrameError> {
        let status = StarStatus::from_code(self.status)
            .map_err(|_| StarFrameError::UnknownStatus { code: self.status })?;
        if let Some(p) = previous_ns
            && self.time_ns <= p
        {
            return Err(StarFrameError::TimeNotIncreasing {
                previous_ns: p,
                time_ns: self.time_ns,
            });
        }
        if status.is_valid() {
            check_quaternion(&self.quaternion)?;
            for (axis, &value) in self.sigma_rad.iter().enumerate() {
                if !(value.is_finite() && value > 0.0) {
                    return Err(StarFrameError::NonPositiveSigma { axis, value });
                }
            }
        } else if self
            .quaternion
            .iter()
            .chain(&self.sigma_rad)
            .any(|&v| v != 0.0)
        {
            return Err(StarFrameError::BlindFrameCarriesAttitude { status });
        }
        Ok(())
    }
}

/// Which filter produced an estimate.
pub mod filter_id {
    /// The 6-state EKF.
    pub const EKF6: u8 = 6;
    /// The 15-state EKF.
    pub const EKF15: u8 = 15;
    /// The windowed RTS smoother over the 6-state EKF (`attitude/smoothed`).
    pub const RTS6: u8 = 106;
    /// The windowed RTS smoother over the 15-state EKF (`attitude/smoothed`).
    pub const RTS15: u8 = 115;
    /// A third-party filter (any other value below 128 is reserved for padstream).
    pub const EXTERNAL: u8 = 128;
}

/// The attitude estimate at one gyro epoch. Topic `<prefix>/attitude/ekf` (the filter node; a
/// plug-in filter publishes here instead) and, for splices, `<prefix>/attitude/splice`.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("padstream/AttitudeEstimate/v1")]
pub struct AttitudeEstimate {
    /// The gyro epoch, mission time, ns.
    pub time_ns: i64,
    /// Publisher's sequence number.
    pub seq: u64,
    /// Estimated attitude `[x, y, z, w]` (wire convention).
    pub quaternion: [f64; 4],
    /// Corrected body rate `(I − M̂)(ω̃ − b̂)`, rad/s, body frame.
    pub rate_rad_s: [f64; 3],
    /// Estimated gyro bias, rad/s.
    pub bias_rad_s: [f64; 3],
    /// Estimated scale factors (0 for a 6-state filter).
    pub scale_factor: [f64; 3],
    /// Estimated misalignments `[mxy, mxz, myx, myz, mzx, mzy]` (0 for a 6-state filter).
    pub misalignment: [f64; 6],
    /// 1-sigma of the attitude error about body x, y, z, rad.
    pub sigma_rad: [f64; 3],
    /// Bit flags (`padstream::estimators::flags`: COASTED, STAR_UPDATE, NOT_CONVERGED).
    pub flags: u32,
    /// [`filter_id`].
    pub filter_id: u8,
    /// Zero.
    pub _reserved: [u8; 3],
}

/// Why an [`AttitudeEstimate`] is rejected.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum AttitudeEstimateError {
    /// The quaternion is not a wire attitude.
    #[error(transparent)]
    Quaternion(#[from] QuaternionError),
    /// A rate, calibration or sigma field is NaN or infinite.
    #[error("field `{field}` component {index} is not finite")]
    NotFinite {
        /// The field.
        field: &'static str,
        /// Component index.
        index: usize,
    },
    /// A sigma is negative.
    #[error("sigma about axis {axis} is negative ({value})")]
    NegativeSigma {
        /// Axis index.
        axis: usize,
        /// The value.
        value: f64,
    },
    /// The estimate is not after the previous one.
    #[error("time {time_ns} ns is not after the previous estimate's {previous_ns} ns")]
    TimeNotIncreasing {
        /// The previous estimate's time.
        previous_ns: i64,
        /// This estimate's time.
        time_ns: i64,
    },
}

impl AttitudeEstimate {
    /// Checks the estimate; `previous_ns` is the time of the previous accepted estimate.
    pub fn validate(&self, previous_ns: Option<i64>) -> Result<(), AttitudeEstimateError> {
        check_quaternion(&self.quaternion)?;
        let fields: [(&'static str, &[f64]); 5] = [
            ("rate_rad_s", &self.rate_rad_s),
            ("bias_rad_s", &self.bias_rad_s),
            ("scale_factor", &self.scale_factor),
            ("misalignment", &self.misalignment),
            ("sigma_rad", &self.sigma_rad),
        ];
        for (field, values) in fields {
            if let Some(index) = values.iter().position(|v| !v.is_finite()) {
                return Err(AttitudeEstimateError::NotFinite { field, index });
            }
        }
        if let Some(axis) = self.sigma_rad.iter().position(|&v| v < 0.0) {
            return Err(AttitudeEstimateError::NegativeSigma {
                axis,
                value: self.sigma_rad[axis],
            });
        }
        if let Some(p) = previous_ns
            && self.time_ns <= p
        {
            return Err(AttitudeEstimateError::TimeNotIncreasing {
                previous_ns: p,
                time_ns: self.time_ns,
            });
        }
        Ok(())
    }
}

/// What happened to a starless interval.
pub mod gap_kind {
    /// No valid star frame for longer than the threshold: the gap is open.
    pub const OPENED: u8 = 0;
    /// Valid frames resumed: `end_ns` is final.
    pub const CLOSED: u8 = 1;
    /// The stream ended inside the gap.
    pub const ABANDONED: u8 = 2;
}

/// The cause code of a gap that was a dropout (no frames at all), beside the blind
/// [`StarStatus`] codes 1–3.
pub const GAP_CAUSE_DROPOUT: u8 = 255;

/// A starless-interval event. Topic `<prefix>/gap`; published by the gap detector.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("padstream/GapEvent/v1")]
pub struct GapEvent {
    /// Gap identifier, unique in the run, from 0.
    pub gap_id: u64,
    /// Publisher's sequence number.
    pub seq: u64,
    /// Time of the last valid frame before the gap, ns.
    pub start_ns: i64,
    /// Time of the first valid frame after it (closed), or of the latest evidence (opened,
    /// abandoned), ns.
    pub end_ns: i64,
    /// [`gap_kind`].
    pub kind: u8,
    /// [`StarStatus`] code of the blind frames, or [`GAP_CAUSE_DROPOUT`].
    pub cause: u8,
    /// Zero.
    pub _reserved: [u8; 6],
}

/// Why a [`GapEvent`] is rejected.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum GapEventError {
    /// Unknown [`gap_kind`].
    #[error("gap kind {0} is unknown")]
    UnknownKind(u8),
    /// The cause is neither a blind status nor a dropout.
    #[error("gap cause {0} is unknown")]
    UnknownCause(u8),
    /// `end_ns < start_ns`.
    #[error("the gap ends ({end_ns} ns) before it starts ({start_ns} ns)")]
    EndsBeforeStart {
        /// Start.
        start_ns: i64,
        /// End.
        end_ns: i64,
    },
}

impl GapEvent {
    /// Checks the event.
    pub fn validate(&self) -> Result<(), GapEventError> {
        if self.kind > gap_kind::ABANDONED {
            return Err(GapEventError::UnknownKind(self.kind));
        }
        let blind = StarStatus::from_code(self.cause).is_ok_and(|s| !s.is_valid());
        if !blind && self.cause != GAP_CAUSE_DROPOUT {
            return Err(GapEventError::UnknownCause(self.cause));
        }
        if self.end_ns < self.start_ns {
            return Err(GapEventError::EndsBeforeStart {
                start_ns: self.start_ns,
                end_ns: self.end_ns,
            });
        }
        Ok(())
    }
}

/// Splice methods on the wire (the `padstream` CLI names).
pub mod splice_method {
    /// RTS smoother, 15 states (default).
    pub const RTS15: u8 = 0;
    /// RTS smoother, 6 states.
    pub const RTS6: u8 = 1;
    /// Batch least squares, 15 states.
    pub const BATCH15: u8 = 2;
    /// Batch least squares, 6 states.
    pub const BATCH6: u8 = 3;
}

/// A request to splice over a closed gap. Request-response service `<prefix>/splice`; the gap
/// detector is the client, the batch node the server, answering with [`SplicedChunk`]s.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("padstream/SpliceRequest/v1")]
pub struct SpliceRequest {
    /// Request identifier, unique per client.
    pub request_id: u64,
    /// The gap.
    pub gap_id: u64,
    /// Gap start (last valid frame before), ns.
    pub start_ns: i64,
    /// Gap end (first valid frame after), ns.
    pub end_ns: i64,
    /// [`splice_method`].
    pub method: u8,
    /// 1 if the gap closed (valid frames resumed), 0 if it was abandoned at the end of the data.
    pub closed: u8,
    /// Zero.
    pub _reserved: [u8; 6],
}

/// Why a [`SpliceRequest`] is rejected.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SpliceRequestError {
    /// Unknown [`splice_method`].
    #[error("splice method {0} is unknown")]
    UnknownMethod(u8),
    /// `closed` is neither 0 nor 1.
    #[error("flag `closed` is not 0 or 1")]
    BadFlag,
    /// `end_ns <= start_ns`.
    #[error("the interval ends ({end_ns} ns) before it starts ({start_ns} ns)")]
    EndsBeforeStart {
        /// Start.
        start_ns: i64,
        /// End.
        end_ns: i64,
    },
}

impl SpliceRequest {
    /// Checks the request.
    pub fn validate(&self) -> Result<(), SpliceRequestError> {
        if self.method > splice_method::BATCH6 {
            return Err(SpliceRequestError::UnknownMethod(self.method));
        }
        if self.closed > 1 {
            return Err(SpliceRequestError::BadFlag);
        }
        if self.end_ns <= self.start_ns {
            return Err(SpliceRequestError::EndsBeforeStart {
                start_ns: self.start_ns,
                end_ns: self.end_ns,
            });
        }
        Ok(())
    }
}

/// Why a splice did not replace the rows of its gap (`SplicedChunk::failure`).
pub mod splice_failure {
    /// It did (if `consistent`).
    pub const NONE: u8 = 0;
    /// The method failed (e.g. no valid star frame in the window).
    pub const METHOD: u8 = 1;
    /// The gap's window starts before the batch buffer's oldest data.
    pub const BUFFER: u8 = 2;
}

/// Up to [`SPLICE_CHUNK_EPOCHS`] epochs of a spliced segment. A segment is every chunk of one
/// request, in order; the last (`last = 1`) also carries the convergence report and the
/// end-consistency check. Rows of the product strictly inside `(gap_start_ns,
/// replaced_until_ns)` are replaced by the segment's epochs; rows there without an epoch (all
/// of them when `consistent = 0`) are degraded. The batch node answers the gap detector's
/// request with these and publishes the same on `<prefix>/attitude/splice` for the product.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("padstream/SplicedChunk/v1")]
pub struct SplicedChunk {
    /// The request answered.
    pub request_id: u64,
    /// The gap.
    pub gap_id: u64,
    /// The gap's start (last valid frame before), ns.
    pub gap_start_ns: i64,
    /// The gap's end (first valid frame after, or the end of the data), ns.
    pub gap_end_ns: i64,
    /// Rows before this epoch are replaced (the gap's end, or later while the EKF
    /// re-converges), ns.
    pub replaced_until_ns: i64,
    /// Chunk index, from 0.
    pub chunk: u32,
    /// Epochs used in `estimates` (≤ [`SPLICE_CHUNK_EPOCHS`]).
    pub epochs: u32,
    /// The spliced estimates, time increasing (`filter_id` = 64 + [`splice_method`]).
    #[cfg_attr(feature = "serde", serde(with = "chunk_estimates"))]
    pub estimates: [AttitudeEstimate; SPLICE_CHUNK_EPOCHS],
    /// Last chunk only: |R| per axis at the gap's start (splice − EKF over combined 1-sigma;
    /// −1: no check there).
    pub consistency_start: [f64; 3],
    /// Last chunk only: the same where the rows rejoin the EKF (−1 for an abandoned gap).
    pub consistency_end: [f64; 3],
    /// Last chunk only: the batch's final cost (0 for smoothers).
    pub final_cost: f64,
    /// Last chunk only: the batch's iterations (0 for smoothers).
    pub iterations: u32,
    /// [`splice_method`].
    pub method: u8,
    /// 1 on the last chunk.
    pub last: u8,
    /// Last chunk only: 1 if the method converged (smoothers: 1).
    pub converged: u8,
    /// Last chunk only: 1 if both ends passed |R| ≤ 3.
    pub consistent: u8,
    /// [`splice_failure`].
    pub failure: u8,
    /// 1 if the gap closed (valid frames resumed), 0 if abandoned at the end of the data.
    pub closed: u8,
    /// Zero.
    pub _reserved: [u8; 2],
}

/// serde has arrays up to 32 elements; a chunk's estimates go as a sequence of exactly
/// [`SPLICE_CHUNK_EPOCHS`].
#[cfg(feature = "serde")]
mod chunk_estimates {
    use super::{AttitudeEstimate, SPLICE_CHUNK_EPOCHS};

    pub fn serialize<S: serde::Serializer>(
        v: &[AttitudeEstimate; SPLICE_CHUNK_EPOCHS],
        s: S,
    ) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter())
    }

    pub fn deserialize<'de, D: serde::Deserializer<'de>>(
        d: D,
    ) -> Result<[AttitudeEstimate; SPLICE_CHUNK_EPOCHS], D::Error> {
        let v: Vec<AttitudeEstimate> = serde::Deserialize::deserialize(d)?;
        let n = v.len();
        v.try_into().map_err(|_| {
            serde::de::Error::invalid_length(n, &"exactly SPLICE_CHUNK_EPOCHS estimates")
        })
    }
}

impl Default for SplicedChunk {
    fn default() -> Self {
        SplicedChunk {
            request_id: 0,
            gap_id: 0,
            gap_start_ns: 0,
            gap_end_ns: 0,
            replaced_until_ns: 0,
            chunk: 0,
            epochs: 0,
            estimates: [AttitudeEstimate::default(); SPLICE_CHUNK_EPOCHS],
            consistency_start: [0.0; 3],
            consistency_end: [0.0; 3],
            final_cost: 0.0,
            iterations: 0,
            method: 0,
            last: 0,
            converged: 0,
            consistent: 0,
            failure: 0,
            closed: 0,
            _reserved: [0; 2],
        }
    }
}

/// Why a [`SplicedChunk`] is rejected.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SplicedChunkError {
    /// More epochs than the array holds.
    #[error("{0} epochs in one chunk (at most {SPLICE_CHUNK_EPOCHS})")]
    TooManyEpochs(u32),
    /// An epoch's estimate is malformed.
    #[error("epoch {index}: {source}")]
    Estimate {
        /// Epoch index.
        index: usize,
        /// The problem.
        source: AttitudeEstimateError,
    },
    /// An epoch lies outside `(gap_start_ns, replaced_until_ns)`.
    #[error("epoch {index} at {time_ns} ns is outside the replaced span")]
    OutsideSpan {
        /// Epoch index.
        index: usize,
        /// Its time.
        time_ns: i64,
    },
    /// A flag byte is neither 0 nor 1, or a code is unknown.
    #[error("field `{0}` has an invalid value")]
    BadFlag(&'static str),
}

impl SplicedChunk {
    /// Checks the chunk.
    pub fn validate(&self) -> Result<(), SplicedChunkError> {
        let n = self.epochs as usize;
        if n > SPLICE_CHUNK_EPOCHS {
            return Err(SplicedChunkError::TooManyEpochs(self.epochs));
        }
        let mut previous = None;
        for (index, e) in self.estimates[..n].iter().enumerate() {
            e.validate(previous)
                .map_err(|source| SplicedChunkError::Estimate { index, source })?;
            if e.time_ns <= self.gap_start_ns || e.time_ns >= self.replaced_until_ns {
                return Err(SplicedChunkError::OutsideSpan {
                    index,
                    time_ns: e.time_ns,
                });
            }
            previous = Some(e.time_ns);
        }
        for (name, v) in [
            ("last", self.last),
            ("converged", self.converged),
            ("consistent", self.consistent),
            ("closed", self.closed),
        ] {
            if v > 1 {
                return Err(SplicedChunkError::BadFlag(name));
            }
        }
        if self.method > splice_method::BATCH6 {
            return Err(SplicedChunkError::BadFlag("method"));
        }
        if self.failure > splice_failure::BUFFER {
            return Err(SplicedChunkError::BadFlag("failure"));
        }
        if self.replaced_until_ns < self.gap_start_ns {
            return Err(SplicedChunkError::BadFlag("replaced_until_ns"));
        }
        Ok(())
    }
}

/// A node's counters, published periodically and at the end. Topic `<prefix>/health`.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("padstream/NodeHealth/v1")]
pub struct NodeHealth {
    /// Publisher's sequence number.
    pub seq: u64,
    /// Messages received.
    pub received: u64,
    /// Messages rejected by validation (counted, logged, never used).
    pub rejected: u64,
    /// Messages dropped (lost to backpressure timeouts; 0 on a lossless path).
    pub dropped: u64,
    /// Messages published.
    pub published: u64,
    /// The node's mission-time watermark, ns (everything before it is processed).
    pub watermark_ns: i64,
    /// The node's name, ASCII, zero padded.
    pub node: [u8; NODE_NAME_BYTES],
}

impl NodeHealth {
    /// The node name (up to the first zero byte), if it is printable ASCII.
    pub fn node_name(&self) -> Option<&str> {
        let end = self
            .node
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(NODE_NAME_BYTES);
        let name = std::str::from_utf8(&self.node[..end]).ok()?;
        name.bytes().all(|b| b.is_ascii_graphic()).then_some(name)
    }

    /// Writes `name` (truncated to [`NODE_NAME_BYTES`]) into `node`.
    pub fn set_node_name(&mut self, name: &str) {
        self.node = [0; NODE_NAME_BYTES];
        for (dst, src) in self.node.iter_mut().zip(name.bytes()) {
            *dst = src;
        }
    }
}

/// A stream's promise about the past: every message of the stream stamped before `time_ns` has
/// been published. A paced star replay sends one at every gyro period between its frames, so the
/// filter can finish a gyro epoch without waiting for the next frame (1 Hz) to show that none
/// came in between. Topic `<prefix>/<stream>/watermark`.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("padstream/Watermark/v1")]
pub struct Watermark {
    /// Mission time, ns: no message stamped earlier will follow.
    pub time_ns: i64,
    /// Publisher's sequence number.
    pub seq: u64,
}

/// Why a [`Watermark`] is rejected.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum WatermarkError {
    /// A watermark may not go back.
    #[error("watermark {time_ns} ns is before the previous one, {previous_ns} ns")]
    Decreasing {
        /// The previous watermark.
        previous_ns: i64,
        /// This one.
        time_ns: i64,
    },
}

impl Watermark {
    /// Checks the watermark against the previous accepted one.
    pub fn validate(&self, previous_ns: Option<i64>) -> Result<(), WatermarkError> {
        match previous_ns {
            Some(p) if self.time_ns < p => Err(WatermarkError::Decreasing {
                previous_ns: p,
                time_ns: self.time_ns,
            }),
            _ => Ok(()),
        }
    }
}

/// The last message of a stream: the publisher sends it after its last sample so that
/// receivers know no more data can arrive. Topic `<prefix>/<stream>/end`.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("padstream/EndOfStream/v1")]
pub struct EndOfStream {
    /// Messages the stream carried.
    pub messages: u64,
    /// Sequence number of the last message (`u64::MAX` if none).
    pub last_seq: u64,
    /// Mission time of the last message, ns.
    pub last_time_ns: i64,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn star() -> StarFrame {
        StarFrame {
            time_ns: 1_000,
            seq: 1,
            quaternion: [0.0, 0.0, 0.6, 0.8],
            sigma_rad: [6.4e-6, 6.4e-6, 9.2e-5],
            star_count: 5,
            status: StarStatus::Valid.code(),
            _reserved: [0; 5],
        }
    }

    /// The names are the bus contract: iceoryx2 refuses to connect a publisher and a
    /// subscriber whose payload type names differ, so a plug-in in another language must spell
    /// exactly these, and a change of layout must change the version.
    #[test]
    fn type_names_are_versioned_and_stable() {
        let names = [
            type_name::<GyroSample>(),
            type_name::<StarFrame>(),
            type_name::<AttitudeEstimate>(),
            type_name::<GapEvent>(),
            type_name::<SpliceRequest>(),
            type_name::<SplicedChunk>(),
            type_name::<NodeHealth>(),
            type_name::<EndOfStream>(),
            type_name::<Watermark>(),
        ];
        assert_eq!(
            names,
            [
                "padstream/GyroSample/v1",
                "padstream/StarFrame/v1",
                "padstream/AttitudeEstimate/v1",
                "padstream/GapEvent/v1",
                "padstream/SpliceRequest/v1",
                "padstream/SplicedChunk/v1",
                "padstream/NodeHealth/v1",
                "padstream/EndOfStream/v1",
                "padstream/Watermark/v1",
            ]
        );
    }

    #[test]
    fn layouts_have_no_hidden_padding() {
        use std::mem::size_of;
        assert_eq!(size_of::<GyroSample>(), 8 * 6 + 8);
        assert_eq!(size_of::<StarFrame>(), 8 * 9 + 8);
        assert_eq!(size_of::<AttitudeEstimate>(), 8 * 24 + 8);
        assert_eq!(size_of::<GapEvent>(), 8 * 4 + 8);
        assert_eq!(size_of::<NodeHealth>(), 8 * 6 + NODE_NAME_BYTES);
    }

    #[test]
    fn star_frames_are_checked() {
        assert_eq!(star().validate(Some(999)), Ok(()));
        let mut s = star();
        s.quaternion[0] = f64::NAN;
        assert!(matches!(
            s.validate(None),
            Err(StarFrameError::Quaternion(QuaternionError::NotFinite {
                index: 0,
                ..
            }))
        ));
        let mut s = star();
        s.quaternion = [0.0, 0.0, 0.6, 0.9];
        assert!(matches!(
            s.validate(None),
            Err(StarFrameError::Quaternion(QuaternionError::NotUnit { .. }))
        ));
        let mut s = star();
        s.sigma_rad[2] = 0.0;
        assert_eq!(
            s.validate(None),
            Err(StarFrameError::NonPositiveSigma {
                axis: 2,
                value: 0.0
            })
        );
        assert_eq!(
            star().validate(Some(1_000)),
            Err(StarFrameError::TimeNotIncreasing {
                previous_ns: 1_000,
                time_ns: 1_000
            })
        );
        let mut s = star();
        s.status = 9;
        assert_eq!(
            s.validate(None),
            Err(StarFrameError::UnknownStatus { code: 9 })
        );
        let mut s = star();
        s.status = StarStatus::Sun.code();
        assert_eq!(
            s.validate(None),
            Err(StarFrameError::BlindFrameCarriesAttitude {
                status: StarStatus::Sun
            })
        );
        s.quaternion = [0.0; 4];
        s.sigma_rad = [0.0; 3];
        assert_eq!(s.validate(None), Ok(()));
        let mut s = star();
        s.quaternion = [0.0, 0.0, -0.6, -0.8];
        assert!(matches!(
            s.validate(None),
            Err(StarFrameError::Quaternion(
                QuaternionError::NotCanonical { .. }
            ))
        ));
    }

    #[test]
    fn gyro_samples_are_checked() {
        let g = GyroSample {
            time_ns: 100,
            seq: 0,
            interval_ns: 100,
            angle_increment_rad: [1e-4, 0.0, -1e-4],
            status: 0,
            _reserved: [0; 7],
        };
        assert_eq!(g.validate(Some(0)), Ok(()));
        let mut b = g;
        b.angle_increment_rad[1] = f64::INFINITY;
        assert!(matches!(
            b.validate(None),
            Err(GyroSampleError::NotFinite { axis: 1, .. })
        ));
        let mut b = g;
        b.interval_ns = 0;
        assert!(matches!(
            b.validate(None),
            Err(GyroSampleError::NonPositiveInterval { .. })
        ));
        assert!(matches!(
            g.validate(Some(100)),
            Err(GyroSampleError::TimeNotIncreasing { .. })
        ));
        let mut b = g;
        b.status = 7;
        assert_eq!(
            b.validate(None),
            Err(GyroSampleError::UnknownStatus { code: 7 })
        );
    }

    #[test]
    fn estimates_gaps_requests_chunks_are_checked() {
        let e = AttitudeEstimate {
            quaternion: [0.0, 0.0, 0.0, 1.0],
            sigma_rad: [1e-6; 3],
            ..AttitudeEstimate::default()
        };
        assert_eq!(e.validate(None), Ok(()));
        let mut b = e;
        b.misalignment[4] = f64::NAN;
        assert_eq!(
            b.validate(None),
            Err(AttitudeEstimateError::NotFinite {
                field: "misalignment",
                index: 4
            })
        );
        let mut b = e;
        b.sigma_rad[1] = -1.0;
        assert!(matches!(
            b.validate(None),
            Err(AttitudeEstimateError::NegativeSigma { axis: 1, .. })
        ));

        let g = GapEvent {
            start_ns: 10,
            end_ns: 20,
            cause: StarStatus::Moon.code(),
            kind: gap_kind::CLOSED,
            ..GapEvent::default()
        };
        assert_eq!(g.validate(), Ok(()));
        assert_eq!(
            GapEvent { cause: 0, ..g }.validate(),
            Err(GapEventError::UnknownCause(0))
        );
        assert_eq!(
            GapEvent { kind: 3, ..g }.validate(),
            Err(GapEventError::UnknownKind(3))
        );
        assert!(GapEvent { end_ns: 5, ..g }.validate().is_err());
        assert_eq!(
            GapEvent {
                cause: GAP_CAUSE_DROPOUT,
                ..g
            }
            .validate(),
            Ok(())
        );

        let r = SpliceRequest {
            start_ns: 1,
            end_ns: 2,
            ..SpliceRequest::default()
        };
        assert_eq!(r.validate(), Ok(()));
        assert_eq!(
            SpliceRequest { method: 4, ..r }.validate(),
            Err(SpliceRequestError::UnknownMethod(4))
        );

        let mut c = SplicedChunk {
            epochs: 2,
            gap_start_ns: 5,
            replaced_until_ns: 30,
            ..SplicedChunk::default()
        };
        for (k, t) in [10, 20].into_iter().enumerate() {
            c.estimates[k] = AttitudeEstimate {
                time_ns: t,
                quaternion: [0.0, 0.0, 0.0, 1.0],
                sigma_rad: [1e-6; 3],
                ..AttitudeEstimate::default()
            };
        }
        assert_eq!(c.validate(), Ok(()));
        c.estimates[1].time_ns = 10;
        assert!(matches!(
            c.validate(),
            Err(SplicedChunkError::Estimate { index: 1, .. })
        ));
        c.estimates[1].time_ns = 30;
        assert!(matches!(
            c.validate(),
            Err(SplicedChunkError::OutsideSpan { index: 1, .. })
        ));
        c.epochs = 65;
        assert_eq!(c.validate(), Err(SplicedChunkError::TooManyEpochs(65)));
    }

    #[test]
    fn node_names() {
        let mut h = NodeHealth::default();
        h.set_node_name("gyro-replay");
        assert_eq!(h.node_name(), Some("gyro-replay"));
        h.node[3] = 0xff;
        assert_eq!(h.node_name(), None);
    }
}
