//! Attitude from star vectors: Wahba's problem solved by QUEST (Shuster & Oh 1981), with
//! Davenport's q-method as an independent check, and the QUEST attitude covariance.
//!
//! A star tracker measures unit vectors `b_i` in the body frame of stars whose catalog
//! directions `r_i` (inertial) are known. The attitude matrix `A` (inertial → body, the
//! padstream convention `A(q)`) minimises Wahba's loss `½ Σ a_i |b_i − A r_i|²`. With
//! `B = Σ a_i b_i r_iᵀ`, `S = B + Bᵀ`, `σ = tr B`, `z = (B₂₃ − B₃₂, B₃₁ − B₁₃, B₁₂ − B₂₁)`, the
//! optimal quaternion `[q_v; q₄]` is the eigenvector of Davenport's
//! `K = [[S − σI, z], [zᵀ, σ]]` of the largest eigenvalue `λ_max`.
//!
//! - The q-method takes that eigenvector from a symmetric eigen-decomposition of `K`.
//! - QUEST finds `λ_max` by Newton–Raphson on `K`'s characteristic polynomial, starting at
//!   `Σ a_i`, and the quaternion from the adjugate: `q ∝ [(αI + βS + S²) z; γ]`.
//! - Near a 180° rotation `γ` and the vector part both vanish and precision is lost. QUEST
//!   then solves for the reference frame turned by 180° about the body axis that gives the
//!   largest `|γ|`, and turns the answer back (Shuster's method of sequential rotations).
//!
//! The covariance is Shuster's measurement model: each `b_i` is the true direction turned by a
//! small rotation of 1-sigma `σ_i` about each axis perpendicular to it. The body-frame attitude
//! error covariance is then `P = [Σ σ_i⁻² (I − b_i b_iᵀ)]⁻¹`, with optimal weights
//! `a_i ∝ σ_i⁻²`.

use nalgebra::{Matrix3, Matrix4, Quaternion, UnitQuaternion, Vector3};

use crate::attitude::{Quat, canonical, compose};

/// One matched star: where the tracker saw it and where the catalog has it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StarObservation {
    /// Measured unit vector in the body frame.
    pub body: Vector3<f64>,
    /// Catalog unit vector in the inertial frame (J2000).
    pub reference: Vector3<f64>,
    /// 1-sigma of the measured direction about each axis perpendicular to it, rad (> 0).
    pub sigma_rad: f64,
}

/// Why an attitude cannot be determined from a frame's stars.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum QuestError {
    /// Fewer than two usable stars: one direction leaves the rotation about it free.
    #[error("too few stars: {usable} usable, at least 2 needed")]
    TooFewStars {
        /// Stars with finite unit vectors and a positive sigma.
        usable: usize,
    },
    /// The stars are (nearly) collinear: the rotation about their common direction is free.
    #[error(
        "degenerate star geometry: the stars are collinear (information condition {condition:e})"
    )]
    Degenerate {
        /// Smallest over largest eigenvalue of the attitude information matrix.
        condition: f64,
    },
}

/// An attitude from star vectors with its uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StarAttitude {
    /// The attitude (inertial → body).
    pub attitude: Quat,
    /// Body-frame attitude error covariance, rad².
    pub covariance: Matrix3<f64>,
    /// Per-axis 1-sigma about body x, y, z, rad (square roots of the diagonal).
    pub sigma_rad: Vector3<f64>,
    /// Stars used.
    pub stars: usize,
    /// Wahba's loss at the solution with normalised weights, `1 − λ_max` (≈ residual²).
    pub loss: f64,
}

/// Directions off unit norm by more than this are not used (telemetry carries ~1e-9).
const UNIT_TOLERANCE: f64 = 1e-6;

/// Smallest condition of the information matrix that still fixes all three axes: below it a
/// frame's stars are collinear to within ~1e-6 rad and the attitude about them is unknown.
const MIN_CONDITION: f64 = 1e-12;

fn usable(obs: &[StarObservation]) -> Vec<StarObservation> {
    obs.iter()
        .filter(|o| {
            o.sigma_rad.is_finite()
                && o.sigma_rad > 0.0
                && o.body
                    .iter()
                    .chain(o.reference.iter())
                    .all(|v| v.is_finite())
                && (o.body.norm() - 1.0).abs() < UNIT_TOLERANCE
                && (o.reference.norm() - 1.0).abs() < UNIT_TOLERANCE
        })
        .map(|o| StarObservation {
            body: o.body.normalize(),
            reference: o.reference.normalize(),
            ..*o
        })
        .collect()
}

/// Normalised weights `a_i ∝ σ_i⁻²`, `Σ a_i = 1`.
fn weights(obs: &[StarObservation]) -> Vec<f64> {
    let w: Vec<f64> = obs.iter().map(|o| o.sigma_rad.powi(-2)).collect();
    let total: f64 = w.iter().sum();
    w.into_iter().map(|x| x / total).collect()
}

/// The attitude profile matrix `B = Σ a_i b_i r_iᵀ`.
fn profile(obs: &[StarObservation], a: &[f64]) -> Matrix3<f64> {
    obs.iter()
        .zip(a)
        .map(|(o, w)| o.body * o.reference.transpose() * *w)
        .sum()
}

fn z_of(b: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        b[(1, 2)] - b[(2, 1)],
        b[(2, 0)] - b[(0, 2)],
        b[(0, 1)] - b[(1, 0)],
    )
}

/// The covariance of the attitude from `obs` (used stars only), or why there is none.
fn covariance(obs: &[StarObservation]) -> Result<Matrix3<f64>, QuestError> {
    let info: Matrix3<f64> = obs
        .iter()
        .map(|o| (Matrix3::identity() - o.body * o.body.transpose()) * o.sigma_rad.powi(-2))
        .sum();
    let e = info.symmetric_eigenvalues();
    let (lo, hi) = (e.min(), e.max());
    let condition = if hi > 0.0 { lo / hi } else { 0.0 };
    if condition.is_nan() || condition <= MIN_CONDITION {
        return Err(QuestError::Degenerate { condition });
    }
    info.try_inverse()
        .map(|p| (p + p.transpose()) * 0.5)
        .ok_or(QuestError::Degenerate { condition })
}

fn checked(obs: &[StarObservation]) -> Result<Vec<StarObservation>, QuestError> {
    let used = usable(obs);
    if used.len() < 2 {
        return Err(QuestError::TooFewStars { usable: used.len() });
    }
    Ok(used)
}

fn solution(q: Quat, used: &[StarObservation], lambda: f64) -> Result<StarAttitude, QuestError> {
    let covariance = covariance(used)?;
    Ok(StarAttitude {
        attitude: canonical(&q),
        sigma_rad: covariance.diagonal().map(f64::sqrt),
        covariance,
        stars: used.len(),
        loss: (1.0 - lambda).max(0.0),
    })
}

/// Davenport's q-method: the eigenvector of `K` of the largest eigenvalue.
pub fn q_method(obs: &[StarObservation]) -> Result<StarAttitude, QuestError> {
    let used = checked(obs)?;
    let a = weights(&used);
    let b = profile(&used, &a);
    let s = b + b.transpose();
    let sigma = b.trace();
    let z = z_of(&b);
    let mut k = Matrix4::zeros();
    k.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(s - Matrix3::identity() * sigma));
    k.fixed_view_mut::<3, 1>(0, 3).copy_from(&z);
    k.fixed_view_mut::<1, 3>(3, 0).copy_from(&z.transpose());
    k[(3, 3)] = sigma;
    let eig = k.symmetric_eigen();
    let i = eig.eigenvalues.imax();
    let v = eig.eigenvectors.column(i);
    let q = UnitQuaternion::from_quaternion(Quaternion::new(v[3], v[0], v[1], v[2]));
    solution(q, &used, eig.eigenvalues[i])
}

/// The 180° turns about body x, y, z (`A(t)` = diag with two −1), as quaternions.
fn half_turn(axis: usize) -> Quat {
    let mut v = Vector3::zeros();
    v[axis] = 1.0;
    UnitQuaternion::new_unchecked(Quaternion::from_parts(0.0, v))
}

/// QUEST on weights `a` and references turned by `turn` (none, or a half turn): the
/// quaternion of the turned problem, its `λ_max` and `|γ|` (how well conditioned it was).
fn quest_core(
    used: &[StarObservation],
    a: &[f64],
    turn: Option<usize>,
) -> (Quaternion<f64>, f64, f64) {
    let turned: Vec<StarObservation> = used
        .iter()
        .map(|o| {
            let mut r = o.reference;
            if let Some(axis) = turn {
                // 180° about `axis`: the other two components change sign.
                for i in 0..3 {
                    if i != axis {
                        r[i] = -r[i];
                    }
                }
            }
            StarObservation { reference: r, ..*o }
        })
        .collect();
    let b = profile(&turned, a);
    let s = b + b.transpose();
    let sigma = b.trace();
    let z = z_of(&b);
    let kappa = {
        // The trace of the adjugate of S: the sum of its principal 2×2 minors.
        s[(1, 1)] * s[(2, 2)] - s[(1, 2)] * s[(2, 1)] + s[(0, 0)] * s[(2, 2)]
            - s[(0, 2)] * s[(2, 0)]
            + s[(0, 0)] * s[(1, 1)]
            - s[(0, 1)] * s[(1, 0)]
    };
    let delta = s.determinant();
    let zz = z.dot(&z);
    let sz = s * z;
    let ca = sigma * sigma - kappa;
    let cb = sigma * sigma + zz;
    let cc = delta + z.dot(&sz);
    let cd = sz.dot(&sz);
    // f(λ) = λ⁴ − (a + b) λ² − c λ + (a b + c σ − d); λ_max is its largest root, near Σ a_i = 1.
    let f = |l: f64| l.powi(4) - (ca + cb) * l * l - cc * l + (ca * cb + cc * sigma - cd);
    let df = |l: f64| 4.0 * l.powi(3) - 2.0 * (ca + cb) * l - cc;
    let mut lambda = 1.0;
    for _ in 0..50 {
        let d = df(lambda);
        if d == 0.0 {
            break;
        }
        let step = f(lambda) / d;
        lambda -= step;
        if step.abs() < 1e-15 {
            break;
        }
    }
    let alpha = lambda * lambda - sigma * sigma + kappa;
    let beta = lambda - sigma;
    let gamma = (lambda + sigma) * alpha - delta;
    let x = (Matrix3::identity() * alpha + s * beta + s * s) * z;
    (Quaternion::new(gamma, x.x, x.y, x.z), lambda, gamma.abs())
}

/// QUEST (Shuster & Oh 1981) with the method of sequential rotations near 180°.
pub fn quest(obs: &[StarObservation]) -> Result<StarAttitude, QuestError> {
    let used = checked(obs)?;
    let a = weights(&used);
    // |q₄| of a candidate: the conditioning of its adjugate formula (0 when both parts
    // vanished, which happens at exactly 180°).
    let q4 = |c: &(Quaternion<f64>, f64, f64)| {
        let n = c.0.norm();
        if n > 0.0 { c.2 / n } else { 0.0 }
    };
    let direct = quest_core(&used, &a, None);
    // Beyond ~168° (|q₄| < 0.1) one of the three half-turned frames is better conditioned.
    let (best, turn) = if q4(&direct) >= 0.1 {
        (direct, None)
    } else {
        [None, Some(0), Some(1), Some(2)]
            .into_iter()
            .map(|t| (quest_core(&used, &a, t), t))
            .max_by(|x, y| q4(&x.0).total_cmp(&q4(&y.0)))
            .unwrap_or((direct, None))
    };
    let (qt, lambda, _) = best;
    let qt = UnitQuaternion::from_quaternion(qt);
    // A(q) = A(q_t) A(t): the turned problem's attitude after the turn.
    let q = match turn {
        Some(axis) => compose(&qt, &half_turn(axis)),
        None => qt,
    };
    solution(q, &used, lambda)
}

/// The Wahba solution by SVD (Markley 1988), for tests: `A = U diag(1, 1, det U det V) Vᵀ`.
pub fn svd_attitude_matrix(obs: &[StarObservation]) -> Option<Matrix3<f64>> {
    let used = usable(obs);
    if used.len() < 2 {
        return None;
    }
    let a = weights(&used);
    let b = profile(&used, &a);
    // A convergence threshold far below the default: a two-star B is rank 2, and its small
    // singular pair must be resolved to round-off for A to be.
    let svd = b.try_svd(true, true, f64::MIN_POSITIVE, 1000)?;
    let (u, vt) = (svd.u?, svd.v_t?);
    let d = u.determinant() * vt.determinant();
    Some(u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::{attitude_error, attitude_matrix, rotq};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha20Rng;
    use rand_distr::{Distribution, StandardNormal};

    fn unit(rng: &mut ChaCha20Rng) -> Vector3<f64> {
        loop {
            let v = Vector3::new(
                StandardNormal.sample(rng),
                StandardNormal.sample(rng),
                StandardNormal.sample(rng),
            );
            if v.norm() > 1e-3 {
                return v.normalize();
            }
        }
    }

    /// `b` turned by a random small rotation of 1-sigma `sigma` about the two axes
    /// perpendicular to it (Shuster's model).
    fn perturb(rng: &mut ChaCha20Rng, b: &Vector3<f64>, sigma: f64) -> Vector3<f64> {
        let e1 = b.cross(&unit(rng)).normalize();
        let e2 = b.cross(&e1);
        let n1: f64 = StandardNormal.sample(rng);
        let n2: f64 = StandardNormal.sample(rng);
        (b + (e1 * n1 + e2 * n2) * sigma).normalize()
    }

    /// A random problem: `n` stars in a cone of half-angle `fov` about a random boresight, at
    /// least 0.05 rad (3°) apart (closer pairs are left out of identification), each with a
    /// centroid sigma between 10 and 30 µrad (a factor 3 between bright and faint stars).
    ///
    /// The spacing and the spread of weights bound the problem's condition: the rotation about
    /// a narrow field's boresight is fixed only by the stars' lever arms, and round-off in
    /// any solver grows with (weight spread) / (spacing²).
    fn problem(rng: &mut ChaCha20Rng, q: &Quat, n: usize, fov: f64) -> Vec<StarObservation> {
        let a = attitude_matrix(q);
        let boresight = unit(rng);
        let mut refs: Vec<Vector3<f64>> = Vec::new();
        while refs.len() < n {
            let off = unit(rng).cross(&boresight).normalize();
            let r = (rotq(&(off * rng.random_range(0.0..fov))) * boresight).normalize();
            if refs.iter().all(|p| p.angle(&r) > 0.05) {
                refs.push(r);
            }
        }
        refs.into_iter()
            .map(|r| {
                let sigma = 10f64.powf(rng.random_range(-5.0..-4.5));
                StarObservation {
                    body: perturb(rng, &(a * r), sigma),
                    reference: r,
                    sigma_rad: sigma,
                }
            })
            .collect()
    }

    fn random_attitude(rng: &mut ChaCha20Rng) -> Quat {
        rotq(&(unit(rng) * rng.random_range(0.0..std::f64::consts::PI)))
    }

    fn angle_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
        let c = ((a.transpose() * b).trace() - 1.0) / 2.0;
        // acos loses precision near 1: use the skew part's norm instead.
        let m = a.transpose() * b;
        let s = Vector3::new(
            m[(2, 1)] - m[(1, 2)],
            m[(0, 2)] - m[(2, 0)],
            m[(1, 0)] - m[(0, 1)],
        )
        .norm()
            / 2.0;
        s.atan2(c)
    }

    #[test]
    fn quest_q_method_and_svd_agree() {
        let mut rng = ChaCha20Rng::seed_from_u64(81);
        let (mut quest_q, mut svd_many, mut svd_two): (f64, f64, f64) = (0.0, 0.0, 0.0);
        for k in 0..600 {
            let q = random_attitude(&mut rng);
            let n = 2 + k % 9;
            let fov = if k % 2 == 0 { 0.15 } else { 1.5 };
            let obs = problem(&mut rng, &q, n, fov);
            let (qu, qm) = (quest(&obs).unwrap(), q_method(&obs).unwrap());
            let svd = svd_attitude_matrix(&obs).unwrap();
            quest_q = quest_q.max(attitude_error(&qu.attitude, &qm.attitude).norm());
            let e = angle_between(&attitude_matrix(&qu.attitude), &svd);
            if n == 2 {
                svd_two = svd_two.max(e);
            } else {
                svd_many = svd_many.max(e);
            }
        }
        // 1e-10 rad: round-off amplified by the problems' condition (narrow fields), far below
        // the 1e-5 rad of the star noise.
        assert!(quest_q < 1e-10, "QUEST vs q-method: {quest_q:e} rad");
        assert!(svd_many < 1e-10, "QUEST vs SVD, 3+ stars: {svd_many:e} rad");
        // A two-star B is rank 2, and nalgebra's SVD resolves its small singular pair to only
        // ~2e-10 in a narrow field (QUEST and the q-method agree to 1e-11 there): 1e-9.
        assert!(svd_two < 1e-9, "QUEST vs SVD, 2 stars: {svd_two:e} rad");
    }

    #[test]
    fn rotations_near_180_degrees_are_solved() {
        let mut rng = ChaCha20Rng::seed_from_u64(180);
        for axis in [Vector3::x(), Vector3::y(), Vector3::z(), unit(&mut rng)] {
            for angle in [std::f64::consts::PI, std::f64::consts::PI - 1e-9, 3.0] {
                let q = rotq(&(axis * angle));
                let obs = problem(&mut rng, &q, 5, 0.2);
                let svd = svd_attitude_matrix(&obs).unwrap();
                let qu = quest(&obs).unwrap();
                let e = angle_between(&attitude_matrix(&qu.attitude), &svd);
                assert!(e < 1e-10, "{angle} about {axis:?}: {e:e}");
                // Against the truth: within the star noise (≤ 30 µrad per star; the boresight
                // axis of a 0.2 rad field is ~10× weaker).
                assert!(attitude_error(&qu.attitude, &q).norm() < 2e-3);
            }
        }
    }

    #[test]
    fn two_stars_suffice_one_does_not() {
        let mut rng = ChaCha20Rng::seed_from_u64(2);
        let q = random_attitude(&mut rng);
        let obs = problem(&mut rng, &q, 2, 0.3);
        let s = quest(&obs).unwrap();
        assert_eq!(s.stars, 2);
        assert!(attitude_error(&s.attitude, &q).norm() < 2e-3);
        assert_eq!(quest(&obs[..1]), Err(QuestError::TooFewStars { usable: 1 }));
        // A star with a zero sigma or a non-unit vector is not usable.
        let mut bad = obs.clone();
        bad[1].sigma_rad = 0.0;
        assert_eq!(q_method(&bad), Err(QuestError::TooFewStars { usable: 1 }));
        // Two copies of one direction fix nothing about it.
        let mut same = obs.clone();
        same[1] = same[0];
        assert!(matches!(quest(&same), Err(QuestError::Degenerate { .. })));
    }

    #[test]
    fn covariance_is_consistent_over_a_monte_carlo() {
        // The normalised error squared eᵀ P⁻¹ e of a consistent 3-axis estimate averages 3;
        // over 4000 trials its mean has a standard error of √(6/4000) ≈ 0.04, so ±0.3 is a
        // wide margin for a correct model and a tight one for a wrong factor of 1.2 in σ.
        let mut rng = ChaCha20Rng::seed_from_u64(3);
        let trials = 4000;
        let mut sum = 0.0;
        for k in 0..trials {
            let q = random_attitude(&mut rng);
            let obs = problem(&mut rng, &q, 2 + k % 6, 0.15);
            let s = quest(&obs).unwrap();
            let e = attitude_error(&s.attitude, &q);
            let info = s.covariance.try_inverse().unwrap();
            sum += (e.transpose() * info * e)[(0, 0)];
        }
        let mean = sum / trials as f64;
        assert!((mean - 3.0).abs() < 0.3, "mean NEES {mean}");
    }

    #[test]
    fn poor_geometry_gives_large_uncertainty_about_the_boresight() {
        // Stars in a narrow field: the rotation about the boresight is weakly observed
        // (the dissertation's §2.3.3), so its sigma is much larger than the cross-boresight.
        let mut rng = ChaCha20Rng::seed_from_u64(4);
        let q = UnitQuaternion::identity();
        let obs: Vec<StarObservation> = (0..6)
            .map(|i| {
                let a = i as f64 * 1.0;
                let r = Vector3::new(0.01 * a.cos(), 0.01 * a.sin(), 1.0).normalize();
                StarObservation {
                    body: perturb(&mut rng, &r, 1e-5),
                    reference: r,
                    sigma_rad: 1e-5,
                }
            })
            .collect();
        let s = quest(&obs).unwrap();
        assert!(attitude_error(&s.attitude, &q).norm() < 1e-2);
        assert!(s.sigma_rad.z > 50.0 * s.sigma_rad.x, "{:?}", s.sigma_rad);
    }
}
