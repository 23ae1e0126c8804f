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
    /// Averaging times of the grid left out because they would cost more than
    /// [`MTOTDEV_BUDGET`] (MTOTDEV and TTOTDEV on a generated grid only), s.
    pub skipped_tau: Vec<f64>,
}

/// The most inner steps (N − 3m + 1)·6m one MTOTDEV τ may take, ≈ 5 s on two cores: MTOTDEV
/// is O(N m), so on long records its longest τ would take hours (SP 1065's definition; the
/// other deviations are O(N)).
pub const MTOTDEV_BUDGET: f64 = 5e9;

/// The tables of `deviations` for the `axes` of `data` on `grid` (each deviation to its own
/// longest τ).
pub fn deviation_tables(
    data: &GyroSeries,
    axes: &[usize],
    deviations: &[Deviation],
    grid: &TauGrid,
) -> Vec<DeviationTable> {
    tables_within(data, axes, deviations, grid, MTOTDEV_BUDGET)
}

fn tables_within(
    data: &GyroSeries,
    axes: &[usize],
    deviations: &[Deviation],
    grid: &TauGrid,
    budget: f64,
) -> Vec<DeviationTable> {
    let mut out = Vec::new();
    for &dev in deviations {
        for &a in axes.iter().filter(|&&a| a < data.axes.len()) {
            let series = &data.axes[a];
            let all = grid.factors(series.tau0, dev.max_factor(series.longest()));
            // An explicit list is the user's choice, whatever it costs.
            let costly = |m: usize| {
                !matches!(grid, TauGrid::Explicit(_))
                    && matches!(dev, Deviation::Mtotdev | Deviation::Ttotdev)
                    && series
                        .segments
                        .iter()
                        .map(|s| (s.len().saturating_sub(3 * m) as f64 + 1.0) * 6.0 * m as f64)
                        .sum::<f64>()
                        > budget
            };
            let (skipped, factors): (Vec<usize>, Vec<usize>) =
                all.into_iter().partition(|&m| costly(m));
            // TDEV and TTOTDEV are MDEV and MTOTDEV scaled by τ/√3, same EDF: computed once.
            let sibling = match dev {
                Deviation::Tdev => Some(Deviation::Mdev),
                Deviation::Ttotdev => Some(Deviation::Mtotdev),
                _ => None,
            };
            let computed = sibling.and_then(|s| {
                out.iter()
                    .find(|t: &&DeviationTable| t.deviation == s && t.axis == data.names[a])
            });
            let rows = match computed {
                Some(t) => t
                    .rows
                    .iter()
                    .map(|r| {
                        let k = r.tau / 3f64.sqrt();
                        DeviationRow {
                            value: r.value * k,
                            ci_low: r.ci_low * k,
                            ci_high: r.ci_high * k,
                            ..*r
                        }
                    })
                    .collect(),
                None => deviation_table(series, dev, &factors),
            };
            out.push(DeviationTable {
                deviation: dev,
                axis: data.names[a].clone(),
                rows,
                skipped_tau: skipped.iter().map(|&m| m as f64 * series.tau0).collect(),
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::noise::input::{DataKind, build};

    fn data(n: usize) -> GyroSeries {
        let rate: Vec<f64> = (0..n)
            .map(|k| ((k * 7919) % 1013) as f64 / 1013.0 - 0.5)
            .collect();
        build(
            1.0,
            vec!["w".into()],
            vec![vec![rate]],
            DataKind::Rate,
            "test".into(),
        )
    }

    #[test]
    fn costly_mtotdev_taus_are_left_out_and_named_unless_listed() {
        let d = data(3000);
        let devs = [Deviation::Mtotdev, Deviation::Ttotdev, Deviation::Oadev];
        // (3001 − 3m + 1)·6m exceeds 1e6 from m = 64 on.
        let t = tables_within(&d, &[0], &devs, &TauGrid::Octave, 1e6);
        let mt = &t[0];
        assert_eq!(mt.deviation, Deviation::Mtotdev);
        assert_eq!(mt.rows.last().map(|r| r.m), Some(32));
        assert_eq!(mt.skipped_tau, vec![64.0, 128.0, 256.0, 512.0]);
        assert_eq!(t[1].skipped_tau, mt.skipped_tau);
        assert!(t[2].skipped_tau.is_empty(), "OADEV is O(N): never skipped");
        // TTOTDEV is MTOTDEV × τ/√3 with the same EDF.
        for (a, b) in mt.rows.iter().zip(&t[1].rows) {
            assert_eq!(b.value, a.value * (a.tau / 3f64.sqrt()));
            assert_eq!(a.edf, b.edf);
        }
        let listed = tables_within(&d, &[0], &devs[..1], &TauGrid::Explicit(vec![256.0]), 1e6);
        assert_eq!(
            listed[0].rows.len(),
            1,
            "an explicit τ is computed whatever it costs"
        );
    }
}
