//! The sensor streams every consumer node reads: gyro samples, star frames, the star
//! watermarks, and both streams' ends.

use std::time::Duration;

use padstream_messages::topics::{Stream, Topic, qos};
use padstream_messages::wire::{EndOfStream, GyroSample, StarFrame, Watermark};

use crate::{Bus, BusError, Receiver, WaitGuard, WaitSet};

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

    /// Consumes the pending wake-ups of all five (before draining their queues).
    pub fn clear_wakeups(&self) {
        self.gyro.clear_wakeups();
        self.star.clear_wakeups();
        self.star_mark.clear_wakeups();
        self.gyro_end.clear_wakeups();
        self.star_end.clear_wakeups();
    }
}
