//! The size table of `docs/wire.md` against real encodes: for every kind the
//! smallest and the largest valid message are built, encoded, and their sizes
//! must equal the table's. (`proptest_wire.rs` checks random messages stay
//! inside the same bounds, so "min" and "max" really are bounds.)

mod common;

use common::{doc_sizes, row};
use shared::envelope::HEADER_LEN;
use shared::*;

fn frame_len(m: &Message) -> usize {
    let mut buf = [0u8; MAX_FRAME];
    let key = AuthKey::new([7; 32]);
    let n = encode(m, u64::MAX, u64::MAX, &key, &mut buf).expect("encode");
    let (_, back) = decode(&buf[..n], u64::MAX, &key).expect("decode");
    assert_eq!(&back, m);
    n
}

fn layers(dims: &[u16]) -> heapless::Vec<LayerShape, MAX_LAYERS> {
    dims.windows(2)
        .map(|w| LayerShape {
            inputs: w[0],
            outputs: w[1],
        })
        .collect()
}

/// (smallest, largest) valid message of each kind.
fn extremes(kind: Kind) -> (Message, Message) {
    match kind {
        Kind::Transition => {
            let t = |v: u32, r: u16| Transition {
                robot: v as u16,
                step: v,
                episode: v,
                obs: [0.0; OBS_DIM],
                next_obs: [0.0; OBS_DIM],
                action: 0,
                policy_action: 0,
                advised_action: 0,
                reward: 0.0,
                flags: 0,
                pose: Pose2::default(),
                ranges_mm: [r; N_BEAMS],
                policy_version: v,
            };
            let mut max = t(u32::MAX, u16::MAX);
            max.robot = u16::MAX;
            (Message::Transition(t(0, 0)), Message::Transition(max))
        }
        Kind::PolicyHeader => {
            let min = PolicyHeader {
                target: 0,
                version: 0,
                layers: layers(&[OBS_DIM as u16, N_ACTIONS as u16]),
                input_shift: 0,
                blob_len: 1,
                chunk_count: 1,
                blob_sha256: [0; 32],
            };
            let max = PolicyHeader {
                target: u16::MAX,
                version: u32::MAX,
                layers: layers(&[
                    OBS_DIM as u16,
                    u16::MAX,
                    u16::MAX,
                    u16::MAX,
                    N_ACTIONS as u16,
                ]),
                input_shift: MAX_INPUT_SHIFT,
                blob_len: u16::MAX as u32 * CHUNK_BYTES as u32,
                chunk_count: u16::MAX,
                blob_sha256: [0xff; 32],
            };
            (Message::PolicyHeader(min), Message::PolicyHeader(max))
        }
        Kind::PolicyChunk => {
            let min = PolicyChunk {
                target: 0,
                version: 0,
                index: 0,
                count: 1,
                bytes: heapless::Vec::from_slice(&[0]).unwrap(),
            };
            let mut full = heapless::Vec::new();
            full.resize(CHUNK_BYTES, 0xff).unwrap();
            let max = PolicyChunk {
                target: u16::MAX,
                version: u32::MAX,
                index: u16::MAX - 1,
                count: u16::MAX,
                bytes: full,
            };
            (Message::PolicyChunk(min), Message::PolicyChunk(max))
        }
        Kind::MapTile => {
            let min = MapTile::new(0, 0, 0, 1, 1).unwrap();
            let max = MapTile::new(
                u32::MAX,
                i16::MIN,
                i16::MIN,
                TILE_CELLS as u8,
                TILE_CELLS as u8,
            )
            .unwrap();
            (Message::MapTile(min), Message::MapTile(max))
        }
        Kind::UpdateRequest => {
            let u = |robot, have_version| UpdateRequest {
                robot,
                reason: UpdateReason::MissingChunks,
                have_version,
            };
            (
                Message::UpdateRequest(u(0, 0)),
                Message::UpdateRequest(u(u16::MAX, u32::MAX)),
            )
        }
        Kind::PoseForecast => {
            let p = |robot, step| PoseForecast {
                robot,
                step,
                x: 0.0,
                y: 0.0,
                pred_x: 0.0,
                pred_y: 0.0,
                priority: false,
            };
            (
                Message::PoseForecast(p(0, 0)),
                Message::PoseForecast(p(u16::MAX, u32::MAX)),
            )
        }
        Kind::Heartbeat => {
            let h = |v| Heartbeat {
                role: Role::Trainer,
                step: v,
                time_ms: v,
                rejected: v,
            };
            (Message::Heartbeat(h(0)), Message::Heartbeat(h(u64::MAX)))
        }
    }
}

#[test]
fn table_covers_every_kind_once() {
    let rows = doc_sizes();
    assert_eq!(
        rows.len(),
        Kind::ALL.len(),
        "one row per kind in docs/wire.md"
    );
    for k in Kind::ALL {
        assert_eq!(rows.iter().filter(|r| r.kind == k).count(), 1, "{k:?}");
    }
}

#[test]
fn table_matches_real_encodes() {
    for kind in Kind::ALL {
        let r = row(kind);
        let (min, max) = extremes(kind);
        assert_eq!(r.tag, kind.tag_len(), "{kind:?} tag");
        let (fmin, fmax) = (frame_len(&min), frame_len(&max));
        assert_eq!(
            r.frame_min, fmin,
            "{kind:?} frame min (docs/wire.md vs encode)"
        );
        assert_eq!(
            r.frame_max, fmax,
            "{kind:?} frame max (docs/wire.md vs encode)"
        );
        assert_eq!(
            r.payload_min,
            fmin - HEADER_LEN - r.tag,
            "{kind:?} payload min"
        );
        assert_eq!(
            r.payload_max,
            fmax - HEADER_LEN - r.tag,
            "{kind:?} payload max"
        );
    }
}

#[test]
fn max_frame_holds_every_message() {
    let largest = doc_sizes().iter().map(|r| r.frame_max).max().unwrap();
    assert!(
        largest <= MAX_FRAME,
        "largest frame {largest} > MAX_FRAME {MAX_FRAME}"
    );
    let quoted = format!("`MAX_FRAME` = {MAX_FRAME}");
    assert!(
        common::WIRE_MD.contains(&quoted),
        "docs/wire.md quotes {quoted}"
    );
}

#[test]
fn the_extremes_are_valid_and_just_so() {
    // One step past each extreme is invalid, so the table's bounds are tight
    // for the validated ranges (not just for what serde could carry).
    let Message::PolicyChunk(mut c) = extremes(Kind::PolicyChunk).1 else {
        unreachable!()
    };
    c.index = c.count;
    assert!(!c.validate());
    let Message::PolicyHeader(mut h) = extremes(Kind::PolicyHeader).1 else {
        unreachable!()
    };
    h.blob_len += 1;
    assert!(!h.validate());
    assert!(MapTile::new(0, 0, 0, TILE_CELLS as u8 + 1, 1).is_none());
}
