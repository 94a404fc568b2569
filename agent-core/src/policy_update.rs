//! Policy update (Algorithm 1, lines 15-22): a `PolicyHeader` followed by its `PolicyChunk`s is
//! assembled into the inactive buffer; the buffers swap only when every chunk has arrived, the
//! version is newer than the running one, the blob's SHA-256 matches the header, and the blob
//! parses. The envelope's HMAC has already been checked by `shared::decode` before a message gets
//! here. A bad, partial, replayed or older policy leaves the running one untouched; a policy for
//! another robot's `target` is ignored.

use sha2::{Digest, Sha256};
use shared::messages::{LayerShape, PolicyChunk, PolicyHeader};
use shared::quant::{blob_len, check_shapes, BlobLayout, BlobView};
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
    /// The running blob's layout, parsed once when it swapped in (its buffer is never written
    /// while it runs), so that [`PolicyStorage::active`] does not re-check every row per step.
    active_layout: Option<BlobLayout>,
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
            active_layout: None,
            asm: None,
            have: [0; BITSET_WORDS],
            n_have: 0,
        }
    }

    /// The running policy's version (0 = none yet).
    pub fn version(&self) -> u32 {
        if self.active_layout.is_some() {
            self.active_version
        } else {
            0
        }
    }

    /// The running policy, validated (when it swapped in).
    pub fn active(&self) -> Option<BlobView<'_>> {
        self.active_layout?
            .view(self.bufs[self.active].get(..self.active_len)?)
    }

    /// Version being assembled and how many of its chunks are still missing.
    pub fn in_progress(&self) -> Option<(u32, usize)> {
        self.asm
            .map(|a| (a.version, a.chunk_count.saturating_sub(self.n_have)))
    }

    /// Installs a blob directly (tests, local evaluation): same checks as a wire update except the
    /// hash. Fails (and keeps the running policy) if the blob is invalid, too big, or not newer.
    pub fn install(&mut self, blob: &[u8], version: u32) -> Result<(), PolicyEvent> {
        if self.active_layout.is_some() && version <= self.active_version {
            return Err(PolicyEvent::Stale);
        }
        let layout = match BlobView::parse(blob) {
            Ok(v) if blob.len() <= B => v.layout(),
            _ => return Err(PolicyEvent::BadBlob),
        };
        let other = 1 - self.active;
        self.bufs[other][..blob.len()].copy_from_slice(blob);
        self.swap_in(other, blob.len(), version, layout);
        Ok(())
    }

    fn swap_in(&mut self, buf: usize, len: usize, version: u32, layout: BlobLayout) {
        self.active = buf;
        self.active_len = len;
        self.active_version = version;
        self.active_layout = Some(layout);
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
        if self.active_layout.is_some() && h.version <= self.active_version {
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
        if self.active_layout.is_some() && c.version <= self.active_version {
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
        let layout = match BlobView::parse(blob) {
            Ok(v)
                if hash == a.sha256
                    && v.input_shift() == a.input_shift
                    && v.shapes() == &a.shapes[..a.n_layers] =>
            {
                Some(v.layout())
            }
            _ => None,
        };
        match layout {
            Some(layout) => {
                self.swap_in(other, a.blob_len, a.version, layout);
                PolicyEvent::Swapped(a.version)
            }
            None => {
                self.asm = None;
                PolicyEvent::BadBlob
            }
        }
    }
}
