//! The offline pipeline: estimate with a chosen method, detect starless intervals, splice.
//!
//! This is the same code the streaming services call; `padstream estimate` runs it in one
//! process. The splice (algorithms.md §7; the dissertation's IN_EKF rows) keeps the EKF outside
//! the starless intervals and puts a batch or smoother solution of a window around each
//! interval inside it, checking at both ends that the two agree within their combined 1-sigma.

use std::fmt;
use std::str::FromStr;

use nalgebra::Vector3;

use crate::attitude::attitude_error;
use crate::estimators::batch::{BatchSettings, ConvergenceReport, batch};
use crate::estimators::ekf::{Ekf, Observability, run_ekf};
use crate::estimators::events::{Event, MergeReport, merge};
use crate::estimators::smoother::{smooth, smooth_from};
use crate::estimators::{C6, C15, Estimate, EstimateError, FilterTuning};
use crate::telemetry::{GyroSample, StarFrame};
use crate::time::{MissionTime, NS_PER_S};

/// An estimation method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    /// 6-state EKF.
    Ekf6,
    /// 15-state EKF.
    Ekf15,
    /// 6-state batch least squares.
    Batch6,
    /// 15-state batch least squares.
    Batch15,
    /// 6-state RTS smoother.
    Rts6,
    /// 15-state RTS smoother.
    Rts15,
}

impl Method {
    /// Every method, in table order.
    pub const ALL: [Method; 6] = [
        Method::Ekf6,
        Method::Ekf15,
        Method::Batch6,
        Method::Batch15,
        Method::Rts6,
        Method::Rts15,
    ];

    /// The lower-case name used on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Method::Ekf6 => "ekf6",
            Method::Ekf15 => "ekf15",
            Method::Batch6 => "batch6",
            Method::Batch15 => "batch15",
            Method::Rts6 => "rts6",
            Method::Rts15 => "rts15",
        }
    }

    /// Whether the method can splice a gap: the batches and smoothers, which use the stars
    /// after a gap as well as before it; not the EKFs.
    pub fn splices(self) -> bool {
        !matches!(self, Method::Ekf6 | Method::Ekf15)
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                format!("unknown method `{s}` (expected ekf6, ekf15, batch6, batch15, rts6, rts15)")
            })
    }
}

/// What a method run produced.
#[derive(Debug, Clone)]
pub struct MethodRun {
    /// One estimate per gyro epoch from the first valid star frame on.
    pub estimates: Vec<Estimate>,
    /// How the inputs were merged.
    pub merge: MergeReport,
    /// The batch's convergence (batch methods only).
    pub convergence: Option<ConvergenceReport>,
    /// Calibration observability at the end (15-state EKF and smoother only).
    pub observability: Option<Observability>,
}

/// Runs `method` over the gyro samples and star frames (both in time order).
pub fn estimate(
    gyro: &[GyroSample],
    stars: &[StarFrame],
    method: Method,
    tuning: &FilterTuning,
) -> Result<MethodRun, EstimateError> {
    let (events, merge) = merge(gyro, stars)?;
    let mut run = MethodRun {
        estimates: Vec::new(),
        merge,
        convergence: None,
        observability: None,
    };
    match method {
        Method::Ekf6 => run.estimates = run_ekf::<C6>(&events, *tuning)?.estimates,
        Method::Ekf15 => {
            let r = run_ekf::<C15>(&events, *tuning)?;
            run.observability = Some(r.final_state.observability());
            run.estimates = r.estimates;
        }
        Method::Batch6 | Method::Batch15 => {
            let r = if method == Method::Batch6 {
                batch::<C6, 6>(&events, tuning, &BatchSettings::default())?
            } else {
                batch::<C15, 15>(&events, tuning, &BatchSettings::default())?
            };
            run.convergence = Some(r.report);
            run.estimates = r.estimates;
        }
        Method::Rts6 => run.estimates = smooth::<C6, 6>(&events, *tuning)?.estimates,
        Method::Rts15 => run.estimates = smooth::<C15, 15>(&events, *tuning)?.estimates,
    }
    Ok(run)
}

/// A starless interval found in the star stream: no valid frame strictly between `start`
/// and `end`, which are the last valid frame before and the first valid frame after (or the
/// ends of the data).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DetectedGap {
    /// The last valid frame before the interval (or the start of the gyro data).
    pub start: MissionTime,
    /// The first valid frame after the interval (or the end of the gyro data).
    pub end: MissionTime,
    /// Whether valid frames resumed before the end of the data.
    pub closed: bool,
}

impl DetectedGap {
    /// Whether `t` lies strictly inside the interval (the epochs the splice replaces).
    pub fn contains(&self, t: MissionTime) -> bool {
        self.start < t && t < self.end
    }
}

/// How gaps are found: the settings of [`detect_gaps`] and of the streaming gap detector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GapSettings {
    /// Longest interval without a valid frame that is not a gap, ns (default 10 s).
    pub threshold_ns: i64,
    /// Consecutive valid frames that end a gap (default 1).
    pub close_after: u32,
}

impl Default for GapSettings {
    fn default() -> Self {
        GapSettings {
            threshold_ns: 10_000_000_000,
            close_after: 1,
        }
    }
}

/// Intervals longer than `threshold_ns` without a valid star frame, over the span of the gyro
/// data `[data_start, data_end]`. Blind frames and dropouts count alike.
pub fn detect_gaps(
    stars: &[StarFrame],
    data_start: MissionTime,
    data_end: MissionTime,
    threshold_ns: i64,
) -> Vec<DetectedGap> {
    let mut gaps = Vec::new();
    let mut last = data_start;
    for frame in stars.iter().filter(|f| f.status().is_valid()) {
        if frame.time.ns() - last.ns() > threshold_ns {
            gaps.push(DetectedGap {
                start: last,
                end: frame.time,
                closed: true,
            });
        }
        last = last.max(frame.time);
    }
    if data_end.ns() - last.ns() > threshold_ns {
        gaps.push(DetectedGap {
            start: last,
            end: data_end,
            closed: false,
        });
    }
    gaps
}

/// Where a product row comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// The forward filter.
    Ekf,
    /// The quicklook's filter row inside a starless interval: more than the gap threshold since
    /// the last star update, so it drifts; the definitive product replaces it.
    Starless,
    /// The definitive product's windowed RTS smoother (outside starless intervals).
    Smoothed,
    /// A splice over a starless interval, by this method.
    Splice(Method),
    /// Inside a starless interval whose splice failed its consistency check or did not run:
    /// the EKF row, flagged.
    Degraded,
    /// An epoch the filter did not deliver a usable row for: the filter's last good estimate
    /// held (attitude, rates and sigmas of that earlier epoch), flagged with why.
    Lost(Loss),
}

/// Why a filter's row for an epoch is missing from its stream (a plug-in filter is untrusted
/// input: `nodes::filter_intake`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Loss {
    /// The filter sent a row for the epoch and it was rejected (not finite, not a unit
    /// quaternion, a negative sigma).
    Rejected,
    /// The filter skipped the epoch: its next row was for a later one.
    Missing,
    /// The filter's stream ended before the epoch.
    Ended,
    /// The filter died (or hung and was stopped) before the epoch: its heartbeat stopped
    /// without an end of its stream.
    Failed,
}

impl Loss {
    /// Every reason, in the order summaries list them.
    pub const ALL: [Loss; 4] = [Loss::Rejected, Loss::Missing, Loss::Ended, Loss::Failed];

    /// The reason's name in files (`degraded:<name>`) and summaries.
    pub fn name(self) -> &'static str {
        match self {
            Loss::Rejected => "rejected",
            Loss::Missing => "missing",
            Loss::Ended => "ended",
            Loss::Failed => "failed",
        }
    }
}

impl fmt::Display for Source {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Source::Ekf => f.write_str("ekf"),
            Source::Starless => f.write_str("starless"),
            Source::Smoothed => f.write_str("smoothed"),
            Source::Splice(m) => write!(f, "splice:{m}"),
            Source::Degraded => f.write_str("degraded"),
            Source::Lost(why) => write!(f, "degraded:{}", why.name()),
        }
    }
}

/// One row of the attitude product.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProductRow {
    /// The estimate.
    pub estimate: Estimate,
    /// Its source.
    pub source: Source,
}

/// Splice settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpliceSettings {
    /// The method inside the gaps.
    pub method: Method,
    /// Data used before each gap, s.
    pub pre_margin_s: f64,
    /// Data used after each gap, s.
    pub post_margin_s: f64,
    /// A gap is an interval without a valid star frame longer than this, s.
    pub gap_threshold_s: f64,
    /// Largest accepted |R| per axis at the ends (algorithms.md §7: 3).
    pub max_consistency: f64,
    /// After a gap the EKF needs a while to re-converge (yaw, measured at 19 arcsec, longest):
    /// the splice keeps replacing rows after the gap until every axis' EKF 1-sigma is back
    /// within this factor of its value at the gap's start (at most `post_margin_s`).
    pub settle_factor: f64,
    /// Replace only when the ends are consistent (the product's rule). `false` replaces
    /// regardless — the dissertation's IN_EKF rows, for evaluation — and still reports the
    /// check.
    pub require_consistency: bool,
}

impl Default for SpliceSettings {
    fn default() -> Self {
        SpliceSettings {
            method: Method::Rts15,
            pre_margin_s: 1500.0,
            post_margin_s: 1500.0,
            gap_threshold_s: 10.0,
            max_consistency: 3.0,
            settle_factor: 1.5,
            require_consistency: true,
        }
    }
}

/// The end-consistency check at one end of a gap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EndCheck {
    /// The epoch compared (last epoch before / first epoch after the gap).
    pub time: MissionTime,
    /// Per axis, the splice − EKF attitude difference over the combined 1-sigma.
    pub r: Vector3<f64>,
}

/// What the splice did over one gap.
#[derive(Debug, Clone, PartialEq)]
pub struct GapReport {
    /// The interval.
    pub gap: DetectedGap,
    /// The window the method ran over.
    pub window: (MissionTime, MissionTime),
    /// Epochs replaced.
    pub epochs: usize,
    /// Rows strictly between the gap's start and this epoch are replaced: the gap's end, or
    /// later while the EKF is still re-converging after it (see
    /// [`SpliceSettings::settle_factor`]).
    pub replaced_until: MissionTime,
    /// The check at the gap's start and end (`None` where there is no EKF or splice epoch).
    pub start_check: Option<EndCheck>,
    /// See `start_check`.
    pub end_check: Option<EndCheck>,
    /// Whether both checks passed (|R| ≤ max per axis) and a batch converged.
    pub consistent: bool,
    /// The batch's convergence (batch methods only).
    pub convergence: Option<ConvergenceReport>,
    /// Why the splice did not run, if it did not.
    pub failure: Option<String>,
}

impl GapReport {
    /// The report of a gap whose splice did not run (set `failure`).
    pub fn unserved(gap: DetectedGap, window: (MissionTime, MissionTime)) -> Self {
        GapReport::new(gap, window)
    }

    /// Why the splice is not used, as a sentence (`None`: it is). `max_consistency` is the
    /// end-check limit the report was judged by ([`SpliceSettings::max_consistency`]).
    pub fn rejection(&self, max_consistency: f64) -> Option<String> {
        if self.consistent {
            return None;
        }
        if let Some(f) = &self.failure {
            return Some(f.clone());
        }
        if let Some(c) = self.convergence.as_ref().filter(|c| !c.converged) {
            return Some(format!(
                "the batch did not converge in {} steps (cost {:.6e} over {} residuals)",
                c.iterations, c.final_cost, c.residuals
            ));
        }
        let over = |name: &str, check: &Option<EndCheck>| match check {
            Some(c) if c.r.amax() > max_consistency => Some(format!(
                "at the gap's {name} the splice and the EKF differ by |R| = [{:.2}, {:.2}, \
                 {:.2}] sigma, over the limit of {max_consistency}",
                c.r.x.abs(),
                c.r.y.abs(),
                c.r.z.abs()
            )),
            Some(_) => None,
            None => Some(format!(
                "there is no epoch to check the splice at the gap's {name}"
            )),
        };
        let start = over("start", &self.start_check);
        let end = if self.gap.closed {
            over("end", &self.end_check)
        } else {
            None
        };
        Some(match (start, end) {
            (Some(a), Some(b)) => format!("inconsistent: {a}; {b}"),
            (Some(a), None) | (None, Some(a)) => format!("inconsistent: {a}"),
            (None, None) => "inconsistent".to_string(),
        })
    }

    /// The report of a gap before anything ran.
    fn new(gap: DetectedGap, window: (MissionTime, MissionTime)) -> Self {
        GapReport {
            gap,
            window,
            epochs: 0,
            replaced_until: gap.end,
            start_check: None,
            end_check: None,
            consistent: false,
            convergence: None,
            failure: None,
        }
    }
}

/// The EKF product with every starless interval spliced.
#[derive(Debug, Clone)]
pub struct SplicedProduct {
    /// One row per EKF epoch, in time order.
    pub rows: Vec<ProductRow>,
    /// One report per gap.
    pub gaps: Vec<GapReport>,
}

/// The time of an epoch event (record or star); propagation pieces have none.
fn epoch_time(e: &Event) -> Option<MissionTime> {
    match e {
        Event::Record { time, .. } | Event::Star { time, .. } => Some(*time),
        Event::Propagate { .. } => None,
    }
}

/// Indices `[i0, i1)` of the events of the window `[from, to]`: from the first epoch event at
/// or after `from` to the first epoch event after `to`.
fn window(events: &[Event], from: MissionTime, to: MissionTime) -> (usize, usize) {
    let i0 = events
        .iter()
        .position(|e| epoch_time(e).is_some_and(|t| t >= from))
        .unwrap_or(events.len());
    let i1 = events[i0..]
        .iter()
        .position(|e| epoch_time(e).is_some_and(|t| t > to))
        .map_or(events.len(), |p| i0 + p);
    (i0, i1)
}

/// The filter state a window's smoother starts from: the EKF of the method's size after the
/// events before the window (`None` inside: not initialised by then). Batches need none.
#[derive(Debug, Clone)]
pub enum WindowStart {
    /// A batch method: no state.
    Batch,
    /// 6-state smoother.
    C6(Box<Option<Ekf<C6>>>),
    /// 15-state smoother.
    C15(Box<Option<Ekf<C15>>>),
}

impl WindowStart {
    /// The state after `before` by running the EKF over it from the start, as the offline
    /// splice does (a streaming node gets the same from a checkpoint).
    pub fn from_history(method: Method, before: &[Event], tuning: &FilterTuning) -> WindowStart {
        match method {
            Method::Rts6 => WindowStart::C6(Box::new(
                run_ekf::<C6>(before, *tuning).ok().map(|r| r.final_state),
            )),
            Method::Rts15 => WindowStart::C15(Box::new(
                run_ekf::<C15>(before, *tuning).ok().map(|r| r.final_state),
            )),
            _ => WindowStart::Batch,
        }
    }
}

/// Runs `method` over a window of events; smoothers start from `start` (the EKF state at the
/// window's start, when the EKF was running by then), batches from their own prior.
fn run_window(
    w: &[Event],
    start: WindowStart,
    method: Method,
    tuning: &FilterTuning,
) -> Result<MethodRun, EstimateError> {
    let mut run = MethodRun {
        estimates: Vec::new(),
        merge: MergeReport::default(),
        convergence: None,
        observability: None,
    };
    match (method, start) {
        (Method::Rts6, WindowStart::C6(init)) => {
            run.estimates = smooth_from::<C6, 6>(*init, w, *tuning)?.estimates;
        }
        (Method::Rts15, WindowStart::C15(init)) => {
            run.estimates = smooth_from::<C15, 15>(*init, w, *tuning)?.estimates;
        }
        (Method::Rts6, _) => run.estimates = smooth_from::<C6, 6>(None, w, *tuning)?.estimates,
        (Method::Rts15, _) => run.estimates = smooth_from::<C15, 15>(None, w, *tuning)?.estimates,
        (Method::Batch6, _) | (Method::Batch15, _) => {
            let r = if method == Method::Batch6 {
                batch::<C6, 6>(w, tuning, &BatchSettings::default())?
            } else {
                batch::<C15, 15>(w, tuning, &BatchSettings::default())?
            };
            run.convergence = Some(r.report);
            run.estimates = r.estimates;
        }
        (Method::Ekf6, _) => run.estimates = run_ekf::<C6>(w, *tuning)?.estimates,
        (Method::Ekf15, _) => run.estimates = run_ekf::<C15>(w, *tuning)?.estimates,
    }
    Ok(run)
}

/// The first EKF epoch at or after the gap's end at which the EKF has re-converged (see
/// [`SpliceSettings::settle_factor`]); the gap's end for an open gap or without EKF rows.
fn settled(ekf: &[Estimate], gap: &DetectedGap, settings: &SpliceSettings) -> MissionTime {
    let Ok(i) = ekf.binary_search_by_key(&gap.start, |e| e.time) else {
        return gap.end;
    };
    if !gap.closed {
        return gap.end;
    }
    let limit = ekf[i].attitude_sigma * settings.settle_factor;
    let latest = MissionTime(gap.end.ns() + (settings.post_margin_s * 1e9) as i64);
    ekf[i..]
        .iter()
        .skip_while(|e| e.time < gap.end)
        .take_while(|e| e.time <= latest)
        .find(|e| (0..3).all(|k| e.attitude_sigma[k] <= limit[k]))
        .map_or(gap.end, |e| e.time)
}

fn end_check(ekf: &[Estimate], splice: &[Estimate], t: MissionTime) -> Option<EndCheck> {
    let e = ekf.binary_search_by_key(&t, |x| x.time).ok()?;
    let s = splice.binary_search_by_key(&t, |x| x.time).ok()?;
    let (e, s) = (&ekf[e], &splice[s]);
    let d = attitude_error(&e.attitude, &s.attitude);
    let sigma = (e.attitude_sigma.component_mul(&e.attitude_sigma)
        + s.attitude_sigma.component_mul(&s.attitude_sigma))
    .map(f64::sqrt);
    Some(EndCheck {
        time: t,
        r: d.component_div(&sigma),
    })
}

/// One gap's splice: its report and the rows that replace the EKF's strictly inside
/// `(gap.start, report.replaced_until)`, one per EKF row there, in time order (source
/// `Splice`, or `Degraded` where the splice failed or has no epoch).
#[derive(Debug, Clone)]
pub struct GapSplice {
    /// What was done.
    pub report: GapReport,
    /// The replacement rows.
    pub rows: Vec<ProductRow>,
}

/// The mission-time window `[gap.start − pre, gap.end + post]` a gap's splice runs over.
pub fn splice_window(gap: &DetectedGap, settings: &SpliceSettings) -> (MissionTime, MissionTime) {
    (
        MissionTime(gap.start.ns() - (settings.pre_margin_s * 1e9) as i64),
        MissionTime(gap.end.ns() + (settings.post_margin_s * 1e9) as i64),
    )
}

/// Splices one gap. `ekf` holds the EKF estimates around the gap (at least its window),
/// `events` the merged events (at least its window), `data` the span of the gyro data known,
/// `start` gives the smoother's state after the events before index `i0`. The same function
/// serves the offline splice (whole history) and the streaming batch node (bounded buffers).
pub fn splice_gap(
    ekf: &[Estimate],
    events: &[Event],
    data: (MissionTime, MissionTime),
    start: impl FnOnce(usize) -> WindowStart,
    gap: DetectedGap,
    tuning: &FilterTuning,
    settings: &SpliceSettings,
) -> GapSplice {
    let (from, to) = splice_window(&gap, settings);
    let mut report = GapReport::new(gap, (from.max(data.0), to.min(data.1)));
    let resume = settled(ekf, &gap, settings);
    report.replaced_until = resume;
    let inside = |t: MissionTime| gap.start < t && t < resume;
    let mut rows: Vec<ProductRow> = ekf
        .iter()
        .filter(|e| inside(e.time))
        .map(|e| ProductRow {
            estimate: *e,
            source: Source::Degraded,
        })
        .collect();
    report.epochs = rows.len();
    let (i0, i1) = window(events, from, to);
    match run_window(&events[i0..i1], start(i0), settings.method, tuning) {
        Err(e) => report.failure = Some(e.to_string()),
        Ok(run) => {
            report.convergence = run.convergence.clone();
            report.start_check = end_check(ekf, &run.estimates, gap.start);
            report.end_check = if gap.closed {
                end_check(ekf, &run.estimates, resume)
            } else {
                None
            };
            let within =
                |c: &Option<EndCheck>| c.is_some_and(|c| c.r.amax() <= settings.max_consistency);
            let converged = run.convergence.as_ref().is_none_or(|c| c.converged);
            report.consistent = within(&report.start_check)
                && (!gap.closed || within(&report.end_check))
                && converged;
            if report.consistent || !settings.require_consistency {
                let mut j = 0;
                for row in rows.iter_mut() {
                    while j < run.estimates.len() && run.estimates[j].time < row.estimate.time {
                        j += 1;
                    }
                    if let Some(e) = run.estimates.get(j).filter(|e| e.time == row.estimate.time) {
                        *row = ProductRow {
                            estimate: *e,
                            source: Source::Splice(settings.method),
                        };
                    }
                }
            }
        }
    }
    GapSplice { report, rows }
}

/// Replaces the rows of `rows` (in time order) strictly inside a gap splice's span with its
/// rows.
pub fn apply_splice(rows: &mut [ProductRow], splice: &GapSplice) {
    let (start, until) = (splice.report.gap.start, splice.report.replaced_until);
    let first = rows.partition_point(|r| r.estimate.time <= start);
    for (row, new) in rows[first..]
        .iter_mut()
        .take_while(|r| r.estimate.time < until)
        .zip(&splice.rows)
    {
        *row = *new;
    }
}

/// Splices `settings.method` into the EKF estimates `ekf` over every starless interval of the
/// data. Rows keep the EKF's epochs; rows strictly inside a gap come from the splice
/// (or are marked degraded if the splice failed its check).
pub fn splice(
    ekf: &[Estimate],
    gyro: &[GyroSample],
    stars: &[StarFrame],
    tuning: &FilterTuning,
    settings: &SpliceSettings,
) -> SplicedProduct {
    let (Some(first), Some(last)) = (gyro.first(), gyro.last()) else {
        return SplicedProduct {
            rows: Vec::new(),
            gaps: Vec::new(),
        };
    };
    let threshold = (settings.gap_threshold_s * NS_PER_S as f64) as i64;
    let gaps = detect_gaps(stars, first.time, last.time, threshold);
    let mut rows: Vec<ProductRow> = ekf
        .iter()
        .map(|e| ProductRow {
            estimate: *e,
            source: Source::Ekf,
        })
        .collect();
    let events = match merge(gyro, stars) {
        Ok((events, _)) => events,
        Err(e) => {
            let failure = Some(e.to_string());
            rows.iter_mut().for_each(|r| r.source = Source::Degraded);
            return SplicedProduct {
                rows,
                gaps: gaps
                    .into_iter()
                    .map(|gap| GapReport {
                        failure: failure.clone(),
                        ..GapReport::new(gap, (gap.start, gap.end))
                    })
                    .collect(),
            };
        }
    };
    let mut reports = Vec::new();
    for gap in gaps {
        let g = splice_gap(
            ekf,
            &events,
            (first.time, last.time),
            |i0| WindowStart::from_history(settings.method, &events[..i0], tuning),
            gap,
            tuning,
            settings,
        );
        apply_splice(&mut rows, &g);
        reports.push(g.report);
    }
    SplicedProduct {
        rows,
        gaps: reports,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::Quat;
    use crate::telemetry::{StarMeasurement, StarReading};
    use padstream_messages::StarStatus;

    /// A splice not used says why in a sentence: the method's failure, the batch's
    /// non-convergence, or which end check is over the limit and by how much.
    #[test]
    fn a_rejected_splice_says_why() {
        let gap = DetectedGap {
            start: MissionTime(100 * NS_PER_S),
            end: MissionTime(900 * NS_PER_S),
            closed: true,
        };
        let check = |r: f64| {
            Some(EndCheck {
                time: gap.start,
                r: Vector3::new(0.5, -r, 1.0),
            })
        };
        let mut r = GapReport::unserved(gap, (gap.start, gap.end));
        r.start_check = check(0.2);
        r.end_check = check(4.25);
        assert_eq!(
            r.rejection(3.0).as_deref(),
            Some(
                "inconsistent: at the gap's end the splice and the EKF differ by |R| = [0.50, \
                 4.25, 1.00] sigma, over the limit of 3"
            )
        );
        r.consistent = true;
        assert_eq!(r.rejection(3.0), None);
        r.consistent = false;
        r.failure = Some("longer than the buffer".into());
        assert_eq!(r.rejection(3.0).as_deref(), Some("longer than the buffer"));
        r.failure = None;
        r.convergence = Some(crate::estimators::batch::ConvergenceReport {
            iterations: 40,
            rejected_steps: 0,
            final_cost: 1.5e7,
            residuals: 2400,
            converged: false,
            last_step_ratio: 0.3,
        });
        let why = r.rejection(3.0).unwrap();
        assert!(
            why.starts_with("the batch did not converge in 40 steps"),
            "{why}"
        );
    }

    fn frame(t_s: i64, valid: bool) -> StarFrame {
        StarFrame {
            time: MissionTime(t_s * NS_PER_S),
            seq: t_s as u64,
            reading: if valid {
                StarReading::Valid(StarMeasurement {
                    attitude: Quat::identity(),
                    sigma_rad: Vector3::repeat(1e-5),
                    stars: 0,
                })
            } else {
                StarReading::Blind(StarStatus::Moon)
            },
        }
    }

    #[test]
    fn gaps_are_found_from_blind_frames_and_dropouts() {
        // Valid 0..=20, blind 21..=40, valid 41..=60, nothing from 61 (dropout to the end 100).
        let stars: Vec<StarFrame> = (0..=60)
            .map(|t| frame(t, !(21..=40).contains(&t)))
            .collect();
        let gaps = detect_gaps(
            &stars,
            MissionTime(0),
            MissionTime(100 * NS_PER_S),
            10 * NS_PER_S,
        );
        assert_eq!(
            gaps,
            vec![
                DetectedGap {
                    start: MissionTime(20 * NS_PER_S),
                    end: MissionTime(41 * NS_PER_S),
                    closed: true
                },
                DetectedGap {
                    start: MissionTime(60 * NS_PER_S),
                    end: MissionTime(100 * NS_PER_S),
                    closed: false
                },
            ]
        );
        // A hole shorter than the threshold is no gap.
        let short: Vec<StarFrame> = (0..=60)
            .map(|t| frame(t, !(21..=25).contains(&t)))
            .collect();
        assert!(
            detect_gaps(
                &short,
                MissionTime(0),
                MissionTime(60 * NS_PER_S),
                10 * NS_PER_S
            )
            .is_empty()
        );
    }

    #[test]
    fn method_names_round_trip() {
        for m in Method::ALL {
            assert_eq!(m.name().parse::<Method>(), Ok(m));
        }
        assert!("kalman".parse::<Method>().is_err());
    }
}
