//! Unit conversions for reports and scenario comments; everything inside is SI.

use std::f64::consts::PI;

/// One arcsecond in radians.
pub const ARCSEC: f64 = PI / 648_000.0;

/// One degree in radians.
pub const DEG: f64 = PI / 180.0;

/// One part per million (scale factors, misalignments), dimensionless.
pub const PPM: f64 = 1e-6;

/// One day in seconds.
pub const DAY_S: f64 = 86_400.0;

/// Radians to arcseconds.
pub fn to_arcsec(rad: f64) -> f64 {
    rad / ARCSEC
}

/// Arcseconds to radians.
pub fn from_arcsec(arcsec: f64) -> f64 {
    arcsec * ARCSEC
}
