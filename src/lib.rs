//! padstream: precision attitude determination for spacecraft.
//!
//! The core library holds everything numerical and nothing of the bus; the streaming services
//! call exactly this code. Its modules form layers, each using only those below it:
//!
//! 1. Conventions: [`units`], mission [`time`] (with the files' calendar stamps),
//!    [`attitude`].
//! 2. Records: [`telemetry`] (gyro samples, star frames, truth as the library holds them).
//! 3. Sensors and estimators: [`sensors`] (gyro error model, gyro geometry, QUEST, star
//!    vectors, Sun and Moon), [`estimators`] (EKF, batch, smoother), the simulator [`sim`].
//! 4. Runs of them: [`scenario`] files, the [`offline`] estimate-detect-splice pipeline,
//!    accuracy [`metrics`].
//! 5. Files: the telemetry, product and recording [`formats`], and [`noise`] analysis of gyro
//!    files.
//! 6. [`launch`] files, then the bus [`nodes`]' logic and their one-process composition.
//! 7. Reports: the dissertation's [`tables`], and [`plot`]s.
//!
//! Conventions (architecture.md "Conventions", algorithms.md §1): SI units inside (rad, rad/s,
//! s, integer ns for time stamps); quaternions are the Markley–Crassidis attitude quaternion
//! stored in nalgebra's [`UnitQuaternion`](nalgebra::UnitQuaternion), whose `A(q)` maps inertial
//! to body coordinates.

// One exception, allowed where it stands: the estimators' AVX2 variants are called only after
// the CPU was seen to have AVX2 (`estimators::wide`).
#![deny(unsafe_code)]

pub mod attitude;
pub mod estimators;
pub mod formats;
pub mod launch;
pub mod metrics;
pub mod nodes;
pub mod noise;
pub mod offline;
pub mod plot;
pub mod scenario;
pub mod sensors;
pub mod sim;
pub mod tables;
pub mod telemetry;
pub mod time;
pub mod units;
