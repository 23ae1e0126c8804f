//! Body-frame motions layered on the orbit attitude: single-axis slews and solar-array jitter.
//!
//! Each layer is a passive rotation `D(t)` about a fixed body axis applied after what lies
//! beneath it, `A = D(t) A_below`, so its body rate adds as `ω = ω_D + D ω_below` (from
//! `Ȧ = −[ω×] A`). Both kinds here rotate about a fixed axis, for which `ω_D = α̇ e`.

use std::f64::consts::PI;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::attitude::Axis;

/// A constant-rate slew about one body axis (the dissertation's §6.3.3 per-axis slews), with
/// raised-cosine ramps so the rate is continuous. The field names are the scenario keys.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisSlew {
    /// The body axis of the slew.
    pub axis: Axis,
    /// Plateau rate, rad/s (dissertation: 500 arcsec/s).
    pub rate: f64,
    /// Start of the ramp-up, s of mission time.
    pub start: f64,
    /// From the start of the ramp-up to the end of the ramp-down, s.
    pub duration: f64,
    /// Length of each ramp, s (0, the default, for a rate step); at most half the duration.
    #[serde(default)]
    pub ramp: f64,
}

impl AxisSlew {
    /// The slew angle α (rad) and rate α̇ (rad/s) at `t` seconds.
    pub fn angle_and_rate(&self, t: f64) -> (f64, f64) {
        let r = self.rate;
        let tr = self.ramp;
        let d = self.duration;
        let s = t - self.start;
        // Angle swept by a full ramp (up or down): r tr / 2.
        let ramp_angle = 0.5 * r * tr;
        if s <= 0.0 {
            (0.0, 0.0)
        } else if s < tr {
            let x = PI * s / tr;
            (
                r * (0.5 * s - tr / (2.0 * PI) * x.sin()),
                r * 0.5 * (1.0 - x.cos()),
            )
        } else if s <= d - tr {
            (ramp_angle + r * (s - tr), r)
        } else if s < d {
            let sd = s - (d - tr);
            let x = PI * sd / tr;
            (
                ramp_angle + r * (d - 2.0 * tr) + r * (0.5 * sd + tr / (2.0 * PI) * x.sin()),
                r * 0.5 * (1.0 + x.cos()),
            )
        } else {
            (r * (d - tr), 0.0)
        }
    }

    /// Where the rate profile changes form (s of mission time).
    pub fn breakpoints(&self) -> [f64; 4] {
        let s = self.start;
        [
            s,
            s + self.ramp,
            s + self.duration - self.ramp,
            s + self.duration,
        ]
    }
}

/// Where a jitter is seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum JitterMode {
    /// A disturbance on the gyro output only; the true attitude does not move. This is how the
    /// dissertation applied its 1 Hz solar-array motion (§6.2.3): it acts as noise.
    #[default]
    GyroOnly,
    /// A real motion of the body: truth, gyro and star tracker all see it.
    Body,
}

/// A sinusoidal jitter `φ(t) = a sin(2π f t)` about the fixed axis `a / |a|`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jitter {
    /// Rotation-vector amplitude per body axis, rad (dissertation: 0.5 arcsec).
    pub amplitude: Vector3<f64>,
    /// Frequency f, Hz (dissertation: 1 Hz, solar-array articulation).
    pub frequency: f64,
    /// Whether the body really moves or only the gyro output does.
    pub mode: JitterMode,
}

impl Jitter {
    /// The rotation vector φ (rad) and its rate φ̇ (rad/s) at `t` seconds.
    pub fn rotation_and_rate(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let w = 2.0 * PI * self.frequency;
        let (s, c) = (w * t).sin_cos();
        (self.amplitude * s, self.amplitude * (w * c))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn slew() -> AxisSlew {
        AxisSlew {
            axis: Axis::X,
            rate: 2.4e-3,
            start: 100.0,
            duration: 1000.0,
            ramp: 20.0,
        }
    }

    #[test]
    fn slew_rate_is_the_derivative_of_its_angle() {
        let s = slew();
        let h = 1e-4;
        for t in [50.0, 105.0, 119.9, 120.1, 500.0, 1085.0, 1099.0, 1200.0] {
            let (a_plus, _) = s.angle_and_rate(t + h);
            let (a_minus, _) = s.angle_and_rate(t - h);
            let (_, rate) = s.angle_and_rate(t);
            // Central difference error ~ h² α⃛ ≈ 1e-8 × 6e-5: far below 1e-12.
            assert!(
                ((a_plus - a_minus) / (2.0 * h) - rate).abs() < 1e-12,
                "t = {t}"
            );
        }
    }

    #[test]
    fn slew_sweeps_rate_times_duration_less_one_ramp() {
        let s = slew();
        let (end, rate) = s.angle_and_rate(1e6);
        assert!((end - 2.4e-3 * 980.0).abs() < 1e-15);
        assert_eq!(rate, 0.0);
        // Continuity at the profile's joints.
        for bp in s.breakpoints() {
            let (a0, r0) = s.angle_and_rate(bp - 1e-9);
            let (a1, r1) = s.angle_and_rate(bp + 1e-9);
            assert!(
                (a0 - a1).abs() < 1e-11 && (r0 - r1).abs() < 1e-9,
                "joint {bp}"
            );
        }
    }

    #[test]
    fn step_slew_without_ramps() {
        let s = AxisSlew {
            ramp: 0.0,
            ..slew()
        };
        assert_eq!(s.angle_and_rate(100.5), (2.4e-3 * 0.5, 2.4e-3));
        assert_eq!(s.angle_and_rate(1100.5).0, 2.4e-3 * 1000.0);
    }
}
