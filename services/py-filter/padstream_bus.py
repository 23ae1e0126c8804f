"""padstream's bus contract (messages/README.md) for Python plug-in filters, on iceoryx2's own
Python binding (0.10). It does everything of "What a plug-in filter must do" but the estimator:

    import padstream_bus as pb

    class MyFilter:
        def update(self, q, sigma): ...       # a valid star frame at the filter's time
        def propagate(self, rate, dt): ...    # over dt s at the measured body rate
        def estimate(self, t_ns, rate): ...   # -> pb.Estimate, or None without an attitude

    node = pb.FilterNode("my-filter")         # parses the launcher's arguments
    node.run(MyFilter(node.tuning()))         # returns when the streams have ended

Conventions (the contract's): mission time is int ns since the run's epoch (TAI); quaternions
are [x, y, z, w], scalar last, unit norm, A(q) maps inertial (J2000) to body coordinates; body
axes x = roll, y = pitch, z = yaw; SI units (rad, rad/s, s). The merge by mission time, the
flags and the validation are padstream's (src/estimators/events.rs StreamMerger,
services/ekf filter_node.rs, messages/src/wire.rs `validate`).
"""

import argparse, collections, ctypes, dataclasses, json, math, os, sys, threading, time, tomllib
from typing import NamedTuple, Optional

import iceoryx2 as iox2
import numpy as np

# --- Messages (messages/src/wire.rs) -------------------------------------------------------------
i64, u64, u32, u16, u8, f64 = (ctypes.c_int64, ctypes.c_uint64, ctypes.c_uint32, ctypes.c_uint16,
                               ctypes.c_uint8, ctypes.c_double)


def wire(name, size, fields):
    """A #[repr(C)] message with its versioned type name `padstream/<name>/v1`: iceoryx2 connects
    a port only to ports of the same type name, size and alignment (the binding reads
    `type_name()`)."""
    cls = type(name, (ctypes.Structure,), {"_fields_": fields,
                                           "type_name": staticmethod(lambda: f"padstream/{name}/v1")})
    assert ctypes.sizeof(cls) == size and ctypes.alignment(cls) == 8, name
    return cls


# One gyro sample: the angle increment (rad, body axes) over [time_ns, time_ns + interval_ns).
GyroSample = wire("GyroSample", 56, [("time_ns", i64), ("seq", u64), ("interval_ns", i64),
                                     ("angle_increment_rad", f64 * 3), ("status", u8), ("_reserved", u8 * 7)])
# One star-tracker frame: attitude quaternion and 1-sigma (rad, about body x, y, z); status 0 =
# valid, 1-3 = blind (no_stars, sun, moon) with zeros in the attitude fields.
StarFrame = wire("StarFrame", 80, [("time_ns", i64), ("seq", u64), ("quaternion", f64 * 4),
                                   ("sigma_rad", f64 * 3), ("star_count", u16), ("status", u8),
                                   ("_reserved", u8 * 5)])
# A filter's estimate at one gyro epoch: attitude, corrected rate and bias (rad/s), calibration,
# attitude 1-sigma (rad), flags (COASTED, STAR_UPDATE) and filter_id.
AttitudeEstimate = wire("AttitudeEstimate", 200, [
    ("time_ns", i64), ("seq", u64), ("quaternion", f64 * 4), ("rate_rad_s", f64 * 3),
    ("bias_rad_s", f64 * 3), ("scale_factor", f64 * 3), ("misalignment", f64 * 6), ("sigma_rad", f64 * 3),
    ("flags", u32), ("filter_id", u8), ("_reserved", u8 * 3)])
# A promise: every message of the stream stamped before time_ns has been sent.
Watermark = wire("Watermark", 16, [("time_ns", i64), ("seq", u64)])
# After a stream's last message: how many were sent, the last seq and time.
EndOfStream = wire("EndOfStream", 24, [("messages", u64), ("last_seq", u64), ("last_time_ns", i64)])
# A node's counters, on <prefix>/health every 250 ms; watermark_ns = progress in mission time.
NodeHealth = wire("NodeHealth", 80, [("seq", u64), ("received", u64), ("rejected", u64), ("dropped", u64),
                                     ("published", u64), ("watermark_ns", i64), ("node", u8 * 32)])

GYRO_BUFFER, STAR_BUFFER, ATTITUDE_BUFFER, EVENT_BUFFER = 1024, 256, 1024, 64   # topics::qos
MAX_SUBSCRIBERS, MAX_PUBLISHERS, MAX_HEALTH_PUBLISHERS, MAX_BORROWED = 8, 2, 16, 4
FILTER_ID_EXTERNAL, COASTED, STAR_UPDATE = 128, 1, 2   # filter_id::EXTERNAL, estimate flags
GYRO_STATUSES, STAR_VALID, STAR_STATUSES = (0, 1), 0, (0, 1, 2, 3)
NORM_TOLERANCE, EPS = 1e-9, sys.float_info.epsilon
PREFIX_CHARS = set("abcdefghijklmnopqrstuvwxyz0123456789-_")
HEARTBEAT_S, IDLE_WAIT = 0.25, iox2.Duration.from_millis(10)

PROGRAM = "padstream_bus"   # the name on stderr lines and errors (FilterNode sets it)
OUT = threading.Lock()      # stdout carries health lines (heartbeat thread) and the counters line


def say(line):
    """One line on stdout (health and counters lines are read by the launcher)."""
    with OUT:
        sys.stdout.write(line + "\n")
        sys.stdout.flush()


def log(*what):
    """A diagnostic on stderr."""
    print(f"{PROGRAM}:", *what, file=sys.stderr, flush=True)


def fail(why):
    return SystemExit(f"{PROGRAM}: {why}")


def canonical(q):
    """The same rotation with w >= 0 (the contract's sign)."""
    return tuple(-c for c in q) if q[3] < 0.0 else tuple(q)


# --- Run settings ---------------------------------------------------------------------------------
TUNING_KEYS = {"noise", "scale_factor_walk", "misalignment_walk", "initial_bias_sigma",
               "initial_calibration_sigma", "initial_attitude_sigma"}
NOISE_KEYS = {"angle_white_noise", "angle_random_walk", "rate_random_walk"}


@dataclasses.dataclass(frozen=True)
class Tuning:
    """The run's filter tuning (padstream's FilterTuning, summary.json's `tuning.values`), SI:
    gyro noise Q (rad), N (rad/s^½), K (rad/s^{3/2}); walks of scale factor and misalignment
    (s^-½); initial 1-sigma of bias (rad/s), calibration (1) and attitude (rad, None: the first
    star frame's). A value the file does not give is None; `need` insists on it."""
    path: str
    angle_white_noise: Optional[float] = None
    angle_random_walk: Optional[float] = None
    rate_random_walk: Optional[float] = None
    scale_factor_walk: Optional[float] = None
    misalignment_walk: Optional[float] = None
    initial_bias_sigma: Optional[float] = None
    initial_calibration_sigma: Optional[float] = None
    initial_attitude_sigma: Optional[float] = None

    def need(self, *names):
        """The named values, which must be given (exits naming the first that is not)."""
        for n in names:
            if getattr(self, n) is None:
                raise fail(f"{self.path}: `{n}` must be a finite number >= 0 (is None)")
        return tuple(getattr(self, n) for n in names)


def load_tuning(path):
    """Reads a tuning file (JSON, as the launcher writes for `--tuning`): unknown keys and values
    that are not finite numbers >= 0 are refused."""
    if path is None:
        raise fail("no --tuning FILE: it needs the run's filter tuning (a JSON object, "
                   "summary.json's tuning.values), which the launcher passes to filter nodes")
    with open(path) as f:
        t = json.load(f)
    noise = t.get("noise") if isinstance(t, dict) else None
    if not isinstance(noise, dict) or set(t) - TUNING_KEYS or set(noise) - NOISE_KEYS:
        raise fail(f"{path}: not a tuning object (keys {sorted(TUNING_KEYS)}, noise keys {sorted(NOISE_KEYS)})")
    values = {k: v for k, v in {**t, **noise}.items() if k != "noise" and v is not None}
    for k, v in values.items():
        if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
            raise fail(f"{path}: `{k}` must be a finite number >= 0 (is {v!r})")
    return Tuning(path=path, **{k: float(v) for k, v in values.items()})


def die_with_launcher():
    """As padstream's nodes: SIGTERM when the launcher dies, and no start if it is gone already."""
    expected = os.environ.get("PADSTREAM_LAUNCHER_PID")
    if expected is None:
        return
    ctypes.CDLL(None, use_errno=True).prctl(1, 15)   # PR_SET_PDEATHSIG, SIGTERM
    if expected.strip() != str(os.getppid()):
        raise fail(f"the launcher (pid {expected}) is gone: not starting")


def parent_of(pid):
    """The parent pid, from /proc/<pid>/stat (after the command name, which may hold ')')."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return None


def wait_until(ready, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while not ready():
        if time.monotonic() > deadline:
            raise fail(f"{what} did not appear within {timeout_s} s")
        time.sleep(0.002)


# --- Ports (services/bus) -------------------------------------------------------------------------
class Bus:
    """This process's node on the run's bus. The run's iceoryx2 config is the default one with
    global prefix `ps_<prefix>_` (topics::run_config): without it no service of the run is seen.
    It also tells the run's nodes from foreign ones (membership.rs), by process."""

    def __init__(self, prefix, name):
        self.cfg = iox2.config.global_config()
        self.cfg.global_cfg.prefix = iox2.FileName.new(f"ps_{prefix}_")
        self.node = self.make_node(name)
        self.prefix, self.name = prefix, name
        env = os.environ.get("PADSTREAM_LAUNCHER_PID", "").strip()
        self.launcher = int(env) if env.isdigit() else None
        self.verdicts, self.foreign_ports, self.foreign_rejected = {}, 0, 0

    def make_node(self, name):
        # Signals are the process's own: the launcher's SIGTERM ends us as it ends its nodes.
        return (iox2.NodeBuilder.new().name(iox2.NodeName.new(name)).config(self.cfg)
                .signal_handling_mode(iox2.SignalHandlingMode.Disabled).create(iox2.ServiceType.Ipc))

    def pubsub(self, topic, cls, buffer, node=None, health=False):
        """`<prefix>/<topic>` with the creator's QoS of services/bus (lib.rs `service`, health.rs)."""
        b = ((node or self.node).service_builder(iox2.ServiceName.new(f"{self.prefix}/{topic}"))
             .publish_subscribe(cls).enable_safe_overflow(health).subscriber_max_buffer_size(buffer)
             .history_size(0).max_subscribers(MAX_SUBSCRIBERS))
        if health:
            return b.max_publishers(MAX_HEALTH_PUBLISHERS).open_or_create()
        return b.subscriber_max_borrowed_samples(MAX_BORROWED).max_publishers(MAX_PUBLISHERS).open_or_create()

    def event(self, service):
        return self.node.service_builder(iox2.ServiceName.new(service)).event().open_or_create()

    def classify_nodes(self):
        """Decides on every node now on the run's bus, once: the run's if its process is the
        launcher or one of its children. Done when a publisher connects, while its process is
        alive: a replay has exited by the time its end marker is read. The binding cannot list a
        service's ports, so this counts nodes (`foreign_ports`)."""
        if self.launcher is None:
            return
        for state in iox2.Node.list(iox2.ServiceType.Ipc, self.cfg):
            if isinstance(state, iox2.NodeState.Alive) and state._0.id.value not in self.verdicts:
                pid = state._0.id.pid(iox2.ServiceType.Ipc)
                self.verdicts[state._0.id.value] = ours = pid == self.launcher or parent_of(pid) == self.launcher
                if not ours:
                    self.foreign_ports += 1
                    log(f"a node of pid {pid}, which this run did not start, is on the run's bus: "
                        "its messages are rejected")

    def ours(self, header):
        """Whether a message's publisher is the run's; a foreign one's messages are rejected."""
        if self.launcher is None:
            return True
        node = header.node_id.value
        if node not in self.verdicts:
            self.classify_nodes()
            if node not in self.verdicts:   # gone before it could be checked: none of the run's
                self.verdicts[node] = False
                self.foreign_ports += 1
                log(f"rejecting the messages of node {node:x}, which left before it could be checked")
        self.foreign_rejected += not self.verdicts[node]
        return self.verdicts[node]


class Receiver:
    """A subscriber (port name = node name, so a blocked producer names us), the notifier of
    `<service>/ready` and the listener of `<service>/data` (services/bus lib.rs `receiver`)."""

    def __init__(self, bus, topic, cls, buffer):
        self.bus, self.cls, self.name = bus, cls, f"{bus.prefix}/{topic}"
        self.service = bus.pubsub(topic, cls, buffer)
        self.sub = self.service.subscriber_builder().name(iox2.PortName.new(bus.name)).buffer_size(buffer).create()
        self.ready = bus.event(self.name + "/ready").notifier_builder().create()
        self.data = bus.event(self.name + "/data").listener_builder().create()

    def wait_for_publisher(self, timeout_s):
        wait_until(lambda: self.service.dynamic_config.number_of_publishers >= 1, timeout_s, self.name)
        self.sub.has_samples()   # connects to the publisher (the Python port has no update_connections)
        self.bus.classify_nodes()
        self.ready.notify()      # the replays send only once every consumer said it is connected

    def take(self, limit=None):
        """Copies of the queued messages of the run's publishers, oldest first (at most `limit`)."""
        out = []
        while limit is None or len(out) < limit:
            sample = self.sub.receive()
            if sample is None:
                break
            if self.bus.ours(sample.header):
                out.append(self.cls.from_buffer_copy(sample.payload().contents))
            sample.delete()   # back to the publisher at once (borrowed samples are limited)
        return out


class Sender:
    """A lossless publisher with its `<service>/ready` listener (made first, so a subscriber that
    saw the publisher can reach it) and its `<service>/data` notifier (services/bus `sender`)."""

    def __init__(self, bus, topic, cls, buffer):
        self.name, self.service = f"{bus.prefix}/{topic}", bus.pubsub(topic, cls, buffer)
        self.ready = bus.event(self.name + "/ready").listener_builder().create()
        self.pub = (self.service.publisher_builder()
                    .backpressure_strategy(iox2.BackpressureStrategy.RetryUntilDelivered).create())
        self.data = bus.event(self.name + "/data").notifier_builder().create()
        self.announced, self.sent, self.last_time = 0, 0, 0

    def wait_for_subscribers(self, n, timeout_s):
        def connected():
            self.announced += len(self.ready.try_wait())
            return self.announced >= n and self.service.dynamic_config.number_of_subscribers >= n
        wait_until(connected, timeout_s, f"{n} connected subscribers of {self.name}")
        self.pub.update_connections()

    def send(self, msg):
        self.pub.send_copy(msg)   # blocks while a subscriber's queue is full (lossless), GIL held
        self.data.notify()        # wakes the consumers' wait sets
        self.sent += 1

    def end(self, end):
        """The EndOfStream of what was sent, on the `…/end` sender `end`."""
        end.send(EndOfStream(messages=self.sent, last_seq=(self.sent - 1) % 2**64, last_time_ns=self.last_time))


class Health:
    """The heartbeat (services/bus health.rs): every 250 ms a `{"health":…}` line on stdout, which
    the launcher supervises by, and the same counters as a NodeHealth on `<prefix>/health`."""

    def __init__(self, bus):
        self.bus, self.seq, self.stop = bus, 0, threading.Event()
        self.received = self.rejected = self.dropped = self.published = 0
        self.progress_ns, self.ended, self.taken, self.seen = None, False, 0, 0
        self.thread = threading.Thread(target=self.run, daemon=True)

    def beat(self, publisher):
        # `busy` while taking input: a Python filter is slower than the replays at speed "max", so
        # they always wait on its full queue; a node they wait on that took nothing is stalled.
        busy, self.seen = self.taken != self.seen, self.taken
        c = dict(received=self.received, rejected=self.rejected, dropped=self.dropped, published=self.published)
        say(json.dumps({"health": {"node": self.bus.name, "seq": self.seq, **c, "progress_ns": self.progress_ns,
                                   "busy": busy, "ended": self.ended, "blocked_on": None}}, separators=(",", ":")))
        if publisher is not None:
            name = self.bus.name.encode()[:32]
            publisher.send_copy(NodeHealth(seq=self.seq, watermark_ns=-2**63 if self.progress_ns is None
                                           else self.progress_ns, node=(u8 * 32)(*name), **c))
        self.seq += 1

    def run(self):
        try:   # its own node, on this thread, with a publisher that drops rather than blocks
            node = self.bus.make_node(self.bus.name + ".health")
            publisher = (self.bus.pubsub("health", NodeHealth, EVENT_BUFFER, node=node, health=True)
                         .publisher_builder().backpressure_strategy(iox2.BackpressureStrategy.DiscardData).create())
        except Exception as e:   # noqa: BLE001 -- the stdout beat is what matters
            log(f"health is not published on the bus: {e}")
            publisher = None
        while True:
            try:
                self.beat(publisher)
            except OSError:   # stdout closed: the launcher is gone
                return
            if self.stop.wait(HEARTBEAT_S):
                return self.beat(publisher)


# --- Validation and the merge by mission time -----------------------------------------------------
class Estimate(NamedTuple):
    """A filter's estimate at a gyro epoch: attitude [x, y, z, w] (inertial -> body; the sign is
    made w >= 0 on the wire), corrected body rate (rad/s), 1-sigma attitude error about body
    x, y, z (rad), gyro bias (rad/s)."""
    quaternion: tuple
    rate_rad_s: tuple
    sigma_rad: tuple
    bias_rad_s: tuple = (0.0, 0.0, 0.0)


def seconds(ns):
    return float(ns) / 1e9


class Merge:
    """Validation and the merge by mission time (filter_node.rs, events.rs StreamMerger) driving a
    filter: at gyro epoch t_k apply a valid star frame stamped t_k, record the estimate, propagate
    over the sample (split at the valid frames inside it). A sample covering [t_k, t_k + Δ) is
    processed once the star stream's watermark (latest frame, Watermark or end) reached t_k + Δ.
    A hole in the gyro stream and an invalid sample are propagated on the last valid rate, and
    the next estimate is flagged COASTED; one after a star update is flagged STAR_UPDATE.

    `filter` has update(q, sigma), propagate(rate, dt) and estimate(t_ns, rate) (FilterNode);
    `emit(t_ns, estimate, flags)` gets every estimate that is not None, in time order."""

    def __init__(self, filter, emit):
        self.filter, self.emit = filter, emit
        self.received = self.rejected = self.unused_stars = 0
        self.gyro, self.stars = collections.deque(), collections.deque()   # accepted, not yet merged
        self.last_gyro = self.gyro_end = self.last_star = self.last_mark = None
        self.star_mark, self.stars_closed = None, False
        self.previous_end, self.last_rate, self.coasted, self.pending = None, np.zeros(3), False, 0

    def reject(self, stream, seq, why):
        self.rejected += 1
        if self.rejected <= 100:
            log(f"rejected {stream} message seq {seq}: {why}")

    def on_gyro(self, m):
        """A GyroSample: validated, then queued as (time, interval, rate rad/s, status)."""
        self.received += 1
        inc = np.array(m.angle_increment_rad[:])
        why = ("an angle increment is not finite" if not np.isfinite(inc).all() else
               f"interval {m.interval_ns} ns is not positive" if m.interval_ns <= 0 else
               "time is not after the previous sample's" if self.last_gyro is not None and m.time_ns <= self.last_gyro else
               f"status {m.status} is not a gyro status" if m.status not in GYRO_STATUSES else
               # The Rust merge stops with an error on an overlap; here it is one rejected sample.
               "it starts before the previous sample ends" if self.gyro_end is not None and m.time_ns < self.gyro_end
               else None)
        if why:
            return self.reject("gyro", m.seq, why)
        self.last_gyro, self.gyro_end = m.time_ns, m.time_ns + m.interval_ns
        self.gyro.append((m.time_ns, m.interval_ns, inc / seconds(m.interval_ns), m.status))

    def on_star(self, m):
        """A StarFrame: validated, then queued as (time, (q, sigma)) or (time, None) if blind."""
        self.received += 1
        q, sigma = tuple(m.quaternion), np.array(m.sigma_rad[:])
        norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        valid = m.status == STAR_VALID
        why = (f"status {m.status} is not a star status" if m.status not in STAR_STATUSES else
               "time is not after the previous frame's" if self.last_star is not None and m.time_ns <= self.last_star else
               "a quaternion component is not finite" if valid and not all(map(math.isfinite, q)) else
               f"quaternion norm {norm} is not 1" if valid and abs(norm - 1.0) > NORM_TOLERANCE else
               "quaternion scalar part is negative" if valid and q[3] < 0.0 else
               "a sigma is not positive and finite" if valid and not (np.isfinite(sigma).all() and (sigma > 0).all()) else
               "a blind frame carries an attitude" if not valid and (any(q) or sigma.any()) else
               # Its epoch was processed already: the stream broke its watermark's promise.
               "it comes after its epoch was final" if self.previous_end is not None and m.time_ns < self.previous_end
               else None)
        if why:
            return self.reject("star", m.seq, why)
        self.last_star = m.time_ns
        if valid and abs(norm - 1.0) > 4.0 * EPS:   # attitude.rs from_wire: renormalise past round-off
            q = tuple(c / norm for c in q)
        self.stars.append((m.time_ns, (q, sigma) if valid else None))

    def on_star_watermark(self, m):
        """A star Watermark: no frame stamped before m.time_ns is still to come."""
        self.received += 1
        if self.last_mark is not None and m.time_ns < self.last_mark:
            return self.reject("star watermark", m.seq, "it goes back")
        self.last_mark = m.time_ns
        self.star_mark = m.time_ns if self.star_mark is None else max(self.star_mark, m.time_ns)

    def drain(self):
        """Processes every gyro sample that is final."""
        while self.gyro:
            t, interval, rate, status = self.gyro[0]
            end = t + interval
            if not (self.stars_closed or (self.last_star is not None and self.last_star >= end)
                    or (self.star_mark is not None and self.star_mark >= end)):
                break
            self.gyro.popleft()
            if self.previous_end is None:   # frames before the first sample are never used
                while self.stars and self.stars[0][0] < t:
                    self.stars.popleft()
                    self.unused_stars += 1
            elif t > self.previous_end:     # a hole: coast over it on the last rate
                self.coasted = True
                self.cover(self.previous_end, t, self.last_rate)
            while self.stars and self.stars[0][0] == t:
                self.star(self.stars.popleft()[1])
            est = self.filter.estimate(t, rate)
            if est is not None:
                self.emit(t, est, self.pending | (COASTED if self.coasted else 0))
            self.pending, self.coasted = 0, False
            if status != 0:                 # an invalid sample: propagate on the last valid rate
                self.coasted, rate = True, self.last_rate
            self.cover(t, end, rate)
            self.previous_end, self.last_rate = end, rate

    def cover(self, start, stop, rate):
        """Propagation from start to stop, split at the valid frames stamped inside."""
        cur = start
        while self.stars and self.stars[0][0] < stop:
            t, frame = self.stars.popleft()
            if frame is None:
                continue
            if t > cur:
                self.filter.propagate(rate, seconds(t - cur))
                cur = t
            self.star(frame)
        if stop > cur:
            self.filter.propagate(rate, seconds(stop - cur))

    def star(self, frame):
        if frame is not None:
            self.filter.update(*frame)
            self.pending |= STAR_UPDATE


# --- The node -------------------------------------------------------------------------------------
class FilterNode:
    """A plug-in filter node as `padstream launch` runs it (kind = "external", role = "filter").

    Construction parses the launcher's arguments (--launch FILE, --prefix P, --name NAME,
    --consumers N, --stall-timeout S, --peer-timeout S, --tuning FILE; others are ignored) and
    reads the launch file into `launch` (a dict). `run(filter)` then does the rest: it
    subscribes to gyro, star, the star watermark and both end streams, publishes on
    `<prefix>/attitude/<name>` (default name `ekf`) and its `/end`, beats health, and calls the
    filter (duck-typed):

    - `update(q, sigma)`: a valid star frame at the filter's current time; q = (x, y, z, w),
      unit, w >= 0, inertial -> body; sigma = numpy (3,), 1-sigma rad about body x, y, z.
      The first one is where a filter without an attitude initialises.
    - `propagate(rate, dt)`: over dt s (float > 0) at the measured, uncorrected body rate
      `rate` (numpy (3,), rad/s), held constant over the piece.
    - `estimate(t_ns, rate)`: the estimate at gyro epoch t_ns (int ns, mission time), where
      `rate` is the measured rate of the sample starting there: an `Estimate`, or None while it
      has no attitude (nothing is published for that epoch).

    The filter's exceptions end the node (the launcher restarts it as `restart` says)."""

    def __init__(self, program, description=None, argv=None):
        global PROGRAM
        PROGRAM = program
        ap = argparse.ArgumentParser(prog=program, description=description, allow_abbrev=False)
        ap.add_argument("--launch", required=True, help="the run's launch file (TOML)")
        ap.add_argument("--prefix", required=True, help="the run's bus prefix")
        ap.add_argument("--name", help="the node's name: publishes on <prefix>/attitude/<name> (default ekf)")
        ap.add_argument("--consumers", type=int, default=1, help="subscribers to wait for on each output")
        ap.add_argument("--stall-timeout", type=float, default=10.0, help="the run's stall timeout, s")
        ap.add_argument("--peer-timeout", type=float, default=30.0, help="how long to wait for peers, s")
        ap.add_argument("--tuning", help="the run's filter tuning, JSON (summary.json's tuning.values)")
        self.args, _ = ap.parse_known_args(argv)   # the launcher's other options (--speed, …) are not ours
        self.name = self.args.name or "ekf"
        die_with_launcher()
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        with open(self.args.launch, "rb") as f:
            self.launch = tomllib.load(f)
        p = self.args.prefix
        if not (1 <= len(p) <= 48 and set(p) <= PREFIX_CHARS):
            raise fail(f"prefix `{p}` is not 1-48 characters of a-z 0-9 - _")

    def tuning(self):
        """The run's filter tuning (`--tuning`; exits if there is none)."""
        return load_tuning(self.args.tuning)

    def run(self, filter):
        """Runs `filter` over the run's streams until they end; prints the counters line."""
        a, topic = self.args, f"attitude/{self.name}"
        bus = Bus(a.prefix, self.name)
        health = Health(bus)
        health.thread.start()
        gyro, star = Receiver(bus, "gyro", GyroSample, GYRO_BUFFER), Receiver(bus, "star", StarFrame, STAR_BUFFER)
        star_mark = Receiver(bus, "star/watermark", Watermark, EVENT_BUFFER)
        gyro_end = Receiver(bus, "gyro/end", EndOfStream, EVENT_BUFFER)
        star_end = Receiver(bus, "star/end", EndOfStream, EVENT_BUFFER)
        inputs = [gyro, star, star_mark, gyro_end, star_end]
        out = Sender(bus, topic, AttitudeEstimate, ATTITUDE_BUFFER)
        out_end = Sender(bus, topic + "/end", EndOfStream, EVENT_BUFFER)
        for r in inputs:
            r.wait_for_publisher(a.peer_timeout)
        for s in (out, out_end):
            s.wait_for_subscribers(a.consumers, a.peer_timeout)
        waitset = (iox2.WaitSetBuilder.new().signal_handling_mode(iox2.SignalHandlingMode.Disabled)
                   .create(iox2.ServiceType.Ipc))
        guards = [waitset.attach_notification(r.data) for r in inputs]   # noqa: F841 -- attached while they live

        def emit(t, e, flags):   # message_conversions.rs estimate_to_wire
            msg = AttitudeEstimate(time_ns=t, seq=out.sent, quaternion=(f64 * 4)(*canonical(e.quaternion)),
                                   rate_rad_s=(f64 * 3)(*e.rate_rad_s), bias_rad_s=(f64 * 3)(*e.bias_rad_s),
                                   sigma_rad=(f64 * 3)(*e.sigma_rad), flags=flags, filter_id=FILTER_ID_EXTERNAL)
            try:
                out.send(msg)
                out.last_time = t
                health.published += 1
            except Exception as e:   # noqa: BLE001 -- counted, as a Rust node counts a failed send
                health.dropped += 1
                log(f"send on {out.name}: {e}")

        merge = Merge(filter, emit)
        gyro_done = star_done = False
        while True:
            busy = False
            for r in inputs:
                r.data.try_wait()   # consume the wake-ups before draining: a later send wakes us again
            # A watermark vouches for frames already queued: take the watermarks, then the frames.
            marks = star_mark.take()
            for m in star.take():
                busy = True
                merge.on_star(m)
            for m in marks:
                busy = True
                merge.on_star_watermark(m)
            if not star_done and star_end.take(1):
                for m in star.take():   # frames sent before the end marker are queued: first them
                    merge.on_star(m)
                merge.stars_closed = star_done = busy = True
            for m in gyro.take(256):
                busy = True
                health.progress_ns = m.time_ns if health.progress_ns is None else max(health.progress_ns, m.time_ns)
                merge.on_gyro(m)
            if not gyro_done and gyro_end.take(1):
                for m in gyro.take():
                    merge.on_gyro(m)
                gyro_done = busy = True
            published = health.published
            merge.drain()
            health.received, health.rejected, health.taken = merge.received, merge.rejected, merge.received
            if gyro_done and star_done:
                health.ended = True
                if not merge.gyro:
                    break
            if not busy and health.published == published:
                waitset.wait_and_process_with_timeout(IDLE_WAIT)
        out.end(out_end)
        merge.unused_stars += len(merge.stars)
        if merge.unused_stars:
            log(f"{merge.unused_stars} star frames outside the span of the gyro data were not used")
        health.stop.set()
        health.thread.join()
        say(json.dumps({"node": bus.name, "received": merge.received, "rejected": merge.rejected,
                        "dropped": health.dropped, "published": health.published, "foreign_ports": bus.foreign_ports,
                        "foreign_rejected": bus.foreign_rejected, "unused_stars": merge.unused_stars},
                       separators=(",", ":")))
