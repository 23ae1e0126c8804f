//! Phase series and averaging-time grids for the Allan deviations, and the combined
//! overlapping / non-overlapping / modified table the noise fit reads.
//!
//! The gyro analogy of time-and-frequency work: angle samples are the phase `x`, rate samples
//! the fractional frequency `y` (`x_{k+1} = x_k + τ0 y_k`). The deviations themselves are in
//! [`super::deviations`] (every one SP 1065 defines, exact, O(N) per τ).
//!
//! Telemetry has holes: a [`Series`] is a list of contiguous segments, each analysed on its own;
//! the sums of squares and term counts are combined over segments, so nothing is ever
//! differenced across a gap.

use super::deviations::{Deviation, deviation, deviation_of_phase};
pub use super::series::{Series, TauGrid, integrate};

/// The deviations at one averaging time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AllanPoint {
    /// Averaging factor m.
    pub m: usize,
    /// Averaging time τ = m τ0, s.
    pub tau: f64,
    /// Overlapping Allan deviation, rad/s.
    pub adev: f64,
    /// Number of second differences in the overlapping sum (over all segments).
    pub terms: usize,
    /// Non-overlapping Allan deviation, rad/s (`NaN` without a term).
    pub adev_clusters: f64,
    /// Modified Allan deviation, rad/s (`NaN` if every segment is shorter than 3m + 1 points).
    pub mdev: f64,
}

/// The overlapping, non-overlapping and modified deviations of `series` on `grid`. Averaging
/// times with no complete overlapping term in any segment are left out.
pub fn allan(series: &Series, grid: &TauGrid) -> Vec<AllanPoint> {
    let longest = series.longest();
    if longest < 3 {
        return Vec::new();
    }
    let factors = grid.factors(series.tau0, (longest - 1) / 2);
    let overlapping = deviation(series, Deviation::Oadev, &factors);
    let clusters = deviation(series, Deviation::Adev, &factors);
    let modified = deviation(series, Deviation::Mdev, &factors);
    let at = |points: &[super::deviations::DevPoint], m: usize| {
        points
            .iter()
            .find(|p| p.m == m)
            .map_or(f64::NAN, |p| p.value)
    };
    overlapping
        .iter()
        .map(|p| AllanPoint {
            m: p.m,
            tau: p.tau,
            adev: p.value,
            terms: p.terms,
            adev_clusters: at(&clusters, p.m),
            mdev: at(&modified, p.m),
        })
        .collect()
}

/// The overlapping Allan deviation of the rate at `τ = m τ0` from contiguous angle samples
/// `theta` taken every `tau0` seconds; `None` when `m == 0` or there are fewer than `2m + 1`
/// samples. Reads `theta` in place: as fast per τ as the whole-grid call.
pub fn overlapping_adev_from_angle(theta: &[f64], tau0: f64, m: usize) -> Option<f64> {
    deviation_of_phase(theta, tau0, Deviation::Oadev, m).map(|p| p.value)
}

/// The power-law noise types of the Allan variance, with their rate-gyro names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum NoiseType {
    /// White phase: angle white noise, σ ∝ τ⁻¹.
    AngleWhiteNoise,
    /// White frequency: angle random walk, σ ∝ τ^-½.
    AngleRandomWalk,
    /// Flicker frequency: bias instability, σ flat.
    BiasInstability,
    /// Random-walk frequency: rate random walk, σ ∝ τ^½.
    RateRandomWalk,
}

/// Equivalent degrees of freedom of the overlapping Allan variance at factor `m` from `n`
/// phase points (NIST SP 1065 Table 5, after Howe, Allan & Barnes 1981).
pub fn edf(noise: NoiseType, n: usize, m: usize) -> f64 {
    let nf = n as f64;
    let mf = m as f64;
    let e = match noise {
        NoiseType::AngleWhiteNoise => (nf + 1.0) * (nf - 2.0 * mf) / (2.0 * (nf - mf)),
        NoiseType::AngleRandomWalk => {
            (3.0 * (nf - 1.0) / (2.0 * mf) - 2.0 * (nf - 2.0) / nf) * 4.0 * mf * mf
                / (4.0 * mf * mf + 5.0)
        }
        NoiseType::BiasInstability => {
            if m == 1 {
                2.0 * (nf - 2.0).powi(2) / (2.3 * nf - 4.9)
            } else {
                5.0 * nf * nf / (4.0 * mf * (nf + 3.0 * mf))
            }
        }
        NoiseType::RateRandomWalk => {
            (nf - 2.0) / mf * ((nf - 1.0).powi(2) - 3.0 * mf * (nf - 1.0) + 4.0 * mf * mf)
                / (nf - 3.0).powi(2)
        }
    };
    e.max(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_are_never_differenced_across_a_gap() {
        // Two segments of a ramp with a jump between them: the ramp has zero second
        // differences, so any term across the jump would show.
        let a: Vec<f64> = (0..100).map(|k| k as f64).collect();
        let b: Vec<f64> = (0..100).map(|k| 1e6 + k as f64).collect();
        let s = Series {
            tau0: 1.0,
            segments: vec![a, b],
        };
        for p in allan(&s, &TauGrid::Octave) {
            assert_eq!(p.adev, 0.0, "m = {}", p.m);
            assert_eq!(p.terms, 2 * (100 - 2 * p.m));
        }
    }
}
