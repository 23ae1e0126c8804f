//! `padstream run --offline`: the pipeline of [`crate::nodes::one_process`] in one process,
//! its product written as it is made.
//!
//! The definitive smoother is the longest part of an offline run (one simulated day: ≈ 28 s of
//! CPU on its thread, against ≈ 12 s for the filter and the splices on the caller's). Its
//! blocks are written as they come, the quicklook on a thread of its own, and the summary is
//! accumulated row by row beside both, as the product node does: so the files are done soon
//! after the last block, and no product row is held in memory.

use std::path::{Path, PathBuf};

use serde_json::json;

use crate::estimators::Estimate;
use crate::estimators::tuning::Tuning;
use crate::formats::telemetry_dir::WriteError;
use crate::launch::{Launch, NodeKind};
use crate::nodes::filter_intake::FilterIntake;
use crate::nodes::filter_node::Counters;
use crate::nodes::message_conversions::estimate_to_wire;
use crate::nodes::one_process::{
    Pending, RunError, RunOutput, launch_tuning, load_source_reported, pending_rows,
};
use crate::nodes::product_assembly::GapSummary;
use crate::nodes::product_files::ProductFiles;
use crate::nodes::quicklook::Quicklook;
use crate::nodes::run_summary::{SourceFacts, SummaryBuilder, filter_report};
use crate::offline::ProductRow;

/// Quicklook rows formatted between two writes (as the product node's batches, a few
/// thousand rows: ≈ 1 MB of CSV).
const QUICKLOOK_CHUNK: usize = 4096;

/// What a run counted: per node (`received`, `rejected`, `dropped`, `published`), and per
/// telemetry file read (records, rejections and the first reasons).
#[derive(Debug, Clone, Default)]
pub struct RunCounts {
    /// Node name → counters.
    pub nodes: serde_json::Value,
    /// What reading each telemetry file found (none for a simulated source).
    pub inputs: Vec<crate::formats::validation::InputReport>,
    /// How a launched run was supervised: attempts, restarts, optional nodes lost (null for
    /// an offline run).
    pub supervision: serde_json::Value,
}

/// Runs `launch` in one process, writing the product and the summary to `out` (default: the
/// launch file's `out`).
pub fn run_offline(launch: &Launch, out: Option<&Path>) -> Result<RunOutput, RunError> {
    let filters = launch.filters();
    if let Some((name, _)) = filters.iter().find(|(_, n)| n.kind != NodeKind::Ekf) {
        return Err(RunError::NotOffline(format!(
            "filter `{name}` is an external program: it runs only in `padstream launch`"
        )));
    }
    if filters.len() > 1 {
        return Err(RunError::NotOffline(format!(
            "{} filters side by side run only in `padstream launch`",
            filters.len()
        )));
    }
    let out = out.map_or_else(|| launch.out.clone(), Path::to_path_buf);
    let tuning = launch_tuning(launch)?;
    let (data, epoch, inputs) = load_source_reported(launch)?;
    let Pending {
        estimates,
        counters,
        mut smoother,
        mut assembler,
    } = pending_rows(
        &data,
        launch.states,
        launch.splices(),
        &launch.splice,
        tuning.values,
        &launch.product,
    )?;
    let mut summary = SummaryBuilder::new(SourceFacts::of(&data, inputs.clone()));
    drop(data);
    let quick_summary = summary.sibling();
    let epochs = summary.epochs();
    let threshold_ns = launch.splice.gaps.threshold_ns;
    let (quick, written) = std::thread::scope(|s| {
        let quick = s.spawn(|| {
            write_quicklook(
                &out,
                launch,
                &epoch,
                &estimates,
                threshold_ns,
                quick_summary,
                FilterIntake::new(epochs),
            )
        });
        let written = (|| -> Result<usize, RunError> {
            let mut files = ProductFiles::create(&out, launch, &epoch)?;
            // Every gap is known before the first row: the bounds the summary places rows by.
            let bounds = assembler.gap_bounds();
            let mut ekf = FilterEstimates::new(&estimates);
            let (mut smoothed, mut rows) = (Vec::new(), Vec::new());
            smoother.end()?;
            loop {
                smoothed.clear();
                let more = smoother.wait_rows(&mut smoothed)?;
                for (e, _) in &smoothed {
                    assembler.on_estimate(*e);
                }
                if !more {
                    assembler.finish();
                }
                rows.clear();
                assembler.drain(&mut rows);
                for row in &rows {
                    summary.on_row(row, ekf.at(&row.estimate), &bounds);
                }
                files.push(&rows)?;
                if !more {
                    return Ok(files.finish()?);
                }
            }
        })();
        (
            quick
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic)),
            written,
        )
    });
    let (quick, intake) = quick?;
    let written = written?;
    let nodes = json!({
        "ekf": {
            "received": counters.received,
            "rejected": counters.rejected,
            "dropped": counters.dropped,
            "published": estimates.len(),
            "unused_stars": counters.unused_stars,
        }
    });
    let counts = RunCounts {
        nodes,
        inputs,
        supervision: serde_json::Value::Null,
    };
    let gaps = assembler.summaries();
    let summary_path = commit_summary(
        &out, launch, &tuning, summary, &quick, &intake, &gaps, &counts,
    )?;
    Ok(RunOutput {
        product: out.join(crate::nodes::run_outputs::PRODUCT_FILE),
        summary: summary_path,
        rows: written,
        filter: Counters {
            published: estimates.len() as u64,
            ..counters
        },
    })
}

/// The filter's estimate of each product row's epoch, rows in time order (one estimate per
/// gyro epoch, like the rows): the summary compares the two inside gaps.
struct FilterEstimates<'a> {
    estimates: &'a [Estimate],
    next: usize,
}

impl<'a> FilterEstimates<'a> {
    fn new(estimates: &'a [Estimate]) -> Self {
        FilterEstimates { estimates, next: 0 }
    }

    /// The filter's estimate at `row`'s epoch, or `row` itself where the filter has none.
    fn at<'r>(&mut self, row: &'r Estimate) -> &'r Estimate
    where
        'a: 'r,
    {
        let e = self.estimates;
        while self.next + 1 < e.len() && e[self.next].time < row.time {
            self.next += 1;
        }
        e.get(self.next)
            .filter(|e| e.time == row.time)
            .unwrap_or(row)
    }
}

/// The quicklook of the filter's `estimates`, written to `out` a chunk at a time and
/// accumulated into `summary`; `intake` takes the filter's stream through the product node's
/// checks (the same accounting). Returns both for the run's summary.
fn write_quicklook(
    out: &Path,
    launch: &Launch,
    epoch: &str,
    estimates: &[Estimate],
    threshold_ns: i64,
    mut summary: SummaryBuilder,
    mut intake: FilterIntake,
) -> Result<(SummaryBuilder, FilterIntake), WriteError> {
    let mut files = ProductFiles::create_quicklook(out, launch, epoch)?;
    let mut quicklook = Quicklook::new(threshold_ns);
    let mut rows: Vec<ProductRow> = Vec::with_capacity(QUICKLOOK_CHUNK);
    for chunk in estimates.chunks(QUICKLOOK_CHUNK) {
        rows.clear();
        rows.extend(chunk.iter().map(|e| quicklook.row(e)));
        for row in &rows {
            summary.on_row(row, &row.estimate, &[]);
        }
        files.push(&rows)?;
    }
    files.finish()?;
    let mut settled = Vec::new();
    for (seq, e) in estimates.iter().enumerate() {
        let m = estimate_to_wire(e, seq as u64, 0, &nalgebra::Vector3::zeros());
        // The filter's own rows are valid; a reject would be counted in the summary.
        let _ = intake.on_message(&m, &mut settled);
        settled.clear();
    }
    intake.on_end(&mut settled);
    Ok((summary, intake))
}

/// Commits a completed run in `out` ([`crate::nodes::run_outputs::commit`]): its `*.partial`
/// product files renamed into place, then `summary.json` (`"complete": true`), accumulated
/// over the rows by [`SummaryBuilder`] exactly as the product node does while it writes: the
/// run, its inputs, the product rows by source, the nodes' counters (`nodes`, by node name),
/// every gap (`gaps`: cause, start, end, method, consistency, rows, latencies, and with truth
/// the gap-only metrics of the EKF and of the product) and, when the source has truth, the
/// metrics over the whole run and over the starless samples.
#[allow(clippy::too_many_arguments)]
fn commit_summary(
    out: &Path,
    launch: &Launch,
    tuning: &Tuning,
    summary: SummaryBuilder,
    quick: &SummaryBuilder,
    intake: &FilterIntake,
    gaps: &[GapSummary],
    counts: &RunCounts,
) -> Result<PathBuf, RunError> {
    let mut summary = summary.finish(
        launch,
        tuning,
        gaps,
        counts.nodes.clone(),
        counts.supervision.clone(),
        quick,
    );
    if let Some((name, _)) = launch.primary_filter() {
        summary["filters"] = json!({ name.as_str(): filter_report(quick, intake, "ekf", true) });
        summary["primary"] = name.as_str().into();
    }
    crate::nodes::run_outputs::commit(out, &summary).map_err(|e| match e {
        crate::nodes::run_outputs::OutputError::Io { path, source } => {
            RunError::Summary { path, source }
        }
    })
}
