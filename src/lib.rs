//! padstream: precision attitude determination for spacecraft.
//!
//! The core library holds everything numerical and nothing of the bus: the attitude conventions
//! ([`attitude`]), the gyro error model and noise vocabulary ([`gyro_model`]), the telemetry
//! simulator ([`sim`]) with its scenario files ([`scenario`]), the telemetry file formats
//! ([`formats`]) and noise analysis ([`noise`]). The streaming services call exactly this code.
//!
//! Conventions (architecture.md "Conventions", algorithms.md §1): SI units inside (rad, rad/s,
//! s, integer ns for time stamps); quaternions are the Markley–Crassidis attitude quaternion
//! stored in nalgebra's [`UnitQuaternion`](nalgebra::UnitQuaternion), whose `A(q)` maps inertial
//! to body coordinates.

#![forbid(unsafe_code)]

pub mod attitude;
pub mod ephemeris;
pub mod estimators;
pub mod formats;
pub mod gap_detector;
pub mod gyro_geometry;
pub mod gyro_model;
pub mod latency;
pub mod launch;
pub mod metrics;
pub mod noise;
pub mod offline;
pub mod pipeline;
pub mod plot;
pub mod product_files;
pub mod product_stream;
pub mod quest;
pub mod recording;
pub mod scenario;
pub mod sim;
pub mod splice_engine;
pub mod star_vectors;
pub mod streaming;
pub mod tables;
pub mod telemetry;
pub mod time;
pub mod units;
pub mod wire;
