//! When a paced stream's next message will arrive, learned from the arrivals so far, so that a
//! node can be awake for it ([`crate::WaitSet::wait_due`]).
//!
//! On this kind of machine (a 2-vCPU VM) a process blocked in a wait runs again 60–160 µs
//! after its wake-up at the median, and 1–3 ms in the tail, once its virtual CPU has halted
//! (idle for a paced stream's 100 ms at 1×): the host has to run the vCPU again. The same wake-up
//! on a vCPU that is running takes a few µs. A paced run's messages come on a schedule —
//! mission time mapped to the wall clock by the replays — so a receiver that knows it can sleep
//! until just before a message is due and poll from then on, its vCPU never halting on the
//! quicklook's path, at the cost of that short poll per message.
//!
//! The schedule is learned, not given: wall = offset + mission / speed, the offset being the
//! smallest `wall − mission / speed` of the last [`WINDOW`] arrivals (an arrival is never early,
//! only late by the sender's and the bus's delays, so the smallest is the schedule; a window,
//! not the whole run, so that a replay started again on a later clock is followed within
//! [`WINDOW`] messages). This keeps wall-clock pacing out of the nodes' arguments, and works the
//! same for a filter (gyro samples) and for the product (a filter's rows, whose smallest offset
//! includes the filter's own quickest turn-around).

use std::time::Duration;

use padstream::launch::Speed;

/// Arrivals the offset is the smallest of.
pub const WINDOW: usize = 32;

/// The longest poll before a due time: it covers the tail of a halted vCPU's wake-up at 1×.
pub const MAX_LEAD: Duration = Duration::from_millis(1);

/// The longest poll past a due time, for a message that is late; after it the node blocks.
pub const MAX_LATE: Duration = Duration::from_millis(2);

/// The poll before and after a due time is at most this fraction of the stream's period each,
/// so that a fast pace (100×: 1 ms periods) costs at most a tenth of a core per node in all.
pub const PERIOD_FRACTION: f64 = 0.05;

/// A paced stream's learned schedule. Mission and wall times in ns (wall: since the UNIX
/// epoch, as [`crate::latency_log::wall_ns`]).
#[derive(Debug, Clone)]
pub struct Cadence {
    /// Wall ns per mission ns: 1 / speed.
    wall_per_mission: f64,
    /// `wall − mission · wall_per_mission` of the last arrivals, ring buffer; integer ns, as
    /// a wall time since 1970 in ns (≈ 1.8·10¹⁸) is not exact in an f64.
    offsets: [i64; WINDOW],
    filled: usize,
    next: usize,
    /// The latest mission time that arrived, and the step to the one before it.
    last: Option<i64>,
    period: Option<i64>,
}

/// When to poll for the next message: from `from` to `until`, wall ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Due {
    /// The poll starts here (the sleep before it ends).
    pub from: i64,
    /// The message is expected here.
    pub at: i64,
    /// The poll ends here, message or not.
    pub until: i64,
}

impl Cadence {
    /// The schedule of a stream paced at `speed`; none at `max`, whose messages come as fast
    /// as the pipeline takes them (a node busy with them does not sleep).
    pub fn new(speed: Speed) -> Option<Cadence> {
        match speed {
            Speed::Max => None,
            Speed::Factor(f) if f.is_finite() && f > 0.0 => Some(Cadence {
                wall_per_mission: 1.0 / f,
                offsets: [0; WINDOW],
                filled: 0,
                next: 0,
                last: None,
                period: None,
            }),
            Speed::Factor(_) => None,
        }
    }

    /// A message of mission time `mission_ns` arrived at wall time `wall_ns`. Messages older
    /// than the latest (a backlog drained out of order, a restarted sender) teach nothing.
    pub fn arrived(&mut self, mission_ns: i64, wall_ns: i64) {
        if let Some(last) = self.last {
            if mission_ns <= last {
                return;
            }
            self.period = Some(mission_ns - last);
        }
        self.last = Some(mission_ns);
        self.offsets[self.next] = wall_ns.saturating_sub(self.to_wall(mission_ns));
        self.next = (self.next + 1) % WINDOW;
        self.filled = (self.filled + 1).min(WINDOW);
    }

    /// The message after the latest was already there when the poll for it began
    /// ([`crate::WaitSet::wait_due`]): it came earlier than the schedule says, by an amount
    /// not seen. The schedule moves a poll's lead earlier, again each time until the messages
    /// come during the poll, where their arrival is seen to the µs.
    pub fn late(&mut self) {
        let Some(period) = self.period else {
            return;
        };
        let lead = self.poll(period).0;
        for o in &mut self.offsets[..self.filled] {
            *o = o.saturating_sub(lead);
        }
    }

    /// The poll before and after a due time, wall ns, for a stream of this period.
    fn poll(&self, period: i64) -> (i64, i64) {
        let poll = self.to_wall(period) as f64 * PERIOD_FRACTION;
        (
            poll.min(MAX_LEAD.as_nanos() as f64) as i64,
            poll.min(MAX_LATE.as_nanos() as f64) as i64,
        )
    }

    /// When the message after the latest is due, once two have arrived (the period is the
    /// step between the last two).
    pub fn next_due(&self) -> Option<Due> {
        self.due(1)
    }

    /// The latest message's own due time: for what is sent with it (the star watermark that
    /// releases a gyro sample comes just after the sample, due at the same instant), so that
    /// a node waiting for that polls for it rather than sleeping to the next message's.
    pub fn current(&self) -> Option<Due> {
        self.due(0)
    }

    /// For a filter of gyro samples: the next sample's due time, or, while one waits for its
    /// star watermark (`waiting`), the watermark's, due with it ([`Cadence::current`]).
    pub fn next_input(&self, waiting: bool) -> Option<Due> {
        if waiting {
            self.current()
        } else {
            self.next_due()
        }
    }

    /// The due time of the message `ahead` periods after the latest.
    fn due(&self, ahead: i64) -> Option<Due> {
        let (last, period) = (self.last?, self.period?);
        let offset = self.offsets[..self.filled].iter().copied().min()?;
        let mission = last.saturating_add(period.saturating_mul(ahead));
        let at = offset.saturating_add(self.to_wall(mission));
        let (lead, late) = self.poll(period);
        Some(Due {
            from: at.saturating_sub(lead),
            at,
            until: at.saturating_add(late),
        })
    }

    /// A mission time as wall ns at the stream's speed (a mission time of 10¹⁸ ns is within
    /// 128 ns in an f64: fine for a poll of tens of µs).
    fn to_wall(&self, mission_ns: i64) -> i64 {
        (mission_ns as f64 * self.wall_per_mission).round() as i64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = 1_000_000;

    #[test]
    fn at_max_speed_there_is_no_schedule() {
        assert!(Cadence::new(Speed::Max).is_none());
        assert!(Cadence::new(Speed::Factor(0.0)).is_none());
        assert!(Cadence::new(Speed::Factor(f64::NAN)).is_none());
    }

    #[test]
    fn the_schedule_is_the_earliest_arrival_of_the_window() {
        // 1×, 100 ms period, the schedule's offset 5 s; arrivals late by 0.2–3 ms.
        let mut c = Cadence::new(Speed::Factor(1.0)).expect("paced");
        assert_eq!(c.next_due(), None, "one arrival gives no period");
        let late = [3 * MS, MS / 5, 2 * MS, MS];
        for (k, l) in late.iter().enumerate() {
            let mission = k as i64 * 100 * MS;
            c.arrived(mission, 5_000 * MS + mission + l);
        }
        let due = c.next_due().expect("two arrivals");
        assert_eq!(due.at, 5_000 * MS + 400 * MS + MS / 5);
        // At 1× the poll is capped: 1 ms before, 2 ms after (a 100 ms period's 5 % is more).
        assert_eq!(due.from, due.at - MS);
        assert_eq!(due.until, due.at + 2 * MS);
        // What comes with the latest message is due with it, a period earlier.
        let current = c.current().expect("two arrivals");
        assert_eq!(current.at, due.at - 100 * MS);
        assert_eq!(current.until - current.at, 2 * MS);
    }

    #[test]
    fn a_fast_pace_polls_a_fraction_of_its_period() {
        // 100×: 100 ms of mission time every 1 ms of wall time.
        let mut c = Cadence::new(Speed::Factor(100.0)).expect("paced");
        c.arrived(0, 7 * MS);
        c.arrived(100 * MS, 8 * MS);
        let due = c.next_due().expect("two arrivals");
        assert_eq!(due.at, 9 * MS);
        assert_eq!(due.at - due.from, 50_000, "5 % of 1 ms");
        assert_eq!(due.until - due.at, 50_000);
    }

    #[test]
    fn a_late_schedule_moves_a_lead_earlier_each_time() {
        let mut c = Cadence::new(Speed::Factor(1.0)).expect("paced");
        c.arrived(0, 10 * MS);
        c.arrived(100 * MS, 110 * MS);
        let due = c.next_due().expect("two arrivals");
        c.late();
        c.late();
        let earlier = c.next_due().expect("due");
        assert_eq!(earlier.at, due.at - 2 * MS, "1 ms, the lead at 1×, twice");
        assert_eq!(earlier.until - earlier.from, due.until - due.from);
    }

    #[test]
    fn a_later_clock_is_followed_within_the_window() {
        let mut c = Cadence::new(Speed::Factor(1.0)).expect("paced");
        for k in 0..WINDOW as i64 {
            c.arrived(k * 100 * MS, k * 100 * MS);
        }
        // The sender starts again 40 ms later on the wall clock, where it left off.
        let shift = 40 * MS;
        for k in WINDOW as i64..2 * WINDOW as i64 {
            let before = c.next_due().expect("due").at;
            assert!(
                before <= k * 100 * MS + shift,
                "never later than the message"
            );
            c.arrived(k * 100 * MS, k * 100 * MS + shift);
        }
        let k = 2 * WINDOW as i64;
        assert_eq!(c.next_due().expect("due").at, k * 100 * MS + shift);
    }

    #[test]
    fn an_old_message_teaches_nothing() {
        let mut c = Cadence::new(Speed::Factor(1.0)).expect("paced");
        c.arrived(0, 0);
        c.arrived(100 * MS, 100 * MS);
        let due = c.next_due();
        // A resent sample of an earlier epoch, arriving much later.
        c.arrived(50 * MS, 900 * MS);
        c.arrived(100 * MS, 900 * MS);
        assert_eq!(c.next_due(), due);
    }
}
