//! The cloud's replay memory (Algorithm 2, line 5: "store sample in the memory").
//!
//! A fixed-capacity ring: once full, the oldest sample is overwritten, so memory use is set by
//! `learner.memory` alone and does not grow with the number of robots feeding it (paper Sec. III-A:
//! "the size of the memory ... will always be the same"). CMA-SA&CC stores one robot's transition
//! per slot (`width = 1`) from every robot; the multi-agent baselines store one joint step of all
//! `n` robots per slot (`width = n`), as their critics need every agent's sample of a step.
//!
//! Only finite samples get here (the learners check); the memory itself does no validation.

use crate::learners::rng::Rng;
use shared::OBS_DIM;
use tch::{Device, Tensor};

/// `next_advised` when the advised action at s' is not known (see `NextAdvice`).
pub const UNKNOWN_ACTION: u8 = u8::MAX;

/// One robot's transition as the learners train on it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub obs: [f32; OBS_DIM],
    pub next_obs: [f32; OBS_DIM],
    /// Executed action a_t.
    pub action: u8,
    /// Self-advice action a^j_t.
    pub advised: u8,
    /// a^j_{t+1}, or [`UNKNOWN_ACTION`].
    pub next_advised: u8,
    /// r_t, already multiplied by `reward_scale`.
    pub reward: f32,
    /// 1 when s' is terminal (no bootstrap), else 0.
    pub terminal: f32,
    /// 1 when the robot collided in this step (MADPG-TDEC's team reward), else 0.
    pub collided: f32,
}

/// A minibatch as tensors, agent-major: `obs` is `[width, batch, OBS_DIM]`, actions are int64
/// `[width, batch]`, the rest float `[width, batch]`.
#[derive(Debug)]
pub struct Batch {
    pub obs: Tensor,
    pub next_obs: Tensor,
    pub action: Tensor,
    pub advised: Tensor,
    pub next_advised: Tensor,
    /// 1 where `next_advised` is known.
    pub next_advised_known: Tensor,
    pub reward: Tensor,
    pub terminal: Tensor,
    pub collided: Tensor,
}

/// Fixed-capacity ring of `width`-sample slots.
#[derive(Debug)]
pub struct Replay {
    width: usize,
    capacity: usize,
    /// Next slot to write once full.
    head: usize,
    slots: Vec<Sample>,
}

impl Replay {
    /// Storage grows with use up to `capacity` slots and never beyond.
    pub fn new(capacity: usize, width: usize) -> Self {
        Self {
            width,
            capacity,
            head: 0,
            slots: Vec::new(),
        }
    }

    /// Slots filled (at most `capacity`).
    pub fn len(&self) -> usize {
        self.slots.len() / self.width
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    pub fn width(&self) -> usize {
        self.width
    }

    /// Stores one slot (`joint.len() == width`), overwriting the oldest when full.
    pub fn push(&mut self, joint: &[Sample]) {
        debug_assert_eq!(joint.len(), self.width);
        if joint.len() != self.width {
            return;
        }
        if self.len() < self.capacity {
            self.slots.extend_from_slice(joint);
        } else {
            let at = self.head * self.width;
            self.slots[at..at + self.width].copy_from_slice(joint);
            self.head = (self.head + 1) % self.capacity;
        }
    }

    /// The slot at `i` (0 = oldest stored).
    pub fn get(&self, i: usize) -> &[Sample] {
        let n = self.len();
        let slot = if n < self.capacity {
            i
        } else {
            (self.head + i) % self.capacity
        };
        &self.slots[slot * self.width..(slot + 1) * self.width]
    }

    /// `batch` slots drawn uniformly with replacement, as tensors on `device`.
    /// `None` while fewer than `batch` slots are stored.
    pub fn sample(&self, rng: &mut Rng, batch: usize, device: Device) -> Option<Batch> {
        let n = self.len();
        if n < batch || batch == 0 {
            return None;
        }
        let idx: Vec<usize> = (0..batch).map(|_| rng.below(n)).collect();
        let (w, b) = (self.width, batch);
        let mut obs = Vec::with_capacity(w * b * OBS_DIM);
        let mut next_obs = Vec::with_capacity(w * b * OBS_DIM);
        let mut action = Vec::with_capacity(w * b);
        let mut advised = Vec::with_capacity(w * b);
        let mut next_adv = Vec::with_capacity(w * b);
        let mut known = Vec::with_capacity(w * b);
        let mut reward = Vec::with_capacity(w * b);
        let mut terminal = Vec::with_capacity(w * b);
        let mut collided = Vec::with_capacity(w * b);
        for a in 0..w {
            for &i in &idx {
                let s = &self.slots[i * w + a];
                obs.extend_from_slice(&s.obs);
                next_obs.extend_from_slice(&s.next_obs);
                action.push(s.action as i64);
                advised.push(s.advised as i64);
                let k = s.next_advised != UNKNOWN_ACTION;
                next_adv.push(if k { s.next_advised as i64 } else { 0 });
                known.push(k as u8 as f32);
                reward.push(s.reward);
                terminal.push(s.terminal);
                collided.push(s.collided);
            }
        }
        let (wi, bi, d) = (w as i64, b as i64, OBS_DIM as i64);
        let f = |v: &[f32], shape: &[i64]| Tensor::from_slice(v).view(shape).to_device(device);
        let l = |v: &[i64]| Tensor::from_slice(v).view([wi, bi]).to_device(device);
        Some(Batch {
            obs: f(&obs, &[wi, bi, d]),
            next_obs: f(&next_obs, &[wi, bi, d]),
            action: l(&action),
            advised: l(&advised),
            next_advised: l(&next_adv),
            next_advised_known: f(&known, &[wi, bi]),
            reward: f(&reward, &[wi, bi]),
            terminal: f(&terminal, &[wi, bi]),
            collided: f(&collided, &[wi, bi]),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(k: f32) -> Sample {
        Sample {
            obs: [k; OBS_DIM],
            next_obs: [k + 0.5; OBS_DIM],
            action: (k as u8) % 5,
            advised: 0,
            next_advised: UNKNOWN_ACTION,
            reward: k,
            terminal: 0.0,
            collided: 0.0,
        }
    }

    #[test]
    fn ring_overwrites_oldest_and_never_grows() {
        let mut r = Replay::new(3, 1);
        for k in 0..7 {
            r.push(&[s(k as f32)]);
        }
        assert_eq!(r.len(), 3);
        let kept: Vec<f32> = (0..3).map(|i| r.get(i)[0].reward).collect();
        assert_eq!(kept, vec![4.0, 5.0, 6.0]);
        assert!(r.slots.capacity() < 16);
    }

    #[test]
    fn sample_needs_a_full_batch_and_keeps_joint_slots_together() {
        let mut r = Replay::new(10, 2);
        let mut rng = Rng::new(1);
        r.push(&[s(1.0), s(2.0)]);
        assert!(r.sample(&mut rng, 2, Device::Cpu).is_none());
        r.push(&[s(3.0), s(4.0)]);
        let b = r.sample(&mut rng, 8, Device::Cpu);
        assert!(b.is_none());
        for k in 0..4 {
            r.push(&[s(10.0 + 2.0 * k as f32), s(11.0 + 2.0 * k as f32)]);
        }
        let b = r.sample(&mut rng, 6, Device::Cpu).unwrap();
        assert_eq!(b.obs.size(), vec![2, 6, OBS_DIM as i64]);
        // Agent 1's reward is agent 0's + 1 in every slot: the pairing survived sampling.
        let r0 = Vec::<f32>::try_from(&b.reward.get(0)).unwrap();
        let r1 = Vec::<f32>::try_from(&b.reward.get(1)).unwrap();
        assert!(
            r0.iter().zip(&r1).all(|(a, b)| (b - a - 1.0).abs() < 1e-6),
            "{r0:?} {r1:?}"
        );
        let known = Vec::<f32>::try_from(&b.next_advised_known.flatten(0, -1)).unwrap();
        assert!(known.iter().all(|&k| k == 0.0));
    }
}
