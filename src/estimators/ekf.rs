//! The multiplicative EKF for 6 and 15 states (algorithms.md §4; Lefferts, Markley & Shuster
//! 1982; Pittelkau 2001 for the scale-factor/misalignment states).
//!
//! One implementation serves both sizes: `Ekf<3>` is the 6-state filter (attitude error + bias)
//! and `Ekf<12>` the 15-state filter (+ scale factors + misalignments). The attitude lives in
//! the quaternion, the filter estimates the small error `δθ` about it and resets after every
//! update, so the error state is zero between updates.

use nalgebra::{Matrix3, Quaternion, SVector, UnitQuaternion, Vector3};

use super::events::Event;
use super::model::{
    Calibration, Covariance, ProcessNoise, Transition, calibration_estimate, corrected_rate,
    process_noise, symmetric, transition,
};
use super::{Estimate, EstimateError, FilterTuning, flags};
use crate::attitude::{Quat, compose, propagate, small_angle_error};
use crate::telemetry::StarMeasurement;
use crate::time::MissionTime;

/// Below this ratio of current to initial 1-sigma a calibration state counts as observed.
pub const EXCITED_SIGMA_RATIO: f64 = 0.1;

/// The filter state at one instant: attitude, calibration, covariance.
///
/// Cloning it freezes the filter (the smoother keeps such checkpoints; a node can hand it over).
#[derive(Debug, Clone, PartialEq)]
pub struct Ekf<const C: usize> {
    time: MissionTime,
    attitude: Quat,
    calibration: Calibration<C>,
    covariance: Covariance<C>,
    initial_calibration_sigma: SVector<f64, C>,
    tuning: FilterTuning,
}

/// What one propagation did, for the smoother: Φ and Qd of the piece.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Propagation<const C: usize> {
    /// The state transition of the piece.
    pub transition: Transition<C>,
    /// The process noise of the piece.
    pub noise: ProcessNoise<C>,
}

/// One star update's residual.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation {
    /// `z = 2 vec(p ⊗ q̂⁻¹)`, rad, body frame.
    pub residual: Vector3<f64>,
    /// 1-sigma of the residual per axis (`sqrt(diag(H P Hᵀ + R))`), rad.
    pub sigma: Vector3<f64>,
}

/// Whether each scale factor and misalignment has gained information (they are separable from
/// the bias only when the rotation axis changes: the "spill-over" of §4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observability {
    /// Current over initial 1-sigma of `[kx, ky, kz, mxy, mxz, myx, myz, mzx, mzy]`.
    pub sigma_ratio: [f64; 9],
}

impl Observability {
    /// Whether state `i` (order of `sigma_ratio`) was excited enough to be estimated.
    pub fn excited(&self, i: usize) -> bool {
        self.sigma_ratio[i] < EXCITED_SIGMA_RATIO
    }

    /// Whether every calibration state was excited.
    pub fn all_excited(&self) -> bool {
        (0..9).all(|i| self.excited(i))
    }
}

impl<const C: usize> Ekf<C> {
    /// Initialises from a valid star frame (algorithms.md §4): `q̂ = p`, `b̂ = k̂ = m̂ = 0`,
    /// `P0 = diag(σ_star², σ_b0², σ_c0²)`.
    pub fn new(time: MissionTime, star: &StarMeasurement, tuning: FilterTuning) -> Self {
        let attitude_sigma = tuning
            .initial_attitude_sigma
            .map_or(star.sigma_rad, Vector3::repeat);
        let sigma = initial_calibration_sigma::<C>(&tuning);
        Ekf {
            time,
            attitude: star.attitude,
            calibration: Calibration::<C>::zeros(),
            covariance: Covariance::diagonal(
                attitude_sigma.component_mul(&attitude_sigma),
                sigma.component_mul(&sigma),
            ),
            initial_calibration_sigma: sigma,
            tuning,
        }
    }

    /// A filter in the given state (a hand-over from another filter: the adaptive filter's
    /// switches); the calibration's initial sigmas, the scale of
    /// [`Ekf::observability`], are the tuning's.
    pub fn from_parts(
        time: MissionTime,
        attitude: Quat,
        calibration: Calibration<C>,
        covariance: Covariance<C>,
        tuning: FilterTuning,
    ) -> Self {
        Ekf {
            time,
            attitude,
            calibration,
            covariance,
            initial_calibration_sigma: initial_calibration_sigma::<C>(&tuning),
            tuning,
        }
    }

    /// The filter's current time.
    pub fn time(&self) -> MissionTime {
        self.time
    }

    /// The attitude estimate.
    pub fn attitude(&self) -> &Quat {
        &self.attitude
    }

    /// The calibration estimate vector.
    pub fn calibration(&self) -> &Calibration<C> {
        &self.calibration
    }

    /// The error-state covariance.
    pub fn covariance(&self) -> &Covariance<C> {
        &self.covariance
    }

    /// Propagates over `dt` seconds with the measured rate `rate` (rad/s), ending at `end`.
    /// The attitude moves by `rotq(ω̂ Δt)`; the covariance by `Φ P Φᵀ + Qd`.
    pub fn propagate(&mut self, rate: &Vector3<f64>, dt: f64, end: MissionTime) -> Propagation<C> {
        super::wide::run(
            #[inline(always)]
            || self.propagate_body(rate, dt, end),
        )
    }

    #[inline(always)]
    fn propagate_body(&mut self, rate: &Vector3<f64>, dt: f64, end: MissionTime) -> Propagation<C> {
        let (u, w) = corrected_rate(&self.calibration, rate);
        let t = transition(&self.calibration, &u, &w, dt);
        let q = process_noise::<C>(&self.tuning, dt);
        self.attitude = propagate(&self.attitude, &(w * dt));
        self.covariance = self.covariance.propagate(&t, &q);
        self.time = end;
        Propagation {
            transition: t,
            noise: q,
        }
    }

    /// Applies a star measurement (eqs. 2.39–2.44): `H = [I3 0]`, `R = diag(σ²)`, Kalman gain,
    /// Joseph-form covariance update, then the reset of attitude and calibration.
    pub fn update(&mut self, star: &StarMeasurement) -> Result<Innovation, EstimateError> {
        super::wide::run(
            #[inline(always)]
            || self.update_body(star),
        )
    }

    #[inline(always)]
    fn update_body(&mut self, star: &StarMeasurement) -> Result<Innovation, EstimateError> {
        let z = small_angle_error(&self.attitude, &star.attitude);
        let r = Matrix3::from_diagonal(&star.sigma_rad.component_mul(&star.sigma_rad));
        let p = &self.covariance;
        let s = p.paa + r;
        let chol = s.cholesky().ok_or(EstimateError::NotPositiveDefinite {
            what: "innovation covariance",
        })?;
        // K = P Hᵀ S⁻¹ in blocks: Ka = Paa S⁻¹, Kc = Pca S⁻¹ (S symmetric).
        let ka = chol.solve(&p.paa).transpose();
        let kc = chol.solve(&p.pac).transpose();
        let dtheta = ka * z;
        let dc = kc * z;

        // Joseph form (I − KH) P (I − KH)ᵀ + K R Kᵀ, in blocks.
        let i_ka = Matrix3::identity() - ka;
        let paa = i_ka * p.paa * i_ka.transpose() + ka * r * ka.transpose();
        let pac = i_ka * p.pac - i_ka * p.paa * kc.transpose() + ka * r * kc.transpose();
        let kc_pac = kc * p.pac;
        let pcc = p.pcc + kc * p.paa * kc.transpose() - kc_pac - kc_pac.transpose()
            + kc * r * kc.transpose();
        self.covariance = Covariance {
            paa: symmetric(&paa),
            pac,
            pcc: symmetric(&pcc),
        };
        self.attitude = reset(&self.attitude, &dtheta);
        self.calibration += dc;
        Ok(Innovation {
            residual: z,
            sigma: s.diagonal().map(f64::sqrt),
        })
    }

    /// The estimate at the current time.
    pub fn estimate(&self, flags: u32) -> Estimate {
        Estimate {
            time: self.time,
            attitude: self.attitude,
            attitude_sigma: self.covariance.attitude_sigma(),
            calibration: calibration_estimate(&self.calibration),
            calibration_sigma: self.covariance.calibration_sigma(),
            flags,
        }
    }

    /// How far each scale factor and misalignment has been observed (all 1.0 for C = 3).
    pub fn observability(&self) -> Observability {
        let mut sigma_ratio = [1.0; 9];
        if C == 12 {
            for (i, r) in sigma_ratio.iter_mut().enumerate() {
                let k = 3 + i;
                *r =
                    self.covariance.pcc[(k, k)].max(0.0).sqrt() / self.initial_calibration_sigma[k];
            }
        }
        Observability { sigma_ratio }
    }
}

/// The tuning's initial 1-sigma of the calibration states: the bias's, then the scale
/// factors' and misalignments'.
fn initial_calibration_sigma<const C: usize>(tuning: &FilterTuning) -> SVector<f64, C> {
    SVector::<f64, C>::from_fn(|i, _| {
        if i < 3 {
            tuning.initial_bias_sigma
        } else {
            tuning.initial_calibration_sigma
        }
    })
}

/// The multiplicative reset `q̂ ← normalize([δθ/2; 1]) ⊗ q̂` (algorithms.md §4).
pub fn reset(q: &Quat, dtheta: &Vector3<f64>) -> Quat {
    let dq = UnitQuaternion::from_quaternion(Quaternion::new(
        1.0,
        0.5 * dtheta.x,
        0.5 * dtheta.y,
        0.5 * dtheta.z,
    ));
    compose(&dq, q)
}

/// The result of an EKF run over merged events.
#[derive(Debug, Clone)]
pub struct EkfRun<const C: usize> {
    /// One estimate per gyro epoch from the first valid star frame on.
    pub estimates: Vec<Estimate>,
    /// The filter at the end of the data.
    pub final_state: Ekf<C>,
    /// Star residuals, one per update after the initialisation.
    pub innovations: Vec<(MissionTime, Innovation)>,
}

/// The EKF as a stream of events: initialises at the first valid star frame, then applies
/// each event as it comes. [`run_ekf`] is this fed all events at once, so a streaming node and
/// the offline pipeline produce the same estimates bit for bit.
#[derive(Debug, Clone)]
pub struct EkfStream<const C: usize> {
    filter: Option<Ekf<C>>,
    tuning: FilterTuning,
    pending: u32,
    /// Star residuals, one per update after the initialisation.
    pub innovations: Vec<(MissionTime, Innovation)>,
    /// The filter after each star update (the initialisation included) since the last
    /// [`EkfStream::take_updates`], when asked for by [`EkfStream::keep_updates`].
    updates: Option<Vec<Ekf<C>>>,
}

impl<const C: usize> EkfStream<C> {
    /// A filter not yet initialised.
    pub fn new(tuning: FilterTuning) -> Self {
        EkfStream {
            filter: None,
            tuning,
            pending: 0,
            innovations: Vec::new(),
            updates: None,
        }
    }

    /// From now on, keeps a copy of the filter after each star update, for
    /// [`EkfStream::take_updates`] (≤ 1.9 kB each): the checkpoints a smoother of the same
    /// filter over the same events would compute again.
    pub fn keep_updates(&mut self) {
        self.updates.get_or_insert_with(Vec::new);
    }

    /// The filter after each star update since the last call, in order (none unless
    /// [`EkfStream::keep_updates`] was called).
    pub fn take_updates(&mut self) -> Vec<Ekf<C>> {
        self.updates
            .as_mut()
            .map(std::mem::take)
            .unwrap_or_default()
    }

    /// The filter, once initialised.
    pub fn filter(&self) -> Option<&Ekf<C>> {
        self.filter.as_ref()
    }

    /// A copy of the stream's state without its innovation history: continuing it over the
    /// same events gives the same filter, bit for bit.
    pub fn checkpoint(&self) -> Self {
        EkfStream {
            filter: self.filter.clone(),
            tuning: self.tuning,
            pending: self.pending,
            innovations: Vec::new(),
            updates: None,
        }
    }

    /// Applies `events`, appending one estimate per record event (from the initialisation on).
    pub fn process(
        &mut self,
        events: &[Event],
        out: &mut Vec<Estimate>,
    ) -> Result<(), EstimateError> {
        for event in events {
            match event {
                Event::Star { time, measurement } => {
                    match &mut self.filter {
                        None => self.filter = Some(Ekf::new(*time, measurement, self.tuning)),
                        Some(f) => self.innovations.push((*time, f.update(measurement)?)),
                    }
                    if let (Some(kept), Some(f)) = (&mut self.updates, &self.filter) {
                        kept.push(f.clone());
                    }
                    self.pending |= flags::STAR_UPDATE;
                }
                Event::Record { coasted, .. } => {
                    if let Some(f) = &self.filter {
                        let coast = if *coasted { flags::COASTED } else { 0 };
                        out.push(f.estimate(self.pending | coast));
                    }
                    self.pending = 0;
                }
                Event::Propagate { rate, dt, end } => {
                    if let Some(f) = &mut self.filter {
                        f.propagate(rate, *dt, *end);
                    }
                }
            }
        }
        Ok(())
    }
}

/// Runs the EKF over `events`, initialising at the first valid star frame.
pub fn run_ekf<const C: usize>(
    events: &[Event],
    tuning: FilterTuning,
) -> Result<EkfRun<C>, EstimateError> {
    let mut stream = EkfStream::<C>::new(tuning);
    let mut estimates = Vec::new();
    stream.process(events, &mut estimates)?;
    let final_state = stream.filter.ok_or(EstimateError::NoValidStar)?;
    Ok(EkfRun {
        estimates,
        final_state,
        innovations: stream.innovations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::{attitude_error, rotq};
    use crate::units::ARCSEC;

    #[test]
    fn measurement_jacobian_matches_finite_differences() {
        // z(δθ) = 2 vec(p ⊗ q̂(δθ)⁻¹) with q_true = rotq(δθ) ⊗ q̂: ∂z/∂δθ = I (H = [I3 0]).
        let q_hat = rotq(&Vector3::new(0.3, -1.1, 2.2));
        let p = compose(&rotq(&(Vector3::new(2.0, -1.0, 4.0) * ARCSEC)), &q_hat);
        let h = 1e-7;
        for j in 0..3 {
            let mut e = Vector3::zeros();
            e[j] = h;
            // Perturbing the estimate by +e about the truth moves z by −e.
            let zp = small_angle_error(&compose(&rotq(&e), &q_hat), &p);
            let zm = small_angle_error(&compose(&rotq(&-e), &q_hat), &p);
            let col = (zm - zp) / (2.0 * h);
            let mut want = Vector3::zeros();
            want[j] = 1.0;
            // Central differences: O(h²) plus O(|z|) coupling ≈ 2e-5 rad × cross terms.
            assert!((col - want).amax() < 1e-4, "column {j}: {col}");
        }
    }

    #[test]
    fn propagation_jacobian_matches_finite_differences() {
        // Propagate a true state and an estimate differing by δx through the nonlinear model;
        // the attitude error after one step is Φ δx to first order (checks Φ12's signs).
        let rate = Vector3::new(800.0, -300.0, 223.0) * ARCSEC;
        let dt = 0.5;
        let tuning = FilterTuning::default();
        let star = StarMeasurement {
            attitude: rotq(&Vector3::new(0.1, 0.2, 0.3)),
            sigma_rad: Vector3::repeat(ARCSEC),
            stars: 0,
        };
        let mut base = Ekf::<12>::new(MissionTime(0), &star, tuning);
        let c0 = Calibration::<12>::from_fn(|i, _| {
            [
                1e-7, -2e-7, 5e-8, 1e-3, -2e-3, 3e-3, 1e-3, -1e-3, 2e-3, -2e-3, 1e-3, 5e-4,
            ][i]
        });
        base.calibration = c0;
        let step = base.clone().propagate(&rate, dt, MissionTime(1));
        let mut phi_cols = Vec::new();
        for j in 0..15 {
            let h = if j < 3 {
                1e-6
            } else if j < 6 {
                1e-9
            } else {
                1e-6
            };
            let mut est = base.clone();
            let mut truth = base.clone();
            if j < 3 {
                let mut e = Vector3::zeros();
                e[j] = h;
                truth.attitude = compose(&rotq(&e), &truth.attitude);
            } else {
                truth.calibration[j - 3] -= h;
            }
            // The truth's own corrected rate uses its (different) calibration: δc = ĉ_true − ĉ
            // enters as Δc = c_true − ĉ.
            est.propagate(&rate, dt, MissionTime(1));
            truth.propagate(&rate, dt, MissionTime(1));
            let e = attitude_error(&est.attitude, &truth.attitude) / h;
            phi_cols.push(if j < 3 { e } else { -e });
        }
        for (j, fd) in phi_cols.iter().enumerate() {
            let want: Vector3<f64> = if j < 3 {
                step.transition.phi11.column(j).into_owned()
            } else {
                step.transition.phi12.column(j - 3).into_owned()
            };
            // Forward differences carry the O(h) second-order terms (ΔM Δb, rotation of the
            // error): ~2e-7 relative here; 1e-6 leaves a margin of 5.
            let err = (fd - want).amax();
            assert!(
                err < 1e-6 * want.amax().max(1e-3),
                "column {j}: fd {fd} vs Φ {want}"
            );
        }
    }
}
