//! The whole analysis of one gyro file: per axis the Allan deviations with confidence
//! intervals, the fitted coefficients, the PSD and its fit; and the filter configuration
//! that follows from them.

use serde::Serialize;

use super::allan::{AllanPoint, NoiseType, TauGrid, allan, confidence_interval, edf};
use super::fit::{NoiseFit, fit};
use super::input::GyroSeries;
use super::psd::{Psd, PsdFit, fit_psd, welch};
use crate::sensors::gyro_model::GyroNoise;

/// Axis names, body frame.
pub const AXES: [&str; 3] = ["x", "y", "z"];

/// One row of the Allan table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AllanRow {
    /// τ, s.
    pub tau: f64,
    /// Overlapping Allan deviation, rad/s.
    pub adev: f64,
    /// 1-sigma confidence interval, rad/s.
    pub ci_low: f64,
    /// See `ci_low`.
    pub ci_high: f64,
    /// Equivalent degrees of freedom used for the interval.
    pub edf: f64,
    /// Second differences summed.
    pub terms: usize,
    /// Non-overlapping (cluster) Allan deviation, rad/s.
    pub adev_clusters: f64,
    /// Modified Allan deviation, rad/s.
    pub mdev: f64,
}

/// The analysis of one axis.
#[derive(Debug, Clone, Serialize)]
pub struct AxisAnalysis {
    /// `x`, `y` or `z`.
    pub axis: &'static str,
    /// The Allan table.
    pub allan: Vec<AllanRow>,
    /// Coefficients from the Allan deviation.
    pub fit: NoiseFit,
    /// Coefficients from the PSD.
    pub psd_fit: PsdFit,
    /// The PSD (not serialised: it goes to its own CSV).
    #[serde(skip)]
    pub psd: Psd,
}

fn noise_type_at(fit: &NoiseFit, tau: f64) -> NoiseType {
    let q = fit.angle_white_noise.value;
    let n = fit.angle_random_walk.value;
    let b = fit.bias_instability.value;
    let k = fit.rate_random_walk.value;
    let terms = [
        (NoiseType::AngleWhiteNoise, 3.0 * q * q / (tau * tau)),
        (NoiseType::AngleRandomWalk, n * n / tau),
        (NoiseType::BiasInstability, 0.4413 * b * b),
        (NoiseType::RateRandomWalk, k * k * tau / 3.0),
    ];
    terms
        .iter()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map_or(NoiseType::AngleRandomWalk, |t| t.0)
}

/// Analyses the `axes` (indices 0–2) of `data` on `grid`, with PSD segments of `psd_segment`
/// samples.
pub fn analyse(
    data: &GyroSeries,
    axes: &[usize],
    grid: &TauGrid,
    psd_segment: usize,
) -> Vec<AxisAnalysis> {
    axes.iter()
        .filter(|&&a| a < 3)
        .map(|&a| {
            let series = &data.axes[a];
            let points: Vec<AllanPoint> = allan(series, grid);
            let n = series.points();
            let fit = fit(&points, n);
            let allan = points
                .iter()
                .map(|p| {
                    let kind = noise_type_at(&fit, p.tau);
                    // Independent segments add their degrees of freedom.
                    let dof: f64 = series
                        .segments
                        .iter()
                        .filter(|s| s.len() > 2 * p.m)
                        .map(|s| edf(kind, s.len(), p.m))
                        .sum();
                    let (ci_low, ci_high) = confidence_interval(p.adev, dof);
                    AllanRow {
                        tau: p.tau,
                        adev: p.adev,
                        ci_low,
                        ci_high,
                        edf: dof,
                        terms: p.terms,
                        adev_clusters: p.adev_clusters,
                        mdev: p.mdev,
                    }
                })
                .collect();
            let psd = welch(&data.rates[a], data.tau0, psd_segment);
            let psd_fit = fit_psd(&psd, data.tau0);
            AxisAnalysis {
                axis: AXES[a],
                allan,
                fit,
                psd_fit,
                psd,
            }
        })
        .collect()
}

/// The filter's noise from the Allan fits: the mean over the analysed axes (one gyro model
/// serves all three axes).
pub fn filter_noise(analyses: &[AxisAnalysis]) -> GyroNoise {
    let n = analyses.len().max(1) as f64;
    let mean = |f: fn(&NoiseFit) -> f64| analyses.iter().map(|a| f(&a.fit)).sum::<f64>() / n;
    GyroNoise {
        angle_white_noise: mean(|f| f.angle_white_noise.value),
        angle_random_walk: mean(|f| f.angle_random_walk.value),
        rate_random_walk: mean(|f| f.rate_random_walk.value),
    }
}

/// The `[noise]` section of a filter configuration (`padstream estimate --filter-config`),
/// with the same keys as a scenario's `[gyro.noise]`.
pub fn filter_config_toml(noise: &GyroNoise, source: &str) -> String {
    format!(
        "# from padstream noise: {source}\n\
         [noise]\n\
         angle_white_noise = {:e}  # rad\n\
         angle_random_walk = {:e}  # rad/s^½\n\
         rate_random_walk = {:e}  # rad/s^{{3/2}}\n",
        noise.angle_white_noise, noise.angle_random_walk, noise.rate_random_walk
    )
}
