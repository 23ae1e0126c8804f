//! Buffers that give memory back after a peak.
//!
//! A node's queues (the rows the product holds over a gap until its splice arrives, the batch
//! node's retention) are bounded by mission time, but a long gap makes one of them hold many
//! times its usual length for a while. A `Vec` or `VecDeque` keeps its peak capacity, and a
//! ring buffer (`VecDeque`) touches all of it as its head goes round, so the node would stay
//! at its peak resident set for the rest of the run. After the peak these shrink back.

use std::collections::VecDeque;

/// Capacity never shrunk below: small buffers are not worth a reallocation.
const FLOOR: usize = 4096;

/// A buffer whose excess capacity can be released.
pub trait Shrinkable {
    /// Releases capacity when it is more than four times the length (and over [`FLOOR`]),
    /// down to twice the length: amortised O(1) per element, as the growth is.
    fn release_excess(&mut self);
}

fn target(len: usize, capacity: usize) -> Option<usize> {
    (capacity > FLOOR && capacity > 4 * len).then(|| (2 * len).max(FLOOR))
}

impl<T> Shrinkable for Vec<T> {
    fn release_excess(&mut self) {
        if let Some(c) = target(self.len(), self.capacity()) {
            self.shrink_to(c);
        }
    }
}

impl<T> Shrinkable for VecDeque<T> {
    fn release_excess(&mut self) {
        if let Some(c) = target(self.len(), self.capacity()) {
            self.shrink_to(c);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// After a peak of 100 000 the capacity comes down to twice what is held, keeping the
    /// elements and their order; a buffer near its length or small is left alone.
    #[test]
    fn capacity_follows_the_length_back_down() {
        let mut q: VecDeque<u64> = (0..100_000).collect();
        q.drain(..95_000);
        q.release_excess();
        assert!(
            q.capacity() >= 10_000 && q.capacity() < 20_000,
            "{}",
            q.capacity()
        );
        assert!(q.iter().copied().eq(95_000..100_000));
        let cap = q.capacity();
        q.release_excess();
        assert_eq!(q.capacity(), cap);
        let mut v: Vec<u64> = Vec::with_capacity(1000);
        v.push(1);
        v.release_excess();
        assert_eq!(v.capacity(), 1000);
        let mut v: Vec<u64> = (0..50_000).collect();
        v.truncate(10);
        v.release_excess();
        assert_eq!((v.len(), v.capacity()), (10, FLOOR));
    }
}
