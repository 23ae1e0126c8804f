//! The sensor streams every consumer node reads: gyro samples, star frames, the star
//! watermarks, and both streams' ends.

use std::time::Duration;

use padstream_messages::topics::{Stream, Topic, qos};
use padstream_messages::wire::{EndOfStream, GyroSample, StarFrame, Watermark};

use padstream::launch::Speed;
use padstream::nodes::filter_node::FilterNode;

use crate::cadence::{Cadence, Due};
use crate::{Bus, BusError, Health, Receiver, WaitGuard, WaitSet};

/// The subscriptions of a node that consumes the replays.
pub struct SensorInputs {
    /// `<prefix>/gyro`.
    pub gyro: Receiver<GyroSample>,
    /// `<prefix>/star`.
    pub star: Receiver<StarFrame>,
    /// `<prefix>/star/watermark`.
    pub star_mark: Receiver<Watermark>,
    /// `<prefix>/gyro/end`.
    pub gyro_end: Receiver<EndOfStream>,
    /// `<prefix>/star/end`.
    pub star_end: Receiver<EndOfStream>,
}

impl SensorInputs {
    /// Subscribes to the five services.
    pub fn open(bus: &Bus) -> Result<SensorInputs, BusError> {
        Ok(SensorInputs {
            gyro: bus.receiver(Topic::Gyro, qos::GYRO_BUFFER)?,
            star: bus.receiver(Topic::Star, qos::STAR_BUFFER)?,
            star_mark: bus.receiver(Topic::Watermark(Stream::Star), qos::EVENT_BUFFER)?,
            gyro_end: bus.receiver(Topic::End(Stream::Gyro), qos::EVENT_BUFFER)?,
            star_end: bus.receiver(Topic::End(Stream::Star), qos::EVENT_BUFFER)?,
        })
    }

    /// Waits for the replays' publishers, connects and announces readiness on each.
    pub fn wait_for_publishers(&self, timeout: Duration) -> Result<(), BusError> {
        self.gyro.wait_for_publishers(1, timeout)?;
        self.star.wait_for_publishers(1, timeout)?;
        self.star_mark.wait_for_publishers(1, timeout)?;
        self.gyro_end.wait_for_publishers(1, timeout)?;
        self.star_end.wait_for_publishers(1, timeout)
    }

    /// Attaches all five to `ws`.
    pub fn attach<'w, 'a>(&'a self, ws: &'w WaitSet) -> Result<[WaitGuard<'w, 'a>; 5], BusError> {
        Ok([
            self.gyro.attach(ws)?,
            self.star.attach(ws)?,
            self.star_mark.attach(ws)?,
            self.gyro_end.attach(ws)?,
            self.star_end.attach(ws)?,
        ])
    }

    /// Feeds what is queued to a filter `node`, in the order its merge needs: the watermarks
    /// are read before the frames they vouch for (which are queued by then) and applied
    /// after them, an end marker before the queue it closes; at most `max_gyro` samples per
    /// pass, so that the node publishes as it goes. Returns whether anything came.
    pub fn feed<const C: usize>(
        &self,
        node: &mut FilterNode<C>,
        state: &mut FeedState,
        health: &Health,
        max_gyro: usize,
    ) -> Result<bool, BusError> {
        self.clear_wakeups();
        self.drain(node, state, health, max_gyro)
    }

    /// As [`SensorInputs::feed`] without consuming the wake-ups first: for a node that
    /// publishes what this brought before it calls [`SensorInputs::clear_wakeups`], and
    /// drains again before it waits if that consumed any.
    pub fn drain<const C: usize>(
        &self,
        node: &mut FilterNode<C>,
        state: &mut FeedState,
        health: &Health,
        max_gyro: usize,
    ) -> Result<bool, BusError> {
        let mut busy = false;
        state.marks.clear();
        while let Some(m) = self.star_mark.try_receive()? {
            state.marks.push(m);
        }
        while let Some(m) = self.star.try_receive()? {
            busy = true;
            node.on_star(&m);
        }
        for m in &state.marks {
            busy = true;
            node.on_star_watermark(m);
        }
        if !state.star_done && self.star_end.try_receive()?.is_some() {
            // Frames published before the end marker may still be queued: drain them first.
            while let Some(m) = self.star.try_receive()? {
                node.on_star(&m);
            }
            node.on_star_end();
            state.star_done = true;
            busy = true;
        }
        let mut arrived = None;
        for _ in 0..max_gyro {
            let Some(m) = self.gyro.try_receive()? else {
                break;
            };
            busy = true;
            health.progress(m.time_ns);
            node.on_gyro(&m);
            if let Some(c) = &mut state.cadence {
                let now = *arrived.get_or_insert_with(crate::latency_log::wall_ns);
                c.arrived(m.time_ns.saturating_add(m.interval_ns), now);
            }
        }
        if !state.gyro_done && self.gyro_end.try_receive()?.is_some() {
            // Samples published before the end marker may still be queued: drain them first.
            while let Some(m) = self.gyro.try_receive()? {
                node.on_gyro(&m);
            }
            state.gyro_done = true;
            busy = true;
        }
        Ok(busy)
    }

    /// Whether a gyro sample or a star watermark is queued: what a paced filter awaits
    /// ([`crate::WaitSet::wait_due`]'s `ready`).
    pub fn has_data(&self) -> bool {
        self.gyro.has_data() || self.star_mark.has_data()
    }

    /// Consumes the pending wake-ups of all five (before draining their queues); whether
    /// any were ([`crate::Receiver::clear_wakeups`]).
    pub fn clear_wakeups(&self) -> bool {
        // Not short-circuited: each receiver consumes its own.
        [
            self.gyro.clear_wakeups(),
            self.star.clear_wakeups(),
            self.star_mark.clear_wakeups(),
            self.gyro_end.clear_wakeups(),
            self.star_end.clear_wakeups(),
        ]
        .contains(&true)
    }
}

/// Where a filter's inputs stand between [`SensorInputs::feed`] passes.
#[derive(Debug, Default)]
pub struct FeedState {
    /// The gyro stream's end marker came.
    pub gyro_done: bool,
    /// The star stream's end marker came.
    pub star_done: bool,
    marks: Vec<Watermark>,
    /// The gyro samples' schedule, in a paced run: when the next is due.
    cadence: Option<Cadence>,
}

impl FeedState {
    /// The state before the first pass of a run paced at `speed`.
    pub fn new(speed: Speed) -> FeedState {
        FeedState {
            cadence: Cadence::new(speed),
            ..FeedState::default()
        }
    }

    /// The schedule was found late ([`crate::WaitSet::wait_due`]'s answer).
    pub fn late(&mut self) {
        if let Some(c) = &mut self.cadence {
            c.late();
        }
    }

    /// When the node's next input should arrive (at a paced speed, once two gyro samples
    /// have): the next gyro sample, or, while one waits for its star watermark (`waiting`),
    /// that watermark, due with it. The node waits with [`crate::WaitSet::wait_due`].
    pub fn next_due(&self, waiting: bool) -> Option<Due> {
        self.cadence.as_ref()?.next_input(waiting)
    }

    /// Whether the run is paced (its inputs come on a schedule, [`Cadence`]).
    pub fn paced(&self) -> bool {
        self.cadence.is_some()
    }

    /// Both streams have ended.
    pub fn ended(&self) -> bool {
        self.gyro_done && self.star_done
    }
}
