//! One deviation of one series as a table: per averaging time the value, the noise identified
//! there, the equivalent degrees of freedom and the 1-sigma confidence interval.
//!
//! The noise at each τ is identified on the longest segment by the lag-1 autocorrelation
//! ([`super::noise_id`]); where too few decimated points remain (long τ), the identification
//! of the longest τ that had enough is carried on, and a series too short for any is assumed
//! white FM (angle random walk), the usual gyro case. The EDF (summed over segments, which are
//! independent) is Greenhall & Riley's for the Allan and Hadamard families and SP 1065's
//! Tables 7–8 for the total deviations ([`super::edf`]).

use serde::Serialize;

use super::allan::{NoiseType, edf as simple_edf};
use super::deviations::{DevPoint, Deviation, deviation};
use super::edf::{Estimator, ONE_SIGMA, confidence_interval, greenhall, mtotdev, totdev};
use super::noise_id::{NoiseId, identify};
use super::series::Series;

/// Where a row's noise type came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum NoiseSource {
    /// Identified at this τ.
    Identified,
    /// Carried from the longest τ that could be identified.
    Carried,
    /// Assumed white FM: no τ had enough points.
    Assumed,
}

/// One row of a deviation table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DeviationRow {
    /// Averaging time, s.
    pub tau: f64,
    /// Averaging factor, τ/τ0.
    pub m: usize,
    /// The deviation (rate units; time units for TDEV/TTOTDEV).
    pub value: f64,
    /// 1-sigma interval, same unit.
    pub ci_low: f64,
    /// See `ci_low`.
    pub ci_high: f64,
    /// Equivalent degrees of freedom of the variance.
    pub edf: f64,
    /// Terms averaged.
    pub n: usize,
    /// Power-law exponent α of the noise used for the EDF (`S_y ∝ f^α`).
    pub alpha: i32,
    /// How α was found.
    pub noise_source: NoiseSource,
}

/// The estimator structure of an Allan- or Hadamard-family deviation.
fn estimator(dev: Deviation) -> Estimator {
    Estimator {
        d: dev.difference_order(),
        overlapping: !matches!(dev, Deviation::Adev | Deviation::Hdev),
        modified: matches!(dev, Deviation::Mdev | Deviation::Tdev),
    }
}

/// SP 1065 Table 5's simple EDF for the nearest of its noise types, for the few cases the
/// Greenhall algorithm does not cover.
fn fallback_edf(alpha: i32, m: usize, n: usize) -> f64 {
    let kind = match alpha {
        a if a >= 1 => NoiseType::AngleWhiteNoise,
        0 => NoiseType::AngleRandomWalk,
        -1 => NoiseType::BiasInstability,
        _ => NoiseType::RateRandomWalk,
    };
    simple_edf(kind, n, m)
}

/// The EDF of `dev` at factor `m` for noise `alpha` over one segment of `n` phase points;
/// `None` when the segment has no term.
pub fn segment_edf(dev: Deviation, alpha: i32, m: usize, n: usize) -> Option<f64> {
    if n <= dev.difference_order() as usize * m {
        return None;
    }
    let e = match dev {
        Deviation::Totdev => {
            totdev(alpha, m, n).or_else(|| greenhall(alpha, estimator(Deviation::Oadev), m, n))
        }
        Deviation::Mtotdev | Deviation::Ttotdev => mtotdev(alpha, m, n),
        _ => greenhall(alpha, estimator(dev), m, n),
    };
    Some(e.unwrap_or_else(|| fallback_edf(alpha, m, n)).max(1e-3))
}

/// The noise at each of `factors` (ascending), identified on `x` with at most `dmax`
/// differences, carried where it cannot be identified.
pub fn noise_types(
    x: &[f64],
    factors: &[usize],
    dmax: u32,
) -> Vec<(Option<NoiseId>, i32, NoiseSource)> {
    let mut last: Option<i32> = None;
    factors
        .iter()
        .map(|&m| match identify(x, m, dmax) {
            Some(id) => {
                last = Some(id.alpha);
                (Some(id), id.alpha, NoiseSource::Identified)
            }
            None => match last {
                Some(a) => (None, a, NoiseSource::Carried),
                None => (None, 0, NoiseSource::Assumed),
            },
        })
        .collect()
}

/// The table of `dev` over `series` at `factors` (ascending).
pub fn deviation_table(series: &Series, dev: Deviation, factors: &[usize]) -> Vec<DeviationRow> {
    let points: Vec<DevPoint> = deviation(series, dev, factors);
    let longest = series
        .segments
        .iter()
        .max_by_key(|s| s.len())
        .map_or(&[][..], Vec::as_slice);
    let ms: Vec<usize> = points.iter().map(|p| p.m).collect();
    let ids = noise_types(longest, &ms, dev.difference_order());
    points
        .iter()
        .zip(ids)
        .map(|(p, (_, alpha, noise_source))| {
            let edf: f64 = series
                .segments
                .iter()
                .filter_map(|s| segment_edf(dev, alpha, p.m, s.len()))
                .sum::<f64>()
                .max(1e-3);
            let (ci_low, ci_high) = confidence_interval(p.value, edf, ONE_SIGMA);
            DeviationRow {
                tau: p.tau,
                m: p.m,
                value: p.value,
                ci_low,
                ci_high,
                edf,
                n: p.terms,
                alpha,
                noise_source,
            }
        })
        .collect()
}
