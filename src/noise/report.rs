//! The whole analysis of one gyro file: per axis the Allan deviations with confidence
//! intervals, the fitted coefficients, the PSD and its fit; and the filter configuration
//! that follows from them.

use serde::Serialize;

use super::allan::{AllanPoint, TauGrid, allan};
use super::deviations::Deviation;
use super::fit::{NoiseFit, fit};
use super::input::GyroSeries;
use super::psd::{Psd, PsdFit, fit_psd, welch};
use super::table::{DeviationRow, deviation_table};
use crate::sensors::gyro_model::GyroNoise;

/// Axis names of gyro files, body frame.
pub const AXES: [&str; 3] = ["x", "y", "z"];

/// One row of the Allan table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AllanRow {
    /// τ, s.
    pub tau: f64,
    /// Overlapping Allan deviation, rad/s.
    pub adev: f64,
    /// 1-sigma confidence interval, rad/s (the OADEV table's: noise identified per τ, Greenhall
    /// EDF).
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
    /// The channel: `x`, `y` or `z` for gyro files, else the column's name.
    pub axis: String,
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

/// Analyses the channels `axes` (indices into `data.names`) on `grid`, with PSD segments of `psd_segment`
/// samples.
pub fn analyse(
    data: &GyroSeries,
    axes: &[usize],
    grid: &TauGrid,
    psd_segment: usize,
) -> Vec<AxisAnalysis> {
    axes.iter()
        .filter(|&&a| a < data.axes.len())
        .map(|&a| {
            let series = &data.axes[a];
            let points: Vec<AllanPoint> = allan(series, grid);
            let n = series.points();
            let fit = fit(&points, n);
            let factors: Vec<usize> = points.iter().map(|p| p.m).collect();
            let oadev = deviation_table(series, Deviation::Oadev, &factors);
            let allan = points
                .iter()
                .zip(&oadev)
                .map(|(p, r)| AllanRow {
                    tau: p.tau,
                    adev: p.adev,
                    ci_low: r.ci_low,
                    ci_high: r.ci_high,
                    edf: r.edf,
                    terms: p.terms,
                    adev_clusters: p.adev_clusters,
                    mdev: p.mdev,
                })
                .collect();
            let psd = welch(&data.rates[a], data.tau0, psd_segment);
            let psd_fit = fit_psd(&psd, data.tau0);
            AxisAnalysis {
                axis: data.names[a].clone(),
                allan,
                fit,
                psd_fit,
                psd,
            }
        })
        .collect()
}

/// One requested deviation of one channel.
#[derive(Debug, Clone, Serialize)]
pub struct DeviationTable {
    /// Which deviation.
    pub deviation: Deviation,
    /// The channel's name.
    pub axis: String,
    /// Its rows, ascending τ.
    pub rows: Vec<DeviationRow>,
}

/// The tables of `deviations` for the `axes` of `data` on `grid` (each deviation to its own
/// longest τ).
pub fn deviation_tables(
    data: &GyroSeries,
    axes: &[usize],
    deviations: &[Deviation],
    grid: &TauGrid,
) -> Vec<DeviationTable> {
    let mut out = Vec::new();
    for &dev in deviations {
        for &a in axes.iter().filter(|&&a| a < data.axes.len()) {
            let series = &data.axes[a];
            let factors = grid.factors(series.tau0, dev.max_factor(series.longest()));
            out.push(DeviationTable {
                deviation: dev,
                axis: data.names[a].clone(),
                rows: deviation_table(series, dev, &factors),
            });
        }
    }
    out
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
