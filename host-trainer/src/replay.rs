//! The cloud's replay memory (Algorithm 2, line 5: "store sample in the memory").
//!
//! A fixed-capacity ring: once full, the oldest sample is overwritten, so memory use is set by
//! `learner.memory` alone and does not grow with the number of robots feeding it (paper Sec. III-A:
//! "the size of the memory ... will always be the same"). CMA-SA&CC stores one robot's transition
//! per slot (`width = 1`) from every robot; the multi-agent baselines store one joint step of all
//! `n` robots per slot (`width = n`), as their critics need every agent's sample of a step.
//!
//! Only finite samples get here (the learners check); the memory itself does no validation.

use crate::rng::Rng;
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

/// File magic of a saved memory ("CMARPL" + format version 1).
const MAGIC: &[u8; 8] = b"CMARPL\0\x01";
/// Bytes of one saved sample: 2 x OBS_DIM f32, 4 action bytes (a, a^j, a^j', pad), 3 f32.
const SAMPLE_BYTES: usize = 2 * OBS_DIM * 4 + 4 + 3 * 4;

impl Replay {
    /// The memory as bytes (for checkpoints): header (magic, width, capacity, head, len as u64
    /// little-endian), then every stored sample in slot order.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(40 + self.slots.len() * SAMPLE_BYTES);
        out.extend_from_slice(MAGIC);
        for v in [self.width, self.capacity, self.head, self.len()] {
            out.extend_from_slice(&(v as u64).to_le_bytes());
        }
        for s in &self.slots {
            for v in s.obs.iter().chain(&s.next_obs) {
                out.extend_from_slice(&v.to_le_bytes());
            }
            out.extend_from_slice(&[s.action, s.advised, s.next_advised, 0]);
            for v in [s.reward, s.terminal, s.collided] {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }

    /// Parses [`Replay::to_bytes`]; the width must match this memory's. The capacity is this
    /// memory's (a larger saved memory keeps its newest samples).
    pub fn from_bytes(&self, b: &[u8]) -> Result<Replay, String> {
        if b.len() < 40 || &b[..8] != MAGIC {
            return Err("not a replay memory file (bad magic or too short)".into());
        }
        let u = |i: usize| {
            let mut w = [0u8; 8];
            w.copy_from_slice(&b[8 + 8 * i..16 + 8 * i]);
            u64::from_le_bytes(w) as usize
        };
        let (width, capacity, head, len) = (u(0), u(1), u(2), u(3));
        if width != self.width {
            return Err(format!(
                "memory holds {width} samples per slot; this learner needs {}",
                self.width
            ));
        }
        let n = len
            .checked_mul(width)
            .filter(|&n| Some(40 + n * SAMPLE_BYTES) == Some(b.len()));
        let Some(n) = n else {
            return Err(format!(
                "length {} does not match {len} slots of {width} samples",
                b.len()
            ));
        };
        if len > capacity || head >= capacity.max(1) || (len < capacity && head != 0) {
            return Err(format!(
                "inconsistent header: len {len}, capacity {capacity}, head {head}"
            ));
        }
        let f = |o: usize| {
            let mut w = [0u8; 4];
            w.copy_from_slice(&b[o..o + 4]);
            f32::from_le_bytes(w)
        };
        let mut saved = Replay {
            width,
            capacity,
            head,
            slots: Vec::with_capacity(n),
        };
        for k in 0..n {
            let o = 40 + k * SAMPLE_BYTES;
            let mut s = Sample {
                obs: [0.0; OBS_DIM],
                next_obs: [0.0; OBS_DIM],
                action: b[o + 8 * OBS_DIM],
                advised: b[o + 8 * OBS_DIM + 1],
                next_advised: b[o + 8 * OBS_DIM + 2],
                reward: f(o + 8 * OBS_DIM + 4),
                terminal: f(o + 8 * OBS_DIM + 8),
                collided: f(o + 8 * OBS_DIM + 12),
            };
            for i in 0..OBS_DIM {
                s.obs[i] = f(o + 4 * i);
                s.next_obs[i] = f(o + 4 * (OBS_DIM + i));
            }
            let floats_ok = s
                .obs
                .iter()
                .chain(&s.next_obs)
                .chain(&[s.reward, s.terminal, s.collided])
                .all(|v| v.is_finite());
            let actions_ok = (s.action as usize) < shared::N_ACTIONS
                && (s.advised as usize) < shared::N_ACTIONS
                && ((s.next_advised as usize) < shared::N_ACTIONS
                    || s.next_advised == UNKNOWN_ACTION);
            if !(floats_ok && actions_ok) {
                return Err(format!(
                    "sample {k} holds a non-finite value or an action out of range"
                ));
            }
            saved.slots.push(s);
        }
        // Re-insert oldest first into a memory of this learner's capacity.
        let mut out = Replay::new(self.capacity, self.width);
        for i in 0..saved.len() {
            out.push(saved.get(i));
        }
        Ok(out)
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
    fn bytes_round_trip_keeps_order_and_refuses_garbage() {
        let mut r = Replay::new(4, 2);
        for k in 0..6 {
            r.push(&[s(k as f32), s(k as f32 + 100.0)]);
        }
        let bytes = r.to_bytes();
        let back = r.from_bytes(&bytes).unwrap();
        assert_eq!(back.len(), 4);
        for i in 0..4 {
            assert_eq!(back.get(i), r.get(i));
        }
        // A smaller memory keeps the newest samples.
        let small = Replay::new(2, 2).from_bytes(&bytes).unwrap();
        assert_eq!(small.get(0), r.get(2));
        assert!(Replay::new(4, 1).from_bytes(&bytes).is_err());
        assert!(r.from_bytes(&bytes[..bytes.len() - 1]).is_err());
        assert!(r.from_bytes(b"garbage").is_err());
        let mut bad = bytes.clone();
        bad[40] = 0xff;
        bad[41] = 0xff;
        bad[42] = 0xff;
        bad[43] = 0x7f; // obs[0] = NaN
        assert!(r.from_bytes(&bad).is_err());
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
