//! Nadir-pointing truth from the 3-1-3 orbit angles, with maneuvers as oscillations of them.
//!
//! `A = R3(u) R1(i) R3(Ω)` (algorithms.md §3): Ω the right ascension of the ascending node,
//! i the inclination, u the argument of latitude. The body rate follows analytically,
//! `ω = [Ω̇ sin i sin u + i̇ cos u, Ω̇ sin i cos u − i̇ sin u, Ω̇ cos i + u̇]`.
//! The dissertation's high slew (§6.3) and our RTW-like scan are sums of sinusoidal offsets on
//! i and u ([`AngleOscillation`]), so the truth stays analytic and exact.

use std::f64::consts::PI;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::attitude::{Axis, Quat, attitude_matrix, compose, elementary};
use crate::units::{DAY_S, DEG};

/// The nominal orbit (SI units; angles at mission time 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OrbitConfig {
    /// Orbital period, s (ICESat: 5800 s).
    pub period: f64,
    /// Inclination i, rad (ICESat: 94°).
    pub inclination: f64,
    /// Right ascension of the ascending node Ω at t = 0, rad.
    #[serde(default)]
    pub raan: f64,
    /// Nodal regression rate Ω̇, rad/s (dissertation: 0.5°/day).
    pub raan_rate: f64,
    /// Argument of latitude u at t = 0, rad.
    #[serde(default)]
    pub argument_of_latitude: f64,
}

impl OrbitConfig {
    /// The dissertation's ICESat orbit (§4.3): 5800 s, 94°, Ω̇ = 0.5°/day.
    pub fn icesat() -> OrbitConfig {
        OrbitConfig {
            period: 5800.0,
            inclination: 94.0 * DEG,
            raan: 0.0,
            raan_rate: 0.5 * DEG / DAY_S,
            argument_of_latitude: 0.0,
        }
    }

    /// The radius of the circular orbit of this period, km (Kepler's third law; ICESat's
    /// 5800 s gives 6977 km, 599 km up).
    pub fn radius_km(&self) -> f64 {
        (EARTH_GM_KM3_S2 * (self.period / (2.0 * PI)).powi(2)).cbrt()
    }

    /// The spacecraft's geocentric inertial position at `t` seconds, km: the nominal orbit's
    /// radial direction, body x of `A = R3(u) R1(i) R3(Ω)` without maneuvers (a maneuver turns
    /// the spacecraft, not its orbit).
    pub fn position_km(&self, t: f64) -> Vector3<f64> {
        let a = compose(
            &elementary(
                Axis::Z,
                self.argument_of_latitude + 2.0 * PI * t / self.period,
            ),
            &compose(
                &elementary(Axis::X, self.inclination),
                &elementary(Axis::Z, self.raan + self.raan_rate * t),
            ),
        );
        attitude_matrix(&a).transpose() * Vector3::x() * self.radius_km()
    }
}

/// The Earth's gravitational parameter, km³/s² (WGS-84).
pub const EARTH_GM_KM3_S2: f64 = 398_600.441_8;

/// Which orbit angle an oscillation moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OrbitAngle {
    /// The right ascension of the ascending node Ω (body x/y rates `Ω̇ sin i (sin u, cos u)`
    /// and z rate `Ω̇ cos i`).
    Raan,
    /// The inclination i (rotation about the line of nodes: body x/y rates
    /// `i̇ (cos u, −sin u)`, orthogonal to those of Ω).
    Inclination,
    /// The argument of latitude u (rotation about the orbit normal: body z rate).
    ArgumentOfLatitude,
}

/// Envelope of an oscillation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Window {
    /// Full amplitude from start to end: the dissertation's §6.3 form. The angle is continuous
    /// but the rate steps at both ends (the model's breakpoints).
    #[default]
    Rect,
    /// `sin²(π s / D)` envelope: angle and rate start and end at zero.
    Hann,
}

/// `δ(t) = a w(s) sin(2π s / P + φ)`, `s = t − start`, on `[start, start + duration]`, added
/// to one orbit angle. The field names are the scenario keys (SI units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AngleOscillation {
    /// The angle this term moves.
    pub target: OrbitAngle,
    /// Amplitude a, rad.
    pub amplitude: f64,
    /// Period P, s.
    pub period: f64,
    /// Start, s of mission time.
    pub start: f64,
    /// Duration D, s.
    pub duration: f64,
    /// Phase φ at the start, rad (default 0).
    #[serde(default)]
    pub phase: f64,
    /// Envelope w (default `rect`).
    #[serde(default)]
    pub window: Window,
}

impl AngleOscillation {
    /// The offset (rad) and its rate (rad/s) at `t` seconds.
    pub fn offset_and_rate(&self, t: f64) -> (f64, f64) {
        let s = t - self.start;
        if s <= 0.0 || s >= self.duration {
            return (0.0, 0.0);
        }
        let w = 2.0 * PI / self.period;
        let (sin, cos) = (w * s + self.phase).sin_cos();
        match self.window {
            Window::Rect => (self.amplitude * sin, self.amplitude * w * cos),
            Window::Hann => {
                let v = PI / self.duration;
                let (hs, hc) = (v * s).sin_cos();
                let env = hs * hs;
                let env_rate = 2.0 * hs * hc * v;
                (
                    self.amplitude * env * sin,
                    self.amplitude * (env * w * cos + env_rate * sin),
                )
            }
        }
    }

    /// Where the rate is not smooth (s of mission time).
    pub fn breakpoints(&self) -> [f64; 2] {
        [self.start, self.start + self.duration]
    }
}

/// The 3-1-3 angles and their rates at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitAngles {
    /// Ω, rad.
    pub raan: f64,
    /// i, rad.
    pub inclination: f64,
    /// u, rad.
    pub argument_of_latitude: f64,
    /// Ω̇, rad/s.
    pub raan_rate: f64,
    /// i̇, rad/s.
    pub inclination_rate: f64,
    /// u̇, rad/s.
    pub argument_of_latitude_rate: f64,
}

/// The orbit with its maneuver oscillations.
#[derive(Debug, Clone, PartialEq)]
pub struct OrbitMotion {
    /// The nominal orbit.
    pub orbit: OrbitConfig,
    /// Oscillations added to i and u.
    pub oscillations: Vec<AngleOscillation>,
}

impl OrbitMotion {
    /// The angles at `t` seconds of mission time.
    pub fn angles(&self, t: f64) -> OrbitAngles {
        let o = &self.orbit;
        let u_rate = 2.0 * PI / o.period;
        let mut a = OrbitAngles {
            raan: o.raan + o.raan_rate * t,
            inclination: o.inclination,
            argument_of_latitude: o.argument_of_latitude + u_rate * t,
            raan_rate: o.raan_rate,
            inclination_rate: 0.0,
            argument_of_latitude_rate: u_rate,
        };
        for osc in &self.oscillations {
            let (d, d_rate) = osc.offset_and_rate(t);
            match osc.target {
                OrbitAngle::Raan => {
                    a.raan += d;
                    a.raan_rate += d_rate;
                }
                OrbitAngle::Inclination => {
                    a.inclination += d;
                    a.inclination_rate += d_rate;
                }
                OrbitAngle::ArgumentOfLatitude => {
                    a.argument_of_latitude += d;
                    a.argument_of_latitude_rate += d_rate;
                }
            }
        }
        a
    }

    /// The orbit-frame attitude `A = R3(u) R1(i) R3(Ω)` at `t` seconds.
    pub fn attitude(&self, t: f64) -> Quat {
        let a = self.angles(t);
        compose(
            &elementary(Axis::Z, a.argument_of_latitude),
            &compose(
                &elementary(Axis::X, a.inclination),
                &elementary(Axis::Z, a.raan),
            ),
        )
    }

    /// The body rate of [`OrbitMotion::attitude`] at `t` seconds, rad/s (algorithms.md §3).
    pub fn body_rate(&self, t: f64) -> Vector3<f64> {
        let a = self.angles(t);
        let (si, ci) = a.inclination.sin_cos();
        let (su, cu) = a.argument_of_latitude.sin_cos();
        Vector3::new(
            a.raan_rate * si * su + a.inclination_rate * cu,
            a.raan_rate * si * cu - a.inclination_rate * su,
            a.raan_rate * ci + a.argument_of_latitude_rate,
        )
    }

    /// Where the rate is not smooth (s of mission time).
    pub fn breakpoints(&self) -> impl Iterator<Item = f64> + '_ {
        self.oscillations.iter().flat_map(|o| o.breakpoints())
    }
}
