//! Starless intervals from geometry: the Sun or the Moon near a tracker's boresight.
//!
//! At every star-tracker instant the boresight is carried to the inertial frame by the true
//! attitude, the spacecraft sits on the scenario's circular orbit, and the low-precision
//! ephemerides place the Sun and the Moon ([`crate::sensors::ephemeris::blinding`]). Consecutive blinded
//! instants of one cause form an interval from the first blinded frame to the first clear one,
//! so a frame is flagged exactly when the geometry at its own time says so.

use nalgebra::Vector3;

use crate::attitude::attitude_matrix;
use crate::sensors::ephemeris::{Exclusion, blinding};
use crate::sim::orbit::OrbitConfig;
use crate::sim::truth::TruthModel;
use crate::telemetry::StarlessInterval;
use crate::time::MissionTime;
use crate::time::calendar::TaiNs;

/// Where and how a tracker looks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry<'a> {
    /// The true motion (its attitude carries the boresight).
    pub truth: &'a TruthModel,
    /// The orbit (its position sees or does not see the Sun and Moon past the Earth).
    pub orbit: &'a OrbitConfig,
    /// Mission time 0 on the TAI scale.
    pub epoch: TaiNs,
    /// Boresight, unit vector in the body frame.
    pub boresight: Vector3<f64>,
    /// Exclusion half-angles.
    pub exclusion: Exclusion,
}

/// The blinded intervals of the frames at `0, period, 2 period, …` before `duration_ns`.
pub fn geometric_starless(
    g: &Geometry<'_>,
    period_ns: i64,
    duration_ns: i64,
) -> Vec<StarlessInterval> {
    let mut out: Vec<StarlessInterval> = Vec::new();
    let mut open: Option<StarlessInterval> = None;
    let mut t_ns = 0;
    while t_ns < duration_ns {
        let t = t_ns as f64 * 1e-9;
        let inertial = attitude_matrix(&g.truth.attitude(t)).transpose() * g.boresight;
        let cause = blinding(
            &inertial,
            &g.orbit.position_km(t),
            TaiNs(g.epoch.0 + t_ns),
            &g.exclusion,
        );
        match (&mut open, cause) {
            (Some(o), Some(c)) if o.cause == c => o.end = MissionTime(t_ns + period_ns),
            (o, c) => {
                if let Some(done) = o.take() {
                    out.push(StarlessInterval {
                        end: MissionTime(t_ns),
                        ..done
                    });
                }
                *o = c.map(|cause| StarlessInterval {
                    start: MissionTime(t_ns),
                    end: MissionTime(t_ns + period_ns),
                    cause,
                });
            }
        }
        t_ns += period_ns;
    }
    if let Some(o) = open {
        out.push(StarlessInterval {
            end: MissionTime(o.end.ns().min(duration_ns)),
            ..o
        });
    }
    out
}
