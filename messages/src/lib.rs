//! The padstream wire contract.
//!
//! This crate is what a third-party node links against to take part in a padstream run. For now
//! it holds the status vocabulary shared by telemetry files and (later) the bus messages; the
//! zero-copy message types and topic names join it with the bus.
//!
//! Conventions that every message follows (see `docs/formats.md` in the repository):
//! - mission time is an `i64` count of nanoseconds since the run's declared epoch (TAI);
//! - quaternions are `[x, y, z, w]`, scalar last, unit norm, `w >= 0`, with `A(q)` mapping
//!   inertial (J2000) coordinates to body coordinates;
//! - angles in rad, rates in rad/s, SI throughout.

#![forbid(unsafe_code)]

pub mod status;

pub use status::{GyroStatus, StarStatus, UnknownStatus};
