//! The true attitude and body rate: orbit motion, then slews, then (optionally) body jitter.
//!
//! `A(t) = D_J(t) D_Sn(t) ⋯ D_S1(t) A_orbit(t)`, each `D` a passive rotation about a fixed body
//! axis (see [`super::body_motion`]). Everything is analytic in t: the attitude at any instant
//! is exact, and the gyro's true increment is the quadrature of the analytic rate.

use nalgebra::Vector3;

use super::body_motion::{AxisSlew, Jitter, JitterMode};
use super::orbit::OrbitMotion;
use super::quadrature;
use crate::attitude::{Quat, compose, rotq};

/// Longest quadrature panel, s: 5-point Gauss–Legendre on ≤ 0.1 s pieces of the orbit and
/// maneuver rates (periods ≥ 100 s) is exact to f64 round-off.
const MAX_PANEL_S: f64 = 0.1;

/// The complete true motion of a scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthModel {
    orbit: OrbitMotion,
    slews: Vec<AxisSlew>,
    jitter: Option<Jitter>,
    breakpoints: Vec<f64>,
    max_panel: f64,
}

impl TruthModel {
    /// Builds the model; slews are applied in order of their start time.
    pub fn new(orbit: OrbitMotion, mut slews: Vec<AxisSlew>, jitter: Option<Jitter>) -> Self {
        slews.sort_by(|a, b| a.start.total_cmp(&b.start));
        let mut breakpoints: Vec<f64> = orbit
            .breakpoints()
            .chain(slews.iter().flat_map(|s| s.breakpoints()))
            .collect();
        breakpoints.sort_by(f64::total_cmp);
        breakpoints.dedup();
        // Eight panels per jitter period keep the quadrature exact to round-off.
        let max_panel = match jitter {
            Some(j) if j.frequency > 0.0 => MAX_PANEL_S.min(0.125 / j.frequency),
            _ => MAX_PANEL_S,
        };
        TruthModel {
            orbit,
            slews,
            jitter,
            breakpoints,
            max_panel,
        }
    }

    fn body_jitter(&self) -> Option<&Jitter> {
        self.jitter.as_ref().filter(|j| j.mode == JitterMode::Body)
    }

    /// The true attitude (inertial → body) at `t` seconds.
    pub fn attitude(&self, t: f64) -> Quat {
        let mut q = self.orbit.attitude(t);
        for s in &self.slews {
            let (angle, _) = s.angle_and_rate(t);
            q = compose(&rotq(&(s.axis.unit() * angle)), &q);
        }
        if let Some(j) = self.body_jitter() {
            q = compose(&rotq(&j.rotation_and_rate(t).0), &q);
        }
        q
    }

    /// The true body rate at `t` seconds, rad/s, body frame.
    pub fn body_rate(&self, t: f64) -> Vector3<f64> {
        let mut w = self.orbit.body_rate(t);
        for s in &self.slews {
            let (angle, rate) = s.angle_and_rate(t);
            w = add_layer(&w, &(s.axis.unit() * angle), &(s.axis.unit() * rate));
        }
        if let Some(j) = self.body_jitter() {
            let (phi, phi_rate) = j.rotation_and_rate(t);
            w = add_layer(&w, &phi, &phi_rate);
        }
        w
    }

    /// The rate the gyro senses at `t` seconds: the body rate, plus the jitter when it is a
    /// gyro-only disturbance.
    pub fn sensed_rate(&self, t: f64) -> Vector3<f64> {
        let w = self.body_rate(t);
        match &self.jitter {
            Some(j) if j.mode == JitterMode::GyroOnly => w + j.rotation_and_rate(t).1,
            _ => w,
        }
    }

    /// `∫ sensed_rate dt` over `[t0, t1]` seconds, rad, body frame: what an error-free
    /// rate-integrating gyro outputs over the interval.
    pub fn sensed_increment(&self, t0: f64, t1: f64) -> Vector3<f64> {
        quadrature::integrate(
            |t| self.sensed_rate(t),
            t0,
            t1,
            &self.breakpoints,
            self.max_panel,
        )
    }

    /// Instants (s) where the rate is not smooth, sorted.
    pub fn breakpoints(&self) -> &[f64] {
        &self.breakpoints
    }
}

/// `ω = ω_D + D ω_below` for a layer `D = A(rotq(φ))` rotating about the fixed axis of `φ`.
fn add_layer(below: &Vector3<f64>, phi: &Vector3<f64>, phi_rate: &Vector3<f64>) -> Vector3<f64> {
    // D v = A(q) v = q⁻¹ * v in nalgebra (attitude module docs).
    phi_rate + rotq(phi).inverse() * below
}

#[cfg(test)]
mod tests {
    use super::super::orbit::{AngleOscillation, OrbitAngle, OrbitConfig, Window};
    use super::*;
    use crate::attitude::{Axis, attitude_error};
    use crate::units::{ARCSEC, DEG};

    fn models() -> Vec<(&'static str, TruthModel)> {
        let nominal = OrbitMotion {
            orbit: OrbitConfig::icesat(),
            oscillations: vec![],
        };
        let slew = |angle, amplitude, window| AngleOscillation {
            target: angle,
            amplitude,
            period: 500.0,
            start: 100.0,
            duration: 1500.0,
            phase: 0.0,
            window,
        };
        let high_slew = OrbitMotion {
            orbit: OrbitConfig::icesat(),
            oscillations: vec![
                slew(OrbitAngle::Inclination, 126.0 * DEG, Window::Rect),
                slew(OrbitAngle::ArgumentOfLatitude, 48.0 * DEG, Window::Hann),
            ],
        };
        let axis = |axis, start| AxisSlew {
            axis,
            rate: 500.0 * ARCSEC,
            start,
            duration: 400.0,
            ramp: 20.0,
        };
        let jitter = |mode| Jitter {
            amplitude: Vector3::new(0.5, 0.3, 0.1) * ARCSEC,
            frequency: 1.0,
            mode,
        };
        vec![
            ("nominal", TruthModel::new(nominal.clone(), vec![], None)),
            ("high slew", TruthModel::new(high_slew, vec![], None)),
            (
                "axis slews + body jitter",
                TruthModel::new(
                    nominal.clone(),
                    vec![
                        axis(Axis::Y, 600.0),
                        axis(Axis::X, 100.0),
                        axis(Axis::Z, 300.0),
                    ],
                    Some(jitter(JitterMode::Body)),
                ),
            ),
            (
                "gyro-only jitter",
                TruthModel::new(nominal, vec![], Some(jitter(JitterMode::GyroOnly))),
            ),
        ]
    }

    #[test]
    fn nominal_rate_is_orbit_rate_about_z() {
        let (_, m) = &models()[0];
        for k in 0..58 {
            let w = m.body_rate(k as f64 * 100.0) / ARCSEC;
            assert!((w.z - 223.45).abs() < 0.1, "{w}");
            assert!(w.x.abs() < 1.0 && w.y.abs() < 1.0, "{w}");
        }
    }

    #[test]
    fn body_rate_is_the_derivative_of_the_attitude() {
        // q(t + h) = q(t − h) ⊗-propagated by ∫ω ≈ 2h ω(t) + O(h³ ω̈, h³ ω × ω̇).
        let h = 1e-3;
        for (name, m) in models() {
            for k in 0..200 {
                let t = 3.7 + k as f64 * 9.31;
                if m.breakpoints().iter().any(|b| (b - t).abs() < 2.0 * h) {
                    continue;
                }
                let fd = attitude_error(&m.attitude(t - h), &m.attitude(t + h)) / (2.0 * h);
                let w = m.body_rate(t);
                // The high slew turns at ~0.03 rad/s with ω̇ ~ 4e-4 rad/s²: the O(h²) terms
                // stay below 1e-9 rad/s; everything else is far smaller.
                assert!((fd - w).norm() < 1e-9, "{name} t = {t}: {fd} vs {w}");
            }
        }
    }

    #[test]
    fn gyro_only_jitter_moves_the_gyro_not_the_body() {
        let (_, m) = &models()[3];
        let t = 10.25;
        let d = m.sensed_rate(t) - m.body_rate(t);
        let expected = Vector3::new(0.5, 0.3, 0.1) * ARCSEC * 2.0 * std::f64::consts::PI;
        assert!((d - expected * (2.0 * std::f64::consts::PI * t).cos()).norm() < 1e-18);
        let (_, nominal) = &models()[0];
        assert_eq!(m.attitude(t), nominal.attitude(t));
    }
}
