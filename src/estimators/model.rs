//! The filters' gyro model, state transition Φ and process noise Qd (algorithms.md §4).
//!
//! Error state `δx = [δθ(3), Δc(C)]` with `Δc = [Δb(3), Δk(3), Δm(6)]` for C = 12 and
//! `Δc = Δb` for C = 3. Φ has the block form `[[Φ11, Φ12], [0, I]]`, so the filters store and
//! propagate the covariance in the blocks `Paa (3×3)`, `Pac (3×C)`, `Pcc (C×C)`.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use super::{CalibrationEstimate, FilterTuning};
use crate::attitude::skew;

/// The calibration part of the state: `[b(3)]` or `[b(3), k(3), m(6)]`.
pub type Calibration<const C: usize> = SVector<f64, C>;

/// Reads a calibration vector in the gyro model's terms.
pub fn calibration_estimate<const C: usize>(c: &Calibration<C>) -> CalibrationEstimate {
    let mut e = CalibrationEstimate {
        bias: c.fixed_rows::<3>(0).into_owned(),
        scale_factor: Vector3::zeros(),
        misalignment: [0.0; 6],
    };
    if C == 12 {
        e.scale_factor = c.fixed_rows::<3>(3).into_owned();
        for i in 0..6 {
            e.misalignment[i] = c[6 + i];
        }
    }
    e
}

/// `M̂ = [[kx, mxy, mxz], [myx, ky, myz], [mzx, mzy, kz]]` of the estimate (zero for C = 3).
pub fn m_hat<const C: usize>(c: &Calibration<C>) -> Matrix3<f64> {
    if C == 12 {
        Matrix3::new(
            c[3], c[6], c[7], //
            c[8], c[4], c[9], //
            c[10], c[11], c[5],
        )
    } else {
        Matrix3::zeros()
    }
}

/// `u = ω̃ − b̂` and the corrected rate `ω̂ = (I − M̂) u` (eq. 2.34), rad/s.
pub fn corrected_rate<const C: usize>(
    c: &Calibration<C>,
    measured_rate: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let u = measured_rate - c.fixed_rows::<3>(0);
    let w = (Matrix3::identity() - m_hat(c)) * u;
    (u, w)
}

/// `L(u)`: `M u = diag(u) k + L(u) m` for `m = [mxy, mxz, myx, myz, mzx, mzy]`.
pub fn l_matrix(u: &Vector3<f64>) -> SMatrix<f64, 3, 6> {
    SMatrix::<f64, 3, 6>::from_row_slice(&[
        u.y, u.z, 0.0, 0.0, 0.0, 0.0, //
        0.0, 0.0, u.x, u.z, 0.0, 0.0, //
        0.0, 0.0, 0.0, 0.0, u.x, u.y,
    ])
}

/// The non-trivial blocks of Φ over one interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition<const C: usize> {
    /// `Φ11 = I − (sin a/|ω̂|)[ω̂×] + ((1 − cos a)/|ω̂|²)[ω̂×]²`.
    pub phi11: Matrix3<f64>,
    /// `Φ12 = [−B(I − M̂), −B diag(u), −B L(u)]` (first block only for C = 3).
    pub phi12: SMatrix<f64, 3, C>,
}

/// `sin a / a`, `(1 − cos a) / a²`, `(a − sin a) / a³`, stable for small `a`.
fn rodrigues_coefficients(a: f64) -> (f64, f64, f64) {
    if a < 1e-3 {
        let a2 = a * a;
        (
            1.0 - a2 / 6.0 + a2 * a2 / 120.0,
            0.5 - a2 / 24.0 + a2 * a2 / 720.0,
            1.0 / 6.0 - a2 / 120.0 + a2 * a2 / 5040.0,
        )
    } else {
        let half = (0.5 * a).sin();
        (
            a.sin() / a,
            2.0 * half * half / (a * a),
            (a - a.sin()) / (a * a * a),
        )
    }
}

/// Φ over an interval of `dt` seconds at constant `u` and `ω̂` — exactly `expm(F Δt)` of the
/// error dynamics `d(δθ)/dt = −[ω̂×] δθ − (I − M̂) Δb − diag(u) Δk − L(u) Δm`.
#[inline(always)]
pub fn transition<const C: usize>(
    c: &Calibration<C>,
    u: &Vector3<f64>,
    w_hat: &Vector3<f64>,
    dt: f64,
) -> Transition<C> {
    let a = w_hat.norm() * dt;
    let (s1, s2, s3) = rodrigues_coefficients(a);
    let wx = skew(w_hat);
    let wx2 = wx * wx;
    // In terms of a = |ω̂| Δt: sin a/|ω̂| = Δt s1, (1 − cos a)/|ω̂|² = Δt² s2, …
    let phi11 = Matrix3::identity() - wx * (dt * s1) + wx2 * (dt * dt * s2);
    let b = Matrix3::identity() * dt - wx * (dt * dt * s2) + wx2 * (dt * dt * dt * s3);
    let mut phi12 = SMatrix::<f64, 3, C>::zeros();
    phi12
        .fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(-b * (Matrix3::identity() - m_hat(c))));
    if C == 12 {
        phi12
            .fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-b * Matrix3::from_diagonal(u)));
        phi12
            .fixed_view_mut::<3, 6>(0, 6)
            .copy_from(&(-b * l_matrix(u)));
    }
    Transition { phi11, phi12 }
}

/// The discrete process noise over `dt` seconds, in blocks (algorithms.md §4):
/// `Qaa = (σ_v² Δt + σ_u² Δt³/3) I`, `Qab = −(σ_u² Δt²/2) I`, `Qbb = σ_u² Δt I`,
/// `Qkk = σ_k² Δt I`, `Qmm = σ_m² Δt I`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcessNoise<const C: usize> {
    /// Attitude block (times I3), rad².
    pub qaa: f64,
    /// Attitude–bias cross block (times I3), rad²/s.
    pub qab: f64,
    /// Diagonal of the calibration block.
    pub qcc: SVector<f64, C>,
}

/// Process noise of `tuning` over `dt` seconds.
pub fn process_noise<const C: usize>(tuning: &FilterTuning, dt: f64) -> ProcessNoise<C> {
    let sv2 = tuning.noise.angle_random_walk.powi(2);
    let su2 = tuning.noise.rate_random_walk.powi(2);
    let mut qcc = SVector::<f64, C>::zeros();
    for i in 0..C {
        qcc[i] = match i {
            0..3 => su2 * dt,
            3..6 => tuning.scale_factor_walk.powi(2) * dt,
            _ => tuning.misalignment_walk.powi(2) * dt,
        };
    }
    ProcessNoise {
        qaa: sv2 * dt + su2 * dt * dt * dt / 3.0,
        qab: -0.5 * su2 * dt * dt,
        qcc,
    }
}

/// The state covariance in the blocks that Φ's structure makes cheap to propagate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Covariance<const C: usize> {
    /// Attitude block, rad².
    pub paa: Matrix3<f64>,
    /// Attitude–calibration block.
    pub pac: SMatrix<f64, 3, C>,
    /// Calibration block.
    pub pcc: SMatrix<f64, C, C>,
}

impl<const C: usize> Covariance<C> {
    /// A diagonal covariance.
    pub fn diagonal(attitude_var: Vector3<f64>, calibration_var: SVector<f64, C>) -> Self {
        Covariance {
            paa: Matrix3::from_diagonal(&attitude_var),
            pac: SMatrix::zeros(),
            pcc: SMatrix::from_diagonal(&calibration_var),
        }
    }

    /// `Φ P Φᵀ + Qd` using Φ's block structure (~4·3·C² instead of 2·(3 + C)³ products).
    #[inline(always)]
    pub fn propagate(&self, t: &Transition<C>, q: &ProcessNoise<C>) -> Self {
        // [Φ11 Φ12] P: the attitude rows of Φ P.
        let x_aa = t.phi11 * self.paa + t.phi12 * self.pac.transpose();
        let x_ac = t.phi11 * self.pac + t.phi12 * self.pcc;
        let mut paa = x_aa * t.phi11.transpose() + x_ac * t.phi12.transpose();
        let mut pac = x_ac;
        let mut pcc = self.pcc;
        paa += Matrix3::identity() * q.qaa;
        for i in 0..3 {
            pac[(i, i)] += q.qab;
        }
        for i in 0..C {
            pcc[(i, i)] += q.qcc[i];
        }
        Covariance {
            paa: symmetric(&paa),
            pac,
            pcc,
        }
    }

    /// The full (3 + C)² matrix, for tests and the smoother's algebra.
    #[inline(always)]
    pub fn to_dense<const N: usize>(&self) -> SMatrix<f64, N, N> {
        assert_eq!(N, 3 + C, "dense size must be 3 + C");
        let mut m = SMatrix::<f64, N, N>::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.paa);
        for i in 0..3 {
            for j in 0..C {
                m[(i, 3 + j)] = self.pac[(i, j)];
                m[(3 + j, i)] = self.pac[(i, j)];
            }
        }
        for i in 0..C {
            for j in 0..C {
                m[(3 + i, 3 + j)] = self.pcc[(i, j)];
            }
        }
        m
    }

    /// The blocks of a full (3 + C)² matrix.
    pub fn from_dense<const N: usize>(m: &SMatrix<f64, N, N>) -> Self {
        assert_eq!(N, 3 + C, "dense size must be 3 + C");
        let mut c = Covariance {
            paa: m.fixed_view::<3, 3>(0, 0).into_owned(),
            pac: SMatrix::zeros(),
            pcc: SMatrix::zeros(),
        };
        for i in 0..3 {
            for j in 0..C {
                c.pac[(i, j)] = 0.5 * (m[(i, 3 + j)] + m[(3 + j, i)]);
            }
        }
        for i in 0..C {
            for j in 0..C {
                c.pcc[(i, j)] = 0.5 * (m[(3 + i, 3 + j)] + m[(3 + j, 3 + i)]);
            }
        }
        c
    }

    /// 1-sigma of the attitude error per body axis, rad.
    pub fn attitude_sigma(&self) -> Vector3<f64> {
        self.paa.diagonal().map(|v| v.max(0.0).sqrt())
    }

    /// 1-sigma of the calibration states, padded with zeros to 12.
    pub fn calibration_sigma(&self) -> [f64; 12] {
        let mut s = [0.0; 12];
        for (i, v) in s.iter_mut().enumerate().take(C) {
            *v = self.pcc[(i, i)].max(0.0).sqrt();
        }
        s
    }
}

/// `(M + Mᵀ)/2`: keeps round-off from making a covariance asymmetric.
pub fn symmetric<const N: usize>(m: &SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    (m + m.transpose()) * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::units::ARCSEC;

    /// `expm` by scaling and squaring with a 20-term Taylor series: independent of Φ's
    /// closed form, accurate to ~1e-15 for ‖A‖ ≤ 1 after scaling.
    fn expm<const N: usize>(a: &SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
        let norm = a.abs().row_sum().max();
        let squarings = norm.log2().ceil().max(0.0) as i32 + 1;
        let scaled = a / 2f64.powi(squarings);
        let mut term = SMatrix::<f64, N, N>::identity();
        let mut sum = term;
        for k in 1..20 {
            term = term * scaled / k as f64;
            sum += term;
        }
        for _ in 0..squarings {
            sum = sum * sum;
        }
        sum
    }

    /// The continuous error-dynamics matrix F of algorithms.md §4.
    fn f_matrix(c: &Calibration<12>, u: &Vector3<f64>, w: &Vector3<f64>) -> SMatrix<f64, 15, 15> {
        let mut f = SMatrix::<f64, 15, 15>::zeros();
        f.fixed_view_mut::<3, 3>(0, 0).copy_from(&-skew(w));
        f.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&-(Matrix3::identity() - m_hat(c)));
        f.fixed_view_mut::<3, 3>(0, 6)
            .copy_from(&-Matrix3::from_diagonal(u));
        f.fixed_view_mut::<3, 6>(0, 9).copy_from(&-l_matrix(u));
        f
    }

    #[test]
    fn phi_equals_the_matrix_exponential() {
        let mut c = Calibration::<12>::zeros();
        c[0] = 0.04 * ARCSEC;
        for i in 3..12 {
            c[i] = if i % 2 == 0 { 1e-2 } else { -1e-2 };
        }
        // Nominal rate, a high-slew rate, and one near zero (series branch).
        for (rate, dt) in [
            (Vector3::new(0.02, -0.1, 223.4) * ARCSEC, 0.1),
            (Vector3::new(5000.0, -2000.0, 800.0) * ARCSEC, 0.1),
            (Vector3::new(1e-3, 2e-3, -1e-3) * ARCSEC, 0.1),
            (Vector3::new(0.3, -0.2, 0.1), 2.0),
        ] {
            let (u, w) = corrected_rate(&c, &rate);
            let t = transition(&c, &u, &w, dt);
            let reference = expm(&(f_matrix(&c, &u, &w) * dt));
            let mut phi = SMatrix::<f64, 15, 15>::identity();
            phi.fixed_view_mut::<3, 3>(0, 0).copy_from(&t.phi11);
            phi.fixed_view_mut::<3, 12>(0, 3).copy_from(&t.phi12);
            let err = (phi - reference).amax();
            assert!(err < 1e-10, "rate {rate}: max |Φ − expm(FΔt)| = {err:e}");
        }
    }

    #[test]
    fn six_state_transition_is_the_bias_block_of_fifteen() {
        let rate = Vector3::new(30.0, -20.0, 223.0) * ARCSEC;
        let c6 = Calibration::<3>::new(1e-7, 2e-7, 3e-7);
        let mut c15 = Calibration::<12>::zeros();
        c15.fixed_rows_mut::<3>(0).copy_from(&c6);
        let (u6, w6) = corrected_rate(&c6, &rate);
        let (u15, w15) = corrected_rate(&c15, &rate);
        let t6 = transition(&c6, &u6, &w6, 0.1);
        let t15 = transition(&c15, &u15, &w15, 0.1);
        assert_eq!(t6.phi11, t15.phi11);
        assert_eq!(t6.phi12, t15.phi12.fixed_view::<3, 3>(0, 0).into_owned());
    }

    #[test]
    fn block_propagation_equals_dense_phi_p_phit_plus_q() {
        let mut c = Calibration::<12>::zeros();
        c[4] = 3e-3;
        let (u, w) = corrected_rate(&c, &(Vector3::new(100.0, -50.0, 223.0) * ARCSEC));
        let t = transition(&c, &u, &w, 0.1);
        let q = process_noise::<12>(&FilterTuning::default(), 0.1);
        // A dense SPD covariance with all correlations present.
        let a = SMatrix::<f64, 15, 15>::from_fn(|i, j| ((i * 7 + j * 3) % 11) as f64 * 1e-3);
        let p = a * a.transpose() + SMatrix::<f64, 15, 15>::identity() * 1e-4;
        let blocks = Covariance::<12>::from_dense(&p);
        let mut phi = SMatrix::<f64, 15, 15>::identity();
        phi.fixed_view_mut::<3, 3>(0, 0).copy_from(&t.phi11);
        phi.fixed_view_mut::<3, 12>(0, 3).copy_from(&t.phi12);
        let mut qd = SMatrix::<f64, 15, 15>::zeros();
        for i in 0..3 {
            qd[(i, i)] = q.qaa;
            qd[(i, 3 + i)] = q.qab;
            qd[(3 + i, i)] = q.qab;
        }
        for i in 0..12 {
            qd[(3 + i, 3 + i)] = q.qcc[i];
        }
        let dense = phi * p * phi.transpose() + qd;
        let got: SMatrix<f64, 15, 15> = blocks.propagate(&t, &q).to_dense();
        assert!((got - dense).amax() < 1e-15, "{:e}", (got - dense).amax());
    }
}
