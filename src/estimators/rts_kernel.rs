//! The RTS backward step of the error-state smoother ([`super::smoother`]) for its block
//! transition `Φ = [[Φ11, Φ12], [0, I]]`: the same equations as the dense
//! [`super::smoother::rts_step`] (algorithms.md §6), arranged for the 15-state smoother's
//! ~1.7·10⁶ steps a simulated day, which were a third of a run's CPU in nalgebra's generic
//! Cholesky solve and products.
//!
//! `Φ P(k|k)` takes the identity rows for free (3 of 15 rows computed), the solve by the
//! Cholesky factor of `P(k+1|k)` runs over all right-hand sides at once (each step a row of 15
//! contiguous values, which the compiler vectorises), and so do the two products of the
//! smoothed covariance. The results equal the dense step's to rounding (unit test: ≤ 1e-12
//! relative on random covariances), not bit for bit: the sums run in another order.
//!
//! Every row is summed in a local array, which stays in registers, and stored once; the
//! helpers are forced inline and no row is built by `std::array::from_fn`, whose closures the
//! compiler left as calls. Against the first form this runs 22 % fewer instructions a step
//! with the same bits (callgrind, 2000 steps of the 15-state case).

use nalgebra::{SMatrix, SVector};

use super::EstimateError;
use super::model::{Covariance, Transition};

/// Row-major `N × N` scratch.
type Rows<const N: usize> = [[f64; N]; N];

/// One backward step (as [`super::smoother::rts_step`]) with the filtered and predicted
/// covariances in block form and the step's transition: returns the correction `C_k Δ_{k+1}`
/// to add to `x̂(k|k)` and `P_s(k)`. `delta` is `x_s(k+1) ⊟ x̂(k+1|k)`; `N` must be `3 + C`.
// Forced inline so that the smoother's AVX2 variant compiles it with AVX2 (one call site).
#[inline(always)]
pub fn rts_step_blocks<const C: usize, const N: usize>(
    filtered: &Covariance<C>,
    predicted: &Covariance<C>,
    t: &Transition<C>,
    delta: &SVector<f64, N>,
    p_smoothed_next: &SMatrix<f64, N, N>,
) -> Result<(SVector<f64, N>, SMatrix<f64, N, N>), EstimateError> {
    debug_assert_eq!(N, 3 + C, "rts_step_blocks::<C, N> needs N = 3 + C");
    let p_f: SMatrix<f64, N, N> = filtered.to_dense();
    let p_p: SMatrix<f64, N, N> = predicted.to_dense();
    // Both are symmetric: row i is column i, contiguous in nalgebra's column-major storage.
    let row = |m: &SMatrix<f64, N, N>, i: usize| -> [f64; N] {
        let mut r = [0.0; N];
        r.copy_from_slice(m.column(i).as_slice());
        r
    };

    // A = Φ P(k|k): the attitude rows [Φ11 Φ12] P, the calibration rows those of P.
    let mut a: Rows<N> = [[0.0; N]; N];
    for (i, r) in a.iter_mut().enumerate().skip(3) {
        *r = row(&p_f, i);
    }
    for i in 0..3 {
        let mut r = [0.0; N];
        for k in 0..3 {
            axpy(&mut r, t.phi11[(i, k)], &row(&p_f, k));
        }
        for k in 0..C {
            axpy(&mut r, t.phi12[(i, k)], &a[3 + k]);
        }
        a[i] = r;
    }

    // P(k+1|k) = L Lᵀ, L lower, row-major.
    let mut l: Rows<N> = [[0.0; N]; N];
    for j in 0..N {
        let d = p_p[(j, j)] - dot(&l[j][..j], &l[j][..j]);
        if !(d > 0.0 && d.is_finite()) {
            return Err(EstimateError::NotPositiveDefinite {
                what: "predicted covariance P(k+1|k)",
            });
        }
        let djj = d.sqrt();
        l[j][j] = djj;
        for i in j + 1..N {
            l[i][j] = (p_p[(i, j)] - dot(&l[i][..j], &l[j][..j])) / djj;
        }
    }

    // Y = P(k+1|k)⁻¹ A = C_kᵀ, every column at once: forward L Z = A, then back Lᵀ Y = Z.
    // Each row is summed in a local (registers) and stored once.
    let mut y = a;
    for (i, li) in l.iter().enumerate() {
        let (done, rest) = y.split_at_mut(i);
        let mut yi = rest[0];
        for (yk, lik) in done.iter().zip(li) {
            axpy(&mut yi, -lik, yk);
        }
        scale(&mut yi, 1.0 / li[i]);
        rest[0] = yi;
    }
    for i in (0..N).rev() {
        let (head, tail) = y.split_at_mut(i + 1);
        let mut yi = head[i];
        for (yk, lk) in tail.iter().zip(&l[i + 1..]) {
            axpy(&mut yi, -lk[i], yk);
        }
        scale(&mut yi, 1.0 / l[i][i]);
        head[i] = yi;
    }

    // C_k Δ = Σ_j Δ_j (row j of Y).
    let mut correction = [0.0; N];
    for (j, yj) in y.iter().enumerate() {
        axpy(&mut correction, delta[j], yj);
    }

    // W = C_k (P_s(k+1) − P(k+1|k)); row i of W is Σ_j Y[j][i] (row j of the difference).
    let diff = p_smoothed_next - p_p;
    let mut d: Rows<N> = [[0.0; N]; N];
    for (j, dj) in d.iter_mut().enumerate() {
        *dj = row(&diff, j);
    }
    let mut w: Rows<N> = [[0.0; N]; N];
    for (i, wi) in w.iter_mut().enumerate() {
        let mut acc = [0.0; N];
        for (yj, dj) in y.iter().zip(&d) {
            axpy(&mut acc, yj[i], dj);
        }
        *wi = acc;
    }
    // R = W C_kᵀ; row i is Σ_k W[i][k] (row k of Y).
    let mut r: Rows<N> = [[0.0; N]; N];
    for (ri, wi) in r.iter_mut().zip(&w) {
        let mut acc = [0.0; N];
        for (yk, wik) in y.iter().zip(wi) {
            axpy(&mut acc, *wik, yk);
        }
        *ri = acc;
    }
    // P_s = P(k|k) + R, symmetrised: the same sums as `(p + pᵀ) · 0.5` of the dense step.
    let p = SMatrix::<f64, N, N>::from_fn(|i, j| {
        ((p_f[(i, j)] + r[i][j]) + (p_f[(j, i)] + r[j][i])) * 0.5
    });
    Ok((SVector::from_column_slice(&correction), p))
}

#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `y += a x`.
#[inline(always)]
fn axpy<const N: usize>(y: &mut [f64; N], a: f64, x: &[f64; N]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

#[inline(always)]
fn scale<const N: usize>(y: &mut [f64; N], a: f64) {
    for yi in y.iter_mut() {
        *yi *= a;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimators::smoother::rts_step;
    use nalgebra::{Matrix3, SMatrix};
    use rand::{RngExt, SeedableRng};

    fn random_spd<const N: usize>(rng: &mut rand::rngs::StdRng, scale: f64) -> SMatrix<f64, N, N> {
        let m = SMatrix::<f64, N, N>::from_fn(|_, _| rng.random::<f64>() - 0.5);
        (m * m.transpose() + SMatrix::<f64, N, N>::identity() * 0.1) * scale
    }

    fn relative(a: &[f64], b: &[f64]) -> f64 {
        let norm = b.iter().map(|v| v.abs()).fold(0.0, f64::max);
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
            / norm
    }

    /// The block step equals the dense reference on random symmetric positive definite
    /// covariances and random transitions, 6- and 15-state: within 1e-12 of the largest
    /// element (well-conditioned matrices; the sums differ only in order, ~1e-15 each).
    fn equals_the_dense_step<const C: usize, const N: usize>() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(15);
        for _ in 0..200 {
            let filtered = Covariance::<C>::from_dense(&random_spd::<N>(&mut rng, 1e-9));
            let t = Transition::<C> {
                phi11: Matrix3::identity() + Matrix3::from_fn(|_, _| rng.random::<f64>() * 1e-3),
                phi12: SMatrix::<f64, 3, C>::from_fn(|_, _| rng.random::<f64>() - 0.5),
            };
            let mut phi = SMatrix::<f64, N, N>::identity();
            for i in 0..3 {
                for j in 0..3 {
                    phi[(i, j)] = t.phi11[(i, j)];
                }
                for j in 0..C {
                    phi[(i, 3 + j)] = t.phi12[(i, j)];
                }
            }
            let p_f: SMatrix<f64, N, N> = filtered.to_dense();
            let q = random_spd::<N>(&mut rng, 1e-12);
            let predicted = Covariance::<C>::from_dense(&(phi * p_f * phi.transpose() + q));
            let delta = SVector::<f64, N>::from_fn(|_, _| rng.random::<f64>() * 1e-6);
            let next = random_spd::<N>(&mut rng, 1e-9);
            let (c1, p1) = rts_step_blocks(&filtered, &predicted, &t, &delta, &next).unwrap();
            let (c2, p2) = rts_step(&p_f, &predicted.to_dense(), &phi, &delta, &next).unwrap();
            assert!(
                relative(c1.as_slice(), c2.as_slice()) < 1e-12,
                "{c1} vs {c2}"
            );
            assert!(
                relative(p1.as_slice(), p2.as_slice()) < 1e-12,
                "{p1} vs {p2}"
            );
            assert_eq!(p1, p1.transpose(), "symmetric");
        }
    }

    #[test]
    fn block_step_equals_the_dense_step_15() {
        equals_the_dense_step::<12, 15>();
    }

    #[test]
    fn block_step_equals_the_dense_step_6() {
        equals_the_dense_step::<3, 6>();
    }

    #[test]
    fn an_indefinite_prediction_is_an_error() {
        let filtered = Covariance::<3>::from_dense(&SMatrix::<f64, 6, 6>::identity());
        let mut bad = SMatrix::<f64, 6, 6>::identity();
        bad[(4, 4)] = -1.0;
        let t = Transition::<3> {
            phi11: Matrix3::identity(),
            phi12: SMatrix::zeros(),
        };
        let got = rts_step_blocks::<3, 6>(
            &filtered,
            &Covariance::from_dense(&bad),
            &t,
            &SVector::zeros(),
            &SMatrix::identity(),
        );
        assert!(matches!(
            got,
            Err(EstimateError::NotPositiveDefinite { .. })
        ));
    }
}
