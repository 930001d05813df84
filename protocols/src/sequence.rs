//! Incarnations and message ids: numbering what a process sends, and classifying what arrives
//! from each sender so duplicates, replays and restarts are told apart. Sans-IO.

use std::collections::HashMap;
use std::hash::Hash;

use crate::types::Stamp;

/// The incarnation of a process that starts at `start`: its start time in nanoseconds, which
/// grows from one start to the next on any sane clock (even two starts within one second).
pub fn incarnation_at(start: Stamp) -> u64 {
    start.as_nanos()
}

/// Issues the `message_id`s of one sender within one incarnation: 0, 1, 2, …
#[derive(Debug, Clone)]
pub struct MessageCounter {
    incarnation: u64,
    next_id: u64,
}

impl MessageCounter {
    /// A counter for a process of this incarnation.
    pub fn new(incarnation: u64) -> Self {
        Self { incarnation, next_id: 0 }
    }

    /// The incarnation every message of this process carries.
    pub fn incarnation(&self) -> u64 {
        self.incarnation
    }

    /// The id for the next message.
    pub fn next_id(&mut self) -> u64 {
        let id = self.next_id;
        self.next_id = self.next_id.wrapping_add(1);
        id
    }
}

/// How a message relates to what was seen before from its sender.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    /// The first message seen from this sender.
    First,
    /// Newer than anything seen in the same incarnation; `skipped` ids were never seen (lost,
    /// or still on their way).
    Newer {
        /// How many ids were jumped over.
        skipped: u64,
    },
    /// The sender restarted: a higher incarnation than before.
    Restarted,
    /// An id at or below the highest seen in this incarnation: a duplicate or a late arrival.
    Old,
    /// An incarnation older than the sender's current one: a replay, or a message from before a
    /// restart that arrived late.
    StaleIncarnation,
}

impl Arrival {
    /// Whether a receiver that keeps only the latest state (a peer table) should take it.
    pub fn is_fresh(self) -> bool {
        matches!(self, Arrival::First | Arrival::Newer { .. } | Arrival::Restarted)
    }
}

/// The highest (incarnation, message_id) seen from each sender.
#[derive(Debug, Clone)]
pub struct SequenceTracker<K> {
    latest: HashMap<K, (u64, u64)>,
}

impl<K: Eq + Hash> Default for SequenceTracker<K> {
    fn default() -> Self {
        Self { latest: HashMap::new() }
    }
}

impl<K: Eq + Hash> SequenceTracker<K> {
    /// An empty tracker.
    pub fn new() -> Self {
        Self::default()
    }

    /// Classifies a message and, when it is fresh, remembers it as the sender's latest.
    pub fn observe(&mut self, sender: K, incarnation: u64, message_id: u64) -> Arrival {
        let arrival = match self.latest.get(&sender) {
            None => Arrival::First,
            Some(&(known_incarnation, highest)) => {
                if incarnation > known_incarnation {
                    Arrival::Restarted
                } else if incarnation < known_incarnation {
                    Arrival::StaleIncarnation
                } else if message_id > highest {
                    Arrival::Newer { skipped: message_id - highest - 1 }
                } else {
                    Arrival::Old
                }
            }
        };
        if arrival.is_fresh() {
            self.latest.insert(sender, (incarnation, message_id));
        }
        arrival
    }

    /// Forgets a sender (gone from the swarm).
    pub fn forget(&mut self, sender: &K) {
        self.latest.remove(sender);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counter_numbers_from_zero() {
        let mut counter = MessageCounter::new(7);
        assert_eq!((counter.next_id(), counter.next_id(), counter.incarnation()), (0, 1, 7));
    }

    #[test]
    fn duplicates_gaps_restarts_and_replays_are_told_apart() {
        let mut tracker = SequenceTracker::new();
        assert_eq!(tracker.observe("r1", 100, 0), Arrival::First);
        assert_eq!(tracker.observe("r1", 100, 1), Arrival::Newer { skipped: 0 });
        assert_eq!(tracker.observe("r1", 100, 1), Arrival::Old, "duplicate");
        assert_eq!(tracker.observe("r1", 100, 5), Arrival::Newer { skipped: 3 });
        assert_eq!(tracker.observe("r1", 100, 3), Arrival::Old, "late");
        // The robot restarts: its ids begin again at 0, under a higher incarnation.
        assert_eq!(tracker.observe("r1", 200, 0), Arrival::Restarted);
        assert_eq!(tracker.observe("r1", 200, 1), Arrival::Newer { skipped: 0 });
        // A replay of the old incarnation is refused even with a high id.
        assert_eq!(tracker.observe("r1", 100, 9_999), Arrival::StaleIncarnation);
        assert_eq!(tracker.observe("r2", 1, 0), Arrival::First, "senders are independent");
    }

    #[test]
    fn stale_messages_do_not_move_the_latest() {
        let mut tracker = SequenceTracker::new();
        tracker.observe(1u32, 5, 10);
        assert!(!tracker.observe(1, 4, 50).is_fresh());
        assert!(!tracker.observe(1, 5, 9).is_fresh());
        assert_eq!(tracker.observe(1, 5, 11), Arrival::Newer { skipped: 0 });
    }

    #[test]
    fn forgotten_sender_starts_over() {
        let mut tracker = SequenceTracker::new();
        tracker.observe(1u32, 5, 10);
        tracker.forget(&1);
        assert_eq!(tracker.observe(1, 5, 0), Arrival::First);
    }
}
