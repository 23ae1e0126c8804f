//! Mission time: integer nanoseconds since the run's declared epoch.
//!
//! Mission time is data (architecture.md, principle 1): every sample carries it, and nothing
//! numerical reads the wall clock. Integer nanoseconds keep sample epochs exact over a mission
//! (`i64` ns spans ±292 years), so that "the star frame stamped t_k" is an equality, not a
//! tolerance. The calendar stamps of files (ISO-8601 in TAI or UTC, decimal seconds from an
//! epoch) are converted onto it exactly by [`calendar`].

pub mod calendar;

use std::fmt;

/// Nanoseconds per second.
pub const NS_PER_S: i64 = 1_000_000_000;

/// A mission time stamp: nanoseconds since the epoch declared by the scenario or telemetry file
/// (time system TAI unless the file says otherwise).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct MissionTime(pub i64);

impl MissionTime {
    /// The epoch itself.
    pub const ZERO: MissionTime = MissionTime(0);

    /// Nanoseconds since the epoch.
    pub const fn ns(self) -> i64 {
        self.0
    }

    /// Seconds since the epoch, for the analytic models (exact to ~1e-16 relative).
    pub fn as_secs_f64(self) -> f64 {
        // Split so that whole seconds convert exactly and only the fraction rounds.
        let s = self.0.div_euclid(NS_PER_S);
        let frac = self.0.rem_euclid(NS_PER_S);
        s as f64 + frac as f64 / 1e9
    }

    /// The time stamp nearest to `secs` seconds, or `None` if `secs` is not finite or out of
    /// the `i64` nanosecond range.
    pub fn from_secs_f64(secs: f64) -> Option<MissionTime> {
        let ns = (secs * 1e9).round();
        // i64::MAX as f64 rounds up to 2^63, so compare strictly below it.
        if ns.is_finite() && ns >= i64::MIN as f64 && ns < i64::MAX as f64 {
            Some(MissionTime(ns as i64))
        } else {
            None
        }
    }

    /// This time plus `ns` nanoseconds.
    pub const fn plus_ns(self, ns: i64) -> MissionTime {
        MissionTime(self.0 + ns)
    }
}

impl fmt::Display for MissionTime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ns", self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_round_trip_exactly_at_sample_epochs() {
        for k in [0_i64, 1, 7, 863_999, 864_000] {
            let t = MissionTime(k * 100_000_000);
            assert_eq!(MissionTime::from_secs_f64(t.as_secs_f64()), Some(t));
        }
        assert_eq!(MissionTime(-1_500_000_000).as_secs_f64(), -1.5);
    }

    #[test]
    fn non_finite_seconds_have_no_time() {
        assert_eq!(MissionTime::from_secs_f64(f64::NAN), None);
        assert_eq!(MissionTime::from_secs_f64(f64::INFINITY), None);
        assert_eq!(MissionTime::from_secs_f64(1e12), None);
    }
}
