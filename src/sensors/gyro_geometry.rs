//! Gyro geometry: a package of 3 or 4 single-axis gyros on skewed input axes, combined to a
//! body-frame angle increment by least squares.
//!
//! The ICESat gyro package is four hemispherical resonator gyros on skewed axes, three used at a
//! time (the dissertation, §3.1). Each gyro measures the projection of the body rotation on its
//! unit input axis `h_i` (body frame): `m_i = h_iᵀ Δθ + noise`. With the used gyros' axes as the
//! rows of `H`, the least-squares body increment is `Δθ = (HᵀH)⁻¹ Hᵀ m`. With three gyros this
//! is the exact inverse; with four the redundancy averages the noise. A gyro flagged failed or
//! excluded drops out; with fewer than three usable axes (or three coplanar ones) the sample has
//! no body increment and is flagged invalid.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use padstream_messages::GyroStatus;

use crate::telemetry::GyroSample;
use crate::time::MissionTime;

/// The input axes of a gyro package, unit vectors in the body frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Mounting {
    axes: Vec<Vector3<f64>>,
}

/// Why a mounting or a sample cannot give a body increment.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    /// A package needs 3 or 4 axes.
    #[error("{0} gyro axes: a package has 3 or 4")]
    AxisCount(usize),
    /// An axis that is not a finite unit vector.
    #[error("gyro axis {index} is not a unit vector (norm {norm})")]
    NotUnit {
        /// Which axis.
        index: usize,
        /// Its norm.
        norm: f64,
    },
    /// The usable axes do not span the body frame.
    #[error("the usable gyro axes {used:?} do not span three dimensions")]
    Rank {
        /// Indices of the usable gyros.
        used: Vec<usize>,
    },
    /// A sample with another number of measurements than the package has gyros.
    #[error("{got} measurements for {want} gyros")]
    Width {
        /// Measurements given.
        got: usize,
        /// Gyros in the package.
        want: usize,
    },
}

/// The smallest |det HᵀH| (unit axes) of a usable set: below it the axes are coplanar to within
/// ~1e-3 rad and one body axis would be measured with ~1000 times the noise.
const MIN_GRAMIAN: f64 = 1e-6;

impl Mounting {
    /// A package with these input axes (body frame; normalised to within 1e-9).
    pub fn new(axes: Vec<Vector3<f64>>) -> Result<Mounting, GeometryError> {
        if !(3..=4).contains(&axes.len()) {
            return Err(GeometryError::AxisCount(axes.len()));
        }
        for (index, a) in axes.iter().enumerate() {
            let norm = a.norm();
            if !norm.is_finite() || (norm - 1.0).abs() > 1e-9 {
                return Err(GeometryError::NotUnit { index, norm });
            }
        }
        let m = Mounting {
            axes: axes.into_iter().map(|a| a.normalize()).collect(),
        };
        let all: Vec<usize> = (0..m.axes.len()).collect();
        m.solver(&all)?;
        Ok(m)
    }

    /// Three orthogonal gyros on body x, y, z.
    pub fn orthogonal() -> Mounting {
        Mounting {
            axes: vec![Vector3::x(), Vector3::y(), Vector3::z()],
        }
    }

    /// An ICESat-like package: four gyros on the edges of a pyramid about body x, each input
    /// axis 54.7356° (`acos(1/√3)`) from it, 90° apart around it, so any three span the body
    /// frame and all four measure every axis equally.
    pub fn skewed_four() -> Mounting {
        let c = 1.0 / 3f64.sqrt();
        let s = (2.0f64 / 3.0).sqrt();
        let axes = (0..4)
            .map(|k| {
                let phi = std::f64::consts::FRAC_PI_2 * k as f64;
                Vector3::new(c, s * phi.cos(), s * phi.sin())
            })
            .collect();
        Mounting { axes }
    }

    /// The input axes.
    pub fn axes(&self) -> &[Vector3<f64>] {
        &self.axes
    }

    /// `(HᵀH)⁻¹ Hᵀ` of the gyros `used`.
    fn solver(&self, used: &[usize]) -> Result<DMatrix<f64>, GeometryError> {
        let rank = || GeometryError::Rank {
            used: used.to_vec(),
        };
        if used.len() < 3 {
            return Err(rank());
        }
        let h = DMatrix::from_fn(used.len(), 3, |r, c| self.axes[used[r]][c]);
        let hth: Matrix3<f64> = {
            let m = h.transpose() * &h;
            Matrix3::from_fn(|r, c| m[(r, c)])
        };
        if hth.determinant().abs() < MIN_GRAMIAN {
            return Err(rank());
        }
        let inv = hth.try_inverse().ok_or_else(rank)?;
        let inv = DMatrix::from_fn(3, 3, |r, c| inv[(r, c)]);
        Ok(inv * h.transpose())
    }

    /// The body increment of one sample: `measured[i]` is gyro `i`'s angle increment (rad) or
    /// `None` if it is failed or excluded.
    pub fn combine(&self, measured: &[Option<f64>]) -> Result<Combined, GeometryError> {
        if measured.len() != self.axes.len() {
            return Err(GeometryError::Width {
                got: measured.len(),
                want: self.axes.len(),
            });
        }
        let used: Vec<usize> = (0..measured.len())
            .filter(|&i| measured[i].is_some_and(f64::is_finite))
            .collect();
        let solver = self.solver(&used)?;
        let m = DVector::from_iterator(used.len(), used.iter().filter_map(|&i| measured[i]));
        let d = solver * m;
        // The noise gain per body axis: sqrt(diag((HᵀH)⁻¹)) for unit-variance gyros.
        let h = DMatrix::from_fn(used.len(), 3, |r, c| self.axes[used[r]][c]);
        let cov = (h.transpose() * &h)
            .try_inverse()
            .unwrap_or_else(|| DMatrix::zeros(3, 3));
        Ok(Combined {
            dtheta: Vector3::new(d[0], d[1], d[2]),
            used: used.iter().fold(0u8, |mask, &i| mask | (1 << i)),
            noise_gain: Vector3::new(cov[(0, 0)], cov[(1, 1)], cov[(2, 2)]).map(f64::sqrt),
        })
    }

    /// What each gyro measures of a body increment (no noise): `H Δθ`.
    pub fn project(&self, dtheta: &Vector3<f64>) -> Vec<f64> {
        self.axes.iter().map(|a| a.dot(dtheta)).collect()
    }
}

/// One sample's body-frame increment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Combined {
    /// The least-squares angle increment about body x, y, z, rad.
    pub dtheta: Vector3<f64>,
    /// Bit `i` set: gyro `i` was used.
    pub used: u8,
    /// Per body axis, the 1-sigma of `dtheta` for gyros of unit 1-sigma.
    pub noise_gain: Vector3<f64>,
}

/// One sample of a gyro package: each gyro's angle increment over `[time, time + interval]`.
#[derive(Debug, Clone, PartialEq)]
pub struct AxesSample {
    /// Start of the interval (mission time).
    pub time: MissionTime,
    /// Per-stream sequence number.
    pub seq: u64,
    /// Length of the interval, ns.
    pub interval_ns: i64,
    /// Each gyro's measured angle increment about its input axis, rad.
    pub increments_rad: Vec<f64>,
    /// Each gyro's status: an `invalid` gyro (failed, or excluded by command) is not used.
    pub status: Vec<GyroStatus>,
}

impl Mounting {
    /// The body-frame sample of a package sample, and the gyros it used (bit mask): the
    /// least-squares increment of the valid gyros, or, with fewer than three spanning the body
    /// frame, a sample flagged `invalid` with a zero increment (the filter coasts over it).
    /// The simulator and the file reader both convert through here.
    pub fn body_sample(&self, s: &AxesSample) -> (GyroSample, u8) {
        let measured: Vec<Option<f64>> = s
            .increments_rad
            .iter()
            .zip(&s.status)
            .map(|(m, st)| (*st == GyroStatus::Valid).then_some(*m))
            .collect();
        let valid = measured
            .iter()
            .enumerate()
            .filter(|(_, m)| m.is_some_and(f64::is_finite))
            .fold(0u8, |mask, (i, _)| mask | (1 << i));
        let (angle_increment_rad, status) = match self.combine(&measured) {
            Ok(c) => (c.dtheta, GyroStatus::Valid),
            Err(_) => (Vector3::zeros(), GyroStatus::Invalid),
        };
        (
            GyroSample {
                time: s.time,
                seq: s.seq,
                interval_ns: s.interval_ns,
                angle_increment_rad,
                status,
            },
            valid,
        )
    }
}

impl std::fmt::Display for AxisSwitch {
    /// `t = 2900.000 s: gyros 1 2 3 4 → 1 2 3`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let list = |mask: u8| {
            (0..8)
                .filter(|i| mask & (1 << i) != 0)
                .map(|i| (i + 1).to_string())
                .collect::<Vec<_>>()
                .join(" ")
        };
        write!(
            f,
            "t = {:.3} s: gyros {} → {}",
            self.time_ns as f64 * 1e-9,
            list(self.from),
            list(self.to)
        )
    }
}

/// A change of the gyros in use, as reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct AxisSwitch {
    /// The first sample (mission time, ns) with the new set.
    pub time_ns: i64,
    /// The gyros used before (bit mask).
    pub from: u8,
    /// The gyros used from `time_ns` on.
    pub to: u8,
}

/// Follows the set of gyros in use over a stream and reports each change.
#[derive(Debug, Clone, Default)]
pub struct SwitchLog {
    current: Option<u8>,
    /// Every change so far.
    pub switches: Vec<AxisSwitch>,
}

impl SwitchLog {
    /// Notes the set used at `time_ns`; returns the switch if the set changed.
    pub fn note(&mut self, time_ns: i64, used: u8) -> Option<AxisSwitch> {
        let prev = self.current.replace(used);
        match prev {
            Some(from) if from != used => {
                let s = AxisSwitch {
                    time_ns,
                    from,
                    to: used,
                };
                self.switches.push(s);
                Some(s)
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha20Rng;
    use rand_distr::{Distribution, Normal};

    #[test]
    fn any_three_of_the_skewed_four_span_the_body_frame() {
        let m = Mounting::skewed_four();
        for a in m.axes() {
            assert!((a.norm() - 1.0).abs() < 1e-15);
            assert!((a.x - 1.0 / 3f64.sqrt()).abs() < 1e-15);
        }
        let d = Vector3::new(1e-4, -2e-5, 3e-6);
        for skip in 0..4 {
            let mut m_i: Vec<Option<f64>> = m.project(&d).into_iter().map(Some).collect();
            m_i[skip] = None;
            let c = m.combine(&m_i).unwrap();
            assert!((c.dtheta - d).norm() < 1e-18, "without gyro {skip}");
            assert_eq!(c.used, 0b1111 & !(1 << skip));
        }
        // Two left: no body increment.
        let two = [Some(1.0), None, Some(1.0), None];
        assert!(matches!(m.combine(&two), Err(GeometryError::Rank { .. })));
        assert!(matches!(
            m.combine(&[Some(1.0); 3]),
            Err(GeometryError::Width { got: 3, want: 4 })
        ));
    }

    #[test]
    fn bad_mountings_are_refused() {
        assert_eq!(
            Mounting::new(vec![Vector3::x(), Vector3::y()]),
            Err(GeometryError::AxisCount(2))
        );
        assert!(matches!(
            Mounting::new(vec![Vector3::x(), Vector3::y(), Vector3::z() * 2.0]),
            Err(GeometryError::NotUnit { index: 2, .. })
        ));
        let coplanar = vec![
            Vector3::x(),
            Vector3::y(),
            Vector3::new(1.0, 1.0, 0.0).normalize(),
        ];
        assert!(matches!(
            Mounting::new(coplanar),
            Err(GeometryError::Rank { .. })
        ));
    }

    #[test]
    fn one_gyro_excluded_part_way_keeps_the_increments_right_and_is_reported() {
        // 600 s of 10 Hz samples of a slewing body, gyro noise 1e-7 rad per sample; gyro 2 is
        // excluded from t = 300 s. The body increments stay within the noise before and after,
        // the noise grows by the expected gain, and the switch is reported once.
        let m = Mounting::skewed_four();
        let mut rng = ChaCha20Rng::seed_from_u64(4);
        let noise = Normal::new(0.0, 1e-7).unwrap();
        let mut log = SwitchLog::default();
        let (mut sq_before, mut sq_after, mut n_before, mut n_after) = (0.0, 0.0, 0, 0);
        let mut worst_sigma: f64 = 0.0;
        for k in 0..6000i64 {
            let t = k as f64 * 0.1;
            let truth = Vector3::new(1e-4 * (t / 50.0).sin(), 2e-5, -1e-4 * (t / 80.0).cos());
            let mut meas: Vec<Option<f64>> = m
                .project(&truth)
                .into_iter()
                .map(|v| Some(v + noise.sample(&mut rng)))
                .collect();
            if t >= 300.0 {
                meas[2] = None;
            }
            let c = m.combine(&meas).unwrap();
            log.note(k * 100_000_000, c.used);
            let err = c.dtheta - truth;
            // Each axis's error against its predicted sigma: P(|z| > 5) = 5.7e-7 per draw, 1e-2
            // over the run's 18 000 (and the seed is fixed).
            worst_sigma = worst_sigma.max(
                (0..3)
                    .map(|i| err[i].abs() / (1e-7 * c.noise_gain[i]))
                    .fold(0.0, f64::max),
            );
            if t < 300.0 {
                sq_before += err.norm_squared();
                n_before += 1;
            } else {
                sq_after += err.norm_squared();
                n_after += 1;
            }
        }
        assert!(worst_sigma < 5.0, "{worst_sigma}");
        assert_eq!(
            log.switches,
            vec![AxisSwitch {
                time_ns: 3000 * 100_000_000,
                from: 0b1111,
                to: 0b1011
            }]
        );
        // The error's mean square is σ² tr (HᵀH)⁻¹: 2.25 σ² with all four pyramid gyros
        // (HᵀH = 4/3 I), more with three; both computed here from the geometry.
        let gain = |used: &[usize]| {
            let h = DMatrix::from_fn(used.len(), 3, |r, c| m.axes()[used[r]][c]);
            (h.transpose() * &h).try_inverse().unwrap().trace()
        };
        let rms_before = (sq_before / n_before as f64).sqrt();
        let rms_after = (sq_after / n_after as f64).sqrt();
        let want_before = 1e-7 * gain(&[0, 1, 2, 3]).sqrt();
        let want_after = 1e-7 * gain(&[0, 1, 3]).sqrt();
        // 3000 samples per half: the RMS is within 5 % of its expectation (σ of an RMS over
        // 3000 × 3 draws is ~1 %).
        assert!(
            (rms_before / want_before - 1.0).abs() < 0.05,
            "{rms_before:e} vs {want_before:e}"
        );
        assert!(
            (rms_after / want_after - 1.0).abs() < 0.05,
            "{rms_after:e} vs {want_after:e}"
        );
        assert!(want_after > want_before);
    }
}
