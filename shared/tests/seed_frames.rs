//! The fuzz seeds in `fuzz/seeds/decode/` were written by an independent
//! Python encoder (postcard varints, f32 LE, the fixed transition layout,
//! HMAC-SHA256 and its own SipHash-2-4-128; `fuzz/seeds/make_seeds.py` frames
//! them for protocol version 3). Each
//! must decode here to the message it was built from: a cross-check of the
//! payload layout of every kind, and proof the fuzzer starts from valid frames.

use shared::*;

const RUN: u64 = 42;

macro_rules! seed {
    ($name:literal) => {
        include_bytes!(concat!("../../fuzz/seeds/decode/", $name))
    };
}

fn dec(bytes: &[u8]) -> Message {
    let (h, m) = decode(bytes, RUN, &AuthKey::new([0x5a; 32])).expect("seed frame decodes");
    assert_eq!(h.seq, 7);
    m
}

/// The `payload_*` seed is the frame's payload behind its kind byte.
fn payload_matches(frame: &[u8], payload: &[u8]) {
    assert_eq!(payload.first(), frame.get(1), "kind byte");
    let body =
        &frame[envelope::HEADER_LEN..frame.len() - Kind::from_u8(frame[1]).unwrap().tag_len()];
    assert_eq!(body, &payload[1..]);
}

#[test]
fn transition_seed() {
    let f = seed!("frame_transition");
    payload_matches(f, seed!("payload_transition"));
    let Message::Transition(t) = dec(f) else {
        panic!("kind")
    };
    assert_eq!((t.robot, t.step, t.episode), (1, 2, 3));
    assert_eq!(t.obs, [0.5; OBS_DIM]);
    assert_eq!(t.next_obs, [0.25; OBS_DIM]);
    assert_eq!((t.action, t.policy_action, t.advised_action), (1, 2, 3));
    assert_eq!(t.reward, -0.5);
    assert_eq!(t.flags, flags::DONE | flags::COLLISION);
    assert_eq!(
        t.pose,
        Pose2 {
            x: 1.0,
            y: 2.0,
            yaw: 0.3
        }
    );
    assert_eq!(t.ranges_mm, [3500; N_BEAMS]);
    assert_eq!(t.policy_version, 9);
}

#[test]
fn policy_header_seed() {
    let f = seed!("frame_policy_header");
    payload_matches(f, seed!("payload_policy_header"));
    let Message::PolicyHeader(h) = dec(f) else {
        panic!("kind")
    };
    assert_eq!(
        (
            h.target,
            h.version,
            h.input_shift,
            h.blob_len,
            h.chunk_count
        ),
        (ALL_ROBOTS, 1, 6, 3000, 3)
    );
    let shapes: Vec<(u16, u16)> = h.layers.iter().map(|l| (l.inputs, l.outputs)).collect();
    assert_eq!(shapes, [(29, 64), (64, 5)]);
    assert_eq!(h.blob_sha256, core::array::from_fn(|i| i as u8));
}

#[test]
fn policy_chunk_seed() {
    let f = seed!("frame_policy_chunk");
    payload_matches(f, seed!("payload_policy_chunk"));
    let Message::PolicyChunk(c) = dec(f) else {
        panic!("kind")
    };
    assert_eq!(
        (c.target, c.version, c.index, c.count),
        (ALL_ROBOTS, 1, 0, 1)
    );
    assert_eq!(&c.bytes[..], &[1, 2, 3]);
}

#[test]
fn map_tile_seed() {
    let f = seed!("frame_map_tile");
    payload_matches(f, seed!("payload_map_tile"));
    let Message::MapTile(t) = dec(f) else {
        panic!("kind")
    };
    assert_eq!(
        (t.version, t.origin_x, t.origin_y, t.width, t.height),
        (1, -2, 2, 4, 4)
    );
    assert_eq!(&t.cells[..], &[0x55, 0x66, 0x00, 0x5a]);
    assert_eq!(t.cell(0, 0), Some(Cell::Free));
    // byte 1 = 0x66 = 0b01_10_01_10 holds cells 4..8, LSB first.
    assert_eq!(t.cell(0, 1), Some(Cell::Occupied));
    assert_eq!(t.cell(1, 1), Some(Cell::Free));
    assert_eq!(t.cell(0, 2), Some(Cell::Unknown));
    // byte 3 = 0x5a = 0b01_01_10_10 holds cells 12..16.
    assert_eq!(t.cell(0, 3), Some(Cell::Occupied));
    assert_eq!(t.cell(3, 3), Some(Cell::Free));
}

#[test]
fn update_request_seed() {
    let f = seed!("frame_update");
    payload_matches(f, seed!("payload_update"));
    let Message::UpdateRequest(u) = dec(f) else {
        panic!("kind")
    };
    assert_eq!(
        u,
        UpdateRequest {
            robot: 3,
            reason: UpdateReason::Startup,
            have_version: 5
        }
    );
}

#[test]
fn pose_forecast_seed() {
    let f = seed!("frame_pose");
    payload_matches(f, seed!("payload_pose"));
    let Message::PoseForecast(p) = dec(f) else {
        panic!("kind")
    };
    assert_eq!(
        p,
        PoseForecast {
            robot: 2,
            step: 10,
            x: 1.0,
            y: 2.0,
            pred_x: 1.1,
            pred_y: 2.1,
            priority: true
        }
    );
}

#[test]
fn heartbeat_seed() {
    let f = seed!("frame_heartbeat");
    payload_matches(f, seed!("payload_heartbeat"));
    let Message::Heartbeat(h) = dec(f) else {
        panic!("kind")
    };
    assert_eq!(
        h,
        Heartbeat {
            role: Role::Sim,
            step: 5,
            time_ms: 100,
            rejected: 0
        }
    );
}
