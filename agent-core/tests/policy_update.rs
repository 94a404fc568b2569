//! PolicyStorage (Algorithm 1, lines 15-22): a policy swaps in only when complete, newer, for
//! this robot, and its hash and blob check out; anything else leaves the running one untouched.

mod common;

use agent_core::{PolicyEvent, PolicyStorage, POLICY_BLOB_SMALL};
use common::{chunk, chunk_count, header, seeded_blob};
use shared::quant::BlobView;
use shared::{ALL_ROBOTS, CHUNK_BYTES};

const SMALL: usize = POLICY_BLOB_SMALL;

fn send_all(st: &mut PolicyStorage<SMALL>, b: &[u8], version: u32) -> PolicyEvent {
    st.on_header(&header(b, version, ALL_ROBOTS), 0);
    let mut last = PolicyEvent::NoHeader;
    for i in 0..chunk_count(b) {
        last = st.on_chunk(&chunk(b, version, i, ALL_ROBOTS), 0);
    }
    last
}

/// The running policy is exactly `b`: same shapes, input shift, weights and row records.
fn assert_runs(st: &PolicyStorage<SMALL>, b: &[u8]) {
    let (run, want) = (st.active().unwrap(), BlobView::parse(b).unwrap());
    assert_eq!(run.shapes(), want.shapes());
    assert_eq!(run.input_shift(), want.input_shift());
    for l in 0..want.shapes().len() {
        let (r, w) = (run.layer(l).unwrap(), want.layer(l).unwrap());
        assert_eq!(r.weights, w.weights, "layer {l} weights");
        assert_eq!(r.rows, w.rows, "layer {l} rows");
    }
}

#[test]
fn complete_policy_swaps_in_any_chunk_order() {
    let mut st = PolicyStorage::<SMALL>::new();
    let b = seeded_blob(1);
    let n = b.len();
    assert!(n.div_ceil(CHUNK_BYTES) >= 3);
    assert_eq!(
        st.on_header(&header(&b[..n], 5, ALL_ROBOTS), 0),
        PolicyEvent::Started
    );
    assert_eq!(
        st.on_chunk(&chunk(&b[..n], 5, 2, ALL_ROBOTS), 0),
        PolicyEvent::Stored
    );
    assert_eq!(
        st.on_chunk(&chunk(&b[..n], 5, 0, ALL_ROBOTS), 0),
        PolicyEvent::Stored
    );
    assert_eq!(
        st.on_chunk(&chunk(&b[..n], 5, 0, ALL_ROBOTS), 0),
        PolicyEvent::Duplicate
    );
    assert!(st.active().is_none());
    assert_eq!(
        st.on_chunk(&chunk(&b[..n], 5, 1, ALL_ROBOTS), 0),
        PolicyEvent::Swapped(5)
    );
    assert_eq!(st.version(), 5);
    assert_runs(&st, &b);
}

#[test]
fn partial_policy_leaves_running_one() {
    let mut st = PolicyStorage::<SMALL>::new();
    let (b1, b2) = (seeded_blob(1), seeded_blob(2));
    let (n1, n2) = (b1.len(), b2.len());
    assert_eq!(send_all(&mut st, &b1[..n1], 1), PolicyEvent::Swapped(1));
    st.on_header(&header(&b2[..n2], 2, ALL_ROBOTS), 0);
    st.on_chunk(&chunk(&b2[..n2], 2, 0, ALL_ROBOTS), 0);
    st.on_chunk(&chunk(&b2[..n2], 2, 1, ALL_ROBOTS), 0);
    assert_eq!(st.version(), 1);
    assert_runs(&st, &b1);
    assert_eq!(st.in_progress(), Some((2, 1)));
}

#[test]
fn bad_hash_leaves_running_one() {
    let mut st = PolicyStorage::<SMALL>::new();
    let (b1, b2) = (seeded_blob(1), seeded_blob(2));
    let (n1, n2) = (b1.len(), b2.len());
    send_all(&mut st, &b1[..n1], 1);
    let mut h = header(&b2[..n2], 2, ALL_ROBOTS);
    h.blob_sha256[0] ^= 1;
    st.on_header(&h, 0);
    let mut last = PolicyEvent::NoHeader;
    for i in 0..n2.div_ceil(CHUNK_BYTES) {
        last = st.on_chunk(&chunk(&b2[..n2], 2, i, ALL_ROBOTS), 0);
    }
    assert_eq!(last, PolicyEvent::BadBlob);
    assert_eq!(st.version(), 1);
    assert_runs(&st, &b1);
}

#[test]
fn corrupted_chunk_bytes_fail_the_hash() {
    let mut st = PolicyStorage::<SMALL>::new();
    let b = seeded_blob(3);
    let n = b.len();
    st.on_header(&header(&b[..n], 1, ALL_ROBOTS), 0);
    for i in 0..n.div_ceil(CHUNK_BYTES) {
        let mut c = chunk(&b[..n], 1, i, ALL_ROBOTS);
        if i == 1 {
            c.bytes[7] ^= 0x40;
        }
        st.on_chunk(&c, 0);
    }
    assert!(st.active().is_none());
    assert_eq!(st.version(), 0);
}

#[test]
fn replayed_and_older_policies_are_stale() {
    let mut st = PolicyStorage::<SMALL>::new();
    let (b1, b2) = (seeded_blob(1), seeded_blob(2));
    let (n1, n2) = (b1.len(), b2.len());
    assert_eq!(send_all(&mut st, &b2[..n2], 7), PolicyEvent::Swapped(7));
    // Replay of version 7 and an older version 6: both stale, running one unchanged.
    assert_eq!(
        st.on_header(&header(&b2[..n2], 7, ALL_ROBOTS), 0),
        PolicyEvent::Stale
    );
    assert_eq!(
        st.on_chunk(&chunk(&b2[..n2], 7, 0, ALL_ROBOTS), 0),
        PolicyEvent::Stale
    );
    assert_eq!(
        st.on_header(&header(&b1[..n1], 6, ALL_ROBOTS), 0),
        PolicyEvent::Stale
    );
    assert_eq!(
        st.on_chunk(&chunk(&b1[..n1], 6, 0, ALL_ROBOTS), 0),
        PolicyEvent::Stale
    );
    assert_eq!(st.version(), 7);
    assert_runs(&st, &b2);
}

#[test]
fn other_target_ignored_own_target_accepted() {
    let mut st = PolicyStorage::<SMALL>::new();
    let b = seeded_blob(4);
    let n = b.len();
    assert_eq!(
        st.on_header(&header(&b[..n], 1, 3), 2),
        PolicyEvent::OtherTarget
    );
    assert_eq!(
        st.on_chunk(&chunk(&b[..n], 1, 0, 3), 2),
        PolicyEvent::OtherTarget
    );
    assert!(st.in_progress().is_none());
    assert_eq!(
        st.on_header(&header(&b[..n], 1, 2), 2),
        PolicyEvent::Started
    );
    for i in 0..n.div_ceil(CHUNK_BYTES) {
        st.on_chunk(&chunk(&b[..n], 1, i, 2), 2);
    }
    assert_eq!(st.version(), 1);
}

#[test]
fn malformed_headers_and_chunks_rejected() {
    let mut st = PolicyStorage::<SMALL>::new();
    let b = seeded_blob(5);
    let n = b.len();
    let mut h = header(&b[..n], 1, ALL_ROBOTS);
    h.blob_len += 1;
    assert_eq!(st.on_header(&h, 0), PolicyEvent::Malformed);
    let mut h = header(&b[..n], 1, ALL_ROBOTS);
    h.chunk_count += 1;
    assert_eq!(st.on_header(&h, 0), PolicyEvent::Malformed);
    assert_eq!(
        st.on_chunk(&chunk(&b[..n], 1, 0, ALL_ROBOTS), 0),
        PolicyEvent::NoHeader
    );
    st.on_header(&header(&b[..n], 1, ALL_ROBOTS), 0);
    let mut c = chunk(&b[..n], 1, 0, ALL_ROBOTS);
    c.bytes.pop();
    assert_eq!(st.on_chunk(&c, 0), PolicyEvent::Malformed);
    let mut c = chunk(&b[..n], 1, 0, ALL_ROBOTS);
    c.count = 9;
    assert_eq!(st.on_chunk(&c, 0), PolicyEvent::Malformed);
}

#[test]
fn too_big_for_storage_is_malformed() {
    let mut st = PolicyStorage::<1024>::new();
    let b = seeded_blob(6);
    let n = b.len();
    assert_eq!(
        st.on_header(&header(&b[..n], 1, ALL_ROBOTS), 0),
        PolicyEvent::Malformed
    );
    assert_eq!(st.install(&b[..n], 1), Err(PolicyEvent::BadBlob));
}

#[test]
fn each_swap_runs_the_new_blob_and_its_layout() {
    let mut st = PolicyStorage::<SMALL>::new();
    let (b1, b2, b3) = (seeded_blob(1), seeded_blob(2), seeded_blob(3));
    st.install(&b1, 1).unwrap();
    assert_runs(&st, &b1);
    assert_eq!(send_all(&mut st, &b2, 2), PolicyEvent::Swapped(2));
    assert_runs(&st, &b2);
    st.install(&b3, 3).unwrap();
    assert_runs(&st, &b3);
    // A failed install keeps the running blob (and the layout parsed for it).
    assert_eq!(
        st.install(&b1[..b1.len() - 1], 4),
        Err(PolicyEvent::BadBlob)
    );
    assert_runs(&st, &b3);
    assert_eq!(st.version(), 3);
}
