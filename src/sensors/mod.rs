//! The sensors' models and geometry: what a gyro and a star tracker measure, before any
//! estimator sees it.
//!
//! - [`gyro_model`]: the gyro error model and the one noise vocabulary (algorithms.md §2).
//! - [`gyro_geometry`]: a package of 3 or 4 single-axis gyros on skewed axes, combined to body
//!   increments by least squares.
//! - [`quest`]: attitude from star vectors (QUEST, the q-method, Shuster's covariance).
//! - [`star_vectors`]: a tracker's star-vector frames and their reduction by QUEST.
//! - [`ephemeris`]: low-precision Sun and Moon positions and the tracker's exclusion geometry.

pub mod ephemeris;
pub mod gyro_geometry;
pub mod gyro_model;
pub mod quest;
pub mod star_vectors;
