//! The quicklook: the filter's rows as soon as they exist, for near-real-time users. A row is
//! `starless` once more than the gap threshold has passed since the filter's last star
//! update: that is when the gap detector declares a starless interval, and all a consumer can
//! know at the time the row is written. The first threshold seconds of an interval stay
//! `ekf`; the definitive product, written later, knows the whole interval.

use crate::estimators::{Estimate, flags};
use crate::offline::{ProductRow, Source};

/// Classifies the filter's rows, in time order.
#[derive(Debug, Clone)]
pub struct Quicklook {
    threshold_ns: i64,
    last_update_ns: Option<i64>,
}

impl Quicklook {
    /// With the launch file's gap threshold (`[gaps] threshold`), ns.
    pub fn new(threshold_ns: i64) -> Self {
        Quicklook {
            threshold_ns,
            last_update_ns: None,
        }
    }

    /// The quicklook row of the filter's next estimate.
    pub fn row(&mut self, e: &Estimate) -> ProductRow {
        let t = e.time.ns();
        if e.flags & flags::STAR_UPDATE != 0 || self.last_update_ns.is_none() {
            self.last_update_ns = Some(t);
        }
        let since = self.last_update_ns.map_or(0, |u| t.saturating_sub(u));
        ProductRow {
            estimate: *e,
            source: if since > self.threshold_ns {
                Source::Starless
            } else {
                Source::Ekf
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::time::MissionTime;

    fn estimate(t_s: i64, update: bool) -> Estimate {
        Estimate {
            time: MissionTime(t_s * 1_000_000_000),
            attitude: crate::attitude::Quat::identity(),
            attitude_sigma: nalgebra::Vector3::zeros(),
            calibration: crate::estimators::CalibrationEstimate {
                bias: nalgebra::Vector3::zeros(),
                scale_factor: nalgebra::Vector3::zeros(),
                misalignment: [0.0; 6],
            },
            calibration_sigma: [0.0; 12],
            flags: if update { flags::STAR_UPDATE } else { 0 },
        }
    }

    #[test]
    fn rows_past_the_threshold_since_the_last_update_are_starless() {
        let mut q = Quicklook::new(10_000_000_000);
        let sources: Vec<Source> = [
            (0, true),
            (5, false),
            (10, false),
            (11, false),
            (12, true),
            (13, false),
        ]
        .iter()
        .map(|&(t, u)| q.row(&estimate(t, u)).source)
        .collect();
        use Source::*;
        assert_eq!(sources, [Ekf, Ekf, Ekf, Starless, Ekf, Ekf]);
    }
}
