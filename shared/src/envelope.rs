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
//! | 16 | n | payload (postcard of the kind's struct) |
//! | 16+n | 4 or 32 | tag over bytes 0..16+n |
//!
//! The tag is HMAC-SHA256 under the run's [`AuthKey`] for `PolicyHeader`,
//! `PolicyChunk` and `MapTile` (so only the run's trainer can put a policy or a
//! map into a robot), and CRC-32 (ISO-HDLC) for every other kind.

use crate::error::WireError;
use crate::messages::*;
use crate::PROTOCOL_VERSION;
use hmac::{Hmac, Mac};
use sha2::Sha256;

/// Fixed header length in bytes.
pub const HEADER_LEN: usize = 16;
/// Largest frame any message produces (a full map tile or policy chunk plus HMAC).
pub const MAX_FRAME: usize = 1152;
const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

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
    pub fn tag_len(self) -> usize {
        if self.authenticated() {
            32
        } else {
            4
        }
    }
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
    // new_from_slice accepts any key length; a 32-byte key cannot fail.
    let mut mac = match <Hmac<Sha256> as Mac>::new_from_slice(&key.0) {
        Ok(m) => m,
        Err(_) => return [0; 32],
    };
    mac.update(data);
    mac.finalize().into_bytes().into()
}

fn verify_hmac(key: &AuthKey, data: &[u8], tag: &[u8]) -> bool {
    match <Hmac<Sha256> as Mac>::new_from_slice(&key.0) {
        Ok(mut m) => {
            m.update(data);
            m.verify_slice(tag).is_ok()
        }
        Err(_) => false,
    }
}

/// Writes `msg` as one frame into `out`; returns the frame length.
///
/// `key` is needed only for authenticated kinds (policy and map messages);
/// without one they fail with [`WireError::BadAuth`].
pub fn encode(
    msg: &Message,
    run_id: u64,
    seq: u32,
    key: Option<&AuthKey>,
    out: &mut [u8],
) -> Result<usize, WireError> {
    let kind = Kind::of(msg);
    if out.len() < HEADER_LEN + kind.tag_len() {
        return Err(WireError::BufferTooSmall);
    }
    let body_end = out.len() - kind.tag_len();
    let payload_buf = &mut out[HEADER_LEN..body_end];
    let n = match msg {
        Message::Transition(m) => postcard::to_slice(m, payload_buf).map(|s| s.len()),
        Message::PolicyHeader(m) => postcard::to_slice(m, payload_buf).map(|s| s.len()),
        Message::PolicyChunk(m) => postcard::to_slice(m, payload_buf).map(|s| s.len()),
        Message::MapTile(m) => postcard::to_slice(m, payload_buf).map(|s| s.len()),
        Message::UpdateRequest(m) => postcard::to_slice(m, payload_buf).map(|s| s.len()),
        Message::PoseForecast(m) => postcard::to_slice(m, payload_buf).map(|s| s.len()),
        Message::Heartbeat(m) => postcard::to_slice(m, payload_buf).map(|s| s.len()),
    }
    .map_err(|_| WireError::BufferTooSmall)?;
    if n > u16::MAX as usize {
        return Err(WireError::BufferTooSmall);
    }
    out[0] = PROTOCOL_VERSION;
    out[1] = kind as u8;
    out[2..10].copy_from_slice(&run_id.to_le_bytes());
    out[10..14].copy_from_slice(&seq.to_le_bytes());
    out[14..16].copy_from_slice(&(n as u16).to_le_bytes());
    let body = HEADER_LEN + n;
    if kind.authenticated() {
        let key = key.ok_or(WireError::BadAuth)?;
        let tag = hmac_tag(key, &out[..body]);
        out[body..body + 32].copy_from_slice(&tag);
    } else {
        let crc = CRC32.checksum(&out[..body]);
        out[body..body + 4].copy_from_slice(&crc.to_le_bytes());
    }
    Ok(body + kind.tag_len())
}

fn payload<'de, T: serde::Deserialize<'de>>(bytes: &'de [u8]) -> Result<T, WireError> {
    match postcard::take_from_bytes::<T>(bytes) {
        Ok((v, rest)) if rest.is_empty() => Ok(v),
        _ => Err(WireError::BadPayload),
    }
}

/// Reads one frame. Checks version, kind, length, run id, then the tag, then the
/// payload and its value ranges. Authenticated kinds need `key`.
pub fn decode(
    bytes: &[u8],
    expected_run: u64,
    key: Option<&AuthKey>,
) -> Result<(Header, Message), WireError> {
    if bytes.len() < HEADER_LEN {
        return Err(WireError::Truncated);
    }
    if bytes[0] != PROTOCOL_VERSION {
        return Err(WireError::BadVersion(bytes[0]));
    }
    let kind = Kind::from_u8(bytes[1])?;
    let mut run = [0u8; 8];
    run.copy_from_slice(&bytes[2..10]);
    let run_id = u64::from_le_bytes(run);
    let seq = u32::from_le_bytes([bytes[10], bytes[11], bytes[12], bytes[13]]);
    let n = u16::from_le_bytes([bytes[14], bytes[15]]) as usize;
    let body = HEADER_LEN + n;
    if bytes.len() < HEADER_LEN + kind.tag_len() {
        return Err(WireError::Truncated);
    }
    if bytes.len() != body + kind.tag_len() {
        return Err(WireError::BadLength);
    }
    let tag = &bytes[body..];
    if kind.authenticated() {
        let key = key.ok_or(WireError::BadAuth)?;
        if !verify_hmac(key, &bytes[..body], tag) {
            return Err(WireError::BadAuth);
        }
    } else if CRC32.checksum(&bytes[..body]).to_le_bytes() != tag {
        return Err(WireError::BadCrc);
    }
    if run_id != expected_run {
        return Err(WireError::WrongRun);
    }
    let p = &bytes[HEADER_LEN..body];
    let msg = match kind {
        Kind::Transition => {
            let m: Transition = payload(p)?;
            if !m.validate() {
                return Err(WireError::BadValue);
            }
            Message::Transition(m)
        }
        Kind::PolicyHeader => Message::PolicyHeader(payload(p)?),
        Kind::PolicyChunk => {
            let m: PolicyChunk = payload(p)?;
            if m.count == 0 || m.index >= m.count {
                return Err(WireError::BadValue);
            }
            Message::PolicyChunk(m)
        }
        Kind::MapTile => {
            let m: MapTile = payload(p)?;
            if !m.validate() {
                return Err(WireError::BadValue);
            }
            Message::MapTile(m)
        }
        Kind::UpdateRequest => Message::UpdateRequest(payload(p)?),
        Kind::PoseForecast => {
            let m: PoseForecast = payload(p)?;
            if !m.validate() {
                return Err(WireError::BadValue);
            }
            Message::PoseForecast(m)
        }
        Kind::Heartbeat => Message::Heartbeat(payload(p)?),
    };
    Ok((Header { run_id, seq, kind }, msg))
}
