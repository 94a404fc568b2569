//! Fuzzes `shared::decode` two ways per input:
//! 1. the input as a raw frame, decoded with the run key (the expected run id
//!    is taken from the frame so the run check does not stop the fuzzer early);
//! 2. the input as `[kind byte, payload...]`, framed with a correct length and
//!    tag (SipHash-2-4-128 / HMAC-SHA256) by `shared::envelope::seal`, so the
//!    fuzzer reaches the postcard payload parser and the value checks of every
//!    kind (a random frame never carries a valid tag); such a frame never
//!    decodes under another key.
//! Any accepted message must validate and survive encode -> decode unchanged.
#![no_main]

use libfuzzer_sys::fuzz_target;
use shared::envelope::seal;
use shared::{decode, encode, AuthKey, Kind, WireError, MAX_FRAME};
use std::sync::OnceLock;

fn key() -> &'static AuthKey {
    static K: OnceLock<AuthKey> = OnceLock::new();
    K.get_or_init(|| AuthKey::new([0x5a; 32]))
}

fn other_key() -> &'static AuthKey {
    static K: OnceLock<AuthKey> = OnceLock::new();
    K.get_or_init(|| AuthKey::new([0xa5; 32]))
}

fn check_accepted(frame: &[u8], run: u64) {
    if let Ok((h, m)) = decode(frame, run, key()) {
        assert!(m.validate(), "decode accepted an invalid message");
        assert_eq!(Kind::of(&m), h.kind);
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(&m, h.run_id, h.seq, key(), &mut buf).expect("re-encode");
        let (h2, m2) = decode(&buf[..n], run, key()).expect("re-decode");
        assert_eq!(h2, h);
        assert_eq!(m2, m);
    }
}

fuzz_target!(|data: &[u8]| {
    let run = data
        .get(2..10)
        .and_then(|b| <[u8; 8]>::try_from(b).ok())
        .map(u64::from_le_bytes)
        .unwrap_or(0);
    check_accepted(data, run);

    if let Some((&k, payload)) = data.split_first() {
        if let Ok(kind) = Kind::from_u8(k) {
            let mut buf = [0u8; 70_000];
            if let Ok(n) = seal(kind, 42, 7, payload, key(), &mut buf) {
                check_accepted(&buf[..n], 42);
                if payload.len() <= u16::MAX as usize {
                    assert_eq!(decode(&buf[..n], 42, other_key()), Err(WireError::BadAuth));
                }
            }
        }
    }
});
