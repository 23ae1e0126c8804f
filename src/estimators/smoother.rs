//! The fixed-interval Rauch–Tung–Striebel smoother over the EKF, in error-state form
//! (algorithms.md §6). It uses the stars on both sides of a starless interval and keeps the
//! process noise, so inside a gap it beats both the forward EKF and the batch.
//!
//! Storage (15 states; sizes pinned by a test): the forward pass keeps one checkpoint (the whole
//! filter, ≤ 1.9 kB) after every star update — 6.8 MB per hour of 1 Hz stars. The backward pass
//! re-propagates one checkpoint interval at a time from its checkpoint, which reproduces the
//! forward pass bit for bit, and holds that interval's per-step states (≤ 2.1 kB per gyro step
//! with its transition): 21 kB between two 1 Hz frames, 17 MB across an 800 s starless
//! interval. The merged events (≤ 80 B each, ~21 per second) add 6 MB per hour and the output
//! (≤ 272 B per estimate) 9.8 MB per hour. A 3-orbit (4.8 h) window thus needs ≈ 110 MB plus
//! its longest gap; the 6-state smoother about a third of that.

use nalgebra::{SMatrix, SVector};

use super::ekf::{Ekf, reset};
use super::events::Event;
use super::model::{Calibration, Covariance, Transition, calibration_estimate};
use super::rts_kernel::rts_step_blocks;
use super::{Estimate, EstimateError, FilterTuning, flags};
use crate::attitude::{Quat, small_angle_error};
use crate::time::MissionTime;

/// One backward step, for any transition `Φ` (the reference of the smoother's block form,
/// [`super::rts_kernel::rts_step_blocks`]): `C_k = P(k|k) Φ_kᵀ P(k+1|k)⁻¹`, the correction `C_k Δ_{k+1}` to add to
/// `x̂(k|k)`, and `P_s(k) = P(k|k) + C_k (P_s(k+1) − P(k+1|k)) C_kᵀ` (algorithms.md §6).
/// `delta` is `x_s(k+1) ⊟ x̂(k+1|k)`.
pub fn rts_step<const N: usize>(
    p_filtered: &SMatrix<f64, N, N>,
    p_predicted: &SMatrix<f64, N, N>,
    phi: &SMatrix<f64, N, N>,
    delta: &SVector<f64, N>,
    p_smoothed_next: &SMatrix<f64, N, N>,
) -> Result<(SVector<f64, N>, SMatrix<f64, N, N>), EstimateError> {
    let chol = p_predicted
        .cholesky()
        .ok_or(EstimateError::NotPositiveDefinite {
            what: "predicted covariance P(k+1|k)",
        })?;
    // C_kᵀ = P(k+1|k)⁻¹ Φ P(k|k), as P(k|k) and P(k+1|k) are symmetric.
    let gain = chol.solve(&(phi * p_filtered)).transpose();
    let correction = gain * delta;
    let p = p_filtered + gain * (p_smoothed_next - p_predicted) * gain.transpose();
    Ok((correction, (p + p.transpose()) * 0.5))
}

/// A state of the forward pass: attitude, calibration, covariance.
#[derive(Debug, Clone, Copy)]
struct State<const C: usize> {
    attitude: Quat,
    calibration: Calibration<C>,
    covariance: Covariance<C>,
}

impl<const C: usize> State<C> {
    fn of(f: &Ekf<C>) -> Self {
        State {
            attitude: *f.attitude(),
            calibration: *f.calibration(),
            covariance: *f.covariance(),
        }
    }
}

/// A smoothed state: the estimate and its dense covariance.
#[derive(Debug, Clone, Copy)]
struct Smoothed<const C: usize, const N: usize> {
    attitude: Quat,
    calibration: Calibration<C>,
    covariance: SMatrix<f64, N, N>,
}

impl<const C: usize, const N: usize> Smoothed<C, N> {
    fn estimate(&self, time: MissionTime, flags: u32) -> Estimate {
        let cov = Covariance::<C>::from_dense(&self.covariance);
        Estimate {
            time,
            attitude: self.attitude,
            attitude_sigma: cov.attitude_sigma(),
            calibration: calibration_estimate(&self.calibration),
            calibration_sigma: cov.calibration_sigma(),
            flags,
        }
    }
}

/// A frozen filter right after a star update (or the initialisation, or at the start of a
/// window).
#[derive(Debug, Clone)]
pub(super) struct Checkpoint<const C: usize> {
    /// Index of the first event after the update.
    next_event: usize,
    /// Whether a star update made it (false for a given initial state).
    updated: bool,
    filter: Ekf<C>,
}

/// The forward pass: the EKF over the events so far, with a checkpoint after every update.
/// The backward pass ([`smooth_backward`]) re-propagates from these, so it can run over any
/// prefix of the events the pass has taken; a [`super::windowed::WindowedSmoother`] thus runs
/// the forward EKF once over the stream, not once per window.
#[derive(Debug, Clone)]
pub(super) struct Forward<const C: usize> {
    tuning: FilterTuning,
    filter: Option<Ekf<C>>,
    checkpoints: Vec<Checkpoint<C>>,
}

impl<const C: usize> Forward<C> {
    /// A pass starting from `initial` (the EKF's state before the first event), or
    /// initialising at the first valid star frame.
    pub(super) fn new(initial: Option<Ekf<C>>, tuning: FilterTuning) -> Self {
        let checkpoints = initial
            .iter()
            .map(|f| Checkpoint {
                next_event: 0,
                updated: false,
                filter: f.clone(),
            })
            .collect();
        Forward {
            tuning,
            filter: initial,
            checkpoints,
        }
    }

    /// Takes `event`, the `index`-th of the events the backward pass will be given.
    #[inline(always)]
    pub(super) fn step(&mut self, index: usize, event: &Event) -> Result<(), EstimateError> {
        match event {
            Event::Star { time, measurement } => {
                let f = match &mut self.filter {
                    None => self
                        .filter
                        .insert(Ekf::new(*time, measurement, self.tuning)),
                    Some(f) => {
                        f.update(measurement)?;
                        f
                    }
                };
                self.checkpoints.push(Checkpoint {
                    next_event: index + 1,
                    updated: true,
                    filter: f.clone(),
                });
            }
            Event::Propagate { rate, dt, end } => {
                if let Some(f) = &mut self.filter {
                    f.propagate(rate, *dt, *end);
                }
            }
            Event::Record { .. } => {}
        }
        Ok(())
    }

    /// As [`Forward::step`] for a pass whose filter runs elsewhere over the same events:
    /// `given` is that filter right after `event` when it is a star frame (its state is the
    /// one this pass would compute, bit for bit), and nothing is propagated here.
    pub(super) fn step_given(&mut self, index: usize, event: &Event, given: Option<Ekf<C>>) {
        if let (Event::Star { .. }, Some(filter)) = (event, given) {
            self.checkpoints.push(Checkpoint {
                next_event: index + 1,
                updated: true,
                filter,
            });
        }
    }

    /// The checkpoints so far, in event order.
    pub(super) fn checkpoints(&self) -> &[Checkpoint<C>] {
        &self.checkpoints
    }

    /// Whether the filter has started (a given state or a valid star frame).
    pub(super) fn started(&self) -> bool {
        !self.checkpoints.is_empty()
    }

    /// The events before `split` are gone: `at_split` (the filter's state before the event
    /// that was at `split`) becomes the start, and the checkpoints count from there.
    pub(super) fn rebase(&mut self, split: usize, at_split: Option<Ekf<C>>) {
        self.checkpoints.retain(|c| c.next_event > split);
        for c in &mut self.checkpoints {
            c.next_event -= split;
        }
        if let Some(filter) = at_split {
            self.checkpoints.insert(
                0,
                Checkpoint {
                    next_event: 0,
                    updated: false,
                    filter,
                },
            );
        }
    }
}

/// The result of a smoother run.
#[derive(Debug, Clone)]
pub struct SmootherRun {
    /// One smoothed estimate per gyro epoch from the first valid star frame on.
    pub estimates: Vec<Estimate>,
    /// Checkpoints the forward pass kept (one per star update).
    pub checkpoints: usize,
    /// The most gyro steps held at once in the backward pass.
    pub longest_interval_steps: usize,
}

/// Runs the EKF forward over `events` and the RTS smoother backward. `N` must be `3 + C`
/// (6 for the 6-state, 15 for the 15-state smoother).
pub fn smooth<const C: usize, const N: usize>(
    events: &[Event],
    tuning: FilterTuning,
) -> Result<SmootherRun, EstimateError> {
    smooth_from::<C, N>(None, events, tuning)
}

/// As [`smooth`], but the forward pass starts from `initial` (the EKF's state at the time of
/// the first event) instead of initialising at the first valid star frame: a smoother over a
/// window then inherits the calibration the filter learnt before it.
pub fn smooth_from<const C: usize, const N: usize>(
    initial: Option<Ekf<C>>,
    events: &[Event],
    tuning: FilterTuning,
) -> Result<SmootherRun, EstimateError> {
    smooth_core::<C, N>(initial, events, tuning, events.len()).map(|(run, _)| run)
}

/// What [`smooth_core`] returns: the run, and the forward filter's state at the split.
type CoreRun<const C: usize> = (SmootherRun, Option<Ekf<C>>);

/// The smoother, its AVX2 variant where the CPU has it ([`super::wide`]).
fn smooth_core<const C: usize, const N: usize>(
    initial: Option<Ekf<C>>,
    events: &[Event],
    tuning: FilterTuning,
    split: usize,
) -> Result<CoreRun<C>, EstimateError> {
    super::wide::run(
        #[inline(always)]
        || smooth_core_body::<C, N>(initial, events, tuning, split),
    )
}

/// The smoother itself, forced inline into both variants of [`smooth_core`] so that each is
/// compiled with its own instruction set.
#[inline(always)]
fn smooth_core_body<const C: usize, const N: usize>(
    initial: Option<Ekf<C>>,
    events: &[Event],
    tuning: FilterTuning,
    split: usize,
) -> Result<CoreRun<C>, EstimateError> {
    assert_eq!(N, 3 + C, "smooth::<C, N> needs N = 3 + C");
    let mut forward = Forward::new(initial, tuning);
    for (i, event) in events.iter().enumerate() {
        forward.step(i, event)?;
    }
    smooth_backward_body::<C, N>(&forward.checkpoints, events, split)
}

/// The backward pass over `events`, from the checkpoints a [`Forward`] pass over them kept;
/// also returns the filter's state before `events[split]` (after them all for a `split` past
/// the end; none before the filter started), re-propagated as the pass goes, which is the
/// forward pass's bit for bit. Its AVX2 variant where the CPU has it.
pub(super) fn smooth_backward<const C: usize, const N: usize>(
    checkpoints: &[Checkpoint<C>],
    events: &[Event],
    split: usize,
) -> Result<CoreRun<C>, EstimateError> {
    super::wide::run(
        #[inline(always)]
        || smooth_backward_body::<C, N>(checkpoints, events, split),
    )
}

#[inline(always)]
fn smooth_backward_body<const C: usize, const N: usize>(
    checkpoints: &[Checkpoint<C>],
    events: &[Event],
    split: usize,
) -> Result<CoreRun<C>, EstimateError> {
    assert_eq!(N, 3 + C, "smooth::<C, N> needs N = 3 + C");
    if checkpoints.is_empty() {
        return Err(EstimateError::NoValidStar);
    }
    let split = split.min(events.len());
    let mut at_split = None;

    // Backward pass, one checkpoint interval at a time, last first.
    let recorded = events
        .iter()
        .filter(|e| matches!(e, Event::Record { .. }))
        .count();
    let mut reversed: Vec<Estimate> = Vec::with_capacity(recorded);
    // One interval's states, transitions and records, the buffers kept from one interval to
    // the next (growing them afresh for each was a tenth of the smoother's instructions).
    let mut states: Vec<State<C>> = Vec::new();
    let mut steps: Vec<Transition<C>> = Vec::new();
    let mut records: Vec<(usize, MissionTime, u32)> = Vec::new();
    let mut next: Option<Smoothed<C, N>> = None;
    let mut longest = 0;
    for j in (0..checkpoints.len()).rev() {
        let start = checkpoints[j].next_event;
        let end = checkpoints
            .get(j + 1)
            .map_or(events.len(), |c| c.next_event - 1);
        let mut f = checkpoints[j].filter.clone();
        states.clear();
        states.push(State::of(&f));
        steps.clear();
        records.clear();
        // The update that created this checkpoint flags the record at its epoch.
        let mut record_flags = if checkpoints[j].updated {
            flags::STAR_UPDATE
        } else {
            0
        };
        for (k, event) in events[start..end].iter().enumerate() {
            if start + k == split {
                at_split = Some(f.clone());
            }
            match event {
                Event::Record { time, coasted } => {
                    let coast = if *coasted { flags::COASTED } else { 0 };
                    records.push((states.len() - 1, *time, record_flags | coast));
                    record_flags = 0;
                }
                Event::Propagate { rate, dt, end } => {
                    steps.push(f.propagate(rate, *dt, *end).transition);
                    states.push(State::of(&f));
                }
                Event::Star { .. } => unreachable!("star events only at checkpoint boundaries"),
            }
        }
        if end == split {
            at_split = Some(f.clone());
        }
        longest = longest.max(steps.len());
        let last = states[states.len() - 1];
        let mut smoothed = next.unwrap_or(Smoothed {
            attitude: last.attitude,
            calibration: last.calibration,
            covariance: last.covariance.to_dense(),
        });
        let mut r = records.len();
        // Records at the interval's end state (none in practice) take the boundary solution.
        while r > 0 && records[r - 1].0 == states.len() - 1 {
            r -= 1;
            let (_, time, fl) = records[r];
            reversed.push(smoothed.estimate(time, fl));
        }
        for i in (0..steps.len()).rev() {
            let filtered = &states[i];
            let predicted = &states[i + 1];
            let mut delta = SVector::<f64, N>::zeros();
            let datt = small_angle_error(&predicted.attitude, &smoothed.attitude);
            delta.fixed_rows_mut::<3>(0).copy_from(&datt);
            let dcal = smoothed.calibration - predicted.calibration;
            for k in 0..C {
                delta[3 + k] = dcal[k];
            }
            let (correction, p_s) = rts_step_blocks::<C, N>(
                &filtered.covariance,
                &predicted.covariance,
                &steps[i],
                &delta,
                &smoothed.covariance,
            )?;
            let mut dc = Calibration::<C>::zeros();
            for k in 0..C {
                dc[k] = correction[3 + k];
            }
            smoothed = Smoothed {
                attitude: reset(
                    &filtered.attitude,
                    &correction.fixed_rows::<3>(0).into_owned(),
                ),
                calibration: filtered.calibration + dc,
                covariance: p_s,
            };
            while r > 0 && records[r - 1].0 == i {
                r -= 1;
                let (_, time, fl) = records[r];
                reversed.push(smoothed.estimate(time, fl));
            }
        }
        next = Some(smoothed);
    }
    reversed.reverse();
    Ok((
        SmootherRun {
            estimates: reversed,
            checkpoints: checkpoints.len(),
            longest_interval_steps: longest,
        },
        at_split,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector, Matrix2, Vector2};

    /// The AVX2 variants ([`crate::estimators::wide`]) make the baseline's bits: the 15-state
    /// smoother (its forward EKF, propagations and updates, and its backward pass) over ten
    /// minutes of a simulated orbit, the split in the middle (the state handed to the next
    /// window too).
    /// This machine kind has AVX2; one without it cannot compare the two, and says so.
    #[test]
    fn the_avx2_variant_makes_the_same_bits() {
        use crate::estimators::C15;
        assert!(
            crate::estimators::wide::enabled(),
            "this CPU has no AVX2: the variant cannot be compared (the baseline runs)"
        );
        let mut sc = crate::scenario::Scenario::from_file(std::path::Path::new(
            "launch/scenarios/nominal.toml",
        ))
        .unwrap();
        sc.duration = 600.0;
        let d = crate::sim::Simulation::new(sc.sim_config().unwrap()).collect_all();
        let events = crate::estimators::events::merge(&d.gyro, &d.stars)
            .unwrap()
            .0;
        let tuning = FilterTuning {
            noise: sc.gyro.noise,
            ..FilterTuning::default()
        };
        let split = events.len() / 2;
        let (base, base_state) = crate::estimators::wide::baseline(|| {
            smooth_core::<C15, 15>(None, &events, tuning, split).unwrap()
        });
        let (wide, wide_state) = smooth_core::<C15, 15>(None, &events, tuning, split).unwrap();
        assert!(base.estimates.len() > 5000, "{}", base.estimates.len());
        let bits = |e: &[Estimate]| -> Vec<u64> {
            e.iter()
                .flat_map(|e| {
                    let q = e.attitude.quaternion().coords;
                    let s = e.attitude_sigma;
                    [q.x, q.y, q.z, q.w, s.x, s.y, s.z]
                        .into_iter()
                        .chain(e.calibration_sigma)
                })
                .map(f64::to_bits)
                .collect()
        };
        assert_eq!(bits(&base.estimates), bits(&wide.estimates));
        assert_eq!(base.estimates, wide.estimates);
        let dense = |f: &Ekf<C15>| -> Vec<u64> {
            let p: SMatrix<f64, 15, 15> = f.covariance().to_dense();
            p.iter().map(|v| v.to_bits()).collect()
        };
        let (b, w) = (base_state.unwrap(), wide_state.unwrap());
        assert_eq!(dense(&b), dense(&w));
        assert_eq!(b.attitude(), w.attitude());
    }

    #[test]
    fn storage_sizes_stay_as_documented() {
        use std::mem::size_of;
        assert!(size_of::<Ekf<12>>() <= 1900, "{}", size_of::<Ekf<12>>());
        assert!(size_of::<State<12>>() + size_of::<Transition<12>>() <= 2100);
        assert!(size_of::<Event>() <= 80, "{}", size_of::<Event>());
        assert!(size_of::<Estimate>() <= 272, "{}", size_of::<Estimate>());
    }

    /// A 2-state constant-velocity model observed in position: the forward Kalman filter plus
    /// `rts_step` must give the posterior of all states given all data, which for a linear
    /// Gaussian problem is the solution of one (block-tridiagonal) normal system.
    #[test]
    fn rts_equals_the_closed_form_posterior() {
        let n = 12;
        let dt = 0.7;
        let f = Matrix2::new(1.0, dt, 0.0, 1.0);
        let q = Matrix2::new(f64::powi(dt, 3) / 3.0, dt * dt / 2.0, dt * dt / 2.0, dt) * 0.04;
        let r = 0.25;
        let x0 = Vector2::new(1.0, -0.5);
        let p0 = Matrix2::new(2.0, 0.3, 0.3, 1.0);
        let y: Vec<f64> = (0..n)
            .map(|k| (k as f64 * 0.9).sin() * 3.0 + 0.1 * k as f64)
            .collect();

        // Forward Kalman filter (update at every k, then predict).
        let mut xf = Vec::new();
        let mut pf = Vec::new();
        let mut xp = vec![x0];
        let mut pp = vec![p0];
        for k in 0..n {
            let (x, p) = (xp[k], pp[k]);
            let s = p[(0, 0)] + r;
            let kg = p.column(0) / s;
            let x_up = x + kg * (y[k] - x[0]);
            let i_kh = Matrix2::identity() - kg * Vector2::new(1.0, 0.0).transpose();
            let p_up = i_kh * p * i_kh.transpose() + kg * kg.transpose() * r;
            xf.push(x_up);
            pf.push(p_up);
            xp.push(f * x_up);
            pp.push(f * p_up * f.transpose() + q);
        }
        // Backward.
        let mut xs = vec![Vector2::zeros(); n];
        let mut ps = vec![Matrix2::zeros(); n];
        xs[n - 1] = xf[n - 1];
        ps[n - 1] = pf[n - 1];
        for k in (0..n - 1).rev() {
            let delta = xs[k + 1] - xp[k + 1];
            let (corr, p) = rts_step(&pf[k], &pp[k + 1], &f, &delta, &ps[k + 1]).unwrap();
            xs[k] = xf[k] + corr;
            ps[k] = p;
        }

        // Closed form: minimise the joint negative log-likelihood over all 2n states.
        let dim = 2 * n;
        let mut info = DMatrix::<f64>::zeros(dim, dim);
        let mut rhs = DVector::<f64>::zeros(dim);
        let add = |info: &mut DMatrix<f64>, i: usize, j: usize, m: &Matrix2<f64>| {
            for a in 0..2 {
                for b in 0..2 {
                    info[(2 * i + a, 2 * j + b)] += m[(a, b)];
                }
            }
        };
        let p0i = p0.try_inverse().unwrap();
        let qi = q.try_inverse().unwrap();
        add(&mut info, 0, 0, &p0i);
        let prior = p0i * x0;
        rhs[0] += prior[0];
        rhs[1] += prior[1];
        for k in 0..n {
            info[(2 * k, 2 * k)] += 1.0 / r;
            rhs[2 * k] += y[k] / r;
            if k + 1 < n {
                add(&mut info, k, k, &(f.transpose() * qi * f));
                add(&mut info, k + 1, k + 1, &qi);
                add(&mut info, k, k + 1, &(-f.transpose() * qi));
                add(&mut info, k + 1, k, &(-qi * f));
            }
        }
        let cov = info.clone().try_inverse().unwrap();
        let mean = &cov * rhs;
        for k in 0..n {
            for a in 0..2 {
                assert!((xs[k][a] - mean[2 * k + a]).abs() < 1e-9, "mean k={k}");
                for b in 0..2 {
                    let c = cov[(2 * k + a, 2 * k + b)];
                    assert!((ps[k][(a, b)] - c).abs() < 1e-9, "cov k={k}");
                }
            }
        }
    }
}
