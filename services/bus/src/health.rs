//! A node's liveness: a heartbeat thread reports the node's counters and the mission time it
//! reached every [`HEARTBEAT`], whatever its main loop is doing.
//!
//! Each beat goes two ways. On stdout, as one `{"health":{…}}` line: that is what the launcher
//! supervises by, because the pipe is the process itself (a stopped or hung process falls
//! silent, a dead one closes it, and no other process can speak for it). On the bus, as a
//! [`wire::NodeHealth`] on `<prefix>/health`, for monitors and plug-ins; that publisher drops
//! rather than blocks, so a monitor that stops reading cannot stall the node it watches.
//!
//! The thread beats while the main loop is busy (a long splice) or blocked on a full
//! subscriber: it says so (`busy`, `blocked_on`), so the launcher can tell a node that is
//! working or waiting from one that is stuck, and name the consumer a producer waits on.

use std::sync::atomic::{AtomicBool, AtomicI64, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use iceoryx2::prelude::*;
use padstream_messages::topics::{RunPrefix, Topic, qos};
use padstream_messages::wire;

use crate::NodeCounters;

/// How often a node reports; the launcher calls a node silent after
/// `padstream::nodes::supervision::SILENT`.
pub const HEARTBEAT: Duration = Duration::from_millis(250);

/// What the main loop shares with the heartbeat thread.
#[derive(Debug, Default)]
pub(crate) struct Shared {
    received: AtomicU64,
    rejected: AtomicU64,
    dropped: AtomicU64,
    published: AtomicU64,
    /// Mission time of the latest input consumed (or message sent, for a replay), ns;
    /// `i64::MIN` before the first.
    progress_ns: AtomicI64,
    busy: AtomicBool,
    ended: AtomicBool,
    /// The service a send is blocked on, the consumer whose queue is full, and whether that
    /// consumer is foreign (not started by the run), if a send is blocked.
    pub(crate) blocked_on: Mutex<Option<(String, String, bool)>>,
}

/// `text` as the inside of a JSON string.
fn json_escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out
}

/// The main loop's handle on its node's health reports (cheap to clone).
#[derive(Debug, Clone)]
pub struct Health(pub(crate) Arc<Shared>);

impl Health {
    /// Starts the heartbeat of node `name` of run `prefix`.
    pub fn start(prefix: &RunPrefix, name: &str) -> Health {
        let health = Health::idle();
        let beat = health.clone();
        let (prefix, name) = (prefix.clone(), name.to_string());
        let spawned = std::thread::Builder::new()
            .name("heartbeat".into())
            .spawn(move || beat.run(&prefix, &name));
        if let Err(e) = spawned {
            tracing::error!("no heartbeat thread ({e}): the launcher will call this node silent");
        }
        health
    }

    /// Health that nobody reports (a bus joined outside a launched node, e.g. in a test).
    pub fn idle() -> Health {
        Health(Arc::new(Shared {
            progress_ns: AtomicI64::new(i64::MIN),
            ..Shared::default()
        }))
    }

    /// The node's counters now.
    pub fn counters(&self, c: &NodeCounters) {
        let s = &self.0;
        s.received.store(c.received, Ordering::Relaxed);
        s.rejected.store(c.rejected, Ordering::Relaxed);
        s.dropped.store(c.dropped, Ordering::Relaxed);
        s.published.store(c.published, Ordering::Relaxed);
    }

    /// The mission time reached, ns (it never goes back).
    pub fn progress(&self, mission_ns: i64) {
        self.0.progress_ns.fetch_max(mission_ns, Ordering::Relaxed);
    }

    /// The node is computing something long (a splice): no input is taken meanwhile, and
    /// that is not a stall.
    pub fn busy(&self, busy: bool) {
        self.0.busy.store(busy, Ordering::Relaxed);
    }

    /// The node's inputs have ended: it has nothing more to wait for.
    pub fn ended(&self) {
        self.0.ended.store(true, Ordering::Relaxed);
    }

    /// A send waits on `(service, consumer)`, which is `foreign` or the run's, or no longer
    /// waits.
    pub(crate) fn blocked(&self, on: Option<(&str, &str)>, foreign: bool) {
        if let Ok(mut b) = self.0.blocked_on.lock() {
            *b = on.map(|(s, c)| (s.to_string(), c.to_string(), foreign));
        }
    }

    fn line(&self, name: &str, seq: u64) -> String {
        let s = &self.0;
        let progress = s.progress_ns.load(Ordering::Relaxed);
        let blocked = s.blocked_on.lock().ok().and_then(|b| b.clone()).map_or(
            "null".to_string(),
            |(s, c, foreign)| {
                // A foreign consumer's port name is anyone's text: escaped.
                format!(
                    "{{\"service\":\"{}\",\"consumer\":\"{}\",\"foreign\":{foreign}}}",
                    json_escape(&s),
                    json_escape(&c)
                )
            },
        );
        format!(
            "{{\"health\":{{\"node\":\"{name}\",\"seq\":{seq},\"received\":{},\"rejected\":{},\
             \"dropped\":{},\"published\":{},\"progress_ns\":{},\"busy\":{},\"ended\":{},\
             \"blocked_on\":{blocked}}}}}",
            s.received.load(Ordering::Relaxed),
            s.rejected.load(Ordering::Relaxed),
            s.dropped.load(Ordering::Relaxed),
            s.published.load(Ordering::Relaxed),
            if progress == i64::MIN {
                "null".to_string()
            } else {
                progress.to_string()
            },
            s.busy.load(Ordering::Relaxed),
            s.ended.load(Ordering::Relaxed),
        )
    }

    fn message(&self, name: &str, seq: u64) -> wire::NodeHealth {
        let s = &self.0;
        let mut h = wire::NodeHealth {
            seq,
            received: s.received.load(Ordering::Relaxed),
            rejected: s.rejected.load(Ordering::Relaxed),
            dropped: s.dropped.load(Ordering::Relaxed),
            published: s.published.load(Ordering::Relaxed),
            watermark_ns: s.progress_ns.load(Ordering::Relaxed),
            node: [0; wire::NODE_NAME_BYTES],
        };
        h.set_node_name(name);
        h
    }

    fn run(&self, prefix: &RunPrefix, name: &str) {
        // The thread has its own bus node: iceoryx2 ports stay on the thread that made them.
        let publisher = health_publisher(prefix, name)
            .inspect_err(|e| tracing::warn!("health is not published on the bus: {e}"))
            .ok();
        use std::io::Write as _;
        for seq in 0u64.. {
            // A closed stdout means the launcher is gone (and so, soon, is this process): the
            // beat stops instead of panicking.
            if writeln!(std::io::stdout().lock(), "{}", self.line(name, seq)).is_err() {
                return;
            }
            if let Some((_, p)) = &publisher {
                let _ = p.send_copy(self.message(name, seq));
            }
            std::thread::sleep(HEARTBEAT);
        }
    }
}

type HealthPublisher = iceoryx2::port::publisher::Publisher<ipc::Service, wire::NodeHealth, ()>;
type HealthFactory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    wire::NodeHealth,
    (),
>;

/// `<prefix>/health`: lossy by design (safe overflow), unlike the data topics.
fn health_service(node: &Node<ipc::Service>, prefix: &RunPrefix) -> Result<HealthFactory, String> {
    let service_name =
        ServiceName::new(&prefix.service(Topic::Health)).map_err(|e| format!("{e:?}"))?;
    node.service_builder(&service_name)
        .publish_subscribe::<wire::NodeHealth>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(qos::EVENT_BUFFER)
        .history_size(qos::HISTORY)
        .max_subscribers(qos::MAX_SUBSCRIBERS)
        .max_publishers(qos::MAX_HEALTH_PUBLISHERS)
        .open_or_create()
        .map_err(|e| format!("{e:?}"))
}

/// A publisher on `<prefix>/health` that discards instead of blocking.
fn health_publisher(
    prefix: &RunPrefix,
    name: &str,
) -> Result<(Node<ipc::Service>, HealthPublisher), String> {
    let cfg = crate::run_config(prefix).map_err(|e| e.to_string())?;
    let node = NodeBuilder::new()
        .name(&NodeName::new(&format!("{name}.health")).map_err(|e| format!("{e:?}"))?)
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| format!("{e:?}"))?;
    let publisher = health_service(&node, prefix)?
        .publisher_builder()
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(|e| format!("{e:?}"))?;
    Ok((node, publisher))
}

/// A monitor's subscription to the run's `<prefix>/health` (every node's reports).
pub type HealthMonitor = iceoryx2::port::subscriber::Subscriber<ipc::Service, wire::NodeHealth, ()>;

impl crate::Bus {
    /// Subscribes to the health reports of every node of the run.
    pub fn health_monitor(&self) -> Result<HealthMonitor, crate::BusError> {
        health_service(&self.node, &self.prefix)
            .and_then(|s| {
                s.subscriber_builder()
                    .buffer_size(qos::EVENT_BUFFER)
                    .create()
                    .map_err(|e| format!("{e:?}"))
            })
            .map_err(|reason| crate::BusError::Setup {
                what: "health monitor",
                name: self.prefix.service(Topic::Health),
                reason,
            })
    }
}

/// Which nodes of the run are alive, by their heartbeats on `<prefix>/health`: a node whose
/// heartbeat (every 250 ms, from a thread of its own, whatever its main loop does) stopped has
/// died, or was stopped by the launcher. The product node watches the filters with it: an
/// optional filter the launcher let go never sends its end marker.
pub struct Liveness {
    monitor: HealthMonitor,
    last_seen: std::collections::HashMap<String, std::time::Instant>,
    refreshed: Option<std::time::Instant>,
}

impl Liveness {
    /// Watches the run's health topic.
    pub fn new(bus: &crate::Bus) -> Result<Liveness, crate::BusError> {
        Ok(Liveness {
            monitor: bus.health_monitor()?,
            last_seen: Default::default(),
            refreshed: None,
        })
    }

    /// Takes the reports queued (connecting to new nodes' heartbeats a few times a second).
    pub fn refresh(&mut self) {
        use iceoryx2::port::update_connections::UpdateConnections;
        let now = std::time::Instant::now();
        if self
            .refreshed
            .is_none_or(|t| now.duration_since(t) > HEARTBEAT)
        {
            let _ = self.monitor.update_connections();
            self.refreshed = Some(now);
        }
        while let Ok(Some(s)) = self.monitor.receive() {
            if let Some(name) = s.payload().node_name() {
                self.last_seen.insert(name.to_string(), now);
            }
        }
    }

    /// How long `node` has been silent; `None` if it was never heard (a node that publishes
    /// no heartbeat on the bus is not watched).
    pub fn silent_for(&self, node: &str) -> Option<Duration> {
        self.last_seen.get(node).map(|t| t.elapsed())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::port::update_connections::UpdateConnections;

    /// The heartbeat publishes the node's counters and progress on the bus, under its name.
    #[test]
    fn the_heartbeat_publishes_node_health_on_the_bus() {
        let prefix = RunPrefix::new(&format!("t{}health", std::process::id())).unwrap();
        let bus = crate::Bus::join(&prefix, "monitor").unwrap();
        let monitor = bus.health_monitor().unwrap();
        let health = Health::start(&prefix, "probe");
        health.counters(&NodeCounters {
            received: 7,
            rejected: 1,
            dropped: 0,
            published: 5,
        });
        health.progress(42_000_000_000);
        let mut got = None;
        for _ in 0..200 {
            let _ = monitor.update_connections();
            if let Ok(Some(s)) = monitor.receive()
                && s.payload().received == 7
            {
                got = Some(*s.payload());
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let h = got.expect("no health message within 2 s");
        assert_eq!(h.node_name(), Some("probe"));
        assert_eq!(
            (h.rejected, h.published, h.watermark_ns),
            (1, 5, 42_000_000_000)
        );
        drop((monitor, bus));
        // The heartbeat thread keeps its node until the process ends; the files go with the
        // run's resources.
        crate::remove_run_resources(&prefix);
    }
}
