//! Which ports on a run's services the run started: the rest are foreign.
//!
//! The run prefix is on every node's command line, so any process of the same user can open a
//! run's services (services/README.md, "Threat model"). A port belongs to the run when the
//! process that created its iceoryx2 node is the launcher or one of the launcher's children
//! (the launcher gives its pid in [`LAUNCHER_PID_ENV`]); iceoryx2 keeps that pid in every
//! node id. A bus joined outside a launched run (no such variable: a node started by hand, a
//! test) has no launcher to check against, and every port counts as the run's.
//!
//! A foreign publisher's messages are rejected and counted; a foreign subscriber gets the
//! data, but one that takes nothing is dropped after the bus's patience instead of failing the
//! sender. What was seen is counted per process ([`foreign_counts`]) for the node's counters
//! line.

use std::collections::HashMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use iceoryx2::identifiers::UniqueNodeId as NodeId;
use iceoryx2::prelude::ipc;

pub use padstream::nodes::supervision::LAUNCHER_PID_ENV;

/// Foreign ports seen and messages of theirs rejected by this process (one node, one bus).
static FOREIGN_PORTS: AtomicU64 = AtomicU64::new(0);
static FOREIGN_REJECTED: AtomicU64 = AtomicU64::new(0);

/// `(foreign ports seen, messages from foreign publishers rejected)` by this process.
pub fn foreign_counts() -> (u64, u64) {
    (
        FOREIGN_PORTS.load(Ordering::Relaxed),
        FOREIGN_REJECTED.load(Ordering::Relaxed),
    )
}

pub(crate) fn count_rejected() {
    FOREIGN_REJECTED.fetch_add(1, Ordering::Relaxed);
}

/// Who a port's process is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Verdict {
    /// Started by the run.
    Ours,
    /// Not: the process id and command name, for the warning.
    Foreign(String),
}

/// Decides and remembers, per port id, whether a port is the run's.
#[derive(Debug)]
pub(crate) struct Membership {
    /// The launcher's pid; `None`: no launcher, every port is the run's.
    launcher: Option<u32>,
    /// This node's name, for the warnings.
    node: String,
    verdicts: Mutex<HashMap<u128, Verdict>>,
}

impl Membership {
    /// The membership of this process's run, from [`LAUNCHER_PID_ENV`], for node `node`.
    pub(crate) fn of_this_process(node: &str) -> Membership {
        let launcher = std::env::var(LAUNCHER_PID_ENV)
            .ok()
            .and_then(|p| p.trim().parse().ok());
        Membership {
            launcher,
            node: node.to_string(),
            verdicts: Mutex::new(HashMap::new()),
        }
    }

    /// The membership of a run launched by `launcher` (none: every port is the run's).
    #[cfg(test)]
    pub(crate) fn with_launcher(launcher: Option<u32>) -> Membership {
        Membership {
            launcher,
            node: "test".into(),
            verdicts: Mutex::new(HashMap::new()),
        }
    }

    /// Whether ports are checked at all (there is a launcher).
    pub(crate) fn checks(&self) -> bool {
        self.launcher.is_some()
    }

    /// The verdict on port `port`, already decided.
    pub(crate) fn known(&self, port: u128) -> Option<Verdict> {
        if self.launcher.is_none() {
            return Some(Verdict::Ours);
        }
        self.verdicts.lock().ok()?.get(&port).cloned()
    }

    /// Decides on port `port` (named `name`) of node `node`, once: a foreign one is counted
    /// and warned of on `service` as a `role` (`publisher`, `subscriber`, `client`,
    /// `server`).
    pub(crate) fn decide(
        &self,
        port: u128,
        name: &str,
        node: &NodeId,
        service: &str,
        role: &str,
    ) -> Verdict {
        let Some(launcher) = self.launcher else {
            return Verdict::Ours;
        };
        if let Some(v) = self.known(port) {
            return v;
        }
        let pid = node.pid::<ipc::Service>().ok().map(|p| p.value() as u32);
        let verdict = match pid {
            Some(pid) if pid == launcher || parent_of(pid) == Some(launcher) => Verdict::Ours,
            Some(pid) => Verdict::Foreign(format!("pid {pid} ({})", command_of(pid))),
            None => Verdict::Foreign("a process whose id iceoryx2 cannot tell".into()),
        };
        if let Verdict::Foreign(who) = &verdict {
            FOREIGN_PORTS.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(
                service,
                node = %self.node,
                "a {role} `{}` of {who}, which this run did not start, is on the run's bus: {}",
                name.escape_debug(),
                if role == "subscriber" {
                    "it is dropped if it takes nothing for the stall timeout"
                } else {
                    "its messages are rejected"
                }
            );
        }
        self.remember(port, verdict.clone());
        verdict
    }

    /// Decides on every port that `list` reports, as `(port id, port name, node id)` to the
    /// callback it is given, all of `role` on `service`; returns how many are the run's.
    pub(crate) fn ours_among(
        &self,
        service: &str,
        role: &str,
        list: impl FnOnce(&mut dyn FnMut(u128, String, &NodeId)),
    ) -> usize {
        let mut ours = 0;
        list(&mut |port, name, node| {
            ours += usize::from(self.decide(port, &name, node, service, role) == Verdict::Ours);
        });
        ours
    }

    /// Records a verdict reached without the port's details (a port that is gone).
    pub(crate) fn remember(&self, port: u128, verdict: Verdict) {
        if let Ok(mut v) = self.verdicts.lock() {
            v.insert(port, verdict);
        }
    }
}

/// The parent of process `pid`, from `/proc/<pid>/stat` (its fourth field, after the command
/// name in parentheses, which may itself hold spaces and parentheses).
fn parent_of(pid: u32) -> Option<u32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let after = &stat[stat.rfind(')')? + 1..];
    after.split_whitespace().nth(1)?.parse().ok()
}

/// The command name of process `pid`, for a warning.
fn command_of(pid: u32) -> String {
    std::fs::read_to_string(format!("/proc/{pid}/comm"))
        .map(|c| c.trim().escape_debug().to_string())
        .unwrap_or_else(|_| "gone".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_parent_is_read_from_proc() {
        assert_eq!(
            parent_of(std::process::id()),
            Some(std::os::unix::process::parent_id())
        );
        assert_eq!(parent_of(u32::MAX), None);
        assert!(!command_of(std::process::id()).is_empty());
    }
}
