//! Test helpers shared by agent-core's integration tests: small policy blobs and the
//! `PolicyHeader` / `PolicyChunk` messages (or wire frames) that carry them.
//!
//! Each test binary uses only some of these, hence `dead_code` is allowed.
#![allow(dead_code)]

use sha2::{Digest, Sha256};
use shared::quant::{quantize_into, BlobView, FloatLayer};
use shared::{
    AuthKey, Message, PolicyChunk, PolicyHeader, CHUNK_BYTES, MAX_FRAME, N_ACTIONS, OBS_DIM,
};

/// Width of the hidden layer of the test policies (29-48-5: about 2.9 KB, three chunks).
pub const HIDDEN: usize = 48;

/// A 29-48-5 blob, quantised without calibration; `w0(i)` and `w1(i)` give the float weights
/// (row-major `[out][in]`), `b1` the output biases.
pub fn blob(w0: impl Fn(usize) -> f32, w1: impl Fn(usize) -> f32, b1: [f32; N_ACTIONS]) -> Vec<u8> {
    let w0: Vec<f32> = (0..OBS_DIM * HIDDEN).map(w0).collect();
    let w1: Vec<f32> = (0..HIDDEN * N_ACTIONS).map(w1).collect();
    let layers = [
        FloatLayer {
            inputs: OBS_DIM,
            outputs: HIDDEN,
            weights: &w0,
            bias: &[0.0; HIDDEN],
        },
        FloatLayer {
            inputs: HIDDEN,
            outputs: N_ACTIONS,
            weights: &w1,
            bias: &b1,
        },
    ];
    let mut out = vec![0u8; agent_core::POLICY_BLOB_SMALL];
    let info = quantize_into(&layers, &[], &mut out).unwrap();
    out.truncate(info.blob_len);
    out
}

/// A blob whose weights depend on `seed` (different seeds give different blobs), no bias.
pub fn seeded_blob(seed: u32) -> Vec<u8> {
    blob(
        |i| (((i as u32 * 31 + seed * 17) % 61) as f32 - 30.0) / 100.0,
        |i| (((i as u32 * 7 + seed) % 41) as f32 - 20.0) / 50.0,
        [0.0; N_ACTIONS],
    )
}

/// A blob with small weights whose output bias makes it always prefer action `favourite`.
pub fn favourite_blob(favourite: usize) -> Vec<u8> {
    let mut b1 = [0f32; N_ACTIONS];
    b1[favourite] = 5.0;
    blob(
        |i| ((i * 31 % 61) as f32 - 30.0) / 1000.0,
        |i| ((i * 7 % 41) as f32 - 20.0) / 1000.0,
        b1,
    )
}

/// Number of chunks of `b`.
pub fn chunk_count(b: &[u8]) -> usize {
    b.len().div_ceil(CHUNK_BYTES)
}

/// The `PolicyHeader` announcing `b` as `version` for `target`.
pub fn header(b: &[u8], version: u32, target: u16) -> PolicyHeader {
    let view = BlobView::parse(b).unwrap();
    PolicyHeader {
        target,
        version,
        layers: heapless::Vec::from_slice(view.shapes()).unwrap(),
        input_shift: view.input_shift(),
        blob_len: b.len() as u32,
        chunk_count: chunk_count(b) as u16,
        blob_sha256: Sha256::digest(b).into(),
    }
}

/// Chunk `index` of `b`.
pub fn chunk(b: &[u8], version: u32, index: usize, target: u16) -> PolicyChunk {
    let s = index * CHUNK_BYTES;
    PolicyChunk {
        target,
        version,
        index: index as u16,
        count: chunk_count(b) as u16,
        bytes: heapless::Vec::from_slice(&b[s..(s + CHUNK_BYTES).min(b.len())]).unwrap(),
    }
}

/// The next sequence number: one counter for the whole test binary, so every frame a test
/// builds is newer than the ones before (robots drop replays, `agent_core::inbox_seqs`).
pub fn next_seq() -> u64 {
    static SEQ: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
    SEQ.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

/// `m` as one wire frame of run `run`, with the next sequence number.
pub fn encode(m: &Message, run: u64, key: &AuthKey) -> Vec<u8> {
    let mut b = vec![0u8; MAX_FRAME];
    let n = shared::encode(m, run, next_seq(), key, &mut b).unwrap();
    b.truncate(n);
    b
}

/// Header and every chunk of `b` as wire frames, in order.
pub fn policy_frames(b: &[u8], version: u32, target: u16, run: u64, key: &AuthKey) -> Vec<Vec<u8>> {
    let mut v = vec![encode(
        &Message::PolicyHeader(header(b, version, target)),
        run,
        key,
    )];
    for i in 0..chunk_count(b) {
        v.push(encode(
            &Message::PolicyChunk(chunk(b, version, i, target)),
            run,
            key,
        ));
    }
    v
}
