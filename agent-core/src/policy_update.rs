//! Policy update (Algorithm 1, lines 15-22): a `PolicyHeader` followed by its `PolicyChunk`s is
//! assembled into the inactive buffer; the buffers swap only when every chunk has arrived, the
//! version is newer than the running one, the blob's SHA-256 matches the header, and the blob
//! parses. The envelope's HMAC has already been checked by `shared::decode` before a message gets
//! here. A bad, partial, replayed or older policy leaves the running one untouched; a policy for
//! another robot's `target` is ignored.

use sha2::{Digest, Sha256};
use shared::messages::{LayerShape, PolicyChunk, PolicyHeader};
use shared::quant::{blob_len, check_shapes, BlobView};
use shared::{ALL_ROBOTS, CHUNK_BYTES, MAX_LAYERS};

/// Blob bytes of the paper's profile with the widest accepted input: 64-512-512-5.
pub const POLICY_BLOB_MAX: usize = blob_len(&[
    LayerShape {
        inputs: 64,
        outputs: 512,
    },
    LayerShape {
        inputs: 512,
        outputs: 512,
    },
    LayerShape {
        inputs: 512,
        outputs: 5,
    },
]);
/// Blob bytes of the small Cortex-M4 profile with the widest accepted input: 64-64-64-5.
pub const POLICY_BLOB_SMALL: usize = blob_len(&[
    LayerShape {
        inputs: 64,
        outputs: 64,
    },
    LayerShape {
        inputs: 64,
        outputs: 64,
    },
    LayerShape {
        inputs: 64,
        outputs: 5,
    },
]);
/// Most chunks a policy may have (covers [`POLICY_BLOB_MAX`]).
pub const MAX_CHUNKS: usize = POLICY_BLOB_MAX.div_ceil(CHUNK_BYTES);
const BITSET_WORDS: usize = MAX_CHUNKS.div_ceil(32);

/// What happened to one policy message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PolicyEvent {
    /// Header accepted: assembly of `version` started.
    Started,
    /// Chunk stored; more are missing.
    Stored,
    /// Last chunk stored, hash and blob checked, buffers swapped: `version` now runs.
    Swapped(u32),
    /// Duplicate header or chunk of the assembly in progress (harmless).
    Duplicate,
    /// Addressed to another robot.
    OtherTarget,
    /// Version not newer than the running (or the assembling) one: replayed or old.
    Stale,
    /// Chunk without a matching header in progress.
    NoHeader,
    /// Header or chunk inconsistent (sizes, shapes, count).
    Malformed,
    /// All chunks arrived but the SHA-256 or the blob check failed; the assembly is dropped.
    BadBlob,
}

/// Double-buffered policy storage, caller provided (e.g. a `static`), `B` bytes per buffer.
pub struct PolicyStorage<const B: usize = POLICY_BLOB_MAX> {
    bufs: [[u8; B]; 2],
    /// Which buffer runs (0 or 1).
    active: usize,
    active_len: usize,
    active_version: u32,
    has_active: bool,
    // Assembly in progress (into the other buffer).
    asm: Option<Assembly>,
    have: [u32; BITSET_WORDS],
    n_have: usize,
}

#[derive(Debug, Clone, Copy)]
struct Assembly {
    version: u32,
    blob_len: usize,
    chunk_count: usize,
    sha256: [u8; 32],
    input_shift: u8,
    shapes: [LayerShape; MAX_LAYERS],
    n_layers: usize,
}

impl<const B: usize> Default for PolicyStorage<B> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const B: usize> PolicyStorage<B> {
    /// Empty storage (no policy yet). `const`, so it can live in a `static`.
    pub const fn new() -> Self {
        PolicyStorage {
            bufs: [[0; B]; 2],
            active: 0,
            active_len: 0,
            active_version: 0,
            has_active: false,
            asm: None,
            have: [0; BITSET_WORDS],
            n_have: 0,
        }
    }

    /// The running policy's version (0 = none yet).
    pub fn version(&self) -> u32 {
        if self.has_active {
            self.active_version
        } else {
            0
        }
    }

    /// The running policy, validated.
    pub fn active(&self) -> Option<BlobView<'_>> {
        if !self.has_active {
            return None;
        }
        BlobView::parse(self.bufs[self.active].get(..self.active_len)?).ok()
    }

    /// Version being assembled and how many of its chunks are still missing.
    pub fn in_progress(&self) -> Option<(u32, usize)> {
        self.asm
            .map(|a| (a.version, a.chunk_count.saturating_sub(self.n_have)))
    }

    /// Installs a blob directly (tests, local evaluation): same checks as a wire update except the
    /// hash. Fails (and keeps the running policy) if the blob is invalid, too big, or not newer.
    pub fn install(&mut self, blob: &[u8], version: u32) -> Result<(), PolicyEvent> {
        if self.has_active && version <= self.active_version {
            return Err(PolicyEvent::Stale);
        }
        if blob.len() > B || BlobView::parse(blob).is_err() {
            return Err(PolicyEvent::BadBlob);
        }
        let other = 1 - self.active;
        self.bufs[other][..blob.len()].copy_from_slice(blob);
        self.swap_in(other, blob.len(), version);
        Ok(())
    }

    fn swap_in(&mut self, buf: usize, len: usize, version: u32) {
        self.active = buf;
        self.active_len = len;
        self.active_version = version;
        self.has_active = true;
        if matches!(self.asm, Some(a) if a.version <= version) {
            self.asm = None;
        }
    }

    fn for_me(target: u16, me: u16) -> bool {
        target == ALL_ROBOTS || target == me
    }

    /// Handles an authenticated `PolicyHeader`.
    pub fn on_header(&mut self, h: &PolicyHeader, me: u16) -> PolicyEvent {
        if !Self::for_me(h.target, me) {
            return PolicyEvent::OtherTarget;
        }
        if self.has_active && h.version <= self.active_version {
            return PolicyEvent::Stale;
        }
        if let Some(a) = self.asm {
            if h.version == a.version {
                return PolicyEvent::Duplicate;
            }
            if h.version < a.version {
                return PolicyEvent::Stale;
            }
        }
        let n_layers = h.layers.len();
        let blob = h.blob_len as usize;
        if check_shapes(&h.layers).is_err()
            || blob_len(&h.layers) != blob
            || blob > B
            || h.chunk_count as usize != blob.div_ceil(CHUNK_BYTES)
            || h.chunk_count as usize > MAX_CHUNKS
        {
            return PolicyEvent::Malformed;
        }
        let mut shapes = [LayerShape {
            inputs: 0,
            outputs: 0,
        }; MAX_LAYERS];
        shapes[..n_layers].copy_from_slice(&h.layers);
        self.asm = Some(Assembly {
            version: h.version,
            blob_len: blob,
            chunk_count: h.chunk_count as usize,
            sha256: h.blob_sha256,
            input_shift: h.input_shift,
            shapes,
            n_layers,
        });
        self.have = [0; BITSET_WORDS];
        self.n_have = 0;
        PolicyEvent::Started
    }

    /// Handles an authenticated `PolicyChunk`.
    pub fn on_chunk(&mut self, c: &PolicyChunk, me: u16) -> PolicyEvent {
        if !Self::for_me(c.target, me) {
            return PolicyEvent::OtherTarget;
        }
        if self.has_active && c.version <= self.active_version {
            return PolicyEvent::Stale;
        }
        let a = match self.asm {
            Some(a) if a.version == c.version => a,
            Some(a) if c.version < a.version => return PolicyEvent::Stale,
            _ => return PolicyEvent::NoHeader,
        };
        let i = c.index as usize;
        if c.count as usize != a.chunk_count || i >= a.chunk_count {
            return PolicyEvent::Malformed;
        }
        let start = i * CHUNK_BYTES;
        let expect = (a.blob_len - start).min(CHUNK_BYTES);
        if c.bytes.len() != expect {
            return PolicyEvent::Malformed;
        }
        let (w, bit) = (i / 32, 1u32 << (i % 32));
        if self.have[w] & bit != 0 {
            return PolicyEvent::Duplicate;
        }
        let other = 1 - self.active;
        match self.bufs[other].get_mut(start..start + expect) {
            Some(dst) => dst.copy_from_slice(&c.bytes),
            None => return PolicyEvent::Malformed,
        }
        self.have[w] |= bit;
        self.n_have += 1;
        if self.n_have < a.chunk_count {
            return PolicyEvent::Stored;
        }
        // Complete: verify and swap, or drop.
        let blob = &self.bufs[other][..a.blob_len];
        let hash: [u8; 32] = Sha256::digest(blob).into();
        let ok = hash == a.sha256
            && match BlobView::parse(blob) {
                Ok(v) => v.input_shift() == a.input_shift && v.shapes() == &a.shapes[..a.n_layers],
                Err(_) => false,
            };
        if ok {
            self.swap_in(other, a.blob_len, a.version);
            PolicyEvent::Swapped(a.version)
        } else {
            self.asm = None;
            PolicyEvent::BadBlob
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::quant::{quantize_into, FloatLayer};
    use shared::{N_ACTIONS, OBS_DIM};

    const SMALL: usize = POLICY_BLOB_SMALL;

    /// A 29-48-5 blob (about 2.9 KB: three chunks) whose weights depend on `seed`.
    fn blob(seed: u32, out: &mut [u8; SMALL]) -> usize {
        let w0: [f32; OBS_DIM * 48] =
            core::array::from_fn(|i| (((i as u32 * 31 + seed * 17) % 61) as f32 - 30.0) / 100.0);
        let w1: [f32; 48 * N_ACTIONS] =
            core::array::from_fn(|i| (((i as u32 * 7 + seed) % 41) as f32 - 20.0) / 50.0);
        let layers = [
            FloatLayer {
                inputs: OBS_DIM,
                outputs: 48,
                weights: &w0,
                bias: &[0.0; 48],
            },
            FloatLayer {
                inputs: 48,
                outputs: N_ACTIONS,
                weights: &w1,
                bias: &[0.0; N_ACTIONS],
            },
        ];
        quantize_into(&layers, &[], out).unwrap().blob_len
    }

    fn header(b: &[u8], version: u32, target: u16) -> PolicyHeader {
        let view = BlobView::parse(b).unwrap();
        PolicyHeader {
            target,
            version,
            layers: heapless::Vec::from_slice(view.shapes()).unwrap(),
            input_shift: view.input_shift(),
            blob_len: b.len() as u32,
            chunk_count: b.len().div_ceil(CHUNK_BYTES) as u16,
            blob_sha256: Sha256::digest(b).into(),
        }
    }

    fn chunk(b: &[u8], version: u32, index: usize, target: u16) -> PolicyChunk {
        let count = b.len().div_ceil(CHUNK_BYTES);
        let s = index * CHUNK_BYTES;
        PolicyChunk {
            target,
            version,
            index: index as u16,
            count: count as u16,
            bytes: heapless::Vec::from_slice(&b[s..(s + CHUNK_BYTES).min(b.len())]).unwrap(),
        }
    }

    fn send_all(st: &mut PolicyStorage<SMALL>, b: &[u8], version: u32) -> PolicyEvent {
        st.on_header(&header(b, version, ALL_ROBOTS), 0);
        let mut last = PolicyEvent::NoHeader;
        for i in 0..b.len().div_ceil(CHUNK_BYTES) {
            last = st.on_chunk(&chunk(b, version, i, ALL_ROBOTS), 0);
        }
        last
    }

    fn running(st: &PolicyStorage<SMALL>) -> ([u8; SMALL], usize) {
        let mut copy = [0u8; SMALL];
        let len = st.active_len;
        copy[..len].copy_from_slice(&st.bufs[st.active][..len]);
        (copy, len)
    }

    #[test]
    fn complete_policy_swaps_in_any_chunk_order() {
        let mut st = PolicyStorage::<SMALL>::new();
        let mut b = [0u8; SMALL];
        let n = blob(1, &mut b);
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
        assert_eq!(running(&st).1, n);
        assert_eq!(&running(&st).0[..n], &b[..n]);
    }

    #[test]
    fn partial_policy_leaves_running_one() {
        let mut st = PolicyStorage::<SMALL>::new();
        let (mut b1, mut b2) = ([0u8; SMALL], [0u8; SMALL]);
        let n1 = blob(1, &mut b1);
        let n2 = blob(2, &mut b2);
        assert_eq!(send_all(&mut st, &b1[..n1], 1), PolicyEvent::Swapped(1));
        st.on_header(&header(&b2[..n2], 2, ALL_ROBOTS), 0);
        st.on_chunk(&chunk(&b2[..n2], 2, 0, ALL_ROBOTS), 0);
        st.on_chunk(&chunk(&b2[..n2], 2, 1, ALL_ROBOTS), 0);
        assert_eq!(st.version(), 1);
        assert_eq!(&running(&st).0[..n1], &b1[..n1]);
        assert_eq!(st.in_progress(), Some((2, 1)));
    }

    #[test]
    fn bad_hash_leaves_running_one() {
        let mut st = PolicyStorage::<SMALL>::new();
        let (mut b1, mut b2) = ([0u8; SMALL], [0u8; SMALL]);
        let n1 = blob(1, &mut b1);
        let n2 = blob(2, &mut b2);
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
        assert_eq!(&running(&st).0[..n1], &b1[..n1]);
    }

    #[test]
    fn corrupted_chunk_bytes_fail_the_hash() {
        let mut st = PolicyStorage::<SMALL>::new();
        let mut b = [0u8; SMALL];
        let n = blob(3, &mut b);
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
        let (mut b1, mut b2) = ([0u8; SMALL], [0u8; SMALL]);
        let n1 = blob(1, &mut b1);
        let n2 = blob(2, &mut b2);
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
        assert_eq!(&running(&st).0[..n2], &b2[..n2]);
    }

    #[test]
    fn other_target_ignored_own_target_accepted() {
        let mut st = PolicyStorage::<SMALL>::new();
        let mut b = [0u8; SMALL];
        let n = blob(4, &mut b);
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
        let mut b = [0u8; SMALL];
        let n = blob(5, &mut b);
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
        let mut b = [0u8; SMALL];
        let n = blob(6, &mut b);
        assert_eq!(
            st.on_header(&header(&b[..n], 1, ALL_ROBOTS), 0),
            PolicyEvent::Malformed
        );
        assert_eq!(st.install(&b[..n], 1), Err(PolicyEvent::BadBlob));
    }
}
