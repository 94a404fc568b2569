//! The simulated radio between robots: frames a robot broadcasts (its pose
//! forecast, paper Phase 3) reach every other robot within `range`, each copy
//! lost with probability `loss`, and arrive `delay_steps` control steps late
//! (0: in the receiver's next step). Decisions come from the radio's own RNG
//! stream, in robot order, so they are deterministic.

use crate::frames::FrameBatch;
use crate::geometry::Vec2;
use crate::rng::Rng;
use crate::spatial_index::RobotIndex;
use serde::{Deserialize, Serialize};

/// Radio settings (`[sim.radio]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RadioConfig {
    /// Reach in metres (the paper assumes every teammate is heard; 10 m covers Env1 and Env2).
    pub range: f32,
    /// Probability that one copy of a frame is lost.
    pub loss: f32,
    /// Extra control steps before delivery.
    pub delay_steps: u32,
}

impl Default for RadioConfig {
    fn default() -> Self {
        RadioConfig {
            range: 10.0,
            loss: 0.0,
            delay_steps: 0,
        }
    }
}

/// Frames waiting for delivery: `slots[s][robot]` are delivered at steps s, s + len, ...
pub struct Slots(Vec<Vec<FrameBatch>>);

impl Slots {
    /// Frames for `robot` at step `t`.
    pub fn inbox(&self, t: u64, robot: usize) -> &FrameBatch {
        &self.0[(t % self.0.len() as u64) as usize][robot]
    }
}

/// Frames sent during the current step (sender, position, byte range).
#[derive(Default)]
pub struct Outgoing {
    sent: Vec<(u32, Vec2, u32, u32)>,
    bytes: Vec<u8>,
}

impl Outgoing {
    /// Robot `from` at `pos` broadcasts `frame`.
    pub fn send(&mut self, from: usize, pos: Vec2, frame: &[u8]) {
        let a = self.bytes.len() as u32;
        self.bytes.extend_from_slice(frame);
        self.sent
            .push((from as u32, pos, a, self.bytes.len() as u32));
    }
}

/// The radio. `slots` (read during a step) and `outgoing` (written during a
/// step) are separate fields so a caller can hold both borrows at once.
pub struct Radio {
    cfg: RadioConfig,
    rng: Rng,
    pub slots: Slots,
    pub outgoing: Outgoing,
    receivers: Vec<usize>,
    pub delivered: u64,
    pub lost: u64,
}

impl Radio {
    pub fn new(cfg: &RadioConfig, n: usize, rng: Rng) -> Radio {
        let slots = (0..=cfg.delay_steps)
            .map(|_| vec![FrameBatch::default(); n])
            .collect();
        Radio {
            cfg: cfg.clone(),
            rng,
            slots: Slots(slots),
            outgoing: Outgoing::default(),
            receivers: Vec::new(),
            delivered: 0,
            lost: 0,
        }
    }

    /// Frames for `robot` at step `t`.
    pub fn inbox(&self, t: u64, robot: usize) -> &FrameBatch {
        self.slots.inbox(t, robot)
    }

    /// Robot `from` at `pos` broadcasts `frame` during the current step.
    pub fn send(&mut self, from: usize, pos: Vec2, frame: &[u8]) {
        self.outgoing.send(from, pos, frame);
    }

    /// Closes step `t`: clears its inboxes and routes this step's broadcasts to
    /// robots (positions in `robots`) within range, for step t + 1 + delay.
    pub fn end_step(&mut self, t: u64, robots: &RobotIndex) {
        let n = self.slots.0.len() as u64;
        for ib in &mut self.slots.0[(t % n) as usize] {
            ib.clear();
        }
        let target = ((t + 1 + self.cfg.delay_steps as u64) % n) as usize;
        let (range, loss) = (self.cfg.range, self.cfg.loss);
        for &(from, pos, a, b) in &self.outgoing.sent {
            let to = &mut self.receivers;
            to.clear();
            robots.for_each_within(pos, range, |k, _| {
                if k != from as usize {
                    to.push(k);
                }
            });
            to.sort_unstable(); // order of receivers must not depend on the grid
            let frame = &self.outgoing.bytes[a as usize..b as usize];
            for &k in to.iter() {
                if loss > 0.0 && self.rng.f32() < loss {
                    self.lost += 1;
                } else {
                    self.slots.0[target][k].push(frame);
                    self.delivered += 1;
                }
            }
        }
        self.outgoing.sent.clear();
        self.outgoing.bytes.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::v2;

    fn index(p: &[Vec2]) -> RobotIndex {
        let mut i = RobotIndex::new((v2(0.0, 0.0), v2(20.0, 20.0)), 2.0);
        i.rebuild(p.iter().copied());
        i
    }

    #[test]
    fn range_delay_and_loss() {
        let pos = [v2(1.0, 1.0), v2(3.0, 1.0), v2(15.0, 1.0)];
        let idx = index(&pos);
        let cfg = RadioConfig {
            range: 5.0,
            loss: 0.0,
            delay_steps: 2,
        };
        let mut r = Radio::new(&cfg, 3, Rng::new(1));
        r.send(0, pos[0], b"hello");
        r.end_step(0, &idx);
        assert!(r.inbox(1, 1).is_empty() && r.inbox(2, 1).is_empty());
        r.end_step(1, &idx);
        r.end_step(2, &idx);
        assert_eq!(
            r.inbox(3, 1).iter().collect::<Vec<_>>(),
            vec![&b"hello"[..]]
        );
        assert!(r.inbox(3, 0).is_empty(), "no echo to the sender");
        assert!(r.inbox(3, 2).is_empty(), "out of range");
        r.end_step(3, &idx);
        assert!(r.inbox(6, 1).is_empty(), "slot cleared after its step");

        let cfg = RadioConfig {
            range: 5.0,
            loss: 0.5,
            delay_steps: 0,
        };
        let mut r = Radio::new(&cfg, 3, Rng::new(1));
        for t in 0..1000 {
            r.send(0, pos[0], b"x");
            r.end_step(t, &idx);
        }
        assert!((400..600).contains(&r.lost), "{}", r.lost);
        assert_eq!(r.lost + r.delivered, 1000);
    }
}
