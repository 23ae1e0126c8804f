//! Gyro noise analysis (algorithms.md §9; dissertation ch. 3 and 5): Allan deviations, the
//! power spectral density, and the coefficients of the shared noise vocabulary
//! ([`crate::sensors::gyro_model::GyroNoise`]) fitted to them.

pub mod allan;
pub mod columns;
pub mod deviations;
pub mod edf;
pub mod fit;
pub mod input;
pub mod noise_id;
pub mod psd;
pub mod read;
pub mod report;
pub mod series;
pub mod table;
