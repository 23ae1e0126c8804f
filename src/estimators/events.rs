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

/// Merges time-ordered gyro samples and star frames into filter events.
pub fn merge(
    gyro: &[GyroSample],
    stars: &[StarFrame],
) -> Result<(Vec<Event>, MergeReport), EstimateError> {
    for pair in stars.windows(2) {
        if pair[1].time <= pair[0].time {
            return Err(EstimateError::StarTimeNotIncreasing {
                seq: pair[1].seq,
                time: pair[1].time.ns(),
                previous: pair[0].time.ns(),
            });
        }
    }
    let mut report = MergeReport::default();
    let mut events = Vec::with_capacity(gyro.len() * 2 + stars.len());
    let mut si = 0;
    let mut previous_end: Option<MissionTime> = None;
    let mut last_rate = Vector3::zeros();
    let mut coasted = false;

    // Emits star events and propagation pieces from `from` up to (excluding) `to`.
    let cover = |events: &mut Vec<Event>,
                 report: &mut MergeReport,
                 si: &mut usize,
                 from: MissionTime,
                 to: MissionTime,
                 rate: Vector3<f64>| {
        let mut cur = from;
        while *si < stars.len() && stars[*si].time < to {
            let frame = &stars[*si];
            if let Some(update) = star_event(frame, report) {
                if frame.time > cur {
                    events.push(Event::Propagate {
                        rate,
                        dt: seconds(frame.time.ns() - cur.ns()),
                        end: frame.time,
                    });
                    cur = frame.time;
                }
                events.push(update);
            }
            *si += 1;
        }
        if to > cur {
            events.push(Event::Propagate {
                rate,
                dt: seconds(to.ns() - cur.ns()),
                end: to,
            });
        }
    };

    for g in gyro {
        if g.interval_ns <= 0 {
            return Err(EstimateError::BadInterval {
                seq: g.seq,
                interval_ns: g.interval_ns,
            });
        }
        match previous_end {
            Some(end) if g.time < end => {
                return Err(EstimateError::GyroTimeNotIncreasing {
                    seq: g.seq,
                    start: g.time.ns(),
                    previous_end: end.ns(),
                });
            }
            Some(end) if g.time > end => {
                report.gyro_holes += 1;
                coasted = true;
                cover(&mut events, &mut report, &mut si, end, g.time, last_rate);
            }
            Some(_) => {}
            None => {
                while si < stars.len() && stars[si].time < g.time {
                    report.star_outside += 1;
                    si += 1;
                }
            }
        }
        while si < stars.len() && stars[si].time == g.time {
            events.extend(star_event(&stars[si], &mut report));
            si += 1;
        }
        events.push(Event::Record {
            time: g.time,
            coasted,
        });
        report.gyro_epochs += 1;
        coasted = false;
        let rate = if g.status == GyroStatus::Valid {
            g.angle_increment_rad / seconds(g.interval_ns)
        } else {
            report.gyro_invalid += 1;
            coasted = true;
            last_rate
        };
        let end = g.time.plus_ns(g.interval_ns);
        cover(&mut events, &mut report, &mut si, g.time, end, rate);
        previous_end = Some(end);
        last_rate = rate;
    }
    report.star_outside += (stars.len() - si) as u64;
    Ok((events, report))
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
