//! Equivalent degrees of freedom and confidence intervals of the deviations.
//!
//! - Allan and Hadamard families (ADEV, OADEV, MDEV, TDEV, HDEV, OHDEV): the algorithm of
//!   Greenhall & Riley, "Uncertainty of stability variances based on finite differences"
//!   (35th PTTI, 2003), which NIST SP 1065 §5.3 and Stable32 use: the EDF of a variance that
//!   applies a `d`-th difference of span `m` (filter factor `F`, stride factor `S`) to `N` phase
//!   points of power-law noise `S_y(f) ∝ f^α`, exact sums for small spans and the paper's
//!   asymptotic Tables 1–3 beyond them;
//! - total deviations: SP 1065 Tables 7 and 8, `edf = b T/τ − c` with `T/τ = (N − 1)/m`.
//!
//! χ² quantiles are exact (the regularised incomplete gamma function inverted by bisection),
//! so intervals at small EDF are right; the CI is SP 1065 eq. (45).

/// The two-sided probability of a 1-sigma interval, `erf(1/√2)`.
pub const ONE_SIGMA: f64 = 0.682_689_492_137_085_9;

/// How a variance is built from the phase, for [`greenhall`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Estimator {
    /// Difference order: 2 for the Allan family, 3 for Hadamard.
    pub d: u32,
    /// Every start index (stride τ0) rather than every m-th (stride τ).
    pub overlapping: bool,
    /// Phase averaged over m before differencing (MVAR, TVAR).
    pub modified: bool,
}

/// Noise-specific structure function `sw(t)` of Greenhall & Riley eq. (7) for integer α. A
/// global sign is irrelevant: every use is a ratio of squares.
fn sw(t: f64, alpha: i32) -> f64 {
    let a = t.abs();
    let log = |p: i32| if t == 0.0 { 0.0 } else { a.powi(p) * a.ln() };
    match alpha {
        2 => -a,
        1 => log(2),
        0 => a.powi(3),
        -1 => log(4),
        -2 => a.powi(5),
        -3 => log(6),
        _ => a.powi(7),
    }
}

/// Eq. (8): the structure function after the m-sample average (filter factor `f`;
/// `None` = ∞, no average, the limit being `sw` of α + 2 up to a constant factor).
fn sx(t: f64, f: Option<f64>, alpha: i32) -> f64 {
    match f {
        None => sw(t, alpha + 2),
        Some(f) => f * f * (2.0 * sw(t, alpha) - sw(t - 1.0 / f, alpha) - sw(t + 1.0 / f, alpha)),
    }
}

fn binomial(n: u32, k: u32) -> f64 {
    (0..k).fold(1.0, |acc, i| acc * f64::from(n - i) / f64::from(i + 1))
}

/// Eq. (9): after the d-th difference, `Σ_k (−1)^k C(2d, d+k) sx(t + k)`.
fn sz(t: f64, f: Option<f64>, alpha: i32, d: u32) -> f64 {
    let d = d as i32;
    (-d..=d)
        .map(|k| {
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            sign * binomial(2 * d as u32, (d + k) as u32) * sx(t + f64::from(k), f, alpha)
        })
        .sum()
}

/// Eq. (10).
fn basic_sum(j: f64, big_m: f64, s: f64, f: Option<f64>, alpha: i32, d: u32) -> f64 {
    let term = |t: f64| sz(t, f, alpha, d).powi(2);
    let mut sum = term(0.0) + (1.0 - j / big_m) * term(j / s);
    let mut k = 1.0;
    while k < j {
        sum += 2.0 * (1.0 - k / big_m) * term(k / s);
        k += 1.0;
    }
    sum
}

/// Row of the paper's tables for α = 2 … −4, column d = 1 … 3; `None` where undefined.
fn table(t: &[[Option<(f64, f64)>; 3]; 7], alpha: i32, d: u32) -> Option<(f64, f64)> {
    let row = usize::try_from(2 - alpha).ok()?;
    let col = usize::try_from(d.checked_sub(1)?).ok()?;
    *t.get(row)?.get(col)?
}

/// Table 1 (modified variances, large r): `1/edf ≈ (a0 − a1/r)/r`.
const TABLE1: [[Option<(f64, f64)>; 3]; 7] = [
    [
        Some((2.0 / 3.0, 1.0 / 3.0)),
        Some((7.0 / 9.0, 0.5)),
        Some((22.0 / 25.0, 2.0 / 3.0)),
    ],
    [
        Some((0.840, 0.345)),
        Some((0.997, 0.616)),
        Some((1.141, 0.843)),
    ],
    [
        Some((1.079, 0.368)),
        Some((1.033, 0.607)),
        Some((1.184, 0.848)),
    ],
    [None, Some((1.048, 0.534)), Some((1.180, 0.816))],
    [None, Some((1.302, 0.535)), Some((1.175, 0.777))],
    [None, None, Some((1.194, 0.703))],
    [None, None, Some((1.489, 0.702))],
];

/// Table 2 (unmodified variances, large r).
const TABLE2: [[Option<(f64, f64)>; 3]; 7] = [
    [
        Some((1.5, 0.5)),
        Some((35.0 / 18.0, 1.0)),
        Some((231.0 / 100.0, 1.5)),
    ],
    [
        Some((78.6, 25.2)),
        Some((790.0, 410.0)),
        Some((9950.0, 6520.0)),
    ],
    [
        Some((2.0 / 3.0, 1.0 / 6.0)),
        Some((2.0 / 3.0, 1.0 / 3.0)),
        Some((7.0 / 9.0, 0.5)),
    ],
    [None, Some((0.852, 0.375)), Some((0.997, 0.617))],
    [None, Some((1.079, 0.368)), Some((1.033, 0.607))],
    [None, None, Some((1.053, 0.553))],
    [None, None, Some((1.302, 0.535))],
];

/// Table 3 (flicker PM, α = 1, unmodified): `sz(0)` grows as `b0 + b1 ln m`.
const TABLE3: [(f64, f64); 3] = [(6.0, 4.0), (15.23, 12.0), (47.8, 40.0)];

/// The largest number of terms summed exactly before the asymptotic tables take over.
const J_MAX: f64 = 100.0;

/// The EDF of `estimator` at averaging factor `m` over `n` phase points for noise α
/// (`S_y ∝ f^α`, 2 = white PM … −4); `None` where the method does not apply (α + 2d ≤ 1, or
/// white PM with fewer than d + 1 independent differences).
pub fn greenhall(alpha: i32, estimator: Estimator, m: usize, n: usize) -> Option<f64> {
    let d = estimator.d;
    if !(-4..=2).contains(&alpha) || alpha + 2 * d as i32 <= 1 || m == 0 || !(1..=3).contains(&d) {
        return None;
    }
    let mf = m as f64;
    let nf = n as f64;
    let f = if estimator.modified { 1.0 } else { mf };
    let s = if estimator.overlapping { mf } else { 1.0 };
    let l = mf / f + mf * f64::from(d);
    if nf < l {
        return None;
    }
    let big_m = 1.0 + (s * (nf - l) / mf).floor();
    let j = big_m.min(f64::from(d + 1) * s);
    let r = big_m / s;
    let large_r = r > f64::from(d + 1);
    let inv = if estimator.modified {
        if j <= J_MAX {
            basic_sum(j, big_m, s, Some(1.0), alpha, d)
                / (sz(0.0, Some(1.0), alpha, d).powi(2) * big_m)
        } else if large_r {
            let (a0, a1) = table(&TABLE1, alpha, d)?;
            (a0 - a1 / r) / r
        } else {
            let mp = J_MAX / r;
            basic_sum(J_MAX, J_MAX, mp, Some(1.0), alpha, d)
                / (sz(0.0, Some(1.0), alpha, d).powi(2) * J_MAX)
        }
    } else if alpha <= 0 {
        if j <= J_MAX {
            let fp = (mf * f64::from(d + 1) <= J_MAX).then_some(mf);
            basic_sum(j, big_m, s, fp, alpha, d) / (sz(0.0, fp, alpha, d).powi(2) * big_m)
        } else if large_r {
            let (a0, a1) = table(&TABLE2, alpha, d)?;
            (a0 - a1 / r) / r
        } else {
            let mp = J_MAX / r;
            basic_sum(J_MAX, J_MAX, mp, None, alpha, d) / (sz(0.0, None, alpha, d).powi(2) * J_MAX)
        }
    } else if alpha == 1 {
        let (b0, b1) = TABLE3[(d - 1) as usize];
        if j <= J_MAX {
            basic_sum(j, big_m, s, Some(mf), 1, d) / (sz(0.0, Some(mf), 1, d).powi(2) * big_m)
        } else if large_r {
            let (a0, a1) = table(&TABLE2, 1, d)?;
            (a0 - a1 / r) / ((b0 + b1 * mf.ln()).powi(2) * r)
        } else {
            let mp = J_MAX / r;
            basic_sum(J_MAX, J_MAX, mp, Some(mp), 1, d) / ((b0 + b1 * mf.ln()).powi(2) * J_MAX)
        }
    } else {
        // White PM, unmodified: differences m apart share no sample beyond d + 1 lags.
        if r.ceil() <= f64::from(d) {
            return None;
        }
        let a0 = binomial(4 * d, 2 * d) / binomial(2 * d, d).powi(2);
        let a1 = f64::from(d) / 2.0;
        (a0 - a1 / r) / big_m
    };
    (inv.is_finite() && inv > 0.0).then(|| 1.0 / inv)
}

/// SP 1065 Table 7: the EDF of the total deviation for white, flicker and random-walk FM
/// (α = 0, −1, −2); `None` for other noise.
pub fn totdev(alpha: i32, m: usize, n: usize) -> Option<f64> {
    let (b, c) = match alpha {
        0 => (1.50, 0.0),
        -1 => (1.17, 0.22),
        -2 => (0.93, 0.36),
        _ => return None,
    };
    let e = b * (n as f64 - 1.0) / m as f64 - c;
    (e > 0.0).then_some(e)
}

/// SP 1065 Table 8: the EDF of the modified total deviation (and TTOTDEV) for α = 2 … −2.
pub fn mtotdev(alpha: i32, m: usize, n: usize) -> Option<f64> {
    let (b, c) = match alpha {
        2 => (1.90, 2.1),
        1 => (1.20, 1.40),
        0 => (1.10, 1.2),
        -1 => (0.85, 0.50),
        -2 => (0.75, 0.31),
        _ => return None,
    };
    let e = b * (n as f64 - 1.0) / m as f64 - c;
    (e > 0.0).then_some(e)
}

/// `ln Γ(x)` for x > 0 (Lanczos, g = 7, nine terms; relative error ~1e-15).
fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection keeps the series in its accurate range.
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let t = x + 7.5;
    let sum: f64 = G[0] + (1..9).map(|i| G[i] / (x + i as f64)).sum::<f64>();
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + sum.ln()
}

/// `ln(x^a e^{−x} / Γ(a))`. For large a the direct form loses digits to the cancellation of
/// terms of size a ln a; Stirling's series gives it as `a (ln(1 + t) − t) + ½ ln(a/2π) −
/// S(a)` with `t = (x − a)/a`, and the bracket from its own series near t = 0.
fn log_prefix(a: f64, x: f64) -> f64 {
    if a < 10.0 {
        return a * x.ln() - x - ln_gamma(a);
    }
    let t = (x - a) / a;
    let log1p_minus_t = if t.abs() < 0.1 {
        // −t²/2 + t³/3 − …, to 1e-17 in 20 terms.
        let mut sum = 0.0;
        let mut p = t * t;
        for k in 2..22 {
            let term = p / f64::from(k);
            sum += if k % 2 == 0 { -term } else { term };
            p *= t;
        }
        sum
    } else {
        t.ln_1p() - t
    };
    let a2 = a * a;
    let stirling = (1.0 / 12.0
        - (1.0 / 360.0 - (1.0 / 1260.0 - (1.0 / 1680.0 - 1.0 / (1188.0 * a2)) / a2) / a2) / a2)
        / a;
    a * log1p_minus_t + 0.5 * (a / (2.0 * std::f64::consts::PI)).ln() - stirling
}

/// The regularised lower incomplete gamma function `P(a, x)`.
fn gamma_p(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let prefix = log_prefix(a, x).exp();
    if x < a + 1.0 {
        // Series: converges fast below the mode.
        let mut term = 1.0 / a;
        let mut sum = term;
        let mut ap = a;
        for _ in 0..1_000_000 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-17 {
                break;
            }
        }
        (sum * prefix).min(1.0)
    } else {
        // Continued fraction for Q (modified Lentz).
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..1_000_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        (1.0 - prefix * h).max(0.0)
    }
}

/// The `p` quantile of χ² with `nu` degrees of freedom (nu > 0, any real): bisection of the
/// exact CDF in log space to full double precision.
pub fn chi_square_quantile(p: f64, nu: f64) -> f64 {
    if !(p > 0.0 && p < 1.0 && nu > 0.0) {
        return f64::NAN;
    }
    let cdf = |x: f64| gamma_p(nu / 2.0, x / 2.0);
    let (mut lo, mut hi) = (nu.max(1.0), nu.max(1.0));
    while cdf(lo) > p && lo > 1e-300 {
        lo /= 4.0;
    }
    while cdf(hi) < p && hi < 1e300 {
        hi *= 4.0;
    }
    for _ in 0..200 {
        let mid = (lo * hi).sqrt();
        if cdf(mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= hi * 1e-15 {
            break;
        }
    }
    (lo * hi).sqrt()
}

/// The `ci` (two-sided) confidence interval of a deviation `dev` estimated with `edf`
/// degrees of freedom: `dev √(edf/χ²_{1−q})` to `dev √(edf/χ²_q)`, q = (1 − ci)/2 (SP 1065
/// eq. 45).
pub fn confidence_interval(dev: f64, edf: f64, ci: f64) -> (f64, f64) {
    let q = (1.0 - ci) / 2.0;
    let low = dev * (edf / chi_square_quantile(1.0 - q, edf)).sqrt();
    let high = dev * (edf / chi_square_quantile(q, edf)).sqrt();
    (low, high)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi_square_quantiles_match_scipy() {
        // scipy.stats.chi2.ppf (1.x), printed to 16 digits.
        for (p, nu, want) in [
            (0.5, 10.0, 9.341_817_765_591_97),
            (0.95, 1.0, 3.841_458_820_694_124),
            (0.05, 1.0, 0.003_932_140_000_019_522),
            (0.975, 100.0, 129.561_197_185_836_6),
            (0.158_655_254, 2.0, 0.345_507_558_209_836_53),
            (0.99, 3.5, 12.329_572_300_734_483),
            (0.841_344_746, 0.3, 0.487_365_412_719_911_13),
        ] {
            let got = chi_square_quantile(p, nu);
            assert!(
                ((got - want) / want).abs() < 1e-12,
                "χ²({p}, {nu}) = {got}, want {want}"
            );
        }
        // Inverse of the CDF across scales, including a huge EDF.
        for nu in [0.3, 1.0, 7.5, 1e3, 1e6] {
            for p in [1e-6, 0.158_655_254, 0.5, 0.841_344_746, 0.999] {
                let x = chi_square_quantile(p, nu);
                let back = gamma_p(nu / 2.0, x / 2.0);
                assert!(
                    (back - p).abs() < 1e-12 * p.max(0.01),
                    "ν {nu} p {p}: {back}"
                );
            }
        }
    }

    #[test]
    fn greenhall_matches_an_independent_implementation() {
        // allantools 2024.6 `edf_greenhall(alpha, d, m, N, overlapping, modified)`, one point
        // in each case of the algorithm reached here (exact sums, asymptotic tables, flicker
        // PM's log term, white PM's closed form, Hadamard).
        let cases = [
            (0, 2, 1, 10_000, true, false, 7_824.725_903_247_69),
            (0, 2, 16, 10_000, true, false, 881.859_046_838_958_8),
            (2, 2, 10, 10_000, false, false, 513.521_769_019_248_5),
            (-1, 2, 64, 10_000, true, true, 146.733_651_376_251_57),
            (-2, 3, 256, 100_000, true, false, 375.811_714_450_346_3),
            (1, 2, 8, 5_000, true, false, 1_401.215_623_626_790_4),
            (-4, 3, 4, 1_000, false, false, 187.049_755_257_092_02),
        ];
        for (alpha, d, m, n, overlapping, modified, want) in cases {
            let est = Estimator {
                d,
                overlapping,
                modified,
            };
            let got = greenhall(alpha, est, m, n).unwrap();
            assert!(
                ((got - want) / want).abs() < 1e-12,
                "α {alpha} d {d} m {m} N {n}: {got} vs {want}"
            );
        }
        // Unsupported combinations say so.
        let hd = Estimator {
            d: 1,
            overlapping: true,
            modified: false,
        };
        assert_eq!(greenhall(-2, hd, 4, 1000), None);
    }

    #[test]
    fn intervals_widen_as_the_edf_shrinks() {
        let (lo, hi) = confidence_interval(1.0, 100.0, ONE_SIGMA);
        assert!(
            lo < 1.0 && hi > 1.0 && (hi - lo - 0.142).abs() < 0.005,
            "{lo} {hi}"
        );
        let (lo1, hi1) = confidence_interval(1.0, 1.0, ONE_SIGMA);
        assert!(lo1 < lo && hi1 > 3.0 * hi, "{lo1} {hi1}");
    }
}
