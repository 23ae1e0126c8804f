//! Attitude conventions: quaternion product, propagation, attitude error, `A(q)`.
//!
//! padstream's quaternion is the attitude quaternion of Lefferts–Markley–Shuster and Markley &
//! Crassidis (algorithms.md §1): `q = [e sin(φ/2), cos(φ/2)]`, scalar last, with attitude matrix
//! `A(q)` mapping inertial (J2000/ICRF) coordinates to body coordinates,
//! `v_body = A(q) v_inertial`. It is stored in nalgebra's [`UnitQuaternion`]; read as a Hamilton
//! quaternion, the same four numbers rotate body coordinates into inertial ones
//! (`v_inertial = q * v_body`). Two identities follow, and every function here is one of them:
//!
//! - Shuster's product `p ⊗ q` (with `A(p ⊗ q) = A(p) A(q)`) is nalgebra's `q * p`;
//! - `A(q)` is the transpose of nalgebra's rotation matrix of `q`.
//!
//! Body-frame angle increments therefore act on the right in nalgebra:
//! `q_{k+1} = rotq(φ) ⊗ q_k = q_k * Exp(φ)`.

use nalgebra::{Matrix3, Unit, UnitQuaternion, Vector3};

/// An attitude: `A(q)` maps inertial to body (see the module documentation).
pub type Quat = UnitQuaternion<f64>;

/// A body axis, as used by scenario files and reports (x = roll, y = pitch, z = yaw).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// Body x (roll).
    X,
    /// Body y (pitch).
    Y,
    /// Body z (yaw; the star-tracker boresight and the orbit-rate axis in the simulator).
    Z,
}

impl Axis {
    /// The unit vector of this axis.
    pub fn unit(self) -> Vector3<f64> {
        match self {
            Axis::X => Vector3::x(),
            Axis::Y => Vector3::y(),
            Axis::Z => Vector3::z(),
        }
    }
}

/// The cross-product matrix `[v×]`, so that `[v×] w = v × w`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// `A(q) = (q4² − |qv|²) I + 2 qv qvᵀ − 2 q4 [qv×]`, inertial → body (algorithms.md §1).
///
/// Written out rather than taken from nalgebra so that the tests can pin nalgebra's matrix
/// against the published formula.
pub fn attitude_matrix(q: &Quat) -> Matrix3<f64> {
    let qv = q.imag();
    let q4 = q.w;
    Matrix3::identity() * (q4 * q4 - qv.norm_squared()) + qv * qv.transpose() * 2.0
        - skew(&qv) * (2.0 * q4)
}

/// Shuster's quaternion product `p ⊗ q`, with `A(p ⊗ q) = A(p) A(q)`: first `q`, then `p`.
pub fn compose(p: &Quat, q: &Quat) -> Quat {
    q * p
}

/// `rotq(φ) = [sin(|φ|/2) φ/|φ|, cos(|φ|/2)]`: the attitude change of a body-frame rotation
/// vector `φ` (rad). `A(rotq(φ))` is the passive rotation by `|φ|` about `φ`.
pub fn rotq(phi: &Vector3<f64>) -> Quat {
    UnitQuaternion::from_scaled_axis(*phi)
}

/// The attitude `A = R_axis(angle)` of a single passive rotation about a body axis, e.g.
/// `R3(Ω) = [[cos Ω, sin Ω, 0], [−sin Ω, cos Ω, 0], [0, 0, 1]]` for `Axis::Z`.
pub fn elementary(axis: Axis, angle_rad: f64) -> Quat {
    UnitQuaternion::from_axis_angle(&Unit::new_unchecked(axis.unit()), angle_rad)
}

/// Propagates an attitude over one gyro interval with the body-frame angle increment
/// `dtheta = ω Δt` (rad): `q_{k+1} = rotq(dtheta) ⊗ q_k` (algorithms.md §1). The product is
/// renormalised: products of unit quaternions drift off unit norm by round-off (3e-14 over ten
/// minutes of 10 Hz steps was seen), and the product files promise unit quaternions.
pub fn propagate(q: &Quat, dtheta: &Vector3<f64>) -> Quat {
    UnitQuaternion::new_normalize((q * rotq(dtheta)).into_inner())
}

/// The body-frame attitude error of `q_est` relative to `q_true`: the rotation vector (rad) of
/// `δq = q_true ⊗ q_est⁻¹`, taken with `δq4 ≥ 0`, so that `q_true = rotq(e) ⊗ q_est` exactly.
/// For small errors this equals `2 vec(δq)` (see [`small_angle_error`]).
pub fn attitude_error(q_est: &Quat, q_true: &Quat) -> Vector3<f64> {
    canonical(&(q_est.inverse() * q_true)).scaled_axis()
}

/// `2 vec(p ⊗ q̂⁻¹)` with the sign making the scalar part ≥ 0: the small-angle error of `q_hat`
/// relative to `p`, in the body frame (rad). This is the EKF's star measurement residual
/// (algorithms.md §4); it differs from [`attitude_error`] by O(|e|³).
pub fn small_angle_error(q_hat: &Quat, p: &Quat) -> Vector3<f64> {
    canonical(&(q_hat.inverse() * p)).imag() * 2.0
}

/// The same attitude with a non-negative scalar part (`q` and `−q` are one attitude).
pub fn canonical(q: &Quat) -> Quat {
    if q.w < 0.0 {
        UnitQuaternion::new_unchecked(-q.into_inner())
    } else {
        *q
    }
}

/// The wire form `[x, y, z, w]` (scalar last, canonical `w >= 0`).
pub fn to_wire(q: &Quat) -> [f64; 4] {
    let c = canonical(q);
    [c.i, c.j, c.k, c.w]
}

/// Why four numbers are not an attitude quaternion (the bus contract's own error, so files and
/// messages report alike).
pub use padstream_messages::wire::QuaternionError;

/// Reads the wire form `[x, y, z, w]`. A norm within `tolerance` of 1 is renormalised (files
/// carry ~16 digits, so round-off alone leaves ~1e-15); anything else is rejected, never fixed.
pub fn from_wire(xyzw: [f64; 4], tolerance: f64) -> Result<Quat, QuaternionError> {
    for (index, &value) in xyzw.iter().enumerate() {
        if !value.is_finite() {
            return Err(QuaternionError::NotFinite { index, value });
        }
    }
    let q = nalgebra::Quaternion::new(xyzw[3], xyzw[0], xyzw[1], xyzw[2]);
    let norm = q.norm();
    if (norm - 1.0).abs() > tolerance {
        return Err(QuaternionError::NotUnit { norm });
    }
    // Keep the bits of numbers that are unit to round-off, so files round-trip exactly.
    let unit = if (norm - 1.0).abs() <= 4.0 * f64::EPSILON {
        UnitQuaternion::new_unchecked(q)
    } else {
        UnitQuaternion::from_quaternion(q)
    };
    Ok(canonical(&unit))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::units::ARCSEC;
    use std::f64::consts::FRAC_PI_2;

    fn sample_quats() -> Vec<Quat> {
        vec![
            Quat::identity(),
            rotq(&Vector3::new(0.3, -1.2, 2.0)),
            rotq(&Vector3::new(-2.9, 0.1, 0.4)),
            elementary(Axis::Z, 1.0) * elementary(Axis::X, 1.64) * elementary(Axis::Z, -0.7),
        ]
    }

    #[test]
    fn quarter_turn_about_z_at_constant_rate() {
        // 90° about body z in 100 s at 10 Hz: 1000 increments of 0.9 mrad-ish each.
        let steps = 1000;
        let dtheta = Vector3::new(0.0, 0.0, FRAC_PI_2 / steps as f64);
        let mut q = Quat::identity();
        for _ in 0..steps {
            q = propagate(&q, &dtheta);
        }
        let w = to_wire(&q);
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let expected = [0.0, 0.0, s, s];
        for i in 0..4 {
            // 1000 products accumulate ~1e-13 of round-off.
            assert!((w[i] - expected[i]).abs() < 1e-12, "{w:?}");
        }
        // The body turned +90° about z, so an inertial x vector is seen along body −y...
        let v_body = attitude_matrix(&q) * Vector3::x();
        assert!(
            (v_body - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12,
            "{v_body}"
        );
        // ...and the body x axis points along inertial +y (the Hamilton reading of the numbers).
        let x_inertial = q * Vector3::x();
        assert!((x_inertial - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn attitude_matrix_is_transpose_of_nalgebra_rotation() {
        for q in sample_quats() {
            let a = attitude_matrix(&q);
            let r = q.to_rotation_matrix().into_inner();
            assert!((a - r.transpose()).norm() < 1e-15);
        }
    }

    #[test]
    fn elementary_rotation_matches_r3() {
        let (s, c) = 0.7_f64.sin_cos();
        let r3 = Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0);
        assert!((attitude_matrix(&elementary(Axis::Z, 0.7)) - r3).norm() < 1e-15);
    }

    #[test]
    fn shuster_product_composes_attitude_matrices() {
        let qs = sample_quats();
        for p in &qs {
            for q in &qs {
                let lhs = attitude_matrix(&compose(p, q));
                let rhs = attitude_matrix(p) * attitude_matrix(q);
                assert!((lhs - rhs).norm() < 1e-14);
            }
        }
        // Spell out the published product for one pair, component by component.
        let (p, q) = (qs[1], qs[2]);
        let (pv, qv) = (p.imag(), q.imag());
        let vec = pv * q.w + qv * p.w - pv.cross(&qv);
        let scalar = p.w * q.w - pv.dot(&qv);
        let r = compose(&p, &q);
        assert!((r.imag() - vec).norm() < 1e-15 && (r.w - scalar).abs() < 1e-15);
    }

    #[test]
    fn error_of_a_known_small_rotation() {
        let delta = Vector3::new(2.0, -3.0, 10.0) * ARCSEC;
        for q_est in sample_quats() {
            let q_true = compose(&rotq(&delta), &q_est);
            let e = attitude_error(&q_est, &q_true);
            assert!((e - delta).norm() < 1e-15, "{e}");
            // The small-angle form differs by O(|δ|³) ≈ 1e-13 rad here.
            assert!((small_angle_error(&q_est, &q_true) - delta).norm() < 1e-12);
            // A(q_true) ≈ (I − [δθ×]) A(q_est) to second order.
            let approx = (Matrix3::identity() - skew(&e)) * attitude_matrix(&q_est);
            assert!((approx - attitude_matrix(&q_true)).norm() < 1e-8);
            // The sign of q does not change the error.
            let neg = UnitQuaternion::new_unchecked(-q_true.into_inner());
            assert!((attitude_error(&q_est, &neg) - delta).norm() < 1e-15);
        }
    }

    #[test]
    fn wire_round_trip_and_rejection() {
        for q in sample_quats() {
            let back = from_wire(to_wire(&q), 1e-9).unwrap();
            assert!(attitude_error(&q, &back).norm() < 1e-15);
            assert!(to_wire(&q)[3] >= 0.0);
        }
        assert!(matches!(
            from_wire([0.0, 0.0, 0.0, 1.1], 1e-6),
            Err(QuaternionError::NotUnit { .. })
        ));
        assert!(matches!(
            from_wire([0.0, f64::NAN, 0.0, 1.0], 1e-6),
            Err(QuaternionError::NotFinite { index: 1, .. })
        ));
    }

    #[test]
    fn propagation_round_trip() {
        let q0 = sample_quats()[3];
        let phi = Vector3::new(1e-3, -2e-3, 5e-4);
        let back = propagate(&propagate(&q0, &phi), &-phi);
        assert!(attitude_error(&q0, &back).norm() < 1e-15);
        // Propagation by φ produces exactly the error φ.
        assert!((attitude_error(&q0, &propagate(&q0, &phi)) - phi).norm() < 1e-15);
    }
}
