//! A filter's stream as the product node takes it: a plug-in filter is untrusted input.
//!
//! The contract (messages/README.md) asks a filter for exactly one valid estimate per gyro
//! epoch, in time order, from the first epoch at which it has an attitude, to the last. The
//! intake checks every row against it and the source's gyro epochs, which the product node
//! knows (it loads the source for the summary's truth): a row that is not finite, not a unit
//! quaternion, has a negative sigma, repeats or goes back to an epoch, or is stamped off the
//! epochs is rejected and counted by reason; every epoch after the filter's first row that
//! it did not deliver a usable row for becomes a row of its own, [`Source::Lost`] with why
//! (the filter's last good estimate, held), so the products keep one row per epoch and a
//! misbehaving filter shows in them, never as silently missing rows.

use std::collections::BTreeMap;
use std::sync::Arc;

use padstream_messages::wire;

use crate::estimators::Estimate;
use crate::nodes::message_conversions::estimate_from_wire;
use crate::offline::{Loss, ProductRow, Source};
use crate::time::MissionTime;

/// Why a filter's row was rejected.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RowRejection {
    /// The row fails [`wire::AttitudeEstimate::validate`] (its time aside).
    #[error("row for {time_ns} ns: {error}")]
    Invalid {
        /// The row's time stamp.
        time_ns: i64,
        /// What is wrong with it.
        error: wire::AttitudeEstimateError,
    },
    /// A second row for an epoch that already has one.
    #[error("row for {time_ns} ns: a second row for this epoch")]
    Duplicate {
        /// The row's time stamp.
        time_ns: i64,
    },
    /// A row for an epoch before the latest one delivered.
    #[error("row for {time_ns} ns: before the previous row's epoch {previous_ns} ns")]
    Backward {
        /// The row's time stamp.
        time_ns: i64,
        /// The latest epoch delivered.
        previous_ns: i64,
    },
    /// A row stamped at no gyro epoch of the run.
    #[error("row for {time_ns} ns: not a gyro epoch of this run")]
    NotAnEpoch {
        /// The row's time stamp.
        time_ns: i64,
    },
}

impl RowRejection {
    /// The reason's name in summaries.
    pub fn name(&self) -> &'static str {
        match self {
            RowRejection::Invalid {
                error: wire::AttitudeEstimateError::Quaternion(_),
                ..
            } => "not_unit_quaternion",
            RowRejection::Invalid {
                error: wire::AttitudeEstimateError::NegativeSigma { .. },
                ..
            } => "negative_sigma",
            RowRejection::Invalid { .. } => "not_finite",
            RowRejection::Duplicate { .. } => "duplicate",
            RowRejection::Backward { .. } => "backward",
            RowRejection::NotAnEpoch { .. } => "not_a_gyro_epoch",
        }
    }
}

/// One filter's stream, checked.
#[derive(Debug, Clone)]
pub struct FilterIntake {
    /// The run's gyro epochs, ns, increasing.
    epochs: Arc<[i64]>,
    /// Index in `epochs` of the next epoch a row is due for; `None` before the first row.
    next: Option<usize>,
    /// The latest row delivered (held over the epochs the filter fails to deliver).
    last: Option<Estimate>,
    /// Epochs (due, not yet passed) whose row was rejected, increasing.
    rejected_at: Vec<i64>,
    /// Messages received.
    pub received: u64,
    /// Rows accepted.
    pub accepted: u64,
    rejected: BTreeMap<&'static str, u64>,
    lost: BTreeMap<Loss, u64>,
}

impl FilterIntake {
    /// The intake of a filter of a run whose gyro epochs are `epochs` (ns, increasing).
    pub fn new(epochs: Arc<[i64]>) -> FilterIntake {
        FilterIntake {
            epochs,
            next: None,
            last: None,
            rejected_at: Vec::new(),
            received: 0,
            accepted: 0,
            rejected: BTreeMap::new(),
            lost: BTreeMap::new(),
        }
    }

    /// Takes the filter's next message: appends the rows it settles to `out` (the epochs the
    /// filter skipped, then its own row, [`Source::Ekf`]), or says why it was rejected.
    pub fn on_message(
        &mut self,
        m: &wire::AttitudeEstimate,
        out: &mut Vec<ProductRow>,
    ) -> Result<(), RowRejection> {
        self.received += 1;
        let checked = self.check(m);
        let e = match checked {
            Ok(e) => e,
            Err(r) => {
                *self.rejected.entry(r.name()).or_default() += 1;
                if let RowRejection::Invalid { time_ns, .. } = r
                    && self.is_due(time_ns)
                {
                    self.rejected_at.push(time_ns);
                }
                return Err(r);
            }
        };
        let at = self.epochs.partition_point(|&t| t < e.time.ns());
        if self.next.is_some() {
            self.settle_until(at, Loss::Missing, out);
        }
        self.accepted += 1;
        self.next = Some(at + 1);
        self.last = Some(e);
        self.rejected_at.retain(|&t| t > e.time.ns());
        out.push(ProductRow {
            estimate: e,
            source: Source::Ekf,
        });
        Ok(())
    }

    /// The filter's stream ended (its end marker, or the filter is gone for good): every
    /// epoch after its last row becomes a row of its own.
    pub fn on_end(&mut self, out: &mut Vec<ProductRow>) {
        self.settle_rest(Loss::Ended, out);
    }

    /// The filter died without ending its stream: [`FilterIntake::on_end`], the epochs left
    /// flagged [`Loss::Failed`].
    pub fn on_failed(&mut self, out: &mut Vec<ProductRow>) {
        self.settle_rest(Loss::Failed, out);
    }

    fn settle_rest(&mut self, why: Loss, out: &mut Vec<ProductRow>) {
        if self.next.is_some() {
            self.settle_until(self.epochs.len(), why, out);
        }
    }

    /// Rejected messages by reason.
    pub fn rejected(&self) -> &BTreeMap<&'static str, u64> {
        &self.rejected
    }

    /// Messages rejected, all reasons.
    pub fn rejected_total(&self) -> u64 {
        self.rejected.values().sum()
    }

    /// Epochs the filter did not deliver a usable row for, by reason (every reason listed).
    pub fn lost(&self) -> BTreeMap<&'static str, u64> {
        Loss::ALL
            .into_iter()
            .map(|l| (l.name(), self.lost.get(&l).copied().unwrap_or(0)))
            .collect()
    }

    /// Whether `t` is an epoch no row has been delivered for yet.
    fn is_due(&self, t: i64) -> bool {
        let from = self.next.unwrap_or(0);
        self.epochs[from.min(self.epochs.len())..]
            .binary_search(&t)
            .is_ok()
    }

    fn check(&self, m: &wire::AttitudeEstimate) -> Result<Estimate, RowRejection> {
        let time_ns = m.time_ns;
        m.validate(None)
            .map_err(|error| RowRejection::Invalid { time_ns, error })?;
        let e = estimate_from_wire(m).ok_or(RowRejection::Invalid {
            time_ns,
            error: wire::AttitudeEstimateError::NotFinite {
                field: "quaternion",
                index: 0,
            },
        })?;
        if let Some(last) = &self.last {
            let previous_ns = last.time.ns();
            if time_ns == previous_ns {
                return Err(RowRejection::Duplicate { time_ns });
            }
            if time_ns < previous_ns {
                return Err(RowRejection::Backward {
                    time_ns,
                    previous_ns,
                });
            }
        }
        if self.epochs.binary_search(&time_ns).is_err() {
            return Err(RowRejection::NotAnEpoch { time_ns });
        }
        Ok(e)
    }

    /// Rows for the due epochs before index `until`, the last good estimate held: `why`, or
    /// [`Loss::Rejected`] for an epoch whose row was rejected.
    fn settle_until(&mut self, until: usize, why: Loss, out: &mut Vec<ProductRow>) {
        let (Some(from), Some(last)) = (self.next, self.last) else {
            return;
        };
        for &t in &self.epochs[from.min(until)..until] {
            let loss = if self.rejected_at.binary_search(&t).is_ok() {
                Loss::Rejected
            } else {
                why
            };
            *self.lost.entry(loss).or_default() += 1;
            out.push(ProductRow {
                estimate: Estimate {
                    time: MissionTime(t),
                    ..last
                },
                source: Source::Lost(loss),
            });
        }
        self.next = Some(until.max(from));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn epochs() -> Arc<[i64]> {
        (0..10).map(|k| k * 100).collect::<Vec<i64>>().into()
    }

    fn row(t: i64) -> wire::AttitudeEstimate {
        wire::AttitudeEstimate {
            time_ns: t,
            quaternion: [0.0, 0.0, 0.6_f64.sqrt(), 0.4_f64.sqrt()],
            filter_id: wire::filter_id::EXTERNAL,
            ..Default::default()
        }
    }

    fn sources(rows: &[ProductRow]) -> Vec<(i64, String)> {
        rows.iter()
            .map(|r| (r.estimate.time.ns(), r.source.to_string()))
            .collect()
    }

    /// A stream that breaks every rule once still gives one row per epoch from its first row
    /// to the last epoch, each bad epoch flagged with its reason and each reject counted.
    #[test]
    fn every_misbehaviour_is_counted_and_every_epoch_has_a_row() {
        let mut intake = FilterIntake::new(epochs());
        let mut out = Vec::new();
        let mut nan = row(300);
        nan.sigma_rad[1] = f64::NAN;
        let mut long = row(300);
        long.quaternion = [0.0, 0.0, 0.0, 1.1];
        let sent = [
            (row(100), true),
            (row(200), true),
            (nan, false),
            (long, false),
            (row(200), false), // duplicate
            (row(100), false), // backward
            (row(350), false), // off the epochs
            (row(500), true),  // 300 rejected, 400 skipped
        ];
        for (m, ok) in sent {
            assert_eq!(intake.on_message(&m, &mut out).is_ok(), ok, "{}", m.time_ns);
        }
        intake.on_end(&mut out);
        let want: Vec<(i64, String)> = [
            (100, "ekf"),
            (200, "ekf"),
            (300, "degraded:rejected"),
            (400, "degraded:missing"),
            (500, "ekf"),
            (600, "degraded:ended"),
            (700, "degraded:ended"),
            (800, "degraded:ended"),
            (900, "degraded:ended"),
        ]
        .iter()
        .map(|(t, s)| (*t, s.to_string()))
        .collect();
        assert_eq!(sources(&out), want);
        // A held row is the last good estimate, at its own epoch.
        assert_eq!(out[3].estimate.attitude, out[1].estimate.attitude);
        let rejected: Vec<(&str, u64)> = intake.rejected().iter().map(|(k, v)| (*k, *v)).collect();
        assert_eq!(
            rejected,
            [
                ("backward", 1),
                ("duplicate", 1),
                ("not_a_gyro_epoch", 1),
                ("not_finite", 1),
                ("not_unit_quaternion", 1)
            ]
        );
        assert_eq!(intake.rejected_total(), 5);
        assert_eq!(intake.received, 8);
        assert_eq!(intake.accepted, 3);
        let lost = intake.lost();
        assert_eq!(
            (
                lost["rejected"],
                lost["missing"],
                lost["ended"],
                lost["failed"]
            ),
            (1, 1, 4, 0)
        );
        // A filter that dies: its epochs left are `failed`.
        let mut died = FilterIntake::new(epochs());
        let mut rows = Vec::new();
        died.on_message(&row(700), &mut rows).unwrap();
        died.on_failed(&mut rows);
        assert_eq!(
            sources(&rows)[1..],
            [
                (800, "degraded:failed".to_string()),
                (900, "degraded:failed".to_string())
            ]
        );
    }

    /// The epochs before a filter's first row are not its to deliver (it has no attitude
    /// before its first star frame), and a well-behaved stream passes through untouched.
    #[test]
    fn a_clean_stream_passes_unchanged() {
        let mut intake = FilterIntake::new(epochs());
        let mut out = Vec::new();
        for t in (300..1000).step_by(100) {
            intake.on_message(&row(t), &mut out).unwrap();
        }
        intake.on_end(&mut out);
        assert_eq!(out.len(), 7);
        assert!(out.iter().all(|r| r.source == Source::Ekf));
        assert_eq!(intake.lost().values().sum::<u64>(), 0);
        // A filter that sent nothing leaves nothing to hold.
        let mut silent = FilterIntake::new(epochs());
        silent.on_end(&mut out);
        assert_eq!(out.len(), 7);
    }
}
