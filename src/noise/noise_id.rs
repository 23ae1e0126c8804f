//! Power-law noise identification per averaging time by the lag-1 autocorrelation (Riley &
//! Greenhall, "Power law noise identification using the lag 1 autocorrelation", EFTF 2004;
//! NIST SP 1065 §5.6).
//!
//! The phase is decimated to every m-th point and a quadratic (frequency offset and drift)
//! removed; then, for d = 0, 1, … differences, `ρ = r1/(1 + r1)` of the lag-1 autocorrelation
//! `r1` is taken until the series is stationary (ρ < 0.25) or d reaches the estimator's
//! difference order. Then `α = 2 − 2(ρ + d)` (`S_y ∝ f^α`), rounded to the integer power law.
//! Fewer than 30 decimated points cannot be identified (the paper's limit).

use serde::Serialize;

/// The fewest decimated points the lag-1 method is trusted on.
pub const MIN_POINTS: usize = 30;

/// The noise identified at one averaging factor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NoiseId {
    /// Integer power-law exponent of the frequency (rate) PSD, `S_y ∝ f^α`: 2 white PM
    /// (angle white noise), 1 flicker PM, 0 white FM (angle random walk), −1 flicker FM (bias
    /// instability), −2 random-walk FM (rate random walk), −3, −4 (Hadamard only).
    pub alpha: i32,
    /// The unrounded estimate.
    pub alpha_estimate: f64,
    /// Differences taken.
    pub d: u32,
    /// `r1/(1 + r1)` of the last series.
    pub rho: f64,
}

/// The rate-gyro name of a power-law exponent.
pub fn noise_name(alpha: i32) -> &'static str {
    match alpha {
        2 => "white PM (angle white noise)",
        1 => "flicker PM",
        0 => "white FM (angle random walk)",
        -1 => "flicker FM (bias instability)",
        -2 => "random-walk FM (rate random walk)",
        -3 => "flicker-walk FM",
        _ => "random-run FM",
    }
}

/// Residual of the least-squares polynomial of degree `deg` (≤ 2, more is clamped) in the index, fitted on a
/// centred, scaled abscissa so the normal equations stay well conditioned.
fn detrend(x: &[f64], deg: usize) -> Vec<f64> {
    let n = x.len();
    let c = (n as f64 - 1.0) / 2.0;
    let s = c.max(1.0);
    let t = |i: usize| (i as f64 - c) / s;
    let k = deg.min(2) + 1;
    let mut a = nalgebra::DMatrix::<f64>::zeros(k, k);
    let mut b = nalgebra::DVector::<f64>::zeros(k);
    for (i, &v) in x.iter().enumerate() {
        let ti = t(i);
        let pows = [1.0, ti, ti * ti];
        for r in 0..k {
            b[r] += pows[r] * v;
            for q in 0..k {
                a[(r, q)] += pows[r] * pows[q];
            }
        }
    }
    let coef = a
        .lu()
        .solve(&b)
        .unwrap_or_else(|| nalgebra::DVector::zeros(k));
    x.iter()
        .enumerate()
        .map(|(i, &v)| {
            let ti = t(i);
            let pows = [1.0, ti, ti * ti];
            v - (0..k).map(|p| coef[p] * pows[p]).sum::<f64>()
        })
        .collect()
}

/// Lag-1 autocorrelation about the mean, `Σ (x_n − μ)(x_{n+1} − μ) / Σ (x_n − μ)²`.
fn lag1(x: &[f64]) -> f64 {
    let mu = x.iter().sum::<f64>() / x.len() as f64;
    let num: f64 = x.windows(2).map(|w| (w[0] - mu) * (w[1] - mu)).sum();
    let den: f64 = x.iter().map(|v| (v - mu).powi(2)).sum();
    if den > 0.0 { num / den } else { 0.0 }
}

/// The noise of phase points `x` at averaging factor `m`, differencing at most `dmax` times
/// (2 for the Allan family, 3 for Hadamard); `None` with fewer than [`MIN_POINTS`] decimated
/// points.
pub fn identify(x: &[f64], m: usize, dmax: u32) -> Option<NoiseId> {
    let m = m.max(1);
    let decimated: Vec<f64> = x.iter().step_by(m).copied().collect();
    if decimated.len() < MIN_POINTS {
        return None;
    }
    let mut series = detrend(&decimated, 2);
    let mut d = 0;
    loop {
        let r1 = lag1(&series);
        let rho = r1 / (1.0 + r1);
        if rho < 0.25 || d >= dmax || series.len() < 3 {
            let estimate = 2.0 - 2.0 * (rho + f64::from(d));
            let alpha = 2 - (2.0 * rho).round_ties_even() as i32 - 2 * d as i32;
            return Some(NoiseId {
                alpha: alpha.clamp(-4, 2),
                alpha_estimate: estimate,
                d,
                rho,
            });
        }
        series = series.windows(2).map(|w| w[1] - w[0]).collect();
        d += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    fn white(n: usize, seed: u64) -> Vec<f64> {
        let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(seed);
        (0..n).map(|_| StandardNormal.sample(&mut rng)).collect()
    }

    fn cumsum(v: &[f64]) -> Vec<f64> {
        v.iter()
            .scan(0.0, |a, &y| {
                *a += y;
                Some(*a)
            })
            .collect()
    }

    #[test]
    fn identifies_the_integer_power_laws() {
        // White PM: the phase itself white; white FM: its sum; random-walk FM: the double sum.
        let w = white(4096, 7);
        let wf = cumsum(&w);
        let rw = cumsum(&wf);
        for (x, want) in [(&w, 2), (&wf, 0), (&rw, -2)] {
            for m in [1, 4, 16] {
                let id = identify(x, m, 2).unwrap();
                assert_eq!(id.alpha, want, "m {m}: {id:?}");
            }
        }
        assert_eq!(identify(&w[..29 * 4], 4, 2), None);
    }

    #[test]
    fn a_drift_is_not_noise() {
        // A large quadratic phase (frequency drift) on white FM is removed before the ACF.
        let w = cumsum(&white(2000, 3));
        let x: Vec<f64> = w
            .iter()
            .enumerate()
            .map(|(i, v)| v + 1e3 * (i as f64).powi(2))
            .collect();
        assert_eq!(identify(&x, 2, 2).unwrap().alpha, 0);
    }
}
