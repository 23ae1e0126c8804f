//! Telemetry records as the library handles them: gyro samples, star-tracker frames, truth.
//!
//! These are the in-memory forms that the simulator produces, the file formats read and write,
//! and the estimators consume. The bus messages of `padstream-messages` carry the same content
//! in wire layout.

use nalgebra::Vector3;
use padstream_messages::{GyroStatus, StarStatus};

use crate::attitude::Quat;
use crate::time::MissionTime;

/// One gyro sample: the body-frame angle increment measured over `[time, time + interval_ns]`.
///
/// The HRG is rate-integrating, so the increment (not a rate) is the measurement; the rate the
/// filters use is `angle_increment_rad / interval` (algorithms.md §2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroSample {
    /// Start of the interval (mission time).
    pub time: MissionTime,
    /// Per-stream sequence number, counting from 0 without gaps in what the source produced.
    pub seq: u64,
    /// Length of the interval, ns (> 0).
    pub interval_ns: i64,
    /// Measured angle increment about body x, y, z over the interval, rad.
    pub angle_increment_rad: Vector3<f64>,
    /// Instrument status of this sample.
    pub status: GyroStatus,
}

/// A star-tracker attitude measurement: the frame's quaternion and its per-axis 1-sigma.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StarMeasurement {
    /// Measured attitude (inertial → body, padstream convention).
    pub attitude: Quat,
    /// 1-sigma of the measurement error about body x, y, z (roll, pitch, yaw = boresight), rad.
    pub sigma_rad: Vector3<f64>,
    /// Stars the attitude was solved from (0: not known, e.g. a tracker that reports only
    /// its quaternion).
    pub stars: u16,
}

/// What a star-tracker frame holds: a measurement, or the reason it has none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StarReading {
    /// The tracker solved an attitude.
    Valid(StarMeasurement),
    /// The tracker was blind; the status says why (never [`StarStatus::Valid`]).
    Blind(StarStatus),
}

/// One star-tracker frame. A blind tracker still sends frames; a dropout sends none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StarFrame {
    /// Time of validity of the frame (mission time).
    pub time: MissionTime,
    /// Per-stream sequence number; a dropout leaves a hole in the sequence.
    pub seq: u64,
    /// The measurement or the cause of its absence.
    pub reading: StarReading,
}

impl StarFrame {
    /// The frame's status code.
    pub fn status(&self) -> StarStatus {
        match self.reading {
            StarReading::Valid(_) => StarStatus::Valid,
            StarReading::Blind(cause) => cause,
        }
    }

    /// The measurement, if the frame has one.
    pub fn measurement(&self) -> Option<&StarMeasurement> {
        match &self.reading {
            StarReading::Valid(m) => Some(m),
            StarReading::Blind(_) => None,
        }
    }
}

/// The simulator's truth at one gyro epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// The gyro epoch (mission time).
    pub time: MissionTime,
    /// True attitude (inertial → body).
    pub attitude: Quat,
    /// True body angular rate, rad/s, body frame.
    pub body_rate_rad_s: Vector3<f64>,
    /// True gyro bias at this epoch (constant part plus rate random walk), rad/s.
    pub bias_rad_s: Vector3<f64>,
}

/// A starless interval: frames with `start <= time < end` are flagged blind with `cause`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StarlessInterval {
    /// First blind instant (mission time).
    pub start: MissionTime,
    /// End of the interval, exclusive (mission time).
    pub end: MissionTime,
    /// Why the tracker is blind (Sun, Moon, no stars).
    pub cause: StarStatus,
}

impl StarlessInterval {
    /// Whether `t` lies inside the interval.
    pub fn contains(&self, t: MissionTime) -> bool {
        self.start <= t && t < self.end
    }
}
