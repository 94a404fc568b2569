//! The envelope around every message.
//!
//! Wire layout (little endian), in the smoltcp style of a fixed header over bytes:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 1 | protocol version ([`crate::PROTOCOL_VERSION`]) |
//! | 1 | 1 | kind ([`Kind`]) |
//! | 2 | 8 | run id |
//! | 10 | 8 | sequence number (u64) |
//! | 18 | 2 | payload length n |
//! | 20 | n | payload (postcard of the kind's struct; `Transition`: the fixed layout of [`crate::transition_wire`]) |
//! | 20+n | 16 or 32 | tag over bytes 0..20+n |
//!
//! Every kind is authenticated under the run's [`AuthKey`]: HMAC-SHA256 (32
//! bytes) for `PolicyHeader`, `PolicyChunk` and `MapTile`, SipHash-2-4 with
//! 128-bit output (16 bytes) for the every-step kinds (`Transition`,
//! `UpdateRequest`, `PoseForecast`, `Heartbeat`), whose cost HMAC would
//! multiply on the robot and on the host's shared-memory hop. The full layout,
//! the measured costs and every message's size are in `docs/wire.md`.

use crate::error::WireError;
use crate::messages::*;
use crate::transition_wire::{read_transition, write_transition};
use crate::PROTOCOL_VERSION;
use core::hash::Hasher as _;
use hmac::{Hmac, Mac};
use sha2::Sha256;
use siphasher::sip128::{Hasher128 as _, SipHasher24};

/// Fixed header length in bytes.
pub const HEADER_LEN: usize = 20;
/// Buffer size enough for any frame. The largest frame a valid message makes
/// is a full policy chunk, 1092 bytes (`docs/wire.md`, checked by a test); the
/// rest is headroom.
pub const MAX_FRAME: usize = 1152;
/// Label of the SipHash key derivation: the SipHash key is the first 16 bytes
/// of HMAC-SHA256(run key, this label), so the two MACs never share key bytes.
pub const SIP_KEY_LABEL: &[u8] = b"cma-sa-cc wire v3 siphash-2-4-128";

/// The per-run 256-bit key: HMAC-SHA256 on policy and map messages, and (through
/// a 128-bit key derived from it once, in [`AuthKey::new`]) SipHash-2-4-128 on
/// every other kind.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct AuthKey {
    key: [u8; 32],
    sip: [u8; 16],
}

impl AuthKey {
    /// The run key `key`, and the SipHash key derived from it
    /// (HMAC-SHA256(key, [`SIP_KEY_LABEL`]), first 16 bytes).
    pub fn new(key: [u8; 32]) -> AuthKey {
        let full = hmac_tag(&key, &[SIP_KEY_LABEL]);
        let mut sip = [0u8; 16];
        sip.copy_from_slice(&full[..16]);
        AuthKey { key, sip }
    }
    /// The 32 bytes of the run key (to write the key file).
    pub fn bytes(&self) -> &[u8; 32] {
        &self.key
    }
}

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
    /// Kinds tagged with HMAC-SHA256 (policy and map, cloud to robot) rather
    /// than SipHash-2-4-128.
    pub fn hmac_tagged(self) -> bool {
        matches!(self, Kind::PolicyHeader | Kind::PolicyChunk | Kind::MapTile)
    }
    /// Bytes of the tag after the payload: 32 (HMAC-SHA256) or 16 (SipHash-2-4-128).
    pub fn tag_len(self) -> usize {
        if self.hmac_tagged() {
            32
        } else {
            16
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
    /// The sender's counter: a receiver drops a frame whose `seq` is not newer
    /// than the last it accepted from that sender ([`crate::replay`]).
    pub seq: u64,
    pub kind: Kind,
}

/// HMAC-SHA256 under `key` of the concatenated `parts`.
fn hmac_tag(key: &[u8; 32], parts: &[&[u8]]) -> [u8; 32] {
    let mut mac = new_mac(key);
    for p in parts {
        mac.update(p);
    }
    mac.finalize().into_bytes().into()
}

/// HMAC-SHA256 keyed with the run key. HMAC accepts keys of any length, so
/// `new_from_slice` cannot fail for 32 bytes; the fallback (an all-zero key)
/// is unreachable and still gives a valid, if useless, MAC rather than a panic.
fn new_mac(key: &[u8; 32]) -> Hmac<Sha256> {
    match <Hmac<Sha256> as Mac>::new_from_slice(key) {
        Ok(m) => m,
        Err(_) => <Hmac<Sha256> as Mac>::new(&Default::default()),
    }
}

/// SipHash-2-4 with 128-bit output under the derived key.
fn sip_tag(key: &AuthKey, data: &[u8]) -> [u8; 16] {
    let mut h = SipHasher24::new_with_key(&key.sip);
    h.write(data);
    h.finish128().as_bytes()
}

/// Writes `kind`'s tag over `body` into `tag` (exactly `kind.tag_len()` bytes).
fn write_tag(kind: Kind, key: &AuthKey, body: &[u8], tag: &mut [u8]) {
    if kind.hmac_tagged() {
        tag.copy_from_slice(&hmac_tag(&key.key, &[body]));
    } else {
        tag.copy_from_slice(&sip_tag(key, body));
    }
}

/// Constant-time tag check (`Mac::verify_slice`; for SipHash an OR of the
/// XORed bytes), so a forger learns nothing from how long the comparison took.
fn tag_ok(kind: Kind, key: &AuthKey, body: &[u8], tag: &[u8]) -> bool {
    if kind.hmac_tagged() {
        let mut mac = new_mac(&key.key);
        mac.update(body);
        mac.verify_slice(tag).is_ok()
    } else {
        let want = sip_tag(key, body);
        tag.len() == want.len() && want.iter().zip(tag).fold(0u8, |acc, (a, b)| acc | (a ^ b)) == 0
    }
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
    seq: u64,
    n: usize,
    key: &AuthKey,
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
        sq[4],
        sq[5],
        sq[6],
        sq[7],
        len[0],
        len[1],
    ];
    write_tag(kind, key, head_body, tag);
    Ok(total)
}

/// Writes `msg` as one frame into `out`; returns the frame length.
///
/// The message must pass [`Message::validate`] ([`WireError::BadValue`]
/// otherwise), so every frame this writes is one [`decode`] accepts.
/// Every kind is tagged under `key`. A buffer of [`MAX_FRAME`] bytes always
/// suffices.
pub fn encode(
    msg: &Message,
    run_id: u64,
    seq: u64,
    key: &AuthKey,
    out: &mut [u8],
) -> Result<usize, WireError> {
    let kind = Kind::of(msg);
    if !msg.validate() {
        return Err(WireError::BadValue);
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
/// (a receiver still validates everything).
pub fn seal(
    kind: Kind,
    run_id: u64,
    seq: u64,
    payload: &[u8],
    key: &AuthKey,
    out: &mut [u8],
) -> Result<usize, WireError> {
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

/// A [`PoseForecast`] payload, read field by field with postcard's rules (what [`payload`] gives
/// for it, without serde's visitor per field; a robot reads one per neighbour every step): `robot`
/// and `step` as unsigned LEB128 varints of at most 3 and 5 bytes (longer encodings of a value
/// accepted; the last allowed byte may carry only the 2 resp. 4 bits left), four little-endian
/// `f32`, `priority` one byte 0 or 1, no trailing bytes. Anything else is `BadPayload`; the test
/// `read_forecast_is_postcard` holds it to postcard on every edge.
#[inline(always)]
fn read_forecast(p: &[u8]) -> Result<PoseForecast, WireError> {
    let mut r = p;
    let robot = take_varint(&mut r, 3, 0b11).ok_or(WireError::BadPayload)? as u16;
    let step = take_varint(&mut r, 5, 0b1111).ok_or(WireError::BadPayload)?;
    match r {
        [x @ .., b] if x.len() == 16 && *b <= 1 => {
            let f = |i: usize| f32::from_le_bytes([x[i], x[i + 1], x[i + 2], x[i + 3]]);
            Ok(PoseForecast {
                robot,
                step,
                x: f(0),
                y: f(4),
                pred_x: f(8),
                pred_y: f(12),
                priority: *b == 1,
            })
        }
        _ => Err(WireError::BadPayload),
    }
}

/// postcard's unsigned varint of at most `max_bytes` bytes (7 bits each, low first, high bit:
/// more follow), the last of which may not exceed `last_max`; moves `r` past it. Fits a `u32`
/// for `max_bytes <= 5` (`last_max` < 16 there).
fn take_varint(r: &mut &[u8], max_bytes: u32, last_max: u8) -> Option<u32> {
    let mut out = 0u32;
    for i in 0..max_bytes {
        let (&b, rest) = r.split_first()?;
        *r = rest;
        out |= u32::from(b & 0x7f).wrapping_shl(7 * i);
        if b & 0x80 == 0 {
            return (i + 1 < max_bytes || b <= last_max).then_some(out);
        }
    }
    None
}

/// The fixed header's fields, parsed from its 20 bytes (version not yet checked).
struct RawHeader {
    version: u8,
    kind: u8,
    run_id: u64,
    seq: u64,
    len: u16,
}

impl RawHeader {
    fn parse(h: &[u8; HEADER_LEN]) -> RawHeader {
        let [v, k, r0, r1, r2, r3, r4, r5, r6, r7, s0, s1, s2, s3, s4, s5, s6, s7, l0, l1] = *h;
        RawHeader {
            version: v,
            kind: k,
            run_id: u64::from_le_bytes([r0, r1, r2, r3, r4, r5, r6, r7]),
            seq: u64::from_le_bytes([s0, s1, s2, s3, s4, s5, s6, s7]),
            len: u16::from_le_bytes([l0, l1]),
        }
    }
}

/// The kind a frame claims (byte 1 of the fixed header), without any other
/// check: for routing only (a receiver that hands frames of other kinds on
/// unopened). `None` for a frame without that byte or with an unknown kind.
/// [`decode`] still checks everything.
pub fn claimed_kind(bytes: &[u8]) -> Option<Kind> {
    Kind::from_u8(*bytes.get(1)?).ok()
}

/// [`open`] for a frame expected to be of `kind`: [`WireError::BadKind`] with the
/// kind byte for an authentic frame of another kind.
fn open_as<'a>(
    kind: Kind,
    bytes: &'a [u8],
    expected_run: u64,
    key: &AuthKey,
) -> Result<(Header, &'a [u8]), WireError> {
    let (header, p) = open(bytes, expected_run, key)?;
    if header.kind != kind {
        return Err(WireError::BadKind(header.kind as u8));
    }
    Ok((header, p))
}

/// Checks a frame's envelope, in this order: length of the fixed header,
/// version, kind, frame length against the length field and the kind's tag,
/// run id, the tag (HMAC-SHA256 or SipHash-2-4-128 under `key`). Returns the
/// header and the payload bytes, still to be parsed.
fn open<'a>(
    bytes: &'a [u8],
    expected_run: u64,
    key: &AuthKey,
) -> Result<(Header, &'a [u8]), WireError> {
    let u = open_untagged(bytes, expected_run)?;
    if !tag_ok(u.header.kind, key, u.body, u.tag) {
        return Err(WireError::BadAuth);
    }
    Ok((u.header, u.payload))
}

/// A frame whose envelope passed every check of [`open`] before the tag: the
/// header, the tagged bytes (`body`: header and payload), the tag and the payload.
struct Untagged<'a> {
    header: Header,
    body: &'a [u8],
    tag: &'a [u8],
    payload: &'a [u8],
}

/// [`open`]'s checks up to, not including, the tag.
#[inline]
fn open_untagged(bytes: &[u8], expected_run: u64) -> Result<Untagged<'_>, WireError> {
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
    let payload = body.get(HEADER_LEN..).ok_or(WireError::BadLength)?;
    let header = Header {
        run_id: h.run_id,
        seq: h.seq,
        kind,
    };
    Ok(Untagged {
        header,
        body,
        tag,
        payload,
    })
}

/// Reads one frame. Checks, in this order: length of the fixed header,
/// version, kind, frame length against the length field and the kind's tag,
/// run id, the tag (HMAC-SHA256 or SipHash-2-4-128 under `key`), then the
/// payload (postcard, no trailing bytes; a transition's fixed layout) and its
/// value ranges ([`Message::validate`]). Never panics; every byte string gives
/// a message or a [`WireError`]. Replays are the receiver's check
/// ([`crate::replay`]): `decode` returns the sequence number in the header.
pub fn decode(
    bytes: &[u8],
    expected_run: u64,
    key: &AuthKey,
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
        Kind::PoseForecast => {
            Message::PoseForecast(valid(read_forecast(p)?, PoseForecast::validate)?)
        }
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
    key: &AuthKey,
) -> Result<(Header, Transition), WireError> {
    let (header, p) = open_as(Kind::Transition, bytes, expected_run, key)?;
    match read_transition(p) {
        Some(t) if t.validate() => Ok((header, t)),
        Some(_) => Err(WireError::BadValue),
        None => Err(WireError::BadPayload),
    }
}

/// [`decode`] for a frame expected to be a [`PoseForecast`] (a robot hears one
/// from every neighbour every step): the same checks and the same errors, and
/// [`WireError::BadKind`] for a frame of another kind. Returns the forecast itself
/// rather than a [`Message`] (~1 KB, sized for a policy chunk), which would
/// otherwise be built and moved for each of them on the MCU.
pub fn decode_forecast(
    bytes: &[u8],
    expected_run: u64,
    key: &AuthKey,
) -> Result<(Header, PoseForecast), WireError> {
    open_forecast(bytes, expected_run)?.verify(key)
}

/// [`decode_forecast`] in two halves, for a receiver that may drop a frame before
/// its tag is computed: [`open_forecast`] makes every check before the tag (the
/// error of a frame failing one of them is [`decode_forecast`]'s) and parses the
/// payload; [`ForecastFrame::verify`] checks the tag and then gives the result
/// [`decode_forecast`] gives.
#[derive(Debug, Clone, Copy)]
pub struct ForecastFrame<'a> {
    header: Header,
    body: &'a [u8],
    tag: &'a [u8],
    /// The payload's verdict, reported only after the tag (as [`decode`] does):
    /// the forecast, or `BadKind` (another kind), `BadPayload` or `BadValue`.
    forecast: Result<PoseForecast, WireError>,
}

impl ForecastFrame<'_> {
    /// The header and the forecast the frame claims, if its payload is a valid
    /// forecast. **Not authenticated**: anyone can send these bytes. A receiver
    /// may use them only to drop the frame unchecked (dropping is always safe),
    /// never to change any state.
    pub fn claimed(&self) -> Option<(&Header, &PoseForecast)> {
        self.forecast.as_ref().ok().map(|f| (&self.header, f))
    }

    /// The tag check (`BadAuth`), then the payload's verdict: exactly
    /// [`decode_forecast`]'s result for the frame.
    #[inline]
    pub fn verify(self, key: &AuthKey) -> Result<(Header, PoseForecast), WireError> {
        if !tag_ok(self.header.kind, key, self.body, self.tag) {
            return Err(WireError::BadAuth);
        }
        Ok((self.header, self.forecast?))
    }
}

/// The first half of [`decode_forecast`]: the envelope's checks before the tag
/// (their errors), and the payload parsed and range-checked without the key.
#[inline(always)]
pub fn open_forecast(bytes: &[u8], expected_run: u64) -> Result<ForecastFrame<'_>, WireError> {
    let u = open_untagged(bytes, expected_run)?;
    let forecast = if u.header.kind != Kind::PoseForecast {
        Err(WireError::BadKind(u.header.kind as u8))
    } else {
        read_forecast(u.payload).and_then(|f| valid(f, PoseForecast::validate))
    };
    Ok(ForecastFrame {
        header: u.header,
        body: u.body,
        tag: u.tag,
        forecast,
    })
}

#[cfg(test)]
mod tests {
    //! Literal frames; the tags were computed independently in Python:
    //! `hmac.new(key, frame, sha256)` for HMAC and the derived SipHash key, and
    //! a SipHash-2-4-128 written from the paper's pseudo-code, checked against
    //! the reference implementation's test vectors (`fuzz/seeds/make_seeds.py`).
    use super::*;

    const RUN: u64 = 0x0102_0304_0506_0708;
    const KEY_BYTES: [u8; 32] = [
        0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24,
        25, 26, 27, 28, 29, 30, 31,
    ];
    fn key() -> AuthKey {
        AuthKey::new(KEY_BYTES)
    }

    /// Heartbeat { Trainer, step 7, time_ms 300, rejected 0 }, run RUN, seq 9.
    const HEARTBEAT: [u8; 41] = [
        0x03, 0x07, // version 3, kind Heartbeat
        0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01, // run id LE
        0x09, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // seq 9 (u64 LE)
        0x05, 0x00, // payload length 5
        0x01, 0x07, 0xac, 0x02, 0x00, // Trainer, 7, varint 300, 0
        0x16, 0x4a, 0x78, 0x1c, 0xa3, 0x7c, 0xe9, 0xa0, 0x92, 0xb6, 0xf9, 0xbe, 0xa8, 0xfd, 0xd2,
        0xdf, // SipHash-2-4-128
    ];

    /// PolicyChunk { target ALL_ROBOTS, version 2, index 0, count 1, [de ad] },
    /// run RUN, seq 5, HMAC-SHA256 under KEY.
    const CHUNK: [u8; 61] = [
        0x03, 0x03, 0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01, 0x05, 0x00, 0x00, 0x00, 0x00,
        0x00, 0x00, 0x00, 0x09, 0x00, // header (version 3), payload length 9
        0xff, 0xff, 0x03, 0x02, 0x00, 0x01, 0x02, 0xde, 0xad, // payload
        0x26, 0x0e, 0x17, 0xd0, 0x70, 0xd6, 0xf4, 0xa0, 0x7c, 0x3b, 0x2d, 0xab, 0x3c, 0x0d, 0xc4,
        0xac, 0x95, 0xd6, 0xac, 0xb4, 0x78, 0xff, 0xa1, 0xbe, 0x02, 0x05, 0xdc, 0x22, 0x79, 0x4e,
        0xa1, 0xed, // HMAC-SHA256
    ];

    /// UpdateRequest { robot 3, Collision, have_version 300 }, seq 1.
    const UPDATE: [u8; 40] = [
        0x03, 0x05, 0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01, 0x01, 0x00, 0x00, 0x00, 0x00,
        0x00, 0x00, 0x00, 0x04, 0x00, 0x03, 0x00, 0xac, 0x02, 0x2a, 0x74, 0x26, 0xab, 0xde, 0x8e,
        0xe9, 0xbc, 0xa4, 0x65, 0x30, 0x6d, 0xa9, 0xdf, 0xe8, 0x13,
    ];

    /// The derived SipHash key of KEY: HMAC-SHA256(KEY, label)[..16] (Python).
    #[test]
    fn decode_forecast_agrees_with_decode() {
        let f = PoseForecast {
            robot: 3,
            step: 9,
            x: 1.5,
            y: -2.0,
            pred_x: 1.53,
            pred_y: -2.0,
            priority: true,
        };
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(&Message::PoseForecast(f), RUN, 5, &key(), &mut buf).unwrap();
        let frame = &buf[..n];
        let (h, g) = decode_forecast(frame, RUN, &key()).unwrap();
        assert_eq!((h.seq, h.kind, g), (5, Kind::PoseForecast, f));
        // Every corruption gives decode's error.
        for i in 0..n {
            let mut bad = frame.to_vec();
            bad[i] ^= 0x40;
            let want = decode(&bad, RUN, &key()).map(|(h, _)| h);
            assert_eq!(
                decode_forecast(&bad, RUN, &key()).map(|(h, _)| h),
                want,
                "byte {i}"
            );
        }
        assert_eq!(
            decode_forecast(&frame[..n - 1], RUN, &key()).map(|(h, _)| h),
            decode(&frame[..n - 1], RUN, &key()).map(|(h, _)| h)
        );
        // The two halves: the claimed forecast before the tag, the same result after it.
        let opened = open_forecast(frame, RUN).unwrap();
        assert_eq!(opened.claimed().map(|(h, g)| (h.seq, *g)), Some((5, f)));
        assert_eq!(opened.verify(&key()), Ok((h, f)));
        let mut forged = frame.to_vec();
        forged[n - 1] ^= 1;
        let opened = open_forecast(&forged, RUN).unwrap();
        assert_eq!(
            opened.claimed().map(|(_, g)| *g),
            Some(f),
            "claimed, not checked"
        );
        assert_eq!(opened.verify(&key()), Err(WireError::BadAuth));
        assert!(matches!(
            open_forecast(&frame[..n - 1], RUN),
            Err(WireError::BadLength)
        ));
        for i in 0..n {
            let mut bad = frame.to_vec();
            bad[i] ^= 0x40;
            let two = open_forecast(&bad, RUN).and_then(|o| o.verify(&key()));
            assert_eq!(two, decode_forecast(&bad, RUN, &key()), "byte {i}");
        }
        // Another kind: BadKind with its byte.
        let m = Message::UpdateRequest(crate::messages::UpdateRequest {
            robot: 1,
            reason: crate::messages::UpdateReason::Collision,
            have_version: 0,
        });
        let n = encode(&m, RUN, 6, &key(), &mut buf).unwrap();
        assert_eq!(
            decode_forecast(&buf[..n], RUN, &key()),
            Err(WireError::BadKind(Kind::UpdateRequest as u8))
        );
        let opened = open_forecast(&buf[..n], RUN).unwrap();
        assert!(opened.claimed().is_none());
        buf[n - 1] ^= 1;
        assert_eq!(
            decode_forecast(&buf[..n], RUN, &key()),
            Err(WireError::BadAuth),
            "the tag is checked before the kind"
        );
    }

    /// [`read_forecast`] against postcard on encoded forecasts, every truncation and extension,
    /// every single-byte change, overlong and overflowing varints, and random byte strings.
    #[test]
    fn read_forecast_is_postcard() {
        let pc = |p: &[u8]| payload::<PoseForecast>(p);
        let same = |p: &[u8]| {
            let (a, b) = (read_forecast(p), pc(p));
            let bits = |r: &Result<PoseForecast, WireError>| {
                r.as_ref()
                    .map(|f| {
                        (
                            f.robot,
                            f.step,
                            f.x.to_bits(),
                            f.y.to_bits(),
                            f.pred_x.to_bits(),
                            f.pred_y.to_bits(),
                            f.priority,
                        )
                    })
                    .map_err(|e| *e)
            };
            assert_eq!(bits(&a), bits(&b), "{p:02x?}");
        };
        let mut s = 0x2545_f491u32;
        let mut rnd = move || {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            s
        };
        let mut buf = [0u8; 64];
        for k in 0..3000u32 {
            let f = PoseForecast {
                robot: [0, 1, 127, 128, 16383, 16384, u16::MAX, rnd() as u16][k as usize % 8],
                step: [0, 127, 128, 1 << 21, 1 << 28, u32::MAX, rnd()][k as usize % 7],
                x: f32::from_bits(rnd()),
                y: 1.5,
                pred_x: -0.0,
                pred_y: f32::NAN,
                priority: k % 3 == 0,
            };
            let n = postcard::to_slice(&f, &mut buf).unwrap().len();
            let p = &buf[..n];
            same(p);
            for cut in 0..n {
                same(&p[..cut]);
            }
            let mut long = [0u8; 65];
            long[..n].copy_from_slice(p);
            long[n] = rnd() as u8;
            same(&long[..n + 1]);
            for i in 0..n {
                let mut q = long;
                q[i] ^= 1 << (rnd() % 8);
                same(&q[..n]);
                q[i] = rnd() as u8;
                same(&q[..n]);
            }
        }
        // Overlong and overflowing varints of both fields.
        let tail = [0u8; 17];
        for robot in [
            &[0x80, 0x00][..],
            &[0xff, 0xff, 0x03],
            &[0xff, 0xff, 0x04],
            &[0x80, 0x80, 0x80],
            &[0x80, 0x80, 0x00],
        ] {
            for step in [
                &[0x00][..],
                &[0x80, 0x80, 0x80, 0x80, 0x0f],
                &[0x80, 0x80, 0x80, 0x80, 0x10],
                &[0xff, 0xff, 0xff, 0xff, 0x8f],
                &[0x81, 0x00],
            ] {
                let mut p = [0u8; 40];
                let n = robot.len() + step.len() + tail.len();
                p[..robot.len()].copy_from_slice(robot);
                p[robot.len()..robot.len() + step.len()].copy_from_slice(step);
                same(&p[..n]);
                same(&p[..n - 1]);
                p[n - 1] = 2;
                same(&p[..n]);
            }
        }
        for _ in 0..20_000 {
            let n = (rnd() % 30) as usize;
            let mut p = [0u8; 30];
            p.iter_mut().for_each(|b| *b = rnd() as u8);
            same(&p[..n]);
        }
    }

    #[test]
    fn claimed_kind_reads_byte_1_only() {
        let mut buf = [0u8; MAX_FRAME];
        let m = Message::Heartbeat(crate::messages::Heartbeat {
            role: crate::messages::Role::Trainer,
            step: 3,
            time_ms: 0,
            rejected: 0,
        });
        let n = encode(&m, 7, 1, &key(), &mut buf).unwrap();
        assert_eq!(claimed_kind(&buf[..n]), Some(Kind::Heartbeat));
        assert_eq!(
            claimed_kind(&[0, Kind::PoseForecast as u8]),
            Some(Kind::PoseForecast)
        );
        assert_eq!(claimed_kind(&[3]), None);
        assert_eq!(claimed_kind(&[3, 0xEE, 1, 2]), None);
    }

    #[test]
    fn sip_key_is_derived_by_hmac() {
        assert_eq!(
            key().sip,
            [
                0xda, 0x7d, 0x29, 0x5b, 0x4a, 0x38, 0xb0, 0x4b, 0x95, 0x68, 0x0f, 0x7a, 0xd1, 0xe0,
                0x63, 0x1f
            ]
        );
        assert_eq!(key().bytes(), &KEY_BYTES);
    }

    /// siphasher's SipHash-2-4-128 against the reference implementation's
    /// vectors (key 00..0f; messages 00..len-1 for len 0 and 15).
    #[test]
    fn siphash_matches_reference_vectors() {
        let k = AuthKey {
            key: [0; 32],
            sip: core::array::from_fn(|i| i as u8),
        };
        let msg: [u8; 15] = core::array::from_fn(|i| i as u8);
        assert_eq!(
            sip_tag(&k, &[]),
            [
                0xa3, 0x81, 0x7f, 0x04, 0xba, 0x25, 0xa8, 0xe6, 0x6d, 0xf6, 0x72, 0x14, 0xc7, 0x55,
                0x02, 0x93
            ]
        );
        assert_eq!(
            sip_tag(&k, &msg),
            [
                0x54, 0x93, 0xe9, 0x99, 0x33, 0xb0, 0xa8, 0x11, 0x7e, 0x08, 0xec, 0x0f, 0x97, 0xcf,
                0xc3, 0xd9
            ]
        );
    }

    fn heartbeat() -> Message {
        Message::Heartbeat(Heartbeat {
            role: Role::Trainer,
            step: 7,
            time_ms: 300,
            rejected: 0,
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
        let n = encode(&heartbeat(), RUN, 9, &key(), &mut buf).unwrap();
        assert_eq!(&buf[..n], &HEARTBEAT[..]);
    }

    #[test]
    fn heartbeat_decodes_from_known_bytes() {
        let (h, m) = decode(&HEARTBEAT, RUN, &key()).unwrap();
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
        let n = encode(&msg, RUN, 1, &key(), &mut buf).unwrap();
        assert_eq!(&buf[..n], &UPDATE[..]);
        assert_eq!(decode(&UPDATE, RUN, &key()).unwrap().1, msg);
    }

    #[test]
    fn policy_chunk_hmac_matches_reference() {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(&chunk(), RUN, 5, &key(), &mut buf).unwrap();
        assert_eq!(&buf[..n], &CHUNK[..]);
        let (h, m) = decode(&CHUNK, RUN, &key()).unwrap();
        assert_eq!(h.kind, Kind::PolicyChunk);
        assert_eq!(m, chunk());
    }

    /// A transition frame is the header, [`write_transition`]'s 314 bytes, and
    /// the SipHash-2-4-128 of everything before it.
    #[test]
    fn transition_frame_is_header_fixed_payload_tag() {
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
        let n = encode(&Message::Transition(t.clone()), RUN, 9, &key(), &mut buf).unwrap();
        assert_eq!(
            n,
            HEADER_LEN + crate::transition_wire::TRANSITION_BYTES + 16
        );
        assert_eq!(n, 350);
        assert_eq!(&buf[..2], &[PROTOCOL_VERSION, Kind::Transition as u8]);
        assert_eq!(&buf[10..18], &9u64.to_le_bytes());
        assert_eq!(&buf[18..20], &314u16.to_le_bytes());
        let mut payload = [0u8; crate::transition_wire::TRANSITION_BYTES];
        write_transition(&t, &mut payload).unwrap();
        assert_eq!(&buf[HEADER_LEN..n - 16], &payload[..]);
        assert_eq!(&buf[n - 16..n], &sip_tag(&key(), &buf[..n - 16]));
        assert_eq!(
            decode(&buf[..n], RUN, &key()),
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
        let p = &buf[HEADER_LEN..n - 16].to_vec();
        let mut out = [0u8; MAX_FRAME];
        for bad in [&p[..p.len() - 1], &[p.as_slice(), &[0]].concat()[..]] {
            let k = seal(Kind::Transition, RUN, 0, bad, &key(), &mut out).unwrap();
            assert_eq!(decode(&out[..k], RUN, &key()), Err(WireError::BadPayload));
        }
        let mut nan = p.clone();
        nan[10..14].copy_from_slice(&f32::NAN.to_le_bytes());
        let k = seal(Kind::Transition, RUN, 0, &nan, &key(), &mut out).unwrap();
        assert_eq!(decode(&out[..k], RUN, &key()), Err(WireError::BadValue));
        // decode_transition: the same transition, the same errors, BadKind for other kinds.
        assert_eq!(
            decode_transition(&buf[..n], RUN, &key()),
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
            decode_transition(&out[..k], RUN, &key()),
            Err(WireError::BadValue)
        );
        assert_eq!(
            decode_transition(&buf[..n], RUN + 1, &key()),
            Err(WireError::WrongRun)
        );
        assert_eq!(
            decode_transition(&HEARTBEAT, RUN, &key()),
            Err(WireError::BadKind(Kind::Heartbeat as u8))
        );
        assert_eq!(
            decode_transition(&buf[..n - 1], RUN, &key()),
            Err(WireError::BadLength)
        );
        // A buffer that cannot hold the frame.
        assert_eq!(
            encode(&Message::Transition(t), RUN, 9, &key(), &mut buf[..n - 1]),
            Err(WireError::BufferTooSmall)
        );
    }

    #[test]
    fn sip_tag_flip_rejected() {
        for i in 0..HEARTBEAT.len() {
            let mut f = HEARTBEAT;
            f[i] ^= 0x01;
            let r = decode(&f, RUN, &key());
            match i {
                0 => assert_eq!(r, Err(WireError::BadVersion(2))),
                2..=9 => assert_eq!(r, Err(WireError::WrongRun), "byte {i}"),
                18 | 19 => assert_eq!(r, Err(WireError::BadLength), "byte {i}"),
                _ => assert_eq!(r, Err(WireError::BadAuth), "byte {i}"),
            }
        }
    }

    /// A frame without the key: every kind under another key is `BadAuth`,
    /// including the every-step kinds that CRC-32 did not protect before
    /// protocol version 3.
    #[test]
    fn every_kind_under_another_key_rejected() {
        let other = AuthKey::new([7; 32]);
        let mut buf = [0u8; MAX_FRAME];
        let forged = [
            heartbeat(),
            Message::UpdateRequest(UpdateRequest {
                robot: 3,
                reason: UpdateReason::Collision,
                have_version: 300,
            }),
            chunk(),
        ];
        for m in forged {
            let n = encode(&m, RUN, 9, &other, &mut buf).unwrap();
            assert_eq!(decode(&buf[..n], RUN, &key()), Err(WireError::BadAuth));
        }
    }

    #[test]
    fn wrong_run_rejected() {
        assert_eq!(
            decode(&HEARTBEAT, RUN + 1, &key()),
            Err(WireError::WrongRun)
        );
        assert_eq!(decode(&CHUNK, 0, &key()), Err(WireError::WrongRun));
    }

    #[test]
    fn hmac_under_wrong_key_rejected() {
        let mut k = KEY_BYTES;
        k[31] ^= 1;
        let other = AuthKey::new(k);
        assert_eq!(decode(&CHUNK, RUN, &other), Err(WireError::BadAuth));
    }

    #[test]
    fn hmac_tag_or_payload_flip_rejected() {
        for i in HEADER_LEN..CHUNK.len() {
            let mut f = CHUNK;
            f[i] ^= 0x10;
            assert_eq!(decode(&f, RUN, &key()), Err(WireError::BadAuth), "byte {i}");
        }
    }

    #[test]
    fn header_errors() {
        assert_eq!(decode(&[], RUN, &key()), Err(WireError::Truncated));
        assert_eq!(
            decode(&HEARTBEAT[..19], RUN, &key()),
            Err(WireError::Truncated)
        );
        // Version 1 (postcard transitions), 2 (CRC-32 tags) and an unknown one.
        for v in [1u8, 2, 4] {
            let mut f = HEARTBEAT;
            f[0] = v;
            assert_eq!(decode(&f, RUN, &key()), Err(WireError::BadVersion(v)));
        }
        for k in [0u8, 8, 0xff] {
            let mut f = HEARTBEAT;
            f[1] = k;
            assert_eq!(decode(&f, RUN, &key()), Err(WireError::BadKind(k)));
        }
        // Header complete but no room for the tag.
        assert_eq!(
            decode(&HEARTBEAT[..35], RUN, &key()),
            Err(WireError::Truncated)
        );
        assert_eq!(decode(&CHUNK[..40], RUN, &key()), Err(WireError::Truncated));
    }

    #[test]
    fn length_mismatch_rejected() {
        assert_eq!(
            decode(&HEARTBEAT[..40], RUN, &key()),
            Err(WireError::BadLength)
        );
        let mut long = [0u8; 42];
        long[..41].copy_from_slice(&HEARTBEAT);
        assert_eq!(decode(&long, RUN, &key()), Err(WireError::BadLength));
        let mut f = HEARTBEAT;
        f[18] = 0xff;
        f[19] = 0xff; // claims a 65535-byte payload
        assert_eq!(decode(&f, RUN, &key()), Err(WireError::BadLength));
    }

    #[test]
    fn swapped_kind_rejected() {
        // Same tag length (SipHash kinds): the tag covers the kind byte.
        let mut f = HEARTBEAT;
        f[1] = Kind::UpdateRequest as u8;
        assert_eq!(decode(&f, RUN, &key()), Err(WireError::BadAuth));
        // To an authenticated kind: the tag length no longer fits.
        let mut f = HEARTBEAT;
        f[1] = Kind::MapTile as u8;
        assert_eq!(decode(&f, RUN, &key()), Err(WireError::Truncated));
    }

    #[test]
    fn resealed_bad_payloads_rejected() {
        let mut buf = [0u8; 64];
        // Trailing byte after a valid Heartbeat payload.
        let n = seal(
            Kind::Heartbeat,
            RUN,
            0,
            &[1, 7, 0xac, 2, 0, 0],
            &key(),
            &mut buf,
        )
        .unwrap();
        assert_eq!(decode(&buf[..n], RUN, &key()), Err(WireError::BadPayload));
        // Unknown Role variant 2.
        let n = seal(
            Kind::Heartbeat,
            RUN,
            0,
            &[2, 7, 0xac, 2, 0],
            &key(),
            &mut buf,
        )
        .unwrap();
        assert_eq!(decode(&buf[..n], RUN, &key()), Err(WireError::BadPayload));
        // Truncated payload.
        let n = seal(Kind::Heartbeat, RUN, 0, &[1, 7], &key(), &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, &key()), Err(WireError::BadPayload));
        // Overlong varint for a u16 (robot id 0x1_0000).
        let n = seal(
            Kind::UpdateRequest,
            RUN,
            0,
            &[0x80, 0x80, 0x04, 0, 0],
            &key(),
            &mut buf,
        )
        .unwrap();
        assert_eq!(decode(&buf[..n], RUN, &key()), Err(WireError::BadPayload));
        // PoseForecast with a non-bool priority byte.
        let mut p = [0u8; 1 + 1 + 16 + 1];
        p[18] = 2;
        let n = seal(Kind::PoseForecast, RUN, 0, &p, &key(), &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, &key()), Err(WireError::BadPayload));
        p[18] = 1;
        let n = seal(Kind::PoseForecast, RUN, 0, &p, &key(), &mut buf).unwrap();
        assert!(decode(&buf[..n], RUN, &key()).is_ok());
    }

    #[test]
    fn resealed_out_of_range_values_rejected() {
        let mut buf = [0u8; 64];
        // PoseForecast with x = NaN (0x7fc00000 LE).
        let mut p = [0u8; 19];
        p[2..6].copy_from_slice(&f32::NAN.to_le_bytes());
        let n = seal(Kind::PoseForecast, RUN, 0, &p, &key(), &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, &key()), Err(WireError::BadValue));
        // PolicyChunk index 1 of count 1.
        let mut buf = [0u8; 128];
        let p = [0xff, 0xff, 0x03, 2, 1, 1, 1, 0xaa];
        let n = seal(Kind::PolicyChunk, RUN, 0, &p, &key(), &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, &key()), Err(WireError::BadValue));
        // PolicyChunk with count 0.
        let p = [0xff, 0xff, 0x03, 2, 0, 0, 1, 0xaa];
        let n = seal(Kind::PolicyChunk, RUN, 0, &p, &key(), &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, &key()), Err(WireError::BadValue));
        // PolicyChunk claiming more than CHUNK_BYTES bytes (length varint 1025).
        let p = [0xff, 0xff, 0x03, 2, 0, 1, 0x81, 0x08, 0xaa];
        let n = seal(Kind::PolicyChunk, RUN, 0, &p, &key(), &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, &key()), Err(WireError::BadPayload));
        // MapTile 0 x 0.
        let p = [1, 0, 0, 0, 0, 0];
        let n = seal(Kind::MapTile, RUN, 0, &p, &key(), &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, &key()), Err(WireError::BadValue));
        // MapTile 65 x 1.
        let mut p = [0u8; 6 + 17];
        p[3] = 65;
        p[4] = 1;
        p[5] = 17;
        let n = seal(Kind::MapTile, RUN, 0, &p, &key(), &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, &key()), Err(WireError::BadValue));
        // MapTile 2 x 2 with cell code 3, then with the right codes.
        let p = [1, 0, 0, 2, 2, 1, 0b11_00_01_00];
        let n = seal(Kind::MapTile, RUN, 0, &p, &key(), &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, &key()), Err(WireError::BadValue));
        let p = [1, 0, 0, 2, 2, 1, 0b10_00_01_00];
        let n = seal(Kind::MapTile, RUN, 0, &p, &key(), &mut buf).unwrap();
        let Ok((_, Message::MapTile(t))) = decode(&buf[..n], RUN, &key()) else {
            panic!("valid tile rejected");
        };
        assert_eq!(t.cell(1, 0), Some(crate::Cell::Free));
        assert_eq!(t.cell(1, 1), Some(crate::Cell::Occupied));
        // MapTile 1 x 1 with nonzero padding bits.
        let p = [1, 0, 0, 1, 1, 1, 0b0100_0001];
        let n = seal(Kind::MapTile, RUN, 0, &p, &key(), &mut buf).unwrap();
        assert_eq!(decode(&buf[..n], RUN, &key()), Err(WireError::BadValue));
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
            encode(&bad, RUN, 0, &key(), &mut buf),
            Err(WireError::BadValue)
        );
        for len in 0..HEARTBEAT.len() {
            let mut small = [0u8; 41];
            assert_eq!(
                encode(&heartbeat(), RUN, 9, &key(), &mut small[..len]),
                Err(WireError::BufferTooSmall),
                "len {len}"
            );
        }
        let mut exact = [0u8; 41];
        assert_eq!(encode(&heartbeat(), RUN, 9, &key(), &mut exact), Ok(41));
        assert_eq!(
            seal(Kind::Heartbeat, RUN, 0, &[0; 2000], &key(), &mut buf),
            Err(WireError::BufferTooSmall)
        );
    }

    #[test]
    fn kind_bytes_round_trip() {
        for k in Kind::ALL {
            assert_eq!(Kind::from_u8(k as u8), Ok(k));
        }
        assert_eq!(Kind::from_u8(0), Err(WireError::BadKind(0)));
    }
}
