//! The launcher's view of its nodes' liveness: every node reports its health (counters, the
//! mission time it reached, whether it is busy or blocked on a full subscriber) a few times a
//! second on its stdout; from those reports this decides which node is stalled, since when, and
//! why. What to do about a stall is the launcher's (its restart policy, after the stall
//! timeout).
//!
//! Two signs of a stall, both in wall time (liveness is about the processes, never about the
//! numbers, which depend on mission time alone):
//! - a node that falls silent for [`SILENT`]: stopped (SIGSTOP), hung with its heartbeat, or
//!   starved of CPU;
//! - a node whose producer has waited [`WAITED_ON`] to send into its full queue while it does
//!   not say it is busy: it takes nothing from its inputs.

use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

/// The environment variable in which the launcher gives its nodes its process id (a node
/// checks that its parent is still that process, and dies with it).
pub const LAUNCHER_PID_ENV: &str = "PADSTREAM_LAUNCHER_PID";

/// A node that has sent no health report for this long is named stalled (reports come every
/// 250 ms, so a stall is named within 2 s of its start).
pub const SILENT: Duration = Duration::from_millis(1500);

/// A producer blocked this long on a consumer's full queue names that consumer stalled.
pub const WAITED_ON: Duration = Duration::from_secs(2);

/// What a producer's blocked send waits on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Blocked {
    /// The service (topic) the send is on.
    pub service: String,
    /// The consumer node whose queue is full (`?` if the producer could not tell).
    pub consumer: String,
    /// The consumer is a port the run did not start: the producer's bus drops it when it has
    /// taken nothing for the stall timeout, so the wait is bounded and no node is to blame.
    #[serde(default)]
    pub foreign: bool,
}

/// One health report, as a node prints it: `{"health": {…}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HealthReport {
    /// The node's name.
    pub node: String,
    /// The report's number (from 0, one every 250 ms).
    pub seq: u64,
    /// Messages received.
    pub received: u64,
    /// Messages rejected by validation.
    pub rejected: u64,
    /// Messages lost to a backpressure timeout.
    pub dropped: u64,
    /// Messages published.
    pub published: u64,
    /// Mission time of the latest input consumed (sent, for a replay), ns; none before the
    /// first.
    pub progress_ns: Option<i64>,
    /// Computing something long (a splice), taking no input meanwhile.
    pub busy: bool,
    /// Its inputs have ended.
    pub ended: bool,
    /// A send waiting on a full subscriber, if any.
    pub blocked_on: Option<Blocked>,
}

impl HealthReport {
    /// The report in a node's stdout line, if the line is one.
    pub fn from_line(line: &str) -> Option<HealthReport> {
        #[derive(Deserialize)]
        struct Line {
            health: HealthReport,
        }
        serde_json::from_str::<Line>(line).ok().map(|l| l.health)
    }
}

/// A stalled node.
#[derive(Debug, Clone, PartialEq)]
pub struct Stall {
    /// The node (its index in [`Watch::new`]'s names).
    pub node: usize,
    /// When the stall began (the last report, or when its producer began to wait).
    pub since: Instant,
    /// What shows it, in words.
    pub why: String,
}

#[derive(Debug, Clone)]
struct Watched {
    name: String,
    running: bool,
    heard: Instant,
    last: Option<HealthReport>,
    blocked_since: Option<Instant>,
    /// When it last said it was busy or blocked itself: its producers' wait counts from then,
    /// since a report is up to a heartbeat old when the excuse ends.
    excused_at: Option<Instant>,
    /// When it exited (or was let go).
    exited_at: Option<Instant>,
}

/// The health of a run's nodes.
#[derive(Debug, Clone)]
pub struct Watch {
    nodes: Vec<Watched>,
}

impl Watch {
    /// Watches `names`, all started at `now` (a node's silence counts from its start until
    /// its first report).
    pub fn new(names: &[String], now: Instant) -> Watch {
        Watch {
            nodes: names
                .iter()
                .map(|n| Watched {
                    name: n.clone(),
                    running: true,
                    heard: now,
                    last: None,
                    blocked_since: None,
                    excused_at: None,
                    exited_at: None,
                })
                .collect(),
        }
    }

    /// Node `node` reported `r` at `now`.
    pub fn report(&mut self, node: usize, r: HealthReport, now: Instant) {
        let Some(w) = self.nodes.get_mut(node) else {
            return;
        };
        w.heard = now;
        w.blocked_since = match (
            &r.blocked_on,
            w.last.as_ref().and_then(|l| l.blocked_on.as_ref()),
        ) {
            (None, _) => None,
            (Some(b), Some(was)) if b == was => w.blocked_since.or(Some(now)),
            (Some(_), _) => Some(now),
        };
        if r.busy || r.blocked_on.is_some() {
            w.excused_at = Some(now);
        }
        w.last = Some(r);
    }

    /// Node `node` has exited at `now` (or was stopped and let go): it is no longer watched,
    /// and a producer still blocked on it gets [`WAITED_ON`] from then for its send to be
    /// released (its dead port removed) before it is named itself.
    pub fn exited(&mut self, node: usize, now: Instant) {
        if let Some(w) = self.nodes.get_mut(node) {
            w.running = false;
            w.exited_at = Some(now);
        }
    }

    /// The latest report of node `node`.
    pub fn last(&self, node: usize) -> Option<&HealthReport> {
        self.nodes.get(node).and_then(|w| w.last.as_ref())
    }

    /// The nodes stalled at `now`, each once, with the earliest sign.
    pub fn stalls(&self, now: Instant) -> Vec<Stall> {
        let mut stalls: Vec<Stall> = Vec::new();
        let mut add = |s: Stall| match stalls.iter_mut().find(|t| t.node == s.node) {
            Some(t) if s.since < t.since => *t = s,
            Some(_) => {}
            None => stalls.push(s),
        };
        for (i, w) in self.nodes.iter().enumerate().filter(|(_, w)| w.running) {
            let quiet = now.saturating_duration_since(w.heard);
            if quiet > SILENT {
                add(Stall {
                    node: i,
                    since: w.heard,
                    why: format!(
                        "no health report for {:.1} s (stopped, hung or starved)",
                        quiet.as_secs_f64()
                    ),
                });
                // Its last report's wait is stale: a stopped producer that was waiting on its
                // consumer when it stopped must not have the consumer named in its place
                // (found by the soak: a SIGSTOP of a replay at full speed, always waiting).
                continue;
            }
            let (Some(since), Some(b)) = (
                w.blocked_since,
                w.last.as_ref().and_then(|l| l.blocked_on.as_ref()),
            ) else {
                continue;
            };
            let waited = now.saturating_duration_since(since);
            if waited <= WAITED_ON || b.foreign {
                continue;
            }
            let named = self.nodes.iter().position(|c| c.name == b.consumer);
            let consumer = named.filter(|&c| self.nodes[c].running);
            // A consumer that is busy, or itself waits on its own consumer, is not the stuck
            // one: the blame goes down the pipeline to the node that takes nothing.
            let excused = consumer
                .and_then(|c| self.nodes[c].last.as_ref())
                .is_some_and(|l| l.busy || l.blocked_on.is_some());
            // The consumer is to blame only from the end of its own excuse.
            let since = consumer
                .and_then(|c| self.nodes[c].excused_at)
                .map_or(since, |e| e.max(since));
            // A consumer of the run that has gone (an optional node let go): the producer's
            // wait counts from then.
            let since = named
                .and_then(|c| self.nodes[c].exited_at)
                .map_or(since, |e| e.max(since));
            match consumer {
                Some(_) if excused => {}
                Some(_) if now.saturating_duration_since(since) <= WAITED_ON => {}
                None if now.saturating_duration_since(since) <= WAITED_ON => {}
                Some(c) => add(Stall {
                    node: c,
                    since,
                    why: format!(
                        "takes nothing from `{}`: `{}` has waited {:.1} s to send",
                        b.service,
                        w.name,
                        waited.as_secs_f64()
                    ),
                }),
                // A consumer that is not one of the run's nodes, or is gone: the producer is
                // the one stuck.
                None => add(Stall {
                    node: i,
                    since,
                    why: format!(
                        "has waited {:.1} s to send on `{}` to `{}`, {}",
                        waited.as_secs_f64(),
                        b.service,
                        b.consumer,
                        if named.is_some() {
                            "which has gone"
                        } else {
                            "which is not a node of the run"
                        }
                    ),
                }),
            }
        }
        stalls
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(node: &str, blocked: Option<(&str, &str)>, busy: bool) -> HealthReport {
        HealthReport {
            node: node.into(),
            seq: 0,
            received: 0,
            rejected: 0,
            dropped: 0,
            published: 0,
            progress_ns: Some(0),
            busy,
            ended: false,
            blocked_on: blocked.map(|(s, c)| Blocked {
                foreign: false,
                service: s.into(),
                consumer: c.into(),
            }),
        }
    }

    fn names() -> Vec<String> {
        ["gyro-replay", "ekf", "product"].map(String::from).to_vec()
    }

    #[test]
    fn reports_are_read_from_the_nodes_lines() {
        let line = r#"{"health":{"node":"ekf","seq":3,"received":10,"rejected":1,"dropped":0,"published":9,"progress_ns":null,"busy":false,"ended":false,"blocked_on":{"service":"r1x2/attitude/ekf","consumer":"product"}}}"#;
        let r = HealthReport::from_line(line).unwrap();
        assert_eq!(r.node, "ekf");
        assert_eq!(r.seq, 3);
        assert_eq!(r.progress_ns, None);
        assert_eq!(r.blocked_on.unwrap().consumer, "product");
        assert!(HealthReport::from_line(r#"{"progress_ns":5}"#).is_none());
        assert!(HealthReport::from_line("not json").is_none());
    }

    /// A node that stops reporting is named once it has been silent for `SILENT`, from its
    /// last report; nodes that keep reporting, or have exited, are not.
    #[test]
    fn a_silent_node_is_named_from_its_last_report() {
        let t0 = Instant::now();
        let mut w = Watch::new(&names(), t0);
        for i in 0..3 {
            w.report(i, report(&names()[i], None, false), t0);
        }
        let t1 = t0 + Duration::from_millis(1000);
        w.report(0, report("gyro-replay", None, false), t1);
        w.report(2, report("product", None, false), t1);
        assert!(w.stalls(t1).is_empty());
        let t2 = t0 + Duration::from_millis(1600);
        let s = w.stalls(t2);
        assert_eq!(s.len(), 1, "{s:?}");
        assert_eq!((s[0].node, s[0].since), (1, t0));
        assert!(
            s[0].why.contains("no health report for 1.6 s"),
            "{}",
            s[0].why
        );
        w.exited(1, t0);
        assert!(w.stalls(t2).is_empty());
    }

    /// A producer that stops while it waits on its consumer (a replay at full speed always
    /// does) is the one named: its last report's wait is stale, the consumer is not blamed.
    #[test]
    fn a_stopped_producer_is_named_not_the_consumer_it_waited_on() {
        let t0 = Instant::now();
        let mut w = Watch::new(&names(), t0);
        let step = Duration::from_millis(250);
        // Waiting on the ekf for 1.75 s (the ekf busy-free, not yet blamed), then stopped.
        for k in 0..=7 {
            let t = t0 + step * k;
            w.report(0, report("gyro-replay", Some(("r/gyro", "ekf")), false), t);
            w.report(1, report("ekf", None, false), t);
            w.report(2, report("product", None, false), t);
        }
        let stopped = t0 + step * 7;
        for k in 8..=40 {
            let t = t0 + step * k;
            w.report(1, report("ekf", None, false), t);
            w.report(2, report("product", None, false), t);
            // Until its silence shows, the stale wait names the ekf (a warning); from then on
            // only the replay is named, from its last report.
            if t.saturating_duration_since(stopped) > SILENT {
                let stalls = w.stalls(t);
                assert_eq!(stalls.len(), 1, "{k}: {stalls:?}");
                assert_eq!((stalls[0].node, stalls[0].since), (0, stopped));
                assert!(stalls[0].why.starts_with("no health report"), "{stalls:?}");
            }
        }
    }

    /// A producer still blocked on a consumer the run let go is given `WAITED_ON` from the
    /// consumer's exit for its send to be released, then named itself.
    #[test]
    fn a_producer_blocked_on_a_node_let_go_gets_time_to_be_released() {
        let t0 = Instant::now();
        let mut w = Watch::new(&names(), t0);
        let step = Duration::from_millis(250);
        for k in 0..=8 {
            let t = t0 + step * k;
            w.report(0, report("gyro-replay", Some(("r/gyro", "ekf")), false), t);
            w.report(2, report("product", None, false), t);
        }
        // The ekf, silent, is let go at 2 s; the replay is still blocked on it.
        let gone = t0 + step * 8;
        w.exited(1, gone);
        for k in 9..=20 {
            let t = t0 + step * k;
            w.report(0, report("gyro-replay", Some(("r/gyro", "ekf")), false), t);
            w.report(2, report("product", None, false), t);
            let stalls = w.stalls(t);
            if t.saturating_duration_since(gone) <= WAITED_ON {
                assert!(stalls.is_empty(), "{k}: {stalls:?}");
            } else {
                assert_eq!(stalls.len(), 1, "{k}: {stalls:?}");
                assert_eq!(stalls[0].node, 0);
                assert!(
                    stalls[0].why.contains("to `ekf`, which has gone"),
                    "{stalls:?}"
                );
            }
        }
    }

    /// A producer blocked on a consumer's full queue names the consumer after `WAITED_ON`,
    /// unless the consumer says it is busy; the wait counts from its first report.
    #[test]
    fn a_consumer_its_producer_waits_on_is_named() {
        let t0 = Instant::now();
        let mut w = Watch::new(&names(), t0);
        let step = Duration::from_millis(250);
        let mut t = t0;
        for k in 0..12 {
            t = t0 + step * k;
            w.report(0, report("gyro-replay", Some(("r/gyro", "ekf")), false), t);
            w.report(1, report("ekf", None, k >= 10), t);
            w.report(2, report("product", None, false), t);
            let stalls = w.stalls(t);
            if k <= 8 {
                assert!(stalls.is_empty(), "{k}: {stalls:?}");
            }
            if k == 9 {
                assert_eq!(stalls.len(), 1);
                assert_eq!((stalls[0].node, stalls[0].since), (1, t0));
                assert!(stalls[0].why.contains("takes nothing from `r/gyro`"));
            }
        }
        // Busy (a splice) is not stalled.
        assert!(w.stalls(t).is_empty());
        // Nor is a consumer that waits on its own consumer: the product, silent, is named.
        let mut w = Watch::new(&names(), t0);
        for k in 0..10 {
            let t = t0 + step * k;
            w.report(0, report("gyro-replay", Some(("r/gyro", "ekf")), false), t);
            w.report(
                1,
                report("ekf", Some(("r/attitude/ekf", "product")), false),
                t,
            );
        }
        let s = w.stalls(t0 + step * 9);
        assert_eq!(s.len(), 1, "{s:?}");
        assert_eq!(s[0].node, 2);
        // A wait on something outside the run names the producer.
        let mut w = Watch::new(&names(), t0);
        w.report(
            0,
            report("gyro-replay", Some(("r/gyro", "intruder")), false),
            t0,
        );
        let later = t0 + Duration::from_millis(2100);
        w.report(
            0,
            report("gyro-replay", Some(("r/gyro", "intruder")), false),
            later,
        );
        w.report(1, report("ekf", None, false), later);
        w.report(2, report("product", None, false), later);
        let s = w.stalls(later);
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].node, 0);
        assert!(s[0].why.contains("not a node of the run"), "{}", s[0].why);
    }

    /// A consumer that was excused (busy, or itself blocked) is blamed only after taking
    /// nothing for `WAITED_ON` past the end of its excuse, however long its producer has been
    /// waiting (its producer's report is up to a heartbeat stale); a wait on a foreign
    /// consumer, which the producer's bus drops, blames nobody.
    #[test]
    fn blame_counts_from_the_end_of_an_excuse() {
        let t0 = Instant::now();
        let step = Duration::from_millis(250);
        let mut w = Watch::new(&names(), t0);
        let mut foreign = report("ekf", Some(("r/attitude/ekf", "intruder")), false);
        if let Some(b) = foreign.blocked_on.as_mut() {
            b.foreign = true;
        }
        for k in 0..=16 {
            let t = t0 + step * k;
            w.report(0, report("gyro-replay", Some(("r/gyro", "ekf")), false), t);
            // Blocked on the foreign subscriber for 3 s, then free.
            let ekf = if k < 12 {
                foreign.clone()
            } else {
                report("ekf", None, false)
            };
            w.report(1, ekf, t);
            w.report(2, report("product", None, false), t);
            // The excuse ended at k = 11: no blame until 2 s (k = 19) after.
            let stalls = w.stalls(t);
            assert!(stalls.is_empty(), "{k}: {stalls:?}");
        }
        let t = t0 + step * 20;
        w.report(0, report("gyro-replay", Some(("r/gyro", "ekf")), false), t);
        w.report(1, report("ekf", None, false), t);
        w.report(2, report("product", None, false), t);
        let s = w.stalls(t);
        assert_eq!(s.len(), 1, "{s:?}");
        assert_eq!((s[0].node, s[0].since), (1, t0 + step * 11));
    }
}
