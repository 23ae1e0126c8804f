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
//! blocked, compensated accumulation over a fixed partition, so results are independent of
//! the thread count.
//!
//! Segments (telemetry holes) are analysed on their own and their sums combined: nothing is
//! differenced across a gap.

use serde::Serialize;

use super::series::Series;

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
/// Terms per unit of parallel work: a fixed partition (a multiple of [`BLOCK`]), so the sum,
/// and the result, is the same on any number of cores.
const CHUNK: usize = 1 << 18;

/// `Σ f(r)` over the ranges `[k·chunk, (k+1)·chunk) ∩ [0, count)`, evaluated on the machine's
/// cores and added compensated in range order.
fn par_chunks(count: usize, chunk: usize, f: impl Fn(std::ops::Range<usize>) -> f64 + Sync) -> f64 {
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    par_chunks_on(cores, count, chunk, f)
}

/// [`par_chunks`] on `threads` threads.
fn par_chunks_on(
    threads: usize,
    count: usize,
    chunk: usize,
    f: impl Fn(std::ops::Range<usize>) -> f64 + Sync,
) -> f64 {
    let chunk = chunk.max(1);
    let ranges: Vec<std::ops::Range<usize>> = (0..count)
        .step_by(chunk)
        .map(|s| s..(s + chunk).min(count))
        .collect();
    let threads = threads.min(ranges.len());
    let parts: Vec<f64> = if threads <= 1 {
        ranges.iter().map(|r| f(r.clone())).collect()
    } else {
        let next = std::sync::atomic::AtomicUsize::new(0);
        let mut parts = vec![0.0; ranges.len()];
        let done: Vec<Vec<(usize, f64)>> = std::thread::scope(|s| {
            let workers: Vec<_> = (0..threads)
                .map(|_| {
                    s.spawn(|| {
                        let mut mine = Vec::new();
                        loop {
                            let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                            let Some(r) = ranges.get(k) else { break };
                            mine.push((k, f(r.clone())));
                        }
                        mine
                    })
                })
                .collect();
            workers
                .into_iter()
                // A worker can only panic on a bug here; its share is then recomputed below.
                .map(|w| w.join().unwrap_or_default())
                .collect()
        });
        let mut filled = vec![false; ranges.len()];
        for (k, v) in done.into_iter().flatten() {
            parts[k] = v;
            filled[k] = true;
        }
        for (k, r) in ranges.iter().enumerate().filter(|(k, _)| !filled[*k]) {
            parts[k] = f(r.clone());
        }
        parts
    };
    let mut total = Sum::default();
    for p in parts {
        total.add(p);
    }
    total.value()
}

/// `Σ_k ((a_k − b_k) − (b_k − c_k))²` over equal-length slices, in blocks of [`LANES`]
/// independent accumulators over exact-size chunks (no bounds checks), which the compiler
/// vectorises.
fn sum_sq_second(a: &[f64], b: &[f64], c: &[f64]) -> f64 {
    let mut total = Sum::default();
    for ((ba, bb), bc) in a.chunks(BLOCK).zip(b.chunks(BLOCK)).zip(c.chunks(BLOCK)) {
        let mut lanes = [0.0f64; LANES];
        let (ca, cb, cc) = (
            ba.chunks_exact(LANES),
            bb.chunks_exact(LANES),
            bc.chunks_exact(LANES),
        );
        let rest: f64 = ca
            .remainder()
            .iter()
            .zip(cb.remainder())
            .zip(cc.remainder())
            .map(|((x, y), z)| ((x - y) - (y - z)).powi(2))
            .sum();
        for ((xa, xb), xc) in ca.zip(cb).zip(cc) {
            for l in 0..LANES {
                let d = (xa[l] - xb[l]) - (xb[l] - xc[l]);
                lanes[l] += d * d;
            }
        }
        total.add(lanes.iter().sum::<f64>() + rest);
    }
    total.value()
}

/// `Σ_k (Δ³_k)²` from the four equal-length slices `x_{k+3m}, x_{k+2m}, x_{k+m}, x_k`, as
/// [`sum_sq_second`].
fn sum_sq_third(a: &[f64], b: &[f64], c: &[f64], d: &[f64]) -> f64 {
    let third = |w: f64, x: f64, y: f64, z: f64| {
        let (e3, e2, e1) = (w - x, x - y, y - z);
        (e3 - e2) - (e2 - e1)
    };
    let mut total = Sum::default();
    let blocks = a
        .chunks(BLOCK)
        .zip(b.chunks(BLOCK))
        .zip(c.chunks(BLOCK))
        .zip(d.chunks(BLOCK));
    for (((ba, bb), bc), bd) in blocks {
        let mut lanes = [0.0f64; LANES];
        let (ca, cb, cc, cd) = (
            ba.chunks_exact(LANES),
            bb.chunks_exact(LANES),
            bc.chunks_exact(LANES),
            bd.chunks_exact(LANES),
        );
        let rest: f64 = ca
            .remainder()
            .iter()
            .zip(cb.remainder())
            .zip(cc.remainder())
            .zip(cd.remainder())
            .map(|(((w, x), y), z)| third(*w, *x, *y, *z).powi(2))
            .sum();
        for (((xa, xb), xc), xd) in ca.zip(cb).zip(cc).zip(cd) {
            for l in 0..LANES {
                let t = third(xa[l], xb[l], xc[l], xd[l]);
                lanes[l] += t * t;
            }
        }
        total.add(lanes.iter().sum::<f64>() + rest);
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
    let sum = par_chunks(len, CHUNK, |r| {
        let (s, e) = (r.start, r.end);
        sum_sq_second(&x[2 * m + s..2 * m + e], &x[m + s..m + e], &x[s..e])
    });
    (sum, len)
}

/// Overlapping third differences: `(Σ (Δ³_k)², N − 3m)`.
fn overlapping_third(x: &[f64], m: usize) -> (f64, usize) {
    let n = x.len();
    if n < 3 * m + 1 {
        return (0.0, 0);
    }
    let len = n - 3 * m;
    let sum = par_chunks(len, CHUNK, |r| {
        let (s, e) = (r.start, r.end);
        sum_sq_third(
            &x[3 * m + s..3 * m + e],
            &x[2 * m + s..2 * m + e],
            &x[m + s..m + e],
            &x[s..e],
        )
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

/// Modified Allan: `(Σ_j (Σ_{i=j}^{j+m−1} Δ²_i)² / m², N − 3m + 1)`. Each chunk of j starts
/// its inner sum afresh (chunks of at least 8m terms, so that costs ≤ 1/8 more).
fn modified(x: &[f64], m: usize) -> (f64, usize) {
    let n = x.len();
    if n < 3 * m + 1 {
        return (0.0, 0);
    }
    let count = n - 3 * m + 1;
    let mf = m as f64;
    let sum = par_chunks(count, CHUNK.max(8 * m), |r| {
        let d2 = |i: usize| (x[i + 2 * m] - x[i + m]) - (x[i + m] - x[i]);
        let mut inner = Sliding::default();
        for i in r.start..r.start + m {
            inner.add(d2(i));
        }
        let mut total = Sum::default();
        let mut block = 0.0;
        for j in r.clone() {
            if j > r.start {
                inner.add(d2(j - 1 + m));
                inner.add(-d2(j - 1));
            }
            let v = inner.value() / mf;
            block += v * v;
            if (j - r.start) % BLOCK == BLOCK - 1 {
                total.add(block);
                block = 0.0;
            }
        }
        total.add(block);
        total.value()
    });
    (sum, count)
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
    let sum = par_chunks(n - 2, CHUNK, |r| {
        let mut sum = Sum::default();
        for k in r {
            let i = k as isize + 1;
            let (a, b, c) = (at(i + mi), at(i), at(i - mi));
            let d = (a - b) - (b - c);
            sum.add(d * d);
        }
        sum.value()
    });
    (sum, n - 2)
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
    let count = n - w + 1;
    let sum = par_chunks(count, (CHUNK / (16 * m)).max(1), |r| {
        let mut star = vec![0.0; 9 * m];
        let mut total = Sum::default();
        for i in r {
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
            // 6m terms of one subsequence: a plain sum is exact to ~6m ε.
            let mut squares = 0.0;
            for j in 0..6 * m {
                if j > 0 {
                    s1 += star[j + m - 1] - star[j - 1];
                    s2 += star[j + 2 * m - 1] - star[j + m - 1];
                    s3 += star[j + 3 * m - 1] - star[j + 2 * m - 1];
                }
                let v = (s1 - 2.0 * s2 + s3) / mf;
                squares += v * v;
            }
            total.add(squares / (6.0 * mf));
        }
        total.value()
    });
    (sum, count)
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

/// `dev` of `series` at each of `factors` that has a term, in the given order. Each τ's
/// work is spread over the machine's cores in a fixed partition, so this, the one-τ entry
/// points and any number of cores give the same bits at the same speed.
pub fn deviation(series: &Series, dev: Deviation, factors: &[usize]) -> Vec<DevPoint> {
    factors
        .iter()
        .filter_map(|&m| deviation_at(series, dev, m))
        .collect()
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
        let x: Vec<f64> = (0..3_000_000u64)
            .map(|k| ((k * 2_654_435_761) % 1_000_003) as f64 * 1e-6)
            .collect();
        let m = 5;
        let len = x.len() - 2 * m;
        let sum = |threads| {
            par_chunks_on(threads, len, CHUNK, |r| {
                let (s, e) = (r.start, r.end);
                sum_sq_second(&x[2 * m + s..2 * m + e], &x[m + s..m + e], &x[s..e])
            })
        };
        let one: f64 = sum(1);
        for threads in [2, 3, 8] {
            assert_eq!(sum(threads).to_bits(), one.to_bits(), "{threads} threads");
        }
        // And the kernel is the textbook sum (compensated, else its own rounding, ~1e-11
        // here, would dominate) to rounding.
        let mut plain = Sum::default();
        for k in 0..len {
            plain.add((x[k + 2 * m] - 2.0 * x[k + m] + x[k]).powi(2));
        }
        let plain = plain.value();
        assert!((one / plain - 1.0).abs() < 1e-14, "{one} {plain}");
    }
}
