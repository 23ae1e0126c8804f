//! The product node's logic: one row per gyro epoch, in time order, with starless intervals
//! replaced by their splices as they arrive.
//!
//! Rows are held back until nothing can change them any more: until the gap detector's
//! watermark has passed them (no gap not yet announced can contain them: a gap starts at a
//! valid frame the detector has seen) and, for every announced gap starting before them,
//! until its splice has arrived — or has timed out, in mission time: when the EKF rows have
//! reached the gap's end + post margin + timeout. A splice's rows replace the EKF's strictly
//! inside `(gap start, replaced until)`; rows there without a spliced epoch (all of them if
//! the splice failed its consistency check, or timed out) keep the EKF estimate, flagged
//! `degraded`. Gaps apply in id order, as the offline pipeline applies them, so the product
//! equals the offline one whenever every splice arrived.

use std::collections::VecDeque;

use crate::nodes::buffers::Shrinkable;

use padstream_messages::wire::{self, gap_kind};

use crate::estimators::Estimate;
use crate::nodes::message_conversions::{estimate_from_wire, method_of_code};
use crate::offline::{DetectedGap, Method, ProductRow, Source};
use crate::time::MissionTime;

/// A gap's splice as the product receives it.
#[derive(Debug, Clone, PartialEq)]
pub struct SpliceOutcome {
    /// The gap's identifier.
    pub gap_id: u64,
    /// The gap.
    pub gap: DetectedGap,
    /// Rows strictly inside `(gap.start, until)` are replaced (or degraded).
    pub until: MissionTime,
    /// The spliced estimates, time increasing.
    pub rows: Vec<Estimate>,
    /// The method.
    pub method: Method,
    /// Both ends passed the consistency check (and a batch converged).
    pub consistent: bool,
    /// The method converged (smoothers always do).
    pub converged: bool,
    /// [`wire::splice_failure`] code.
    pub failure: u8,
    /// |R| per axis at the start and where the rows rejoin the EKF (−1: no check).
    pub consistency: ([f64; 3], [f64; 3]),
}

/// Why a segment of chunks is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SegmentError {
    /// A chunk failed validation.
    #[error("chunk {chunk}: {reason}")]
    Chunk {
        /// Chunk index.
        chunk: u32,
        /// Why.
        reason: String,
    },
    /// Chunks missing, out of order, or from different requests.
    #[error("chunks out of sequence (expected {expected}, got {got})")]
    Sequence {
        /// The index expected.
        expected: u32,
        /// The index received.
        got: u32,
    },
}

/// Collects one request's chunks into a [`SpliceOutcome`].
#[derive(Debug, Clone, Default)]
pub struct SegmentBuilder {
    rows: Vec<Estimate>,
    next: u32,
}

impl SegmentBuilder {
    /// Adds the next chunk; the outcome once the last one came.
    pub fn push(&mut self, c: &wire::SplicedChunk) -> Result<Option<SpliceOutcome>, SegmentError> {
        let bad = |reason: String| SegmentError::Chunk {
            chunk: c.chunk,
            reason,
        };
        c.validate().map_err(|e| bad(e.to_string()))?;
        if c.chunk != self.next {
            return Err(SegmentError::Sequence {
                expected: self.next,
                got: c.chunk,
            });
        }
        if let (Some(prev), Some(first)) = (self.rows.last(), c.estimates.first())
            && c.epochs > 0
            && first.time_ns <= prev.time.ns()
        {
            return Err(bad("epochs do not follow the previous chunk's".into()));
        }
        self.next += 1;
        for m in &c.estimates[..c.epochs as usize] {
            self.rows
                .push(estimate_from_wire(m).ok_or_else(|| bad("unconvertible estimate".into()))?);
        }
        if c.last == 0 {
            return Ok(None);
        }
        let method = method_of_code(c.method).ok_or_else(|| bad("unknown method".into()))?;
        Ok(Some(SpliceOutcome {
            gap_id: c.gap_id,
            gap: DetectedGap {
                start: MissionTime(c.gap_start_ns),
                end: MissionTime(c.gap_end_ns),
                closed: c.closed == 1,
            },
            until: MissionTime(c.replaced_until_ns),
            rows: std::mem::take(&mut self.rows),
            method,
            consistent: c.consistent == 1,
            converged: c.converged == 1,
            failure: c.failure,
            consistency: (c.consistency_start, c.consistency_end),
        }))
    }
}

/// What became of one gap in the product.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GapSummary {
    /// Identifier.
    pub id: u64,
    /// `sun`, `moon`, `no_stars` or `dropout`.
    pub cause: String,
    /// Last valid frame before, s.
    pub start_s: f64,
    /// First valid frame after (or the end of the data), s.
    pub end_s: f64,
    /// `closed` or `abandoned` (or `open` if the run ended before the detector said).
    pub state: String,
    /// The splice method, if a splice arrived.
    pub method: Option<String>,
    /// Whether it passed the consistency check.
    pub consistent: bool,
    /// |R| per axis at the gap's start and end.
    pub consistency_start: Option<[f64; 3]>,
    /// See `consistency_start`.
    pub consistency_end: Option<[f64; 3]>,
    /// Why not spliced: `method failed`, `longer than the batch buffer`, `timed out`, or none.
    pub failure: Option<String>,
    /// Rows replaced by the splice.
    pub spliced_rows: usize,
    /// Rows flagged degraded.
    pub degraded_rows: usize,
    /// The product's mission time when the splice arrived, minus the gap's end, s (streamed).
    pub latency_mission_s: Option<f64>,
    /// Wall time from the EKF rows reaching the gap's end (the pipeline's mission time passing
    /// the close) to the gap's rows released for writing, s (streamed): it includes waiting for
    /// the post margin's data.
    pub latency_wall_s: Option<f64>,
}

#[derive(Debug, Clone)]
struct GapState {
    id: u64,
    start: MissionTime,
    end: Option<MissionTime>,
    kind: u8,
    cause: u8,
    outcome: Option<SpliceOutcome>,
    timed_out: bool,
    arrived_at: Option<MissionTime>,
    spliced: usize,
    degraded: usize,
}

impl GapState {
    fn resolved(&self) -> bool {
        self.outcome.is_some() || self.timed_out
    }

    /// Rows strictly inside `(start, until)` are this gap's.
    fn until(&self) -> MissionTime {
        match (&self.outcome, self.end) {
            (Some(o), _) => o.until,
            (None, Some(e)) => e,
            (None, None) => MissionTime(i64::MAX),
        }
    }
}

/// A gap's bounds as known when rows are released: `(id, start, end)`; rows strictly between
/// are the gap's (an end not yet known counts as open).
pub type GapBounds = (u64, MissionTime, Option<MissionTime>);

/// The assembler. Feed it estimates, gap events, the gap detector's watermarks and splice
/// outcomes in any interleaving; it emits the rows that are final.
#[derive(Debug, Clone)]
pub struct ProductAssembler {
    base: Source,
    held: VecDeque<(Estimate, Source)>,
    release: Option<MissionTime>,
    release_all: bool,
    gaps: Vec<GapState>,
    /// Gaps whose rows are all written, kept for the summaries (and so that a late event of
    /// theirs is recognised).
    done: Vec<GapState>,
    patience_ns: i64,
    latest: Option<MissionTime>,
}

impl ProductAssembler {
    /// An assembler that gives up on a splice once the rows reach the gap's end plus
    /// `patience_s` (the post margin plus the timeout).
    ///
    /// Rows outside the gaps keep the source `base`: [`Source::Smoothed`] for the definitive
    /// product's smoother rows, [`Source::Ekf`] for filter rows.
    pub fn new(patience_s: f64, base: Source) -> Self {
        ProductAssembler {
            base,
            held: VecDeque::new(),
            release: None,
            release_all: false,
            gaps: Vec::new(),
            done: Vec::new(),
            patience_ns: (patience_s * 1e9) as i64,
            latest: None,
        }
    }

    /// The next estimate to place (time order): the filter's, or the smoother's of the
    /// definitive product.
    pub fn on_estimate(&mut self, e: Estimate) {
        self.on_row(ProductRow {
            estimate: e,
            source: self.base,
        });
    }

    /// [`Self::on_estimate`] with the row's own source outside the gaps (a filter's epoch it
    /// did not deliver, [`Source::Lost`]).
    pub fn on_row(&mut self, row: ProductRow) {
        self.on_filter_time(row.estimate.time);
        self.held.push_back((row.estimate, row.source));
    }

    /// The filter's latest epoch, where the rows placed lag behind it (the definitive
    /// product's): a splice's timeout and its arrival are measured in the filter's mission
    /// time, as the gap detector and the batch node see it.
    pub fn on_filter_time(&mut self, t: MissionTime) {
        self.latest = Some(self.latest.map_or(t, |l| l.max(t)));
    }

    /// Rows held back.
    pub fn held(&self) -> usize {
        self.held.len()
    }

    /// A gap event (validated).
    pub fn on_gap_event(&mut self, e: &wire::GapEvent) {
        if let Some(g) = self.done.iter_mut().find(|g| g.id == e.gap_id) {
            g.kind = e.kind;
            return;
        }
        let g = match self.gaps.iter_mut().find(|g| g.id == e.gap_id) {
            Some(g) => g,
            None => {
                self.gaps.push(GapState {
                    id: e.gap_id,
                    start: MissionTime(e.start_ns),
                    end: None,
                    kind: e.kind,
                    cause: e.cause,
                    outcome: None,
                    timed_out: false,
                    arrived_at: None,
                    spliced: 0,
                    degraded: 0,
                });
                self.gaps.sort_by_key(|g| g.id);
                let Some(g) = self.gaps.iter_mut().find(|g| g.id == e.gap_id) else {
                    return;
                };
                g
            }
        };
        g.kind = e.kind;
        if e.kind != gap_kind::OPENED {
            g.end = Some(MissionTime(e.end_ns));
        }
    }

    /// The gap detector's watermark: no gap it has not announced starts before `t`.
    pub fn on_release(&mut self, t: MissionTime) {
        self.release = Some(self.release.map_or(t, |r| r.max(t)));
    }

    /// The gap detector has ended: every gap is announced.
    pub fn on_release_all(&mut self) {
        self.release_all = true;
    }

    /// A splice arrived.
    pub fn on_outcome(&mut self, o: SpliceOutcome) {
        if self.done.iter().any(|g| g.id == o.gap_id) {
            return;
        }
        let latest = self.latest;
        if let Some(g) = self.gaps.iter_mut().find(|g| g.id == o.gap_id) {
            if !g.timed_out {
                g.arrived_at = latest;
                g.outcome = Some(o);
            }
        } else {
            // The splice overtook the gap's events: keep it for when they come.
            self.gaps.push(GapState {
                id: o.gap_id,
                start: o.gap.start,
                end: Some(o.gap.end),
                kind: if o.gap.closed {
                    gap_kind::CLOSED
                } else {
                    gap_kind::ABANDONED
                },
                cause: wire::GAP_CAUSE_DROPOUT,
                outcome: Some(o),
                timed_out: false,
                arrived_at: latest,
                spliced: 0,
                degraded: 0,
            });
            self.gaps.sort_by_key(|g| g.id);
        }
    }

    /// Every input has ended: splices still missing time out, and all rows are released.
    pub fn finish(&mut self) {
        self.release_all = true;
        for g in self.gaps.iter_mut().filter(|g| !g.resolved()) {
            g.timed_out = true;
        }
    }

    /// Appends the rows that are final to `out`.
    pub fn drain(&mut self, out: &mut Vec<ProductRow>) {
        self.drain_with_ekf(out, &mut |_| {});
    }

    /// The gaps known, as `(id, start, end)` (the end from the splice if the close event is
    /// still on its way): what the summary needs to place a released row.
    pub fn gap_bounds(&self) -> Vec<GapBounds> {
        self.done
            .iter()
            .chain(&self.gaps)
            .map(|g| {
                let end = g.end.or(g.outcome.as_ref().map(|o| o.gap.end));
                (g.id, g.start, end)
            })
            .collect()
    }

    /// [`Self::drain`], handing `ekf` the filter's estimate of each row released, in order
    /// (the row may be a splice's): the summary compares the two inside gaps.
    pub fn drain_with_ekf(&mut self, out: &mut Vec<ProductRow>, ekf: &mut dyn FnMut(&Estimate)) {
        let latest = self.latest.map_or(i64::MIN, MissionTime::ns);
        for g in self.gaps.iter_mut().filter(|g| !g.resolved()) {
            if let Some(end) = g.end
                && latest > end.ns().saturating_add(self.patience_ns)
            {
                g.timed_out = true;
            }
        }
        while let Some((e, source)) = self.held.front().copied() {
            let t = e.time;
            if !self.release_all && self.release.is_none_or(|r| t > r) {
                break;
            }
            if self.gaps.iter().any(|g| !g.resolved() && g.start < t) {
                break;
            }
            let mut row = ProductRow {
                estimate: e,
                source,
            };
            let mut owner = None;
            for (k, g) in self.gaps.iter().enumerate() {
                if g.start < t && t < g.until() {
                    owner = Some(k);
                    row = match g.outcome.as_ref().and_then(|o| {
                        o.rows
                            .binary_search_by_key(&t, |r| r.time)
                            .ok()
                            .map(|i| (o.rows[i], o.method))
                    }) {
                        Some((s, m)) => ProductRow {
                            estimate: s,
                            source: Source::Splice(m),
                        },
                        _ => ProductRow {
                            estimate: e,
                            source: Source::Degraded,
                        },
                    };
                }
            }
            if let Some(k) = owner {
                if row.source == Source::Degraded {
                    self.gaps[k].degraded += 1;
                } else {
                    self.gaps[k].spliced += 1;
                }
            }
            out.push(row);
            ekf(&e);
            self.held.pop_front();
        }
        // The rows held over a long gap are out: their ring's capacity is given back.
        self.held.release_excess();
        // Gaps behind the written rows are finished: the per-row scan stays short.
        if let Some(t) = out.last().map(|r| r.estimate.time) {
            let mut k = 0;
            while k < self.gaps.len() {
                if self.gaps[k].resolved() && self.gaps[k].until() <= t {
                    let mut finished = self.gaps.remove(k);
                    // Its rows are written; the summary needs only the verdict. Kept, every
                    // gap's spliced rows would stay for the rest of the run (2–4 MB a gap).
                    if let Some(o) = &mut finished.outcome {
                        o.rows = Vec::new();
                    }
                    self.done.push(finished);
                } else {
                    k += 1;
                }
            }
        }
    }

    /// The gaps so far (latencies left for the node to fill in).
    pub fn summaries(&self) -> Vec<GapSummary> {
        let mut all: Vec<&GapState> = self.done.iter().chain(&self.gaps).collect();
        all.sort_by_key(|g| g.id);
        all.into_iter()
            .map(|g| {
                let o = g.outcome.as_ref();
                let failure = if g.timed_out {
                    Some("timed out".to_string())
                } else {
                    o.and_then(|o| {
                        crate::nodes::message_conversions::splice_rejection(
                            o.failure,
                            o.converged,
                            o.consistent,
                        )
                    })
                    .map(str::to_string)
                };
                let check = |r: [f64; 3]| (r[0] >= 0.0).then_some(r);
                GapSummary {
                    id: g.id,
                    cause: cause_name(g.cause).to_string(),
                    start_s: g.start.as_secs_f64(),
                    end_s: g.end.unwrap_or(g.start).as_secs_f64(),
                    state: match g.kind {
                        gap_kind::CLOSED => "closed",
                        gap_kind::ABANDONED => "abandoned",
                        _ => "open",
                    }
                    .to_string(),
                    method: o.map(|o| o.method.to_string()),
                    consistent: o.is_some_and(|o| o.consistent) && !g.timed_out,
                    consistency_start: o.and_then(|o| check(o.consistency.0)),
                    consistency_end: o.and_then(|o| check(o.consistency.1)),
                    failure,
                    spliced_rows: g.spliced,
                    degraded_rows: g.degraded,
                    latency_mission_s: match (g.arrived_at, g.end) {
                        (Some(a), Some(e)) => Some((a.ns() - e.ns()) as f64 * 1e-9),
                        _ => None,
                    },
                    latency_wall_s: None,
                }
            })
            .collect()
    }
}

/// The name of a gap cause code.
pub fn cause_name(code: u8) -> &'static str {
    use padstream_messages::StarStatus;
    match StarStatus::from_code(code) {
        Ok(StarStatus::Sun) => "sun",
        Ok(StarStatus::Moon) => "moon",
        Ok(StarStatus::NoStars) => "no_stars",
        _ => "dropout",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimators::{C15, FilterTuning};
    use crate::nodes::message_conversions::{gyro_to_wire, splice_to_chunks, star_to_wire};
    use crate::nodes::one_process::stream_offline;
    use crate::offline::GapSettings;
    use crate::offline::{SpliceSettings, apply_splice};
    use crate::scenario::Scenario;
    use crate::sim::Simulation;

    /// The node logic fed estimates, gap events, watermarks and chunked splices in a bus-like
    /// interleaving (splices arriving late) writes exactly the offline rows, and holds back
    /// what a splice may still change.
    #[test]
    fn assembled_rows_equal_the_offline_splice() {
        let mut s = Scenario::from_file(std::path::Path::new("launch/scenarios/starless_800.toml"))
            .unwrap();
        s.duration = 5800.0;
        let d = Simulation::new(s.sim_config().unwrap()).collect_all();
        let gyro: Vec<_> = d.gyro.iter().map(gyro_to_wire).collect();
        let stars: Vec<_> = d.stars.iter().map(star_to_wire).collect();
        let settings = SpliceSettings::default();
        let run = stream_offline::<C15>(
            &gyro,
            &stars,
            FilterTuning::default(),
            GapSettings::default(),
            settings,
            17_400.0,
            &crate::launch::ProductConfig::default(),
        )
        .unwrap();
        let mut expected: Vec<ProductRow> = run
            .filtered
            .estimates
            .iter()
            .map(|e| ProductRow {
                estimate: *e,
                source: Source::Ekf,
            })
            .collect();
        for sv in &run.served {
            apply_splice(&mut expected, &sv.splice);
        }
        let closed = run
            .gap_events
            .iter()
            .find(|e| e.kind == gap_kind::CLOSED)
            .unwrap();
        let start = MissionTime(closed.start_ns);

        let mut a = ProductAssembler::new(settings.post_margin_s + 1800.0, Source::Ekf);
        let mut out = Vec::new();
        let mut events = run.gap_events.iter().peekable();
        let mut outcome = None;
        let valid: Vec<i64> = d
            .stars
            .iter()
            .filter(|f| f.status().is_valid())
            .map(|f| f.time.ns())
            .collect();
        for e in &run.filtered.estimates {
            a.on_estimate(*e);
            // The detector's watermark (its last valid frame) trails the rows by 2 s; its
            // events come when due.
            let seen = e.time.ns() - 2_000_000_000;
            let k = valid.partition_point(|&t| t <= seen);
            if k > 0 {
                a.on_release(MissionTime(valid[k - 1]));
            }
            while let Some(g) = events.next_if(|g| g.end_ns <= e.time.ns()) {
                a.on_gap_event(g);
            }
            a.drain(&mut out);
            // The splice arrives 100 s after its window is complete.
            let ready = closed.end_ns + ((settings.post_margin_s + 100.0) * 1e9) as i64;
            if outcome.is_none() && e.time.ns() >= ready {
                assert!(
                    out.last().is_some_and(|r| r.estimate.time <= start),
                    "rows after the gap's start were written before its splice"
                );
                let mut b = SegmentBuilder::default();
                let sv = &run.served[0];
                for c in splice_to_chunks(sv.request_id, sv.gap_id, &sv.splice, settings.method) {
                    outcome = b.push(&c).unwrap().or(outcome.take());
                }
                a.on_outcome(outcome.clone().unwrap());
            }
        }
        for g in events {
            a.on_gap_event(g);
        }
        a.finish();
        a.drain(&mut out);
        assert_eq!(a.held(), 0);
        assert_eq!(out.len(), expected.len());
        // What the product file holds (the wire has no calibration 1-sigma).
        let written = |r: &ProductRow| {
            let e = &r.estimate;
            (
                e.time,
                e.attitude,
                e.attitude_sigma,
                e.calibration,
                e.flags,
                r.source,
            )
        };
        if let Some(k) = (0..out.len()).find(|&k| written(&out[k]) != written(&expected[k])) {
            panic!("row {k} differs:\n{:?}\n{:?}", out[k], expected[k]);
        }
        let sum = a.summaries();
        assert_eq!(sum.len(), 1);
        assert!(sum[0].consistent && sum[0].spliced_rows > 7000, "{sum:?}");
        assert_eq!(sum[0].cause, "sun");
    }
}
