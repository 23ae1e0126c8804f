//! A run's `summary.json`, accumulated row by row as the product is written: the product
//! node keeps it in constant memory beside its files, so that nobody reads the product back
//! (the launcher used to, 839 MB and 12–31 s for one simulated day), and the offline run feeds
//! it the same rows, so both write the same summary.
//!
//! What it needs of the source is kept in [`SourceFacts`]: counts, QUEST's and the gyro
//! package's reports, the input files' reports, the starless intervals and the truth attitude
//! (time and quaternion only: 40 bytes per epoch).

use serde_json::json;

use crate::attitude::{Quat, attitude_error};
use crate::estimators::Estimate;
use crate::estimators::tuning::Tuning;
use crate::formats::validation::InputReport;
use crate::launch::Launch;
use crate::metrics::{Accumulator, Metrics, in_gaps};
pub use crate::nodes::product_assembly::GapBounds;
use crate::nodes::product_assembly::GapSummary;
use crate::offline::{ProductRow, Source as RowSource};
use crate::sim::{SimData, SimFacts};
use crate::telemetry::StarlessInterval;
use crate::time::MissionTime;
use crate::units::ARCSEC;

/// What the summary says of the run's source.
#[derive(Debug, Clone)]
pub struct SourceFacts {
    /// Gyro samples in the source.
    pub gyro_samples: usize,
    /// Star frames in the source.
    pub star_frames: usize,
    /// QUEST's counts for a star-vector source.
    pub quest: serde_json::Value,
    /// The gyro package's changes of the gyros in use.
    pub gyro_switches: serde_json::Value,
    /// What reading each telemetry file found.
    pub inputs: Vec<InputReport>,
    /// The starless intervals the source declares (simulated or `starless.csv`).
    pub starless: Vec<StarlessInterval>,
    /// Truth attitude by epoch (empty without truth), time order.
    pub truth: Vec<(MissionTime, Quat)>,
    /// The gyro epochs, ns, increasing: the epochs a filter owes a row for
    /// ([`crate::nodes::filter_intake`]).
    pub epochs: std::sync::Arc<[i64]>,
}

impl SourceFacts {
    /// The facts of `data`, whose files' reading found `inputs`.
    pub fn of(data: &SimData, inputs: Vec<InputReport>) -> SourceFacts {
        Self::of_sim_facts(SimFacts::of(data), inputs)
    }

    /// The facts of a source loaded without its gyro measurements
    /// ([`crate::nodes::one_process::load_source_facts`]), whose files' reading found `inputs`.
    pub fn of_sim_facts(facts: SimFacts, inputs: Vec<InputReport>) -> SourceFacts {
        SourceFacts {
            gyro_samples: facts.gyro_epochs.len(),
            star_frames: facts.stars.len(),
            quest: serde_json::to_value(facts.quest).unwrap_or_default(),
            gyro_switches: serde_json::to_value(&facts.gyro_switches).unwrap_or_default(),
            inputs,
            starless: facts.starless,
            truth: facts.truth_attitude,
            epochs: facts.gyro_epochs.iter().map(|t| t.ns()).collect(),
        }
    }
}

/// One gap's accumulators.
#[derive(Debug, Clone, Default)]
struct GapMetrics {
    id: u64,
    ekf: Accumulator,
    product: Accumulator,
}

/// The summary being accumulated.
#[derive(Debug, Clone)]
pub struct SummaryBuilder {
    facts: std::sync::Arc<SourceFacts>,
    /// Index of the first truth epoch not before the last row.
    cursor: usize,
    rows: usize,
    by_source: [usize; 5],
    whole: Accumulator,
    starless: Accumulator,
    gaps: Vec<GapMetrics>,
}

impl SummaryBuilder {
    /// A summary of a run of `facts`' source.
    pub fn new(facts: SourceFacts) -> SummaryBuilder {
        Self::of_facts(std::sync::Arc::new(facts))
    }

    fn of_facts(facts: std::sync::Arc<SourceFacts>) -> SummaryBuilder {
        SummaryBuilder {
            facts,
            cursor: 0,
            rows: 0,
            by_source: [0; 5],
            whole: Accumulator::default(),
            starless: Accumulator::default(),
            gaps: Vec::new(),
        }
    }

    /// The next product row (time order), with the filter's estimate at the same epoch and
    /// the gaps known so far.
    pub fn on_row(&mut self, row: &ProductRow, ekf: &Estimate, gaps: &[GapBounds]) {
        self.rows += 1;
        self.by_source[match row.source {
            RowSource::Ekf => 0,
            RowSource::Starless => 1,
            RowSource::Smoothed => 2,
            RowSource::Splice(_) => 3,
            RowSource::Degraded | RowSource::Lost(_) => 4,
        }] += 1;
        let t = row.estimate.time;
        let truth = &self.facts.truth;
        while self.cursor < truth.len() && truth[self.cursor].0 < t {
            self.cursor += 1;
        }
        let Some(&(_, q_true)) = truth.get(self.cursor).filter(|(tt, _)| *tt == t) else {
            return;
        };
        let err = attitude_error(&row.estimate.attitude, &q_true);
        let sigma = row.estimate.attitude_sigma;
        self.whole.push(&err, &sigma);
        if in_gaps(&self.facts.starless, t) {
            self.starless.push(&err, &sigma);
        }
        for &(id, start, end) in gaps {
            if start < t && end.is_none_or(|e| t < e) {
                let k = match self.gaps.iter().position(|g| g.id == id) {
                    Some(k) => k,
                    None => {
                        self.gaps.push(GapMetrics {
                            id,
                            ..GapMetrics::default()
                        });
                        self.gaps.len() - 1
                    }
                };
                let g = &mut self.gaps[k];
                g.product.push(&err, &sigma);
                g.ekf
                    .push(&attitude_error(&ekf.attitude, &q_true), &ekf.attitude_sigma);
            }
        }
    }

    /// A builder for another set of rows of the same run (the quicklook beside the product),
    /// sharing this one's source facts (the truth is the big part).
    pub fn sibling(&self) -> SummaryBuilder {
        Self::of_facts(self.facts.clone())
    }

    /// Rows seen.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// The summary (`"complete": true`) of `launch`, with `gaps` as the product assembled them
    /// and the nodes' counters and the supervision record as given.
    ///
    /// `quicklook` is the builder the quicklook's rows went through (the filter's rows, each
    /// with itself as the filter's estimate): its rows and metrics are the summary's
    /// `quicklook`.
    #[allow(clippy::too_many_arguments)]
    pub fn finish(
        &self,
        launch: &Launch,
        tuning: &Tuning,
        gaps: &[GapSummary],
        nodes: serde_json::Value,
        supervision: serde_json::Value,
        quicklook: &SummaryBuilder,
    ) -> serde_json::Value {
        let with_truth = !self.facts.truth.is_empty();
        let gap_list: Vec<serde_json::Value> = gaps
            .iter()
            .map(|g| {
                let mut v = serde_json::to_value(g).unwrap_or_default();
                if with_truth {
                    let m = self.gaps.iter().find(|m| m.id == g.id);
                    v["metrics"] = json!({
                        "ekf": metrics_json(&m.and_then(|m| m.ekf.finish())),
                        "product": metrics_json(&m.and_then(|m| m.product.finish())),
                    });
                }
                v
            })
            .collect();
        let f = &self.facts;
        json!({
            "complete": true,
            "launch": launch.name,
            "launch_file": launch.file.display().to_string(),
            "filter": format!("ekf{}", launch.states),
            "tuning": tuning.to_json(),
            "splice": launch.splices().then(|| launch.splice.splice.method.to_string()),
            "gyro_samples": f.gyro_samples,
            "star_frames": f.star_frames,
            "quest": f.quest,
            "gyro_switches": f.gyro_switches,
            "product_rows": self.rows,
            "rows_by_source": self.rows_by_source(),
            "product_lag_s": launch.product.lag,
            "quicklook": quicklook.report(),
            "gaps": gap_list,
            "inputs": f.inputs,
            "nodes": nodes,
            "supervision": supervision,
            "metrics": self.metrics(),
        })
    }

    /// The rows seen, by source, and their metrics: `{rows, rows_by_source, metrics: {whole,
    /// starless}}` (arcsec; the summary's `quicklook`, and each of its `filters`).
    pub fn report(&self) -> serde_json::Value {
        json!({
            "rows": self.rows,
            "rows_by_source": self.rows_by_source(),
            "metrics": self.metrics(),
        })
    }

    /// The source's gyro epochs.
    pub fn epochs(&self) -> std::sync::Arc<[i64]> {
        self.facts.epochs.clone()
    }

    fn rows_by_source(&self) -> serde_json::Value {
        let b = &self.by_source;
        json!({"ekf": b[0], "starless": b[1], "smoothed": b[2], "splice": b[3], "degraded": b[4]})
    }

    fn metrics(&self) -> serde_json::Value {
        json!({
            "whole": metrics_json(&self.whole.finish()),
            "starless": metrics_json(&self.starless.finish()),
        })
    }
}

/// A metrics object of the summary (arcseconds), or null.
fn metrics_json(m: &Option<Metrics>) -> serde_json::Value {
    match m {
        None => serde_json::Value::Null,
        Some(m) => {
            let sd = m.std_arcsec();
            json!({
                "samples": m.samples,
                "std_arcsec": {"roll": sd[0], "pitch": sd[1], "yaw": sd[2]},
                "pointing_arcsec": m.pointing_arcsec(),
                "rms_arcsec": m.axes.map(|a| a.rms / ARCSEC),
                "within_one_sigma": m.within_one_sigma,
            })
        }
    }
}

/// The summary's `filters.<name>` of one filter: its rows (`quicklook`: as the product labels
/// them) by source with their metrics, what its stream delivered (`intake`), its `kind`
/// (`ekf`, `external`) and whether it is the `primary` one the products are built from.
pub fn filter_report(
    quicklook: &SummaryBuilder,
    intake: &crate::nodes::filter_intake::FilterIntake,
    kind: &str,
    primary: bool,
) -> serde_json::Value {
    let mut v = quicklook.report();
    v["kind"] = kind.into();
    v["primary"] = primary.into();
    v["received"] = intake.received.into();
    v["accepted"] = intake.accepted.into();
    v["rejected"] = json!(intake.rejected());
    v["lost"] = json!(intake.lost());
    v
}
