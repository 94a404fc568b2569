//! Replay protection of the frames the robots' side sends up (`docs/wire.md`,
//! "Replays"): a transition or update request is taken only if its envelope
//! sequence number is newer than the last one taken from the same robot and
//! kind, a sim heartbeat only if newer than the last sim heartbeat. The robot id
//! is the one inside the authenticated payload, so no sender can count for
//! another. Comparisons only on the received numbers.
//!
//! The state lives as long as the trainer process: a resumed trainer starts
//! empty and takes the running sim's next frames as they come.

use shared::replay::LastSeq;

/// Last accepted sequence numbers of every robot and of the sim.
#[derive(Debug, Clone)]
pub struct UpSeqs {
    /// Per robot: transitions, update requests.
    robots: Vec<[LastSeq; 2]>,
    sim: LastSeq,
}

impl UpSeqs {
    /// Nothing taken yet from any of `robots` robots.
    pub fn new(robots: usize) -> UpSeqs {
        UpSeqs {
            robots: vec![[LastSeq::NEW; 2]; robots],
            sim: LastSeq::NEW,
        }
    }

    /// Whether a transition of `robot` with `seq` is fresh (false for a robot id
    /// outside the run).
    pub fn transition(&mut self, robot: u16, seq: u64) -> bool {
        self.robot(robot, 0, seq)
    }

    /// Whether an update request of `robot` with `seq` is fresh.
    pub fn request(&mut self, robot: u16, seq: u64) -> bool {
        self.robot(robot, 1, seq)
    }

    /// Whether a sim heartbeat with `seq` is fresh.
    pub fn sim_heartbeat(&mut self, seq: u64) -> bool {
        self.sim.accept(seq)
    }

    fn robot(&mut self, robot: u16, kind: usize, seq: u64) -> bool {
        self.robots
            .get_mut(robot as usize)
            .and_then(|r| r.get_mut(kind))
            .is_some_and(|l| l.accept(seq))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_robot_and_kind_and_bounded() {
        let mut s = UpSeqs::new(2);
        assert!(s.transition(0, 5));
        assert!(!s.transition(0, 5));
        assert!(s.request(0, 5), "each kind has its own count");
        assert!(s.transition(1, 1), "each robot has its own count");
        assert!(!s.transition(2, 9), "no robot 2 in this run");
        assert!(s.sim_heartbeat(0));
        assert!(!s.sim_heartbeat(0));
        assert!(s.sim_heartbeat(u64::MAX));
        assert!(!s.sim_heartbeat(1));
    }
}
