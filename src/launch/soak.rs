//! A soak's plan: a seeded random scenario of many starless intervals of every kind, a fault
//! plan (nodes killed or stopped at mission times), and the launch file that runs them.
//!
//! The distribution (docs/formats.md, "Soak"): of `gaps` intervals, one starts at mission time
//! 0, one ends at the end of the data, one is longer than the batch node's buffer can splice
//! (`LONG_GAP_S` against the soak's `retention_s`), two are back to back (a few seconds of
//! stars between them); the rest are placed uniformly at random without overlapping, each
//! cause drawn Sun 40 %, Moon 20 %, no stars 20 %, dropout burst 20 %, each length
//! log-uniform in whole seconds between `MIN_GAP_S` and `MAX_GAP_S`. Faults are drawn uniformly
//! over the six pipeline nodes (never the same node twice in a row: the launcher takes a
//! failure that repeats at once for the data's, not the process's), SIGKILL or SIGSTOP with
//! equal odds, at mission times uniform in the middle 90 % of the span.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha20Rng;

use crate::offline::Method;
use crate::scenario::{Scenario, StarlessCause, StarlessConfig};

/// Shortest gap, s: the gap detector's threshold (10 s without a valid frame).
pub const MIN_GAP_S: u32 = 10;
/// Longest ordinary gap, s: its splice window (gap + 1500 s margins each side) fits the soak's
/// batch retention.
pub const MAX_GAP_S: u32 = 2000;
/// The gap the batch node cannot splice: its window (gap + margins, 6000 s) exceeds the soak's
/// retention minus the node's slack (`splice_engine::RETENTION_SLACK_S`), so it is degraded
/// `longer than the batch buffer`.
pub const LONG_GAP_S: u32 = 3000;
/// The soak's `[splice] retention`, s: windows of up to 5400 s are served.
pub const SOAK_RETENTION_S: f64 = 6000.0;
/// Stars between the two back-to-back gaps, s.
const BACK_TO_BACK_STARS_S: u32 = 5;
/// Stars kept between two placed gaps, s: more than the detector needs to close a gap.
const SEPARATION_S: u32 = 30;

/// The pipeline nodes a fault may hit (the soak's launch file names them so).
pub const FAULT_NODES: [&str; 6] = [
    "gyro-replay",
    "star-replay",
    "ekf",
    "gap-detector",
    "batch",
    "product",
];

/// What a soak is asked for (`padstream soak`'s options).
#[derive(Debug, Clone, PartialEq)]
pub struct SoakSpec {
    /// Simulated span, hours.
    pub hours: f64,
    /// Starless intervals, at least [`MIN_GAPS`].
    pub gaps: u32,
    /// Faults to inject.
    pub faults: u32,
    /// Seed of the scenario and the plan.
    pub seed: u64,
    /// The EKF's states, 6 or 15.
    pub states: u8,
    /// The splice method.
    pub splice: Method,
    /// The launcher's stall timeout, wall s (how long a stopped node takes to be named).
    pub stall_timeout_s: f64,
}

/// Gaps every soak has: start, end, long, and a back-to-back pair.
pub const MIN_GAPS: u32 = 5;

/// Why a soak cannot be planned.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SoakError {
    /// An option out of range.
    #[error("--{option}: {reason}")]
    Option {
        /// The option, without dashes.
        option: &'static str,
        /// Why.
        reason: String,
    },
    /// The gaps do not fit the span.
    #[error(
        "{gaps} gaps do not fit {hours} h with {SEPARATION_S} s of stars between them: ask for fewer gaps or more hours"
    )]
    DoesNotFit {
        /// Gaps asked for.
        gaps: u32,
        /// Hours asked for.
        hours: f64,
    },
}

/// Which rule placed a gap.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GapRole {
    /// Starts at mission time 0.
    AtStart,
    /// Ends at the end of the data.
    AtEnd,
    /// Longer than the batch retention can splice.
    Long,
    /// One of the back-to-back pair.
    BackToBack,
    /// Placed at random.
    Random,
}

/// One planned starless interval, whole seconds of mission time `[start_s, end_s)`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PlannedGap {
    /// Start, s.
    pub start_s: u32,
    /// End (exclusive), s.
    pub end_s: u32,
    /// Why the tracker sees no stars.
    pub cause: StarlessCause,
    /// Which rule placed it.
    pub role: GapRole,
}

/// How a fault stops a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// SIGKILL: the node dies at once.
    Kill,
    /// SIGSTOP: the node hangs (the launcher names it stalled and kills it).
    Stop,
}

/// One planned fault.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PlannedFault {
    /// Mission time the pipeline has reached when it is injected, s.
    pub at_s: f64,
    /// The node.
    pub node: String,
    /// How.
    pub kind: FaultKind,
}

/// A soak: the spec, its gaps (sorted by start) and its faults (sorted by time).
#[derive(Debug, Clone, PartialEq)]
pub struct SoakPlan {
    /// What was asked.
    pub spec: SoakSpec,
    /// The starless intervals.
    pub gaps: Vec<PlannedGap>,
    /// The faults.
    pub faults: Vec<PlannedFault>,
}

impl SoakSpec {
    /// The span in whole seconds.
    pub fn span_s(&self) -> u32 {
        (self.hours * 3600.0).round() as u32
    }

    fn check(&self) -> Result<(), SoakError> {
        let bad = |option, reason: String| Err(SoakError::Option { option, reason });
        if !(self.hours.is_finite() && (1.0..=240.0).contains(&self.hours)) {
            return bad("hours", format!("{} is not between 1 and 240", self.hours));
        }
        if !(MIN_GAPS..=10_000).contains(&self.gaps) {
            return bad(
                "gaps",
                format!(
                    "{} is not between {MIN_GAPS} (start, end, long, a back-to-back pair) and 10000",
                    self.gaps
                ),
            );
        }
        if self.faults > 100 {
            return bad("faults", format!("{} is more than 100", self.faults));
        }
        if !matches!(self.states, 6 | 15) {
            return bad("states", format!("{} is neither 6 nor 15", self.states));
        }
        if !matches!(
            self.splice,
            Method::Rts6 | Method::Rts15 | Method::Batch6 | Method::Batch15
        ) {
            return bad(
                "splice",
                format!("{} is not a smoother or batch method", self.splice.name()),
            );
        }
        if !(self.stall_timeout_s.is_finite() && (1.0..=600.0).contains(&self.stall_timeout_s)) {
            return bad(
                "stall-timeout",
                format!("{} is not between 1 and 600 s", self.stall_timeout_s),
            );
        }
        Ok(())
    }
}

/// A length log-uniform in `[MIN_GAP_S, MAX_GAP_S]`, whole seconds.
fn draw_length(rng: &mut ChaCha20Rng) -> u32 {
    let (a, b) = (f64::from(MIN_GAP_S).ln(), f64::from(MAX_GAP_S).ln());
    (rng.random_range(a..=b).exp().round() as u32).clamp(MIN_GAP_S, MAX_GAP_S)
}

fn draw_cause(rng: &mut ChaCha20Rng) -> StarlessCause {
    match rng.random_range(0..10u32) {
        0..=3 => StarlessCause::Sun,
        4..=5 => StarlessCause::Moon,
        6..=7 => StarlessCause::NoStars,
        _ => StarlessCause::Dropout,
    }
}

impl SoakPlan {
    /// Draws the plan of `spec`; the same spec gives the same plan.
    pub fn draw(spec: &SoakSpec) -> Result<SoakPlan, SoakError> {
        spec.check()?;
        let span = spec.span_s();
        let mut rng = ChaCha20Rng::seed_from_u64(spec.seed ^ 0x50_4144_534f_414b);
        let does_not_fit = || SoakError::DoesNotFit {
            gaps: spec.gaps,
            hours: spec.hours,
        };
        let mut gaps: Vec<PlannedGap> = Vec::new();
        let free = |gaps: &[PlannedGap], a: u32, b: u32| {
            gaps.iter()
                .all(|g| b + SEPARATION_S <= g.start_s || g.end_s + SEPARATION_S <= a)
        };
        // The edges first (the start gap needs more than the detector's threshold from 0).
        let first = draw_length(&mut rng).max(2 * MIN_GAP_S);
        let last = draw_length(&mut rng).max(2 * MIN_GAP_S);
        if first + last + LONG_GAP_S + 2 * MAX_GAP_S + 4 * SEPARATION_S > span {
            return Err(does_not_fit());
        }
        gaps.push(PlannedGap {
            start_s: 0,
            end_s: first,
            cause: draw_cause(&mut rng),
            role: GapRole::AtStart,
        });
        gaps.push(PlannedGap {
            start_s: span - last,
            end_s: span,
            cause: draw_cause(&mut rng),
            role: GapRole::AtEnd,
        });
        // The long one and the pair, then the rest: each placed where it fits, at random.
        let mut place = |gaps: &mut Vec<PlannedGap>, len: u32, role, cause| {
            for _ in 0..10_000 {
                let a = rng.random_range(0..=span - len);
                if free(gaps, a, a + len) {
                    gaps.push(PlannedGap {
                        start_s: a,
                        end_s: a + len,
                        cause,
                        role,
                    });
                    return Ok(a);
                }
            }
            Err(does_not_fit())
        };
        let long_cause = StarlessCause::Sun;
        place(&mut gaps, LONG_GAP_S, GapRole::Long, long_cause)?;
        // The pair as one block, then split: a gap, a few frames of stars, a gap.
        let mut pair_rng = ChaCha20Rng::seed_from_u64(spec.seed.wrapping_add(1));
        let (l1, l2) = (draw_length(&mut pair_rng), draw_length(&mut pair_rng));
        let a = place(
            &mut gaps,
            l1 + BACK_TO_BACK_STARS_S + l2,
            GapRole::BackToBack,
            StarlessCause::Moon,
        )?;
        if let Some(block) = gaps.last_mut() {
            block.end_s = a + l1;
        }
        gaps.push(PlannedGap {
            start_s: a + l1 + BACK_TO_BACK_STARS_S,
            end_s: a + l1 + BACK_TO_BACK_STARS_S + l2,
            cause: StarlessCause::Sun,
            role: GapRole::BackToBack,
        });
        let mut cause_rng = ChaCha20Rng::seed_from_u64(spec.seed.wrapping_add(2));
        while (gaps.len() as u32) < spec.gaps {
            let len = draw_length(&mut cause_rng);
            let cause = draw_cause(&mut cause_rng);
            place(&mut gaps, len, GapRole::Random, cause)?;
        }
        gaps.sort_by_key(|g| g.start_s);

        let mut faults: Vec<PlannedFault> = (0..spec.faults)
            .map(|_| PlannedFault {
                at_s: rng.random_range(0.05..0.95) * f64::from(span),
                node: String::new(),
                kind: if rng.random_range(0..2u32) == 0 {
                    FaultKind::Kill
                } else {
                    FaultKind::Stop
                },
            })
            .collect();
        faults.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        let mut previous = usize::MAX;
        for f in &mut faults {
            let mut k = rng.random_range(0..FAULT_NODES.len());
            if k == previous {
                k = (k + 1 + rng.random_range(0..FAULT_NODES.len() - 1)) % FAULT_NODES.len();
            }
            previous = k;
            f.node = FAULT_NODES[k].to_string();
            f.at_s = f.at_s.round();
        }
        Ok(SoakPlan {
            spec: spec.clone(),
            gaps,
            faults,
        })
    }

    /// The scenario: the one-day scenario's models (Table 6.1 gyro and tracker, ICESat orbit,
    /// 0.1 % random dropouts) over the soak's span, with the plan's starless intervals.
    pub fn scenario(&self) -> Scenario {
        let mut s: Scenario = toml::from_str(ONE_DAY)
            .unwrap_or_else(|e| unreachable!("the built-in one_day scenario parses: {e}"));
        s.name = format!(
            "soak-{}h-{}gaps-seed{}",
            self.spec.hours, self.spec.gaps, self.spec.seed
        );
        s.description = format!(
            "padstream soak: {} h, {} starless intervals, {} faults, seed {}",
            self.spec.hours, self.spec.gaps, self.spec.faults, self.spec.seed
        );
        s.seed = self.spec.seed;
        s.duration = f64::from(self.spec.span_s());
        s.starless = self
            .gaps
            .iter()
            .map(|g| StarlessConfig {
                start: f64::from(g.start_s),
                end: f64::from(g.end_s),
                cause: g.cause,
            })
            .collect();
        s
    }

    /// The launch file of the soak (the scenario at `scenario_file`, relative to it): the six
    /// pipeline nodes, each restarted on failure as often as there are faults.
    pub fn launch_toml(&self, scenario_file: &str) -> String {
        let restarts = self.spec.faults.clamp(1, 100);
        let mut t = format!(
            "# padstream soak (generated): {} h, {} gaps, {} faults, seed {}.\n\
             name = \"soak\"\nspeed = \"max\"\nout = \"out/soak\"\n\n\
             [source]\nscenario = \"{scenario_file}\"\n\n\
             [filter]\nstates = {}\n\n\
             [splice]\nmethod = \"{}\"\nretention = {SOAK_RETENTION_S:.1}\n\n\
             [supervision]\nstall_timeout = {:.1}\n",
            self.spec.hours,
            self.spec.gaps,
            self.spec.faults,
            self.spec.seed,
            self.spec.states,
            self.spec.splice.name(),
            self.spec.stall_timeout_s,
        );
        for node in FAULT_NODES {
            t += &format!(
                "\n[[node]]\nname = \"{node}\"\nkind = \"{node}\"\nrestart = \"on-failure\"\n\
                 max_restarts = {restarts}\nrestart_delay = 0.5\n"
            );
        }
        t
    }
}

const ONE_DAY: &str = include_str!("../../launch/scenarios/one_day.toml");

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(hours: f64, gaps: u32, faults: u32, seed: u64) -> SoakSpec {
        SoakSpec {
            hours,
            gaps,
            faults,
            seed,
            states: 15,
            splice: Method::Rts15,
            stall_timeout_s: 5.0,
        }
    }

    /// The plan has every required kind of gap, none overlapping, all inside the span, and
    /// its faults in order on pipeline nodes, never one node twice in a row.
    #[test]
    fn every_plan_has_the_required_gaps_and_valid_faults() {
        for seed in 0..40 {
            let s = spec(24.0, 50, 10, seed);
            let p = SoakPlan::draw(&s).expect("plan");
            assert_eq!(p.gaps.len(), 50);
            let has = |r| p.gaps.iter().filter(|g| g.role == r).count();
            assert_eq!(has(GapRole::AtStart), 1);
            assert_eq!(has(GapRole::AtEnd), 1);
            assert_eq!(has(GapRole::Long), 1);
            assert_eq!(has(GapRole::BackToBack), 2);
            assert_eq!(p.gaps[0].start_s, 0);
            assert_eq!(p.gaps.last().map(|g| g.end_s), Some(s.span_s()));
            for w in p.gaps.windows(2) {
                assert!(w[0].end_s <= w[1].start_s, "{:?} overlaps {:?}", w[0], w[1]);
            }
            let pair: Vec<_> = p
                .gaps
                .iter()
                .filter(|g| g.role == GapRole::BackToBack)
                .collect();
            assert_eq!(pair[1].start_s - pair[0].end_s, BACK_TO_BACK_STARS_S);
            for g in &p.gaps {
                let len = g.end_s - g.start_s;
                assert!((MIN_GAP_S..=LONG_GAP_S).contains(&len), "{g:?}");
            }
            assert_eq!(p.faults.len(), 10);
            for w in p.faults.windows(2) {
                assert!(w[0].at_s <= w[1].at_s);
                assert_ne!(w[0].node, w[1].node);
            }
            let span = f64::from(s.span_s());
            assert!(
                p.faults
                    .iter()
                    .all(|f| f.at_s >= 0.04 * span && f.at_s <= 0.96 * span)
            );
        }
    }

    /// The same spec gives the same plan; another seed another.
    #[test]
    fn the_plan_is_a_function_of_the_spec() {
        let a = SoakPlan::draw(&spec(3.0, 8, 2, 7)).expect("plan");
        assert_eq!(a, SoakPlan::draw(&spec(3.0, 8, 2, 7)).expect("plan"));
        assert_ne!(
            a.gaps,
            SoakPlan::draw(&spec(3.0, 8, 2, 8)).expect("plan").gaps
        );
    }

    /// Every cause of the distribution turns up (200 random gaps: the chance that one of the
    /// four, at ≥ 20 %, is missing is below 1e-18).
    #[test]
    fn every_cause_is_drawn() {
        let p = SoakPlan::draw(&spec(240.0, 205, 0, 1)).expect("plan");
        for c in [
            StarlessCause::Sun,
            StarlessCause::Moon,
            StarlessCause::NoStars,
            StarlessCause::Dropout,
        ] {
            assert!(p.gaps.iter().any(|g| g.cause == c), "{c:?}");
        }
    }

    /// The generated scenario and launch file are valid: they load, with the plan's span, gaps
    /// and retention.
    #[test]
    fn the_scenario_and_launch_file_load() {
        let p = SoakPlan::draw(&spec(3.0, 8, 2, 3)).expect("plan");
        let dir = tempfile::tempdir().expect("tempdir");
        let text = toml::to_string(&p.scenario()).expect("serialise");
        std::fs::write(dir.path().join("scenario.toml"), &text).expect("write");
        let s = Scenario::from_file(&dir.path().join("scenario.toml")).expect("scenario loads");
        assert_eq!(s.duration, 10_800.0);
        assert_eq!(s.starless.len(), 8);
        assert!(s.sim_config().is_ok());
        let launch_path = dir.path().join("soak.toml");
        std::fs::write(&launch_path, p.launch_toml("scenario.toml")).expect("write");
        let l = crate::launch::Launch::from_file(&launch_path).expect("launch loads");
        assert_eq!(l.splice.retention_s, SOAK_RETENTION_S);
        assert_eq!(l.nodes.len(), 6);
        assert!(l.nodes.iter().all(|n| n.max_restarts == 2));
    }

    /// Out-of-range options are refused, naming the option.
    #[test]
    fn bad_options_are_refused() {
        let e = SoakPlan::draw(&spec(0.5, 8, 2, 1)).unwrap_err();
        assert!(e.to_string().starts_with("--hours"), "{e}");
        let e = SoakPlan::draw(&spec(3.0, 4, 2, 1)).unwrap_err();
        assert!(e.to_string().starts_with("--gaps"), "{e}");
        assert!(matches!(
            SoakPlan::draw(&spec(1.0, 60, 0, 1)),
            Err(SoakError::DoesNotFit { .. })
        ));
    }
}
