//! The estimators: one multiplicative EKF for 6 and 15 states, the batch least squares, and
//! the fixed-interval RTS smoother (algorithms.md §4–§6).
//!
//! All three consume the same [`events`] (gyro pieces, star updates, record points merged in
//! mission-time order) and produce one [`Estimate`] per gyro epoch. The state size is a type
//! parameter `C`, the number of calibration states: 3 (gyro bias: the 6-state filter) or 12
//! (bias, three scale factors, six misalignments: the 15-state filter).

pub mod adaptive;
pub mod batch;
pub mod ekf;
pub mod events;
pub mod model;
pub mod rts_kernel;
pub mod smoother;
pub mod tuning;
pub mod wide;
pub mod windowed;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::attitude::Quat;
use crate::sensors::gyro_model::GyroNoise;
use crate::time::MissionTime;
use crate::units::ARCSEC;

/// Calibration states of the 6-state filter (bias).
pub const C6: usize = 3;
/// Calibration states of the 15-state filter (bias, scale factors, misalignments).
pub const C15: usize = 12;

/// Which filter size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum StateSize {
    /// Attitude error + gyro bias.
    Six,
    /// + 3 scale factors + 6 misalignments.
    Fifteen,
}

impl StateSize {
    /// The number of states (6 or 15).
    pub fn states(self) -> usize {
        match self {
            StateSize::Six => 6,
            StateSize::Fifteen => 15,
        }
    }
}

/// Filter tuning: process noise from the shared noise vocabulary plus the calibration walks,
/// and the initial uncertainty (algorithms.md §4 defaults).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterTuning {
    /// Gyro random noise; the EKF uses N (σ_v) and K (σ_u).
    pub noise: GyroNoise,
    /// Random-walk density of the scale factors, s^-½ (default 1e-8).
    pub scale_factor_walk: f64,
    /// Random-walk density of the misalignments, s^-½ (default 1e-8).
    pub misalignment_walk: f64,
    /// Initial 1-sigma of each bias component, rad/s (default 3 arcsec/s).
    pub initial_bias_sigma: f64,
    /// Initial 1-sigma of each scale factor and misalignment (default 0.02).
    pub initial_calibration_sigma: f64,
    /// Initial 1-sigma of each attitude error component, rad (default: absent, the first
    /// star frame's own sigma per axis, as in algorithms.md §4).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initial_attitude_sigma: Option<f64>,
}

impl Default for FilterTuning {
    fn default() -> Self {
        FilterTuning {
            noise: GyroNoise::TABLE_6_1,
            scale_factor_walk: 1e-8,
            misalignment_walk: 1e-8,
            initial_bias_sigma: 3.0 * ARCSEC,
            initial_calibration_sigma: 0.02,
            initial_attitude_sigma: None,
        }
    }
}

/// Bit flags of an [`Estimate`].
pub mod flags {
    /// The gyro stream had a hole before this epoch; the filter coasted on the last rate.
    pub const COASTED: u32 = 1 << 0;
    /// A star frame was applied at this epoch.
    pub const STAR_UPDATE: u32 = 1 << 1;
    /// The estimate comes from a batch solution that did not converge.
    pub const NOT_CONVERGED: u32 = 1 << 2;
}

/// The calibration estimate of a filter, in the gyro model's terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationEstimate {
    /// Gyro bias, rad/s.
    pub bias: Vector3<f64>,
    /// Scale factors `[kx, ky, kz]` (zero for the 6-state filter).
    pub scale_factor: Vector3<f64>,
    /// Misalignments `[mxy, mxz, myx, myz, mzx, mzy]` (zero for the 6-state filter).
    pub misalignment: [f64; 6],
}

impl CalibrationEstimate {
    /// The corrected body rate `(I − M̂)(ω̃ − b̂)` of a measured rate (rad/s), eq. 2.34.
    pub fn corrected_rate(&self, measured: &Vector3<f64>) -> Vector3<f64> {
        let t = self.terms();
        let m_hat = nalgebra::Matrix3::new(t[0], t[3], t[4], t[5], t[1], t[6], t[7], t[8], t[2]);
        (nalgebra::Matrix3::identity() - m_hat) * (measured - self.bias)
    }

    /// `[kx, ky, kz, mxy, mxz, myx, myz, mzx, mzy]`, the order of
    /// [`crate::sensors::gyro_model::calibration_terms`].
    pub fn terms(&self) -> [f64; 9] {
        let (k, m) = (&self.scale_factor, &self.misalignment);
        [k.x, k.y, k.z, m[0], m[1], m[2], m[3], m[4], m[5]]
    }
}

/// One estimate at one gyro epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The gyro epoch.
    pub time: MissionTime,
    /// Estimated attitude (inertial → body).
    pub attitude: Quat,
    /// 1-sigma of the attitude error about body x, y, z, rad.
    pub attitude_sigma: Vector3<f64>,
    /// Calibration estimate.
    pub calibration: CalibrationEstimate,
    /// 1-sigma of the calibration: bias (rad/s) ×3, then scale factors ×3, misalignments ×6
    /// (zero where the filter has no such state).
    pub calibration_sigma: [f64; 12],
    /// Bits of [`flags`].
    pub flags: u32,
}

/// Why an estimate could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimateError {
    /// A gyro sample starts before the previous one ends.
    #[error(
        "gyro sample {seq} starts at {start} ns, before the previous sample ends at {previous_end} ns"
    )]
    GyroTimeNotIncreasing {
        /// Sequence number of the offending sample.
        seq: u64,
        /// Its start, ns.
        start: i64,
        /// End of the previous sample, ns.
        previous_end: i64,
    },
    /// Star frames are not in time order.
    #[error("star frame {seq} at {time} ns comes before the previous frame at {previous} ns")]
    StarTimeNotIncreasing {
        /// Sequence number of the offending frame.
        seq: u64,
        /// Its time, ns.
        time: i64,
        /// The previous frame's time, ns.
        previous: i64,
    },
    /// A gyro sample has a non-positive interval.
    #[error("gyro sample {seq} has interval {interval_ns} ns (must be > 0)")]
    BadInterval {
        /// Sequence number.
        seq: u64,
        /// The interval.
        interval_ns: i64,
    },
    /// No valid star frame to initialise from.
    #[error("no valid star frame to initialise the attitude from")]
    NoValidStar,
    /// The requested window holds no gyro epoch.
    #[error("the interval [{start} ns, {end} ns] holds no gyro epoch")]
    EmptyWindow {
        /// Window start, ns.
        start: i64,
        /// Window end, ns.
        end: i64,
    },
    /// The filter states handed to a smoother do not match the star events they go with
    /// (one after each star update): a fault of the caller, not of the data.
    #[error("{given} filter states handed over for {stars} star events")]
    UpdatesMismatch {
        /// States handed over.
        given: usize,
        /// Star events among the events.
        stars: usize,
    },
    /// A covariance lost positive definiteness (numerical failure).
    #[error("{what} is not positive definite")]
    NotPositiveDefinite {
        /// Which matrix.
        what: &'static str,
    },
}
