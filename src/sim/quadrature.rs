//! Gauss–Legendre quadrature of the analytic body rate over gyro intervals.
//!
//! The simulator integrates the true rate so that the truth, not the integrator, sets the error
//! floor (algorithms.md §3). Maneuver profiles have kinks (ramp ends, the start of a
//! sinusoidal slew), so the interval is split at the model's breakpoints and each piece is
//! integrated by a rule that is exact for polynomials of degree 9.

use nalgebra::Vector3;

/// 5-point Gauss–Legendre nodes on [-1, 1].
const NODES: [f64; 5] = [
    -0.906_179_845_938_664,
    -0.538_469_310_105_683_1,
    0.0,
    0.538_469_310_105_683_1,
    0.906_179_845_938_664,
];

/// 5-point Gauss–Legendre weights on [-1, 1].
const WEIGHTS: [f64; 5] = [
    0.236_926_885_056_189_08,
    0.478_628_670_499_366_47,
    0.568_888_888_888_888_9,
    0.478_628_670_499_366_47,
    0.236_926_885_056_189_08,
];

/// `∫_a^b f(t) dt` with 5-point Gauss–Legendre on every piece between the `breakpoints` that
/// fall inside `(a, b)` (sorted ascending), each piece cut into panels no longer than
/// `max_panel` seconds.
pub fn integrate<F>(f: F, a: f64, b: f64, breakpoints: &[f64], max_panel: f64) -> Vector3<f64>
where
    F: Fn(f64) -> Vector3<f64>,
{
    let mut sum = Vector3::zeros();
    let mut lo = a;
    let start = breakpoints.partition_point(|&x| x <= a);
    for &bp in breakpoints[start..].iter().take_while(|&&x| x < b) {
        sum += integrate_piece(&f, lo, bp, max_panel);
        lo = bp;
    }
    sum + integrate_piece(&f, lo, b, max_panel)
}

fn integrate_piece<F>(f: &F, a: f64, b: f64, max_panel: f64) -> Vector3<f64>
where
    F: Fn(f64) -> Vector3<f64>,
{
    let len = b - a;
    if len <= 0.0 {
        return Vector3::zeros();
    }
    let panels = (len / max_panel).ceil().max(1.0) as usize;
    let h = len / panels as f64;
    let mut sum = Vector3::zeros();
    for p in 0..panels {
        let mid = a + (p as f64 + 0.5) * h;
        let half = 0.5 * h;
        for (x, w) in NODES.iter().zip(WEIGHTS) {
            sum += f(mid + half * x) * (w * half);
        }
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_for_degree_nine() {
        let f = |t: f64| Vector3::new(t.powi(9), 3.0 * t * t, 1.0);
        let got = integrate(f, 0.0, 2.0, &[], 10.0);
        let want = Vector3::new(2f64.powi(10) / 10.0, 8.0, 2.0);
        assert!((got - want).norm() < 1e-12 * want.norm());
    }

    #[test]
    fn splits_at_breakpoints_for_a_kink() {
        // |t − 0.3| has a kink at 0.3; with the breakpoint the rule is exact.
        let f = |t: f64| Vector3::new((t - 0.3).abs(), 0.0, 0.0);
        let exact = 0.5 * 0.3 * 0.3 + 0.5 * 0.7 * 0.7;
        let with = integrate(f, 0.0, 1.0, &[-1.0, 0.3, 2.0], 10.0);
        assert!((with.x - exact).abs() < 1e-15);
        let without = integrate(f, 0.0, 1.0, &[], 10.0);
        assert!(
            (without.x - exact).abs() > 1e-4,
            "the test needs the kink to matter"
        );
    }

    #[test]
    fn panels_resolve_fast_oscillation() {
        let w = 2.0 * std::f64::consts::PI * 10.0;
        let f = |t: f64| Vector3::new((w * t).cos(), 0.0, 0.0);
        // Eight panels per period, the truth model's rule for jitter.
        let got = integrate(f, 0.0, 0.1234, &[], 0.0125);
        let exact = (w * 0.1234).sin() / w;
        assert!((got.x - exact).abs() < 1e-13, "{} vs {exact}", got.x);
    }
}
