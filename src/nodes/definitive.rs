//! The definitive product's smoother as the filter node runs it: the windowed RTS smoother
//! ([`crate::estimators::windowed`]) over the filter's merged events, each smoothed row with
//! the corrected body rate of its gyro sample, as the attitude message carries it.
//!
//! The ekf node and `run --offline` feed it the same events in the same order, so the two
//! make the same rows bit for bit.

use std::collections::VecDeque;

use nalgebra::Vector3;

use crate::estimators::events::Event;
use crate::estimators::windowed::WindowedSmoother;
use crate::estimators::{C6, C15, Estimate, EstimateError, FilterTuning};

/// An estimate with the body rate of its gyro sample, rad/s (measured, or corrected by the
/// estimate's calibration: each use says which).
pub type RatedEstimate = (Estimate, Vector3<f64>);

/// What the two state sizes of the windowed smoother have in common.
trait Window: std::fmt::Debug + Send {
    fn push(&mut self, event: &Event, out: &mut Vec<Estimate>) -> Result<(), EstimateError>;
    fn finish(&mut self, out: &mut Vec<Estimate>) -> Result<(), EstimateError>;
    fn held(&self) -> usize;
}

impl<const C: usize, const N: usize> Window for WindowedSmoother<C, N> {
    fn push(&mut self, event: &Event, out: &mut Vec<Estimate>) -> Result<(), EstimateError> {
        WindowedSmoother::push(self, event, out)
    }
    fn finish(&mut self, out: &mut Vec<Estimate>) -> Result<(), EstimateError> {
        WindowedSmoother::finish(self, out)
    }
    fn held(&self) -> usize {
        WindowedSmoother::held(self)
    }
}

/// The definitive smoother of a filter of 6 or 15 states.
#[derive(Debug)]
pub struct DefinitiveSmoother {
    window: Box<dyn Window>,
    /// Measured rates (rad/s) of the filter's estimates not yet smoothed, by epoch (ns).
    rates: VecDeque<(i64, Vector3<f64>)>,
    smoothed: Vec<Estimate>,
}

impl DefinitiveSmoother {
    /// A smoother over the `states`-state filter (6 or 15; anything else is 15) with `tuning`,
    /// releasing each row at least `lag_s` s of mission time after it in blocks of `step_s`.
    pub fn new(states: u8, tuning: FilterTuning, lag_s: f64, step_s: f64) -> Self {
        let window: Box<dyn Window> = if states == 6 {
            Box::new(WindowedSmoother::<C6, 6>::new(tuning, lag_s, step_s))
        } else {
            Box::new(WindowedSmoother::<C15, 15>::new(tuning, lag_s, step_s))
        };
        DefinitiveSmoother {
            window,
            rates: VecDeque::new(),
            smoothed: Vec::new(),
        }
    }

    /// Events (and merged events) held, for memory accounting.
    pub fn held(&self) -> usize {
        self.window.held() + self.rates.len()
    }

    /// The filter's latest output: its estimates with their measured rates and the events
    /// behind them (from [`crate::nodes::filter_node::FilterNode::poll_measured`]). Appends the
    /// rows made final, each with its corrected rate, to `out`.
    pub fn push(
        &mut self,
        estimates: &[RatedEstimate],
        events: &[Event],
        out: &mut Vec<RatedEstimate>,
    ) -> Result<(), EstimateError> {
        self.rates
            .extend(estimates.iter().map(|(e, r)| (e.time.ns(), *r)));
        self.smoothed.clear();
        for e in events {
            self.window.push(e, &mut self.smoothed)?;
        }
        self.emit(out);
        Ok(())
    }

    /// Both streams have ended: the rows still held, smoothed with all the data.
    pub fn finish(&mut self, out: &mut Vec<RatedEstimate>) -> Result<(), EstimateError> {
        self.smoothed.clear();
        self.window.finish(&mut self.smoothed)?;
        self.emit(out);
        Ok(())
    }

    fn emit(&mut self, out: &mut Vec<RatedEstimate>) {
        for e in self.smoothed.drain(..) {
            while self.rates.front().is_some_and(|(t, _)| *t < e.time.ns()) {
                self.rates.pop_front();
            }
            let measured = self
                .rates
                .front()
                .filter(|(t, _)| *t == e.time.ns())
                .map_or(Vector3::zeros(), |(_, r)| *r);
            out.push((e, e.calibration.corrected_rate(&measured)));
        }
    }
}
