//! The `Transition` payload (kind 1): a fixed little-endian layout, not postcard.
//!
//! Why: a transition is the message every robot sends every step, and on a host
//! postcard's element-by-element serde of its 58 `f32` and 24 `u16` cost ~190 ns
//! to write and ~140 ns to read (measured, `docs/transport.md`), as much as the
//! shared-memory hop itself. With fixed offsets every field is one
//! `to_le_bytes` / `from_le_bytes` and each float array one straight copy (the
//! bytes of `[f32; 29]` on a little-endian CPU), and a payload of any other
//! length is rejected before a field is read.
//!
//! Layout ([`TRANSITION_BYTES`] = 314 bytes, all little endian, no padding):
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 2 | `robot` u16 |
//! | 2 | 4 | `step` u32 |
//! | 6 | 4 | `episode` u32 |
//! | 10 | 116 | `obs` 29 x f32 |
//! | 126 | 116 | `next_obs` 29 x f32 |
//! | 242 | 1 | `action` u8 |
//! | 243 | 1 | `policy_action` u8 |
//! | 244 | 1 | `advised_action` u8 |
//! | 245 | 4 | `reward` f32 |
//! | 249 | 1 | `flags` u8 |
//! | 250 | 12 | `pose` x, y, yaw: 3 x f32 |
//! | 262 | 48 | `ranges_mm` 24 x u16 |
//! | 310 | 4 | `policy_version` u32 |
//!
//! Reading checks only the length; the value ranges are [`Transition::validate`]'s
//! (the envelope's `decode` runs it on every message).

use crate::consts::{N_BEAMS, OBS_DIM};
use crate::messages::{Pose2, Transition};

/// Bytes of a `Transition` payload.
pub const TRANSITION_BYTES: usize = 2 + 4 + 4 + 8 * OBS_DIM + 3 + 4 + 1 + 12 + 2 * N_BEAMS + 4;

/// Writes `t` into the first [`TRANSITION_BYTES`] bytes of `out`; returns that
/// length, or `None` when `out` is shorter (nothing checked about `t`).
#[inline]
pub fn write_transition(t: &Transition, out: &mut [u8]) -> Option<usize> {
    let mut w: &mut [u8] = out.get_mut(..TRANSITION_BYTES)?;
    put(&mut w, t.robot.to_le_bytes())?;
    put(&mut w, t.step.to_le_bytes())?;
    put(&mut w, t.episode.to_le_bytes())?;
    put_f32s(&mut w, &t.obs)?;
    put_f32s(&mut w, &t.next_obs)?;
    put(&mut w, [t.action, t.policy_action, t.advised_action])?;
    put(&mut w, t.reward.to_le_bytes())?;
    put(&mut w, [t.flags])?;
    put_f32s(&mut w, &[t.pose.x, t.pose.y, t.pose.yaw])?;
    let (ranges, mut w) = w.split_at_mut_checked(2 * N_BEAMS)?;
    for (c, r) in ranges.chunks_exact_mut(2).zip(&t.ranges_mm) {
        c.copy_from_slice(&r.to_le_bytes());
    }
    put(&mut w, t.policy_version.to_le_bytes())?;
    w.is_empty().then_some(TRANSITION_BYTES)
}

/// Reads a whole `Transition` payload: `None` unless `p` is exactly
/// [`TRANSITION_BYTES`] long. Every other byte string gives a `Transition`
/// (whose values the caller still has to [`validate`](Transition::validate)).
#[inline]
pub fn read_transition(p: &[u8]) -> Option<Transition> {
    if p.len() != TRANSITION_BYTES {
        return None;
    }
    let mut r = p;
    let robot = u16::from_le_bytes(take(&mut r)?);
    let step = u32::from_le_bytes(take(&mut r)?);
    let episode = u32::from_le_bytes(take(&mut r)?);
    let obs = take_f32s::<OBS_DIM>(&mut r)?;
    let next_obs = take_f32s::<OBS_DIM>(&mut r)?;
    let [action, policy_action, advised_action] = take(&mut r)?;
    let reward = f32::from_le_bytes(take(&mut r)?);
    let [flags] = take(&mut r)?;
    let [x, y, yaw] = take_f32s::<3>(&mut r)?;
    let (ranges, mut r) = r.split_at_checked(2 * N_BEAMS)?;
    let mut ranges_mm = [0u16; N_BEAMS];
    for (o, c) in ranges_mm.iter_mut().zip(ranges.chunks_exact(2)) {
        // In bounds: `chunks_exact(2)` yields 2-byte chunks only.
        *o = u16::from_le_bytes([c[0], c[1]]);
    }
    let policy_version = u32::from_le_bytes(take(&mut r)?);
    if !r.is_empty() {
        return None;
    }
    Some(Transition {
        robot,
        step,
        episode,
        obs,
        next_obs,
        action,
        policy_action,
        advised_action,
        reward,
        flags,
        pose: Pose2 { x, y, yaw },
        ranges_mm,
        policy_version,
    })
}

/// Copies `bytes` to the front of `w` and moves `w` past them.
fn put<const N: usize>(w: &mut &mut [u8], bytes: [u8; N]) -> Option<()> {
    let (head, tail) = core::mem::take(w).split_first_chunk_mut::<N>()?;
    *head = bytes;
    *w = tail;
    Some(())
}

/// Writes `vals` as consecutive little-endian `f32` (the compiler turns the loop
/// into one copy on a little-endian target) and moves `w` past them.
fn put_f32s(w: &mut &mut [u8], vals: &[f32]) -> Option<()> {
    let (head, tail) = core::mem::take(w).split_at_mut_checked(4 * vals.len())?;
    for (c, v) in head.chunks_exact_mut(4).zip(vals) {
        c.copy_from_slice(&v.to_le_bytes());
    }
    *w = tail;
    Some(())
}

/// The first `N` bytes of `r`; moves `r` past them.
fn take<const N: usize>(r: &mut &[u8]) -> Option<[u8; N]> {
    let (head, tail) = r.split_first_chunk::<N>()?;
    *r = tail;
    Some(*head)
}

/// `N` consecutive little-endian `f32` from the front of `r`; moves `r` past them.
fn take_f32s<const N: usize>(r: &mut &[u8]) -> Option<[f32; N]> {
    let (head, tail) = r.split_at_checked(4 * N)?;
    let mut out = [0f32; N];
    for (o, c) in out.iter_mut().zip(head.chunks_exact(4)) {
        // In bounds: `chunks_exact(4)` yields 4-byte chunks only (and no early
        // exit, so the loop is one straight copy).
        *o = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
    }
    *r = tail;
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::flags;

    fn transition() -> Transition {
        Transition {
            robot: 0x0102,
            step: 0x0304_0506,
            episode: 7,
            obs: core::array::from_fn(|i| i as f32 * 0.5),
            next_obs: core::array::from_fn(|i| -(i as f32)),
            action: 4,
            policy_action: 0,
            advised_action: 2,
            reward: -1.0,
            flags: flags::DONE | flags::COLLISION,
            pose: Pose2 {
                x: 1.0,
                y: -2.0,
                yaw: 0.5,
            },
            ranges_mm: core::array::from_fn(|i| 3500 + i as u16),
            policy_version: 0xdead_beef,
        }
    }

    #[test]
    fn size_is_the_documented_one() {
        assert_eq!(TRANSITION_BYTES, 314);
    }

    #[test]
    fn fields_sit_at_the_documented_offsets() {
        let t = transition();
        let mut b = [0u8; TRANSITION_BYTES];
        assert_eq!(write_transition(&t, &mut b), Some(TRANSITION_BYTES));
        assert_eq!(&b[0..2], &[0x02, 0x01]);
        assert_eq!(&b[2..6], &[0x06, 0x05, 0x04, 0x03]);
        assert_eq!(&b[6..10], &[7, 0, 0, 0]);
        assert_eq!(&b[10..14], &0.0f32.to_le_bytes());
        assert_eq!(&b[14..18], &0.5f32.to_le_bytes());
        assert_eq!(&b[122..126], &14.0f32.to_le_bytes());
        assert_eq!(&b[126..130], &(-0.0f32).to_le_bytes());
        assert_eq!(&b[238..242], &(-28.0f32).to_le_bytes());
        assert_eq!(&b[242..245], &[4, 0, 2]);
        assert_eq!(&b[245..249], &[0x00, 0x00, 0x80, 0xbf]); // -1.0
        assert_eq!(b[249], 3);
        assert_eq!(&b[250..254], &1.0f32.to_le_bytes());
        assert_eq!(&b[254..258], &(-2.0f32).to_le_bytes());
        assert_eq!(&b[258..262], &0.5f32.to_le_bytes());
        assert_eq!(&b[262..264], &3500u16.to_le_bytes());
        assert_eq!(&b[308..310], &3523u16.to_le_bytes());
        assert_eq!(&b[310..314], &[0xef, 0xbe, 0xad, 0xde]);
        assert_eq!(read_transition(&b), Some(t));
    }

    #[test]
    fn short_buffers_and_wrong_lengths_are_refused() {
        let t = transition();
        let mut b = [0u8; TRANSITION_BYTES + 1];
        for n in 0..TRANSITION_BYTES {
            assert_eq!(write_transition(&t, &mut b[..n]), None, "len {n}");
            assert_eq!(read_transition(&b[..n]), None, "len {n}");
        }
        assert_eq!(write_transition(&t, &mut b), Some(TRANSITION_BYTES));
        assert_eq!(read_transition(&b), None, "one trailing byte");
        assert_eq!(read_transition(&b[..TRANSITION_BYTES]), Some(t));
    }
}
