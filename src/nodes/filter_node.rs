//! Node logic of the streaming pipeline, without the bus: what a service does with each
//! message, so that it can be tested by feeding scripted messages (the services are thin
//! loops around these).

use padstream_messages::wire;

use crate::estimators::ekf::EkfStream;
use crate::estimators::events::{Event, StreamMerger};
use crate::estimators::{Estimate, EstimateError, FilterTuning};
use crate::nodes::message_conversions::{gyro_from_wire, star_from_wire};

/// A node's message counters (published as `NodeHealth`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counters {
    /// Messages received.
    pub received: u64,
    /// Messages rejected by validation.
    pub rejected: u64,
    /// Messages dropped (backpressure timeouts; set by the service).
    pub dropped: u64,
    /// Messages published.
    pub published: u64,
    /// Accepted star frames outside the span of the gyro data, so never applied (set once both
    /// streams ended, by [`FilterNode::report_unused_stars`]).
    pub unused_stars: u64,
}

/// A rejected message: which stream, its sequence number and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Rejection {
    /// `gyro`, `star` or `star watermark`.
    pub stream: &'static str,
    /// The message's sequence number.
    pub seq: u64,
    /// Why it was rejected.
    pub reason: String,
}

/// The filter node: validates gyro and star messages, merges them by mission time with the star
/// watermark, runs the EKF and yields one estimate per gyro epoch — exactly what the offline
/// pipeline computes from the same accepted data.
#[derive(Debug, Clone)]
pub struct FilterNode<const C: usize> {
    merger: StreamMerger,
    ekf: EkfStream<C>,
    last_gyro_ns: Option<i64>,
    last_star_ns: Option<i64>,
    last_watermark_ns: Option<i64>,
    events: Vec<Event>,
    /// Measured rates of accepted gyro samples not yet matched with an estimate.
    rates: std::collections::VecDeque<(i64, nalgebra::Vector3<f64>)>,
    /// Counters of the inputs.
    pub counters: Counters,
    /// The most recent rejections (the first 100 are kept).
    pub rejections: Vec<Rejection>,
}

const KEPT_REJECTIONS: usize = 100;

impl<const C: usize> FilterNode<C> {
    /// A node with the filter `tuning`.
    pub fn new(tuning: FilterTuning) -> Self {
        FilterNode {
            merger: StreamMerger::new(),
            ekf: EkfStream::new(tuning),
            last_gyro_ns: None,
            last_star_ns: None,
            last_watermark_ns: None,
            events: Vec::new(),
            rates: std::collections::VecDeque::new(),
            counters: Counters::default(),
            rejections: Vec::new(),
        }
    }

    fn reject(&mut self, stream: &'static str, seq: u64, reason: String) {
        self.counters.rejected += 1;
        if self.rejections.len() < KEPT_REJECTIONS {
            self.rejections.push(Rejection {
                stream,
                seq,
                reason,
            });
        }
    }

    /// Takes a gyro message; rejected ones are counted and change nothing.
    pub fn on_gyro(&mut self, m: &wire::GyroSample) {
        self.counters.received += 1;
        match m.validate(self.last_gyro_ns) {
            Err(e) => self.reject("gyro", m.seq, e.to_string()),
            Ok(()) => match gyro_from_wire(m) {
                Some(g) => {
                    self.last_gyro_ns = Some(m.time_ns);
                    self.rates.push_back((
                        m.time_ns,
                        g.angle_increment_rad / (g.interval_ns as f64 / 1e9),
                    ));
                    self.merger.push_gyro(g);
                }
                None => self.reject("gyro", m.seq, "unknown status".into()),
            },
        }
    }

    /// Takes a star message; rejected ones are counted and change nothing.
    pub fn on_star(&mut self, m: &wire::StarFrame) {
        self.counters.received += 1;
        let accepted = m
            .validate(self.last_star_ns)
            .map_err(|e| e.to_string())
            .and_then(|()| star_from_wire(m).ok_or_else(|| "not convertible".to_string()))
            .and_then(|f| self.merger.push_star(f).map_err(|e| e.to_string()));
        match accepted {
            Ok(()) => self.last_star_ns = Some(m.time_ns),
            Err(reason) => self.reject("star", m.seq, reason),
        }
    }

    /// Takes a star watermark (no frame stamped before it will come); a rejected one (going
    /// back) is counted and changes nothing.
    pub fn on_star_watermark(&mut self, m: &wire::Watermark) {
        self.counters.received += 1;
        match m.validate(self.last_watermark_ns) {
            Ok(()) => {
                self.last_watermark_ns = Some(m.time_ns);
                self.merger
                    .advance_stars(crate::time::MissionTime(m.time_ns));
            }
            Err(e) => self.reject("star watermark", m.seq, e.to_string()),
        }
    }

    /// The star stream has ended.
    pub fn on_star_end(&mut self) {
        self.merger.close_stars();
    }

    /// Appends the merged events that are final to `out`, without running the node's own
    /// filter: the validated, watermark-merged input of another filter (the adaptive
    /// plug-in's).
    pub fn drain_events(&mut self, out: &mut Vec<Event>) -> Result<(), EstimateError> {
        // No estimate will be matched with a rate in this mode: keeping them would grow by a
        // sample each 0.1 s for the whole run.
        self.rates.clear();
        self.merger.drain(out)
    }

    /// The merge and the EKF on what is final; the estimates appended to `out`.
    fn process(&mut self, out: &mut Vec<Estimate>) -> Result<(), EstimateError> {
        self.events.clear();
        self.merger.drain(&mut self.events)?;
        self.ekf.process(&self.events, out)?;
        // Nothing of a streaming node reads the EKF's innovation record (the offline run's
        // residual plots do): kept, it would grow by one entry per star frame all run.
        self.ekf.innovations.clear();
        Ok(())
    }

    /// Rates of samples up to `until` will not be asked for again.
    fn forget_rates(&mut self, until: Option<&Estimate>) {
        if let Some(e) = until {
            while self.rates.front().is_some_and(|(t, _)| *t <= e.time.ns()) {
                self.rates.pop_front();
            }
        }
    }

    /// Appends the estimates that are final to `out`.
    pub fn poll(&mut self, out: &mut Vec<Estimate>) -> Result<(), EstimateError> {
        let start = out.len();
        self.process(out)?;
        self.forget_rates(out[start..].last());
        Ok(())
    }

    /// As [`FilterNode::poll`], also appending the merged events behind the estimates to
    /// `events` (what a batch node buffers).
    pub fn poll_events(
        &mut self,
        events: &mut Vec<Event>,
        out: &mut Vec<Estimate>,
    ) -> Result<(), EstimateError> {
        self.poll(out)?;
        events.extend_from_slice(&self.events);
        Ok(())
    }

    /// As [`FilterNode::poll`], each estimate with the corrected body rate `(I − M̂)(ω̃ − b̂)`
    /// of its gyro sample (rad/s), as the attitude message carries it.
    pub fn poll_with_rates(
        &mut self,
        out: &mut Vec<(Estimate, nalgebra::Vector3<f64>)>,
    ) -> Result<(), EstimateError> {
        let start = out.len();
        self.poll_measured(out, &mut Vec::new())?;
        for (e, rate) in &mut out[start..] {
            *rate = e.calibration.corrected_rate(rate);
        }
        Ok(())
    }

    /// As [`FilterNode::poll`], each estimate with the measured rate of its gyro sample (rad/s,
    /// uncorrected), and the merged events behind them appended to `events` (what the
    /// definitive product's smoother runs on).
    pub fn poll_measured(
        &mut self,
        out: &mut Vec<(Estimate, nalgebra::Vector3<f64>)>,
        events: &mut Vec<Event>,
    ) -> Result<(), EstimateError> {
        let mut estimates = Vec::new();
        self.process(&mut estimates)?;
        events.extend_from_slice(&self.events);
        for e in estimates {
            while self.rates.front().is_some_and(|(t, _)| *t < e.time.ns()) {
                self.rates.pop_front();
            }
            let measured = self
                .rates
                .front()
                .map_or(nalgebra::Vector3::zeros(), |(_, r)| *r);
            out.push((e, measured));
        }
        Ok(())
    }

    /// From now on, keeps the filter after each star update ([`EkfStream::keep_updates`]):
    /// what the definitive smoother of this filter starts its intervals from.
    pub fn keep_updates(&mut self) {
        self.ekf.keep_updates();
    }

    /// The filter after each star update of the events drained since the last call, in order.
    pub fn take_updates(&mut self) -> Vec<crate::estimators::ekf::Ekf<C>> {
        self.ekf.take_updates()
    }

    /// A copy of the node's EKF as it stands (after every merged event drained so far),
    /// without its innovation history: continuing it over the next events gives the node's
    /// filter bit for bit.
    pub fn ekf_checkpoint(&self) -> EkfStream<C> {
        self.ekf.checkpoint()
    }

    /// Gyro samples waiting for the star watermark.
    pub fn pending(&self) -> usize {
        self.merger.pending_gyro()
    }

    /// Says, once both streams have ended, how many star frames fell outside the gyro data
    /// and were not used (a frame stamped at the end of the last gyro interval has no epoch
    /// after it to be applied at); counts them in `counters.unused_stars` and returns the count.
    pub fn report_unused_stars(&mut self) -> u64 {
        let unused = self.merger.unused_stars();
        self.counters.unused_stars = unused;
        if unused > 0 {
            tracing::warn!(
                frames = unused,
                last_gyro_ns = ?self.last_gyro_ns,
                "star frames outside the span of the gyro data were not used"
            );
        }
        unused
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimators::C15;
    use crate::estimators::ekf::run_ekf;
    use crate::estimators::events::merge;
    use crate::nodes::message_conversions::{gyro_to_wire, star_to_wire};
    use crate::scenario::Scenario;
    use crate::sim::Simulation;

    /// Scripted messages, interleaved as a bus delivers them and with malformed ones mixed in:
    /// the bad ones are rejected and counted, and the estimates equal the offline EKF's on the
    /// clean data, bit for bit.
    #[test]
    fn filter_node_equals_offline_and_rejects_bad_messages() {
        let mut s = Scenario::builtin_default();
        s.duration = 600.0;
        let d = Simulation::new(s.sim_config().unwrap()).collect_all();
        let tuning = FilterTuning::default();
        let (events, _) = merge(&d.gyro, &d.stars).unwrap();
        let offline = run_ekf::<C15>(&events, tuning).unwrap().estimates;

        let mut node = FilterNode::<C15>::new(tuning);
        let mut streamed = Vec::new();
        let mut si = 0;
        let mut bad = 0;
        for (k, g) in d.gyro.iter().enumerate() {
            node.on_gyro(&gyro_to_wire(g));
            if k == 100 {
                // NaN rate.
                let mut m = gyro_to_wire(g);
                m.angle_increment_rad[1] = f64::NAN;
                node.on_gyro(&m);
                bad += 1;
            }
            if k == 200 {
                // Time going backwards.
                node.on_gyro(&gyro_to_wire(&d.gyro[150]));
                bad += 1;
            }
            // Stars arrive somewhat later than the gyro, in their own order.
            while si < d.stars.len() && d.stars[si].time.ns() + 3_000_000_000 <= g.time.ns() {
                node.on_star(&star_to_wire(&d.stars[si]));
                if si == 40 {
                    // A non-unit quaternion.
                    let mut m = star_to_wire(&d.stars[si + 1]);
                    m.quaternion[3] *= 1.01;
                    node.on_star(&m);
                    bad += 1;
                }
                si += 1;
            }
            node.poll(&mut streamed).unwrap();
        }
        for f in &d.stars[si..] {
            node.on_star(&star_to_wire(f));
        }
        node.on_star_end();
        node.poll(&mut streamed).unwrap();
        assert_eq!(node.pending(), 0);
        assert_eq!(node.counters.rejected, bad);
        assert_eq!(
            node.counters.received,
            (d.gyro.len() + d.stars.len()) as u64 + bad
        );
        assert_eq!(node.rejections.len(), bad as usize);
        assert!(
            node.rejections[0].reason.contains("not finite"),
            "{:?}",
            node.rejections
        );
        assert!(node.rejections.iter().any(|r| r.reason.contains("norm")));
        assert_eq!(streamed.len(), offline.len());
        assert!(
            streamed == offline,
            "streamed estimates differ from the offline run"
        );
    }

    /// A star frame stamped at the end of the last gyro interval has no epoch to be applied
    /// at: it is counted (the summary's `nodes.ekf.unused_stars`), not silently lost.
    #[test]
    fn a_star_frame_after_the_last_gyro_epoch_is_counted_unused() {
        let mut s = Scenario::builtin_default();
        s.duration = 20.0;
        let d = Simulation::new(s.sim_config().unwrap()).collect_all();
        let mut node = FilterNode::<C15>::new(FilterTuning::default());
        for g in &d.gyro {
            node.on_gyro(&gyro_to_wire(g));
        }
        let last = d.gyro.last().unwrap();
        let end = last.time.ns() + last.interval_ns;
        let mut late = star_to_wire(&d.stars[0]);
        for f in d.stars.iter().filter(|f| f.time.ns() < end) {
            node.on_star(&star_to_wire(f));
        }
        late.time_ns = end;
        node.on_star(&late);
        node.on_star_end();
        let mut out = Vec::new();
        node.poll(&mut out).unwrap();
        assert_eq!(out.len(), d.gyro.len());
        assert_eq!(node.report_unused_stars(), 1);
        assert_eq!(node.counters.unused_stars, 1);
        assert_eq!(node.counters.rejected, 0);
    }
}
