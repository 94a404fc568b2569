#!/usr/bin/env python3
"""Frames the fuzz seeds in seeds/decode/ with an encoder independent of the Rust code: the envelope of
docs/wire.md (20-byte header with protocol version 3, payload, then HMAC-SHA256 under the run key for policy
and map kinds, SipHash-2-4-128 under the key derived from it for the rest), run 42, seq 7, key 0x5a * 32.
SipHash is written here from its paper's pseudo-code (Aumasson and Bernstein, "SipHash: a fast short-input
PRF", with the 128-bit output of the reference implementation) and checked against two of the reference
implementation's vectors before any seed is written.

`payload_<name>` is the kind byte, then the payload; `frame_<name>` is that payload in a whole valid
frame. The Transition payload (fixed layout, shared/src/transition_wire.rs) is built here from its field
values; the other kinds' postcard payloads are the ones already in seeds/decode/ (written by the first
version of this encoder, unchanged since protocol version 1) and are only re-framed, except the Heartbeat
payload, which protocol version 3 extends by the `rejected` count and is built here.
`shared/tests/seed_frames.rs` checks that every frame decodes to the intended message.
Run from anywhere: `python3 fuzz/seeds/make_seeds.py`.
"""
import hashlib
import hmac
import os
import struct

VERSION = 3
RUN = 42
SEQ = 7
KEY = bytes([0x5A] * 32)
SIP_KEY_LABEL = b"cma-sa-cc wire v3 siphash-2-4-128"
HMAC_KINDS = {2, 3, 4}  # PolicyHeader, PolicyChunk, MapTile
NAMES = ["transition", "policy_header", "policy_chunk", "map_tile", "update", "pose", "heartbeat"]
M64 = (1 << 64) - 1


def _rotl(x, b):
    return ((x << b) | (x >> (64 - b))) & M64


def siphash24_128(key, msg):
    """SipHash-2-4 with 128-bit output (little-endian h1 then h2, as the reference implementation)."""
    k0 = int.from_bytes(key[:8], "little")
    k1 = int.from_bytes(key[8:16], "little")
    v = [k0 ^ 0x736F6D6570736575, (k1 ^ 0x646F72616E646F6D) ^ 0xEE, k0 ^ 0x6C7967656E657261, k1 ^ 0x7465646279746573]

    def rnd():
        v[0] = (v[0] + v[1]) & M64; v[1] = _rotl(v[1], 13) ^ v[0]; v[0] = _rotl(v[0], 32)
        v[2] = (v[2] + v[3]) & M64; v[3] = _rotl(v[3], 16) ^ v[2]
        v[0] = (v[0] + v[3]) & M64; v[3] = _rotl(v[3], 21) ^ v[0]
        v[2] = (v[2] + v[1]) & M64; v[1] = _rotl(v[1], 17) ^ v[2]; v[2] = _rotl(v[2], 32)

    end = len(msg) - len(msg) % 8
    words = [int.from_bytes(msg[i:i + 8], "little") for i in range(0, end, 8)]
    words.append(((len(msg) & 0xFF) << 56) | int.from_bytes(msg[end:], "little"))
    for m in words:
        v[3] ^= m
        rnd(); rnd()
        v[0] ^= m
    v[2] ^= 0xEE
    for _ in range(4):
        rnd()
    h1 = v[0] ^ v[1] ^ v[2] ^ v[3]
    v[1] ^= 0xDD
    for _ in range(4):
        rnd()
    h2 = v[0] ^ v[1] ^ v[2] ^ v[3]
    return h1.to_bytes(8, "little") + h2.to_bytes(8, "little")


# The reference implementation's vectors (key 00..0f, message 00..len-1) for len 0 and 15.
assert siphash24_128(bytes(range(16)), b"").hex() == "a3817f04ba25a8e66df67214c7550293"
assert siphash24_128(bytes(range(16)), bytes(range(15))).hex() == "5493e99933b0a8117e08ec0f97cfc3d9"

SIP_KEY = hmac.new(KEY, SIP_KEY_LABEL, hashlib.sha256).digest()[:16]


def frame(kind, payload):
    body = struct.pack("<BBQQH", VERSION, kind, RUN, SEQ, len(payload)) + payload
    if kind in HMAC_KINDS:
        return body + hmac.new(KEY, body, hashlib.sha256).digest()
    return body + siphash24_128(SIP_KEY, body)


def heartbeat():
    """Sim, step 5, time_ms 100, rejected 0 (postcard: enum index, then varints)."""
    return bytes([0, 5, 100, 0])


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
        elif name == "heartbeat":
            payload = heartbeat()
        else:
            with open(os.path.join(here, "payload_" + name), "rb") as f:
                old = f.read()
            assert old[0] == kind, name
            payload = old[1:]
        with open(os.path.join(here, "payload_" + name), "wb") as f:
            f.write(bytes([kind]) + payload)
        with open(os.path.join(here, "frame_" + name), "wb") as f:
            f.write(frame(kind, payload))
