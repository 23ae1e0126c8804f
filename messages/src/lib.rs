//! The padstream wire contract.
//!
//! This crate is what a third-party node links against to take part in a padstream run (see
//! `messages/README.md`): the zero-copy message types and their validation ([`wire`]), the
//! status codes shared with the telemetry files ([`status`]), and the service names and quality
//! of service ([`topics`]).
//!
//! Conventions that every message follows (docs/formats.md):
//! - mission time is an `i64` count of nanoseconds since the run's declared epoch (TAI);
//! - quaternions are `[x, y, z, w]`, scalar last, unit norm, `w >= 0`, with `A(q)` mapping
//!   inertial (J2000) coordinates to body coordinates;
//! - angles in rad, rates in rad/s, SI throughout.
//!
//! The only `unsafe` in the crate is the `ZeroCopySend` implementations the iceoryx2 derive
//! generates for the `#[repr(C)]`, pointer-free message types, and the read of their type
//! names in [`wire::type_name`].
//!
//! With the `serde` feature the message types are `Serialize`/`Deserialize` (recordings use it).

pub mod status;
pub mod topics;
pub mod wire;

pub use status::{GyroStatus, StarStatus, UnknownStatus};
