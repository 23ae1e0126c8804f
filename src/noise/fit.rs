//! Noise coefficients from an Allan deviation (algorithms.md §9, dissertation §5.1).
//!
//! Two estimators, both reported:
//! - weighted non-negative least squares of `σ²(τ) = 3Q²/τ² + N²/τ + B² (2 ln 2 / π) + K²τ/3`
//!   over the whole τ grid, each point weighted by the inverse variance of its estimate,
//!   `edf / (2 σ⁴)`, with the EDF of the noise that dominates the fit at that τ (two passes);
//!   1-sigma uncertainties from the normal matrix (the points are correlated, so these are
//!   optimistic by a small factor; the tests use the spread between seeds);
//! - the dissertation's region procedure: each single-noise formula evaluated at every τ where
//!   that noise dominates the fit (more than half of σ²) and averaged, with the spread of the
//!   values as its uncertainty.

use serde::Serialize;

use super::allan::{AllanPoint, NoiseType, edf};

/// `σ²_BI = (2 ln 2 / π) B²`: the flat Allan variance of bias instability B (IEEE 952 C.1).
const BIAS_INSTABILITY_FACTOR: f64 = 2.0 * std::f64::consts::LN_2 / std::f64::consts::PI;

/// One coefficient with its 1-sigma, SI units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Coefficient {
    /// The value (0 when the fit found none).
    pub value: f64,
    /// Its 1-sigma.
    pub sigma: f64,
}

/// Where one noise dominates: the τ range and the number of grid points.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Region {
    /// First τ of the region, s.
    pub tau_min: f64,
    /// Last τ of the region, s.
    pub tau_max: f64,
    /// Grid points in it.
    pub points: usize,
}

/// The coefficients of one axis.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NoiseFit {
    /// Angle white noise Q, rad.
    pub angle_white_noise: Coefficient,
    /// Angle random walk N, rad/s^½.
    pub angle_random_walk: Coefficient,
    /// Bias instability B, rad/s; `None` unless significant: its flat floor must carry more
    /// than half of the fitted σ² at some τ the data pin (EDF ≥ 20) and the value exceed
    /// twice its 1-sigma.
    /// Otherwise the fit is redone without it (so Q, N, K are not traded against a B the data
    /// do not show) and the rejected value kept in `bias_instability_rejected`.
    pub bias_instability: Option<Coefficient>,
    /// The bias instability a free fit found and the significance rule rejected.
    pub bias_instability_rejected: Option<Coefficient>,
    /// Rate random walk K, rad/s^{3/2}.
    pub rate_random_walk: Coefficient,
    /// The region procedure's values (`None` where the noise dominates nowhere).
    pub region_estimates: [Option<Coefficient>; 4],
    /// The regions, in the order Q, N, B, K.
    pub regions: [Option<Region>; 4],
    /// Weighted residual `Σ w (σ² − model)²` per grid point (≈ 1 for a good fit).
    pub reduced_chi_square: f64,
}

/// The EDF from which an Allan variance counts as measured for the bias-instability rule.
const PINNED_EDF: f64 = 20.0;

const TYPES: [NoiseType; 4] = [
    NoiseType::AngleWhiteNoise,
    NoiseType::AngleRandomWalk,
    NoiseType::BiasInstability,
    NoiseType::RateRandomWalk,
];

/// The basis functions of σ²(τ) for the squared coefficients `[Q², N², B², K²]`.
fn basis(tau: f64) -> [f64; 4] {
    [
        3.0 / (tau * tau),
        1.0 / tau,
        BIAS_INSTABILITY_FACTOR,
        tau / 3.0,
    ]
}

/// Weighted least squares over the subset `active` of the four terms; `None` if singular.
fn solve(points: &[(f64, f64, f64)], active: &[usize]) -> Option<(Vec<f64>, Vec<f64>, f64)> {
    let k = active.len();
    let mut a = nalgebra::DMatrix::<f64>::zeros(k, k);
    let mut b = nalgebra::DVector::<f64>::zeros(k);
    for &(tau, s2, w) in points {
        let f = basis(tau);
        for i in 0..k {
            b[i] += w * f[active[i]] * s2;
            for j in 0..k {
                a[(i, j)] += w * f[active[i]] * f[active[j]];
            }
        }
    }
    let inv = a.clone().try_inverse()?;
    let x = &inv * b;
    let cost = points
        .iter()
        .map(|&(tau, s2, w)| {
            let f = basis(tau);
            let model: f64 = (0..k).map(|i| x[i] * f[active[i]]).sum();
            w * (s2 - model).powi(2)
        })
        .sum();
    Some((
        x.iter().copied().collect(),
        inv.diagonal().iter().copied().collect(),
        cost,
    ))
}

/// Non-negative least squares by enumeration of the 15 non-empty term subsets (four unknowns
/// make that exact and cheap): the feasible subset with the least weighted residual.
fn nnls(points: &[(f64, f64, f64)], allowed: u32) -> ([f64; 4], [f64; 4], f64) {
    let mut best: Option<([f64; 4], [f64; 4], f64)> = None;
    for mask in (1u32..16).filter(|m| m & !allowed == 0) {
        let active: Vec<usize> = (0..4).filter(|i| mask & (1 << i) != 0).collect();
        let Some((x, var, cost)) = solve(points, &active) else {
            continue;
        };
        if x.iter().any(|&v| v < 0.0) {
            continue;
        }
        if best.as_ref().is_none_or(|b| cost < b.2) {
            let mut xs = [0.0; 4];
            let mut vs = [0.0; 4];
            for (i, &t) in active.iter().enumerate() {
                xs[t] = x[i];
                vs[t] = var[i];
            }
            best = Some((xs, vs, cost));
        }
    }
    best.unwrap_or(([0.0; 4], [0.0; 4], f64::INFINITY))
}

/// Fits the coefficients to `points`, an overlapping Allan deviation of `n` angle points.
pub fn fit(points: &[AllanPoint], n: usize) -> NoiseFit {
    let usable: Vec<&AllanPoint> = points.iter().filter(|p| p.adev > 0.0).collect();
    let free = two_pass(&usable, n, 0b1111);
    let sigma_b2 = free.1[2].sqrt();
    // Where few terms enter (long τ) an angle random walk's scatter can look flat: the floor
    // must show where the data pin σ² (EDF ≥ 20, σ² known to ±32 %).
    let b_dominates = usable.iter().any(|p| {
        let f = basis(p.tau);
        let pinned = edf(TYPES[dominant(&free.0, p.tau)], n, p.m) >= PINNED_EDF;
        pinned && free.0[2] * f[2] > 0.5 * model(&free.0, p.tau)
    });
    // σ(B) from σ(B²) as in `coefficient` below.
    let b = free.0[2].sqrt();
    let b_sigma = if b > 0.0 { sigma_b2 / (2.0 * b) } else { 0.0 };
    let significant = b > 0.0 && b_dominates && b > 2.0 * b_sigma;
    let (result, rejected) = if significant || b == 0.0 {
        (free, None)
    } else {
        (
            two_pass(&usable, n, 0b1011),
            Some(Coefficient {
                value: b,
                sigma: b_sigma,
            }),
        )
    };
    let (x, var, cost) = result;
    let coefficient = |i: usize| {
        let value = x[i].sqrt();
        // σ(√a) = σ(a) / (2 √a); a term at zero gets the bound √σ(a).
        let sigma = if value > 0.0 {
            var[i].sqrt() / (2.0 * value)
        } else {
            var[i].sqrt().sqrt()
        };
        Coefficient { value, sigma }
    };

    // The region procedure on the dominant regions of the fit.
    let mut regions = [None; 4];
    let mut region_estimates = [None; 4];
    for (t, (region, estimate)) in regions.iter_mut().zip(&mut region_estimates).enumerate() {
        let members: Vec<&&AllanPoint> = usable
            .iter()
            .filter(|p| {
                let f = basis(p.tau);
                x[t] * f[t] > 0.5 * model(&x, p.tau)
            })
            .collect();
        if members.is_empty() {
            continue;
        }
        *region = Some(Region {
            tau_min: members[0].tau,
            tau_max: members[members.len() - 1].tau,
            points: members.len(),
        });
        let values: Vec<f64> = members
            .iter()
            .map(|p| (p.adev * p.adev / basis(p.tau)[t]).sqrt())
            .collect();
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let spread = if values.len() > 1 {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (values.len() - 1) as f64)
                .sqrt()
        } else {
            f64::NAN
        };
        *estimate = Some(Coefficient {
            value: mean,
            sigma: spread,
        });
    }
    NoiseFit {
        angle_white_noise: coefficient(0),
        angle_random_walk: coefficient(1),
        bias_instability: (x[2] > 0.0).then(|| coefficient(2)),
        bias_instability_rejected: rejected,
        rate_random_walk: coefficient(3),
        region_estimates,
        regions,
        reduced_chi_square: cost / usable.len().max(1) as f64,
    }
}

/// The weighted fit over the terms in `allowed` (bit i = term i), in two passes: weights from
/// the white-frequency EDF, then from the dominant term's.
fn two_pass(usable: &[&AllanPoint], n: usize, allowed: u32) -> ([f64; 4], [f64; 4], f64) {
    let mut weights: Vec<f64> = usable
        .iter()
        .map(|p| edf(NoiseType::AngleRandomWalk, n, p.m) / (2.0 * p.adev.powi(4)))
        .collect();
    let mut result = ([0.0; 4], [0.0; 4], 0.0);
    for _ in 0..2 {
        let data: Vec<(f64, f64, f64)> = usable
            .iter()
            .zip(&weights)
            .map(|(p, &w)| (p.tau, p.adev * p.adev, w))
            .collect();
        result = nnls(&data, allowed);
        weights = usable
            .iter()
            .map(|p| {
                let dominant = dominant(&result.0, p.tau);
                let model = model(&result.0, p.tau).max(f64::MIN_POSITIVE);
                edf(TYPES[dominant], n, p.m) / (2.0 * model * model)
            })
            .collect();
    }
    result
}

fn model(x: &[f64; 4], tau: f64) -> f64 {
    let f = basis(tau);
    (0..4).map(|i| x[i] * f[i]).sum()
}

fn dominant(x: &[f64; 4], tau: f64) -> usize {
    let f = basis(tau);
    (0..4)
        .max_by(|&a, &b| (x[a] * f[a]).total_cmp(&(x[b] * f[b])))
        .unwrap_or(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On an exact model curve the fit returns the coefficients that made it.
    #[test]
    fn exact_curve_is_recovered() {
        let (q, n, k) = (2e-7, 3e-7, 8e-9);
        let points: Vec<AllanPoint> = (0..16)
            .map(|i| {
                let m = 1usize << i;
                let tau = 0.1 * m as f64;
                let s2 = 3.0 * q * q / (tau * tau) + n * n / tau + k * k * tau / 3.0;
                AllanPoint {
                    m,
                    tau,
                    adev: s2.sqrt(),
                    terms: 1_000_000,
                    adev_clusters: s2.sqrt(),
                    mdev: f64::NAN,
                }
            })
            .collect();
        let f = fit(&points, 130_000);
        assert!((f.angle_white_noise.value / q - 1.0).abs() < 1e-9);
        assert!((f.angle_random_walk.value / n - 1.0).abs() < 1e-9);
        assert!((f.rate_random_walk.value / k - 1.0).abs() < 1e-9);
        assert_eq!(f.bias_instability, None);
        let r = f.regions[3].unwrap();
        assert!(r.tau_min > 10.0, "{r:?}");
    }
}
