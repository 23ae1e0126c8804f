//! One filter's stream as the product node makes it into a quicklook: every message checked
//! ([`crate::nodes::filter_intake`]), the rows labelled as the quicklook labels them
//! ([`crate::nodes::quicklook`]), accumulated for the summary's `filters.<name>`
//! ([`crate::nodes::run_summary`]) and written to the filter's quicklook files as they come.
//! The product node runs one per filter of the run; the bus part (receiving) stays in the
//! service.

use padstream_messages::wire;

use crate::formats::telemetry_dir::WriteError;
use crate::nodes::filter_intake::FilterIntake;
use crate::nodes::product_files::ProductFiles;
use crate::nodes::quicklook::Quicklook;
use crate::nodes::run_summary::{SummaryBuilder, filter_report};
use crate::offline::{ProductRow, Source};

/// At most this many rejections of one filter are logged one by one; all are counted.
const LOGGED_REJECTIONS: u64 = 20;

/// How one batch of a filter's stream ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StreamState {
    /// More may come.
    Open,
    /// Its end marker came (read before the batch: what was sent before it is in the batch).
    Ended,
    /// It is gone without an end marker (its heartbeat stopped: an optional filter the
    /// launcher let go); its epochs left are flagged `degraded:failed`.
    Gone,
}

/// One filter's quicklook: its checked, labelled rows, their summary, its files.
#[derive(Debug)]
pub struct FilterStream {
    /// The filter's node name.
    pub name: String,
    /// `ekf` (padstream's) or `external`.
    pub kind: &'static str,
    /// The checks of its rows, with their counts.
    pub intake: FilterIntake,
    quicklook: Quicklook,
    /// Its rows' summary (the summary's `quicklook` for the primary filter).
    pub summary: SummaryBuilder,
    files: ProductFiles,
    /// Its stream has ended (or it is gone).
    pub done: bool,
    /// Rows settled by the latest batch: its own, and flagged ones for the epochs it failed.
    pub rows: Vec<ProductRow>,
}

impl FilterStream {
    /// The stream of filter `name` (`kind`), checked by `intake`, labelled with the gap
    /// threshold `threshold_ns`, summarised by `summary`, written to `files`.
    pub fn new(
        name: &str,
        kind: &'static str,
        intake: FilterIntake,
        threshold_ns: i64,
        summary: SummaryBuilder,
        files: ProductFiles,
    ) -> FilterStream {
        FilterStream {
            name: name.to_string(),
            kind,
            intake,
            quicklook: Quicklook::new(threshold_ns),
            summary,
            files,
            done: false,
            rows: Vec::new(),
        }
    }

    /// Takes a batch of the filter's messages, in the order received, and how the stream
    /// stood after it: the rows it settles, labelled, are in `self.rows`, summarised and
    /// written (flushed, for a near-real-time reader).
    pub fn take(
        &mut self,
        messages: &[wire::AttitudeEstimate],
        state: StreamState,
    ) -> Result<(), WriteError> {
        let mut settled = Vec::new();
        for m in messages {
            if let Err(why) = self.intake.on_message(m, &mut settled) {
                let n = self.intake.rejected_total();
                if n <= LOGGED_REJECTIONS {
                    tracing::warn!(filter = %self.name, seq = m.seq, "rejected: {why}");
                }
                if n == LOGGED_REJECTIONS {
                    tracing::warn!(filter = %self.name, "further rejections only counted");
                }
            }
        }
        match state {
            _ if self.done => {}
            StreamState::Open => {}
            StreamState::Ended => {
                self.intake.on_end(&mut settled);
                self.done = true;
            }
            StreamState::Gone => {
                tracing::error!(
                    filter = %self.name,
                    "the filter is gone without ending its stream: its epochs left are flagged \
                     `degraded:failed`"
                );
                self.intake.on_failed(&mut settled);
                self.done = true;
            }
        }
        self.rows.clear();
        for row in settled {
            self.rows.push(match row.source {
                Source::Lost(_) => row,
                _ => self.quicklook.row(&row.estimate),
            });
        }
        for row in &self.rows {
            self.summary.on_row(row, &row.estimate, &[]);
        }
        self.files.push(&self.rows)?;
        if !self.rows.is_empty() {
            self.files.flush()?;
        }
        Ok(())
    }

    /// The summary's `filters.<name>`.
    pub fn report(&self, primary: bool) -> serde_json::Value {
        filter_report(&self.summary, &self.intake, self.kind, primary)
    }

    /// Closes its files (still `*.partial`: the run commits them); the rows written.
    pub fn finish(self) -> Result<usize, WriteError> {
        self.files.finish()
    }
}
