//! `shared`: the wire between robots (agent-core) and the cloud (host-trainer).
//!
//! `#![no_std]`, no allocation. Every message is a plain `Repr` struct in
//! [`messages`]; [`envelope`] frames it with protocol version, run id, sequence
//! number and a tag under the run's key (HMAC-SHA256 for policy and map
//! messages, SipHash-2-4-128 for the rest); [`replay`] is the receivers'
//! per-sender sequence check. Decoding any byte string returns a typed
//! [`WireError`]; it never panics and never reads past the buffer.
//!
//! The layout, every message's fields and valid ranges, and a size table that
//! a test checks against real encodes are in `docs/wire.md`.
#![no_std]
#![forbid(unsafe_code)]

#[cfg(feature = "alloc")]
extern crate alloc;

pub mod actions;
pub mod consts;
pub mod envelope;
pub mod error;
pub mod messages;
pub mod quant;
pub mod replay;
pub mod transition_wire;

pub use consts::*;
pub use envelope::{decode, decode_transition, encode, AuthKey, Header, Kind, MAX_FRAME};
pub use error::WireError;
pub use messages::*;
