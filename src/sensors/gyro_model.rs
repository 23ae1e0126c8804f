//! The gyro error model and the one noise vocabulary (algorithms.md §2).
//!
//! `ω_m = (I + M) ω + b + η_v`, `ḃ = η_u`, with the instrument's angle output carrying angle
//! white noise per sample. The simulator draws from this model, the filters' process noise is
//! built from the same [`GyroNoise`], and the noise analysis reports the same quantities
//! (architecture.md principle 6). Config keys are the field names, in SI units.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::units::{ARCSEC, PPM};

/// The gyro's random noise, by its three named quantities (SI units).
///
/// These are the config keys everywhere: scenario files (`[gyro.noise]`), filter tuning and the
/// output of `padstream noise`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GyroNoise {
    /// Angle white noise Q (σ_awn), rad per output sample: white noise on the angle readout,
    /// not accumulated. Allan signature of the rate: `σ(τ) = √3 Q / τ`.
    pub angle_white_noise: f64,
    /// Angle random walk N (σ_v), rad/s^½: white noise on the rate. `σ(τ) = N / √τ`.
    pub angle_random_walk: f64,
    /// Rate random walk K (σ_u), rad/s^{3/2}: white noise on the bias derivative.
    /// `σ(τ) = K √(τ/3)`.
    pub rate_random_walk: f64,
}

impl GyroNoise {
    /// The dissertation's Table 6.1 random noise (decoded in algorithms.md §2).
    pub const TABLE_6_1: GyroNoise = GyroNoise {
        angle_white_noise: 6.45e-8,
        angle_random_walk: 2.424e-7,
        rate_random_walk: 7.733e-9,
    };

    /// Rate random walk of the ICESat HRG per the GLAS attitude ATBD, rad/s^{3/2}: 1/50 of the
    /// dissertation's Table 6.1 value (Foundation issue).
    pub const HRG_RATE_RANDOM_WALK: f64 = 1.547e-10;

    /// The overlapping Allan deviation of the rate (rad/s) that this noise produces at
    /// averaging time `tau_s`: `σ²(τ) = 3Q²/τ² + N²/τ + K²τ/3` (algorithms.md §9).
    pub fn rate_allan_deviation(&self, tau_s: f64) -> f64 {
        let q = self.angle_white_noise;
        let n = self.angle_random_walk;
        let k = self.rate_random_walk;
        (3.0 * q * q / (tau_s * tau_s) + n * n / tau_s + k * k * tau_s / 3.0).sqrt()
    }
}

/// The gyro's systematic errors: bias, three scale factors, six misalignments.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroCalibration {
    /// Initial (constant part of the) bias b, rad/s, body frame.
    pub bias: Vector3<f64>,
    /// Scale factor errors `[kx, ky, kz]`, dimensionless (1000 ppm = 1e-3).
    pub scale_factor: Vector3<f64>,
    /// Misalignments `[mxy, mxz, myx, myz, mzx, mzy]`, dimensionless; `mij` couples the true
    /// rate about axis j into the measurement of axis i.
    pub misalignment: [f64; 6],
}

impl Default for GyroCalibration {
    fn default() -> Self {
        GyroCalibration {
            bias: Vector3::zeros(),
            scale_factor: Vector3::zeros(),
            misalignment: [0.0; 6],
        }
    }
}

impl GyroCalibration {
    /// Table 6.1 of the dissertation (algorithms.md §2), scale factors and misalignments
    /// multiplied by `factor` (×10 in the high-slew cases, ×2 in the RTW case).
    pub fn table_6_1(factor: f64) -> GyroCalibration {
        let m = 1000.0 * PPM * factor;
        GyroCalibration {
            bias: Vector3::new(0.03962, 0.05345, 0.00328) * ARCSEC,
            scale_factor: Vector3::new(m, m, m),
            misalignment: [m, -m, m, -m, m, -m],
        }
    }

    /// `M = [[kx, mxy, mxz], [myx, ky, myz], [mzx, mzy, kz]]`.
    pub fn matrix(&self) -> Matrix3<f64> {
        let k = &self.scale_factor;
        let [mxy, mxz, myx, myz, mzx, mzy] = self.misalignment;
        Matrix3::new(k.x, mxy, mxz, myx, k.y, myz, mzx, mzy, k.z)
    }

    /// The deterministic part of the measured angle increment over an interval of `dt_s`
    /// seconds with true increment `dtheta` (rad) and constant bias `bias` (rad/s):
    /// `(I + M) dθ + b Δt`.
    pub fn measure_increment(
        &self,
        dtheta: &Vector3<f64>,
        bias: &Vector3<f64>,
        dt_s: f64,
    ) -> Vector3<f64> {
        (Matrix3::identity() + self.matrix()) * dtheta + bias * dt_s
    }

    /// The inverse model: the true increment from a measured one, `(I + M)⁻¹ (dθ_m − b Δt)`.
    /// `None` if `I + M` is singular (no physical gyro; scenario validation prevents it).
    pub fn correct_increment(
        &self,
        measured: &Vector3<f64>,
        bias: &Vector3<f64>,
        dt_s: f64,
    ) -> Option<Vector3<f64>> {
        let a = Matrix3::identity() + self.matrix();
        a.lu().solve(&(measured - bias * dt_s))
    }

    /// The filter's target for `M`: the `(I − M̂)` correction model converges to
    /// `M* = I − (I + M)⁻¹ ≈ M − M²`, not to `M` (algorithms.md §4).
    pub fn filter_target(&self) -> Option<Matrix3<f64>> {
        (Matrix3::identity() + self.matrix())
            .try_inverse()
            .map(|inv| Matrix3::identity() - inv)
    }
}

/// The nine calibration terms of a 3×3 matrix `M`, in the order of the scenario files and
/// reports: `[kx, ky, kz, mxy, mxz, myx, myz, mzx, mzy]`.
pub fn calibration_terms(m: &Matrix3<f64>) -> [f64; 9] {
    [
        m[(0, 0)],
        m[(1, 1)],
        m[(2, 2)],
        m[(0, 1)],
        m[(0, 2)],
        m[(1, 0)],
        m[(1, 2)],
        m[(2, 0)],
        m[(2, 1)],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn misalignment_layout() {
        let c = GyroCalibration {
            bias: Vector3::zeros(),
            scale_factor: Vector3::new(1.0, 2.0, 3.0),
            misalignment: [12.0, 13.0, 21.0, 23.0, 31.0, 32.0],
        };
        let m = c.matrix();
        assert_eq!(m[(0, 1)], 12.0);
        assert_eq!(m[(0, 2)], 13.0);
        assert_eq!(m[(1, 0)], 21.0);
        assert_eq!(m[(1, 2)], 23.0);
        assert_eq!(m[(2, 0)], 31.0);
        assert_eq!(m[(2, 1)], 32.0);
        assert_eq!(m.diagonal(), Vector3::new(1.0, 2.0, 3.0));
    }

    fn calibration(scale: [f64; 3], misalignment: [f64; 6]) -> GyroCalibration {
        GyroCalibration {
            bias: Vector3::zeros(),
            scale_factor: Vector3::from(scale),
            misalignment,
        }
    }

    /// One error term at a time, against numbers worked by hand, so that the forward and the
    /// inverse model are each pinned on their own (not only against each other). Factors are
    /// powers of two, so every product is exact and the comparisons are equalities.
    #[test]
    fn each_error_term_alone_by_hand() {
        let zero = Vector3::zeros();
        // Bias only: dθ_m = dθ + b Δt; 0.5 rad/s over 0.25 s is 0.125 rad.
        let c = GyroCalibration::default();
        let b = Vector3::new(0.5, -0.25, 2.0);
        let dtheta = Vector3::new(0.125, 0.25, -0.375);
        let m = Vector3::new(0.25, 0.1875, 0.125);
        assert_eq!(c.measure_increment(&dtheta, &b, 0.25), m);
        assert_eq!(c.correct_increment(&m, &b, 0.25), Some(dtheta));
        // Scale factors only: kx = +½ reads 1.5×, ky = −½ reads 0.5×, kz = 1 reads 2×.
        let c = calibration([0.5, -0.5, 1.0], [0.0; 6]);
        let dtheta = Vector3::new(0.25, 0.5, -0.125);
        let m = Vector3::new(0.375, 0.25, -0.25);
        assert_eq!(c.measure_increment(&dtheta, &zero, 0.1), m);
        assert_eq!(c.correct_increment(&m, &zero, 0.1), Some(dtheta));
        // One misalignment: mxy = ½ puts half the y rotation into the x reading.
        let c = calibration([0.0; 3], [0.5, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let dtheta = Vector3::new(0.0, 2.0, 0.0);
        assert_eq!(
            c.measure_increment(&dtheta, &zero, 0.1),
            Vector3::new(1.0, 2.0, 0.0)
        );
        assert_eq!(
            c.correct_increment(&Vector3::new(1.0, 2.0, 0.0), &zero, 0.1),
            Some(dtheta)
        );
        // mzx = −¼: a rotation about x reads a quarter of it, negated, on z.
        let c = calibration([0.0; 3], [0.0, 0.0, 0.0, 0.0, -0.25, 0.0]);
        assert_eq!(
            c.measure_increment(&Vector3::new(4.0, 0.0, 0.0), &zero, 0.1),
            Vector3::new(4.0, 0.0, -1.0)
        );
        // kx = 1 with mxy = 1: I + M = [[2, 1, 0], [0, 1, 0], [0, 0, 1]], whose inverse is
        // [[½, −½, 0], [0, 1, 0], [0, 0, 1]]; with b = (1, 0, 0) rad/s over 1 s,
        // (4, 2, 5) − (1, 0, 0) = (3, 2, 5) ↦ (½, 2, 5).
        let c = calibration([1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let b = Vector3::new(1.0, 0.0, 0.0);
        assert_eq!(
            c.correct_increment(&Vector3::new(4.0, 2.0, 5.0), &b, 1.0),
            Some(Vector3::new(0.5, 2.0, 5.0))
        );
        // A singular I + M (kx = −1: the x gyro reads nothing) has no inverse model.
        let c = calibration([-1.0, 0.0, 0.0], [0.0; 6]);
        assert_eq!(
            c.correct_increment(&Vector3::new(0.0, 1.0, 1.0), &zero, 0.1),
            None
        );
    }

    #[test]
    fn inverse_model_recovers_truth() {
        let c = GyroCalibration::table_6_1(10.0);
        let dtheta = Vector3::new(1e-4, -3e-5, 1.1e-4);
        let meas = c.measure_increment(&dtheta, &c.bias, 0.1);
        let back = c.correct_increment(&meas, &c.bias, 0.1).unwrap();
        assert!((back - dtheta).norm() < 1e-18);
    }

    #[test]
    fn filter_target_is_m_minus_m_squared_to_third_order() {
        let c = GyroCalibration::table_6_1(10.0);
        let m = c.matrix();
        let target = c.filter_target().unwrap();
        // M* = M − M² + M³ − …, so the remainder is bounded by |M|³ / (1 − |M|) (Frobenius).
        let f = m.norm();
        let remainder = (target - (m - m * m)).norm();
        assert!(remainder <= f.powi(3) / (1.0 - f), "{remainder} vs {f}");
        assert!(remainder > 0.1 * f.powi(3), "the test must see the M³ term");
    }

    #[test]
    fn allan_signatures() {
        let n = GyroNoise {
            angle_random_walk: 2.0e-7,
            ..GyroNoise::default()
        };
        assert!((n.rate_allan_deviation(4.0) - 1.0e-7).abs() < 1e-20);
        let k = GyroNoise {
            rate_random_walk: 3.0e-9,
            ..GyroNoise::default()
        };
        assert!((k.rate_allan_deviation(3.0) - 3.0e-9).abs() < 1e-22);
    }
}
