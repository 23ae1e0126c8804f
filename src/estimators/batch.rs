//! Batch least squares with 6 and 15 states over an interval (algorithms.md §5; dissertation
//! §2.4, eqs. 2.53–2.58).
//!
//! The state is the attitude at the epoch (the first valid star frame) and a constant
//! calibration; the trajectory is the gyro-only propagation of §4 from it, with no process
//! noise, so random-walk errors stay in the solution. The normal equations are iterated with a
//! Levenberg–Marquardt safeguard: a step is kept only if the cost does not increase, otherwise
//! it is damped and tried again (plain Gauss–Newton diverges for 15 states with the Table 6.1
//! rate random walk). Every run reports whether it converged; the estimates of a run that did
//! not converge are flagged.

use nalgebra::{Matrix3, SMatrix, SVector};

use super::ekf::reset;
use super::events::Event;
use super::model::{Calibration, calibration_estimate, corrected_rate, transition};
use super::{Estimate, EstimateError, FilterTuning, flags};
use crate::attitude::{Quat, propagate, small_angle_error};
use crate::telemetry::StarMeasurement;
use crate::time::MissionTime;

/// Iteration limits of the batch (eq. 2.58).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchSettings {
    /// Stop when every `|δx_l| / σ_l` is below this (default 1e-3).
    pub tolerance: f64,
    /// Or when an accepted step lowers the cost by less than this fraction of it (default
    /// 1e-10): the minimum is reached to the cost's own precision, however the steps look
    /// (on a long window the step ratio can hover above its tolerance for dozens of steps
    /// that change nothing).
    pub cost_tolerance: f64,
    /// Give up after this many accepted or rejected steps (default 40).
    pub max_iterations: usize,
}

impl Default for BatchSettings {
    fn default() -> Self {
        BatchSettings {
            tolerance: 1e-3,
            cost_tolerance: 1e-10,
            max_iterations: 40,
        }
    }
}

/// How the iteration ended: never a silent non-converged answer.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvergenceReport {
    /// Steps tried (accepted and rejected).
    pub iterations: usize,
    /// Steps rejected because the cost rose (each followed by more damping).
    pub rejected_steps: usize,
    /// Cost `Σ zᵀR⁻¹z + prior term` at the solution (dimensionless, ~ number of residuals).
    pub final_cost: f64,
    /// Number of star residuals (3 per frame).
    pub residuals: usize,
    /// Whether the step or the cost criterion was met.
    pub converged: bool,
    /// The largest `|δx_l| / σ_l` of the last step.
    pub last_step_ratio: f64,
}

/// The result of a batch run.
#[derive(Debug, Clone)]
pub struct BatchRun {
    /// One estimate per gyro epoch from the epoch (first valid star) on.
    pub estimates: Vec<Estimate>,
    /// The iteration's outcome.
    pub report: ConvergenceReport,
}

/// What one pass over the data gives for a candidate state.
struct Pass<const N: usize> {
    cost: f64,
    info: SMatrix<f64, N, N>,
    rhs: SVector<f64, N>,
    residuals: usize,
}

struct Candidate<const C: usize> {
    attitude: Quat,
    calibration: Calibration<C>,
}

/// `Φ(t, t_e)` restricted to the attitude rows: `[Φaa, Φac]`.
struct Sensitivity<const C: usize> {
    aa: Matrix3<f64>,
    ac: SMatrix<f64, 3, C>,
}

impl<const C: usize> Sensitivity<C> {
    fn identity() -> Self {
        Sensitivity {
            aa: Matrix3::identity(),
            ac: SMatrix::zeros(),
        }
    }

    fn dense<const N: usize>(&self) -> SMatrix<f64, 3, N> {
        let mut h = SMatrix::<f64, 3, N>::zeros();
        h.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.aa);
        for i in 0..3 {
            for j in 0..C {
                h[(i, 3 + j)] = self.ac[(i, j)];
            }
        }
        h
    }
}

/// Walks the events from the epoch with a fixed state, calling `at_star` with the propagated
/// attitude and sensitivity at each frame and `at_record` at each gyro epoch.
fn walk<const C: usize>(
    events: &[Event],
    state: &Candidate<C>,
    mut at_star: impl FnMut(&Quat, &Sensitivity<C>, &StarMeasurement),
    mut at_record: impl FnMut(MissionTime, &Quat, &Sensitivity<C>, bool),
) {
    let mut q = state.attitude;
    let mut s = Sensitivity::<C>::identity();
    let mut star_here = false;
    for event in events {
        match event {
            Event::Star { measurement, .. } => {
                at_star(&q, &s, measurement);
                star_here = true;
            }
            Event::Record { time, .. } => {
                at_record(*time, &q, &s, star_here);
                star_here = false;
            }
            Event::Propagate { rate, dt, .. } => {
                let (u, w) = corrected_rate(&state.calibration, rate);
                let t = transition(&state.calibration, &u, &w, *dt);
                s = Sensitivity {
                    aa: t.phi11 * s.aa,
                    ac: t.phi11 * s.ac + t.phi12,
                };
                q = propagate(&q, &(w * *dt));
            }
        }
    }
}

/// The covariance of the solution: the inverse of the information matrix.
fn covariance<const N: usize>(
    info: &SMatrix<f64, N, N>,
) -> Result<SMatrix<f64, N, N>, EstimateError> {
    Ok(info
        .cholesky()
        .ok_or(EstimateError::NotPositiveDefinite {
            what: "batch information matrix",
        })?
        .inverse())
}

/// Runs the batch over `events`: the epoch is the first valid star frame, the prior is the
/// EKF's initialisation (`P0` of algorithms.md §4). `N` must be `3 + C`.
pub fn batch<const C: usize, const N: usize>(
    events: &[Event],
    tuning: &FilterTuning,
    settings: &BatchSettings,
) -> Result<BatchRun, EstimateError> {
    assert_eq!(N, 3 + C, "batch::<C, N> needs N = 3 + C");
    let first = events
        .iter()
        .position(|e| matches!(e, Event::Star { .. }))
        .ok_or(EstimateError::NoValidStar)?;
    let Event::Star { measurement, .. } = events[first] else {
        unreachable!("position found a star event")
    };
    let events = &events[first..];

    // Prior X̄ with P̄ = diag(σ_star², σ_b0², σ_c0²).
    let prior = Candidate::<C> {
        attitude: measurement.attitude,
        calibration: Calibration::<C>::zeros(),
    };
    let mut prior_info = SMatrix::<f64, N, N>::zeros();
    for i in 0..N {
        let sigma = match i {
            0..3 => tuning
                .initial_attitude_sigma
                .unwrap_or(measurement.sigma_rad[i]),
            3..6 => tuning.initial_bias_sigma,
            _ => tuning.initial_calibration_sigma,
        };
        prior_info[(i, i)] = 1.0 / (sigma * sigma);
    }
    let prior_offset = |x: &Candidate<C>| -> SVector<f64, N> {
        let mut d = SVector::<f64, N>::zeros();
        d.fixed_rows_mut::<3>(0)
            .copy_from(&small_angle_error(&x.attitude, &prior.attitude));
        for k in 0..C {
            d[3 + k] = prior.calibration[k] - x.calibration[k];
        }
        d
    };
    let evaluate = |x: &Candidate<C>| -> Pass<N> {
        let offset = prior_offset(x);
        let mut pass = Pass {
            cost: (offset.transpose() * prior_info * offset)[(0, 0)],
            info: prior_info,
            rhs: prior_info * offset,
            residuals: 0,
        };
        walk(
            events,
            x,
            |q, s, m| {
                let z = small_angle_error(q, &m.attitude);
                let h = s.dense::<N>();
                let w = Matrix3::from_diagonal(&m.sigma_rad.map(|v| 1.0 / (v * v)));
                pass.info += h.transpose() * w * h;
                pass.rhs += h.transpose() * (w * z);
                pass.cost += (z.transpose() * w * z)[(0, 0)];
                pass.residuals += 3;
            },
            |_, _, _, _| {},
        );
        pass
    };
    let step_to = |x: &Candidate<C>, dx: &SVector<f64, N>| -> Candidate<C> {
        let mut dc = Calibration::<C>::zeros();
        for k in 0..C {
            dc[k] = dx[3 + k];
        }
        Candidate {
            attitude: reset(&x.attitude, &dx.fixed_rows::<3>(0).into_owned()),
            calibration: x.calibration + dc,
        }
    };

    let mut x = Candidate {
        attitude: prior.attitude,
        calibration: prior.calibration,
    };
    let mut pass = evaluate(&x);
    let mut lambda = 0.0;
    let mut report = ConvergenceReport {
        iterations: 0,
        rejected_steps: 0,
        final_cost: pass.cost,
        residuals: pass.residuals,
        converged: false,
        last_step_ratio: f64::INFINITY,
    };
    while report.iterations < settings.max_iterations {
        report.iterations += 1;
        let mut a = pass.info;
        for i in 0..N {
            a[(i, i)] *= 1.0 + lambda;
        }
        let chol = a.cholesky().ok_or(EstimateError::NotPositiveDefinite {
            what: "batch normal matrix",
        })?;
        let dx = chol.solve(&pass.rhs);
        let candidate = step_to(&x, &dx);
        let next = evaluate(&candidate);
        tracing::trace!(
            step = report.iterations,
            lambda,
            cost = pass.cost,
            next = next.cost,
            "batch step"
        );
        if next.cost <= pass.cost {
            // σ_l from the undamped information at the accepted point.
            let cov = covariance(&next.info)?;
            report.last_step_ratio = (0..N)
                .map(|l| dx[l].abs() / cov[(l, l)].sqrt())
                .fold(0.0, f64::max);
            let gain = (pass.cost - next.cost) / pass.cost.max(f64::MIN_POSITIVE);
            x = candidate;
            pass = next;
            lambda *= 0.1;
            if report.last_step_ratio < settings.tolerance || gain < settings.cost_tolerance {
                report.converged = true;
                break;
            }
        } else {
            report.rejected_steps += 1;
            lambda = if lambda == 0.0 { 1e-4 } else { lambda * 10.0 };
        }
    }
    report.final_cost = pass.cost;
    report.residuals = pass.residuals;

    let cov = covariance(&pass.info)?;
    let calibration = calibration_estimate(&x.calibration);
    let mut calibration_sigma = [0.0; 12];
    for (k, s) in calibration_sigma.iter_mut().enumerate().take(C) {
        *s = cov[(3 + k, 3 + k)].sqrt();
    }
    let flag = if report.converged {
        0
    } else {
        flags::NOT_CONVERGED
    };
    let mut estimates = Vec::new();
    walk(
        events,
        &x,
        |_, _, _| {},
        |time, q, s, star_here| {
            let h = s.dense::<N>();
            let p = h * cov * h.transpose();
            estimates.push(Estimate {
                time,
                attitude: *q,
                attitude_sigma: p.diagonal().map(|v| v.max(0.0).sqrt()),
                calibration,
                calibration_sigma,
                flags: flag | if star_here { flags::STAR_UPDATE } else { 0 },
            });
        },
    );
    Ok(BatchRun { estimates, report })
}

#[cfg(test)]
mod tests {
    use nalgebra::{Matrix2, Vector2, Vector3};

    use super::*;
    use crate::attitude::{propagate, rotq};
    use crate::time::NS_PER_S;

    /// A static gyro (measured rate 0, 1 s steps over `span_s`) and star frames every
    /// `star_every` s whose attitude is `q0` turned about body z by `angle(t)`; all rotations
    /// share one axis, so they commute and the problem in (epoch angle, bias) is exactly the
    /// straight-line fit of `angle(t)`, up to the O(Δ³) of `2 sin(Δ/2)` ≈ Δ.
    fn about_z(span_s: i64, star_every: i64, angle: impl Fn(i64) -> f64) -> (Quat, Vec<Event>) {
        let q0 = rotq(&Vector3::new(0.3, -0.2, 1.0));
        let sigma = Vector3::new(1e-6, 1e-6, 2e-6);
        let mut events = Vec::new();
        for k in 0..=span_s {
            let time = MissionTime(k * NS_PER_S);
            if k % star_every == 0 {
                let measurement = StarMeasurement {
                    attitude: propagate(&q0, &Vector3::new(0.0, 0.0, angle(k))),
                    sigma_rad: sigma,
                    stars: 0,
                };
                events.push(Event::Star { time, measurement });
            }
            events.push(Event::Record {
                time,
                coasted: false,
            });
            if k < span_s {
                events.push(Event::Propagate {
                    rate: Vector3::zeros(),
                    dt: 1.0,
                    end: MissionTime((k + 1) * NS_PER_S),
                });
            }
        }
        (q0, events)
    }

    /// The batch of a linear problem equals its closed-form weighted least squares.
    ///
    /// The truth turns at 1e-6 rad/s about z while the gyro reads 0, so the bias is −1e-6
    /// rad/s; the frames carry fixed errors of up to 3e-6 rad. With the epoch angle `a` and the
    /// slope `s = −b_z`, the batch minimises `w (φ₀ − a)²` (the prior: the first frame) `+
    /// Σ w (φᵢ − a − s tᵢ)² + s²/σ_b²`, whose normal matrix `A` and right side are written out
    /// below; the solution is `A⁻¹ r` and its covariance `A⁻¹`. Tolerances: the angles are
    /// ≤ 3e-4 rad, so `2 sin(Δ/2)` differs from Δ by < 1e-12 rad, 1e-6 of σ.
    #[test]
    fn a_linear_problem_gives_its_closed_form_answer() {
        let noise = [
            0.0, 2.5e-6, -1.5e-6, 3e-6, -0.5e-6, 1e-6, -2e-6, 0.5e-6, -3e-6, 2e-6, 0.0,
        ];
        let rate = 1e-6;
        let phi = |k: i64| rate * k as f64 + noise[(k / 20) as usize];
        let (q0, events) = about_z(200, 20, phi);
        let tuning = FilterTuning::default();
        let run = batch::<3, 6>(&events, &tuning, &BatchSettings::default()).unwrap();
        assert!(run.report.converged, "{:?}", run.report);
        assert_eq!(run.report.residuals, 3 * 11);

        let w = 1.0 / (2e-6f64 * 2e-6);
        let wb = 1.0 / (tuning.initial_bias_sigma * tuning.initial_bias_sigma);
        let mut a = Matrix2::new(w, 0.0, 0.0, wb);
        let mut r = Vector2::new(w * phi(0), 0.0);
        for k in (0..=200).step_by(20) {
            let t = k as f64;
            a += Matrix2::new(w, w * t, w * t, w * t * t);
            r += Vector2::new(w * phi(k), w * t * phi(k));
        }
        let cov = a.try_inverse().unwrap();
        let x = cov * r;
        let (angle, slope) = (x[0], x[1]);

        let first = &run.estimates[0];
        let last = run.estimates.last().unwrap();
        assert_eq!(run.estimates.len(), 201);
        let err = small_angle_error(&q0, &first.attitude);
        assert!((err.z - angle).abs() < 1e-12, "{} vs {angle}", err.z);
        assert!(err.x.abs() < 1e-15 && err.y.abs() < 1e-15, "{err}");
        let bias = first.calibration.bias;
        assert!((bias.z + slope).abs() < 1e-15, "{} vs {}", bias.z, -slope);
        // x and y carry round-off only (1e-17 rad/s seen; 1e-9 of the z bias).
        assert!(bias.x.abs() < 1e-15 && bias.y.abs() < 1e-15, "{bias}");
        // The slope is near the truth (the noise moves it by ~1e-8 rad/s): the sign is right.
        assert!((slope - rate).abs() < 0.05 * rate, "{slope}");
        // Covariance: of the epoch angle, the bias, and at t = 200 s of a + 200 s.
        let rel = |got: f64, want: f64| (got / want - 1.0).abs();
        assert!(rel(first.attitude_sigma.z, cov[(0, 0)].sqrt()) < 1e-9);
        assert!(rel(first.calibration_sigma[2], cov[(1, 1)].sqrt()) < 1e-9);
        let at_end = cov[(0, 0)] + 2.0 * 200.0 * cov[(0, 1)] + 200.0 * 200.0 * cov[(1, 1)];
        assert!(rel(last.attitude_sigma.z, at_end.sqrt()) < 1e-9);
        // The cost at the solution: prior plus star residuals.
        let cost = w * (phi(0) - angle).powi(2)
            + wb * slope * slope
            + (0..=200)
                .step_by(20)
                .map(|k| w * (phi(k) - angle - slope * k as f64).powi(2))
                .sum::<f64>();
        assert!(
            rel(run.report.final_cost, cost) < 1e-6,
            "{:?} vs {cost}",
            run.report
        );
    }

    /// With a step tolerance no step can meet, the cost criterion ends the iteration as soon
    /// as a step changes the cost by less than 1e-10 of it, at the same solution; without it
    /// (a cost tolerance of 0) the batch runs to its 40 steps and says it did not converge.
    #[test]
    fn the_cost_criterion_stops_a_finished_iteration() {
        let noise = [
            0.0, 2.5e-6, -1.5e-6, 3e-6, -0.5e-6, 1e-6, -2e-6, 0.5e-6, -3e-6, 2e-6, 0.0,
        ];
        let (_, events) = about_z(200, 20, |k| 1e-6 * k as f64 + noise[(k / 20) as usize]);
        let tuning = FilterTuning::default();
        let reference = batch::<3, 6>(&events, &tuning, &BatchSettings::default()).unwrap();
        let strict = BatchSettings {
            tolerance: 0.0,
            ..BatchSettings::default()
        };
        let run = batch::<3, 6>(&events, &tuning, &strict).unwrap();
        assert!(run.report.converged, "{:?}", run.report);
        assert!(run.report.iterations <= 5, "{:?}", run.report);
        let (a, b) = (&run.estimates[0], &reference.estimates[0]);
        // The same minimum: the attitudes agree to well below the 2e-6 rad frame sigma.
        assert!(small_angle_error(&a.attitude, &b.attitude).norm() < 1e-12);
        let never = BatchSettings {
            tolerance: 0.0,
            cost_tolerance: 0.0,
            ..BatchSettings::default()
        };
        let run = batch::<3, 6>(&events, &tuning, &never).unwrap();
        assert!(!run.report.converged, "{:?}", run.report);
        assert_eq!(run.report.iterations, 40);
    }

    /// A strongly non-linear problem: the truth turns at 0.014 rad/s about z (2.8 rad over
    /// the span, a frame every second) while the gyro reads 0. About the prior (zero bias) the
    /// late residuals `2 sin(Δ/2)` have a slope of only cos(1.4) ≈ 0.17, so the undamped
    /// Gauss–Newton step overshoots and the cost rises. The safeguard must reject those steps
    /// and still reach the truth; accepting them lands elsewhere.
    #[test]
    fn the_damping_safeguard_rejects_steps_that_raise_the_cost() {
        let rate = 0.014;
        let (q0, events) = about_z(200, 1, |k| rate * k as f64);
        let tuning = FilterTuning {
            initial_bias_sigma: 1.0,
            ..FilterTuning::default()
        };
        let settings = BatchSettings::default();
        let run = batch::<3, 6>(&events, &tuning, &settings).unwrap();
        assert!(run.report.rejected_steps > 0, "{:?}", run.report);
        assert!(run.report.converged, "{:?}", run.report);
        let first = &run.estimates[0];
        // Noise-free frames: the solution is the truth to the step tolerance (1e-3 σ).
        assert!(
            (first.calibration.bias.z + rate).abs() < 1e-3 * first.calibration_sigma[2] + 1e-15,
            "{} vs {}",
            first.calibration.bias.z,
            -rate
        );
        assert!(small_angle_error(&q0, &first.attitude).norm() < 1e-9);
        // What is left of the cost is the prior's pull on the bias, (b / σ_b)².
        assert!(
            (run.report.final_cost - rate * rate).abs() < 1e-9,
            "{:?}",
            run.report
        );
    }
}
