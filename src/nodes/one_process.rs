//! The offline pipeline of a launch file: the bus pipeline's node logic in one process.
//!
//! The replays' messages go through the same wire conversion and validation as on the bus, the
//! filter node's merge waits for the same star watermark, and the product is written by the same
//! writer, so `padstream run --offline` is the reference the streamed run must equal byte for
//! byte. [`crate::nodes::offline_run`] writes what this computes.

use std::path::{Path, PathBuf};

use padstream_messages::wire;

use crate::estimators::tuning::{Tuning, TuningError, TuningKeys};
use crate::estimators::{C6, C15, Estimate, EstimateError, FilterTuning};
use crate::formats::bounded_read::{SMALL_FILE_LIMIT, read_small_text};
use crate::formats::recording::Recording;
use crate::formats::sensor_input::gyro_epoch;
use crate::formats::telemetry_dir::{ReadError, WriteError, read_telemetry_files};
use crate::formats::validation::{FilesOwned, InputOptions, InputReport};
use crate::launch::{Launch, ProductConfig, Source};
use crate::nodes::definitive::{DefinitiveSmoother, SmootherThread};
use crate::nodes::filter_node::{Counters, FilterNode};
use crate::nodes::gap_detector::GapDetector;
use crate::nodes::message_conversions::splice_to_chunks;
use crate::nodes::message_conversions::{
    gyro_from_wire, gyro_to_wire, star_from_wire, star_to_wire,
};
use crate::nodes::product_assembly::{GapSummary, ProductAssembler, SegmentBuilder};
use crate::nodes::quicklook::Quicklook;
use crate::nodes::splice_engine::{Served, SpliceEngine};
use crate::offline::GapSettings;
use crate::offline::{DetectedGap, SpliceSettings};
use crate::offline::{ProductRow, Source as RowSource};
use crate::scenario::{Scenario, ScenarioError};
use crate::sim::{SimData, SimFacts, Simulation};
use crate::time::calendar::epoch_label;
use padstream_messages::wire::gap_kind;

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The scenario is unusable.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The telemetry could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The filter tuning is unusable.
    #[error(transparent)]
    Tuning(#[from] TuningError),
    /// The recording could not be read.
    #[error(transparent)]
    Recording(#[from] crate::formats::recording::RecordingError),
    /// The output could not be written.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// The filter failed.
    #[error("filter: {0}")]
    Estimate(#[from] EstimateError),
    /// The launch file's filters cannot run in one process: a plug-in is another program,
    /// and only one filter runs offline.
    #[error("{0}")]
    NotOffline(String),
    /// The definitive smoother's thread could not be started.
    #[error("starting the definitive smoother's thread: {0}")]
    Thread(std::io::Error),
    /// The summary could not be written.
    #[error("{path}: {source}")]
    Summary {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// The product file.
    pub product: PathBuf,
    /// The summary file.
    pub summary: PathBuf,
    /// Product rows written.
    pub rows: usize,
    /// The filter node's counters.
    pub filter: Counters,
}

/// The scenario of a launch file's source with the launch file's `duration` applied, or `None`
/// for a telemetry directory.
pub fn launch_scenario(launch: &Launch) -> Result<Option<Scenario>, RunError> {
    match &launch.source {
        Source::Scenario(path) => Ok(Some(scenario_file(launch, path)?)),
        Source::Files(_) | Source::Recording(_) => Ok(None),
    }
}

fn scenario_file(launch: &Launch, path: &Path) -> Result<Scenario, RunError> {
    let mut s = Scenario::from_file(path)?;
    if let Some(d) = launch.duration {
        s.duration = d;
    }
    Ok(s)
}

/// The telemetry of a launch file's source, with truth when simulated. Bad records of telemetry
/// files are handled by the launch file's policy and reported by [`load_source_reported`].
pub fn load_source(launch: &Launch) -> Result<(SimData, String), RunError> {
    load_source_reported(launch).map(|(d, e, _)| (d, e))
}

/// What a node that sends or checks only the star frames and the truth needs of a launch
/// file's source ([`SimFacts`]), with what reading each telemetry file found: a scenario is
/// simulated without its gyro measurements, files and recordings are read as
/// [`load_source_reported`] reads them.
pub fn load_source_facts(launch: &Launch) -> Result<(SimFacts, Vec<InputReport>), RunError> {
    if let Source::Scenario(path) = &launch.source {
        let s = scenario_file(launch, path)?;
        return Ok((Simulation::new(s.sim_config()?).collect_facts(), Vec::new()));
    }
    let (data, _, inputs) = load_source_reported(launch)?;
    Ok((SimFacts::of(&data), inputs))
}

/// [`load_source`] with what reading each telemetry file found (none for a scenario).
pub fn load_source_reported(
    launch: &Launch,
) -> Result<(SimData, String, Vec<InputReport>), RunError> {
    let dir = match &launch.source {
        Source::Scenario(path) => {
            let s = scenario_file(launch, path)?;
            let epoch = s.epoch.clone();
            return Ok((
                Simulation::new(s.sim_config()?).collect_all(),
                epoch,
                Vec::new(),
            ));
        }
        Source::Files(paths) => paths,
        Source::Recording(path) => {
            let r = Recording::read(path)?;
            let (gyro_wire, star_wire) = (r.gyro(), r.stars());
            let data = SimData {
                gyro: gyro_wire.iter().filter_map(gyro_from_wire).collect(),
                stars: star_wire.iter().filter_map(star_from_wire).collect(),
                ..SimData::default()
            };
            // The replays send recorded messages verbatim and the filter rejects and counts
            // the invalid ones; here they are left out of the summary's data, and said so.
            let left_out = gyro_wire.len() - data.gyro.len() + star_wire.len() - data.stars.len();
            if left_out > 0 {
                tracing::warn!(
                    recording = %path.display(),
                    left_out,
                    "recorded messages that are not valid samples or frames"
                );
            }
            return Ok((data, r.header.epoch, Vec::new()));
        }
    };
    let d = read_telemetry_files(dir, &launch.input)?;
    Ok((
        SimData {
            gyro: d.gyro,
            stars: d.stars,
            truth: d.truth.unwrap_or_default(),
            starless: d.starless.unwrap_or_default(),
            quest: d.quest,
            gyro_switches: d.gyro_switches,
            ..SimData::default()
        },
        d.epoch.unwrap_or_default(),
        d.inputs,
    ))
}

/// Reads and checks a tuning file (at most 1 MiB): `[noise]` and the other keys of
/// [`FilterTuning`], each optional, as `padstream noise --emit-filter-config` prints them.
pub fn read_tuning_file(path: &Path) -> Result<TuningKeys, TuningError> {
    let file = path.display().to_string();
    let text = read_small_text(path, SMALL_FILE_LIMIT).map_err(|source| TuningError::Io {
        file: file.clone(),
        source,
    })?;
    TuningKeys::from_text(&text, &file)
}

/// The tuning every filter and batch of a launch file's run uses: the base (a simulated
/// scenario's own gyro noise; Table 6.1 for telemetry files and recordings, whose recorder
/// wrote the recorded run's tuning into the launch text), the `[filter] tuning` file over it,
/// the keys of `[filter]` over that. Each node resolves it from the same files, and the
/// launcher checks it before any node starts.
pub fn launch_tuning(launch: &Launch) -> Result<Tuning, RunError> {
    let base = match &launch.source {
        Source::Scenario(path) => Tuning::of_scenario(
            &Scenario::from_file(path)?.gyro.noise,
            &path.display().to_string(),
        ),
        Source::Files(_) | Source::Recording(_) => Tuning::table_6_1(),
    };
    let file = match &launch.tuning.file {
        Some(p) => Some((p.as_path(), read_tuning_file(p)?)),
        None => None,
    };
    Ok(base.layered(file.as_ref().map(|(p, k)| (*p, k)), &launch.tuning.keys))
}

/// Checks every input of a launch file's source as its nodes will read it, before any of them
/// starts, so that a bad input is one clear message at once rather than one per node after
/// they have started: a scenario is parsed and configured (not simulated); telemetry files
/// are read whole under the launch's policy (quietly: a rejected record is the nodes' to log,
/// but under `fail` it is the error here); a recording is read and its checksums and digest
/// checked. Returns what was checked, for the log.
pub fn check_source(launch: &Launch) -> Result<String, RunError> {
    launch_tuning(launch)?;
    match &launch.source {
        Source::Scenario(path) => {
            scenario_file(launch, path)?.sim_config()?;
            Ok(format!("scenario {}", path.display()))
        }
        Source::Recording(path) => {
            let r = Recording::read(path)?;
            Ok(format!(
                "recording {} ({} messages)",
                path.display(),
                r.messages.len()
            ))
        }
        Source::Files(paths) => {
            let quiet = InputOptions {
                owned: FilesOwned::Nothing,
                ..launch.input
            };
            let d = read_telemetry_files(paths, &quiet)?;
            if launch.input.on_bad_record == crate::formats::validation::OnBadRecord::Fail
                && let Some((report, bad)) = d
                    .inputs
                    .iter()
                    .find_map(|r| r.first.first().map(|b| (r, b)))
            {
                return Err(RunError::Read(ReadError::Format {
                    file: report.file.clone(),
                    line: bad.line,
                    column: bad.column.clone(),
                    reason: bad.reason.clone(),
                }));
            }
            Ok(d.inputs
                .iter()
                .map(|r| r.to_string())
                .collect::<Vec<_>>()
                .join("; "))
        }
    }
}

/// The epoch label of a launch file's source (TAI), without simulating it: the scenario's
/// `epoch`, or the gyro file's.
pub fn source_epoch(launch: &Launch) -> Result<String, RunError> {
    match &launch.source {
        Source::Scenario(path) => Ok(Scenario::from_file(path)?.epoch),
        Source::Files(paths) => {
            let quiet = InputOptions {
                owned: FilesOwned::Nothing,
                ..launch.input
            };
            Ok(epoch_label(gyro_epoch(&paths.gyro, &quiet)?))
        }
        Source::Recording(path) => Ok(Recording::read_header(path)?.epoch),
    }
}

/// What the filter node computes: its estimates, its smoother's (the definitive product's
/// rows) and its counters.
#[derive(Debug, Clone)]
pub struct Filtered {
    /// The filter's estimates, one per gyro epoch.
    pub estimates: Vec<Estimate>,
    /// The windowed smoother's, one per gyro epoch.
    pub smoothed: Vec<Estimate>,
    /// The filter node's counters.
    pub counters: Counters,
}

/// Gyro samples the offline filter takes between two polls: the batches its smoother's thread
/// works on while the filter goes on.
const OFFLINE_BATCH: usize = 4096;

/// The filter over the whole of both streams, its definitive smoother still at work on its
/// own thread (the streamed filter node runs it the same way), so that the caller can go on
/// meanwhile; [`finish_filtered`] collects its rows.
fn filter_smoothing<const C: usize>(
    gyro: &[wire::GyroSample],
    stars: &[wire::StarFrame],
    tuning: FilterTuning,
    product: &ProductConfig,
) -> Result<(Vec<Estimate>, Counters, SmootherThread), RunError> {
    let mut node = FilterNode::<C>::new(tuning);
    // The smoother starts its intervals from the filter's states after its star updates.
    node.keep_updates();
    for m in stars {
        node.on_star(m);
    }
    node.on_star_end();
    let states = if C == C6 { 6 } else { 15 };
    let mut smoother = SmootherThread::spawn(DefinitiveSmoother::new(
        states,
        tuning,
        product.lag,
        product.step,
    ))
    .map_err(RunError::Thread)?;
    let mut estimates = Vec::with_capacity(gyro.len());
    for batch in gyro.chunks(OFFLINE_BATCH) {
        for m in batch {
            node.on_gyro(m);
        }
        let mut measured = Vec::with_capacity(batch.len());
        let mut events = Vec::new();
        node.poll_measured(&mut measured, &mut events)?;
        estimates.extend(measured.iter().map(|(e, _)| *e));
        smoother.push(measured, events, Some(Box::new(node.take_updates())))?;
    }
    node.report_unused_stars();
    Ok((estimates, node.counters, smoother))
}

fn finish_filtered(
    estimates: Vec<Estimate>,
    counters: Counters,
    smoother: SmootherThread,
) -> Result<Filtered, RunError> {
    let mut smoothed = Vec::with_capacity(estimates.len());
    smoother.finish(&mut smoothed)?;
    Ok(Filtered {
        estimates,
        smoothed: smoothed.into_iter().map(|(e, _)| e).collect(),
        counters,
    })
}

/// What the streamed pipeline computes, run in one process in stream order.
#[derive(Debug, Clone)]
pub struct Streamed {
    /// The filter node's output.
    pub filtered: Filtered,
    /// The gap detector's events.
    pub gap_events: Vec<wire::GapEvent>,
    /// The splices, in the order the batch node served them.
    pub served: Vec<Served>,
}

/// The run's node logic fed the replays' messages in the order a paced replay sends them
/// (each star frame before the gyro sample that is available after it): the filter, the gap
/// detector, and the batch node's engine answering each closed or abandoned gap. The streamed
/// pipeline computes the same, bit for bit.
#[allow(clippy::too_many_arguments)]
pub fn stream_offline<const P: usize>(
    gyro: &[wire::GyroSample],
    stars: &[wire::StarFrame],
    tuning: FilterTuning,
    gaps: GapSettings,
    splice: SpliceSettings,
    retention_s: f64,
    product: &ProductConfig,
) -> Result<Streamed, RunError> {
    let (estimates, counters, smoother, gap_events, served) =
        stream_pending::<P>(gyro, stars, tuning, gaps, splice, retention_s, product)?;
    Ok(Streamed {
        filtered: finish_filtered(estimates, counters, smoother)?,
        gap_events,
        served,
    })
}

/// What [`stream_offline`] computes, its definitive smoother still at work.
type StreamPending = (
    Vec<Estimate>,
    Counters,
    SmootherThread,
    Vec<wire::GapEvent>,
    Vec<Served>,
);

#[allow(clippy::too_many_arguments)]
fn stream_pending<const P: usize>(
    gyro: &[wire::GyroSample],
    stars: &[wire::StarFrame],
    tuning: FilterTuning,
    gaps: GapSettings,
    splice: SpliceSettings,
    retention_s: f64,
    product: &ProductConfig,
) -> Result<StreamPending, RunError> {
    let (estimates, counters, smoother) = filter_smoothing::<P>(gyro, stars, tuning, product)?;
    let mut detector = GapDetector::new(gaps);
    let mut engine = SpliceEngine::<P>::new(tuning, splice, retention_s);
    let mut gap_events = Vec::new();
    let mut served = Vec::new();
    let mut fresh = Vec::new();
    let mut si = 0;
    let request = |engine: &mut SpliceEngine<P>, events: &[wire::GapEvent]| {
        for e in events {
            if e.kind == gap_kind::CLOSED || e.kind == gap_kind::ABANDONED {
                engine.request(e.gap_id, e.gap_id, gap_of(e));
            }
        }
    };
    for g in gyro {
        while si < stars.len() && stars[si].time_ns <= g.time_ns.saturating_add(g.interval_ns) {
            let _ = detector.on_star_message(&stars[si], &mut fresh);
            engine.on_star(&stars[si]);
            si += 1;
        }
        let _ = detector.on_gyro_message(g, &mut fresh);
        engine.on_gyro(g);
        request(&mut engine, &fresh);
        gap_events.append(&mut fresh);
        engine.poll(&mut served)?;
    }
    for m in &stars[si..] {
        let _ = detector.on_star_message(m, &mut fresh);
        engine.on_star(m);
    }
    detector.on_end(detector.last_gyro_ns().unwrap_or(0), &mut fresh);
    engine.on_end();
    request(&mut engine, &fresh);
    gap_events.append(&mut fresh);
    engine.poll(&mut served)?;
    Ok((estimates, counters, smoother, gap_events, served))
}

/// The gap a closed or abandoned [`wire::GapEvent`] describes.
pub fn gap_of(e: &wire::GapEvent) -> DetectedGap {
    DetectedGap {
        start: crate::time::MissionTime(e.start_ns),
        end: crate::time::MissionTime(e.end_ns),
        closed: e.kind == gap_kind::CLOSED,
    }
}

/// A run's computation in one process with its definitive smoother still at work on its
/// own thread: the offline run ([`crate::nodes::offline_run`]) writes the product a block at
/// a time as the smoother releases it, and [`product_rows`] collects it whole.
#[derive(Debug)]
pub struct Pending {
    /// The filter's estimates, one per gyro epoch.
    pub estimates: Vec<Estimate>,
    /// The filter node's counters.
    pub counters: Counters,
    /// The definitive smoother, every batch of the filter's output handed over.
    pub smoother: SmootherThread,
    /// The definitive product's assembler, every gap event and splice of the run given (none
    /// when the run does not splice), releasing rows as they come: the smoother's rows go in
    /// with [`ProductAssembler::on_estimate`] in the order they come out.
    pub assembler: ProductAssembler,
}

/// What the pipeline (filter of `states` states, and with `splices` the gap detector and
/// batch node) makes of `data`, computed in one process by the nodes' logic in stream order,
/// the definitive smoother still at work; the streamed pipeline writes the same, byte for byte.
pub fn pending_rows(
    data: &SimData,
    states: u8,
    splices: bool,
    c: &crate::launch::SpliceConfig,
    tuning: FilterTuning,
    product: &ProductConfig,
) -> Result<Pending, RunError> {
    let gyro: Vec<wire::GyroSample> = data.gyro.iter().map(gyro_to_wire).collect();
    let stars: Vec<wire::StarFrame> = data.stars.iter().map(star_to_wire).collect();
    if states == 6 {
        pending_of::<C6>(&gyro, &stars, splices, c, tuning, product)
    } else {
        pending_of::<C15>(&gyro, &stars, splices, c, tuning, product)
    }
}

fn pending_of<const P: usize>(
    gyro: &[wire::GyroSample],
    stars: &[wire::StarFrame],
    splices: bool,
    c: &crate::launch::SpliceConfig,
    tuning: FilterTuning,
    product: &ProductConfig,
) -> Result<Pending, RunError> {
    let mut assembler =
        ProductAssembler::new(c.splice.post_margin_s + c.timeout_s, RowSource::Smoothed);
    if !splices {
        let (estimates, counters, smoother) = filter_smoothing::<P>(gyro, stars, tuning, product)?;
        assembler.on_release_all();
        return Ok(Pending {
            estimates,
            counters,
            smoother,
            assembler,
        });
    }
    let (g, sp, r) = (c.gaps, c.splice, c.retention_s);
    let (estimates, counters, smoother, gap_events, served) =
        stream_pending::<P>(gyro, stars, tuning, g, sp, r, product)?;
    for e in &gap_events {
        assembler.on_gap_event(e);
    }
    for sv in &served {
        let mut segment = SegmentBuilder::default();
        for chunk in splice_to_chunks(sv.request_id, sv.gap_id, &sv.splice, c.splice.method) {
            if let Ok(Some(o)) = segment.push(&chunk) {
                assembler.on_outcome(o);
            }
        }
    }
    // Every gap and splice is known: rows may leave as soon as they are smoothed (a gap
    // without a splice holds the rows after its start until the end, where it times out).
    assembler.on_release_all();
    Ok(Pending {
        estimates,
        counters,
        smoother,
        assembler,
    })
}

/// What a run's nodes produce: the filter's estimates and counters, the product rows and the
/// gaps.
#[derive(Debug, Clone)]
pub struct RunProducts {
    /// The filter's estimates.
    pub estimates: Vec<Estimate>,
    /// The filter node's counters.
    pub counters: Counters,
    /// The quicklook: the filter's rows, starless ones flagged.
    pub quicklook: Vec<ProductRow>,
    /// The definitive product: the smoother's rows, gaps spliced.
    pub rows: Vec<ProductRow>,
    /// The gaps (empty for a run that does not splice).
    pub gaps: Vec<GapSummary>,
}

/// The product rows and gap summaries of a splicing pipeline ([`pending_rows`]), the
/// definitive smoother's rows collected whole.
pub fn product_rows(
    data: &SimData,
    states: u8,
    c: &crate::launch::SpliceConfig,
    tuning: FilterTuning,
    product: &ProductConfig,
) -> Result<RunProducts, RunError> {
    let Pending {
        estimates,
        counters,
        smoother,
        mut assembler,
    } = pending_rows(data, states, true, c, tuning, product)?;
    let mut smoothed = Vec::with_capacity(estimates.len());
    smoother.finish(&mut smoothed)?;
    for (e, _) in &smoothed {
        assembler.on_estimate(*e);
    }
    assembler.finish();
    let mut rows = Vec::with_capacity(smoothed.len());
    assembler.drain(&mut rows);
    Ok(RunProducts {
        quicklook: quicklook_rows(&estimates, c),
        estimates,
        counters,
        rows,
        gaps: assembler.summaries(),
    })
}

/// The quicklook rows of the filter's estimates.
pub fn quicklook_rows(estimates: &[Estimate], c: &crate::launch::SpliceConfig) -> Vec<ProductRow> {
    let mut q = Quicklook::new(c.gaps.threshold_ns);
    estimates.iter().map(|e| q.row(e)).collect()
}
