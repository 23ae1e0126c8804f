//! Accuracy metrics exactly as the dissertation's tables (algorithms.md §8).
//!
//! Per axis (roll, pitch, yaw = body x, y, z) over the evaluation samples: the population
//! standard deviation of the attitude error against truth, its RMS and max |error|; the pointing
//! angle error `sqrt(sd_roll² + sd_pitch²)`; and the fraction of samples whose error lies within
//! the estimate's own 1-sigma (filter consistency; 0.683 for a consistent Gaussian estimate).

use nalgebra::Vector3;

use crate::attitude::attitude_error;
use crate::estimators::Estimate;
use crate::telemetry::{StarlessInterval, TruthSample};
use crate::time::MissionTime;
use crate::units::ARCSEC;

/// Statistics of one axis' error, rad.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisStats {
    /// Population standard deviation.
    pub std: f64,
    /// Root mean square.
    pub rms: f64,
    /// Largest |error|.
    pub max_abs: f64,
    /// Mean.
    pub mean: f64,
}

/// The table row of one estimate against truth.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Metrics {
    /// Samples compared.
    pub samples: usize,
    /// Roll, pitch, yaw error statistics (body x, y, z), rad.
    pub axes: [AxisStats; 3],
    /// `sqrt(sd_roll² + sd_pitch²)`, rad.
    pub pointing: f64,
    /// Per axis, the fraction of samples with |error| < 1-sigma.
    pub within_one_sigma: [f64; 3],
}

impl Metrics {
    /// Pointing angle error in arcseconds, as the tables print it.
    pub fn pointing_arcsec(&self) -> f64 {
        self.pointing / ARCSEC
    }

    /// Per-axis standard deviations in arcseconds.
    pub fn std_arcsec(&self) -> [f64; 3] {
        self.axes.map(|a| a.std / ARCSEC)
    }
}

/// The body-frame error of each estimate against the truth at the same epoch, with the
/// estimate's 1-sigma; estimates without a truth sample at their time are skipped.
pub fn errors(
    estimates: &[Estimate],
    truth: &[TruthSample],
) -> Vec<(MissionTime, Vector3<f64>, Vector3<f64>)> {
    let mut out = Vec::with_capacity(estimates.len());
    let mut j = 0;
    for e in estimates {
        while j < truth.len() && truth[j].time < e.time {
            j += 1;
        }
        if j < truth.len() && truth[j].time == e.time {
            out.push((
                e.time,
                attitude_error(&e.attitude, &truth[j].attitude),
                e.attitude_sigma,
            ));
        }
    }
    out
}

/// Metrics over the samples whose time passes `keep`; `None` if none does.
pub fn metrics(
    estimates: &[Estimate],
    truth: &[TruthSample],
    keep: impl Fn(MissionTime) -> bool,
) -> Option<Metrics> {
    let errs: Vec<_> = errors(estimates, truth)
        .into_iter()
        .filter(|(t, _, _)| keep(*t))
        .collect();
    if errs.is_empty() {
        return None;
    }
    let n = errs.len() as f64;
    let mut m = Metrics {
        samples: errs.len(),
        ..Metrics::default()
    };
    for axis in 0..3 {
        let mean = errs.iter().map(|(_, e, _)| e[axis]).sum::<f64>() / n;
        let var = errs
            .iter()
            .map(|(_, e, _)| (e[axis] - mean).powi(2))
            .sum::<f64>()
            / n;
        let ms = errs.iter().map(|(_, e, _)| e[axis].powi(2)).sum::<f64>() / n;
        let max_abs = errs
            .iter()
            .fold(0.0_f64, |a, (_, e, _)| a.max(e[axis].abs()));
        let within = errs
            .iter()
            .filter(|(_, e, s)| e[axis].abs() < s[axis])
            .count() as f64
            / n;
        m.axes[axis] = AxisStats {
            std: var.sqrt(),
            rms: ms.sqrt(),
            max_abs,
            mean,
        };
        m.within_one_sigma[axis] = within;
    }
    m.pointing = (m.axes[0].std.powi(2) + m.axes[1].std.powi(2)).sqrt();
    Some(m)
}

/// A table in the dissertation's layout: per row the roll, pitch and yaw standard deviations
/// and the pointing angle error, all in arcseconds; then RMS, max and the within-1σ fractions.
pub fn format_table(rows: &[(String, Option<Metrics>)]) -> String {
    let width = rows.iter().map(|(l, _)| l.len()).max().unwrap_or(0).max(6);
    let mut out = format!(
        "{:width$}  {:>8} {:>8} {:>8} {:>9}   {:>8} {:>8} {:>8}  {:>5} {:>5} {:>5}\n",
        "", "Roll", "Pitch", "Yaw", "Pointing", "RMS r", "RMS p", "Max p", "1σ r", "1σ p", "1σ y"
    );
    for (label, m) in rows {
        match m {
            Some(m) => {
                let sd = m.std_arcsec();
                let rms = m.axes.map(|a| a.rms / ARCSEC);
                out += &format!(
                    "{label:width$}  {:>8.3} {:>8.3} {:>8.3} {:>9.3}   {:>8.3} {:>8.3} {:>8.3}  {:>5.2} {:>5.2} {:>5.2}\n",
                    sd[0],
                    sd[1],
                    sd[2],
                    m.pointing_arcsec(),
                    rms[0],
                    rms[1],
                    m.axes[1].max_abs / ARCSEC,
                    m.within_one_sigma[0],
                    m.within_one_sigma[1],
                    m.within_one_sigma[2],
                );
            }
            None => out += &format!("{label:width$}  (no samples)\n"),
        }
    }
    out
}

/// Whether `t` lies in any of `gaps`.
pub fn in_gaps(gaps: &[StarlessInterval], t: MissionTime) -> bool {
    gaps.iter().any(|g| g.contains(t))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::{Quat, compose, rotq};
    use crate::estimators::CalibrationEstimate;

    #[test]
    fn population_statistics_of_known_errors() {
        let errs = [1.0, -1.0, 3.0, -3.0].map(|a| a * ARCSEC);
        let truth: Vec<TruthSample> = (0..4)
            .map(|k| TruthSample {
                time: MissionTime(k),
                attitude: Quat::identity(),
                body_rate_rad_s: Vector3::zeros(),
                bias_rad_s: Vector3::zeros(),
            })
            .collect();
        let est: Vec<Estimate> = (0..4)
            .map(|k| Estimate {
                time: MissionTime(k as i64),
                // q_true = rotq(e) ⊗ q_est, so q_est = rotq(−e) ⊗ q_true.
                attitude: compose(&rotq(&Vector3::new(-errs[k], 0.0, 0.0)), &Quat::identity()),
                attitude_sigma: Vector3::repeat(2.0 * ARCSEC),
                calibration: CalibrationEstimate {
                    bias: Vector3::zeros(),
                    scale_factor: Vector3::zeros(),
                    misalignment: [0.0; 6],
                },
                calibration_sigma: [0.0; 12],
                flags: 0,
            })
            .collect();
        let m = metrics(&est, &truth, |_| true).unwrap();
        assert_eq!(m.samples, 4);
        assert!((m.std_arcsec()[0] - 5f64.sqrt()).abs() < 1e-9);
        assert!((m.axes[0].max_abs / ARCSEC - 3.0).abs() < 1e-9);
        assert!((m.pointing_arcsec() - 5f64.sqrt()).abs() < 1e-9);
        assert_eq!(m.within_one_sigma[0], 0.5);
        assert!(metrics(&est, &truth, |t| t.ns() > 10).is_none());
    }
}
