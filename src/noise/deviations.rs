//! The frequency-stability deviations of a phase series (NIST SP 1065 §5.2; IEEE Std
//! 952-1997 Annex C), exact and in O(N) per averaging time (O(N m) for MTOTDEV).
//!
//! In the gyro analogy the phase `x` is the angle (rad) and the fractional frequency the rate
//! (rad/s); every deviation here is of the rate at `τ = m τ0`, except TDEV and TTOTDEV, which
//! are time deviations in the phase's unit. Definitions (N phase points, `Δ²_k = x_{k+2m} −
//! 2x_{k+m} + x_k`, `Δ³_k = x_{k+3m} − 3x_{k+2m} + 3x_{k+m} − x_k`):
//!
//! | deviation | variance |
//! |---|---|
//! | ADEV | `Σ_{k ≡ 0 mod m} (Δ²_k)² / (2τ² K)`, K such terms (SP 1065 eq. 7) |
//! | OADEV | `Σ_k (Δ²_k)² / (2τ²(N − 2m))` (eq. 11) |
//! | MDEV | `Σ_j (Σ_{i=j}^{j+m−1} Δ²_i)² / (2m²τ²(N − 3m + 1))` (eq. 14) |
//! | TDEV | `τ² MVAR / 3` (eq. 15) |
//! | HDEV | `Σ_{k ≡ 0 mod m} (Δ³_k)² / (6τ² K)` (eq. 18) |
//! | OHDEV | `Σ_k (Δ³_k)² / (6τ²(N − 3m))` (eq. 20) |
//! | TOTDEV | OADEV's sum over `i = 1 … N−2` of the series reflected at both ends, `/(2τ²(N − 2))` (eq. 25) |
//! | MTOTDEV | per 3m-point subsequence: half-average slope removed, reflected to 9m points, the mean of the 6m squared modified differences; averaged, `/(2m²τ²)` (eq. 27) |
//! | TTOTDEV | `τ² MTOTVAR / 3` (eq. 28) |
//!
//! Precision: the differences are taken as nested first differences, `(x_{k+2m} − x_{k+m}) −
//! (x_{k+m} − x_k)`, which are exact for a phase dominated by a ramp (Sterbenz), and MDEV's
//! inner sums slide with compensated (two-sum) updates instead of the usual double cumulative
//! sum, whose cancellation cost 4.5e-5 relative at 10⁷ points. Sums of squares go through
//! blocked, compensated accumulation. Results are independent of the thread count.
//!
//! Segments (telemetry holes) are analysed on their own and their sums combined: nothing is
//! differenced across a gap.

use serde::Serialize;

use super::allan::Series;

/// The deviations `padstream noise` computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Deviation {
    /// Non-overlapping Allan deviation.
    Adev,
    /// Overlapping Allan deviation.
    Oadev,
    /// Modified Allan deviation.
    Mdev,
    /// Time deviation, `τ MDEV / √3` (phase units).
    Tdev,
    /// Non-overlapping Hadamard deviation (insensitive to a linear rate drift).
    Hdev,
    /// Overlapping Hadamard deviation.
    Ohdev,
    /// Total deviation.
    Totdev,
    /// Modified total deviation.
    Mtotdev,
    /// Time total deviation, `τ MTOTDEV / √3` (phase units).
    Ttotdev,
}

impl Deviation {
    /// Every deviation, in the order of the output.
    pub const ALL: [Deviation; 9] = [
        Deviation::Adev,
        Deviation::Oadev,
        Deviation::Mdev,
        Deviation::Tdev,
        Deviation::Hdev,
        Deviation::Ohdev,
        Deviation::Totdev,
        Deviation::Mtotdev,
        Deviation::Ttotdev,
    ];

    /// The lower-case name used on the command line and in file names.
    pub fn name(self) -> &'static str {
        match self {
            Deviation::Adev => "adev",
            Deviation::Oadev => "oadev",
            Deviation::Mdev => "mdev",
            Deviation::Tdev => "tdev",
            Deviation::Hdev => "hdev",
            Deviation::Ohdev => "ohdev",
            Deviation::Totdev => "totdev",
            Deviation::Mtotdev => "mtotdev",
            Deviation::Ttotdev => "ttotdev",
        }
    }

    /// The deviation named `s` (case-insensitive).
    pub fn parse(s: &str) -> Option<Deviation> {
        Deviation::ALL
            .into_iter()
            .find(|d| d.name().eq_ignore_ascii_case(s.trim()))
    }

    /// The order of the phase difference: 2 (Allan family, total) or 3 (Hadamard).
    pub fn difference_order(self) -> u32 {
        match self {
            Deviation::Hdev | Deviation::Ohdev => 3,
            _ => 2,
        }
    }

    /// Whether the value is a time deviation (in the phase's unit) rather than of the rate.
    pub fn is_time_deviation(self) -> bool {
        matches!(self, Deviation::Tdev | Deviation::Ttotdev)
    }

    /// The largest averaging factor with a term in `n` phase points (TOTDEV to half the
    /// record, as Stable32).
    pub fn max_factor(self, n: usize) -> usize {
        match self {
            Deviation::Adev | Deviation::Oadev | Deviation::Totdev => n.saturating_sub(1) / 2,
            Deviation::Mdev | Deviation::Tdev | Deviation::Mtotdev | Deviation::Ttotdev => {
                n.saturating_sub(1) / 3
            }
            Deviation::Hdev | Deviation::Ohdev => n.saturating_sub(1) / 3,
        }
    }
}

/// One deviation at one averaging time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DevPoint {
    /// Averaging factor m.
    pub m: usize,
    /// Averaging time τ = m τ0, s.
    pub tau: f64,
    /// The deviation: of the rate (rad/s for gyro data), or of time for TDEV/TTOTDEV.
    pub value: f64,
    /// Terms averaged (over all segments).
    pub terms: usize,
}

/// A compensated (Neumaier) sum: error independent of the number of terms.
#[derive(Debug, Clone, Copy, Default)]
struct Sum {
    s: f64,
    c: f64,
}

impl Sum {
    fn add(&mut self, v: f64) {
        let t = self.s + v;
        if self.s.abs() >= v.abs() {
            self.c += (self.s - t) + v;
        } else {
            self.c += (v - t) + self.s;
        }
        self.s = t;
    }

    fn value(self) -> f64 {
        self.s + self.c
    }
}

/// Elements per block of the vectorised sums: the lanes' rounding stays within a block and
/// the blocks are added compensated.
const BLOCK: usize = 4096;
const LANES: usize = 8;

/// `Σ_k f(k)²` over `k < len` with `f` the nested difference built by `term`, in blocks of
/// [`LANES`] independent accumulators that the compiler vectorises.
#[inline(always)]
fn blocked_sum_sq(len: usize, term: impl Fn(usize) -> f64) -> f64 {
    let mut total = Sum::default();
    let mut start = 0;
    while start < len {
        let end = (start + BLOCK).min(len);
        let mut lanes = [0.0f64; LANES];
        let mut k = start;
        while k + LANES <= end {
            for (l, lane) in lanes.iter_mut().enumerate() {
                let d = term(k + l);
                *lane += d * d;
            }
            k += LANES;
        }
        let mut rest = 0.0;
        while k < end {
            let d = term(k);
            rest += d * d;
            k += 1;
        }
        total.add(lanes.iter().sum::<f64>() + rest);
        start = end;
    }
    total.value()
}

/// Overlapping second differences: `(Σ (Δ²_k)², N − 2m)`.
fn overlapping_second(x: &[f64], m: usize) -> (f64, usize) {
    let n = x.len();
    if n < 2 * m + 1 {
        return (0.0, 0);
    }
    let len = n - 2 * m;
    let (a, b, c) = (&x[2 * m..2 * m + len], &x[m..m + len], &x[..len]);
    let sum = blocked_sum_sq(len, |k| (a[k] - b[k]) - (b[k] - c[k]));
    (sum, len)
}

/// Overlapping third differences: `(Σ (Δ³_k)², N − 3m)`.
fn overlapping_third(x: &[f64], m: usize) -> (f64, usize) {
    let n = x.len();
    if n < 3 * m + 1 {
        return (0.0, 0);
    }
    let len = n - 3 * m;
    let (a, b, c, d) = (
        &x[3 * m..3 * m + len],
        &x[2 * m..2 * m + len],
        &x[m..m + len],
        &x[..len],
    );
    let sum = blocked_sum_sq(len, |k| {
        let (e3, e2, e1) = (a[k] - b[k], b[k] - c[k], c[k] - d[k]);
        (e3 - e2) - (e2 - e1)
    });
    (sum, len)
}

/// Every m-th difference of order 2 or 3: `(Σ, K)`.
fn strided(x: &[f64], m: usize, order: u32) -> (f64, usize) {
    let span = order as usize * m;
    let mut sum = Sum::default();
    let mut count = 0;
    let mut k = 0;
    while k + span < x.len() {
        let d = if order == 2 {
            (x[k + 2 * m] - x[k + m]) - (x[k + m] - x[k])
        } else {
            let (e3, e2, e1) = (
                x[k + 3 * m] - x[k + 2 * m],
                x[k + 2 * m] - x[k + m],
                x[k + m] - x[k],
            );
            (e3 - e2) - (e2 - e1)
        };
        sum.add(d * d);
        count += 1;
        k += m;
    }
    (sum.value(), count)
}

/// Two-sum accumulator for MDEV's sliding inner sum: exact updates, so the window's value
/// never drifts with the number of slides.
#[derive(Debug, Clone, Copy, Default)]
struct Sliding {
    s: f64,
    c: f64,
}

impl Sliding {
    #[inline(always)]
    fn add(&mut self, v: f64) {
        let t = self.s + v;
        let bv = t - self.s;
        self.c += (self.s - (t - bv)) + (v - bv);
        self.s = t;
    }

    #[inline(always)]
    fn value(&self) -> f64 {
        self.s + self.c
    }
}

/// Modified Allan: `(Σ_j (Σ_{i=j}^{j+m−1} Δ²_i)² / m², N − 3m + 1)`.
fn modified(x: &[f64], m: usize) -> (f64, usize) {
    let n = x.len();
    if n < 3 * m + 1 {
        return (0.0, 0);
    }
    let d2 = |i: usize| (x[i + 2 * m] - x[i + m]) - (x[i + m] - x[i]);
    let mut inner = Sliding::default();
    for i in 0..m {
        inner.add(d2(i));
    }
    let mf = m as f64;
    let mut total = Sum::default();
    let mut block = 0.0;
    let v = inner.value() / mf;
    block += v * v;
    let count = n - 3 * m + 1;
    for j in 0..count - 1 {
        inner.add(d2(j + m));
        inner.add(-d2(j));
        let v = inner.value() / mf;
        block += v * v;
        if j % BLOCK == BLOCK - 1 {
            total.add(block);
            block = 0.0;
        }
    }
    total.add(block);
    (total.value(), count)
}

/// Total: OADEV's sum over `i = 1 … N − 2` on the series reflected at both ends,
/// `x*_{−j} = 2x_0 − x_j`, `x*_{N−1+j} = 2x_{N−1} − x_{N−1−j}`; count N − 2.
fn total(x: &[f64], m: usize) -> (f64, usize) {
    let n = x.len();
    if n < 3 || 2 * m > n - 1 {
        return (0.0, 0);
    }
    let last = n as isize - 1;
    let at = |k: isize| -> f64 {
        if k < 0 {
            2.0 * x[0] - x[(-k) as usize]
        } else if k > last {
            2.0 * x[n - 1] - x[(2 * last - k) as usize]
        } else {
            x[k as usize]
        }
    };
    let mi = m as isize;
    let mut sum = Sum::default();
    for i in 1..last {
        let (a, b, c) = (at(i + mi), at(i), at(i - mi));
        let d = (a - b) - (b - c);
        sum.add(d * d);
    }
    (sum.value(), n - 2)
}

/// Modified total: `(Σ_i (1/6m) Σ_{j<6m} ((S1 − 2S2 + S3)/m)², N − 3m + 1)` over the 3m-point
/// subsequences, each with its half-average slope removed and reflected (uninverted) to 9m
/// points; S1..S3 the m-sums of three adjacent windows.
fn modified_total(x: &[f64], m: usize) -> (f64, usize) {
    let n = x.len();
    if m == 0 || n < 3 * m {
        return (0.0, 0);
    }
    let w = 3 * m;
    let half1 = w / 2;
    let half2 = w.div_ceil(2);
    // Distance between the two halves' centroids, in samples.
    let centroid_gap = if w % 2 == 1 {
        (w as f64 + 1.0) / 2.0
    } else {
        w as f64 / 2.0
    };
    let mf = m as f64;
    let mut star = vec![0.0; 9 * m];
    let mut total = Sum::default();
    let count = n - w + 1;
    for i in 0..count {
        let xs = &x[i..i + w];
        let mean1 = xs[..half1].iter().sum::<f64>() / half1 as f64;
        let mean2 = xs[half2..].iter().sum::<f64>() / (w - half2) as f64;
        let slope = (mean2 - mean1) / centroid_gap;
        for (k, &v) in xs.iter().enumerate() {
            let d = v - slope * k as f64;
            star[w + k] = d;
            star[w - 1 - k] = d;
            star[3 * w - 1 - k] = d;
        }
        let window = |s: usize| star[s..s + m].iter().sum::<f64>();
        let (mut s1, mut s2, mut s3) = (window(0), window(m), window(2 * m));
        let mut squares = Sum::default();
        for j in 0..6 * m {
            if j > 0 {
                s1 += star[j + m - 1] - star[j - 1];
                s2 += star[j + 2 * m - 1] - star[j + m - 1];
                s3 += star[j + 3 * m - 1] - star[j + 2 * m - 1];
            }
            let v = (s1 - 2.0 * s2 + s3) / mf;
            squares.add(v * v);
        }
        total.add(squares.value() / (6.0 * mf));
    }
    (total.value(), count)
}

/// One segment's sum and term count for `dev` at factor `m`; variance = sum /
/// (scale τ² count) with scale 2 (Allan, total) or 6 (Hadamard).
fn segment_sum(x: &[f64], dev: Deviation, m: usize) -> (f64, usize) {
    match dev {
        Deviation::Adev => strided(x, m, 2),
        Deviation::Oadev => overlapping_second(x, m),
        Deviation::Mdev | Deviation::Tdev => modified(x, m),
        Deviation::Hdev => strided(x, m, 3),
        Deviation::Ohdev => overlapping_third(x, m),
        Deviation::Totdev => total(x, m),
        Deviation::Mtotdev | Deviation::Ttotdev => modified_total(x, m),
    }
}

/// `dev` of `series` at one factor, combining the segments; `None` without a term.
pub fn deviation_at(series: &Series, dev: Deviation, m: usize) -> Option<DevPoint> {
    if m == 0 {
        return None;
    }
    let mut sum = Sum::default();
    let mut terms = 0;
    for x in &series.segments {
        let (s, k) = segment_sum(x, dev, m);
        sum.add(s);
        terms += k;
    }
    finish(dev, m, series.tau0, sum.value(), terms)
}

/// `dev` of one contiguous run of phase points `x` taken every `tau0` seconds, at factor `m`
/// (no copy of `x`); `None` without a term.
pub fn deviation_of_phase(x: &[f64], tau0: f64, dev: Deviation, m: usize) -> Option<DevPoint> {
    if m == 0 {
        return None;
    }
    let (sum, terms) = segment_sum(x, dev, m);
    finish(dev, m, tau0, sum, terms)
}

fn finish(dev: Deviation, m: usize, tau0: f64, sum: f64, terms: usize) -> Option<DevPoint> {
    if terms == 0 {
        return None;
    }
    let tau = m as f64 * tau0;
    let scale = if dev.difference_order() == 3 {
        6.0
    } else {
        2.0
    };
    let variance = sum / (scale * tau * tau * terms as f64);
    let mut value = variance.sqrt();
    if dev.is_time_deviation() {
        value *= tau / 3f64.sqrt();
    }
    Some(DevPoint {
        m,
        tau,
        value,
        terms,
    })
}

/// `dev` of `series` at each of `factors` that has a term, in the given order; the factors
/// are spread over the machine's cores (each factor's result is the same on any number).
pub fn deviation(series: &Series, dev: Deviation, factors: &[usize]) -> Vec<DevPoint> {
    let work: usize = series.points() * factors.len();
    let threads = if work < 4_000_000 {
        1
    } else {
        std::thread::available_parallelism()
            .map_or(1, usize::from)
            .min(factors.len())
    };
    let mut out: Vec<Option<DevPoint>> = vec![None; factors.len()];
    if threads <= 1 {
        for (slot, &m) in out.iter_mut().zip(factors) {
            *slot = deviation_at(series, dev, m);
        }
    } else {
        // Last (largest) factors first: with MTOTDEV they cost the most.
        let next = std::sync::atomic::AtomicUsize::new(0);
        let results = std::sync::Mutex::new(&mut out);
        std::thread::scope(|s| {
            for _ in 0..threads {
                s.spawn(|| {
                    loop {
                        let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(i) = factors.len().checked_sub(k + 1) else {
                            break;
                        };
                        let m = factors[i];
                        let p = deviation_at(series, dev, m);
                        if let Ok(mut r) = results.lock() {
                            r[i] = p;
                        }
                    }
                });
            }
        });
    }
    out.into_iter().flatten().collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for d in Deviation::ALL {
            assert_eq!(Deviation::parse(d.name()), Some(d));
        }
        assert_eq!(Deviation::parse(" OADEV"), Some(Deviation::Oadev));
        assert_eq!(Deviation::parse("allan"), None);
    }

    #[test]
    fn a_ramp_has_no_deviation_and_a_parabola_only_allan() {
        // Linear phase (a rate offset) is removed by every second difference; a quadratic
        // phase (a rate drift) leaves the Allan family and is removed by Hadamard's third.
        let ramp: Vec<f64> = (0..200).map(|k| 3.0 + 0.25 * k as f64).collect();
        let para: Vec<f64> = (0..200).map(|k| 1e-3 * (k as f64).powi(2)).collect();
        for dev in Deviation::ALL {
            for m in [1, 3, 16] {
                let r = deviation_at(&Series::from_angle(1.0, ramp.clone()), dev, m).unwrap();
                assert!(r.value.abs() < 1e-12, "{dev:?} m {m} ramp {}", r.value);
                let p = deviation_at(&Series::from_angle(1.0, para.clone()), dev, m).unwrap();
                if dev.difference_order() == 3 {
                    assert!(p.value.abs() < 1e-12, "{dev:?} m {m} parabola {}", p.value);
                } else if dev != Deviation::Mtotdev && dev != Deviation::Ttotdev {
                    // ADEV of a drift D τ0⁻²·2e-3 is D τ / √2 with D = 2e-3.
                    assert!(p.value > 0.0, "{dev:?} m {m}");
                }
            }
        }
        let p = deviation_at(&Series::from_angle(1.0, para), Deviation::Oadev, 4).unwrap();
        assert!(
            (p.value - 2e-3 * 4.0 / 2f64.sqrt()).abs() < 1e-12,
            "{}",
            p.value
        );
    }

    #[test]
    fn threads_do_not_change_a_bit() {
        let x: Vec<f64> = (0..300_000u64)
            .map(|k| ((k * 2_654_435_761) % 1_000_003) as f64 * 1e-6)
            .collect();
        let s = Series::from_angle(0.1, x);
        let factors: Vec<usize> = (0..15).map(|k| 1 << k).collect();
        let many = deviation(&s, Deviation::Oadev, &factors);
        for p in &many {
            let one = deviation_at(&s, Deviation::Oadev, p.m).unwrap();
            assert_eq!(one.value.to_bits(), p.value.to_bits(), "m {}", p.m);
        }
        assert_eq!(many.len(), factors.len());
    }
}
