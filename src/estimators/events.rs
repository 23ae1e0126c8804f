//! Merging the gyro and star streams into one sequence of filter events, by mission time.
//!
//! At a gyro epoch `t_k` the order is the one of algorithms.md §4: apply the star frame stamped
//! `t_k` (if any), record the estimate, then propagate with the sample's rate. A frame stamped
//! inside an interval splits the propagation there (the rate is taken constant over the
//! sample). A hole in the gyro stream is coasted over with the last rate, and the next record
//! is flagged. Blind frames carry no measurement and produce no event (they are counted).

use nalgebra::Vector3;
use padstream_messages::GyroStatus;

use super::EstimateError;
use crate::telemetry::{GyroSample, StarFrame, StarMeasurement};
use crate::time::MissionTime;

/// One step of work for a filter, in mission-time order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// Produce the estimate at this gyro epoch.
    Record {
        /// The gyro epoch.
        time: MissionTime,
        /// The propagation since the previous record used a held rate (hole or invalid sample).
        coasted: bool,
    },
    /// Apply a star measurement taken at the current filter time.
    Star {
        /// The frame's time (equal to the filter time when the event is reached).
        time: MissionTime,
        /// The measurement.
        measurement: StarMeasurement,
    },
    /// Propagate the filter over `dt` seconds with the measured rate `rate` (rad/s).
    Propagate {
        /// Measured (uncorrected) body rate over the piece, rad/s.
        rate: Vector3<f64>,
        /// Length of the piece, s.
        dt: f64,
        /// Mission time at the end of the piece.
        end: MissionTime,
    },
}

/// What the merge did with its input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MergeReport {
    /// Gyro epochs (records).
    pub gyro_epochs: u64,
    /// Gyro samples flagged invalid, propagated with the last valid rate.
    pub gyro_invalid: u64,
    /// Holes in the gyro stream coasted over.
    pub gyro_holes: u64,
    /// Valid star frames turned into updates.
    pub star_updates: u64,
    /// Blind star frames (no measurement).
    pub star_blind: u64,
    /// Star frames outside the span of the gyro data.
    pub star_outside: u64,
}

fn seconds(ns: i64) -> f64 {
    ns as f64 / 1e9
}

/// The update event of a valid frame (counted), or `None` for a blind one (counted).
fn star_event(frame: &StarFrame, report: &mut MergeReport) -> Option<Event> {
    match frame.measurement() {
        Some(m) => {
            report.star_updates += 1;
            Some(Event::Star {
                time: frame.time,
                measurement: *m,
            })
        }
        None => {
            report.star_blind += 1;
            None
        }
    }
}

/// The merge as a stream: gyro samples and star frames are pushed as they arrive (each stream
/// in its own time order), and [`StreamMerger::drain`] emits the events that are final.
///
/// A gyro sample covering `[t, t + Δ)` is final once no star frame stamped before `t + Δ` can
/// still arrive: the star stream's watermark (the time of its latest frame, frames being in
/// order, or a later [`StreamMerger::advance_stars`] promise) has reached `t + Δ`, or the star
/// stream has ended. When a sample becomes final changes nothing in its events. The offline [`merge`] is this
/// merger fed everything at once, so streamed and offline events are the same, bit for bit.
#[derive(Debug, Clone, Default)]
pub struct StreamMerger {
    stars: std::collections::VecDeque<StarFrame>,
    gyro: std::collections::VecDeque<GyroSample>,
    last_star: Option<MissionTime>,
    star_watermark: Option<MissionTime>,
    stars_closed: bool,
    previous_end: Option<MissionTime>,
    last_rate: Vector3<f64>,
    coasted: bool,
    report: MergeReport,
}

impl StreamMerger {
    /// An empty merger.
    pub fn new() -> Self {
        StreamMerger::default()
    }

    /// Accepts the next star frame; frames must come in strictly increasing time.
    pub fn push_star(&mut self, frame: StarFrame) -> Result<(), EstimateError> {
        if let Some(prev) = self.last_star
            && frame.time <= prev
        {
            return Err(EstimateError::StarTimeNotIncreasing {
                seq: frame.seq,
                time: frame.time.ns(),
                previous: prev.ns(),
            });
        }
        self.last_star = Some(frame.time);
        self.stars.push_back(frame);
        Ok(())
    }

    /// The star stream promises that no frame stamped before `time` will come (a
    /// [`padstream_messages::wire::Watermark`]); a promise earlier than a previous one changes
    /// nothing.
    pub fn advance_stars(&mut self, time: MissionTime) {
        self.star_watermark = Some(self.star_watermark.map_or(time, |w| w.max(time)));
    }

    /// The star stream has ended: no frame will come any more.
    pub fn close_stars(&mut self) {
        self.stars_closed = true;
    }

    /// Accepts the next gyro sample (checked when it is processed).
    pub fn push_gyro(&mut self, sample: GyroSample) {
        self.gyro.push_back(sample);
    }

    /// Gyro samples received but not yet final.
    pub fn pending_gyro(&self) -> usize {
        self.gyro.len()
    }

    /// Valid or blind star frames no gyro sample covers so far: before the first sample, and
    /// (once the gyro data has ended) the ones still buffered, e.g. a frame stamped at the end
    /// of the last sample's interval, where no epoch follows to record it.
    pub fn unused_stars(&self) -> u64 {
        self.report.star_outside + self.stars.len() as u64
    }

    /// What the merge did so far. Frames still buffered after the gyro data ended are counted
    /// as outside by [`StreamMerger::finish`].
    pub fn report(&self) -> MergeReport {
        self.report
    }

    /// Appends the events of every gyro sample that is final to `out`.
    pub fn drain(&mut self, out: &mut Vec<Event>) -> Result<(), EstimateError> {
        while let Some(g) = self.gyro.front().copied() {
            if g.interval_ns <= 0 {
                return Err(EstimateError::BadInterval {
                    seq: g.seq,
                    interval_ns: g.interval_ns,
                });
            }
            let end = g.time.plus_ns(g.interval_ns);
            // Frames stamped exactly `end` belong to the next epoch, so a promise about the
            // times before `end` is enough.
            let known = self.stars_closed
                || self.last_star.is_some_and(|t| t >= end)
                || self.star_watermark.is_some_and(|t| t >= end);
            if !known {
                break;
            }
            self.gyro.pop_front();
            self.process(&g, end, out)?;
        }
        Ok(())
    }

    /// Ends the merge: the report, with buffered frames that no gyro sample covers counted as
    /// outside.
    pub fn finish(mut self) -> MergeReport {
        self.report.star_outside += self.stars.len() as u64;
        self.report
    }

    /// Emits star events and propagation pieces from `from` up to (excluding) `to`.
    fn cover(
        &mut self,
        out: &mut Vec<Event>,
        from: MissionTime,
        to: MissionTime,
        rate: Vector3<f64>,
    ) {
        let mut cur = from;
        while let Some(frame) = self.stars.front().copied().filter(|f| f.time < to) {
            self.stars.pop_front();
            if let Some(update) = star_event(&frame, &mut self.report) {
                if frame.time > cur {
                    out.push(Event::Propagate {
                        rate,
                        dt: seconds(frame.time.ns() - cur.ns()),
                        end: frame.time,
                    });
                    cur = frame.time;
                }
                out.push(update);
            }
        }
        if to > cur {
            out.push(Event::Propagate {
                rate,
                dt: seconds(to.ns() - cur.ns()),
                end: to,
            });
        }
    }

    fn process(
        &mut self,
        g: &GyroSample,
        end: MissionTime,
        out: &mut Vec<Event>,
    ) -> Result<(), EstimateError> {
        match self.previous_end {
            Some(prev) if g.time < prev => {
                return Err(EstimateError::GyroTimeNotIncreasing {
                    seq: g.seq,
                    start: g.time.ns(),
                    previous_end: prev.ns(),
                });
            }
            Some(prev) if g.time > prev => {
                self.report.gyro_holes += 1;
                self.coasted = true;
                let rate = self.last_rate;
                self.cover(out, prev, g.time, rate);
            }
            Some(_) => {}
            None => {
                while self.stars.front().is_some_and(|f| f.time < g.time) {
                    self.stars.pop_front();
                    self.report.star_outside += 1;
                }
            }
        }
        while let Some(frame) = self.stars.front().copied().filter(|f| f.time == g.time) {
            self.stars.pop_front();
            out.extend(star_event(&frame, &mut self.report));
        }
        out.push(Event::Record {
            time: g.time,
            coasted: self.coasted,
        });
        self.report.gyro_epochs += 1;
        self.coasted = false;
        let rate = if g.status == GyroStatus::Valid {
            g.angle_increment_rad / seconds(g.interval_ns)
        } else {
            self.report.gyro_invalid += 1;
            self.coasted = true;
            self.last_rate
        };
        self.cover(out, g.time, end, rate);
        self.previous_end = Some(end);
        self.last_rate = rate;
        Ok(())
    }
}

/// Merges time-ordered gyro samples and star frames into filter events (the
/// [`StreamMerger`] fed everything at once).
pub fn merge(
    gyro: &[GyroSample],
    stars: &[StarFrame],
) -> Result<(Vec<Event>, MergeReport), EstimateError> {
    let mut merger = StreamMerger::new();
    for frame in stars {
        merger.push_star(*frame)?;
    }
    merger.close_stars();
    let mut events = Vec::with_capacity(gyro.len() * 2 + stars.len());
    for g in gyro {
        merger.push_gyro(*g);
    }
    merger.drain(&mut events)?;
    Ok((events, merger.finish()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::Quat;
    use crate::telemetry::StarReading;
    use padstream_messages::StarStatus;

    fn gyro(k: i64) -> GyroSample {
        GyroSample {
            time: MissionTime(k * 100),
            seq: k as u64,
            interval_ns: 100,
            angle_increment_rad: Vector3::new(1e-7, 0.0, 0.0),
            status: GyroStatus::Valid,
        }
    }

    fn star(t: i64, valid: bool) -> StarFrame {
        StarFrame {
            time: MissionTime(t),
            seq: t as u64,
            reading: if valid {
                StarReading::Valid(StarMeasurement {
                    attitude: Quat::identity(),
                    sigma_rad: Vector3::repeat(1e-5),
                    stars: 0,
                })
            } else {
                StarReading::Blind(StarStatus::Sun)
            },
        }
    }

    fn kinds(events: &[Event]) -> String {
        events
            .iter()
            .map(|e| match e {
                Event::Record { time, coasted } => {
                    format!("R{}{}", time.ns(), if *coasted { "c" } else { "" })
                }
                Event::Star { time, .. } => format!("S{}", time.ns()),
                Event::Propagate { end, .. } => format!("P{}", end.ns()),
            })
            .collect::<Vec<_>>()
            .join(" ")
    }

    /// A frame stamped at the end of the last gyro interval has no epoch after it: it is not
    /// used, and the merger counts it (with the ones before the first sample).
    #[test]
    fn frames_outside_the_gyro_span_are_counted() {
        let mut m = StreamMerger::new();
        for t in [-5, 0, 150, 300] {
            m.push_star(star(t, true)).unwrap();
        }
        m.close_stars();
        for k in 0..3 {
            m.push_gyro(gyro(k));
        }
        let mut out = Vec::new();
        m.drain(&mut out).unwrap();
        // Samples 0..3 span [0, 300): the frames at -5 and at 300 are outside it.
        assert_eq!(m.unused_stars(), 2);
        assert_eq!(m.report().star_updates, 2);
        assert_eq!(m.finish().star_outside, 2);
    }

    #[test]
    fn update_record_propagate_order_and_split_intervals() {
        let g: Vec<_> = (0..3).map(gyro).collect();
        let s = vec![
            star(-5, true),
            star(0, true),
            star(150, true),
            star(200, false),
        ];
        let (events, report) = merge(&g, &s).unwrap();
        assert_eq!(kinds(&events), "S0 R0 P100 R100 P150 S150 P200 R200 P300");
        assert_eq!(report.star_updates, 2);
        assert_eq!(report.star_blind, 1);
        assert_eq!(report.star_outside, 1);
        // The split pieces carry their share of the interval.
        let dts: Vec<f64> = events
            .iter()
            .filter_map(|e| match e {
                Event::Propagate { dt, .. } => Some(*dt),
                _ => None,
            })
            .collect();
        assert_eq!(dts, vec![1e-7, 5e-8, 5e-8, 1e-7]);
    }

    #[test]
    fn holes_are_coasted_and_flagged() {
        let g = vec![gyro(0), gyro(3)];
        let (events, report) = merge(&g, &[star(200, true)]).unwrap();
        assert_eq!(kinds(&events), "R0 P100 P200 S200 P300 R300c P400");
        assert_eq!(report.gyro_holes, 1);
    }

    /// Frames and samples pushed one by one, interleaved as a bus delivers them, give exactly
    /// the offline events; nothing is emitted before the star watermark allows it.
    #[test]
    fn streamed_merge_equals_offline_merge() {
        let g: Vec<_> = (0..50).map(gyro).collect();
        let s: Vec<_> = (0..50)
            .filter(|t| t % 7 != 3)
            .map(|t| star(t * 100 + if t % 5 == 0 { 30 } else { 0 }, t % 11 != 4))
            .collect();
        let (offline, offline_report) = merge(&g, &s).unwrap();
        let mut m = StreamMerger::new();
        let mut streamed = Vec::new();
        let mut si = 0;
        for sample in &g {
            m.push_gyro(*sample);
            m.drain(&mut streamed).unwrap();
            // The star for this epoch has not come yet: the sample must wait.
            assert!(m.pending_gyro() >= 1);
            while si < s.len() && s[si].time.ns() <= sample.time.ns() + 150 {
                m.push_star(s[si]).unwrap();
                si += 1;
                m.drain(&mut streamed).unwrap();
            }
        }
        for frame in &s[si..] {
            m.push_star(*frame).unwrap();
        }
        m.close_stars();
        m.drain(&mut streamed).unwrap();
        assert_eq!(m.pending_gyro(), 0);
        assert_eq!(m.finish(), offline_report);
        assert_eq!(streamed, offline);
    }

    /// Watermarks between sparse frames release each sample as soon as its interval is covered
    /// (not only when the next frame comes), and the events stay the offline ones.
    #[test]
    fn watermarks_release_samples_early_and_change_no_event() {
        let g: Vec<_> = (0..40).map(gyro).collect();
        // One frame per 10 samples, as 1 Hz stars against a 10 Hz gyro.
        let s: Vec<_> = (0..4).map(|k| star(k * 1000, k != 2)).collect();
        let (offline, _) = merge(&g, &s).unwrap();
        let mut m = StreamMerger::new();
        let mut streamed = Vec::new();
        let mut si = 0;
        for sample in &g {
            let end = sample.time.ns() + sample.interval_ns;
            while si < s.len() && s[si].time.ns() <= sample.time.ns() {
                m.push_star(s[si]).unwrap();
                si += 1;
            }
            m.push_gyro(*sample);
            m.drain(&mut streamed).unwrap();
            assert_eq!(m.pending_gyro(), 1, "released before the stars were known");
            m.advance_stars(MissionTime(end - 1));
            m.drain(&mut streamed).unwrap();
            assert_eq!(
                m.pending_gyro(),
                1,
                "released on a promise short of its end"
            );
            m.advance_stars(MissionTime(end));
            // A stale promise does not move the watermark back.
            m.advance_stars(MissionTime(0));
            m.drain(&mut streamed).unwrap();
            assert_eq!(m.pending_gyro(), 0, "held although no frame can come");
        }
        m.close_stars();
        m.drain(&mut streamed).unwrap();
        assert_eq!(streamed, offline);
    }

    #[test]
    fn out_of_order_input_is_an_error() {
        let g = vec![gyro(1), gyro(0)];
        assert!(matches!(
            merge(&g, &[]),
            Err(EstimateError::GyroTimeNotIncreasing { seq: 0, .. })
        ));
        let s = vec![star(100, true), star(100, true)];
        assert!(matches!(
            merge(&[gyro(0)], &s),
            Err(EstimateError::StarTimeNotIncreasing { .. })
        ));
    }
}
