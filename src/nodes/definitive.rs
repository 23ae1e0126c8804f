//! The definitive product's smoother as the filter node runs it: the windowed RTS smoother
//! ([`crate::estimators::windowed`]) over the filter's merged events, each smoothed row with
//! the corrected body rate of its gyro sample, as the attitude message carries it.
//!
//! The ekf node and `run --offline` feed it the same events in the same order, so the two
//! make the same rows bit for bit. Both run it on a thread of its own ([`SmootherThread`]):
//! each block it releases re-smooths `lag + step` s of data at once (≈ 0.15 s of CPU for the
//! 15-state filter at the defaults), which on the filter's thread would stall the quicklook
//! stream every `step` s.

use std::collections::VecDeque;
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};
use std::thread::JoinHandle;

use nalgebra::Vector3;

use crate::estimators::ekf::Ekf;
use crate::estimators::events::Event;
use crate::estimators::windowed::WindowedSmoother;
use crate::estimators::{C6, C15, Estimate, EstimateError, FilterTuning};

/// An estimate with the body rate of its gyro sample, rad/s (measured, or corrected by the
/// estimate's calibration: each use says which).
pub type RatedEstimate = (Estimate, Vector3<f64>);

/// The filter's states after the star updates of some events, in order: a
/// `Vec<Ekf<C>>` from [`crate::nodes::filter_node::FilterNode::take_updates`], boxed because
/// the smoother's state size is chosen at run time. The smoother starts its intervals from
/// them instead of running the filter over the events again.
pub type FilterUpdates = Box<dyn std::any::Any + Send>;

/// What the two state sizes of the windowed smoother have in common.
trait Window: std::fmt::Debug + Send {
    fn push(&mut self, event: &Event, out: &mut Vec<Estimate>) -> Result<(), EstimateError>;
    fn push_given(
        &mut self,
        events: &[Event],
        updates: Vec<FilterUpdates>,
        out: &mut Vec<Estimate>,
    ) -> Result<(), EstimateError>;
    fn finish(&mut self, out: &mut Vec<Estimate>) -> Result<(), EstimateError>;
    fn held(&self) -> usize;
}

impl<const C: usize, const N: usize> Window for WindowedSmoother<C, N> {
    fn push(&mut self, event: &Event, out: &mut Vec<Estimate>) -> Result<(), EstimateError> {
        WindowedSmoother::push(self, event, out)
    }
    fn push_given(
        &mut self,
        events: &[Event],
        updates: Vec<FilterUpdates>,
        out: &mut Vec<Estimate>,
    ) -> Result<(), EstimateError> {
        let mut states = Vec::new();
        for u in updates {
            match u.downcast::<Vec<Ekf<C>>>() {
                Ok(v) => states.extend(*v),
                // Another state size's filter: nothing here can use it.
                Err(_) => {
                    return Err(EstimateError::UpdatesMismatch {
                        given: 0,
                        stars: events.len(),
                    });
                }
            }
        }
        WindowedSmoother::push_given(self, events, states, out)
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
    /// behind them (from [`crate::nodes::filter_node::FilterNode::poll_measured`]), and the
    /// filter's states after their star updates when it kept them (the same filter, tuning
    /// and state size as this smoother's; a smoother is given them always or never).
    /// Appends the rows made final, each with its corrected rate, to `out`.
    pub fn push(
        &mut self,
        estimates: &[RatedEstimate],
        events: &[Event],
        updates: Option<Vec<FilterUpdates>>,
        out: &mut Vec<RatedEstimate>,
    ) -> Result<(), EstimateError> {
        self.rates
            .extend(estimates.iter().map(|(e, r)| (e.time.ns(), *r)));
        self.smoothed.clear();
        match updates {
            Some(updates) => self
                .window
                .push_given(events, updates, &mut self.smoothed)?,
            None => {
                for e in events {
                    self.window.push(e, &mut self.smoothed)?;
                }
            }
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

/// Batches of the filter's output the smoother's thread may have queued before
/// [`SmootherThread::push`] waits for it. Its bursts (one block's re-smoothing) take ≈ 0.15 s
/// of CPU; at the filter node's 256 gyro samples a batch this holds ≈ 25 000 s of 10 Hz data
/// at full speed (≤ 130 kB a batch, ≈ 33 MB when full) and in a paced run never fills.
pub const SMOOTHER_QUEUE: usize = 256;

/// Estimates gathered before they go to the smoother's thread. A paced filter node has one
/// estimate per pass; handing each over would wake the thread (a futex and a context switch on
/// another core) once per gyro sample, right when the product node must wake for the same
/// estimate. 256 estimates are 25.6 s of 10 Hz mission time, against a lag of 1500 s.
pub const SMOOTHER_HANDOFF: usize = 256;

/// The filter's output gathered for the smoother: estimates, events, and the filter's states
/// after the events' star updates when it keeps them.
type Output = (Vec<RatedEstimate>, Vec<Event>, Option<Vec<FilterUpdates>>);

enum Batch {
    Data(Output),
    End,
}

/// A [`DefinitiveSmoother`] on its own thread: batches go in with [`SmootherThread::push`] in
/// stream order, the rows they make final come out in the same order, computed exactly as on
/// the caller's thread. A panic of the smoother resumes on the caller's thread when it next
/// asks for rows, as if the smoother had run there.
#[derive(Debug)]
pub struct SmootherThread {
    /// The filter's output not yet handed over ([`SMOOTHER_HANDOFF`]).
    pending: Output,
    batches: Option<SyncSender<Batch>>,
    rows: Receiver<Result<Vec<RatedEstimate>, EstimateError>>,
    thread: Option<JoinHandle<()>>,
}

impl SmootherThread {
    /// Starts `smoother` on a thread named `definitive-smoother`.
    pub fn spawn(mut smoother: DefinitiveSmoother) -> std::io::Result<SmootherThread> {
        let (batches, inbox) = sync_channel::<Batch>(SMOOTHER_QUEUE);
        let (outbox, rows) = std::sync::mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("definitive-smoother".into())
            .spawn(move || {
                for batch in inbox {
                    let mut out = Vec::new();
                    let (result, last) = match batch {
                        Batch::Data((estimates, events, updates)) => {
                            (smoother.push(&estimates, &events, updates, &mut out), false)
                        }
                        Batch::End => (smoother.finish(&mut out), true),
                    };
                    let failed = result.is_err();
                    if !out.is_empty() || failed {
                        // The caller gone means nobody wants the rows any more.
                        if outbox.send(result.map(|()| out)).is_err() {
                            return;
                        }
                    }
                    if failed || last {
                        return;
                    }
                }
            })?;
        Ok(SmootherThread {
            pending: (Vec::new(), Vec::new(), None),
            batches: Some(batches),
            rows,
            thread: Some(thread),
        })
    }

    /// The filter's next output (as [`DefinitiveSmoother::push`] takes it), handed over once
    /// [`SMOOTHER_HANDOFF`] estimates are gathered. Waits only when [`SMOOTHER_QUEUE`] batches
    /// are queued. Returns the first error the smoother met.
    pub fn push(
        &mut self,
        estimates: Vec<RatedEstimate>,
        events: Vec<Event>,
        updates: Option<FilterUpdates>,
    ) -> Result<(), EstimateError> {
        let pending = &mut self.pending;
        if pending.0.is_empty() && pending.1.is_empty() {
            pending.0 = estimates;
            pending.1 = events;
        } else {
            pending.0.extend(estimates);
            pending.1.extend(events);
        }
        if let Some(u) = updates {
            pending.2.get_or_insert_with(Vec::new).push(u);
        }
        if self.pending.0.len() < SMOOTHER_HANDOFF {
            return Ok(());
        }
        self.hand_over()
    }

    fn hand_over(&mut self) -> Result<(), EstimateError> {
        if self.pending.0.is_empty() && self.pending.1.is_empty() {
            return Ok(());
        }
        let batch = std::mem::take(&mut self.pending);
        let Some(batches) = &self.batches else {
            return Ok(());
        };
        if batches.send(Batch::Data(batch)).is_err() {
            // The thread stopped: at an error (take it) or in a panic (resume it).
            let mut sink = Vec::new();
            self.take_rows(&mut sink)?;
            self.resume_panic();
        }
        Ok(())
    }

    /// Appends the rows made final so far to `out`, without waiting.
    pub fn take_rows(&mut self, out: &mut Vec<RatedEstimate>) -> Result<(), EstimateError> {
        loop {
            match self.rows.try_recv() {
                Ok(rows) => out.extend(rows?),
                Err(TryRecvError::Empty) => return Ok(()),
                Err(TryRecvError::Disconnected) => {
                    self.resume_panic();
                    return Ok(());
                }
            }
        }
    }

    /// Both streams have ended: waits for every row still held, smoothed with all the data,
    /// and appends them to `out`.
    pub fn finish(mut self, out: &mut Vec<RatedEstimate>) -> Result<(), EstimateError> {
        self.end()?;
        while self.wait_rows(out)? {}
        Ok(())
    }

    /// Both streams have ended: the batch still gathered goes over, and the thread smooths
    /// what it holds with all the data. Its rows then come from [`Self::wait_rows`], a block
    /// at a time, so that a caller can write each while the next is smoothed.
    pub fn end(&mut self) -> Result<(), EstimateError> {
        self.hand_over()?;
        if let Some(batches) = self.batches.take() {
            // A send can fail only if the thread stopped; `wait_rows` says why.
            let _ = batches.send(Batch::End);
        }
        Ok(())
    }

    /// Waits for the next rows the thread makes final and appends them to `out`. False once
    /// every row has come (after [`Self::end`]; before it, the thread waits for more input).
    pub fn wait_rows(&mut self, out: &mut Vec<RatedEstimate>) -> Result<bool, EstimateError> {
        match self.rows.recv() {
            Ok(rows) => {
                out.extend(rows?);
                Ok(true)
            }
            Err(std::sync::mpsc::RecvError) => {
                self.resume_panic();
                Ok(false)
            }
        }
    }

    /// Joins the thread, which has stopped or is stopping, and resumes its panic here if it
    /// panicked.
    fn resume_panic(&mut self) {
        if let Some(thread) = self.thread.take()
            && let Err(panic) = thread.join()
        {
            std::panic::resume_unwind(panic);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The filter's output over 400 s of nominal pointing: estimates with measured rates, and
    /// the merged events, as the filter node hands them on.
    fn filter_output() -> (Vec<RatedEstimate>, Vec<Event>) {
        use crate::nodes::message_conversions::{gyro_to_wire, star_to_wire};
        let mut s = crate::scenario::Scenario::from_file(std::path::Path::new(
            "launch/scenarios/nominal.toml",
        ))
        .expect("scenario");
        s.duration = 400.0;
        let d = crate::sim::Simulation::new(s.sim_config().expect("config")).collect_all();
        let mut node = crate::nodes::filter_node::FilterNode::<C15>::new(FilterTuning::default());
        for m in &d.stars {
            node.on_star(&star_to_wire(m));
        }
        node.on_star_end();
        for m in &d.gyro {
            node.on_gyro(&gyro_to_wire(m));
        }
        let (mut estimates, mut events) = (Vec::new(), Vec::new());
        node.poll_measured(&mut estimates, &mut events)
            .expect("filter");
        (estimates, events)
    }

    /// Pushes the filter's output in batches of `batch` events, each with the estimates of the
    /// gyro epochs its events reach (as the filter node's polls do), taking rows as it goes.
    fn feed(
        thread: &mut SmootherThread,
        estimates: &[RatedEstimate],
        events: &[Event],
        batch: usize,
        rows: &mut Vec<RatedEstimate>,
    ) -> Result<(), EstimateError> {
        let mut i = 0;
        for chunk in events.chunks(batch) {
            let reached = chunk.iter().rev().find_map(|e| match e {
                Event::Record { time, .. } => Some(*time),
                _ => None,
            });
            let n = reached.map_or(0, |t| {
                estimates[i..]
                    .iter()
                    .take_while(|(e, _)| e.time <= t)
                    .count()
            });
            thread.push(estimates[i..i + n].to_vec(), chunk.to_vec(), None)?;
            i += n;
            thread.take_rows(rows)?;
        }
        thread.push(estimates[i..].to_vec(), Vec::new(), None)
    }

    /// The rows `smoother` makes on the caller's thread: the reference of the thread's.
    fn inline_rows(
        mut smoother: DefinitiveSmoother,
        estimates: &[RatedEstimate],
        events: &[Event],
    ) -> Vec<RatedEstimate> {
        let mut rows = Vec::new();
        smoother
            .push(estimates, events, None, &mut rows)
            .expect("push");
        smoother.finish(&mut rows).expect("finish");
        rows
    }

    /// The thread makes the rows the caller's thread makes, bit for bit and in order, whatever
    /// the batches (blocks released inside one included: lag 60 s, step 25 s). A batch carries
    /// the estimates of the gyro epochs its events reach, as the filter node's polls do.
    #[test]
    fn the_thread_makes_the_callers_rows_whatever_the_batching() {
        let (estimates, events) = filter_output();
        let new = || DefinitiveSmoother::new(15, FilterTuning::default(), 60.0, 25.0);
        let here = inline_rows(new(), &estimates, &events);
        assert_eq!(here.len(), estimates.len(), "a row per estimate");
        for batch in [1, 211, 20_000] {
            let mut thread = SmootherThread::spawn(new()).expect("spawn");
            let mut there = Vec::new();
            feed(&mut thread, &estimates, &events, batch, &mut there).expect("push");
            thread.finish(&mut there).expect("finish");
            assert_eq!(there.len(), here.len(), "batches of {batch} events");
            let same = there.iter().zip(&here).filter(|(a, b)| a == b).count();
            assert_eq!(
                same,
                here.len(),
                "batches of {batch} events: rows that differ"
            );
        }
    }

    /// After `end`, the rows come a block at a time from `wait_rows` (the offline run writes
    /// each while the next is smoothed): the same rows as `finish` gives, in more than one
    /// block, and `wait_rows` says when there are no more.
    #[test]
    fn rows_after_the_end_come_block_by_block() {
        let (estimates, events) = filter_output();
        let new = || DefinitiveSmoother::new(15, FilterTuning::default(), 60.0, 25.0);
        let here = inline_rows(new(), &estimates, &events);
        let mut thread = SmootherThread::spawn(new()).expect("spawn");
        thread.push(estimates, events, None).expect("push");
        thread.end().expect("end");
        let (mut there, mut blocks) = (Vec::new(), 0);
        while thread.wait_rows(&mut there).expect("rows") {
            blocks += 1;
        }
        assert!(blocks >= 2, "{blocks} blocks");
        assert!(there == here, "{} rows against {}", there.len(), here.len());
        assert!(!thread.wait_rows(&mut there).expect("rows"), "no more rows");
    }

    /// A smoother that fails (an initial calibration sigma of NaN: no covariance is positive
    /// definite) fails the same way on its thread: the error comes out of `push`, `take_rows` or
    /// `finish`, with no row before it, and nothing hangs.
    #[test]
    fn the_threads_error_is_the_callers_error() {
        let (estimates, events) = filter_output();
        let tuning = FilterTuning {
            initial_calibration_sigma: f64::NAN,
            ..FilterTuning::default()
        };
        let new = || DefinitiveSmoother::new(15, tuning, 60.0, 25.0);
        let mut inline = new();
        let mut here = Vec::new();
        let want = inline
            .push(&estimates, &events, None, &mut here)
            .and_then(|()| inline.finish(&mut here))
            .expect_err("a NaN covariance fails");
        assert!(
            matches!(want, EstimateError::NotPositiveDefinite { .. }),
            "{want}"
        );
        let mut thread = SmootherThread::spawn(new()).expect("spawn");
        let mut there = Vec::new();
        // The error reaches the caller from a later push or from finish, whichever comes
        // first after the thread met it (the thread runs on its own).
        let got = feed(&mut thread, &estimates, &events, 500, &mut there)
            .err()
            .map_or_else(|| thread.finish(&mut there), Err)
            .expect_err("the thread's error");
        assert_eq!(got, want);
        assert!(there.is_empty(), "{} rows before the error", there.len());
    }
}
