//! The bus plumbing every padstream service shares (architecture.md: "a small shared bus
//! helper crate"): nodes isolated by the run prefix, lossless publishers whose blocking has a
//! timeout, and subscribers that are connected before data flows.
//!
//! Why each rule (docs/iceoryx2.md): connections are lazy, so a subscriber must call
//! `update_connections` after its publisher appeared, or the start of the stream is lost; a
//! `RetryUntilDelivered` publisher blocked on a dead subscriber stays blocked forever, so the
//! backpressure handler gives up after [`qos::BACKPRESSURE_TIMEOUT`] and the caller cleans up
//! dead nodes and counts the drop.

pub mod args;
pub mod cadence;
pub mod health;
pub mod latency_log;
pub mod membership;
pub mod replay;
pub mod rpc;
pub mod sched;
pub mod sensors;

pub use health::Health;
pub use replay::{Pick, ReplaySettings, Replayed, replay, replay_node};

use std::fmt::Debug;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use padstream_messages::topics::{RunPrefix, Topic, qos};

use crate::membership::{Membership, Verdict};

/// Why a bus operation failed; each names the service.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// A name is not valid for iceoryx2.
    #[error("invalid name `{name}`: {reason}")]
    Name {
        /// The name.
        name: String,
        /// What iceoryx2 said.
        reason: String,
    },
    /// Creating the node, a service or a port failed.
    #[error("{what} `{name}`: {reason}")]
    Setup {
        /// Node, service, publisher or subscriber.
        what: &'static str,
        /// Its name.
        name: String,
        /// What iceoryx2 said.
        reason: String,
    },
    /// Sending failed (including a backpressure timeout: the message is dropped).
    #[error("send on `{service}`: {reason}")]
    Send {
        /// The service.
        service: String,
        /// What iceoryx2 said.
        reason: String,
    },
    /// Receiving failed.
    #[error("receive on `{service}`: {reason}")]
    Receive {
        /// The service.
        service: String,
        /// What iceoryx2 said.
        reason: String,
    },
    /// A stop signal came while waiting for peers.
    #[error("`{service}`: stopped by a signal while waiting for {role}")]
    Stopped {
        /// The service.
        service: String,
        /// What was waited for.
        role: &'static str,
    },
    /// The peers did not appear in time.
    #[error("`{service}`: {found} of {wanted} {role} after {waited:?}")]
    Timeout {
        /// The service.
        service: String,
        /// `publishers` or `subscribers`.
        role: &'static str,
        /// How many were there.
        found: usize,
        /// How many were wanted.
        wanted: usize,
        /// How long we waited.
        waited: Duration,
    },
}

pub(crate) fn setup<'a>(what: &'static str, name: &'a str) -> impl Fn(String) -> BusError + 'a {
    move |reason| BusError::Setup {
        what,
        name: name.to_string(),
        reason,
    }
}

/// A node's log: to stderr (stdout carries its counters line), filtered by `RUST_LOG`.
/// iceoryx2's own log keeps to errors (`IOX2_LOG_LEVEL` to change it): its warning that no
/// config file was found, the defaults being meant, opened every node's log.
pub fn init_logging() {
    use std::io::IsTerminal as _;
    // Colour only on a terminal: a redirected log is read by programs and people with less.
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    set_log_level_from_env_or(LogLevel::Error);
}

/// The iceoryx2 configuration of a run (`padstream_messages::topics::run_config`).
pub fn run_config(prefix: &RunPrefix) -> Result<Config, BusError> {
    padstream_messages::topics::run_config(prefix).map_err(|reason| BusError::Name {
        name: prefix.resource_prefix(),
        reason,
    })
}

pub use padstream_messages::topics::remove_run_resources;

/// A process's connection to the bus of one run.
pub struct Bus {
    pub(crate) node: Node<ipc::Service>,
    pub(crate) prefix: RunPrefix,
    /// The node's name: its subscribers carry it as their port name, so a blocked producer
    /// can say which consumer it waits on.
    name: String,
    health: Health,
    /// How long a send waits for a full subscriber.
    pub(crate) patience: Duration,
    /// Which ports on the run's services the run started.
    membership: std::sync::Arc<Membership>,
}

impl Debug for Bus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Bus({})", self.prefix)
    }
}

/// A lossless publisher of one topic. After each message it notifies the topic's
/// `<service>/data` event, so consumers can sleep in a [`WaitSet`] instead of polling.
pub struct Sender<T: Debug + ZeroCopySend + 'static> {
    service: PubSubFactory<ipc::Service, T, ()>,
    publisher: Publisher<ipc::Service, T, ()>,
    ready: Listener<ipc::Service>,
    data: Notifier<ipc::Service>,
    name: String,
    health: Health,
    /// Set by the backpressure handler: the port id of the subscriber a send waits on.
    stuck: std::sync::Arc<std::sync::Mutex<Option<u128>>>,
    /// The connected subscribers, for the handler to say whom it waits on.
    consumers: Consumers,
    /// Foreign subscribers the handler has dropped, not yet warned of.
    newly_dropped: std::sync::Arc<std::sync::Mutex<Vec<u128>>>,
    patience: Duration,
    membership: std::sync::Arc<Membership>,
}

/// A sender's subscribers: port id, port name (the consumer node's name), and whether the
/// run did not start it.
type Consumers = std::sync::Arc<std::sync::Mutex<Vec<(u128, String, bool)>>>;

/// A subscriber of one topic, with the listener of its `<service>/data` wake-ups.
pub struct Receiver<T: Debug + ZeroCopySend + 'static> {
    service: PubSubFactory<ipc::Service, T, ()>,
    subscriber: Subscriber<ipc::Service, T, ()>,
    ready: Notifier<ipc::Service>,
    data: Listener<ipc::Service>,
    name: String,
    membership: std::sync::Arc<Membership>,
    /// The publisher of the last message taken, known to be the run's: most messages come
    /// from it, and need no look-up.
    last_ours: std::cell::Cell<Option<u128>>,
    /// [`WAITS`] when the wake-ups were last consumed.
    cleared_at: std::cell::Cell<u64>,
}

/// How many times a [`WaitSet`] of this process has returned. A wake-up left pending while a
/// node polls without waiting costs nothing: the publishers skip their syscall while one is
/// pending, and the next wait returns at once, after which the receivers consume it. So a
/// receiver consumes its wake-ups only once after each wait, not on every pass (each consume
/// is one or two `recvfrom` calls, five receivers a pass for a filter node).
static WAITS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Sleeps a node until one of its receivers has data (or a timeout): the receivers are
/// attached with [`Receiver::attach`]. Polling with short sleeps instead would add the
/// sleep's overshoot (~100 µs) to every hop of the pipeline.
pub struct WaitSet(iceoryx2::waitset::WaitSet<ipc::Service>);

/// In [`WaitSet::wait_due`]'s poll, the wake-ups are looked at once in this many passes (the
/// other inputs', such as an end of stream, which `ready` does not cover).
const WAKEUP_POLL_EVERY: u32 = 8;

/// Keeps a receiver attached to a [`WaitSet`].
pub type WaitGuard<'w, 'a> = iceoryx2::waitset::WaitSetGuard<'w, 'a, ipc::Service>;

impl WaitSet {
    /// An empty wait set; signals are left to the process (so `kill` works).
    pub fn new() -> Result<WaitSet, BusError> {
        WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map(WaitSet)
            .map_err(|e| setup("waitset", "")(format!("{e:?}")))
    }

    /// Blocks until an attached receiver was notified or `timeout` passed (spurious wake-ups
    /// happen: the caller polls its receivers either way).
    pub fn wait(&self, timeout: Duration) -> Result<(), BusError> {
        let waited = self
            .0
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Stop, timeout);
        WAITS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        waited.map(|_| ()).map_err(|e| receive_error(&e))
    }

    /// As [`WaitSet::wait`], for a node that expects a message at `due` (its inputs'
    /// [`cadence::Cadence`]): sleeps only until `due.from`, then polls (`ready`, and the
    /// wake-ups) without sleeping until a message is there or `due.until` has passed, so that
    /// its CPU is running when the message is sent (see [`cadence`] for why); after that, or
    /// without a due time, it blocks as `wait` does. The caller polls its receivers either way.
    /// Returns whether a message or wake-up was already there when the poll began: it came
    /// during the sleep's last fraction of a ms, which no wake-up ends (epoll waits in whole
    /// ms), so the schedule is late ([`cadence::Cadence::late`]); a node that only learned from
    /// what it saw would otherwise keep sleeping past its messages, each seen late and
    /// confirming the late schedule.
    ///
    /// `ready` says whether the awaited message is queued (the receivers'
    /// [`Receiver::has_data`]): the poll reads the queues themselves, which hold a message
    /// before its sender has sent the wake-up, and looks at the wake-ups only every few passes.
    pub fn wait_due(
        &self,
        timeout: Duration,
        due: Option<cadence::Due>,
        ready: impl Fn() -> bool,
    ) -> Result<bool, BusError> {
        let Some(due) = due else {
            return self.wait(timeout).map(|()| false);
        };
        let now = latency_log::wall_ns();
        if now >= due.until {
            return self.wait(timeout).map(|()| false);
        }
        let before = Duration::from_nanos(u64::try_from(due.from - now).unwrap_or(0));
        if before >= timeout {
            return self.wait(timeout).map(|()| false);
        }
        // epoll waits in whole ms, rounded up: the sleep's last fraction of a ms is a plain
        // sleep (an early message waits for it; none comes before the schedule).
        let whole = Duration::from_millis(before.as_millis() as u64);
        if !whole.is_zero() && self.woken_within(whole)? {
            WAITS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            return Ok(false);
        }
        let rest = due.from - latency_log::wall_ns();
        let slept = rest > 0;
        if slept {
            std::thread::sleep(Duration::from_nanos(rest as u64));
        }
        // One wait for the receivers (`WAITS` counts it once), however many polls it takes.
        WAITS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let mut passes = 0u32;
        while latency_log::wall_ns() < due.until {
            // An epoll is a system call, a queue's look a few loads of shared memory.
            if ready()
                || (passes.is_multiple_of(WAKEUP_POLL_EVERY)
                    && self.woken_within(Duration::ZERO)?)
            {
                return Ok(slept && passes == 0);
            }
            passes += 1;
            // Lets a sender that shares this CPU run (the replay whose message is awaited).
            std::thread::yield_now();
        }
        self.wait(timeout).map(|()| false)
    }

    /// Whether an attached receiver was notified within `timeout` (whole ms; zero: only
    /// whether one is now), not counted in [`WAITS`].
    fn woken_within(&self, timeout: Duration) -> Result<bool, BusError> {
        let mut woken = false;
        self.0
            .wait_and_process_once_with_timeout(
                |_| {
                    woken = true;
                    CallbackProgression::Stop
                },
                timeout,
            )
            .map_err(|e| receive_error(&e))?;
        Ok(woken)
    }
}

fn receive_error(e: &impl Debug) -> BusError {
    BusError::Receive {
        service: "waitset".into(),
        reason: format!("{e:?}"),
    }
}

impl Bus {
    /// Joins the run `prefix` as node `name`. Signal handling is left to the caller (the
    /// services handle SIGTERM themselves, so `kill` works).
    pub fn join(prefix: &RunPrefix, name: &str) -> Result<Bus, BusError> {
        let cfg = run_config(prefix)?;
        let node_name = NodeName::new(name).map_err(|e| BusError::Name {
            name: name.to_string(),
            reason: format!("{e:?}"),
        })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| setup("node", name)(format!("{e:?}")))?;
        Ok(Bus {
            node,
            prefix: prefix.clone(),
            name: name.to_string(),
            health: Health::idle(),
            patience: qos::BACKPRESSURE_TIMEOUT,
            membership: std::sync::Arc::new(Membership::of_this_process(name)),
        })
    }

    /// Reports this node's health through `health`, and makes its sends wait at most
    /// `patience` for a full subscriber (the run's stall timeout): set before the ports are
    /// made.
    pub fn supervised(mut self, health: Health, patience: Duration) -> Bus {
        self.health = health;
        self.patience = patience;
        self
    }

    /// The node's health reports.
    pub fn health(&self) -> &Health {
        &self.health
    }

    fn service<T: Debug + ZeroCopySend + 'static>(
        &self,
        topic: Topic,
        buffer: usize,
    ) -> Result<(PubSubFactory<ipc::Service, T, ()>, String), BusError> {
        let name = self.prefix.service(topic);
        let service_name = ServiceName::new(&name).map_err(|e| BusError::Name {
            name: name.clone(),
            reason: format!("{e:?}"),
        })?;
        let service = self
            .node
            .service_builder(&service_name)
            .publish_subscribe::<T>()
            .enable_safe_overflow(qos::SAFE_OVERFLOW)
            .subscriber_max_buffer_size(buffer)
            .history_size(qos::HISTORY)
            .subscriber_max_borrowed_samples(qos::MAX_BORROWED)
            .max_subscribers(qos::MAX_SUBSCRIBERS)
            .max_publishers(qos::MAX_PUBLISHERS)
            .open_or_create()
            .map_err(|e| setup("service", &name)(format!("{e:?}")))?;
        Ok((service, name))
    }

    /// The event service `<service>/ready` on which subscribers announce that they are
    /// connected: `number_of_subscribers` counts subscribers that exist, not ones that are
    /// connected, and a publisher that sends before a subscriber connected loses data for it
    /// once the queue is full (we saw it: the lossless test hung in 4 of 6 runs without this).
    fn ready_service(
        &self,
        name: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, BusError> {
        self.event_service(&format!("{name}/ready"))
    }

    fn event_service(
        &self,
        ready: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, BusError> {
        let ready = ready.to_string();
        let service_name = ServiceName::new(&ready).map_err(|e| BusError::Name {
            name: ready.clone(),
            reason: format!("{e:?}"),
        })?;
        self.node
            .service_builder(&service_name)
            .event()
            .open_or_create()
            .map_err(|e| setup("event service", &ready)(format!("{e:?}")))
    }

    /// A lossless publisher of `topic`: it blocks on a full subscriber, for at most the bus's
    /// patience ([`qos::BACKPRESSURE_TIMEOUT`] unless [`Bus::supervised`]), and says so in
    /// the node's health meanwhile.
    pub fn sender<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: Topic,
        buffer: usize,
    ) -> Result<Sender<T>, BusError> {
        let (service, name) = self.service::<T>(topic, buffer)?;
        // The listener exists before the publisher, so a subscriber that saw the publisher can
        // always reach it.
        let ready = self
            .ready_service(&name)?
            .listener_builder()
            .create()
            .map_err(|e| setup("listener", &name)(format!("{e:?}")))?;
        let stuck = std::sync::Arc::new(std::sync::Mutex::new(None));
        let consumers: Consumers = std::sync::Arc::default();
        let newly_dropped = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let (health, patience, on) = (self.health.clone(), self.patience, name.clone());
        let (waiting_on, known, gone) = (stuck.clone(), consumers.clone(), newly_dropped.clone());
        let checks = self.membership.checks();
        // Foreign subscribers dropped for good: they get nothing more, without waiting.
        let dropped = std::sync::Mutex::new(Vec::<u128>::new());
        let publisher = service
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(move |info: &BackpressureInfo| {
                let id = info.receiver_port_id;
                if dropped.lock().is_ok_and(|d| d.contains(&id)) {
                    return BackpressureAction::DiscardData;
                }
                let (consumer, foreign) = known
                    .lock()
                    .ok()
                    .and_then(|k| k.iter().find(|c| c.0 == id).map(|c| (c.1.clone(), c.2)))
                    // A subscriber that was not there when the run's had all connected is
                    // none of the run's.
                    .unwrap_or_else(|| ("?".to_string(), checks));
                if let Ok(mut s) = waiting_on.lock()
                    && s.is_none()
                {
                    *s = Some(id);
                    health.blocked(Some((&on, &consumer)), foreign);
                }
                match (info.elapsed_time > patience, foreign) {
                    (false, _) => BackpressureAction::Retry,
                    // A foreign subscriber that takes nothing must not end the run.
                    (true, true) => {
                        if let Ok(mut d) = dropped.lock() {
                            d.push(id);
                        }
                        if let Ok(mut g) = gone.lock() {
                            g.push(id);
                        }
                        BackpressureAction::DiscardData
                    }
                    (true, false) => BackpressureAction::DiscardDataAndFail,
                }
            })
            .create()
            .map_err(|e| setup("publisher", &name)(format!("{e:?}")))?;
        let data = self
            .event_service(&format!("{name}/data"))?
            .notifier_builder()
            .create()
            .map_err(|e| setup("notifier", &name)(format!("{e:?}")))?;
        Ok(Sender {
            service,
            publisher,
            ready,
            data,
            name,
            health: self.health.clone(),
            stuck,
            consumers,
            newly_dropped,
            patience: self.patience,
            membership: self.membership.clone(),
        })
    }

    /// A subscriber of `topic` with a queue of `buffer` messages.
    pub fn receiver<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: Topic,
        buffer: usize,
    ) -> Result<Receiver<T>, BusError> {
        let (service, name) = self.service::<T>(topic, buffer)?;
        let port =
            iceoryx2::port::port_name::PortName::new(&self.name).map_err(|e| BusError::Name {
                name: self.name.clone(),
                reason: format!("{e:?}"),
            })?;
        let subscriber = service
            .subscriber_builder()
            .name(&port)
            .buffer_size(buffer)
            .create()
            .map_err(|e| setup("subscriber", &name)(format!("{e:?}")))?;
        let ready = self
            .ready_service(&name)?
            .notifier_builder()
            .create()
            .map_err(|e| setup("notifier", &name)(format!("{e:?}")))?;
        let data = self
            .event_service(&format!("{name}/data"))?
            .listener_builder()
            .create()
            .map_err(|e| setup("listener", &name)(format!("{e:?}")))?;
        Ok(Receiver {
            service,
            subscriber,
            ready,
            data,
            name,
            membership: self.membership.clone(),
            last_ours: std::cell::Cell::new(None),
            cleared_at: std::cell::Cell::new(u64::MAX),
        })
    }

    /// Removes the resources of dead nodes of this run.
    pub fn cleanup_dead_nodes(&self) {
        let _ = self.node.try_cleanup_dead_nodes();
    }
}

pub(crate) fn wait_until(
    count: impl Fn() -> usize,
    wanted: usize,
    timeout: Duration,
    service: &str,
    role: &'static str,
) -> Result<(), BusError> {
    let start = Instant::now();
    loop {
        let found = count();
        if found >= wanted {
            return Ok(());
        }
        if args::stopping() {
            return Err(BusError::Stopped {
                service: service.to_string(),
                role,
            });
        }
        if start.elapsed() > timeout {
            return Err(BusError::Timeout {
                service: service.to_string(),
                role,
                found,
                wanted,
                waited: start.elapsed(),
            });
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Sender<T> {
    /// Waits until `n` subscribers have announced that they are connected (consumers start
    /// first; without this the start of the stream would be lost).
    pub fn wait_for_subscribers(&self, n: usize, timeout: Duration) -> Result<(), BusError> {
        let announced = std::cell::Cell::new(0usize);
        // Announcements alone could be a foreign subscriber's: the run's own must be there.
        wait_until(
            || {
                if let Ok(k) = self.ready.try_wait(|_| {}) {
                    announced.set(announced.get() + k as usize);
                }
                if announced.get() < n {
                    return announced.get();
                }
                self.classify_subscribers()
            },
            n,
            timeout,
            &self.name,
            "connected subscribers of the run",
        )?;
        self.publisher
            .update_connections()
            .map_err(|e| BusError::Send {
                service: self.name.clone(),
                reason: format!("{e:?}"),
            })?;
        self.classify_subscribers();
        Ok(())
    }

    /// Decides on every subscriber now attached and records them for the backpressure
    /// handler; returns how many are the run's.
    fn classify_subscribers(&self) -> usize {
        let mut found = Vec::new();
        self.service.dynamic_config().list_subscribers(|d| {
            let name = d.subscriber_name.to_string();
            let id = d.subscriber_id.value();
            let v = self
                .membership
                .decide(id, &name, &d.node_id, &self.name, "subscriber");
            found.push((id, name, v != Verdict::Ours));
            CallbackProgression::Continue
        });
        let ours = found.iter().filter(|c| !c.2).count();
        if let Ok(mut k) = self.consumers.lock() {
            *k = found;
        }
        ours
    }

    /// Sends `msg` to every subscriber, blocking while one is full (at most the bus's
    /// patience: then the message is lost for that subscriber and the error names it).
    pub fn send(&self, msg: T) -> Result<usize, BusError> {
        let sent = self.publisher.send_copy(msg);
        let stuck = self.stuck.lock().ok().and_then(|mut s| s.take());
        if stuck.is_some() {
            self.health.blocked(None, false);
        }
        let dropped: Vec<u128> = self
            .newly_dropped
            .lock()
            .map(|mut d| std::mem::take(&mut *d))
            .unwrap_or_default();
        for port in dropped {
            tracing::warn!(
                service = %self.name,
                "dropped subscriber `{}`, which this run did not start: it took nothing for \
                 {:?}; it gets no more of this topic",
                self.subscriber_name(port).escape_debug(),
                self.patience
            );
        }
        let delivered = sent.map_err(|e| BusError::Send {
            service: self.name.clone(),
            reason: match stuck {
                Some(port) => format!(
                    "{e:?}: subscriber `{}` took nothing for {:?}",
                    self.subscriber_name(port),
                    self.patience
                ),
                None => format!("{e:?}"),
            },
        })?;
        // A lost wake-up only delays a consumer until its wait times out; the data is queued.
        let _ = self.data.notify();
        Ok(delivered)
    }

    /// The service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The port name (its node's name) of the subscriber with port id `port`.
    fn subscriber_name(&self, port: u128) -> String {
        let mut name = format!("port {port:x}");
        self.service.dynamic_config().list_subscribers(|d| {
            if d.subscriber_id.value() == port {
                name = d.subscriber_name.to_string();
                CallbackProgression::Stop
            } else {
                CallbackProgression::Continue
            }
        });
        name
    }

    /// Subscribers attached now (connected or not).
    pub fn subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Receiver<T> {
    /// Waits until `n` publishers of the run are attached, connects to them, and tells them so.
    pub fn wait_for_publishers(&self, n: usize, timeout: Duration) -> Result<(), BusError> {
        wait_until(
            || self.classify_publishers(),
            n,
            timeout,
            &self.name,
            "publishers of the run",
        )?;
        self.connect()?;
        self.ready.notify().map_err(|e| BusError::Receive {
            service: self.name.clone(),
            reason: format!("announcing readiness: {e:?}"),
        })?;
        Ok(())
    }

    /// Decides on every publisher now attached; returns how many are the run's.
    fn classify_publishers(&self) -> usize {
        self.membership.ours_among(&self.name, "publisher", |each| {
            self.service.dynamic_config().list_publishers(|d| {
                each(
                    d.publisher_id.value(),
                    d.publisher_name.to_string(),
                    &d.node_id,
                );
                CallbackProgression::Continue
            })
        })
    }

    /// Connects to publishers that appeared since the last call.
    pub fn connect(&self) -> Result<(), BusError> {
        self.subscriber
            .update_connections()
            .map_err(|e| BusError::Receive {
                service: self.name.clone(),
                reason: format!("{e:?}"),
            })?;
        self.classify_publishers();
        Ok(())
    }

    /// Whether the publisher `port` of a message taken is the run's.
    fn is_the_runs(&self, port: u128) -> bool {
        if self.last_ours.get() == Some(port) {
            return true;
        }
        let verdict = match self.membership.known(port) {
            Some(v) => v,
            None => {
                self.classify_publishers();
                self.membership.known(port).unwrap_or_else(|| {
                    // Gone before it could be checked; the run's own were all checked when
                    // they connected.
                    let v = Verdict::Foreign("a publisher that left before it was checked".into());
                    self.membership.remember(port, v.clone());
                    tracing::warn!(
                        service = %self.name,
                        "rejecting the messages of publisher {port:x}, which left before it \
                         could be checked and is none of this run's"
                    );
                    v
                })
            }
        };
        let ours = verdict == Verdict::Ours;
        if ours {
            self.last_ours.set(Some(port));
        }
        ours
    }

    /// Attaches this receiver's wake-ups to `ws`; it stays attached while the guard lives.
    pub fn attach<'w, 'a>(&'a self, ws: &'w WaitSet) -> Result<WaitGuard<'w, 'a>, BusError> {
        ws.0.attach_notification(&self.data)
            .map_err(|e| setup("waitset attachment", &self.name)(format!("{e:?}")))
    }

    /// Consumes the pending wake-ups, if a [`WaitSet`] of this process has returned since
    /// this receiver last did ([`WAITS`]); returns whether it did. Call it before draining
    /// the queue: a message sent after that notifies again, so no wake-up is lost, and a
    /// listener left readable makes at most one wait return at once, not a busy loop. A node
    /// on the quicklook's path may drain and publish first and clear after, as long as it
    /// drains again before its next wait when this returns `true` (each consume is a
    /// `recvfrom` or two: not on the path of a message already there).
    pub fn clear_wakeups(&self) -> bool {
        let waits = WAITS.load(std::sync::atomic::Ordering::Relaxed);
        let stale = self.cleared_at.replace(waits) != waits;
        if stale {
            let _ = self.data.try_wait(|_| {});
        }
        stale
    }

    /// Whether a message is queued (one of a publisher the run did not start included:
    /// [`Receiver::try_receive`] rejects it). For a poll; an error reads as none.
    pub fn has_data(&self) -> bool {
        self.subscriber.has_samples().unwrap_or(false)
    }

    /// The next message, if one is queued.
    /// A message of a publisher the run did not start is rejected here, counted
    /// ([`membership::foreign_counts`]) and never returned.
    pub fn try_receive(&self) -> Result<Option<T>, BusError> {
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    if self.is_the_runs(sample.header().publisher_id().value()) {
                        return Ok(Some(*sample.payload()));
                    }
                    membership::count_rejected();
                }
                Ok(None) => return Ok(None),
                Err(e) => {
                    return Err(BusError::Receive {
                        service: self.name.clone(),
                        reason: format!("{e:?}"),
                    });
                }
            }
        }
    }

    /// The service name.
    pub fn name(&self) -> &str {
        &self.name
    }
}

/// A node's counters, printed by every service as one JSON line on stdout at its end (the
/// launcher's counter table reads them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NodeCounters {
    /// Messages received.
    pub received: u64,
    /// Messages rejected by validation.
    pub rejected: u64,
    /// Messages dropped (backpressure timeouts).
    pub dropped: u64,
    /// Messages published.
    pub published: u64,
}

impl NodeCounters {
    /// The JSON line `{"node": …, "received": …, …}`, with what this process saw of ports
    /// the run did not start: `foreign_ports`, and `foreign_rejected` messages of theirs.
    pub fn json_line(&self, node: &str) -> String {
        self.json_line_with(node, &[])
    }

    /// [`Self::json_line`] with a node's own counters added (`extra`: name, count; names are
    /// the node's own, plain identifiers).
    pub fn json_line_with(&self, node: &str, extra: &[(&str, u64)]) -> String {
        let (ports, rejected) = membership::foreign_counts();
        let mut own = String::new();
        for (name, count) in extra {
            own.push_str(&format!(",\"{name}\":{count}"));
        }
        format!(
            "{{\"node\":\"{node}\",\"received\":{},\"rejected\":{},\"dropped\":{},\"published\":{},\
             \"foreign_ports\":{ports},\"foreign_rejected\":{rejected}{own}}}",
            self.received, self.rejected, self.dropped, self.published
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use padstream_messages::wire::GyroSample;

    fn prefix(tag: &str) -> RunPrefix {
        RunPrefix::new(&format!("t{}{tag}", std::process::id())).unwrap()
    }

    fn remove_shm(prefix: &RunPrefix) {
        remove_run_resources(prefix);
        let start = format!("ps_{prefix}_");
        let left = std::fs::read_dir("/dev/shm")
            .map(|d| {
                d.flatten()
                    .filter(|e| e.file_name().to_string_lossy().starts_with(&start))
                    .count()
            })
            .unwrap_or(0);
        assert_eq!(left, 0, "shared memory of {prefix} left behind");
    }

    /// A port whose node this process made belongs to a run launched by this process's
    /// parent, and to no run launched by another process; without a launcher everything does.
    #[test]
    fn a_port_belongs_to_the_run_of_its_process_launcher() {
        let p = prefix("member");
        {
            let bus = Bus::join(&p, "member").unwrap();
            let id = bus.node.id();
            let ours = Membership::with_launcher(Some(std::os::unix::process::parent_id()));
            assert_eq!(ours.decide(1, "x", id, "svc", "publisher"), Verdict::Ours);
            let theirs = Membership::with_launcher(Some(1));
            assert!(matches!(
                theirs.decide(2, "x", id, "svc", "subscriber"),
                Verdict::Foreign(who) if who.starts_with(&format!("pid {}", std::process::id()))
            ));
            // Decided once: the verdict is remembered by port.
            assert!(matches!(theirs.known(2), Some(Verdict::Foreign(_))));
            assert_eq!(theirs.known(3), None);
            assert_eq!(
                Membership::with_launcher(None).known(3),
                Some(Verdict::Ours)
            );
        }
        remove_shm(&p);
    }

    /// A slow subscriber on a small queue gets every message, in order: the publisher blocks.
    #[test]
    fn lossless_in_order_with_a_slow_subscriber() {
        let p = prefix("loss");
        let n = 2000u64;
        let sub_prefix = p.clone();
        let consumer = std::thread::spawn(move || -> Result<Vec<u64>, BusError> {
            let bus = Bus::join(&sub_prefix, "consumer")?;
            let rx = bus.receiver::<GyroSample>(Topic::Gyro, 16)?;
            rx.wait_for_publishers(1, Duration::from_secs(10))?;
            let mut got = Vec::new();
            while got.len() < n as usize {
                match rx.try_receive()? {
                    Some(m) => {
                        got.push(m.seq);
                        if got.len() % 100 == 0 {
                            std::thread::sleep(Duration::from_millis(2));
                        }
                    }
                    None => std::thread::sleep(Duration::from_micros(50)),
                }
            }
            Ok(got)
        });
        let bus = Bus::join(&p, "producer").unwrap();
        let tx = bus.sender::<GyroSample>(Topic::Gyro, 16).unwrap();
        tx.wait_for_subscribers(1, Duration::from_secs(10)).unwrap();
        for seq in 0..n {
            let delivered = tx
                .send(GyroSample {
                    seq,
                    interval_ns: 1,
                    ..GyroSample::default()
                })
                .unwrap();
            assert_eq!(delivered, 1);
        }
        let got = consumer.join().unwrap().unwrap();
        assert_eq!(got, (0..n).collect::<Vec<_>>());
        drop(tx);
        drop(bus);
        remove_shm(&p);
    }

    /// A send that waits longer than its patience on a subscriber that takes nothing gives up,
    /// and its error names that subscriber's node.
    #[test]
    fn a_blocked_send_names_the_stuck_consumer() {
        let p = prefix("stuck");
        let producer = Bus::join(&p, "producer")
            .unwrap()
            .supervised(Health::idle(), Duration::from_millis(200));
        let tx = producer.sender::<GyroSample>(Topic::Gyro, 4).unwrap();
        let consumer = Bus::join(&p, "slow-consumer").unwrap();
        let rx = consumer.receiver::<GyroSample>(Topic::Gyro, 4).unwrap();
        rx.wait_for_publishers(1, Duration::from_secs(10)).unwrap();
        tx.wait_for_subscribers(1, Duration::from_secs(10)).unwrap();
        let sample = |seq| GyroSample {
            seq,
            interval_ns: 1,
            ..GyroSample::default()
        };
        for seq in 0..4 {
            tx.send(sample(seq)).unwrap();
        }
        let started = Instant::now();
        let e = tx.send(sample(4)).unwrap_err().to_string();
        assert!(
            started.elapsed() >= Duration::from_millis(200),
            "gave up early"
        );
        assert!(e.contains("subscriber `slow-consumer` took nothing"), "{e}");
        drop((tx, rx, producer, consumer));
        remove_shm(&p);
    }

    /// A receiver consumes its wake-ups once after each wait: one that came during busy
    /// passes stays pending (so its publisher skips the syscall of the next) and wakes the next
    /// wait at once; once consumed, the wait after it sleeps its whole timeout (no spinning);
    /// and a message sent then wakes it at once (nothing lost). "At once" is well inside a
    /// 10 s timeout. Then the same for [`WaitSet::wait_due`] ([`wait_due_wakes_and_blocks`]).
    /// No other test of this binary waits on a [`WaitSet`] ([`WAITS`] is per process).
    #[test]
    fn wakeups_are_consumed_once_after_each_wait() {
        let p = prefix("wake");
        let producer = Bus::join(&p, "producer").unwrap();
        let tx = producer.sender::<GyroSample>(Topic::Gyro, 16).unwrap();
        let consumer = Bus::join(&p, "consumer").unwrap();
        let rx = consumer.receiver::<GyroSample>(Topic::Gyro, 16).unwrap();
        rx.wait_for_publishers(1, Duration::from_secs(10)).unwrap();
        tx.wait_for_subscribers(1, Duration::from_secs(10)).unwrap();
        let ws = WaitSet::new().unwrap();
        let _guard = rx.attach(&ws).unwrap();
        let sample = |seq| GyroSample {
            seq,
            interval_ns: 1,
            ..GyroSample::default()
        };
        let (long, short) = (Duration::from_secs(10), Duration::from_millis(200));
        let waited = |timeout| {
            let started = Instant::now();
            ws.wait(timeout).unwrap();
            started.elapsed()
        };
        rx.clear_wakeups();
        for seq in 0..3 {
            // A busy pass takes a message that came after its clear; the next pass finds none.
            tx.send(sample(seq)).unwrap();
            assert_eq!(rx.try_receive().unwrap().map(|m| m.seq), Some(seq));
            rx.clear_wakeups();
            assert_eq!(rx.try_receive().unwrap(), None);
            assert!(
                waited(long) < long / 2,
                "consumed without a wait in between"
            );
            rx.clear_wakeups();
            assert!(
                waited(short) >= short,
                "the wait spins on a consumed wake-up"
            );
            rx.clear_wakeups();
        }
        tx.send(sample(3)).unwrap();
        assert!(waited(long) < long / 2, "a wake-up was lost");
        rx.clear_wakeups();
        assert_eq!(rx.try_receive().unwrap().map(|m| m.seq), Some(3));
        wait_due_wakes_and_blocks(&p, &ws, &tx, &rx);
        drop(_guard);
        drop((ws, tx, rx, producer, consumer));
        remove_shm(&p);
    }

    /// A wait for a due message ends on a wake-up in its sleep (saying the schedule is on
    /// time) and in its poll; one pending when a sub-ms sleep ends says the schedule is late;
    /// the poll finds a queued message whose wake-up is gone; with nothing sent it polls to
    /// the window's end and then blocks its whole timeout. The margins (seconds against ms)
    /// make none of it a matter of speed.
    fn wait_due_wakes_and_blocks(
        p: &RunPrefix,
        ws: &WaitSet,
        tx: &Sender<GyroSample>,
        rx: &Receiver<GyroSample>,
    ) {
        let sample = |seq| GyroSample {
            seq,
            interval_ns: 1,
            ..GyroSample::default()
        };
        let window = |from_ms: i64, until_ms: i64| {
            let now = latency_log::wall_ns();
            Some(cadence::Due {
                from: now + from_ms * 1_000_000,
                at: now + from_ms * 1_000_000,
                until: now + until_ms * 1_000_000,
            })
        };
        let long = Duration::from_secs(10);
        let received = |seq| {
            rx.clear_wakeups();
            assert_eq!(rx.try_receive().unwrap().map(|m| m.seq), Some(seq));
        };
        // Sent before a wait whose poll starts in 5 s: the sleep ends on it.
        tx.send(sample(10)).unwrap();
        let started = Instant::now();
        assert!(
            !ws.wait_due(long, window(5000, 6000), || rx.has_data())
                .unwrap(),
            "on time"
        );
        assert!(
            started.elapsed() < Duration::from_millis(2500),
            "slept through it"
        );
        received(10);
        // Sent before a wait whose poll starts in 0.3 ms: found when the poll starts.
        tx.send(sample(11)).unwrap();
        let due = latency_log::wall_ns() + 300_000;
        let late = Some(cadence::Due {
            from: due,
            at: due,
            until: due + 1_000_000_000,
        });
        assert!(
            ws.wait_due(long, late, || rx.has_data()).unwrap(),
            "the schedule is late"
        );
        received(11);
        // Sent 50 ms into a 5 s poll, by a second producer (ports stay on their thread).
        let prefix = p.clone();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<()>();
        let sender = std::thread::spawn(move || -> Result<usize, BusError> {
            let bus = Bus::join(&prefix, "second-producer")?;
            let tx = bus.sender::<GyroSample>(Topic::Gyro, 16)?;
            tx.wait_for_subscribers(1, Duration::from_secs(10))?;
            let _ = ready_rx.recv();
            std::thread::sleep(Duration::from_millis(50));
            tx.send(GyroSample {
                seq: 12,
                interval_ns: 1,
                ..GyroSample::default()
            })
        });
        rx.wait_for_publishers(2, long).unwrap();
        let _ = ready_tx.send(());
        let started = Instant::now();
        let late = ws
            .wait_due(long, window(0, 5000), || rx.has_data())
            .unwrap();
        assert!(!late, "came during the poll");
        assert!(
            started.elapsed() < Duration::from_millis(2500),
            "missed in the poll"
        );
        assert_eq!(sender.join().unwrap().unwrap(), 1);
        received(12);
        // Queued with its wake-up already consumed: the poll finds it in the queue itself.
        tx.send(sample(13)).unwrap();
        let _ = rx.data.try_wait(|_| {});
        let started = Instant::now();
        assert!(
            !ws.wait_due(long, window(0, 5000), || rx.has_data())
                .unwrap()
        );
        assert!(
            started.elapsed() < Duration::from_millis(2500),
            "the queue was not polled"
        );
        received(13);
        // Nothing sent: the poll ends with its window, then the wait blocks.
        let short = Duration::from_millis(200);
        let started = Instant::now();
        assert!(!ws.wait_due(short, window(0, 20), || rx.has_data()).unwrap());
        assert!(started.elapsed() >= short, "no block after the poll");
        rx.clear_wakeups();
        assert_eq!(rx.try_receive().unwrap(), None);
    }

    /// Two runs with different prefixes on the same topic do not see each other.
    #[test]
    fn runs_are_isolated_by_prefix() {
        let (a, b) = (prefix("a"), prefix("b"));
        let bus_a = Bus::join(&a, "a").unwrap();
        let bus_b = Bus::join(&b, "b").unwrap();
        let rx_b = bus_b.receiver::<GyroSample>(Topic::Gyro, 16).unwrap();
        let tx_a = bus_a.sender::<GyroSample>(Topic::Gyro, 16).unwrap();
        assert!(
            tx_a.wait_for_subscribers(1, Duration::from_millis(100))
                .is_err(),
            "run a saw run b's subscriber"
        );
        assert_eq!(tx_a.send(GyroSample::default()).unwrap(), 0);
        rx_b.connect().unwrap();
        assert_eq!(rx_b.try_receive().unwrap(), None);
        drop((tx_a, rx_b, bus_a, bus_b));
        remove_shm(&a);
        remove_shm(&b);
    }
}
