//! The streaming gap detector: starless intervals found from the star stream as it arrives.
//!
//! A gap opens when no valid frame has come for longer than the threshold — frames flagged
//! blind (Sun, Moon, no stars) and missing frames alike — and closes at the first of
//! `close_after` consecutive valid frames. Every decision is a function of the frames' mission
//! times, never of when they arrived: an `OPENED` event carries `end_ns = start + threshold`
//! (the moment the gap was certain), a `CLOSED` one the first valid frame after, an `ABANDONED`
//! one the end of the gyro data. With `close_after = 1` the gaps are those of
//! [`crate::offline::detect_gaps`].

use padstream_messages::StarStatus;
use padstream_messages::wire::{self, GAP_CAUSE_DROPOUT, GapEvent, gap_kind};

use crate::offline::{DetectedGap, GapSettings};
use crate::time::MissionTime;

#[derive(Debug, Clone, Copy)]
struct Open {
    id: u64,
    start_ns: i64,
    cause: u8,
    announced: bool,
    /// Valid frames in a row so far, and the first one's time.
    run: u32,
    run_start_ns: i64,
}

/// The detector. Feed it the star frames (in time order, validated), star watermarks and the
/// gyro stream's first and last times; it appends [`GapEvent`]s.
#[derive(Debug, Clone)]
pub struct GapDetector {
    settings: GapSettings,
    /// The last valid frame, or the first gyro epoch before any.
    last_valid_ns: Option<i64>,
    /// The first blind status since the last valid frame.
    blind_cause: Option<u8>,
    open: Option<Open>,
    next_id: u64,
    seq: u64,
    last_star_ns: Option<i64>,
    last_gyro_ns: Option<i64>,
    /// Frames that came before the first gyro sample, held until it comes.
    early: Vec<(i64, StarStatus)>,
    /// Gaps found so far (closed or abandoned).
    pub gaps: Vec<DetectedGap>,
}

impl GapDetector {
    /// A detector with `settings`.
    pub fn new(settings: GapSettings) -> Self {
        GapDetector {
            settings,
            last_valid_ns: None,
            blind_cause: None,
            open: None,
            next_id: 0,
            seq: 0,
            last_star_ns: None,
            last_gyro_ns: None,
            early: Vec::new(),
            gaps: Vec::new(),
        }
    }

    /// Takes a gyro message from the bus: validated (a rejected one changes nothing and its
    /// reason is returned); the first accepted one starts the data.
    pub fn on_gyro_message(
        &mut self,
        m: &wire::GyroSample,
        out: &mut Vec<GapEvent>,
    ) -> Result<(), String> {
        m.validate(self.last_gyro_ns).map_err(|e| e.to_string())?;
        self.last_gyro_ns = Some(m.time_ns);
        if !self.started() {
            self.on_gyro_start(m.time_ns);
            for (t, status) in std::mem::take(&mut self.early) {
                self.on_star(t, status, out);
            }
        }
        Ok(())
    }

    /// Takes a star message from the bus: validated (a rejected one changes nothing and its
    /// reason is returned).
    pub fn on_star_message(
        &mut self,
        m: &wire::StarFrame,
        out: &mut Vec<GapEvent>,
    ) -> Result<(), String> {
        m.validate(self.last_star_ns).map_err(|e| e.to_string())?;
        let status = StarStatus::from_code(m.status).map_err(|e| e.to_string())?;
        self.last_star_ns = Some(m.time_ns);
        // Whether frames or the first gyro sample come first must not matter.
        if self.started() {
            self.on_star(m.time_ns, status, out);
        } else {
            self.early.push((m.time_ns, status));
        }
        Ok(())
    }

    /// No gap this detector has not announced yet can contain a time at or before this, ns
    /// (a gap starts at the last valid frame): the product may write rows up to it.
    pub fn release_ns(&self) -> Option<i64> {
        self.last_valid_ns
    }

    /// The last accepted gyro epoch, ns.
    pub fn last_gyro_ns(&self) -> Option<i64> {
        self.last_gyro_ns
    }

    /// Whether the gyro stream's start is known (frames must wait for it: a gap can begin at
    /// the start of the data).
    pub fn started(&self) -> bool {
        self.last_valid_ns.is_some()
    }

    /// The first gyro epoch: the data begin here.
    pub fn on_gyro_start(&mut self, time_ns: i64) {
        if self.last_valid_ns.is_none() {
            self.last_valid_ns = Some(time_ns);
        }
    }

    fn event(&mut self, id: u64, start_ns: i64, end_ns: i64, kind: u8, cause: u8) -> GapEvent {
        let e = GapEvent {
            gap_id: id,
            seq: self.seq,
            start_ns,
            end_ns,
            kind,
            cause,
            _reserved: [0; 6],
        };
        self.seq += 1;
        e
    }

    fn cause(&self) -> u8 {
        self.blind_cause.unwrap_or(GAP_CAUSE_DROPOUT)
    }

    /// Opens a gap if the star stream is known up to `known_ns` and no valid frame came for
    /// longer than the threshold.
    fn check_open(&mut self, known_ns: i64, out: &mut Vec<GapEvent>) {
        let Some(last) = self.last_valid_ns else {
            return;
        };
        if self.open.is_none() && known_ns - last > self.settings.threshold_ns {
            let id = self.next_id;
            self.next_id += 1;
            let cause = self.cause();
            let end = last + self.settings.threshold_ns;
            out.push(self.event(id, last, end, gap_kind::OPENED, cause));
            self.open = Some(Open {
                id,
                start_ns: last,
                cause,
                announced: true,
                run: 0,
                run_start_ns: 0,
            });
        }
    }

    /// Takes the next star frame (time order; blind ones carry their status).
    pub fn on_star(&mut self, time_ns: i64, status: StarStatus, out: &mut Vec<GapEvent>) {
        if !status.is_valid() {
            if let Some(o) = &mut self.open {
                o.run = 0;
            } else if self.blind_cause.is_none() {
                self.blind_cause = Some(status.code());
            }
            self.check_open(time_ns, out);
            return;
        }
        let Some(last) = self.last_valid_ns else {
            return;
        };
        // A valid frame after a silence longer than the threshold that no watermark announced.
        if self.open.is_none() && time_ns - last > self.settings.threshold_ns {
            let id = self.next_id;
            self.next_id += 1;
            self.open = Some(Open {
                id,
                start_ns: last,
                cause: self.cause(),
                announced: false,
                run: 0,
                run_start_ns: 0,
            });
        }
        match self.open {
            None => {
                self.last_valid_ns = Some(time_ns.max(last));
                self.blind_cause = None;
            }
            Some(mut o) => {
                if o.run == 0 {
                    o.run_start_ns = time_ns;
                }
                o.run += 1;
                self.open = Some(o);
                if o.run >= self.settings.close_after.max(1) {
                    if !o.announced {
                        let end = o.start_ns + self.settings.threshold_ns;
                        out.push(self.event(o.id, o.start_ns, end, gap_kind::OPENED, o.cause));
                    }
                    out.push(self.event(
                        o.id,
                        o.start_ns,
                        o.run_start_ns,
                        gap_kind::CLOSED,
                        o.cause,
                    ));
                    self.gaps.push(DetectedGap {
                        start: MissionTime(o.start_ns),
                        end: MissionTime(o.run_start_ns),
                        closed: true,
                    });
                    self.open = None;
                    self.last_valid_ns = Some(time_ns);
                    self.blind_cause = None;
                }
            }
        }
    }

    /// The star stream promises no frame before `time_ns` will come.
    pub fn on_watermark(&mut self, time_ns: i64, out: &mut Vec<GapEvent>) {
        self.check_open(time_ns, out);
    }

    /// Both streams ended; `gyro_end_ns` is the last gyro epoch. A gap still open, or a silence
    /// longer than the threshold at the end, is abandoned.
    pub fn on_end(&mut self, gyro_end_ns: i64, out: &mut Vec<GapEvent>) {
        if !self.started() {
            // No gyro data: nothing to find gaps in.
            self.early.clear();
            return;
        }
        self.check_open(gyro_end_ns, out);
        if let Some(o) = self.open.take() {
            out.push(self.event(o.id, o.start_ns, gyro_end_ns, gap_kind::ABANDONED, o.cause));
            self.gaps.push(DetectedGap {
                start: MissionTime(o.start_ns),
                end: MissionTime(gyro_end_ns),
                closed: false,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::offline::detect_gaps;
    use crate::scenario::Scenario;
    use crate::sim::Simulation;

    const S: i64 = 1_000_000_000;

    fn kinds(events: &[GapEvent]) -> Vec<(u64, u8, i64, i64, u8)> {
        events
            .iter()
            .map(|e| (e.gap_id, e.kind, e.start_ns / S, e.end_ns / S, e.cause))
            .collect()
    }

    /// Blind frames, a dropout, and the end of the data: events, causes and times; the same
    /// decisions whether or not watermarks came in between.
    #[test]
    fn blind_frames_dropouts_and_the_end() {
        // Valid 0..=20, Sun 21..=40, valid 41..=60, nothing 61..=79, valid 80..=90, then
        // nothing to the end of the gyro data at 105.
        let frames: Vec<(i64, StarStatus)> = (0..=90)
            .filter(|t| !(61..80).contains(t))
            .map(|t| {
                let st = if (21..=40).contains(&t) {
                    StarStatus::Sun
                } else {
                    StarStatus::Valid
                };
                (t, st)
            })
            .collect();
        let run = |marks: bool| {
            let mut d = GapDetector::new(GapSettings::default());
            let mut out = Vec::new();
            d.on_gyro_start(0);
            for &(t, st) in &frames {
                if marks {
                    for w in (t - 1) * 10..t * 10 {
                        d.on_watermark(w * S / 10, &mut out);
                    }
                }
                d.on_star(t * S, st, &mut out);
            }
            d.on_end(105 * S, &mut out);
            (kinds(&out), d.gaps)
        };
        let (with, gaps) = run(true);
        let sun = StarStatus::Sun.code();
        assert_eq!(
            with,
            vec![
                (0, gap_kind::OPENED, 20, 30, sun),
                (0, gap_kind::CLOSED, 20, 41, sun),
                (1, gap_kind::OPENED, 60, 70, GAP_CAUSE_DROPOUT),
                (1, gap_kind::CLOSED, 60, 80, GAP_CAUSE_DROPOUT),
                (2, gap_kind::OPENED, 90, 100, GAP_CAUSE_DROPOUT),
                (2, gap_kind::ABANDONED, 90, 105, GAP_CAUSE_DROPOUT),
            ]
        );
        let (without, gaps_without) = run(false);
        assert_eq!(without, with);
        assert_eq!(gaps, gaps_without);
        assert_eq!(gaps.len(), 3);
        // A silence of exactly the threshold at the end is no gap.
        let mut d = GapDetector::new(GapSettings::default());
        let mut out = Vec::new();
        d.on_gyro_start(85 * S);
        d.on_star(90 * S, StarStatus::Valid, &mut out);
        d.on_end(100 * S, &mut out);
        assert!(out.is_empty() && d.gaps.is_empty());
    }

    /// `close_after` valid frames in a row close a gap; a blind frame inside the run restarts it.
    #[test]
    fn a_gap_closes_after_consecutive_valid_frames() {
        let mut d = GapDetector::new(GapSettings {
            threshold_ns: 10 * S,
            close_after: 3,
        });
        let mut out = Vec::new();
        d.on_gyro_start(0);
        d.on_star(0, StarStatus::Valid, &mut out);
        for t in 1..=20 {
            d.on_star(t * S, StarStatus::Moon, &mut out);
        }
        for (t, st) in [
            (21, true),
            (22, true),
            (23, false),
            (24, true),
            (25, true),
            (26, true),
        ] {
            let st = if st {
                StarStatus::Valid
            } else {
                StarStatus::Moon
            };
            d.on_star(t * S, st, &mut out);
        }
        let moon = StarStatus::Moon.code();
        assert_eq!(
            kinds(&out),
            vec![
                (0, gap_kind::OPENED, 0, 10, moon),
                (0, gap_kind::CLOSED, 0, 24, moon)
            ]
        );
    }

    /// On simulated starless scenarios the streaming detector finds exactly the offline gaps.
    #[test]
    fn equals_the_offline_detection_on_scenarios() {
        for name in ["starless_800", "rtw_starless_2000"] {
            let path = format!("launch/scenarios/{name}.toml");
            let mut s = Scenario::from_file(std::path::Path::new(&path)).unwrap();
            s.duration = s.duration.min(8000.0);
            let d = Simulation::new(s.sim_config().unwrap()).collect_all();
            let (first, last) = (d.gyro[0].time, d.gyro[d.gyro.len() - 1].time);
            let offline = detect_gaps(&d.stars, first, last, 10 * S);
            let mut det = GapDetector::new(GapSettings::default());
            let mut out = Vec::new();
            det.on_gyro_start(first.ns());
            for f in &d.stars {
                det.on_star(f.time.ns(), f.status(), &mut out);
            }
            det.on_end(last.ns(), &mut out);
            assert!(!offline.is_empty(), "{name}: no gap to compare");
            assert_eq!(det.gaps, offline, "{name}");
        }
    }
}
