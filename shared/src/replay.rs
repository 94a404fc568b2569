//! Replay protection: a receiver accepts a frame only if its sequence number is
//! newer than the last one it accepted from the same sender (and kind).
//!
//! Every sender counts up from a start value and never reuses a number under
//! one run key. The tag covers the header, so the sequence number of a frame
//! cannot be changed without the key; what is left to an attacker is to send a
//! recorded frame again, and that is what this check drops. The senders
//! (`docs/wire.md`, "Replays"): robots count from 1 at boot; the host processes
//! start at their start time in nanoseconds since the UNIX epoch, so a
//! restarted trainer is newer than everything it sent before.
//!
//! No heap: [`LastSeq`] for one sender, [`SenderSeqs`] for up to `N` senders
//! named by a `u16` id (a robot id). Comparisons only; no arithmetic on the
//! received numbers.

/// The last sequence number accepted from one sender (none yet at first).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LastSeq(Option<u64>);

impl LastSeq {
    /// Nothing accepted yet (`const`).
    pub const NEW: LastSeq = LastSeq(None);

    /// Whether `seq` is newer than the last accepted one; if so it becomes the
    /// last accepted. The first frame from a sender is always newer.
    pub fn accept(&mut self, seq: u64) -> bool {
        match self.0 {
            Some(last) if seq <= last => false,
            _ => {
                self.0 = Some(seq);
                true
            }
        }
    }

    /// The last accepted sequence number, if any.
    pub fn get(&self) -> Option<u64> {
        self.0
    }
}

/// What [`SenderSeqs::accept`] decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Newer than anything accepted from this sender: take the frame.
    Fresh,
    /// Not newer: a replay (or a frame overtaken by a newer one). Drop and count.
    Replayed,
    /// A new sender and every slot is taken: drop and count. No slot is ever
    /// freed, because a forgotten sender's old frames would be fresh again.
    Full,
}

/// Last accepted sequence numbers of up to `N` senders, by sender id. Fixed
/// size, no heap (agent-core keeps one per neighbour robot).
#[derive(Debug, Clone, Copy)]
pub struct SenderSeqs<const N: usize> {
    ids: [u16; N],
    last: [u64; N],
    len: usize,
}

impl<const N: usize> Default for SenderSeqs<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> SenderSeqs<N> {
    /// No sender seen yet (`const`).
    pub const fn new() -> Self {
        SenderSeqs {
            ids: [0; N],
            last: [0; N],
            len: 0,
        }
    }

    /// What [`SenderSeqs::accept`] would decide for `seq` from sender `id`,
    /// without remembering anything.
    pub fn check(&self, id: u16, seq: u64) -> Verdict {
        let n = self.len.min(N);
        for (i, last) in self.ids[..n].iter().zip(self.last[..n].iter()) {
            if *i == id {
                return if seq <= *last {
                    Verdict::Replayed
                } else {
                    Verdict::Fresh
                };
            }
        }
        if n < N {
            Verdict::Fresh
        } else {
            Verdict::Full
        }
    }

    /// Checks `seq` from sender `id` and remembers it if fresh.
    pub fn accept(&mut self, id: u16, seq: u64) -> Verdict {
        let n = self.len.min(N);
        for (i, last) in self.ids[..n].iter().zip(self.last[..n].iter_mut()) {
            if *i == id {
                if seq <= *last {
                    return Verdict::Replayed;
                }
                *last = seq;
                return Verdict::Fresh;
            }
        }
        match (self.ids.get_mut(n), self.last.get_mut(n)) {
            (Some(i), Some(l)) => {
                *i = id;
                *l = seq;
                self.len = n + 1;
                Verdict::Fresh
            }
            _ => Verdict::Full,
        }
    }

    /// Senders seen so far.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no sender has been seen.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn last_seq_takes_only_newer() {
        let mut l = LastSeq::NEW;
        assert!(l.accept(5));
        assert!(!l.accept(5), "the same number again is a replay");
        assert!(!l.accept(4));
        assert!(!l.accept(0));
        assert!(l.accept(6));
        assert!(l.accept(u64::MAX));
        assert!(!l.accept(u64::MAX), "nothing is newer than u64::MAX");
        assert!(!l.accept(0));
        assert_eq!(l.get(), Some(u64::MAX));
        let mut z = LastSeq::NEW;
        assert!(z.accept(0), "0 is a valid first number");
        assert!(!z.accept(0));
    }

    #[test]
    fn sender_seqs_are_per_sender_and_bounded() {
        let mut s = SenderSeqs::<2>::new();
        assert_eq!(s.accept(7, 10), Verdict::Fresh);
        assert_eq!(
            s.accept(8, 3),
            Verdict::Fresh,
            "another sender has its own count"
        );
        assert_eq!(s.accept(7, 10), Verdict::Replayed);
        assert_eq!(s.accept(7, 9), Verdict::Replayed);
        assert_eq!(s.accept(8, 4), Verdict::Fresh);
        assert_eq!(s.accept(9, 1), Verdict::Full);
        assert_eq!(s.accept(7, u64::MAX), Verdict::Fresh);
        assert_eq!(s.accept(7, 0), Verdict::Replayed);
        assert_eq!(s.len(), 2);
        let mut none = SenderSeqs::<0>::new();
        assert_eq!(none.accept(1, 1), Verdict::Full);
    }

    #[test]
    fn check_tells_what_accept_would_decide_and_remembers_nothing() {
        let mut s = SenderSeqs::<2>::new();
        let ops = [
            (7, 10),
            (7, 10),
            (8, 3),
            (7, 9),
            (9, 1),
            (8, 4),
            (7, 11),
            (8, 0),
            (9, 2),
        ];
        for (id, seq) in ops {
            let before = s.check(id, seq);
            assert_eq!(s.check(id, seq), before, "check twice: same verdict");
            assert_ne!(s.check(id, u64::MAX), Verdict::Replayed);
            assert_eq!(s.accept(id, seq), before, "({id}, {seq})");
        }
        assert_eq!(s.len(), 2);
        assert_eq!(SenderSeqs::<0>::new().check(1, 1), Verdict::Full);
    }
}
