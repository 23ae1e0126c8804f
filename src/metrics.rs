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
    let mut acc = Accumulator::default();
    for (t, e, s) in errors(estimates, truth) {
        if keep(t) {
            acc.push(&e, &s);
        }
    }
    acc.finish()
}

/// [`Metrics`] accumulated one sample at a time, in constant memory, so that a streaming node
/// can keep them as it writes (the product node's summary) and get what [`metrics`] gives the
/// offline run: both use this. Means and variances by Welford's update, which keeps the
/// precision of the two-pass formula (no sum of squares minus the squared mean).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Accumulator {
    n: usize,
    mean: [f64; 3],
    m2: [f64; 3],
    mean_sq: [f64; 3],
    max_abs: [f64; 3],
    within: [usize; 3],
}

impl Accumulator {
    /// Adds one sample: the body-frame error (rad) and the estimate's 1-sigma (rad).
    pub fn push(&mut self, error: &Vector3<f64>, sigma: &Vector3<f64>) {
        self.n += 1;
        let n = self.n as f64;
        for axis in 0..3 {
            let e = error[axis];
            let delta = e - self.mean[axis];
            self.mean[axis] += delta / n;
            self.m2[axis] += delta * (e - self.mean[axis]);
            self.mean_sq[axis] += (e * e - self.mean_sq[axis]) / n;
            self.max_abs[axis] = self.max_abs[axis].max(e.abs());
            if e.abs() < sigma[axis] {
                self.within[axis] += 1;
            }
        }
    }

    /// The metrics so far; `None` before the first sample.
    pub fn finish(&self) -> Option<Metrics> {
        if self.n == 0 {
            return None;
        }
        let n = self.n as f64;
        let mut m = Metrics {
            samples: self.n,
            ..Metrics::default()
        };
        for axis in 0..3 {
            m.axes[axis] = AxisStats {
                std: (self.m2[axis] / n).max(0.0).sqrt(),
                rms: self.mean_sq[axis].max(0.0).sqrt(),
                max_abs: self.max_abs[axis],
                mean: self.mean[axis],
            };
            m.within_one_sigma[axis] = self.within[axis] as f64 / n;
        }
        m.pointing = (m.axes[0].std.powi(2) + m.axes[1].std.powi(2)).sqrt();
        Some(m)
    }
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

    /// The one-pass accumulator agrees with the two-pass textbook formulas on errors with a
    /// mean 1000 times their spread (where a sum of squares would lose six digits): to 1e-9
    /// relative, far below the 1e-3″ the tables print.
    #[test]
    fn the_accumulator_keeps_two_pass_precision() {
        let errs: Vec<f64> = (0..100_000)
            .map(|k| 1e-3 + 1e-6 * ((k as f64 * 0.7).sin()))
            .collect();
        let mut acc = Accumulator::default();
        for e in &errs {
            acc.push(&Vector3::new(*e, -*e, 0.0), &Vector3::repeat(1.0));
        }
        let m = acc.finish().unwrap();
        let n = errs.len() as f64;
        let mean = errs.iter().sum::<f64>() / n;
        let std = (errs.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
        let rms = (errs.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
        assert!(
            (m.axes[0].std - std).abs() < 1e-9 * std,
            "{} vs {std}",
            m.axes[0].std
        );
        assert!((m.axes[1].std - std).abs() < 1e-9 * std);
        assert!((m.axes[0].mean - mean).abs() < 1e-12 * mean);
        assert!((m.axes[0].rms - rms).abs() < 1e-12 * rms);
        assert_eq!(m.axes[2].std, 0.0);
        assert_eq!(m.within_one_sigma, [1.0, 1.0, 1.0]);
        assert!(Accumulator::default().finish().is_none());
    }
}
