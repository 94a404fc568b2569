//! Property tests of the wire: every message kind round-trips; random and
//! mutated bytes give an error or an equal message, never a panic; any single
//! bit flip of any frame, and any frame under another key, is rejected.

mod common;

use proptest::prelude::*;
use shared::envelope::{seal, HEADER_LEN};
use shared::*;

const KEY_BYTES: [u8; 32] = [0x42; 32];

fn key() -> &'static AuthKey {
    static K: std::sync::OnceLock<AuthKey> = std::sync::OnceLock::new();
    K.get_or_init(|| AuthKey::new(KEY_BYTES))
}

fn finite() -> impl Strategy<Value = f32> {
    use proptest::num::f32 as f;
    f::POSITIVE | f::NEGATIVE | f::NORMAL | f::SUBNORMAL | f::ZERO
}

fn action() -> impl Strategy<Value = u8> {
    0..N_ACTIONS as u8
}

fn arb_transition() -> impl Strategy<Value = Transition> {
    (
        (any::<u16>(), any::<u32>(), any::<u32>()),
        (
            prop::array::uniform29(finite()),
            prop::array::uniform29(finite()),
        ),
        (action(), action(), action(), finite(), 0..=flags::ALL),
        (
            (finite(), finite(), finite()),
            prop::array::uniform24(any::<u16>()),
            any::<u32>(),
        ),
    )
        .prop_map(
            |(
                (robot, step, episode),
                (obs, next_obs),
                (a, pa, aa, reward, fl),
                ((x, y, yaw), ranges_mm, pv),
            )| {
                Transition {
                    robot,
                    step,
                    episode,
                    obs,
                    next_obs,
                    action: a,
                    policy_action: pa,
                    advised_action: aa,
                    reward,
                    flags: fl,
                    pose: Pose2 { x, y, yaw },
                    ranges_mm,
                    policy_version: pv,
                }
            },
        )
}

/// The `Transition` payload as `docs/wire.md` lists it, field by field: a
/// reference for `shared::transition_wire` written independently of it.
fn reference_transition_payload(t: &Transition) -> Vec<u8> {
    let mut v = Vec::new();
    v.extend_from_slice(&t.robot.to_le_bytes());
    v.extend_from_slice(&t.step.to_le_bytes());
    v.extend_from_slice(&t.episode.to_le_bytes());
    for x in t.obs.iter().chain(&t.next_obs) {
        v.extend_from_slice(&x.to_bits().to_le_bytes());
    }
    v.extend_from_slice(&[t.action, t.policy_action, t.advised_action]);
    v.extend_from_slice(&t.reward.to_bits().to_le_bytes());
    v.push(t.flags);
    for x in [t.pose.x, t.pose.y, t.pose.yaw] {
        v.extend_from_slice(&x.to_bits().to_le_bytes());
    }
    for r in t.ranges_mm {
        v.extend_from_slice(&r.to_le_bytes());
    }
    v.extend_from_slice(&t.policy_version.to_le_bytes());
    v
}

fn arb_policy_header() -> impl Strategy<Value = PolicyHeader> {
    (
        any::<u16>(),
        any::<u32>(),
        prop::collection::vec(1..=u16::MAX, 0..MAX_LAYERS),
        0..=MAX_INPUT_SHIFT,
        1..=(u16::MAX as u32 * CHUNK_BYTES as u32),
        any::<[u8; 32]>(),
    )
        .prop_map(
            |(target, version, hidden, input_shift, blob_len, blob_sha256)| {
                let mut dims = vec![OBS_DIM as u16];
                dims.extend(hidden);
                dims.push(N_ACTIONS as u16);
                PolicyHeader {
                    target,
                    version,
                    layers: dims
                        .windows(2)
                        .map(|w| LayerShape {
                            inputs: w[0],
                            outputs: w[1],
                        })
                        .collect(),
                    input_shift,
                    blob_len,
                    chunk_count: chunk_count_for(blob_len).unwrap(),
                    blob_sha256,
                }
            },
        )
}

fn arb_policy_chunk() -> impl Strategy<Value = PolicyChunk> {
    (any::<u16>(), any::<u32>(), 1..=u16::MAX)
        .prop_flat_map(|(target, version, count)| {
            (Just(target), Just(version), 0..count, Just(count))
        })
        .prop_flat_map(|(target, version, index, count)| {
            let len = if index + 1 == count {
                1..=CHUNK_BYTES
            } else {
                CHUNK_BYTES..=CHUNK_BYTES
            };
            (
                Just(target),
                Just(version),
                Just(index),
                Just(count),
                prop::collection::vec(any::<u8>(), len),
            )
        })
        .prop_map(|(target, version, index, count, bytes)| PolicyChunk {
            target,
            version,
            index,
            count,
            bytes: heapless::Vec::from_slice(&bytes).unwrap(),
        })
}

fn arb_map_tile() -> impl Strategy<Value = MapTile> {
    (1..=TILE_CELLS as u8, 1..=TILE_CELLS as u8)
        .prop_flat_map(|(w, h)| {
            (
                any::<u32>(),
                i16::MIN..=(i16::MAX - w as i16 + 1),
                i16::MIN..=(i16::MAX - h as i16 + 1),
                Just(w),
                Just(h),
                prop::collection::vec(0u8..3, w as usize * h as usize),
            )
        })
        .prop_map(|(version, ox, oy, w, h, codes)| {
            let mut t = MapTile::new(version, ox, oy, w, h).unwrap();
            for (i, c) in codes.iter().enumerate() {
                let cell = Cell::from_bits(*c).unwrap();
                assert!(t.set_cell(i % w as usize, i / w as usize, cell));
            }
            t
        })
}

fn arb_update_request() -> impl Strategy<Value = UpdateRequest> {
    let reason = prop_oneof![
        Just(UpdateReason::Collision),
        Just(UpdateReason::Startup),
        Just(UpdateReason::MissingChunks)
    ];
    (any::<u16>(), reason, any::<u32>()).prop_map(|(robot, reason, have_version)| UpdateRequest {
        robot,
        reason,
        have_version,
    })
}

fn arb_pose_forecast() -> impl Strategy<Value = PoseForecast> {
    (
        any::<u16>(),
        any::<u32>(),
        finite(),
        finite(),
        finite(),
        finite(),
        any::<bool>(),
    )
        .prop_map(
            |(robot, step, x, y, pred_x, pred_y, priority)| PoseForecast {
                robot,
                step,
                x,
                y,
                pred_x,
                pred_y,
                priority,
            },
        )
}

fn arb_heartbeat() -> impl Strategy<Value = Heartbeat> {
    (
        prop_oneof![Just(Role::Sim), Just(Role::Trainer)],
        any::<u64>(),
        any::<u64>(),
        any::<u64>(),
    )
        .prop_map(|(role, step, time_ms, rejected)| Heartbeat {
            role,
            step,
            time_ms,
            rejected,
        })
}

fn arb_message() -> impl Strategy<Value = Message> {
    prop_oneof![
        arb_transition().prop_map(Message::Transition),
        arb_policy_header().prop_map(Message::PolicyHeader),
        arb_policy_chunk().prop_map(Message::PolicyChunk),
        arb_map_tile().prop_map(Message::MapTile),
        arb_update_request().prop_map(Message::UpdateRequest),
        arb_pose_forecast().prop_map(Message::PoseForecast),
        arb_heartbeat().prop_map(Message::Heartbeat),
    ]
}

fn frame(m: &Message, run: u64, seq: u64) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME];
    let n = encode(m, run, seq, key(), &mut buf).expect("valid message encodes");
    buf[..n].to_vec()
}

/// Decoding must either fail or give a message that validates and survives
/// encode -> decode unchanged (decode accepts nothing encode would not send).
fn check_decode(bytes: &[u8], run: u64, k: &AuthKey) -> Option<(Header, Message)> {
    check_decode_transition_agrees(bytes, run, k);
    let (h, m) = decode(bytes, run, k).ok()?;
    assert!(m.validate());
    assert_eq!(Kind::of(&m), h.kind);
    assert_eq!(h.run_id, run);
    let again = frame(&m, run, h.seq);
    assert_eq!(decode(&again, run, key()), Ok((h, m.clone())));
    Some((h, m))
}

/// `decode_transition` gives exactly what `decode` gives for transition frames
/// (message or error) and for every frame whose envelope (header, length, run,
/// tag) is rejected; a frame of another kind with a sound envelope is `BadKind`.
fn check_decode_transition_agrees(bytes: &[u8], run: u64, key: &AuthKey) {
    let fast = decode_transition(bytes, run, key);
    let is_transition = bytes.get(1) == Some(&(Kind::Transition as u8));
    match decode(bytes, run, key) {
        Ok((h, Message::Transition(t))) => assert_eq!(fast, Ok((h, t))),
        Err(e) if is_transition => assert_eq!(fast, Err(e)),
        Ok(_) | Err(WireError::BadPayload | WireError::BadValue) => {
            assert_eq!(fast, Err(WireError::BadKind(bytes[1])))
        }
        Err(e) => assert_eq!(fast, Err(e)),
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1024, ..ProptestConfig::default() })]

    #[test]
    fn every_kind_round_trips(m in arb_message(), run in any::<u64>(), seq in any::<u64>()) {
        let kind = Kind::of(&m);
        let f = frame(&m, run, seq);
        let (h, back) = decode(&f, run, key()).unwrap();
        prop_assert_eq!(h, Header { run_id: run, seq, kind });
        check_decode_transition_agrees(&f, run, key());
        prop_assert_eq!(&back, &m);
        // The frame size lies within the docs/wire.md table's bounds.
        let r = common::row(kind);
        prop_assert!((r.frame_min..=r.frame_max).contains(&f.len()), "{:?} {} not in {:?}", kind, f.len(), r);
        // Every kind is tagged under the key: under another key it is BadAuth.
        let other = AuthKey::new([0x43; 32]);
        prop_assert_eq!(decode(&f, run, &other), Err(WireError::BadAuth));
    }

    #[test]
    fn transition_payload_is_the_documented_layout_and_round_trips(t in arb_transition(), run in any::<u64>()) {
        use shared::transition_wire::{read_transition, write_transition, TRANSITION_BYTES};
        let want = reference_transition_payload(&t);
        prop_assert_eq!(want.len(), TRANSITION_BYTES);
        let mut buf = [0u8; TRANSITION_BYTES];
        prop_assert_eq!(write_transition(&t, &mut buf), Some(TRANSITION_BYTES));
        prop_assert_eq!(&buf[..], &want[..]);
        prop_assert_eq!(read_transition(&buf), Some(t.clone()));
        // And inside the envelope: exactly those bytes between header and tag.
        let f = frame(&Message::Transition(t.clone()), run, 1);
        prop_assert_eq!(&f[HEADER_LEN..f.len() - 16], &want[..]);
        prop_assert_eq!(decode(&f, run, key()).map(|(_, m)| m), Ok(Message::Transition(t)));
    }

    #[test]
    fn any_transition_sized_payload_reads_back_to_the_same_bytes(
        bytes in prop::collection::vec(any::<u8>(), shared::transition_wire::TRANSITION_BYTES),
    ) {
        // Every 314-byte string is some Transition (NaNs, bad actions and all:
        // the ranges are validate's job), and writing it gives the same bytes.
        use shared::transition_wire::{read_transition, write_transition, TRANSITION_BYTES};
        let t = read_transition(&bytes).expect("any 314 bytes read");
        let mut back = [0u8; TRANSITION_BYTES];
        prop_assert_eq!(write_transition(&t, &mut back), Some(TRANSITION_BYTES));
        prop_assert_eq!(&back[..], &bytes[..]);
        // Framed, it decodes exactly when it validates.
        let mut buf = [0u8; MAX_FRAME];
        let n = seal(Kind::Transition, 1, 0, &bytes, key(), &mut buf).unwrap();
        match decode(&buf[..n], 1, key()) {
            Ok((_, Message::Transition(d))) => {
                prop_assert!(t.validate());
                prop_assert_eq!(reference_transition_payload(&d), bytes);
            }
            Ok(other) => prop_assert!(false, "decoded as {:?}", other),
            Err(e) => {
                prop_assert!(!t.validate());
                prop_assert_eq!(e, WireError::BadValue);
            }
        }
    }

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..1200), run in any::<u64>()) {
        check_decode(&bytes, run, key());
    }

    #[test]
    fn random_bytes_behind_a_plausible_header_never_panic(
        kind in prop::sample::select(Kind::ALL.to_vec()),
        body in prop::collection::vec(any::<u8>(), 0..1200),
        run in any::<u64>(),
    ) {
        // A well-formed header (right version, kind, length) so the random
        // bytes reach the tag check; they must still fail there.
        let n = body.len().saturating_sub(kind.tag_len());
        let mut f = vec![PROTOCOL_VERSION, kind as u8];
        f.extend_from_slice(&run.to_le_bytes());
        f.extend_from_slice(&[0; 8]);
        f.extend_from_slice(&(n as u16).to_le_bytes());
        f.extend_from_slice(&body);
        prop_assert!(decode(&f, run, key()).is_err());
    }

    #[test]
    fn resealed_random_payloads_give_err_or_valid(
        kind in prop::sample::select(Kind::ALL.to_vec()),
        payload in prop::collection::vec(any::<u8>(), 0..1100),
    ) {
        // With a correct tag around arbitrary payload bytes, the payload
        // parser (postcard, or the fixed transition layout) and the value
        // checks are what stands between bytes and a message.
        let mut buf = vec![0u8; 2048];
        let n = seal(kind, 9, 1, &payload, key(), &mut buf).unwrap();
        check_decode(&buf[..n], 9, key());
    }

    #[test]
    fn resealed_mutated_payloads_give_err_or_valid(
        m in arb_message(),
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>(), 0u8..4), 1..6),
    ) {
        let f = frame(&m, 5, 0);
        let kind = Kind::of(&m);
        let mut p = f[HEADER_LEN..f.len() - kind.tag_len()].to_vec();
        for (at, byte, op) in edits {
            let i = at.index(p.len() + 1);
            match op {
                0 if i < p.len() => p[i] ^= byte | 1,
                1 => p.insert(i, byte),
                2 if i < p.len() => { p.remove(i); }
                _ => p.truncate(i),
            }
        }
        let mut buf = vec![0u8; 2048];
        let n = seal(kind, 5, 0, &p, key(), &mut buf).unwrap();
        check_decode(&buf[..n], 5, key());
    }

    #[test]
    fn any_single_bit_flip_is_rejected(m in arb_message(), bit in any::<prop::sample::Index>()) {
        // Both MACs reject every change (a forgery succeeds with probability
        // 2^-128 or less); past the header a flip only breaks the tag.
        let mut f = frame(&m, 3, 4);
        let b = bit.index(f.len() * 8);
        f[b / 8] ^= 1 << (b % 8);
        prop_assert!(decode(&f, 3, key()).is_err());
        if b / 8 >= HEADER_LEN {
            prop_assert_eq!(decode(&f, 3, key()), Err(WireError::BadAuth));
        }
    }

    #[test]
    fn authenticated_frames_reject_any_bit_flip(
        m in prop_oneof![
            arb_policy_header().prop_map(Message::PolicyHeader),
            arb_policy_chunk().prop_map(Message::PolicyChunk),
            arb_map_tile().prop_map(Message::MapTile),
        ],
        bit in any::<prop::sample::Index>(),
    ) {
        let mut f = frame(&m, 3, 4);
        let b = bit.index(f.len() * 8);
        f[b / 8] ^= 1 << (b % 8);
        prop_assert!(decode(&f, 3, key()).is_err());
        // Past the header (where a flip only breaks the tag), always BadAuth.
        if b / 8 >= HEADER_LEN {
            prop_assert_eq!(decode(&f, 3, key()), Err(WireError::BadAuth));
        }
    }

    #[test]
    fn every_kind_rejects_other_keys(m in arb_message(), k in any::<[u8; 32]>()) {
        prop_assume!(k != KEY_BYTES);
        let f = frame(&m, 3, 4);
        prop_assert_eq!(decode(&f, 3, &AuthKey::new(k)), Err(WireError::BadAuth));
    }

    #[test]
    fn truncations_and_extensions_are_rejected(
        m in arb_message(),
        cut in any::<prop::sample::Index>(),
        extra in prop::collection::vec(any::<u8>(), 1..64),
    ) {
        let f = frame(&m, 1, 1);
        let short = &f[..cut.index(f.len())];
        prop_assert!(decode(short, 1, key()).is_err());
        let mut long = f.clone();
        long.extend_from_slice(&extra);
        prop_assert_eq!(decode(&long, 1, key()), Err(WireError::BadLength));
    }

    #[test]
    fn swapped_kinds_are_rejected(m in arb_message(), k in any::<u8>()) {
        let mut f = frame(&m, 1, 1);
        prop_assume!(k != f[1]);
        f[1] = k;
        prop_assert!(decode(&f, 1, key()).is_err());
    }

    #[test]
    fn random_edits_give_err_or_the_same_message(
        m in arb_message(),
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
    ) {
        let f = frame(&m, 1, 1);
        let mut g = f.clone();
        for (at, byte) in edits {
            let i = at.index(g.len());
            g[i] = byte;
        }
        match decode(&g, 1, key()) {
            Err(_) => {}
            Ok((_, back)) => {
                prop_assert_eq!(&g, &f, "an edited frame decoded");
                prop_assert_eq!(back, m);
            }
        }
    }

    #[test]
    fn wrong_run_is_rejected(m in arb_message(), run in any::<u64>(), other in any::<u64>()) {
        prop_assume!(run != other);
        let f = frame(&m, run, 0);
        prop_assert_eq!(decode(&f, other, key()), Err(WireError::WrongRun));
    }
}
