//! The windowed RTS smoother of the definitive product: the fixed-interval smoother of
//! [`super::smoother`] run over a sliding window of the stream, so that memory stays bounded and
//! rows leave a fixed lag of mission time after their data.
//!
//! **The window rule.** Rows are released in blocks of `step` s of mission time, the first
//! block starting at the first gyro epoch. Block `[S, S + step)` is released when the first
//! epoch at or after `S + step + lag` arrives: the smoother then runs forward from the filter
//! state at `S` (kept from the previous block's forward pass) over every event up to that
//! epoch, and backward from there. Each released row is thus smoothed with at least `lag` and
//! less than `lag + step` s of data after it; the last blocks, at the end of the stream, with
//! all there is. A row's smoothed value is the RTS estimate conditioned on the data up to its
//! block's window end, which converges on the whole-span smoother's as the lag grows (the
//! cost is measured in docs/accuracy.md, "The definitive product").
//!
//! The forward EKF runs once over the stream, as the events come ([`super::smoother`]'s
//! forward pass, keeping a checkpoint after each star update); a block's release runs only the
//! backward pass, which re-propagates from those checkpoints, and the filter's state at the
//! cut, re-propagated on the way, becomes the next window's first checkpoint. The trigger and
//! the cut depend only on the events' mission times, never on how they were batched, so a
//! streamed run and an offline run give the same rows bit for bit.
//!
//! **Cost.** Each block re-runs the backward pass (its re-propagation and RTS steps) over
//! `step + lag` s to release `step` s: `(step + lag) / step` times the backward work of one
//! whole-span smoother (2× at the defaults, lag = step = 1500 s), plus one forward EKF. An
//! earlier version also re-ran the forward pass over each window, a tenth of the smoother's
//! time. Memory: the window's events (≤ 80 B each, ~21 per second) and checkpoints (≤ 1.9 kB
//! after each star update), ≈ 12 MB for a 3000 s window of the 15-state filter at 1 Hz stars,
//! plus, during a block, 2.1 kB per gyro step of the longest checkpoint interval (the longest
//! starless stretch inside the window).

use super::events::Event;
use super::smoother::{Forward, smooth_backward};
use super::{Estimate, EstimateError, FilterTuning};
use crate::time::MissionTime;

/// Default lag of the definitive product, s of mission time (`[product] lag`).
pub const DEFAULT_LAG_S: f64 = 1500.0;

/// The smoother over a sliding window. `N` must be `3 + C`.
#[derive(Debug, Clone)]
pub struct WindowedSmoother<const C: usize, const N: usize> {
    lag_ns: i64,
    step_ns: i64,
    /// The forward EKF over the stream so far, its checkpoints those of `events` (the
    /// first, the filter's state before `events[0]`; none before the first valid star frame).
    forward: Forward<C>,
    /// The events not yet released, in stream order.
    events: Vec<Event>,
    /// The end of the block to release next (set at the first gyro epoch).
    cut: Option<i64>,
    /// Whether the forward filter's states are handed in ([`WindowedSmoother::push_given`])
    /// or computed here ([`WindowedSmoother::push`]); set by the first event.
    fed: Option<bool>,
}

impl<const C: usize, const N: usize> WindowedSmoother<C, N> {
    /// A smoother releasing each row at least `lag_s` s of mission time after it, in blocks of
    /// `step_s` s (both positive, whole nanoseconds).
    pub fn new(tuning: FilterTuning, lag_s: f64, step_s: f64) -> Self {
        assert_eq!(N, 3 + C, "WindowedSmoother::<C, N> needs N = 3 + C");
        WindowedSmoother {
            lag_ns: (lag_s * 1e9).round() as i64,
            step_ns: ((step_s * 1e9).round() as i64).max(1),
            forward: Forward::new(None, tuning),
            events: Vec::new(),
            cut: None,
            fed: None,
        }
    }

    /// Events held (the window), for memory accounting.
    pub fn held(&self) -> usize {
        self.events.len()
    }

    /// The next merged event (stream order); appends the rows it makes final to `out`.
    pub fn push(&mut self, event: &Event, out: &mut Vec<Estimate>) -> Result<(), EstimateError> {
        if self.fed == Some(true) {
            return Err(EstimateError::UpdatesMismatch { given: 0, stars: 1 });
        }
        self.fed = Some(false);
        self.forward.step(self.events.len(), event)?;
        self.take(event, out)
    }

    /// Adds `event` (the forward pass has taken it) to the window; releases a block when due.
    fn take(&mut self, event: &Event, out: &mut Vec<Estimate>) -> Result<(), EstimateError> {
        self.events.push(*event);
        let Event::Record { time, .. } = event else {
            return Ok(());
        };
        let cut = *self
            .cut
            .get_or_insert(time.ns().saturating_add(self.step_ns));
        if time.ns() >= cut.saturating_add(self.lag_ns) {
            self.release(cut, out)?;
            self.cut = Some(cut.saturating_add(self.step_ns));
        }
        Ok(())
    }

    /// As [`WindowedSmoother::push`] for each of `events`, but the forward filter runs
    /// elsewhere: `updates` is that filter (the same tuning, over the same events) after each
    /// of their star frames, in order — the filter node's ([`super::ekf::EkfStream::keep_updates`]).
    /// It saves the smoother a pass of the EKF over the stream and makes the same rows. A
    /// smoother takes its events one way or the other all along.
    pub fn push_given(
        &mut self,
        events: &[Event],
        updates: Vec<super::ekf::Ekf<C>>,
        out: &mut Vec<Estimate>,
    ) -> Result<(), EstimateError> {
        let stars = events
            .iter()
            .filter(|e| matches!(e, Event::Star { .. }))
            .count();
        if stars != updates.len() || self.fed == Some(false) {
            return Err(EstimateError::UpdatesMismatch {
                given: updates.len(),
                stars,
            });
        }
        self.fed = Some(true);
        let mut updates = updates.into_iter();
        for event in events {
            let given = match event {
                Event::Star { .. } => updates.next(),
                _ => None,
            };
            self.forward.step_given(self.events.len(), event, given);
            self.take(event, out)?;
        }
        Ok(())
    }

    /// The stream has ended: every row still held, smoothed with all the data there is.
    pub fn finish(&mut self, out: &mut Vec<Estimate>) -> Result<(), EstimateError> {
        self.release(i64::MAX, out)?;
        self.cut = None;
        Ok(())
    }

    /// Smooths the window and releases the rows before `cut`: the events up to the last
    /// record before it are dropped, and the filter state after them becomes the window's
    /// start.
    fn release(&mut self, cut: i64, out: &mut Vec<Estimate>) -> Result<(), EstimateError> {
        let split = self
            .events
            .iter()
            .rposition(|e| matches!(e, Event::Record { time, .. } if time.ns() < cut))
            .map_or(0, |i| i + 1);
        if split == 0 {
            return Ok(());
        }
        let mut at_split = None;
        if self.forward.started() {
            let (run, state) =
                smooth_backward::<C, N>(self.forward.checkpoints(), &self.events, split)?;
            out.extend(
                run.estimates
                    .into_iter()
                    .filter(|e| e.time < MissionTime(cut)),
            );
            at_split = state;
        }
        self.forward.rebase(split, at_split);
        self.events.drain(..split);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimators::C15;
    use crate::estimators::smoother::smooth;

    fn simulate(name: &str, duration: Option<f64>) -> (crate::sim::SimData, FilterTuning) {
        let mut s = crate::scenario::Scenario::from_file(std::path::Path::new(&format!(
            "launch/scenarios/{name}.toml"
        )))
        .unwrap();
        if let Some(d) = duration {
            s.duration = d;
        }
        let tuning = FilterTuning {
            noise: s.gyro.noise,
            ..FilterTuning::default()
        };
        (
            crate::sim::Simulation::new(s.sim_config().unwrap()).collect_all(),
            tuning,
        )
    }

    fn events(name: &str, duration: f64) -> Vec<Event> {
        let (d, _) = simulate(name, Some(duration));
        crate::estimators::events::merge(&d.gyro, &d.stars)
            .unwrap()
            .0
    }

    fn windowed(events: &[Event], lag: f64, step: f64, batch: usize) -> Vec<Estimate> {
        windowed_tuned(events, FilterTuning::default(), lag, step, batch)
    }

    fn windowed_tuned(
        events: &[Event],
        tuning: FilterTuning,
        lag: f64,
        step: f64,
        batch: usize,
    ) -> Vec<Estimate> {
        let mut w = WindowedSmoother::<C15, 15>::new(tuning, lag, step);
        let mut out = Vec::new();
        for chunk in events.chunks(batch) {
            for e in chunk {
                w.push(e, &mut out).unwrap();
            }
        }
        w.finish(&mut out).unwrap();
        out
    }

    /// A window longer than the run is the whole-span smoother, bit for bit; rows come out
    /// once each, in time order, whatever the batching.
    #[test]
    fn a_window_longer_than_the_run_is_the_whole_span_smoother() {
        let ev = events("nominal", 400.0);
        let whole = smooth::<C15, 15>(&ev, FilterTuning::default())
            .unwrap()
            .estimates;
        assert_eq!(windowed(&ev, 1000.0, 1000.0, 7), whole);
    }

    /// Rows leave a block at a time, each with at least `lag` and less than `lag + step` s of
    /// data after it (the last blocks, at the end of the stream, excepted).
    #[test]
    fn rows_wait_between_lag_and_lag_plus_step() {
        let ev = events("nominal", 400.0);
        let (lag, step) = (60.0, 25.0);
        let mut w = WindowedSmoother::<C15, 15>::new(FilterTuning::default(), lag, step);
        let mut out = Vec::new();
        let mut blocks = 0;
        for e in &ev {
            let before = out.len();
            w.push(e, &mut out).unwrap();
            let Event::Record { time, .. } = e else {
                assert_eq!(out.len(), before, "only a gyro epoch releases rows");
                continue;
            };
            if out.len() > before {
                blocks += 1;
                let now = time.ns() as f64 * 1e-9;
                let oldest = out[before].time.ns() as f64 * 1e-9;
                let newest = out[out.len() - 1].time.ns() as f64 * 1e-9;
                assert!(now - newest >= lag, "{newest} released at {now}");
                assert!(
                    now - oldest < lag + step + 0.1,
                    "{oldest} released at {now}"
                );
            }
        }
        assert!(blocks >= 12, "{blocks} blocks");
    }

    /// Short windows: every epoch once and in order, and the rows do not depend on how the
    /// events were batched (the streamed run's batches are not the offline run's).
    #[test]
    fn rows_are_released_once_in_order_whatever_the_batching() {
        let ev = events("nominal", 400.0);
        let whole = smooth::<C15, 15>(&ev, FilterTuning::default())
            .unwrap()
            .estimates;
        let a = windowed(&ev, 60.0, 25.0, 1);
        let b = windowed(&ev, 60.0, 25.0, 333);
        assert_eq!(a, b);
        let times: Vec<_> = a.iter().map(|e| e.time).collect();
        let want: Vec<_> = whole.iter().map(|e| e.time).collect();
        assert_eq!(times, want);
        let flags = |v: &[Estimate]| v.iter().map(|e| e.flags).collect::<Vec<_>>();
        assert_eq!(flags(&a), flags(&whole));
        // The last block, smoothed with everything, is the whole-span smoother's.
        assert_eq!(a.last(), whole.last());
    }

    /// Given the filter's states after its star updates (the filter node's, over the same
    /// events in its own batches), the smoother makes the rows it makes running the filter
    /// itself, bit for bit; states that do not match the events' star frames are an error.
    #[test]
    fn given_the_filters_states_it_makes_the_same_rows() {
        use crate::estimators::ekf::EkfStream;
        let ev = events("nominal", 400.0);
        let want = windowed(&ev, 60.0, 25.0, 1);
        let mut filter = EkfStream::<C15>::new(FilterTuning::default());
        filter.keep_updates();
        let mut w = WindowedSmoother::<C15, 15>::new(FilterTuning::default(), 60.0, 25.0);
        let (mut got, mut sink) = (Vec::new(), Vec::new());
        for chunk in ev.chunks(333) {
            filter.process(chunk, &mut sink).unwrap();
            w.push_given(chunk, filter.take_updates(), &mut got)
                .unwrap();
        }
        w.finish(&mut got).unwrap();
        assert_eq!(got, want);

        let mut w = WindowedSmoother::<C15, 15>::new(FilterTuning::default(), 60.0, 25.0);
        let stars = ev[..2000]
            .iter()
            .filter(|e| matches!(e, Event::Star { .. }))
            .count();
        assert!(stars > 1, "{stars} star frames");
        let mut filter = EkfStream::<C15>::new(FilterTuning::default());
        filter.keep_updates();
        filter.process(&ev[..2000], &mut sink).unwrap();
        let mut short = filter.take_updates();
        short.pop();
        assert_eq!(
            w.push_given(&ev[..2000], short, &mut got),
            Err(EstimateError::UpdatesMismatch {
                given: stars - 1,
                stars
            })
        );
    }

    /// The cost of the window against the whole-span smoother on a full orbit with an 800 s
    /// starless interval (HRG noise, its own tuning): whole-span pointing within 0.01″ (the
    /// issue's bound) at the default lag, for the steps measured in docs/accuracy.md.
    #[test]
    fn the_window_costs_at_most_a_hundredth_of_an_arcsecond() {
        let (d, tuning) = simulate("starless_800_hrg", None);
        let ev = crate::estimators::events::merge(&d.gyro, &d.stars)
            .unwrap()
            .0;
        let whole = smooth::<C15, 15>(&ev, tuning).unwrap().estimates;
        let pointing = |e: &[Estimate]| {
            crate::metrics::metrics(e, &d.truth, |_| true)
                .unwrap()
                .pointing_arcsec()
        };
        let reference = pointing(&whole);
        for step in [300.0, 750.0, 1500.0] {
            let w = windowed_tuned(&ev, tuning, DEFAULT_LAG_S, step, 4096);
            assert_eq!(w.len(), whole.len());
            let worst = w
                .iter()
                .zip(&whole)
                .map(|(a, b)| crate::attitude::attitude_error(&a.attitude, &b.attitude).norm())
                .fold(0.0, f64::max)
                / crate::units::ARCSEC;
            let p = pointing(&w);
            eprintln!(
                "step {step}: pointing {p:.4}″ against {reference:.4}″, worst row {worst:.4}″"
            );
            assert!(
                (p - reference).abs() <= 0.01,
                "step {step}: {p} vs {reference}"
            );
        }
    }
}
