//! Per-publisher sample sequence numbers at a receiver: what [`crate::RxCounts::lost`] and
//! [`crate::RxCounts::reordered`] count, shared by every carrier.
//!
//! The number is the sender's and unauthenticated (a foreign publisher picks any value): only
//! checked arithmetic on it. A gap adds to `lost` (saturating, so u64::MAX stays there); a number
//! not above the last one is `reordered` and moves nothing back. Replays and forgeries are judged
//! by the envelope's authenticated sequence number and tag (`docs/wire.md`), not here.

use crate::RxCounts;

/// Publishers remembered at once; the oldest is forgotten first (a receiver sees one peer per
/// host, plus restarts and tools: far fewer).
const MAX_PUBLISHERS: usize = 64;

/// The last sequence number seen from each publisher, keyed by the carrier's publisher identity.
#[derive(Debug)]
pub struct SeqTracker<K> {
    last: Vec<(K, u64)>,
}

impl<K> Default for SeqTracker<K> {
    fn default() -> Self {
        SeqTracker { last: Vec::new() }
    }
}

impl<K: PartialEq> SeqTracker<K> {
    /// Counts sample `seq` of `publisher` into `c`.
    pub fn note(&mut self, publisher: K, seq: u64, c: &mut RxCounts) {
        match self.last.iter_mut().find(|(p, _)| *p == publisher) {
            Some((_, last)) => match seq.checked_sub(*last).and_then(|d| d.checked_sub(1)) {
                Some(gap) => {
                    c.lost = c.lost.saturating_add(gap);
                    *last = seq;
                }
                None => c.reordered = c.reordered.saturating_add(1),
            },
            None => {
                // Samples before the first one we saw were sent before we subscribed:
                // not a loss of this queue.
                if self.last.len() >= MAX_PUBLISHERS {
                    self.last.remove(0);
                }
                self.last.push((publisher, seq));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_repeats_and_hostile_numbers_use_checked_arithmetic() {
        let mut t = SeqTracker::default();
        let mut c = RxCounts::default();
        for seq in [5, 7, u64::MAX, 0, u64::MAX, 9, 8, 3] {
            t.note(1u8, seq, &mut c);
        }
        assert_eq!(c.lost, 1 + (u64::MAX - 8));
        assert_eq!(c.reordered, 5);
        // Another publisher starts its own count; its first number is no loss.
        t.note(2u8, 100, &mut c);
        t.note(2u8, 101, &mut c);
        assert_eq!(c.lost, 1 + (u64::MAX - 8));
        t.note(2u8, 103, &mut c);
        assert_eq!(c.lost, 2 + (u64::MAX - 8));
        t.note(2u8, u64::MAX, &mut c);
        assert_eq!(c.lost, u64::MAX, "saturates, never wraps");
        t.note(2u8, 0, &mut c);
        assert_eq!((c.lost, c.reordered), (u64::MAX, 6));
    }
}
