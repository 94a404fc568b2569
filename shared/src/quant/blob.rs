//! The policy blob: its layout (module doc of `quant`), the shape checks and the validated views
//! the integer kernels read.

use super::*;

/// Bytes of the blob for `shapes` (0 if the shapes are invalid).
pub const fn blob_len(shapes: &[LayerShape]) -> usize {
    let mut n = HEADER_BYTES + 4 * shapes.len();
    let mut i = 0;
    while i < shapes.len() {
        let s = shapes[i];
        n += s.inputs as usize * s.outputs as usize + ROW_BYTES * s.outputs as usize;
        i += 1;
    }
    n
}

/// Checks the shape chain: 1..=MAX_LAYERS layers, first inputs in MIN_INPUTS..=MAX_INPUTS,
/// hidden widths 1..=MAX_WIDTH, consecutive layers chain, last has N_ACTIONS outputs.
pub fn check_shapes(shapes: &[LayerShape]) -> Result<(), QuantError> {
    if shapes.is_empty() || shapes.len() > MAX_LAYERS {
        return Err(QuantError::BadLayerCount(shapes.len()));
    }
    for (l, s) in shapes.iter().enumerate() {
        let (i, o) = (s.inputs as usize, s.outputs as usize);
        let in_ok = if l == 0 {
            (MIN_INPUTS..=MAX_INPUTS).contains(&i)
        } else {
            i == shapes[l - 1].outputs as usize
        };
        let out_ok = if l + 1 == shapes.len() {
            o == N_ACTIONS
        } else {
            (1..=MAX_WIDTH).contains(&o)
        };
        if !in_ok || !out_ok {
            return Err(QuantError::BadShape { layer: l });
        }
    }
    Ok(())
}

pub(super) fn rd_u16(b: &[u8], at: usize) -> u16 {
    match b.get(at..at + 2) {
        Some(s) => u16::from_le_bytes([s[0], s[1]]),
        None => 0,
    }
}

pub(super) fn rd_i32(b: &[u8], at: usize) -> i32 {
    match b.get(at..at + 4) {
        Some(s) => i32::from_le_bytes([s[0], s[1], s[2], s[3]]),
        None => 0,
    }
}

/// A validated view over a policy blob. Construction checks every record, so
/// running it cannot fail or overflow.
#[derive(Debug, Clone, Copy)]
pub struct BlobView<'b> {
    pub(super) blob: &'b [u8],
    pub(super) n_layers: usize,
    pub(super) input_shift: u8,
    pub(super) shapes: [LayerShape; MAX_LAYERS],
    pub(super) offsets: [usize; MAX_LAYERS],
}

/// One layer of a validated blob.
#[derive(Debug, Clone, Copy)]
pub struct LayerView<'b> {
    pub inputs: usize,
    pub outputs: usize,
    /// int8 weights `[out][in]`, as bytes.
    pub weights: &'b [u8],
    /// `outputs` records of [`ROW_BYTES`].
    pub rows: &'b [u8],
    /// ReLU + saturation (hidden) or int32 logits (last).
    pub last: bool,
}

impl<'b> BlobView<'b> {
    /// Validates `blob` (magic, shapes, exact length, every row record).
    pub fn parse(blob: &'b [u8]) -> Result<Self, QuantError> {
        if blob.len() < HEADER_BYTES || blob[0..4] != MAGIC || blob[6] != 0 || blob[7] != 0 {
            return Err(QuantError::BadMagic);
        }
        let n_layers = blob[4] as usize;
        if n_layers == 0 || n_layers > MAX_LAYERS {
            return Err(QuantError::BadLayerCount(n_layers));
        }
        let input_shift = blob[5];
        if input_shift > 15 {
            return Err(QuantError::BadMagic);
        }
        let mut shapes = [LayerShape {
            inputs: 0,
            outputs: 0,
        }; MAX_LAYERS];
        for (l, s) in shapes.iter_mut().enumerate().take(n_layers) {
            let at = HEADER_BYTES + 4 * l;
            *s = LayerShape {
                inputs: rd_u16(blob, at),
                outputs: rd_u16(blob, at + 2),
            };
        }
        check_shapes(&shapes[..n_layers])?;
        let need = blob_len(&shapes[..n_layers]);
        if need != blob.len() {
            return Err(QuantError::BadBlobLength {
                need,
                have: blob.len(),
            });
        }
        let mut offsets = [0usize; MAX_LAYERS];
        let mut at = HEADER_BYTES + 4 * n_layers;
        for l in 0..n_layers {
            offsets[l] = at;
            let (i, o) = (shapes[l].inputs as usize, shapes[l].outputs as usize);
            let rows = at + i * o;
            for r in 0..o {
                let rec = rows + r * ROW_BYTES;
                let bias = rd_i32(blob, rec);
                let mult = rd_i32(blob, rec + 4);
                let shift = rd_i32(blob, rec + 8);
                if !(-BIAS_MAX..=BIAS_MAX).contains(&bias)
                    || mult < 0
                    || !(0..=MAX_SHIFT as i32).contains(&shift)
                {
                    return Err(QuantError::BadRow { layer: l, row: r });
                }
            }
            at = rows + o * ROW_BYTES;
        }
        Ok(BlobView {
            blob,
            n_layers,
            input_shift,
            shapes,
            offsets,
        })
    }

    pub fn input_shift(&self) -> u8 {
        self.input_shift
    }
    pub fn inputs(&self) -> usize {
        self.shapes[0].inputs as usize
    }
    pub fn shapes(&self) -> &[LayerShape] {
        &self.shapes[..self.n_layers]
    }
    /// Widest layer output (scratch needed per activation buffer).
    pub fn max_width(&self) -> usize {
        self.shapes()
            .iter()
            .map(|s| s.outputs as usize)
            .max()
            .unwrap_or(0)
    }
    /// Multiply-accumulates of one forward pass.
    pub fn macs(&self) -> usize {
        self.shapes()
            .iter()
            .map(|s| s.inputs as usize * s.outputs as usize)
            .sum()
    }
    pub fn layer(&self, l: usize) -> Option<LayerView<'b>> {
        if l >= self.n_layers {
            return None;
        }
        let (i, o) = (
            self.shapes[l].inputs as usize,
            self.shapes[l].outputs as usize,
        );
        let at = self.offsets[l];
        Some(LayerView {
            inputs: i,
            outputs: o,
            weights: self.blob.get(at..at + i * o)?,
            rows: self.blob.get(at + i * o..at + i * o + o * ROW_BYTES)?,
            last: l + 1 == self.n_layers,
        })
    }

    /// What [`BlobView::parse`] found, without the borrow, to rebuild the view later by
    /// [`BlobLayout::view`] without re-checking every row record.
    pub fn layout(&self) -> BlobLayout {
        BlobLayout {
            len: self.blob.len(),
            n_layers: self.n_layers,
            input_shift: self.input_shift,
            shapes: self.shapes,
            offsets: self.offsets,
        }
    }
}

/// A parsed blob's layout (shapes, offsets) without the borrow. Why: agent-core's policy storage
/// parses a policy once, when it swaps in, and needs the view every control step; re-parsing
/// checks every row record again (6.5k instructions per step on the Cortex-M4, small profile).
#[derive(Debug, Clone, Copy)]
pub struct BlobLayout {
    len: usize,
    n_layers: usize,
    input_shift: u8,
    shapes: [LayerShape; MAX_LAYERS],
    offsets: [usize; MAX_LAYERS],
}

impl BlobLayout {
    /// The view over `blob`, which must hold the very bytes this layout was parsed from (the
    /// caller keeps them unchanged: their row records are not checked again). Checks the length,
    /// the magic and the header's shapes; `None` if they differ.
    pub fn view<'b>(&self, blob: &'b [u8]) -> Option<BlobView<'b>> {
        let header = blob.get(..HEADER_BYTES + 4 * self.n_layers)?;
        let same = blob.len() == self.len
            && header[0..4] == MAGIC
            && header[4] as usize == self.n_layers
            && header[5] == self.input_shift
            && self.shapes[..self.n_layers]
                .iter()
                .enumerate()
                .all(|(l, s)| {
                    let at = HEADER_BYTES + 4 * l;
                    rd_u16(blob, at) == s.inputs && rd_u16(blob, at + 2) == s.outputs
                });
        same.then_some(BlobView {
            blob,
            n_layers: self.n_layers,
            input_shift: self.input_shift,
            shapes: self.shapes,
            offsets: self.offsets,
        })
    }
}
