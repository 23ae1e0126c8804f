//! Allan deviations of the gyro rate (IEEE Std 952-1997 Annex C; NIST SP 1065 §5.2).
//!
//! The gyro analogy of time-and-frequency work: angle samples are the phase `x`, rate samples
//! the fractional frequency `y` (`x_{k+1} = x_k + τ0 y_k`). Every deviation here is of the
//! rate (rad/s) at averaging time `τ = m τ0`, computed from the angle in O(N) per τ:
//! - overlapping: `σ² = Σ_{k} (x_{k+2m} − 2x_{k+m} + x_k)² / (2 τ² (N − 2m))` (algorithms.md §9);
//! - non-overlapping (the dissertation's cluster form, eq. 3.14): the same on every m-th point;
//! - modified: `Mod σ² = Σ_j (Σ_{i=j}^{j+m−1} (x_{i+2m} − 2x_{i+m} + x_i))² / (2 m² τ² (N − 3m + 1))`,
//!   with the inner sums from cumulative sums of `x`.
//!
//! Telemetry has holes: a [`Series`] is a list of contiguous segments, each analysed on its own;
//! the sums of squares and term counts are combined over segments, so nothing is ever
//! differenced across a gap.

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

    /// A series from contiguous rate samples (rad/s): the angle is their running sum times τ0,
    /// starting at 0 (one more point than rates).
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

/// `x_0 = 0, x_{k+1} = x_k + τ0 y_k`.
pub fn integrate(tau0: f64, rate: &[f64]) -> Vec<f64> {
    let mut x = Vec::with_capacity(rate.len() + 1);
    let mut acc = 0.0;
    x.push(acc);
    for &y in rate {
        acc += tau0 * y;
        x.push(acc);
    }
    x
}

/// Which averaging times to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub enum TauGrid {
    /// m = 1, 2, 4, 8, …
    Octave,
    /// `n` values of m per decade, log-spaced, rounded and deduplicated.
    PerDecade(u32),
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
    /// Non-overlapping Allan deviation, rad/s (`NaN` if fewer than 3 clusters).
    pub adev_clusters: f64,
    /// Modified Allan deviation, rad/s (`NaN` if a segment is shorter than 3m + 1 points in all
    /// segments).
    pub mdev: f64,
}

/// Sums of squared second differences of one segment at factor `m`: overlapping,
/// non-overlapping and modified, with their term counts.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    overlapping: (f64, usize),
    clusters: (f64, usize),
    modified: (f64, usize),
}

fn segment_sums(x: &[f64], cumulative: &[f64], m: usize) -> Sums {
    let n = x.len();
    let mut out = Sums::default();
    if n < 2 * m + 1 {
        return out;
    }
    // Zipped slices instead of indexing: no bounds checks in the O(N) loops.
    let overlapping: f64 = x[2 * m..]
        .iter()
        .zip(&x[m..])
        .zip(x)
        .map(|((a, b), c)| {
            let d = a - 2.0 * b + c;
            d * d
        })
        .sum();
    out.overlapping = (overlapping, n - 2 * m);
    let mut k = 0;
    while k + 2 * m < n {
        let d = x[k + 2 * m] - 2.0 * x[k + m] + x[k];
        out.clusters.0 += d * d;
        out.clusters.1 += 1;
        k += m;
    }
    if n > 3 * m {
        // With S_k = Σ_{i<k} x_i each inner sum of m second differences is
        // S_{j+3m} − 3 S_{j+2m} + 3 S_{j+m} − S_j.
        let s = cumulative;
        let modified: f64 = s[3 * m..=n]
            .iter()
            .zip(&s[2 * m..])
            .zip(&s[m..])
            .zip(s)
            .map(|(((a, b), c), d)| {
                let inner = a - 3.0 * b + 3.0 * c - d;
                inner * inner
            })
            .sum();
        out.modified = (modified, n - 3 * m + 1);
    }
    out
}

/// The deviations of `series` on `grid`. Averaging times with no complete term in any segment
/// are left out.
pub fn allan(series: &Series, grid: &TauGrid) -> Vec<AllanPoint> {
    let longest = series.longest();
    if longest < 3 {
        return Vec::new();
    }
    let tau0 = series.tau0;
    let factors = grid.factors(tau0, (longest - 1) / 2);
    let mut totals = vec![Sums::default(); factors.len()];
    for x in &series.segments {
        let mut cumulative = Vec::with_capacity(x.len() + 1);
        let mut acc = 0.0;
        cumulative.push(0.0);
        for &v in x {
            acc += v;
            cumulative.push(acc);
        }
        for (total, &m) in totals.iter_mut().zip(&factors) {
            let s = segment_sums(x, &cumulative, m);
            total.overlapping.0 += s.overlapping.0;
            total.overlapping.1 += s.overlapping.1;
            total.clusters.0 += s.clusters.0;
            total.clusters.1 += s.clusters.1;
            total.modified.0 += s.modified.0;
            total.modified.1 += s.modified.1;
        }
    }
    factors
        .iter()
        .zip(&totals)
        .filter(|(_, t)| t.overlapping.1 > 0)
        .map(|(&m, t)| {
            let tau = m as f64 * tau0;
            let denom = 2.0 * tau * tau;
            let dev = |(sum, count): (f64, usize), scale: f64| {
                if count > 0 {
                    (sum / (denom * scale * count as f64)).sqrt()
                } else {
                    f64::NAN
                }
            };
            AllanPoint {
                m,
                tau,
                adev: dev(t.overlapping, 1.0),
                terms: t.overlapping.1,
                adev_clusters: dev(t.clusters, 1.0),
                mdev: dev(t.modified, (m * m) as f64),
            }
        })
        .collect()
}

/// The overlapping Allan deviation of the rate at `τ = m τ0` from contiguous angle samples
/// `theta` taken every `tau0` seconds; `None` when `m == 0` or there are fewer than `2m + 1`
/// samples.
pub fn overlapping_adev_from_angle(theta: &[f64], tau0: f64, m: usize) -> Option<f64> {
    if m == 0 || theta.len() < 2 * m + 1 {
        return None;
    }
    let series = Series {
        tau0,
        segments: vec![theta.to_vec()],
    };
    allan(&series, &TauGrid::Explicit(vec![m as f64 * tau0]))
        .first()
        .map(|p| p.adev)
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

/// `χ²` quantile `p` with `nu` degrees of freedom (Wilson–Hilferty; within 1 % of the exact
/// value for ν ≥ 3 at the 1-sigma quantiles used here).
pub fn chi_square_quantile(p: f64, nu: f64) -> f64 {
    let z = standard_normal_quantile(p);
    let a = 2.0 / (9.0 * nu);
    nu * (1.0 - a + z * a.sqrt()).powi(3).max(0.0)
}

/// The standard normal quantile (Acklam's rational approximation, |error| < 1.2e-9).
pub fn standard_normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let p = p.clamp(1e-300, 1.0 - 1e-16);
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// The 1-sigma (68.3 %) confidence interval of a deviation estimated with `edf` degrees of
/// freedom: `σ √(edf / χ²_{0.8415})` to `σ √(edf / χ²_{0.1585})`.
pub fn confidence_interval(adev: f64, edf: f64) -> (f64, f64) {
    let lo = adev * (edf / chi_square_quantile(0.841_344_746, edf)).sqrt();
    let hi = adev * (edf / chi_square_quantile(0.158_655_254, edf)).sqrt();
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numbers(path: &str) -> Vec<f64> {
        let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
        text.lines()
            .filter(|l| !l.trim_start().starts_with('#'))
            .flat_map(str::split_whitespace)
            .map(|w| w.parse().expect("a number"))
            .collect()
    }

    fn reference(set: &str, kind: &str) -> Vec<(usize, f64)> {
        let json = std::fs::read_to_string("../shared/testdata/allan/nbs14_reference.json")
            .expect("../shared/testdata/allan/nbs14_reference.json");
        let v: serde_json::Value = serde_json::from_str(&json).unwrap();
        let d = v["datasets"]
            .as_array()
            .unwrap()
            .iter()
            .find(|d| d["id"] == set)
            .unwrap();
        d["deviations"][kind]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| {
                (
                    e["m"].as_u64().unwrap() as usize,
                    e["value"].as_f64().unwrap(),
                )
            })
            .collect()
    }

    /// NIST SP 1065's NBS14 sets: adev (non-overlapping), oadev and mdev to 1e-6 relative
    /// (the published values have 7 significant digits).
    #[test]
    fn nbs14_reference_values() {
        let d = "../shared/testdata/allan";
        let cases = [
            (
                "nbs14_10",
                Series::from_angle(1.0, numbers(&format!("{d}/nbs14_10_phase.txt"))),
            ),
            (
                "nbs14_1000",
                Series::from_rate(1.0, &numbers(&format!("{d}/nbs14_1000_freq.txt"))),
            ),
        ];
        let mut checked = 0;
        for (set, series) in &cases {
            let mut all: Vec<usize> = reference(set, "oadev").iter().map(|r| r.0).collect();
            all.sort_unstable();
            let points = allan(
                series,
                &TauGrid::Explicit(all.iter().map(|&m| m as f64).collect()),
            );
            for (kind, pick) in [
                (
                    "adev",
                    (|p: &AllanPoint| p.adev_clusters) as fn(&AllanPoint) -> f64,
                ),
                ("oadev", |p| p.adev),
                ("mdev", |p| p.mdev),
            ] {
                for (m, want) in reference(set, kind) {
                    let p = points.iter().find(|p| p.m == m).unwrap();
                    let got = pick(p);
                    assert!(
                        ((got - want) / want).abs() < 1e-6,
                        "{set} {kind} m={m}: {got} vs {want}"
                    );
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 15);
    }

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

    #[test]
    fn quantiles() {
        assert!((standard_normal_quantile(0.975) - 1.959_963_985).abs() < 1e-8);
        // χ²_{0.5}(10) = 9.3418; Wilson–Hilferty gives 9.3423.
        assert!((chi_square_quantile(0.5, 10.0) - 9.3418).abs() < 0.01);
        let (lo, hi) = confidence_interval(1.0, 100.0);
        assert!(
            lo < 1.0 && hi > 1.0 && (hi - lo - 0.142).abs() < 0.01,
            "{lo} {hi}"
        );
    }
}
