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

/// One axis of gyro data, in contiguous segments of angle samples (rad) every `tau0` seconds.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Sample interval, s.
    pub tau0: f64,
    /// Contiguous runs of angle samples (phase), rad.
    pub segments: Vec<Vec<f64>>,
}

impl Series {
    /// A series from contiguous angle samples.
    pub fn from_angle(tau0: f64, angle: Vec<f64>) -> Series {
        Series {
            tau0,
            segments: vec![angle],
        }
    }

    /// A series from contiguous rate samples (rad/s): the phase of the rate less its mean
    /// (see [`integrate`]), one more point than rates.
    pub fn from_rate(tau0: f64, rate: &[f64]) -> Series {
        Series::from_angle(tau0, integrate(tau0, rate))
    }

    /// Number of angle points in the longest segment.
    pub fn longest(&self) -> usize {
        self.segments.iter().map(Vec::len).max().unwrap_or(0)
    }

    /// Total number of angle points.
    pub fn points(&self) -> usize {
        self.segments.iter().map(Vec::len).sum()
    }
}

/// The phase of rate samples for the deviations: `x_0 = 0, x_{k+1} = x_k + τ0 (y_k − ȳ)`,
/// summed compensated. Every deviation is blind to a linear phase, so removing the mean rate
/// changes none of them, while it keeps `x` small: a gyro bias or Earth rate integrated over
/// 10⁷ samples would otherwise cost the differences six digits.
pub fn integrate(tau0: f64, rate: &[f64]) -> Vec<f64> {
    let mean = mean_compensated(rate);
    let mut x = Vec::with_capacity(rate.len() + 1);
    let (mut s, mut c) = (0.0f64, 0.0f64);
    x.push(0.0);
    for &y in rate {
        let v = tau0 * (y - mean);
        let t = s + v;
        c += if s.abs() >= v.abs() {
            (s - t) + v
        } else {
            (v - t) + s
        };
        s = t;
        x.push(s + c);
    }
    x
}

/// The mean of `v`, summed compensated (0 for no samples).
fn mean_compensated(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let (mut s, mut c) = (0.0f64, 0.0f64);
    for &y in v {
        let t = s + y;
        c += if s.abs() >= y.abs() {
            (s - t) + y
        } else {
            (y - t) + s
        };
        s = t;
    }
    (s + c) / v.len() as f64
}

/// Which averaging times to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub enum TauGrid {
    /// m = 1, 2, 4, 8, …
    Octave,
    /// `n` values of m per decade, log-spaced, rounded and deduplicated.
    PerDecade(u32),
    /// 1, 2, 4, 10, 20, 40, 100, … (Stable32's and allantools' "decade").
    Decade,
    /// Every m = 1, 2, 3, … (O(N²) in all for most deviations).
    All,
    /// Explicit averaging times, s (rounded to whole multiples of τ0).
    Explicit(Vec<f64>),
}

impl TauGrid {
    /// The averaging factors m ≥ 1 with m ≤ `max_m`, ascending.
    pub fn factors(&self, tau0: f64, max_m: usize) -> Vec<usize> {
        let mut m: Vec<usize> = match self {
            TauGrid::Octave => (0..64)
                .map(|k| 1usize << k)
                .take_while(|&m| m <= max_m)
                .collect(),
            TauGrid::PerDecade(n) => {
                let n = f64::from((*n).max(1));
                (0..)
                    .map(|k| 10f64.powf(f64::from(k) / n).round() as usize)
                    .take_while(|&m| m <= max_m)
                    .collect()
            }
            TauGrid::Decade => (0..20)
                .flat_map(|k| [1, 2, 4].map(|f| f * 10usize.pow(k)))
                .take_while(|&m| m <= max_m)
                .collect(),
            TauGrid::All => (1..=max_m).collect(),
            TauGrid::Explicit(taus) => taus
                .iter()
                .filter(|t| t.is_finite() && **t > 0.0)
                .map(|t| (t / tau0).round().max(1.0) as usize)
                .filter(|&m| m <= max_m)
                .collect(),
        };
        m.sort_unstable();
        m.dedup();
        m
    }
}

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

    #[test]
    fn grids() {
        assert_eq!(TauGrid::Octave.factors(0.1, 40), vec![1, 2, 4, 8, 16, 32]);
        assert_eq!(
            TauGrid::PerDecade(3).factors(0.1, 100),
            vec![1, 2, 5, 10, 22, 46, 100]
        );
        assert_eq!(
            TauGrid::Explicit(vec![0.1, 1.0, 1.04]).factors(0.1, 100),
            vec![1, 10]
        );
    }
}
