//! Gyro noise analysis (algorithms.md §9): Allan variance of angle or rate data.

pub mod allan;
