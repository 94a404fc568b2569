//! The envelope around every message.
//!
//! Wire layout (little endian), in the smoltcp style of a fixed header over bytes:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 1 | protocol version ([`crate::PROTOCOL_VERSION`]) |
//! | 1 | 1 | kind ([`Kind`]) |
//! | 2 | 8 | run id |
//! | 10 | 4 | sequence number |
//! | 14 | 2 | payload length n |
//! | 16 | n | payload (postcard of the kind's struct; `Transition`: the fixed layout of [`crate::transition_wire`]) |
//! | 16+n | 4 or 32 | tag over bytes 0..16+n |
//!
//! The tag is HMAC-SHA256 under the run's [`AuthKey`] for `PolicyHeader`,
//! `PolicyChunk` and `MapTile` (so only the run's trainer can put a policy or a
//! map into a robot), and CRC-32 (ISO-HDLC, the zlib/Ethernet CRC) for every
//! other kind. The full layout and every message's size are in `docs/wire.md`.

use crate::error::WireError;
use crate::messages::*;
use crate::transition_wire::{read_transition, write_transition};
use crate::PROTOCOL_VERSION;
use hmac::{Hmac, Mac};
use sha2::Sha256;

/// Fixed header length in bytes.
pub const HEADER_LEN: usize = 16;
/// Buffer size enough for any frame. The largest frame a valid message makes
/// is a full policy chunk, 1088 bytes (`docs/wire.md`, checked by a test); the
/// rest is headroom.
pub const MAX_FRAME: usize = 1152;
/// The bytewise 256-entry CRC-32 table (1 KiB of MCU flash). A `static`, not a
/// `const`: the table must exist once, not be copied per use.
#[cfg(any(not(feature = "fast-crc"), test))]
static CRC32: crc::Crc<u32, crc::Table<1>> =
    crc::Crc::<u32, crc::Table<1>>::new(&crc::CRC_32_ISO_HDLC);

/// CRC-32 (ISO-HDLC, the zlib CRC) of `data`: by `crc32fast` with the
/// `fast-crc` feature (hosts: PCLMULQDQ), by the bytewise table otherwise
/// (MCU flash). Same checksums (a test compares both).
#[cfg(feature = "fast-crc")]
fn crc32(data: &[u8]) -> u32 {
    crc32fast::hash(data)
}
#[cfg(not(feature = "fast-crc"))]
fn crc32(data: &[u8]) -> u32 {
    CRC32.checksum(data)
}

/// The per-run 256-bit key for HMAC-SHA256 on policy and map messages.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct AuthKey(pub [u8; 32]);

impl core::fmt::Debug for AuthKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("AuthKey(..)")
    }
}

/// Message kind byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    Transition = 1,
    PolicyHeader = 2,
    PolicyChunk = 3,
    MapTile = 4,
    UpdateRequest = 5,
    PoseForecast = 6,
    Heartbeat = 7,
}

impl Kind {
    /// Every kind, in kind-byte order.
    pub const ALL: [Kind; 7] = [
        Kind::Transition,
        Kind::PolicyHeader,
        Kind::PolicyChunk,
        Kind::MapTile,
        Kind::UpdateRequest,
        Kind::PoseForecast,
        Kind::Heartbeat,
    ];

    /// The kind named by a kind byte, or [`WireError::BadKind`].
    pub fn from_u8(b: u8) -> Result<Kind, WireError> {
        Ok(match b {
            1 => Kind::Transition,
            2 => Kind::PolicyHeader,
            3 => Kind::PolicyChunk,
            4 => Kind::MapTile,
            5 => Kind::UpdateRequest,
            6 => Kind::PoseForecast,
            7 => Kind::Heartbeat,
            other => return Err(WireError::BadKind(other)),
        })
    }
    /// Kinds that carry an HMAC-SHA256 tag instead of a CRC-32.
    pub fn authenticated(self) -> bool {
        matches!(self, Kind::PolicyHeader | Kind::PolicyChunk | Kind::MapTile)
    }
    /// Bytes of the tag after the payload: 32 (HMAC-SHA256) or 4 (CRC-32).
    pub fn tag_len(self) -> usize {
        if self.authenticated() {
            32
        } else {
            4
        }
    }
    /// The kind of a message.
    pub fn of(msg: &Message) -> Kind {
        match msg {
            Message::Transition(_) => Kind::Transition,
            Message::PolicyHeader(_) => Kind::PolicyHeader,
            Message::PolicyChunk(_) => Kind::PolicyChunk,
            Message::MapTile(_) => Kind::MapTile,
            Message::UpdateRequest(_) => Kind::UpdateRequest,
            Message::PoseForecast(_) => Kind::PoseForecast,
            Message::Heartbeat(_) => Kind::Heartbeat,
        }
    }
}

/// The envelope fields besides the payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    pub run_id: u64,
    pub seq: u32,
    pub kind: Kind,
}

fn hmac_tag(key: &AuthKey, data: &[u8]) -> [u8; 32] {
    let mut mac = new_mac(key);
    mac.update(data);
    mac.finalize().into_bytes().into()
}

/// HMAC-SHA256 keyed with the run key. HMAC accepts keys of any length, so
/// `new_from_slice` cannot fail for 32 bytes; the fallback (an all-zero key)
/// is unreachable and still gives a valid, if useless, MAC rather than a panic.
fn new_mac(key: &AuthKey) -> Hmac<Sha256> {
    match <Hmac<Sha256> as Mac>::new_from_slice(&key.0) {
        Ok(m) => m,
        Err(_) => <Hmac<Sha256> as Mac>::new(&Default::default()),
    }
}

/// Constant-time tag check (`Mac::verify_slice`), so a forger learns nothing
/// from how long the comparison took.
fn verify_hmac(key: &AuthKey, data: &[u8], tag: &[u8]) -> bool {
    let mut mac = new_mac(key);
    mac.update(data);
    mac.verify_slice(tag).is_ok()
}

fn serialize(msg: &Message, buf: &mut [u8]) -> Result<usize, WireError> {
    match msg {
        Message::Transition(m) => {
            return write_transition(m, buf).ok_or(WireError::BufferTooSmall);
        }
        Message::PolicyHeader(m) => postcard::to_slice(m, buf).map(|s| s.len()),
        Message::PolicyChunk(m) => postcard::to_slice(m, buf).map(|s| s.len()),
        Message::MapTile(m) => postcard::to_slice(m, buf).map(|s| s.len()),
        Message::UpdateRequest(m) => postcard::to_slice(m, buf).map(|s| s.len()),
        Message::PoseForecast(m) => postcard::to_slice(m, buf).map(|s| s.len()),
        Message::Heartbeat(m) => postcard::to_slice(m, buf).map(|s| s.len()),
    }
    .map_err(|_| WireError::BufferTooSmall)
}

/// Writes header and tag around the `n` payload bytes already at
/// `out[HEADER_LEN..HEADER_LEN + n]`; returns the frame length.
fn seal_in_place(
    kind: Kind,
    run_id: u64,
    seq: u32,
    n: usize,
    key: Option<&AuthKey>,
    out: &mut [u8],
) -> Result<usize, WireError> {
    let n16 = u16::try_from(n).map_err(|_| WireError::BufferTooSmall)?;
    let body = HEADER_LEN + n;
    let total = body + kind.tag_len();
    let frame = out.get_mut(..total).ok_or(WireError::BufferTooSmall)?;
    let (head_body, tag) = frame.split_at_mut(body);
    let head = head_body
        .first_chunk_mut::<HEADER_LEN>()
        .ok_or(WireError::BufferTooSmall)?;
    let run = run_id.to_le_bytes();
    let sq = seq.to_le_bytes();
    let len = n16.to_le_bytes();
    *head = [
        PROTOCOL_VERSION,
        kind as u8,
        run[0],
        run[1],
        run[2],
        run[3],
        run[4],
        run[5],
        run[6],
        run[7],
        sq[0],
        sq[1],
        sq[2],
        sq[3],
        len[0],
        len[1],
    ];
    if kind.authenticated() {
        let key = key.ok_or(WireError::BadAuth)?;
        tag.copy_from_slice(&hmac_tag(key, head_body));
    } else {
        tag.copy_from_slice(&crc32(head_body).to_le_bytes());
    }
    Ok(total)
}

/// Writes `msg` as one frame into `out`; returns the frame length.
///
/// The message must pass [`Message::validate`] ([`WireError::BadValue`]
/// otherwise), so every frame this writes is one [`decode`] accepts.
/// `key` is needed only for authenticated kinds (policy and map messages);
/// without one they fail with [`WireError::BadAuth`]. A buffer of
/// [`MAX_FRAME`] bytes always suffices.
pub fn encode(
    msg: &Message,
    run_id: u64,
    seq: u32,
    key: Option<&AuthKey>,
    out: &mut [u8],
) -> Result<usize, WireError> {
    let kind = Kind::of(msg);
    if !msg.validate() {
        return Err(WireError::BadValue);
    }
    if kind.authenticated() && key.is_none() {
        return Err(WireError::BadAuth);
    }
    let payload_end = out
        .len()
        .checked_sub(kind.tag_len())
        .ok_or(WireError::BufferTooSmall)?;
    let payload_buf = out
        .get_mut(HEADER_LEN..payload_end)
        .ok_or(WireError::BufferTooSmall)?;
    let n = serialize(msg, payload_buf)?;
    seal_in_place(kind, run_id, seq, n, key, out)
}

/// Frames raw, already-encoded `payload` bytes as a `kind` message without
/// checking them; returns the frame length.
///
/// For tests, fuzzing and tools that must produce frames [`encode`] refuses
/// (a receiver still validates everything). Authenticated kinds need `key`.
pub fn seal(
    kind: Kind,
    run_id: u64,
    seq: u32,
    payload: &[u8],
    key: Option<&AuthKey>,
    out: &mut [u8],
) -> Result<usize, WireError> {
    if kind.authenticated() && key.is_none() {
        return Err(WireError::BadAuth);
    }
    let end = HEADER_LEN
        .checked_add(payload.len())
        .ok_or(WireError::BufferTooSmall)?;
    out.get_mut(HEADER_LEN..end)
        .ok_or(WireError::BufferTooSmall)?
        .copy_from_slice(payload);
    seal_in_place(kind, run_id, seq, payload.len(), key, out)
}

/// Decodes a whole payload as `T`; trailing bytes are an error.
fn payload<'de, T: serde::Deserialize<'de>>(bytes: &'de [u8]) -> Result<T, WireError> {
    match postcard::take_from_bytes::<T>(bytes) {
        Ok((v, [])) => Ok(v),
        _ => Err(WireError::BadPayload),
    }
}

/// The fixed header's fields, parsed from its 16 bytes (version not yet checked).
struct RawHeader {
    version: u8,
    kind: u8,
    run_id: u64,
    seq: u32,
    len: u16,
}

impl RawHeader {
    fn parse(h: &[u8; HEADER_LEN]) -> RawHeader {
        let [v, k, r0, r1, r2, r3, r4, r5, r6, r7, s0, s1, s2, s3, l0, l1] = *h;
        RawHeader {
            version: v,
            kind: k,
            run_id: u64::from_le_bytes([r0, r1, r2, r3, r4, r5, r6, r7]),
            seq: u32::from_le_bytes([s0, s1, s2, s3]),
            len: u16::from_le_bytes([l0, l1]),
        }
    }
}

/// Checks a frame's envelope, in this order: length of the fixed header,
/// version, kind, frame length against the length field and the kind's tag,
/// run id, the tag (CRC-32, or HMAC-SHA256 under `key` for authenticated
/// kinds). Returns the header and the payload bytes, still to be parsed.
fn open<'a>(
    bytes: &'a [u8],
    expected_run: u64,
    key: Option<&AuthKey>,
) -> Result<(Header, &'a [u8]), WireError> {
    let head = bytes
        .first_chunk::<HEADER_LEN>()
        .ok_or(WireError::Truncated)?;
    let h = RawHeader::parse(head);
    if h.version != PROTOCOL_VERSION {
        return Err(WireError::BadVersion(h.version));
    }
    let kind = Kind::from_u8(h.kind)?;
    if bytes.len() < HEADER_LEN + kind.tag_len() {
        return Err(WireError::Truncated);
    }
    let body_len = HEADER_LEN + h.len as usize;
    if bytes.len() != body_len + kind.tag_len() {
        return Err(WireError::BadLength);
    }
    if h.run_id != expected_run {
        return Err(WireError::WrongRun);
    }
    let (body, tag) = bytes
        .split_at_checked(body_len)
        .ok_or(WireError::BadLength)?;
    if kind.authenticated() {
        let key = key.ok_or(WireError::BadAuth)?;
        if !verify_hmac(key, body, tag) {
            return Err(WireError::BadAuth);
        }
    } else if crc32(body).to_le_bytes() != tag {
        return Err(WireError::BadCrc);
    }
    let p = body.get(HEADER_LEN..).ok_or(WireError::BadLength)?;
    let header = Header {
        run_id: h.run_id,
        seq: h.seq,
        kind,
    };
    Ok((header, p))
}

/// Reads one frame. Checks, in this order: length of the fixed header,
/// version, kind, frame length against the length field and the kind's tag,
/// run id, the tag (CRC-32, or HMAC-SHA256 under `key` for authenticated
/// kinds), then the payload (postcard, no trailing bytes; a transition's fixed
/// layout) and its value ranges ([`Message::validate`]). Never panics; every
/// byte string gives a message or a [`WireError`]. Authenticated kinds without
/// `key` are [`WireError::BadAuth`].
pub fn decode(
    bytes: &[u8],
    expected_run: u64,
    key: Option<&AuthKey>,
) -> Result<(Header, Message), WireError> {
    let (header, p) = open(bytes, expected_run, key)?;
    // Each value is range-checked before it becomes a `Message`, so the ~1 KB
    // enum is built once, in the result, and not copied after the check.
    let msg = match header.kind {
        Kind::Transition => Message::Transition(valid(
            read_transition(p).ok_or(WireError::BadPayload)?,
            Transition::validate,
        )?),
        Kind::PolicyHeader => Message::PolicyHeader(valid(payload(p)?, PolicyHeader::validate)?),
        Kind::PolicyChunk => Message::PolicyChunk(valid(payload(p)?, PolicyChunk::validate)?),
        Kind::MapTile => Message::MapTile(valid(payload(p)?, MapTile::validate)?),
        Kind::UpdateRequest => Message::UpdateRequest(valid(payload(p)?, UpdateRequest::validate)?),
        Kind::PoseForecast => Message::PoseForecast(valid(payload(p)?, PoseForecast::validate)?),
        Kind::Heartbeat => Message::Heartbeat(valid(payload(p)?, Heartbeat::validate)?),
    };
    Ok((header, msg))
}

/// `v` if it passes its range check `ok` ([`Message::validate`] of its kind), else
/// [`WireError::BadValue`].
fn valid<T>(v: T, ok: fn(&T) -> bool) -> Result<T, WireError> {
    if ok(&v) {
        Ok(v)
    } else {
        Err(WireError::BadValue)
    }
}

/// [`decode`] for a frame expected to be a [`Transition`]: the same checks and
/// the same errors, and [`WireError::BadKind`] with the kind byte for a frame of
/// another kind (use [`decode`] for those). Returns the ~320-byte transition itself rather than a [`Message`]
/// (~1 KB, sized for a policy chunk), which the receivers of the every-step
/// message (the trainer, the transport benchmark) would otherwise move around.
pub fn decode_transition(
    bytes: &[u8],
    expected_run: u64,
    key: Option<&AuthKey>,
) -> Result<(Header, Transition), WireError> {
    let (header, p) = open(bytes, expected_run, key)?;
    if header.kind != Kind::Transition {
        return Err(WireError::BadKind(header.kind as u8));
    }
    match read_transition(p) {
        Some(t) if t.validate() => Ok((header, t)),
        Some(_) => Err(WireError::BadValue),
        None => Err(WireError::BadPayload),
    }
}

#[cfg(test)]
mod tests {
    //! Literal frames; the CRC-32 and HMAC bytes were computed independently
    //! (Python `zlib.crc32`, `hmac.new(key, frame, sha256)`).
    use super::*;

    const RUN: u64 = 0x0102_0304_0506_0708;
    const KEY: AuthKey = AuthKey([
        0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24,
        25, 26, 27, 28, 29, 30, 31,
    ]);

    /// Heartbeat { Trainer, step 7, time_ms 300 }, run RUN, seq 9.
    const HEARTBEAT: [u8; 24] = [
        0x02, 0x07, // version 2, kind Heartbeat
        0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01, // run id LE
        0x09, 0x00, 0x00, 0x00, // seq 9
        0x04, 0x00, // payload length 4
        0x01, 0x07, 0xac, 0x02, // Trainer, 7, varint 300
        0x1d, 0x4b, 0xe8, 0x67, // CRC-32 LE
    ];

    /// PolicyChunk { target ALL_ROBOTS, version 2, index 0, count 1, [de ad] },
    /// run RUN, seq 5, HMAC-SHA256 under KEY.
    const CHUNK: [u8; 57] = [
        0x02, 0x03, 0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01, 0x05, 0x00, 0x00, 0x00, 0x09,
        0x00, // header (version 2), payload length 9
        0xff, 0xff, 0x03, 0x02, 0x00, 0x01, 0x02, 0xde, 0xad, // payload
        0x4b, 0x2c, 0x9a, 0xad, 0x67, 0x52, 0x1f, 0xc0, 0x2d, 0xb0, 0xeb, 0x85, 0xf9, 0x1d, 0x5b,
        0x4c, 0xc9, 0x2c, 0xaa, 0xdd, 0x6b, 0x43, 0xa4, 0x55, 0x85, 0xa1, 0xad, 0x12, 0x93, 0xa8,
        0x6d, 0xd8, // HMAC-SHA256
    ];

    /// UpdateRequest { robot 3, Collision, have_version 300 }, seq 1.
    const UPDATE: [u8; 24] = [
        0x02, 0x05, 0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01, 0x01, 0x00, 0x00, 0x00, 0x04,
        0x00, 0x03, 0x00, 0xac, 0x02, 0x16, 0xd3, 0xcd, 0xaf,
    ];

    fn heartbeat() -> Message {
        Message::Heartbeat(Heartbeat {
            role: Role::Trainer,
            step: 7,
            time_ms: 300,
        })
    }

    fn chunk() -> Message {
        let mut bytes = heapless::Vec::new();
        bytes.extend_from_slice(&[0xde, 0xad]).unwrap();
        Message::PolicyChunk(PolicyChunk {
            target: crate::ALL_ROBOTS,
            version: 2,
            index: 0,
            count: 1,
            bytes,
        })
    }

    #[test]
    fn heartbeat_encodes_to_known_bytes() {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(&heartbeat(), RUN, 9, None, &mut buf).unwrap();
        assert_eq!(&buf[..n], &HEARTBEAT[..]);
    }

    #[test]
    fn heartbeat_decodes_from_known_bytes() {
        let (h, m) = decode(&HEARTBEAT, RUN, None).unwrap();
        assert_eq!(
            h,
            Header {
                run_id: RUN,
                seq: 9,
                kind: Kind::Heartbeat
            }
        );
        assert_eq!(m, heartbeat());
    }

    #[test]
    fn update_request_known_bytes_both_ways() {
        let msg = Message::UpdateRequest(UpdateRequest {
            robot: 3,
            reason: UpdateReason::Collision,
            have_version: 300,
        });
        let mut buf = [0u8; 64];
        let n = encode(&msg, RUN, 1, None, &mut buf).unwrap();
        assert_eq!(&buf[..n], &UPDATE[..]);
        assert_eq!(decode(&UPDATE, RUN, None).unwrap().1, msg);
    }

    #[test]
    fn policy_chunk_hmac_matches_reference() {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(&chunk(), RUN, 5, Some(&KEY), &mut buf).unwrap();
        assert_eq!(&buf[..n], &CHUNK[..]);
        let (h, m) = decode(&CHUNK, RUN, Some(&KEY)).unwrap();
        assert_eq!(h.kind, Kind::PolicyChunk);
        assert_eq!(m, chunk());
    }

    /// A transition frame is the header, [`write_transition`]'s 314 bytes, and
    /// the CRC-32 (zlib) of everything before it.
    #[test]
    fn transition_frame_is_header_fixed_payload_crc() {
        let t = Transition {
            robot: 2,
            step: 3,
            episode: 4,
            obs: [0.5; crate::OBS_DIM],
            next_obs: [-0.25; crate::OBS_DIM],
            action: 1,
            policy_action: 2,
            advised_action: 3,
            reward: 0.75,
            flags: crate::flags::GOAL,
            pose: Pose2 {
                x: 1.0,
                y: 2.0,
                yaw: 3.0,
            },
            ranges_mm: [1234; crate::N_BEAMS],
            policy_version: 5,
        };
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(&Message::Transition(t.clone()), RUN, 9, None, &mut buf).unwrap();
        assert_eq!(n, HEADER_LEN + crate::transition_wire::TRANSITION_BYTES + 4);
        assert_eq!(&buf[..2], &[PROTOCOL_VERSION, Kind::Transition as u8]);
        assert_eq!(&buf[14..16], &314u16.to_le_bytes());
        let mut payload = [0u8; crate::transition_wire::TRANSITION_BYTES];
        write_transition(&t, &mut payload).unwrap();
        assert_eq!(&buf[HEADER_LEN..n - 4], &payload[..]);
        assert_eq!(&buf[n - 4..n], &CRC32.checksum(&buf[..n - 4]).to_le_bytes());
        assert_eq!(
            decode(&buf[..n], RUN, None),
            Ok((
                Header {
                    run_id: RUN,
                    seq: 9,
                    kind: Kind::Transition
                },
                Message::Transition(t.clone())
            ))
        );
        // A payload one byte short or long is not a transition; a NaN in it is out of range.
        let p = &buf[HEADER_LEN..n - 4].to_vec();
        let mut out = [0u8; MAX_FRAME];
        for bad in [&p[..p.len() - 1], &[p.as_slice(), &[0]].concat()[..]] {
            let k = seal(Kind::Transition, RUN, 0, bad, None, &mut out).unwrap();
            assert_eq!(decode(&out[..k], RUN, None), Err(WireError::BadPayload));
        }
        let mut nan = p.clone();
        nan[10..14].copy_from_slice(&f32::NAN.to_le_bytes());
        let k = seal(Kind::Transition, RUN, 0, &nan, None, &mut out).unwrap();
        assert_eq!(decode(&out[..k], RUN, None), Err(WireError::BadValue));
        // decode_transition: the same transition, the same errors, BadKind for other kinds.
        assert_eq!(
            decode_transition(&buf[..n], RUN, None),
            Ok((
                Header {
                    run_id: RUN,
                    seq: 9,
                    kind: Kind::Transition
                },
                t.clone()
            ))
        );
        assert_eq!(
            decode_transition(&out[..k], RUN, None),
            Err(WireError::BadValue)
        );
        assert_eq!(
            decode_transition(&buf[..n], RUN + 1, None),
            Err(WireError::WrongRun)
        );
        assert_eq!(
            decode_transition(&HEARTBEAT, RUN, None),
            Err(WireError::BadKind(Kind::Heartbeat as u8))
        );
        assert_eq!(
            decode_transition(&buf[..n - 1], RUN, None),
            Err(WireError::BadLength)
        );
        // A buffer that cannot hold the frame.
        assert_eq!(
            encode(&Message::Transition(t), RUN, 9, None, &mut buf[..n - 1]),
            Err(WireError::BufferTooSmall)
        );
    }

    #[test]
    fn crc_flip_rejected() {
        let mut f = HEARTBEAT;
        f[23] ^= 0x01;
        assert_eq!(decode(&f, RUN, None), Err(WireError::BadCrc));
        let mut f = HEARTBEAT;
        f[18] ^= 0x80; // payload byte
        assert_eq!(decode(&f, RUN, None), Err(WireError::BadCrc));
    }

    #[test]
    fn wrong_run_rejected() {
        assert_eq!(decode(&HEARTBEAT, RUN + 1, None), Err(WireError::WrongRun));
        assert_eq!(decode(&CHUNK, 0, Some(&KEY)), Err(WireError::WrongRun));
    }

    #[test]
    fn hmac_under_wrong_key_rejected() {
        let mut other = KEY;
        other.0[31] ^= 1;
        assert_eq!(decode(&CHUNK, RUN, Some(&other)), Err(WireError::BadAuth));
    }

    #[test]
    fn authenticated_kind_without_key_rejected() {
        assert_eq!(decode(&CHUNK, RUN, None), Err(WireError::BadAuth));
        let mut buf = [0u8; MAX_FRAME];
        assert_eq!(
            encode(&chunk(), RUN, 5, None, &mut buf),
            Err(WireError::BadAuth)
        );
    }

    #[test]
    fn hmac_tag_or_payload_flip_rejected() {
        for i in HEADER_LEN..CHUNK.len() {
            let mut f = CHUNK;
            f[i] ^= 0x10;
            assert_eq!(
                decode(&f, RUN, Some(&KEY)),
                Err(WireError::BadAuth),
                "byte {i}"
            );
        }
    }

    #[test]
    fn crc_kind_decodes_with_a_key_too() {
        assert_eq!(decode(&HEARTBEAT, RUN, Some(&KEY)).unwrap().1, heartbeat());
    }

    #[test]
    fn header_errors() {
        assert_eq!(decode(&[], RUN, None), Err(WireError::Truncated));
        assert_eq!(
            decode(&HEARTBEAT[..15], RUN, None),
            Err(WireError::Truncated)
        );
        // Version 1 (postcard transitions) and an unknown one.
        for v in [1u8, 3] {
            let mut f = HEARTBEAT;
            f[0] = v;
            assert_eq!(decode(&f, RUN, None), Err(WireError::BadVersion(v)));
        }
        for k in [0u8, 8, 0xff] {
            let mut f = HEARTBEAT;
            f[1] = k;
            assert_eq!(decode(&f, RUN, None), Err(WireError::BadKind(k)));
        }
        // Header complete but no room for the tag.
        assert_eq!(
            decode(&HEARTBEAT[..19], RUN, None),
            Err(WireError::Truncated)
        );
        assert_eq!(
            decode(&CHUNK[..40], RUN, Some(&KEY)),
            Err(WireError::Truncated)
        );
    }

    #[test]
    fn length_mismatch_rejected() {
        assert_eq!(
            decode(&HEARTBEAT[..23], RUN, None),
            Err(WireError::BadLength)
        );
        let mut long = [0u8; 25];
        long[..24].copy_from_slice(&HEARTBEAT);
        assert_eq!(decode(&long, RUN, None), Err(WireError::BadLength));
        let mut f = HEARTBEAT;
        f[14] = 0xff;
        f[15] = 0xff; // claims a 65535-byte payload
        assert_eq!(decode(&f, RUN, None), Err(WireError::BadLength));
    }

    #[test]
    fn swapped_kind_rejected() {
        // Same length class (CRC kinds): the CRC covers the kind byte.
        let mut f = HEARTBEAT;
        f[1] = Kind::UpdateRequest as u8;
        assert_eq!(decode(&f, RUN, None), Err(WireError::BadCrc));
        // To an authenticated kind: the tag length no longer fits.
        let mut f = HEARTBEAT;
        f[1] = Kind::MapTile as u8;
        assert_eq!(decode(&f, RUN, Some(&KEY)), Err(WireError::Truncated));
    }

    #[test]
    fn resealed_bad_payloads_rejected() {
        let mut buf = [0u8; 64];
        // Trailing byte after a valid Heartbeat payload.
        let n = seal(Kind::Heartbeat, RUN, 0, &[1, 7, 0xac, 2, 0], None, &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, None), Err(WireError::BadPayload));
        // Unknown Role variant 2.
        let n = seal(Kind::Heartbeat, RUN, 0, &[2, 7, 0xac, 2], None, &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, None), Err(WireError::BadPayload));
        // Truncated payload.
        let n = seal(Kind::Heartbeat, RUN, 0, &[1, 7], None, &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, None), Err(WireError::BadPayload));
        // Overlong varint for a u16 (robot id 0x1_0000).
        let n = seal(
            Kind::UpdateRequest,
            RUN,
            0,
            &[0x80, 0x80, 0x04, 0, 0],
            None,
            &mut buf,
        )
        .unwrap();
        assert_eq!(decode(&buf[..n], RUN, None), Err(WireError::BadPayload));
        // PoseForecast with a non-bool priority byte.
        let mut p = [0u8; 1 + 1 + 16 + 1];
        p[18] = 2;
        let n = seal(Kind::PoseForecast, RUN, 0, &p, None, &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, None), Err(WireError::BadPayload));
        p[18] = 1;
        let n = seal(Kind::PoseForecast, RUN, 0, &p, None, &mut buf).unwrap();
        assert!(decode(&buf[..n], RUN, None).is_ok());
    }

    #[test]
    fn resealed_out_of_range_values_rejected() {
        let mut buf = [0u8; 64];
        // PoseForecast with x = NaN (0x7fc00000 LE).
        let mut p = [0u8; 19];
        p[2..6].copy_from_slice(&f32::NAN.to_le_bytes());
        let n = seal(Kind::PoseForecast, RUN, 0, &p, None, &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, None), Err(WireError::BadValue));
        // PolicyChunk index 1 of count 1.
        let mut buf = [0u8; 128];
        let p = [0xff, 0xff, 0x03, 2, 1, 1, 1, 0xaa];
        let n = seal(Kind::PolicyChunk, RUN, 0, &p, Some(&KEY), &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, Some(&KEY)), Err(WireError::BadValue));
        // PolicyChunk with count 0.
        let p = [0xff, 0xff, 0x03, 2, 0, 0, 1, 0xaa];
        let n = seal(Kind::PolicyChunk, RUN, 0, &p, Some(&KEY), &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, Some(&KEY)), Err(WireError::BadValue));
        // PolicyChunk claiming more than CHUNK_BYTES bytes (length varint 1025).
        let p = [0xff, 0xff, 0x03, 2, 0, 1, 0x81, 0x08, 0xaa];
        let n = seal(Kind::PolicyChunk, RUN, 0, &p, Some(&KEY), &mut buf).unwrap();
        assert_eq!(
            decode(&buf[..n], RUN, Some(&KEY)),
            Err(WireError::BadPayload)
        );
        // MapTile 0 x 0.
        let p = [1, 0, 0, 0, 0, 0];
        let n = seal(Kind::MapTile, RUN, 0, &p, Some(&KEY), &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, Some(&KEY)), Err(WireError::BadValue));
        // MapTile 65 x 1.
        let mut p = [0u8; 6 + 17];
        p[3] = 65;
        p[4] = 1;
        p[5] = 17;
        let n = seal(Kind::MapTile, RUN, 0, &p, Some(&KEY), &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, Some(&KEY)), Err(WireError::BadValue));
        // MapTile 2 x 2 with cell code 3, then with the right codes.
        let p = [1, 0, 0, 2, 2, 1, 0b11_00_01_00];
        let n = seal(Kind::MapTile, RUN, 0, &p, Some(&KEY), &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, Some(&KEY)), Err(WireError::BadValue));
        let p = [1, 0, 0, 2, 2, 1, 0b10_00_01_00];
        let n = seal(Kind::MapTile, RUN, 0, &p, Some(&KEY), &mut buf).unwrap();
        let Ok((_, Message::MapTile(t))) = decode(&buf[..n], RUN, Some(&KEY)) else {
            panic!("valid tile rejected");
        };
        assert_eq!(t.cell(1, 0), Some(crate::Cell::Free));
        assert_eq!(t.cell(1, 1), Some(crate::Cell::Occupied));
        // MapTile 1 x 1 with nonzero padding bits.
        let p = [1, 0, 0, 1, 1, 1, 0b0100_0001];
        let n = seal(Kind::MapTile, RUN, 0, &p, Some(&KEY), &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, Some(&KEY)), Err(WireError::BadValue));
    }

    #[test]
    fn encode_refuses_invalid_and_small_buffers() {
        let bad = Message::PoseForecast(PoseForecast {
            robot: 0,
            step: 0,
            x: f32::INFINITY,
            y: 0.0,
            pred_x: 0.0,
            pred_y: 0.0,
            priority: false,
        });
        let mut buf = [0u8; MAX_FRAME];
        assert_eq!(
            encode(&bad, RUN, 0, None, &mut buf),
            Err(WireError::BadValue)
        );
        for len in 0..HEARTBEAT.len() {
            let mut small = [0u8; 24];
            assert_eq!(
                encode(&heartbeat(), RUN, 9, None, &mut small[..len]),
                Err(WireError::BufferTooSmall),
                "len {len}"
            );
        }
        let mut exact = [0u8; 24];
        assert_eq!(encode(&heartbeat(), RUN, 9, None, &mut exact), Ok(24));
        assert_eq!(
            seal(Kind::Heartbeat, RUN, 0, &[0; 2000], None, &mut buf),
            Err(WireError::BufferTooSmall)
        );
    }

    /// The CRC in use (crc32fast with `fast-crc`) equals the bytewise table on
    /// every length 0..=1200 (all of crc32fast's fold widths and tails) and on
    /// the zlib check value of "123456789".
    #[test]
    fn crc32_matches_the_bytewise_table() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        let data: [u8; 1200] = core::array::from_fn(|i| (i * 131 + i / 7) as u8);
        for len in 0..=data.len() {
            for start in [0, 1, 3] {
                let d = &data[start.min(len)..len];
                assert_eq!(crc32(d), CRC32.checksum(d), "len {len} start {start}");
            }
        }
    }

    #[test]
    fn kind_bytes_round_trip() {
        for k in Kind::ALL {
            assert_eq!(Kind::from_u8(k as u8), Ok(k));
        }
        assert_eq!(Kind::from_u8(0), Err(WireError::BadKind(0)));
    }
}
