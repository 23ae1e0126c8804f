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
    /// Give up after this many accepted or rejected steps (default 40).
    pub max_iterations: usize,
}

impl Default for BatchSettings {
    fn default() -> Self {
        BatchSettings {
            tolerance: 1e-3,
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
    /// Whether the step criterion was met.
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
            0..3 => measurement.sigma_rad[i],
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
        if next.cost <= pass.cost {
            // σ_l from the undamped information at the accepted point.
            let cov = covariance(&next.info)?;
            report.last_step_ratio = (0..N)
                .map(|l| dx[l].abs() / cov[(l, l)].sqrt())
                .fold(0.0, f64::max);
            x = candidate;
            pass = next;
            lambda *= 0.1;
            if report.last_step_ratio < settings.tolerance {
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
