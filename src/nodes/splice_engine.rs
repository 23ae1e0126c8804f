//! The batch node's engine: bounded buffers of the merged stream and a splice on request.
//!
//! It validates and merges the gyro and star streams exactly as the filter node does
//! ([`FilterNode`]), keeps the merged events and the EKF estimates of the last `retention`
//! of mission time, and checkpoints of the method's EKF every [`CHECKPOINT_EVENTS`] events
//! (when the method smooths the product filter itself, RTS15 over the 15-state filter, its
//! EKF is the filter node's: copied at the first poll past each multiple, not run twice).
//! A request for a gap is served once the data reach the end of its window (gap end + post
//! margin) or the streams end: the window's smoother starts from the EKF state at the window's
//! start (the nearest checkpoint run forward), so the result equals the offline splice over
//! the whole history ([`crate::offline::splice_gap`]) bit for bit. A window longer than the
//! retention minus [`RETENTION_SLACK_S`] fails ("longer than the batch buffer") and its rows
//! are degraded; so does, as a safety net, one whose start is no longer buffered. Memory: the
//! buffers hold `retention × (events + estimates per second)` plus up to one checkpoint
//! interval ([`CHECKPOINT_EVENTS`], ≈ 195 s) before the cut, and up to a quarter more between
//! trims (the front is drained only when that much is stale); at 10 Hz with 1 Hz stars about 21
//! events (80 bytes) and 10 estimates (264 bytes) per second (measured on the default run:
//! 121 000 events and 58 000 estimates for 5800 s), 4320 bytes: 76 MB for the default 3
//! orbits, 95 MB just before a trim. A pending gap's window holds them longer; afterwards their capacity is given back
//! ([`crate::nodes::buffers`]). A splice's working set (the smoother's states over its window,
//! ≈ 10 kB per second of window) comes on top while it is served.

use std::collections::VecDeque;

use padstream_messages::wire;

use crate::estimators::ekf::EkfStream;
use crate::estimators::events::Event;
use crate::estimators::{C6, C15, Estimate, EstimateError, FilterTuning};
use crate::nodes::buffers::Shrinkable;
use crate::nodes::filter_node::{Counters, FilterNode, Rejection};
use crate::offline::{
    DetectedGap, GapReport, GapSplice, Method, SpliceSettings, WindowStart, splice_gap,
    splice_window,
};
use crate::time::MissionTime;

/// How far the node's data may run ahead of a request (bus queues and the detector's lag, in
/// mission time), s: a window longer than the retention minus this fails whether or not its
/// data happen to still be buffered, so the decision does not depend on when the request came.
pub const RETENTION_SLACK_S: f64 = 600.0;

/// Events between checkpoints of the method's EKF (about 200 s of 10 Hz data): the most a
/// window start costs to recompute.
pub const CHECKPOINT_EVENTS: usize = 4096;

/// The method's own EKF, for the smoother's starting state.
#[derive(Debug, Clone)]
enum MethodEkf {
    Batch,
    C6(Box<EkfStream<C6>>),
    C15(Box<EkfStream<C15>>),
}

impl MethodEkf {
    fn new(method: Method, tuning: FilterTuning) -> Self {
        match method {
            Method::Rts6 => MethodEkf::C6(Box::new(EkfStream::new(tuning))),
            Method::Rts15 => MethodEkf::C15(Box::new(EkfStream::new(tuning))),
            _ => MethodEkf::Batch,
        }
    }

    fn process(&mut self, events: &[Event]) -> Result<(), EstimateError> {
        let mut sink = Vec::new();
        match self {
            MethodEkf::Batch => Ok(()),
            MethodEkf::C6(s) => {
                s.process(events, &mut sink)?;
                s.innovations.clear();
                Ok(())
            }
            MethodEkf::C15(s) => {
                s.process(events, &mut sink)?;
                s.innovations.clear();
                Ok(())
            }
        }
    }

    fn checkpoint(&self) -> MethodEkf {
        match self {
            MethodEkf::Batch => MethodEkf::Batch,
            MethodEkf::C6(s) => MethodEkf::C6(Box::new(s.checkpoint())),
            MethodEkf::C15(s) => MethodEkf::C15(Box::new(s.checkpoint())),
        }
    }

    /// The product filter's EKF (`P` calibration states) as the method's, when the method is
    /// the smoother of that same filter: then the two are the same computation, and the
    /// engine runs it once.
    fn of_node<const P: usize>(method: Method, stream: EkfStream<P>) -> Option<MethodEkf> {
        let stream: Box<dyn std::any::Any> = Box::new(stream);
        match method {
            Method::Rts6 => stream.downcast::<EkfStream<C6>>().ok().map(MethodEkf::C6),
            Method::Rts15 => stream.downcast::<EkfStream<C15>>().ok().map(MethodEkf::C15),
            _ => None,
        }
    }

    fn start(&self) -> WindowStart {
        match self {
            MethodEkf::Batch => WindowStart::Batch,
            MethodEkf::C6(s) => WindowStart::C6(Box::new(s.filter().cloned())),
            MethodEkf::C15(s) => WindowStart::C15(Box::new(s.filter().cloned())),
        }
    }
}

/// One served request.
#[derive(Debug, Clone)]
pub struct Served {
    /// The request's identifier.
    pub request_id: u64,
    /// The gap's identifier.
    pub gap_id: u64,
    /// The splice.
    pub splice: GapSplice,
}

/// The engine of a batch node whose product filter has `P` calibration states.
#[derive(Debug, Clone)]
pub struct SpliceEngine<const P: usize> {
    node: FilterNode<P>,
    settings: SpliceSettings,
    tuning: FilterTuning,
    retention_ns: i64,
    events: Vec<Event>,
    /// Absolute index of `events[0]`.
    base: usize,
    estimates: Vec<Estimate>,
    method_ekf: MethodEkf,
    /// Whether the method's EKF is the product filter's (the filter node's inside `node`),
    /// which then gives the checkpoints and `method_ekf` stays unused.
    method_is_node: bool,
    /// Absolute index of the next event the method's EKF takes.
    method_next: usize,
    checkpoints: VecDeque<(usize, MethodEkf)>,
    pending: Vec<(u64, u64, DetectedGap)>,
    first_gyro: Option<MissionTime>,
    last_gyro: Option<MissionTime>,
    /// The latest epoch whose events are final.
    latest: Option<MissionTime>,
    trimmed: bool,
    ended: bool,
    fresh: Vec<Estimate>,
}

impl<const P: usize> SpliceEngine<P> {
    /// An engine keeping `retention_s` of mission time.
    pub fn new(tuning: FilterTuning, settings: SpliceSettings, retention_s: f64) -> Self {
        let method_ekf = MethodEkf::new(settings.method, tuning);
        let method_is_node = matches!(
            (settings.method, P),
            (Method::Rts6, C6) | (Method::Rts15, C15)
        );
        SpliceEngine {
            node: FilterNode::new(tuning),
            settings,
            tuning,
            retention_ns: (retention_s * 1e9) as i64,
            events: Vec::new(),
            base: 0,
            estimates: Vec::new(),
            checkpoints: VecDeque::from([(0, method_ekf.checkpoint())]),
            method_ekf,
            method_is_node,
            method_next: 0,
            pending: Vec::new(),
            first_gyro: None,
            last_gyro: None,
            latest: None,
            trimmed: false,
            ended: false,
            fresh: Vec::new(),
        }
    }

    /// Takes a gyro message (validated and counted as the filter node does).
    pub fn on_gyro(&mut self, m: &wire::GyroSample) {
        let before = self.node.counters.rejected;
        self.node.on_gyro(m);
        if self.node.counters.rejected == before {
            let t = MissionTime(m.time_ns);
            self.first_gyro.get_or_insert(t);
            self.last_gyro = Some(t);
        }
    }

    /// Takes a star message.
    pub fn on_star(&mut self, m: &wire::StarFrame) {
        self.node.on_star(m);
    }

    /// Takes a star watermark.
    pub fn on_star_watermark(&mut self, m: &wire::Watermark) {
        self.node.on_star_watermark(m);
    }

    /// The star stream has ended.
    pub fn on_star_end(&mut self) {
        self.node.on_star_end();
    }

    /// Both streams have ended: requests waiting for data are served with what there is.
    pub fn on_end(&mut self) {
        self.node.on_star_end();
        self.ended = true;
    }

    /// Queues a request to splice `gap`.
    pub fn request(&mut self, request_id: u64, gap_id: u64, gap: DetectedGap) {
        self.pending.push((request_id, gap_id, gap));
    }

    fn retention_s(&self) -> f64 {
        self.retention_ns as f64 * 1e-9
    }

    /// Requests not yet served.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// The input counters and the first rejections.
    pub fn counters(&self) -> (Counters, &[Rejection]) {
        (self.node.counters, &self.node.rejections)
    }

    /// Events and estimates held (the memory the buffers use is about
    /// `events × size_of::<Event>() + estimates × size_of::<Estimate>()`).
    pub fn held(&self) -> (usize, usize) {
        (self.events.len(), self.estimates.len())
    }

    /// Merges what has arrived, serves the requests whose data are complete (appending them
    /// to `out`) and trims the buffers.
    pub fn poll(&mut self, out: &mut Vec<Served>) -> Result<(), EstimateError> {
        self.fresh.clear();
        let from = self.events.len();
        self.node.poll_events(&mut self.events, &mut self.fresh)?;
        self.estimates.extend_from_slice(&self.fresh);
        if let Some(e) = self.fresh.last() {
            self.latest = Some(e.time);
        }
        // The method's EKF follows, leaving a checkpoint every CHECKPOINT_EVENTS events; the
        // node's own, when it is the method's, at the first poll past each multiple.
        let end = self.base + self.events.len();
        if self.method_is_node {
            if end / CHECKPOINT_EVENTS > self.method_next / CHECKPOINT_EVENTS
                && let Some(cp) =
                    MethodEkf::of_node::<P>(self.settings.method, self.node.ekf_checkpoint())
            {
                self.checkpoints.push_back((end, cp));
            }
            self.method_next = end;
        }
        let mut i = self.method_next.max(self.base + from);
        while i < end {
            let next_mark = (self.method_next / CHECKPOINT_EVENTS + 1) * CHECKPOINT_EVENTS;
            let stop = next_mark.min(end);
            self.method_ekf
                .process(&self.events[i - self.base..stop - self.base])?;
            self.method_next = stop;
            if stop == next_mark {
                self.checkpoints
                    .push_back((stop, self.method_ekf.checkpoint()));
            }
            i = stop;
        }
        let mut k = 0;
        while k < self.pending.len() {
            let (_, _, gap) = self.pending[k];
            let (_, to) = splice_window(&gap, &self.settings);
            let complete = self.ended || self.latest.is_some_and(|t| t > to);
            if complete {
                let (request_id, gap_id, gap) = self.pending.remove(k);
                out.push(Served {
                    request_id,
                    gap_id,
                    splice: self.serve(gap),
                });
            } else {
                k += 1;
            }
        }
        self.trim();
        Ok(())
    }

    fn serve(&self, gap: DetectedGap) -> GapSplice {
        let (from, to) = splice_window(&gap, &self.settings);
        let oldest = self.events.first().and_then(epoch_time);
        let too_long = (to.ns() - from.ns()) as f64 * 1e-9 > self.retention_s() - RETENTION_SLACK_S;
        if too_long || (self.trimmed && oldest.is_none_or(|t| t > from)) {
            let mut report = GapReport::unserved(gap, (from, gap.end));
            let window_s = (to.ns() - from.ns()) as f64 * 1e-9;
            report.failure = Some(if too_long {
                format!(
                    "the window (the gap and its margins) is {window_s:.0} s, more than the \
                     batch buffer's {:.0} s retention less its {RETENTION_SLACK_S:.0} s slack: \
                     the gap is longer than the buffer",
                    self.retention_s()
                )
            } else {
                format!(
                    "the window starts at {} ns, before the batch buffer's oldest data ({} ns): \
                     the gap is longer than the buffer",
                    from.ns(),
                    oldest.map_or(0, MissionTime::ns)
                )
            });
            return GapSplice {
                report,
                rows: Vec::new(),
            };
        }
        let data = (
            self.first_gyro.unwrap_or(MissionTime(0)),
            if self.ended {
                self.last_gyro.unwrap_or(MissionTime(0))
            } else {
                MissionTime(i64::MAX)
            },
        );
        let start = |i0: usize| self.start_at(self.base + i0);
        splice_gap(
            &self.estimates,
            &self.events,
            data,
            start,
            gap,
            &self.tuning,
            &self.settings,
        )
    }

    /// The method's EKF state after the events before absolute index `at`.
    fn start_at(&self, at: usize) -> WindowStart {
        let Some((idx, cp)) = self.checkpoints.iter().rev().find(|(i, _)| *i <= at) else {
            return WindowStart::Batch;
        };
        let mut s = cp.checkpoint();
        let lo = idx.saturating_sub(self.base);
        let hi = at.saturating_sub(self.base).min(self.events.len());
        if s.process(&self.events[lo..hi]).is_err() {
            return WindowStart::Batch;
        }
        s.start()
    }

    /// Drops data older than the retention, keeping whatever a pending request's window needs
    /// and a checkpoint at the first kept event.
    fn trim(&mut self) {
        let Some(latest) = self.latest else {
            return;
        };
        let mut horizon = MissionTime(latest.ns() - self.retention_ns);
        for (_, _, gap) in &self.pending {
            horizon = horizon.min(splice_window(gap, &self.settings).0);
        }
        // Cut at a checkpoint so the kept events can still be started from.
        let cut_abs = self.checkpoints.iter().rev().map(|(i, _)| *i).find(|&i| {
            i >= self.base
                && i <= self.method_next
                && self
                    .events
                    .get(i - self.base)
                    .and_then(epoch_time)
                    .is_some_and(|t| t <= horizon)
        });
        let Some(cut_abs) = cut_abs else {
            return;
        };
        let cut = cut_abs - self.base;
        // Draining the front moves everything kept: only when a quarter of the buffer is
        // dead, so each event is moved a few times in all instead of once per checkpoint
        // (that was 12 GB of memmove a simulated day). Kept data are a superset, never less.
        if cut == 0 || cut < self.events.len() / 4 {
            return;
        }
        self.events.drain(..cut);
        self.base = cut_abs;
        while self.checkpoints.len() > 1 && self.checkpoints[1].0 <= cut_abs {
            self.checkpoints.pop_front();
        }
        let keep_from = self.events.first().and_then(epoch_time).unwrap_or(horizon);
        let n = self.estimates.partition_point(|e| e.time < keep_from);
        self.estimates.drain(..n);
        // A long gap's window held the buffers past the retention; give that back.
        self.events.release_excess();
        self.estimates.release_excess();
        self.trimmed = true;
    }
}

fn epoch_time(e: &Event) -> Option<MissionTime> {
    match e {
        Event::Record { time, .. } | Event::Star { time, .. } => Some(*time),
        Event::Propagate { end, .. } => Some(*end),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nodes::message_conversions::{gyro_to_wire, star_to_wire};
    use crate::nodes::one_process::stream_offline;
    use crate::offline::GapSettings;
    use crate::offline::{ProductRow, Source, apply_splice, splice};
    use crate::scenario::Scenario;
    use crate::sim::{SimData, Simulation};

    fn simulate(name: &str, duration: f64) -> SimData {
        let mut s = Scenario::from_file(std::path::Path::new(&format!(
            "launch/scenarios/{name}.toml"
        )))
        .unwrap();
        s.duration = duration;
        Simulation::new(s.sim_config().unwrap()).collect_all()
    }

    fn streamed_rows(d: &SimData, retention_s: f64) -> (Vec<ProductRow>, Vec<Served>) {
        let gyro: Vec<_> = d.gyro.iter().map(gyro_to_wire).collect();
        let stars: Vec<_> = d.stars.iter().map(star_to_wire).collect();
        let run = stream_offline::<C15>(
            &gyro,
            &stars,
            FilterTuning::default(),
            GapSettings::default(),
            SpliceSettings::default(),
            retention_s,
            &crate::launch::ProductConfig::default(),
        )
        .unwrap();
        let mut rows: Vec<ProductRow> = run
            .filtered
            .estimates
            .iter()
            .map(|e| ProductRow {
                estimate: *e,
                source: Source::Ekf,
            })
            .collect();
        for s in &run.served {
            apply_splice(&mut rows, &s.splice);
        }
        (rows, run.served)
    }

    /// Three gaps of a day (Sun, Moon, Sun) with dropouts, through bounded buffers and
    /// checkpoints: the same rows and reports as the offline splice over the whole history.
    #[test]
    fn bounded_engine_equals_the_offline_splice() {
        let d = simulate("one_day", 25_000.0);
        let (rows, served) = streamed_rows(&d, 3.0 * 5800.0);
        let tuning = FilterTuning::default();
        let (events, _) = crate::estimators::events::merge(&d.gyro, &d.stars).unwrap();
        let ekf = crate::estimators::ekf::run_ekf::<C15>(&events, tuning)
            .unwrap()
            .estimates;
        let offline = splice(&ekf, &d.gyro, &d.stars, &tuning, &SpliceSettings::default());
        assert_eq!(served.len(), offline.gaps.len());
        assert!(offline.gaps.len() >= 3, "{} gaps", offline.gaps.len());
        for (s, o) in served.iter().zip(&offline.gaps) {
            assert_eq!(&s.splice.report, o);
            assert!(o.consistent, "{o:?}");
        }
        assert_eq!(rows.len(), offline.rows.len());
        assert!(
            rows == offline.rows,
            "streamed splice rows differ from offline"
        );
        assert!(
            rows.iter()
                .filter(|r| r.source == Source::Splice(Method::Rts15))
                .count()
                > 1000
        );
    }

    /// A buffer shorter than a gap's window: the splice fails with a reason and no row is
    /// replaced (the product marks them degraded); nothing panics.
    #[test]
    fn a_gap_longer_than_the_buffer_fails_cleanly() {
        let d = simulate("starless_800", 5800.0);
        let (rows, served) = streamed_rows(&d, 1000.0);
        assert_eq!(served.len(), 1);
        let r = &served[0].splice.report;
        let why = r.failure.as_deref().unwrap_or_default();
        assert!(why.contains("longer than the buffer"), "{r:?}");
        assert!(served[0].splice.rows.is_empty());
        assert!(rows.iter().all(|r| r.source == Source::Ekf));
    }
}

#[cfg(test)]
mod sizes {
    use crate::estimators::Estimate;
    use crate::estimators::events::Event;

    /// The memory figure of the module docs rests on these sizes: 21 events of 80 bytes and 10
    /// estimates of 264 bytes per second of retention at 10 Hz with 1 Hz stars, 4320 bytes.
    /// Exact: a change of either type changes the documented figure.
    #[test]
    fn buffer_sizes_stay_as_documented() {
        assert_eq!(std::mem::size_of::<Event>(), 80);
        assert_eq!(std::mem::size_of::<Estimate>(), 264);
        let per_second = 21 * std::mem::size_of::<Event>() + 10 * std::mem::size_of::<Estimate>();
        assert_eq!(per_second, 4320, "bytes per second of retention");
    }
}
