//! The adaptive filter the dissertation leaves as future work: the 6-state EKF in quiet
//! pointing, the 15-state one while slews or scans make the scale factors and misalignments
//! observable, with the state and covariance handed over at each switch.
//!
//! In quiet pointing the body turns about one axis at the orbit rate: the scale factors and
//! misalignments are hardly separable from the bias (algorithms.md §4, "spill-over"), so the
//! 15-state filter spends most of its work on states it cannot see. Here the 15-state filter
//! runs from the start and through every manoeuvre (the body rate changing: its mean over the
//! last [`AdaptiveConfig::fast_s`] off its mean over the last [`AdaptiveConfig::slow_s`] by more
//! than [`AdaptiveConfig::excite_rate`]; a slew, a scan, anything that turns the rotation axis) and
//! for [`AdaptiveConfig::dwell_s`] after it, while the star
//! updates pin down what it made observable; the 6-state filter runs in the quiet pointing
//! between, with the scale factors and misalignments frozen at their last estimates and
//! applied to the measured rate before it: with `A = I − M̂` frozen, the 15-state model
//! `ω̂ = A (ω̃ − b)` is the 6-state model `ω̂ = A ω̃ − b'` with `b' = A b`. Their covariance is
//! set aside and given back, grown by the random walk of the time away, when the rate says
//! the body is manoeuvring again.
//!
//! The hand-over to 6 states is exact for the attitude and the bias and their covariance (the
//! linear map `b' = A b`). Back to 15 it has to say what the 6-state bias absorbed: with the
//! frozen states off by `δc` (their covariance), quiet pointing at the rate `u` folds
//! `δM u = [diag(u) L(u)] δc = J δc` into `b'`, so the 15-state bias is `A⁻¹ b'` with
//! covariance `A⁻¹ (P_b' + J P_c Jᵀ) A⁻ᵀ` and correlated with the frozen states by
//! `−A⁻¹ J P_c`. Without that correlation the first manoeuvre's residuals were put on the
//! scale factors they did not come from (measured: 2.4″ against the EKF15's 0.49″ on the
//! per-axis slews); with it the calibration separates as in the EKF15.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use super::ekf::Ekf;
use super::events::Event;
use super::model::{Calibration, Covariance, l_matrix, m_hat, process_noise};
use super::{C6, C15, CalibrationEstimate, Estimate, EstimateError, FilterTuning, flags};
use crate::time::MissionTime;

/// When the adaptive filter switches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptiveConfig {
    /// A change of the body rate by more than this (rad/s: the fast mean off the slow one) is a
    /// manoeuvre, and the 15-state filter runs (default 5e-5 rad/s, 10 arcsec/s: a twentieth of
    /// the RTW scan's 200 arcsec/s, far above the gyro noise in 10 s).
    pub excite_rate: f64,
    /// It runs this long from the start and after the last manoeuvre (s), while the star
    /// updates pin down what the data made observable (default 600 s).
    pub dwell_s: f64,
    /// The time constant of the fast body-rate average, s (default 10: long against the gyro
    /// noise and a 1 Hz jitter, short against a slew's ramp).
    pub fast_s: f64,
    /// The time constant of the slow body-rate average, s (default 600: about the memory of
    /// the 6-state bias estimate in quiet pointing, its rate random walk against the star
    /// updates).
    pub slow_s: f64,
}

impl Default for AdaptiveConfig {
    fn default() -> Self {
        AdaptiveConfig {
            excite_rate: 5e-5,
            dwell_s: 600.0,
            fast_s: 10.0,
            slow_s: 600.0,
        }
    }
}

/// The scale factors and misalignments set aside while the 6-state filter runs.
#[derive(Debug, Clone, PartialEq)]
struct Frozen {
    /// `[k(3), m(6)]`.
    estimate: SVector<f64, 9>,
    /// Their covariance when they were frozen.
    covariance: SMatrix<f64, 9, 9>,
    /// Since when.
    since: MissionTime,
}

impl Frozen {
    /// `A = I − M̂` of the frozen estimate.
    fn a(&self) -> Matrix3<f64> {
        Matrix3::identity() - m_hat(&self.calibration(&Vector3::zeros()))
    }

    /// The 15-state calibration vector with bias `b`.
    fn calibration(&self, b: &Vector3<f64>) -> Calibration<C15> {
        let mut c = Calibration::<C15>::zeros();
        c.fixed_rows_mut::<3>(0).copy_from(b);
        c.fixed_rows_mut::<9>(3).copy_from(&self.estimate);
        c
    }
}

// One per filter, moved only at a switch: boxing the larger variant would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
enum Mode {
    Six { ekf: Ekf<C6>, frozen: Frozen },
    Fifteen { ekf: Ekf<C15> },
}

/// The adaptive filter as a stream of merged events, like [`super::ekf::EkfStream`]:
/// initialised at the first valid star frame (with 15 states), one estimate per record event.
#[derive(Debug, Clone)]
pub struct AdaptiveStream {
    mode: Option<Mode>,
    tuning: FilterTuning,
    config: AdaptiveConfig,
    pending: u32,
    last_manoeuvre: Option<MissionTime>,
    /// The measured body rate averaged over [`AdaptiveConfig::slow_s`] (in quiet pointing:
    /// what the 6-state bias absorbs the frozen states' error with) and over
    /// [`AdaptiveConfig::fast_s`].
    slow_rate: Option<Vector3<f64>>,
    fast_rate: Option<Vector3<f64>>,
    /// Every switch: its time and the states after it (6 or 15).
    pub switches: Vec<(MissionTime, u8)>,
    /// Mission time spent with 15 states, s.
    pub fifteen_s: f64,
}

impl AdaptiveStream {
    /// A filter not yet initialised.
    pub fn new(tuning: FilterTuning, config: AdaptiveConfig) -> Self {
        AdaptiveStream {
            mode: None,
            tuning,
            config,
            pending: 0,
            last_manoeuvre: None,
            slow_rate: None,
            fast_rate: None,
            switches: Vec::new(),
            fifteen_s: 0.0,
        }
    }

    /// The states running now (6 or 15), once initialised.
    pub fn states(&self) -> Option<u8> {
        match self.mode {
            None => None,
            Some(Mode::Six { .. }) => Some(6),
            Some(Mode::Fifteen { .. }) => Some(15),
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
                    match &mut self.mode {
                        None => {
                            // The calibration is unknown: the 15-state filter gathers what
                            // the first dwell of data says of it before anything is frozen.
                            self.mode = Some(Mode::Fifteen {
                                ekf: Ekf::new(*time, measurement, self.tuning),
                            });
                            self.last_manoeuvre = Some(*time);
                        }
                        Some(Mode::Six { ekf, .. }) => {
                            ekf.update(measurement)?;
                        }
                        Some(Mode::Fifteen { ekf }) => {
                            ekf.update(measurement)?;
                        }
                    }
                    self.pending |= flags::STAR_UPDATE;
                }
                Event::Record { coasted, .. } => {
                    if let Some(mode) = &self.mode {
                        let coast = if *coasted { flags::COASTED } else { 0 };
                        out.push(estimate(mode, self.pending | coast));
                    }
                    self.pending = 0;
                }
                Event::Propagate { rate, dt, end } => {
                    let mean = |m: &mut Option<Vector3<f64>>, tau: f64| {
                        let m = m.get_or_insert(*rate);
                        *m += (rate - *m) * (dt / tau).min(1.0);
                        *m
                    };
                    let slow = mean(&mut self.slow_rate, self.config.slow_s);
                    let fast = mean(&mut self.fast_rate, self.config.fast_s);
                    if (fast - slow).norm() > self.config.excite_rate {
                        self.last_manoeuvre = Some(*end);
                    }
                    let Some(mode) = self.mode.take() else {
                        continue;
                    };
                    let manoeuvring = self
                        .last_manoeuvre
                        .is_some_and(|t| (end.ns() - t.ns()) as f64 * 1e-9 < self.config.dwell_s);
                    let mut mode = match (mode, manoeuvring) {
                        (Mode::Six { ekf, frozen }, true) => {
                            self.switches.push((ekf.time(), 15));
                            Mode::Fifteen {
                                ekf: to_fifteen(
                                    &ekf,
                                    &frozen,
                                    &self.slow_rate.unwrap_or_default(),
                                    &self.tuning,
                                )?,
                            }
                        }
                        (Mode::Fifteen { ekf }, false) => {
                            self.switches.push((ekf.time(), 6));
                            let (six, frozen) = to_six(&ekf, &self.tuning);
                            Mode::Six { ekf: six, frozen }
                        }
                        (m, _) => m,
                    };
                    match &mut mode {
                        Mode::Six { ekf, frozen } => {
                            ekf.propagate(&(frozen.a() * rate), *dt, *end);
                        }
                        Mode::Fifteen { ekf } => {
                            ekf.propagate(rate, *dt, *end);
                            self.fifteen_s += dt;
                        }
                    }
                    self.mode = Some(mode);
                }
            }
        }
        Ok(())
    }
}

/// The estimate of the filter running, in the 15-state terms (the frozen states with the
/// sigma they were frozen with).
fn estimate(mode: &Mode, flags: u32) -> Estimate {
    match mode {
        Mode::Fifteen { ekf } => ekf.estimate(flags),
        Mode::Six { ekf, frozen } => {
            let mut e = ekf.estimate(flags);
            let b = frozen.a().try_inverse().unwrap_or_else(Matrix3::identity) * ekf.calibration();
            let c = frozen.calibration(&b);
            e.calibration = CalibrationEstimate {
                bias: b,
                scale_factor: c.fixed_rows::<3>(3).into_owned(),
                misalignment: [c[6], c[7], c[8], c[9], c[10], c[11]],
            };
            for i in 0..9 {
                e.calibration_sigma[3 + i] = frozen.covariance[(i, i)].max(0.0).sqrt();
            }
            e
        }
    }
}

/// 15 → 6: `b' = A b`, the attitude–bias blocks mapped by `A`, the rest frozen.
fn to_six(ekf: &Ekf<C15>, tuning: &FilterTuning) -> (Ekf<C6>, Frozen) {
    let c = ekf.calibration();
    let p = ekf.covariance();
    let frozen = Frozen {
        estimate: c.fixed_rows::<9>(3).into_owned(),
        covariance: p.pcc.fixed_view::<9, 9>(3, 3).into_owned(),
        since: ekf.time(),
    };
    let a = frozen.a();
    let bias: Vector3<f64> = a * c.fixed_rows::<3>(0);
    let covariance = Covariance::<C6> {
        paa: p.paa,
        pac: p.pac.fixed_view::<3, 3>(0, 0) * a.transpose(),
        pcc: a * p.pcc.fixed_view::<3, 3>(0, 0) * a.transpose(),
    };
    let six = Ekf::from_parts(ekf.time(), *ekf.attitude(), bias, covariance, *tuning);
    (six, frozen)
}

/// 6 → 15: `b = A⁻¹ b'`, the frozen states back with their covariance grown by their random
/// walk over the time away, correlated with the bias by what it absorbed at the measured rate
/// `rate` (module doc).
fn to_fifteen(
    ekf: &Ekf<C6>,
    frozen: &Frozen,
    rate: &Vector3<f64>,
    tuning: &FilterTuning,
) -> Result<Ekf<C15>, EstimateError> {
    let a_inv = frozen
        .a()
        .try_inverse()
        .ok_or(EstimateError::NotPositiveDefinite {
            what: "the frozen calibration's I − M",
        })?;
    let p = ekf.covariance();
    let away = (ekf.time().ns() - frozen.since.ns()) as f64 * 1e-9;
    let walk = process_noise::<C15>(tuning, away.max(0.0));
    let mut pac = SMatrix::<f64, 3, C15>::zeros();
    pac.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(p.pac * a_inv.transpose()));
    let bias = a_inv * ekf.calibration();
    // The measured rate, as the bias absorbed `δM ω̃` (module doc).
    let u = *rate;
    let mut j = SMatrix::<f64, 3, 9>::zeros();
    j.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&Matrix3::from_diagonal(&u));
    j.fixed_view_mut::<3, 6>(0, 3).copy_from(&l_matrix(&u));
    let pf = frozen.covariance;
    let mut pcc = SMatrix::<f64, C15, C15>::zeros();
    pcc.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(a_inv * (p.pcc + j * pf * j.transpose()) * a_inv.transpose()));
    let cross = -a_inv * j * pf;
    pcc.fixed_view_mut::<3, 9>(0, 3).copy_from(&cross);
    pcc.fixed_view_mut::<9, 3>(3, 0)
        .copy_from(&cross.transpose());
    pcc.fixed_view_mut::<9, 9>(3, 3).copy_from(&pf);
    for i in 3..C15 {
        pcc[(i, i)] += walk.qcc[i];
    }
    let covariance = Covariance::<C15> {
        paa: p.paa,
        pac,
        pcc,
    };
    let calibration = frozen.calibration(&bias);
    Ok(Ekf::from_parts(
        ekf.time(),
        *ekf.attitude(),
        calibration,
        covariance,
        *tuning,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::rotq;
    use crate::estimators::ekf::EkfStream;
    use crate::telemetry::StarMeasurement;
    use crate::units::ARCSEC;

    fn star(t: i64, q: nalgebra::Vector3<f64>) -> Event {
        Event::Star {
            time: MissionTime(t),
            measurement: StarMeasurement {
                attitude: rotq(&q),
                sigma_rad: Vector3::repeat(5.0 * ARCSEC),
                stars: 0,
            },
        }
    }

    /// Events at 10 Hz with a star frame every second: body rate `rate(k)` at sample k.
    fn events(n: i64, rate: impl Fn(i64) -> Vector3<f64>) -> Vec<Event> {
        let mut ev = Vec::new();
        let mut q = Vector3::new(0.1, 0.2, 0.3);
        for k in 0..n {
            let t = k * 100_000_000;
            if k % 10 == 0 {
                ev.push(star(t, q));
            }
            ev.push(Event::Record {
                time: MissionTime(t),
                coasted: false,
            });
            let w = rate(k);
            q += w * 0.1;
            ev.push(Event::Propagate {
                rate: w,
                dt: 0.1,
                end: MissionTime(t + 100_000_000),
            });
        }
        ev
    }

    /// In quiet pointing (below the manoeuvre rate throughout) without a first dwell it is the
    /// 6-state filter, bit for bit: the hand-over at the first step freezes zeros, and `A = I`
    /// maps nothing.
    #[test]
    fn quiet_pointing_is_the_six_state_filter_exactly() {
        let ev = events(3000, |_| Vector3::new(0.0, -1.1e-3, 0.0));
        let mut six = EkfStream::<C6>::new(FilterTuning::default());
        let config = AdaptiveConfig {
            dwell_s: 0.0,
            ..AdaptiveConfig::default()
        };
        let mut adaptive = AdaptiveStream::new(FilterTuning::default(), config);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        six.process(&ev, &mut a).unwrap();
        adaptive.process(&ev, &mut b).unwrap();
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.attitude, y.attitude);
            assert_eq!(x.attitude_sigma, y.attitude_sigma);
            assert_eq!(x.calibration.bias, y.calibration.bias);
        }
        assert_eq!(adaptive.switches, [(MissionTime(0), 6)]);
        assert_eq!(adaptive.states(), Some(6));
    }

    /// 15 states for the first dwell, then 6; a slew switches to 15 states, the dwell after it
    /// back to 6; the hand-overs keep the attitude and the bias (to round-off of `A A⁻¹`).
    #[test]
    fn a_slew_switches_to_fifteen_states_and_back() {
        // Short windows, for a short test: a 1 s fast mean, a 20 s slow one, a 60 s dwell.
        let config = AdaptiveConfig {
            excite_rate: 5e-5,
            dwell_s: 60.05,
            fast_s: 1.0,
            slow_s: 20.0,
        };
        // 100 s quiet, 50 s of a 0.5 deg/s slew, 300 s quiet.
        let ev = events(4500, |k| {
            if (1000..1500).contains(&k) {
                Vector3::new(8.7e-3, 0.0, 0.0)
            } else {
                Vector3::new(0.0, -1.1e-3, 0.0)
            }
        });
        let mut adaptive = AdaptiveStream::new(FilterTuning::default(), config);
        let mut out = Vec::new();
        adaptive.process(&ev, &mut out).unwrap();
        let switches: Vec<(f64, u8)> = adaptive
            .switches
            .iter()
            .map(|(t, s)| (t.ns() as f64 * 1e-9, *s))
            .collect();
        // Out of 15 the dwell after the start (60.0 s; not 59.9 s: the dwell is 60.05 s), into
        // 15 at the first fast sample (100 s), out the dwell after the slow mean has settled
        // back (|Δ| = 8.8e-3 e^(−t/20 s) below 5e-5 about 103 s after the slew: ≈ 313 s).
        assert_eq!(switches.len(), 3, "{switches:?}");
        assert!(
            (switches[0].0 - 60.0).abs() < 0.05 && switches[0].1 == 6,
            "{switches:?}"
        );
        assert!(
            (switches[1].0 - 100.0).abs() < 0.05 && switches[1].1 == 15,
            "{switches:?}"
        );
        assert!(
            (switches[2].0 - 313.0).abs() < 5.0 && switches[2].1 == 6,
            "{switches:?}"
        );
        let fifteen = 60.0 + switches[2].0 - 100.0;
        assert!(
            (adaptive.fifteen_s - fifteen).abs() < 0.2,
            "{}",
            adaptive.fifteen_s
        );
        // Across each switch the estimate's attitude and calibration carry over: the row at
        // the switch is the old filter's, the next the new one's, one propagation apart (the
        // bias only when no star update came between).
        let mut checked = 0;
        for (t, _) in &adaptive.switches {
            let k = out.iter().position(|e| e.time == *t).unwrap();
            let (before, after) = (&out[k], &out[k + 1]);
            let angle = crate::attitude::attitude_error(&before.attitude, &after.attitude);
            // One 0.1 s step at 8.7e-3 rad/s apart: the rows are consecutive epochs.
            assert!(angle.norm() < 1e-3, "{angle}");
            if after.flags & flags::STAR_UPDATE == 0 {
                let db = (before.calibration.bias - after.calibration.bias).norm();
                assert!(db < 1e-9, "bias jumps by {db} rad/s at {t:?}");
                checked += 1;
            }
        }
        assert!(
            checked >= 2,
            "only {checked} switches without a star update after them"
        );
    }

    /// The hand-over 15 → 6 → 15 at one instant keeps attitude, calibration and the
    /// attitude–bias covariance, and gives the frozen block back as it was.
    #[test]
    fn the_hand_over_round_trip_keeps_the_state() {
        let tuning = FilterTuning::default();
        let s = StarMeasurement {
            attitude: rotq(&Vector3::new(0.3, -0.2, 0.1)),
            sigma_rad: Vector3::repeat(3.0 * ARCSEC),
            stars: 0,
        };
        let mut fifteen = Ekf::<C15>::new(MissionTime(0), &s, tuning);
        // Make the state non-trivial: a few propagations and updates about changing axes.
        for k in 1..200 {
            let w = Vector3::new((k as f64 * 0.1).sin(), 0.5, (k as f64 * 0.07).cos()) * 1e-2;
            fifteen.propagate(&w, 0.1, MissionTime(k * 100_000_000));
            if k % 10 == 0 {
                fifteen.update(&s).unwrap();
            }
        }
        let (six, frozen) = to_six(&fifteen, &tuning);
        // At rest (a measured rate of zero) the 6-state bias absorbed nothing.
        let back = to_fifteen(&six, &frozen, &Vector3::zeros(), &tuning).unwrap();
        assert_eq!(back.attitude(), fifteen.attitude());
        let dc = (back.calibration() - fifteen.calibration()).amax();
        assert!(dc < 1e-18, "calibration moved by {dc}");
        let (p, q) = (fifteen.covariance(), back.covariance());
        assert!((p.paa - q.paa).amax() < 1e-12 * p.paa.amax());
        let bias_block = |c: &Covariance<C15>| c.pcc.fixed_view::<3, 3>(0, 0).into_owned();
        assert!((bias_block(p) - bias_block(q)).amax() < 1e-9 * bias_block(p).amax());
        let frozen_block = |c: &Covariance<C15>| c.pcc.fixed_view::<9, 9>(3, 3).into_owned();
        assert_eq!(frozen_block(p), frozen_block(q));
        // The correlations the 15-state filter had are gone (u = 0: none comes back).
        assert_eq!(q.pcc.fixed_view::<3, 9>(0, 3).amax(), 0.0);
        // At a real rate the bias takes up what it absorbed, and the hand-over covariance
        // stays positive definite.
        let turning = to_fifteen(&six, &frozen, &Vector3::new(0.0, -1.1e-3, 0.0), &tuning).unwrap();
        let dense = turning.covariance().to_dense::<15>();
        assert!(dense.cholesky().is_some(), "not positive definite");
        assert!(turning.covariance().pcc.fixed_view::<3, 9>(0, 3).amax() > 0.0);
        assert!(
            turning.covariance().pcc[(1, 1)] > q.pcc[(1, 1)],
            "the pitch bias variance did not grow by the absorbed scale factor"
        );
    }
}
