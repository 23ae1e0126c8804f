//! One-sided power spectral density of the gyro rate by Welch's method, and the noise levels
//! fitted to it (dissertation §5.3, eqs. 5.1–5.9).
//!
//! Window: Hann; segments of `segment` samples (a power of two, default 2^14, or the data
//! length if shorter) overlapping by half; each segment's mean removed. The estimate is
//! `S(f) = 2 |X(f)|² / (f_s Σ w²)` on `0 < f < f_s/2`, in (rad/s)²/Hz: one-sided, so that
//! `∫ S df` is the variance. For the three noises, derived for the sampled rate
//! `ω_k = Δθ_k / τ0`:
//! - angle random walk N: white, `S = 2 N²` (IEEE 952's two-sided `N²`, doubled);
//! - rate random walk K: `S = 2 (K / 2π)² / f²`;
//! - angle white noise Q on the angle readouts: `S = (8 Q² / τ0) sin²(π f τ0)`
//!   (→ `2 Q² τ0 (2π f)²` at low f, the form of algorithms.md §9).
//!
//! The fit is non-negative weighted least squares of those three terms with weights
//! `1/S²` (a Welch estimate has a relative variance of ~1/segments at every bin).

use rustfft::FftPlanner;
use rustfft::num_complex::Complex;
use serde::Serialize;

use super::fit::Coefficient;

/// A PSD on its frequency bins.
#[derive(Debug, Clone, PartialEq)]
pub struct Psd {
    /// Bin frequencies, Hz (0 < f < f_s/2).
    pub frequency: Vec<f64>,
    /// One-sided density, (rad/s)²/Hz.
    pub density: Vec<f64>,
    /// Segments averaged.
    pub segments: usize,
}

/// Welch's estimate of the one-sided PSD of contiguous rate segments (rad/s) sampled every
/// `tau0` seconds; segments shorter than `segment` samples are skipped unless all are, in
/// which case the longest one sets the length.
pub fn welch(rate_segments: &[Vec<f64>], tau0: f64, segment: usize) -> Psd {
    let longest = rate_segments.iter().map(Vec::len).max().unwrap_or(0);
    let mut len = segment.max(8);
    while len > longest && len > 8 {
        len /= 2;
    }
    let fs = 1.0 / tau0;
    let window: Vec<f64> = (0..len)
        .map(|i| {
            let s = (std::f64::consts::PI * i as f64 / len as f64).sin();
            s * s
        })
        .collect();
    let norm: f64 = window.iter().map(|w| w * w).sum();
    let fft = FftPlanner::<f64>::new().plan_fft_forward(len);
    let bins = len / 2;
    let mut acc = vec![0.0; bins];
    let mut count = 0;
    let mut buffer = vec![Complex::new(0.0, 0.0); len];
    for seg in rate_segments.iter().filter(|s| s.len() >= len) {
        let mut start = 0;
        while start + len <= seg.len() {
            let chunk = &seg[start..start + len];
            let mean = chunk.iter().sum::<f64>() / len as f64;
            for ((b, &v), &w) in buffer.iter_mut().zip(chunk).zip(&window) {
                *b = Complex::new((v - mean) * w, 0.0);
            }
            fft.process(&mut buffer);
            for (a, b) in acc.iter_mut().zip(&buffer[..bins]) {
                *a += b.norm_sqr();
            }
            count += 1;
            start += len / 2;
        }
    }
    let scale = if count > 0 {
        2.0 / (fs * norm * count as f64)
    } else {
        0.0
    };
    Psd {
        frequency: (1..bins).map(|k| k as f64 * fs / len as f64).collect(),
        density: acc[1..].iter().map(|a| a * scale).collect(),
        segments: count,
    }
}

/// The noise levels fitted to a PSD.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PsdFit {
    /// Angle white noise Q, rad.
    pub angle_white_noise: Coefficient,
    /// Angle random walk N, rad/s^½.
    pub angle_random_walk: Coefficient,
    /// Rate random walk K, rad/s^{3/2}.
    pub rate_random_walk: Coefficient,
}

fn terms(f: f64, tau0: f64) -> [f64; 3] {
    let s = (std::f64::consts::PI * f * tau0).sin();
    [
        8.0 / tau0 * s * s,
        2.0,
        2.0 / (2.0 * std::f64::consts::PI).powi(2) / (f * f),
    ]
}

/// Weighted least squares of the `active` terms; `(x, var(x), cost)` or `None` if singular.
fn solve(
    psd: &Psd,
    tau0: f64,
    active: &[usize],
    weights: &[f64],
) -> Option<([f64; 3], [f64; 3], f64)> {
    let k = active.len();
    let mut a = nalgebra::DMatrix::<f64>::zeros(k, k);
    let mut b = nalgebra::DVector::<f64>::zeros(k);
    for ((&f, &s), &w) in psd.frequency.iter().zip(&psd.density).zip(weights) {
        let t = terms(f, tau0);
        for i in 0..k {
            b[i] += w * t[active[i]] * s;
            for j in 0..k {
                a[(i, j)] += w * t[active[i]] * t[active[j]];
            }
        }
    }
    let inv = a.try_inverse()?;
    let x = &inv * b;
    let mut xs = [0.0; 3];
    let mut vs = [0.0; 3];
    for (i, &t) in active.iter().enumerate() {
        xs[t] = x[i];
        vs[t] = inv[(i, i)];
    }
    let cost = psd
        .frequency
        .iter()
        .zip(&psd.density)
        .zip(weights)
        .map(|((&f, &s), &w)| w * (s - model_sum(&xs, f, tau0)).powi(2))
        .sum();
    Some((xs, vs, cost))
}

fn model_sum(x: &[f64; 3], f: f64, tau0: f64) -> f64 {
    let t = terms(f, tau0);
    (0..3).map(|i| x[i] * t[i]).sum()
}

/// Fits `[Q², N², K²]` to `psd` (see the module documentation): the feasible term subset with
/// the least weighted residual, the weights re-derived from the model until the subset
/// settles (at most 4 passes), the variances from the final model's weights.
pub fn fit_psd(psd: &Psd, tau0: f64) -> PsdFit {
    let mut weights: Vec<f64> = psd
        .density
        .iter()
        .map(|s| 1.0 / (s * s).max(1e-300))
        .collect();
    let mut chosen: Option<(Vec<usize>, [f64; 3])> = None;
    for _ in 0..4 {
        let mut best: Option<(Vec<usize>, [f64; 3], f64)> = None;
        for mask in 1u32..8 {
            let active: Vec<usize> = (0..3).filter(|i| mask & (1 << i) != 0).collect();
            let Some((x, _, cost)) = solve(psd, tau0, &active, &weights) else {
                continue;
            };
            if x.iter().all(|&v| v >= 0.0) && best.as_ref().is_none_or(|b| cost < b.2) {
                best = Some((active, x, cost));
            }
        }
        let Some((active, x, _)) = best else { break };
        weights = psd
            .frequency
            .iter()
            .map(|&f| 1.0 / model_sum(&x, f, tau0).powi(2).max(1e-300))
            .collect();
        let settled = chosen.as_ref().is_some_and(|(a, _)| *a == active);
        chosen = Some((active, x));
        if settled {
            break;
        }
    }
    let (x, var) = match &chosen {
        Some((active, x)) => (
            *x,
            solve(psd, tau0, active, &weights).map_or([0.0; 3], |r| r.1),
        ),
        None => ([0.0; 3], [0.0; 3]),
    };
    // A Welch bin has relative variance ≈ 1/(0.95 K) for K Hann segments at 50 % overlap.
    let rel = 1.0 / (psd.segments.max(1) as f64 * 0.95);
    let c = |i: usize| {
        let value = x[i].sqrt();
        let sd = (var[i] * rel).sqrt();
        Coefficient {
            value,
            sigma: if value > 0.0 {
                sd / (2.0 * value)
            } else {
                sd.sqrt()
            },
        }
    };
    PsdFit {
        angle_white_noise: c(0),
        angle_random_walk: c(1),
        rate_random_walk: c(2),
    }
}

/// The fitted model at `f`, for plots.
pub fn psd_model(fit: &PsdFit, f: f64, tau0: f64) -> [f64; 3] {
    let t = terms(f, tau0);
    [
        fit.angle_white_noise.value.powi(2) * t[0],
        fit.angle_random_walk.value.powi(2) * t[1],
        fit.rate_random_walk.value.powi(2) * t[2],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    /// White rate noise of intensity N has the one-sided level 2N²: Parseval in one line.
    #[test]
    fn white_noise_level_is_twice_n_squared() {
        let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(5);
        let (tau0, n): (f64, f64) = (0.1, 2e-7);
        let rate: Vec<f64> = (0..1 << 18)
            .map(|_| {
                let z: f64 = StandardNormal.sample(&mut rng);
                z * n / tau0.sqrt()
            })
            .collect();
        let psd = welch(&[rate], tau0, 1 << 12);
        let mean = psd.density.iter().sum::<f64>() / psd.density.len() as f64;
        // 127 segments × 2047 bins: the mean is within ~0.1 % of its expectation.
        assert!(
            (mean / (2.0 * n * n) - 1.0).abs() < 0.01,
            "{}",
            mean / (2.0 * n * n)
        );
        let f = fit_psd(&psd, tau0);
        assert!((f.angle_random_walk.value / n - 1.0).abs() < 0.01);
    }
}
