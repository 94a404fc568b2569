#!/usr/bin/env python3
"""Frames the fuzz seeds in seeds/decode/ with an encoder independent of the Rust code: the envelope of
docs/wire.md (16-byte header with protocol version 2, payload, CRC-32 = zlib.crc32 or HMAC-SHA256 under
the run key), run 42, seq 7, key 0x5a * 32.

`payload_<name>` is the kind byte, then the payload; `frame_<name>` is that payload in a whole valid
frame. The Transition payload (fixed layout, shared/src/transition_wire.rs) is built here from its field
values; the other kinds' postcard payloads are the ones already in seeds/decode/ (written by the first
version of this encoder, unchanged since protocol version 1) and are only re-framed.
`shared/tests/seed_frames.rs` checks that every frame decodes to the intended message.
Run from anywhere: `python3 fuzz/seeds/make_seeds.py`.
"""
import hashlib
import hmac
import os
import struct
import zlib

VERSION = 2
RUN = 42
SEQ = 7
KEY = bytes([0x5A] * 32)
AUTHENTICATED = {2, 3, 4}  # PolicyHeader, PolicyChunk, MapTile
NAMES = ["transition", "policy_header", "policy_chunk", "map_tile", "update", "pose", "heartbeat"]


def frame(kind, payload):
    body = struct.pack("<BBQIH", VERSION, kind, RUN, SEQ, len(payload)) + payload
    if kind in AUTHENTICATED:
        return body + hmac.new(KEY, body, hashlib.sha256).digest()
    return body + struct.pack("<I", zlib.crc32(body))


def transition():
    """robot 1, step 2, episode 3, obs 0.5, next_obs 0.25, actions 1 2 3, reward -0.5,
    flags DONE|COLLISION, pose (1, 2, 0.3), ranges 3500 mm, policy_version 9."""
    p = struct.pack("<HII", 1, 2, 3)
    p += struct.pack("<29f", *([0.5] * 29)) + struct.pack("<29f", *([0.25] * 29))
    p += bytes([1, 2, 3]) + struct.pack("<f", -0.5) + bytes([1 | 2])
    p += struct.pack("<3f", 1.0, 2.0, 0.3)
    p += struct.pack("<24H", *([3500] * 24))
    p += struct.pack("<I", 9)
    assert len(p) == 314
    return p


if __name__ == "__main__":
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "decode")
    for kind, name in enumerate(NAMES, start=1):
        if name == "transition":
            payload = transition()
        else:
            with open(os.path.join(here, "payload_" + name), "rb") as f:
                old = f.read()
            assert old[0] == kind, name
            payload = old[1:]
        with open(os.path.join(here, "payload_" + name), "wb") as f:
            f.write(bytes([kind]) + payload)
        with open(os.path.join(here, "frame_" + name), "wb") as f:
            f.write(frame(kind, payload))
