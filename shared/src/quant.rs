//! The policy quantiser (float -> fixed point) and the policy blob layout.
//! Used by the trainer (to build a blob) and agent-core (to run it); see `docs/quantisation.md`.
//!
//! Both the trainer (which builds a blob) and the robot (which runs it) use this
//! module, so they agree bit for bit: [`forward_fixed`] is the reference and the
//! robot's `agent_core::mlp` calls the same integer kernel ([`layer_forward`]).
//!
//! # Number format
//! - weights: int8 per output row, `w_q ~ w / s_w[row]`, `s_w[row]` chosen by calibration-weighted
//!   MSE in [0.7, 1] x max|w_row| / 127; rounding to nearest, or error-compensating with
//!   [`quantize_with_scratch`] (module `rounding`, docs/quantisation.md);
//! - activations: signed 16-bit, at most [`ACT_MAX`] in magnitude; the input is
//!   `x_q = round(x * 2^input_shift)`, a hidden layer's output has scale `s_l` chosen from calibration;
//! - accumulation: int32 (`bias_q + sum w_q * x_q`), bias in the accumulator's scale, |bias_q| <= 2^30,
//!   so with at most [`MAX_WIDTH`] inputs the sum cannot overflow;
//! - requantisation per output row: `y = (acc * M + 2^(k-1)) >> k` in 64 bit, `M / 2^k ~ s_w s_in / s_out`,
//!   then ReLU and saturation to [0, ACT_MAX] for hidden layers; the last layer keeps int32 logits.
//!
//! # Blob layout (little endian)
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 4 | magic `CMQ1` |
//! | 4 | 1 | number of layers L (1..=[`MAX_LAYERS`]) |
//! | 5 | 1 | input_shift |
//! | 6 | 2 | zero |
//! | 8 | 4 | output scale (f32 bits; informational: logit ~ out_q * scale) |
//! | 12 | 4 L | shapes: inputs u16, outputs u16 |
//! | .. | per layer | int8 weights `[out][in]`, then per row bias i32, multiplier i32, shift u32 |
use crate::consts::{MAX_LAYERS, N_ACTIONS, OBS_DIM};
use crate::messages::LayerShape;

mod rounding;

/// Blob magic (`CMQ1`).
pub const MAGIC: [u8; 4] = *b"CMQ1";
/// Fixed part of the blob header before the shape table.
pub const HEADER_BYTES: usize = 12;
/// Per-row requantisation record: bias i32, multiplier i32, shift u32.
pub const ROW_BYTES: usize = 12;
/// Largest activation magnitude (15 bit) so that 512 x 128 x ACT_MAX + 2^30 < 2^31.
pub const ACT_MAX: i32 = 16383;
/// Largest bias magnitude in the accumulator's scale.
pub const BIAS_MAX: i32 = 1 << 30;
/// Widest layer (the paper's hidden layers of 512, Sec. IV).
pub const MAX_WIDTH: usize = 512;
/// Input width accepted for the first layer (the observation is 29; 20..=64 allowed).
pub const MIN_INPUTS: usize = 20;
pub const MAX_INPUTS: usize = 64;
/// Largest requantisation shift.
pub const MAX_SHIFT: u32 = 62;
/// Hidden activations: the largest calibrated value maps to `ACT_MAX / ACT_HEADROOM`, so inputs
/// beyond the calibration set (a few % larger activations are common) are not clipped. Costs 0.6 bit
/// of the 15-bit range, whose rounding is far below the weights' (docs/quantisation.md: the largest
/// logit error on 10,000 sim observations drops about 3x, the mean stays).
const ACT_HEADROOM: f64 = 1.5;
/// Target magnitude of the largest calibrated logit in the output's fixed-point scale.
const LOGIT_TARGET: f64 = (1u32 << 24) as f64;

/// One float layer of the actor.
#[derive(Debug, Clone, Copy)]
pub struct FloatLayer<'a> {
    pub inputs: usize,
    pub outputs: usize,
    /// Row-major `[out][in]`.
    pub weights: &'a [f32],
    pub bias: &'a [f32],
}

/// What [`quantize_into`] chose.
#[derive(Debug, Clone, PartialEq)]
pub struct QuantInfo {
    pub input_shift: u8,
    pub shapes: heapless::Vec<LayerShape, MAX_LAYERS>,
    /// Float value of one LSB of each layer's output (hidden: activation scale; last: logit scale).
    pub out_scales: heapless::Vec<f32, MAX_LAYERS>,
    /// Bytes of the blob written.
    pub blob_len: usize,
}

impl QuantInfo {
    /// Float value of one LSB of the logits returned by [`forward_fixed`].
    pub fn logit_scale(&self) -> f32 {
        self.out_scales.last().copied().unwrap_or(0.0)
    }
}

/// Why a network could not be quantised or a blob could not be run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QuantError {
    /// No layers, more than [`MAX_LAYERS`], or shapes that do not chain.
    BadLayerCount(usize),
    /// Layer `layer` has a width outside the accepted range or a last layer not of N_ACTIONS outputs.
    BadShape { layer: usize },
    /// `weights.len() != inputs * outputs` or `bias.len() != outputs`.
    BadLength { layer: usize },
    /// A weight or bias is NaN or infinite.
    NonFinite { layer: usize },
    /// The output buffer holds `have` bytes, the blob needs `need`.
    BufferTooSmall { need: usize, have: usize },
    /// Blob magic or reserved bytes wrong.
    BadMagic,
    /// The blob's length disagrees with its shape table.
    BadBlobLength { need: usize, have: usize },
    /// A requantisation record is out of range (bias, negative multiplier, shift).
    BadRow { layer: usize, row: usize },
    /// Scratch space too small: `need` values.
    Scratch { need: usize },
}

impl core::fmt::Display for QuantError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            QuantError::BadLayerCount(n) => write!(f, "{n} layers (accepted 1..={MAX_LAYERS}, chained)"),
            QuantError::BadShape { layer } => write!(
                f,
                "layer {layer}: width out of range (inputs {MIN_INPUTS}..={MAX_INPUTS}, hidden <= {MAX_WIDTH}, last = {N_ACTIONS})"
            ),
            QuantError::BadLength { layer } => write!(f, "layer {layer}: weights/bias length does not match shape"),
            QuantError::NonFinite { layer } => write!(f, "layer {layer}: non-finite weight or bias"),
            QuantError::BufferTooSmall { need, have } => write!(f, "blob needs {need} bytes, buffer has {have}"),
            QuantError::BadMagic => write!(f, "blob magic is not CMQ1"),
            QuantError::BadBlobLength { need, have } => write!(f, "blob is {have} bytes, its shapes need {need}"),
            QuantError::BadRow { layer, row } => write!(f, "layer {layer} row {row}: requantisation record out of range"),
            QuantError::Scratch { need } => write!(f, "scratch needs {need} values"),
        }
    }
}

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

fn rd_u16(b: &[u8], at: usize) -> u16 {
    match b.get(at..at + 2) {
        Some(s) => u16::from_le_bytes([s[0], s[1]]),
        None => 0,
    }
}

fn rd_i32(b: &[u8], at: usize) -> i32 {
    match b.get(at..at + 4) {
        Some(s) => i32::from_le_bytes([s[0], s[1], s[2], s[3]]),
        None => 0,
    }
}

/// A validated view over a policy blob. Construction checks every record, so
/// running it cannot fail or overflow.
#[derive(Debug, Clone, Copy)]
pub struct BlobView<'b> {
    blob: &'b [u8],
    n_layers: usize,
    input_shift: u8,
    shapes: [LayerShape; MAX_LAYERS],
    offsets: [usize; MAX_LAYERS],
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

/// An activation type the integer kernel can read and write (i16 on the robot, i32 in the reference).
pub trait Act: Copy + Default {
    fn get(self) -> i32;
    fn put(v: i32) -> Self;
}
impl Act for i16 {
    #[inline(always)]
    fn get(self) -> i32 {
        self as i32
    }
    #[inline(always)]
    fn put(v: i32) -> Self {
        v.clamp(i16::MIN as i32, i16::MAX as i32) as i16
    }
}
impl Act for i32 {
    #[inline(always)]
    fn get(self) -> i32 {
        self
    }
    #[inline(always)]
    fn put(v: i32) -> Self {
        v
    }
}

/// Lanes of one block of the dot product: 16 int8 weights widened to i16 against 16 activations.
const BLOCK: usize = 16;

/// `sum_c w[c] x[c]` over `min(w.len(), x.len())` values, in wrapping int32.
///
/// The loop is shaped so that LLVM vectorises it with baseline SSE2 (no `target-cpu`): per block of
/// 16 the int8 weights are widened to i16 (`punpcklbw`/`punpckhbw` + `psraw`), multiplied with the
/// i16 activations and summed in pairs into 16 int32 lanes (`pmaddwd` + `paddd`); `chunks_exact` and
/// fixed-size arrays leave no bounds check or early exit inside the loop. Integer addition is
/// associative (also when it wraps), so the lane order gives the same bits as a plain sequential
/// sum: the robot, the trainer's reference and the firmware's SMLAD path agree exactly.
/// |w| <= 128 and |x| <= 2^15, so no product overflows; for validated blobs the sum cannot overflow.
#[inline(always)]
fn dot<A: Act>(w: &[u8], x: &[A]) -> i32 {
    let n = w.len().min(x.len());
    let (w, x) = (&w[..n], &x[..n]);
    let wc = w.chunks_exact(BLOCK);
    let xc = x.chunks_exact(BLOCK);
    let (w_tail, x_tail) = (wc.remainder(), xc.remainder());
    let mut lanes = [0i32; BLOCK];
    for (wb, xb) in wc.zip(xc) {
        let (Ok(wb), Ok(xb)) = (<&[u8; BLOCK]>::try_from(wb), <&[A; BLOCK]>::try_from(xb)) else {
            continue; // cannot happen: chunks_exact yields blocks of exactly BLOCK values
        };
        let mut wi = [0i16; BLOCK];
        for (d, s) in wi.iter_mut().zip(wb.iter()) {
            *d = *s as i8 as i16;
        }
        for ((l, a), b) in lanes.iter_mut().zip(wi.iter()).zip(xb.iter()) {
            *l = l.wrapping_add((*a as i32).wrapping_mul(b.get()));
        }
    }
    let mut s = 0i32;
    for l in lanes {
        s = s.wrapping_add(l);
    }
    for (a, b) in w_tail.iter().zip(x_tail.iter()) {
        s = s.wrapping_add((*a as i8 as i32).wrapping_mul(b.get()));
    }
    s
}

/// Requantises one accumulator: `(acc * mult + 2^(shift-1)) >> shift` in 64 bit.
#[inline(always)]
pub fn requantize(acc: i32, mult: i32, shift: u32) -> i64 {
    let p = (acc as i64).wrapping_mul(mult as i64);
    let s = shift.min(MAX_SHIFT);
    if s == 0 {
        p
    } else {
        p.wrapping_add(1i64 << (s - 1)) >> s
    }
}

/// The integer kernel of one layer: `out[r] = requant(bias_r + sum_c w[r][c] x[c])`, then ReLU and
/// saturation to [0, ACT_MAX] (hidden) or saturation to i32 (last). Uses only integer arithmetic.
/// `x` must hold `layer.inputs` values and `out` `layer.outputs`; shorter slices are zero-extended / cut.
pub fn layer_forward<A: Act, B: Act>(layer: &LayerView<'_>, x: &[A], out: &mut [B]) {
    let n_in = layer.inputs.min(x.len());
    let x = &x[..n_in];
    for (r, (o, rec)) in out
        .iter_mut()
        .zip(layer.rows.chunks_exact(ROW_BYTES))
        .enumerate()
    {
        let w = match layer.weights.get(r * layer.inputs..r * layer.inputs + n_in) {
            Some(w) => w,
            None => break,
        };
        *o = row_output(rec, dot(w, x), layer.last);
    }
}

/// The output of one row from its dot product `sum_c w[r][c] x[c]` (wrapping int32) and its
/// [`ROW_BYTES`] record: `requant(bias + dot)`, then ReLU and saturation to [0, ACT_MAX] (hidden) or
/// saturation to i32 (`last`). Shared by [`layer_forward`] and the robot's SIMD kernels so that
/// they agree bit for bit.
#[inline(always)]
pub fn row_output<B: Act>(rec: &[u8], dot: i32, last: bool) -> B {
    let bias = rd_i32(rec, 0);
    let mult = rd_i32(rec, 4);
    let shift = rd_i32(rec, 8).clamp(0, MAX_SHIFT as i32) as u32;
    let y = requantize(bias.wrapping_add(dot), mult, shift);
    if last {
        B::put(y.clamp(i32::MIN as i64, i32::MAX as i64) as i32)
    } else {
        B::put(y.clamp(0, ACT_MAX as i64) as i32)
    }
}

/// Converts one observation value to the input's fixed point: `round(x * 2^shift)` saturated to
/// +-ACT_MAX; NaN maps to 0. This is the only float operation before the integer network.
pub fn quantize_input(x: f32, shift: u8) -> i16 {
    if x.is_nan() {
        return 0;
    }
    let v = libm::roundf(x * (1u32 << shift.min(15)) as f32);
    v.clamp(-(ACT_MAX as f32), ACT_MAX as f32) as i16
}

/// One layer of the integer network, as a kernel computes it: hidden layers write activations,
/// the last writes the int32 logits. [`forward_with`] chains the layers for any kernel, so a faster
/// kernel (agent-core's AVX2 one) replaces only the layer, not the layer loop.
pub trait LayerKernel<A: Act> {
    fn hidden(&mut self, layer: &LayerView<'_>, x: &[A], out: &mut [A]);
    fn last(&mut self, layer: &LayerView<'_>, x: &[A], logits: &mut [i32]);
}

/// The portable kernel: [`layer_forward`].
pub struct Portable;

impl<A: Act> LayerKernel<A> for Portable {
    fn hidden(&mut self, layer: &LayerView<'_>, x: &[A], out: &mut [A]) {
        layer_forward(layer, x, out);
    }
    fn last(&mut self, layer: &LayerView<'_>, x: &[A], logits: &mut [i32]) {
        layer_forward(layer, x, logits);
    }
}

/// Runs the integer network on `x_q` (already in the input fixed point) with the portable kernel,
/// using two activation buffers of at least `view.max_width()` values each; returns the int32
/// logits.
pub fn forward_q<A: Act>(
    view: &BlobView<'_>,
    x_q: &[A],
    buf_a: &mut [A],
    buf_b: &mut [A],
) -> Result<[i32; N_ACTIONS], QuantError> {
    forward_with(view, x_q, buf_a, buf_b, &mut Portable)
}

/// [`forward_q`] with any layer kernel: layer 0 reads `x_q`, hidden layers alternate between the
/// two buffers, the last writes the logits.
pub fn forward_with<A: Act, K: LayerKernel<A>>(
    view: &BlobView<'_>,
    x_q: &[A],
    buf_a: &mut [A],
    buf_b: &mut [A],
    kernel: &mut K,
) -> Result<[i32; N_ACTIONS], QuantError> {
    let need = view.max_width();
    if buf_a.len() < need || buf_b.len() < need {
        return Err(QuantError::Scratch { need: 2 * need });
    }
    let mut logits = [0i32; N_ACTIONS];
    let n = view.n_layers;
    let mut src_is_a = false; // layer 0 reads x_q
    for l in 0..n {
        let layer = match view.layer(l) {
            Some(v) => v,
            None => return Err(QuantError::BadMagic),
        };
        if layer.last {
            let input: &[A] = if l == 0 {
                x_q
            } else if src_is_a {
                &buf_a[..layer.inputs]
            } else {
                &buf_b[..layer.inputs]
            };
            kernel.last(&layer, input, &mut logits);
        } else if l == 0 {
            kernel.hidden(&layer, x_q, &mut buf_a[..layer.outputs]);
            src_is_a = true;
        } else if src_is_a {
            kernel.hidden(&layer, &buf_a[..layer.inputs], &mut buf_b[..layer.outputs]);
            src_is_a = false;
        } else {
            kernel.hidden(&layer, &buf_b[..layer.inputs], &mut buf_a[..layer.outputs]);
            src_is_a = true;
        }
    }
    Ok(logits)
}

/// Bit-exact reference of the robot's integer forward pass. `scratch` needs `2 * max_width` values.
/// Observations beyond the first layer's inputs are ignored; missing inputs read as 0.
pub fn forward_fixed(
    blob: &[u8],
    obs: &[f32; OBS_DIM],
    scratch: &mut [i32],
) -> Result<[i32; N_ACTIONS], QuantError> {
    let view = BlobView::parse(blob)?;
    let w = view.max_width();
    if scratch.len() < 2 * w + MAX_INPUTS {
        return Err(QuantError::Scratch {
            need: 2 * w + MAX_INPUTS,
        });
    }
    let (x, rest) = scratch.split_at_mut(MAX_INPUTS);
    let (a, b) = rest.split_at_mut(w);
    for (i, xi) in x.iter_mut().enumerate().take(view.inputs()) {
        *xi = obs
            .get(i)
            .map(|v| quantize_input(*v, view.input_shift()) as i32)
            .unwrap_or(0);
    }
    forward_q(&view, &x[..view.inputs()], a, &mut b[..w])
}

/// Index of the largest logit (the first one on ties).
pub fn argmax(logits: &[i32; N_ACTIONS]) -> u8 {
    let mut best = 0usize;
    for (i, v) in logits.iter().enumerate() {
        if *v > logits[best] {
            best = i;
        }
    }
    best as u8
}

fn wr(out: &mut [u8], at: usize, bytes: &[u8]) {
    if let Some(d) = out.get_mut(at..at + bytes.len()) {
        d.copy_from_slice(bytes);
    }
}

/// `M, k` with `M / 2^k ~ m`, M in [2^30, 2^31) where possible, 0 <= k <= MAX_SHIFT.
fn multiplier(m: f64) -> (i32, u32) {
    if m.is_nan() || m <= 0.0 || !m.is_finite() {
        return (0, 0);
    }
    let mut k = 0u32;
    let mut v = m;
    while v < (1u64 << 30) as f64 && k < MAX_SHIFT {
        v *= 2.0;
        k += 1;
    }
    let mq = libm::round(v);
    if mq >= i32::MAX as f64 {
        (i32::MAX, k)
    } else {
        (mq as i32, k)
    }
}

/// Float forward of one layer (calibration), `relu` on hidden layers.
fn float_layer(layer: &FloatLayer<'_>, x: &[f32], out: &mut [f32], relu: bool) {
    for (r, o) in out.iter_mut().enumerate().take(layer.outputs) {
        let row = &layer.weights[r * layer.inputs..(r + 1) * layer.inputs];
        let mut s = layer.bias[r] as f64;
        for (w, xv) in row.iter().zip(x.iter()) {
            s += *w as f64 * *xv as f64;
        }
        let s = s as f32;
        *o = if relu { s.max(0.0) } else { s };
    }
}

/// Calibration moments of one layer's input (sums; multiply by `scale` for the mean).
struct InputStats<'a> {
    mean: &'a [f64],
    mean_sq: &'a [f64],
    scale: f64,
    calibrated: bool,
}

/// Scratch values for the full error-compensating rounding of a network whose widest layer input
/// is `max_inputs` (see [`quantize_with_scratch`]).
pub const fn scratch_len(max_inputs: usize) -> usize {
    3 * max_inputs * max_inputs
}

/// Damping of the input second-moment matrix for error-compensating rounding, relative to its mean
/// diagonal (keeps the factorisation well conditioned when inputs are dead or collinear).
const GPTQ_DAMP: f64 = 0.001;

/// Candidate weight scales, as fractions of `max|w_row| / 127` (1.0 = no clipping).
const SCALE_STEPS: usize = 32;
const SCALE_MIN: f64 = 0.70;

/// Quantises one weight row into `q` (int8 as bytes) and returns its scale `s_w` and the float
/// offset to take from the bias.
///
/// The scale is the one among [`SCALE_STEPS`] candidates in `[SCALE_MIN, 1] * max|w| / 127` that
/// minimises the expected squared output error of the row, `sum_c (w_q[c] s_w - w[c])^2 E[x_c^2]`
/// over the calibration inputs (plain weight MSE without calibration): clipping the few largest
/// weights can buy a finer step for all others. The bias offset is `sum_c (w_q[c] s_w - w[c]) E[x_c]`,
/// the mean error the rounding adds to this output ("bias correction"), 0 without calibration.
fn quantize_row(row: &[f32], st: &InputStats<'_>, q: &mut [u8]) -> (f64, f64) {
    let wmax = row.iter().fold(0f32, |m, w| m.max(w.abs())) as f64;
    if wmax <= 0.0 {
        q.fill(0);
        return (1.0, 0.0);
    }
    let weight = |c: usize| -> f64 {
        if st.calibrated {
            st.mean_sq.get(c).copied().unwrap_or(0.0) * st.scale + 1e-12
        } else {
            1.0
        }
    };
    let mut best = (f64::INFINITY, wmax / 127.0);
    for k in 0..SCALE_STEPS {
        let f = 1.0 - (1.0 - SCALE_MIN) * k as f64 / (SCALE_STEPS - 1) as f64;
        let s_w = f * wmax / 127.0;
        let mut err = 0.0;
        for (c, w) in row.iter().enumerate() {
            let wq = libm::round(*w as f64 / s_w).clamp(-127.0, 127.0);
            let d = wq * s_w - *w as f64;
            err += d * d * weight(c);
        }
        if err < best.0 {
            best = (err, s_w);
        }
    }
    let s_w = best.1;
    let mut shift = 0.0;
    for (c, (w, o)) in row.iter().zip(q.iter_mut()).enumerate() {
        let wq = libm::round(*w as f64 / s_w).clamp(-127.0, 127.0);
        *o = wq as i8 as u8;
        if st.calibrated {
            shift += (wq * s_w - *w as f64) * st.mean.get(c).copied().unwrap_or(0.0) * st.scale;
        }
    }
    (s_w, shift)
}

/// Quantises the actor (ReLU between layers, none after the last) into a policy blob; the same blob
/// is what the robot runs. `calib` are example observations used to pick activation scales (an empty
/// set falls back to worst-case bounds, which costs resolution).
pub fn quantize_into(
    layers: &[FloatLayer<'_>],
    calib: &[[f32; OBS_DIM]],
    out: &mut [u8],
) -> Result<QuantInfo, QuantError> {
    quantize_with_scratch(layers, calib, out, &mut [])
}

/// [`quantize_into`] with `scratch` for error-compensating rounding (module `rounding`,
/// docs/quantisation.md), layer by layer, where `calib` is not empty and `scratch` holds, for a
/// layer of `n` inputs:
/// - at least `3 n^2` values ([`scratch_len`], 3 x 512^2 for the paper's net): the full method.
///   Each layer sees the inputs the robot's integer path produces through the layers already
///   quantised, and its row is first corrected (ridge least squares) so that it reproduces the float
///   layer's output from those inputs, compensating the error of the layers before; then the row is
///   rounded column by column (largest input energy first), each column's rounding error spread over
///   the later columns through the factor of the inverse input second-moment matrix (GPTQ, Frantar
///   et al. 2022);
/// - at least `2 n^2`: the same without the correction of the earlier layers' error;
/// - less: nearest rounding ([`quantize_into`]).
///
/// The blob format and the robot's arithmetic are unchanged.
pub fn quantize_with_scratch(
    layers: &[FloatLayer<'_>],
    calib: &[[f32; OBS_DIM]],
    out: &mut [u8],
    scratch: &mut [f64],
) -> Result<QuantInfo, QuantError> {
    let mut shapes: heapless::Vec<LayerShape, MAX_LAYERS> = heapless::Vec::new();
    for l in layers {
        let s = LayerShape {
            inputs: l.inputs.min(u16::MAX as usize) as u16,
            outputs: l.outputs.min(u16::MAX as usize) as u16,
        };
        shapes
            .push(s)
            .map_err(|_| QuantError::BadLayerCount(layers.len()))?;
    }
    check_shapes(&shapes)?;
    for (l, layer) in layers.iter().enumerate() {
        if layer.weights.len() != layer.inputs * layer.outputs || layer.bias.len() != layer.outputs
        {
            return Err(QuantError::BadLength { layer: l });
        }
        if !layer
            .weights
            .iter()
            .chain(layer.bias.iter())
            .all(|v| v.is_finite())
        {
            return Err(QuantError::NonFinite { layer: l });
        }
    }
    let need = blob_len(&shapes);
    if out.len() < need {
        return Err(QuantError::BufferTooSmall {
            need,
            have: out.len(),
        });
    }
    let n = layers.len();
    let n_in = layers[0].inputs;

    // Input scale: the largest power of two keeping every calibration value within ACT_MAX.
    let mut in_max = 0f32;
    for obs in calib {
        for v in obs.iter().take(n_in) {
            if v.is_finite() {
                in_max = in_max.max(v.abs());
            }
        }
    }
    if in_max == 0.0 {
        in_max = 2.0; // the observation's documented range is [-1, 2]
    }
    let mut input_shift = 0u8;
    while input_shift < 15 && in_max * (1u32 << (input_shift + 1)) as f32 <= ACT_MAX as f32 {
        input_shift += 1;
    }

    // Calibration: largest float output of each layer over `calib`.
    // Also the first and second moments of every layer's input (mean, mean square), used to pick
    // each row's weight scale and to correct its bias for the rounding error (see `quantize_row`).
    let mut act_max = [0f32; MAX_LAYERS];
    let mut in_mean = [[0f64; MAX_WIDTH]; MAX_LAYERS];
    let mut in_sq = [[0f64; MAX_WIDTH]; MAX_LAYERS];
    let mut a = [0f32; MAX_WIDTH];
    let mut b = [0f32; MAX_WIDTH];
    for obs in calib {
        let mut x = [0f32; MAX_INPUTS];
        for (i, xv) in x.iter_mut().enumerate().take(n_in) {
            let v = obs.get(i).copied().unwrap_or(0.0);
            *xv = if v.is_finite() { v } else { 0.0 };
        }
        for (l, layer) in layers.iter().enumerate() {
            let last = l + 1 == n;
            let input: &[f32] = if l == 0 {
                &x[..n_in]
            } else {
                &b[..layer.inputs]
            };
            for ((m, q), v) in in_mean[l].iter_mut().zip(in_sq[l].iter_mut()).zip(input) {
                *m += *v as f64;
                *q += *v as f64 * *v as f64;
            }
            if l == 0 {
                float_layer(layer, &x[..n_in], &mut a[..layer.outputs], !last);
            } else {
                float_layer(layer, &b[..layer.inputs], &mut a[..layer.outputs], !last);
            }
            for v in &a[..layer.outputs] {
                act_max[l] = act_max[l].max(v.abs());
            }
            b[..layer.outputs].copy_from_slice(&a[..layer.outputs]);
        }
    }

    // Header.
    out[..need].fill(0);
    wr(out, 0, &MAGIC);
    out[4] = n as u8;
    out[5] = input_shift;
    for (l, s) in shapes.iter().enumerate() {
        wr(out, HEADER_BYTES + 4 * l, &s.inputs.to_le_bytes());
        wr(out, HEADER_BYTES + 4 * l + 2, &s.outputs.to_le_bytes());
    }

    let mut out_scales: heapless::Vec<f32, MAX_LAYERS> = heapless::Vec::new();
    let mut s_in = 1.0f64 / (1u32 << input_shift) as f64;
    let mut bound_in = ACT_MAX as f64 * s_in; // largest float input magnitude representable
    let mut at = HEADER_BYTES + 4 * n;
    let mut offsets = [0usize; MAX_LAYERS];
    let mut scales = [0f64; MAX_LAYERS];
    for (l, layer) in layers.iter().enumerate() {
        let last = l + 1 == n;
        let (ni, no) = (layer.inputs, layer.outputs);
        // Output scale from calibration (hidden layers with headroom), or from the worst-case bound.
        let mut amax = act_max[l] as f64 * if last { 1.0 } else { ACT_HEADROOM };
        if amax.is_nan() || amax <= 0.0 {
            let mut worst = 0f64;
            for r in 0..no {
                let row = &layer.weights[r * ni..(r + 1) * ni];
                let s: f64 = row.iter().map(|w| w.abs() as f64).sum::<f64>() * bound_in
                    + layer.bias[r].abs() as f64;
                worst = worst.max(s);
            }
            amax = if worst > 0.0 { worst } else { 1.0 };
        }
        let s_out = if last {
            amax / LOGIT_TARGET
        } else {
            amax / ACT_MAX as f64
        };
        let rows_at = at + ni * no;
        let n_cal = calib.len().max(1) as f64;
        let stats = InputStats {
            mean: &in_mean[l][..ni],
            mean_sq: &in_sq[l][..ni],
            scale: 1.0 / n_cal,
            calibrated: !calib.is_empty(),
        };
        let nn = ni * ni;
        let target = scratch.len() >= 3 * nn;
        let mut mean_q = [0f64; MAX_WIDTH];
        let mut perm = [0usize; MAX_WIDTH];
        let gptq = !calib.is_empty() && scratch.len() >= 2 * nn && {
            offsets[l] = at;
            let done = rounding::Done {
                blob: &out[..],
                offsets: &offsets[..l],
                scales: &scales[..l],
                input_shift,
            };
            rounding::factors(
                layers,
                l,
                calib,
                &done,
                scratch,
                target,
                &mut mean_q,
                &mut perm,
            )
        };
        let (u, a_mat) = scratch.split_at(nn.min(scratch.len()));
        for r in 0..no {
            let row = &layer.weights[r * ni..(r + 1) * ni];
            let (mut s_w, mut bias_shift) =
                quantize_row(row, &stats, &mut out[at + r * ni..at + (r + 1) * ni]);
            if gptq {
                let q_row = &mut out[at + r * ni..at + (r + 1) * ni];
                let a = if target { Some(a_mat) } else { None };
                (s_w, bias_shift) = rounding::round_row(row, &stats, u, a, &perm, &mean_q, q_row);
            }
            let bq = libm::round((layer.bias[r] as f64 - bias_shift) / (s_w * s_in))
                .clamp(-(BIAS_MAX as f64), BIAS_MAX as f64) as i32;
            let (m, k) = multiplier(s_w * s_in / s_out);
            let rec = rows_at + r * ROW_BYTES;
            wr(out, rec, &bq.to_le_bytes());
            wr(out, rec + 4, &m.to_le_bytes());
            wr(out, rec + 8, &k.to_le_bytes());
        }
        offsets[l] = at;
        scales[l] = s_out;
        at = rows_at + no * ROW_BYTES;
        let _ = out_scales.push(s_out as f32);
        s_in = s_out;
        bound_in = ACT_MAX as f64 * s_out;
    }
    let logit_scale = out_scales.last().copied().unwrap_or(0.0);
    wr(out, 8, &logit_scale.to_bits().to_le_bytes());
    Ok(QuantInfo {
        input_shift,
        shapes,
        out_scales,
        blob_len: need,
    })
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    /// Deterministic pseudo-random weights in [-a, a].
    fn fill(seed: &mut u64, v: &mut [f32], a: f32) {
        for x in v.iter_mut() {
            *seed ^= *seed << 13;
            *seed ^= *seed >> 7;
            *seed ^= *seed << 17;
            *x = ((*seed >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * a;
        }
    }

    struct Net {
        w: [[f32; 64 * 64]; 3],
        b: [[f32; 64]; 3],
    }

    fn net(seed: u64) -> Net {
        let mut s = seed | 1;
        let mut n = Net {
            w: [[0.0; 64 * 64]; 3],
            b: [[0.0; 64]; 3],
        };
        for l in 0..3 {
            fill(&mut s, &mut n.w[l], 0.2);
            fill(&mut s, &mut n.b[l], 0.05);
        }
        n
    }

    fn layers(n: &Net) -> [FloatLayer<'_>; 3] {
        [
            FloatLayer {
                inputs: OBS_DIM,
                outputs: 64,
                weights: &n.w[0][..OBS_DIM * 64],
                bias: &n.b[0],
            },
            FloatLayer {
                inputs: 64,
                outputs: 64,
                weights: &n.w[1][..],
                bias: &n.b[1],
            },
            FloatLayer {
                inputs: 64,
                outputs: N_ACTIONS,
                weights: &n.w[2][..64 * N_ACTIONS],
                bias: &n.b[2][..N_ACTIONS],
            },
        ]
    }

    fn float_logits(ls: &[FloatLayer<'_>], obs: &[f32; OBS_DIM]) -> [f32; N_ACTIONS] {
        let mut a = [0f32; MAX_WIDTH];
        let mut b = [0f32; MAX_WIDTH];
        b[..OBS_DIM].copy_from_slice(obs);
        for (l, layer) in ls.iter().enumerate() {
            float_layer(
                layer,
                &b[..layer.inputs],
                &mut a[..layer.outputs],
                l + 1 < ls.len(),
            );
            b[..layer.outputs].copy_from_slice(&a[..layer.outputs]);
        }
        let mut o = [0f32; N_ACTIONS];
        o.copy_from_slice(&b[..N_ACTIONS]);
        o
    }

    #[test]
    fn blob_len_of_paper_profile() {
        let s = [
            LayerShape {
                inputs: 29,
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
        ];
        assert_eq!(
            blob_len(&s),
            12 + 12 + 29 * 512 + 512 * 512 + 512 * 5 + 12 * (512 + 512 + 5)
        );
    }

    #[test]
    fn quantised_logits_track_float() {
        let n = net(7);
        let ls = layers(&n);
        let mut calib = [[0f32; OBS_DIM]; 64];
        let mut s = 99u64;
        for c in calib.iter_mut() {
            fill(&mut s, c, 1.0);
        }
        let mut blob = [0u8; 16384];
        let info = quantize_into(&ls, &calib, &mut blob).unwrap();
        let blob = &blob[..info.blob_len];
        let mut scratch = [0i32; 2 * 64 + MAX_INPUTS];
        let mut agree = 0;
        for c in calib.iter() {
            let q = forward_fixed(blob, c, &mut scratch).unwrap();
            let f = float_logits(&ls, c);
            let fmax = f.iter().fold(0f32, |m, v| m.max(v.abs()));
            for k in 0..N_ACTIONS {
                let err = (q[k] as f32 * info.logit_scale() - f[k]).abs();
                assert!(
                    err <= 0.02 * fmax + 1e-3,
                    "logit {k}: {} vs {}",
                    q[k] as f32 * info.logit_scale(),
                    f[k]
                );
            }
            let fa = (0..N_ACTIONS).fold(0, |b, k| if f[k] > f[b] { k } else { b });
            agree += (argmax(&q) as usize == fa) as usize;
        }
        assert!(agree >= 62, "argmax agreement {agree}/64");
    }

    #[test]
    fn parse_rejects_corrupt_blobs() {
        let n = net(3);
        let ls = layers(&n);
        let mut blob = [0u8; 16384];
        let info = quantize_into(&ls, &[], &mut blob).unwrap();
        let len = info.blob_len;
        assert!(BlobView::parse(&blob[..len]).is_ok());
        assert_eq!(
            BlobView::parse(&blob[..len - 1]).unwrap_err(),
            QuantError::BadBlobLength {
                need: len,
                have: len - 1
            }
        );
        let mut bad = blob;
        bad[0] = b'X';
        assert_eq!(
            BlobView::parse(&bad[..len]).unwrap_err(),
            QuantError::BadMagic
        );
        let mut bad = blob;
        bad[HEADER_BYTES + 4 * 3 - 2] = 6; // last layer outputs 6
        assert!(matches!(
            BlobView::parse(&bad[..len]),
            Err(QuantError::BadShape { layer: 2 }) | Err(QuantError::BadBlobLength { .. })
        ));
        let mut bad = blob;
        let rec = HEADER_BYTES + 12 + OBS_DIM * 64; // first row record of layer 0
        bad[rec + 8..rec + 12].copy_from_slice(&99u32.to_le_bytes());
        assert_eq!(
            BlobView::parse(&bad[..len]).unwrap_err(),
            QuantError::BadRow { layer: 0, row: 0 }
        );
    }

    #[test]
    fn layout_rebuilds_the_same_view_and_rejects_other_headers() {
        let n = net(5);
        let ls = layers(&n);
        let mut blob = [0u8; 16384];
        let len = quantize_into(&ls, &[], &mut blob).unwrap().blob_len;
        let view = BlobView::parse(&blob[..len]).unwrap();
        let layout = view.layout();
        let again = layout.view(&blob[..len]).unwrap();
        assert_eq!(again.shapes(), view.shapes());
        assert_eq!(again.input_shift(), view.input_shift());
        for l in 0..3 {
            let (a, b) = (again.layer(l).unwrap(), view.layer(l).unwrap());
            assert_eq!((a.inputs, a.outputs, a.last), (b.inputs, b.outputs, b.last));
            assert_eq!(a.weights, b.weights);
            assert_eq!(a.rows, b.rows);
        }
        assert!(layout.view(&blob[..len - 1]).is_none());
        assert!(layout.view(&[]).is_none());
        for at in [0, 4, 5, HEADER_BYTES + 4] {
            let mut bad = blob;
            bad[at] ^= 1;
            assert!(
                layout.view(&bad[..len]).is_none(),
                "header byte {at} changed"
            );
        }
    }

    #[test]
    fn rejects_bad_float_input() {
        let mut n = net(5);
        n.w[1][3] = f32::NAN;
        let ls = layers(&n);
        let mut blob = [0u8; 16384];
        assert_eq!(
            quantize_into(&ls, &[], &mut blob).unwrap_err(),
            QuantError::NonFinite { layer: 1 }
        );
        let n = net(5);
        let ls = layers(&n);
        let mut small = [0u8; 100];
        assert!(matches!(
            quantize_into(&ls, &[], &mut small),
            Err(QuantError::BufferTooSmall { .. })
        ));
    }

    #[test]
    fn i16_and_i32_paths_agree() {
        let n = net(11);
        let ls = layers(&n);
        let mut blob = [0u8; 16384];
        let info = quantize_into(&ls, &[], &mut blob).unwrap();
        let view = BlobView::parse(&blob[..info.blob_len]).unwrap();
        let mut s = 5u64;
        for _ in 0..32 {
            let mut obs = [0f32; OBS_DIM];
            fill(&mut s, &mut obs, 2.5);
            let x: [i16; OBS_DIM] =
                core::array::from_fn(|i| quantize_input(obs[i], view.input_shift()));
            let (mut a, mut b) = ([0i16; 64], [0i16; 64]);
            let q16 = forward_q(&view, &x, &mut a, &mut b).unwrap();
            let mut scratch = [0i32; 2 * 64 + MAX_INPUTS];
            assert_eq!(
                q16,
                forward_fixed(&blob[..info.blob_len], &obs, &mut scratch).unwrap()
            );
        }
    }

    #[test]
    fn input_quantisation_saturates_and_maps_nan() {
        assert_eq!(quantize_input(f32::NAN, 12), 0);
        assert_eq!(quantize_input(f32::INFINITY, 12), ACT_MAX as i16);
        assert_eq!(quantize_input(-1e9, 12), -ACT_MAX as i16);
        assert_eq!(quantize_input(0.5, 12), 2048);
    }

    #[test]
    fn blocked_dot_equals_the_sequential_sum() {
        let mut seed = 17u64;
        let mut wf = [0f32; 600];
        let mut xf = [0f32; 600];
        fill(&mut seed, &mut wf, 128.0);
        fill(&mut seed, &mut xf, 32767.0);
        let mut w: [u8; 600] = core::array::from_fn(|i| wf[i] as i8 as u8);
        let mut x: [i16; 600] = core::array::from_fn(|i| xf[i] as i16);
        // extremes: wrapping must agree too
        w[..40].fill(0x80);
        x[..40].fill(i16::MIN);
        for n in [0, 1, 15, 16, 17, 29, 31, 32, 33, 64, 511, 512, 600] {
            let mut seq = 0i32;
            for c in 0..n {
                seq = seq.wrapping_add((w[c] as i8 as i32) * x[c] as i32);
            }
            assert_eq!(dot(&w[..n], &x[..n]), seq, "n = {n}");
            let x32: [i32; 600] = core::array::from_fn(|i| x[i] as i32);
            assert_eq!(dot(&w[..n], &x32[..n]), seq, "i32, n = {n}");
            // unequal lengths use the shorter
            assert_eq!(dot(&w[..n], &x[..]), dot(&w[..n], &x[..n]));
        }
    }

    #[test]
    fn mse_scale_and_bias_correction_do_not_hurt() {
        // a row with one outlier: the chosen scale clips it when that lowers the error
        let mut row = [0.01f32; 64];
        row[0] = 1.0;
        let mean = [0.5f64; 64];
        let sq = [0.25f64; 64];
        let st = InputStats {
            mean: &mean,
            mean_sq: &sq,
            scale: 1.0,
            calibrated: true,
        };
        let mut q = [0u8; 64];
        let (s_w, shift) = quantize_row(&row, &st, &mut q);
        let err = |s: f64| -> f64 {
            row.iter()
                .map(|w| {
                    let d = libm::round(*w as f64 / s).clamp(-127.0, 127.0) * s - *w as f64;
                    d * d
                })
                .sum()
        };
        assert!(err(s_w) <= err(1.0 / 127.0) + 1e-15);
        let mean_err: f64 = row
            .iter()
            .zip(q.iter())
            .map(|(w, q)| (*q as i8 as f64 * s_w - *w as f64) * 0.5)
            .sum();
        assert!((shift - mean_err).abs() < 1e-12);
    }

    #[test]
    fn error_compensating_rounding_lowers_the_output_error() {
        let n = net(21);
        let ls = layers(&n);
        // calibrate on 256 inputs, measure on 256 others
        let mut calib = [[0f32; OBS_DIM]; 256];
        let mut held_out = [[0f32; OBS_DIM]; 256];
        let mut s = 41u64;
        for c in calib.iter_mut().chain(held_out.iter_mut()) {
            fill(&mut s, c, 1.0);
        }
        let mse = |blob: &[u8], info: &QuantInfo| -> f64 {
            let mut scratch = [0i32; 2 * 64 + MAX_INPUTS];
            let mut e = 0.0;
            for c in held_out.iter() {
                let q = forward_fixed(blob, c, &mut scratch).unwrap();
                let f = float_logits(&ls, c);
                for k in 0..N_ACTIONS {
                    let d = q[k] as f64 * info.logit_scale() as f64 - f[k] as f64;
                    e += d * d;
                }
            }
            e
        };
        let mut plain = [0u8; 16384];
        let pi = quantize_into(&ls, &calib, &mut plain).unwrap();
        let ep = mse(&plain[..pi.blob_len], &pi);
        let mut errs = [0f64; 2];
        for (e, len) in errs.iter_mut().zip([2 * 64 * 64, scratch_len(64)]) {
            let mut blob = [0u8; 16384];
            let mut scratch = [0f64; 3 * 64 * 64];
            let gi = quantize_with_scratch(&ls, &calib, &mut blob, &mut scratch[..len]).unwrap();
            assert_eq!(pi.blob_len, gi.blob_len);
            assert!(BlobView::parse(&blob[..gi.blob_len]).is_ok());
            *e = mse(&blob[..gi.blob_len], &gi);
        }
        let [eg, ef] = errs;
        std::eprintln!(
            "held-out logit SSE: nearest {ep:.3e}, GPTQ {eg:.3e}, + target correction {ef:.3e}"
        );
        assert!(eg < ep, "error-compensating {eg} >= nearest {ep}");
        assert!(ef < eg, "with target correction {ef} >= without {eg}");
    }

    #[test]
    fn error_compensating_rounding_survives_odd_calibration_data() {
        // non-finite and huge observation values, constant (dead) inputs, an all-zero row, few
        // samples (singular second-moment matrix): a valid blob, never a panic
        let mut n = net(33);
        n.w[1][..64].fill(0.0);
        let ls = layers(&n);
        let mut calib = [[0.5f32; OBS_DIM]; 5];
        calib[0][3] = f32::NAN;
        calib[1][4] = f32::INFINITY;
        calib[2][5] = -1e30;
        calib[3][6] = f32::NEG_INFINITY;
        let mut scratch = [0f64; 3 * 64 * 64];
        for len in [0, 2 * 64 * 64, scratch_len(64)] {
            for c in [&calib[..], &calib[4..], &[]] {
                let mut blob = [0u8; 16384];
                let info = quantize_with_scratch(&ls, c, &mut blob, &mut scratch[..len]).unwrap();
                let blob = &blob[..info.blob_len];
                assert!(BlobView::parse(blob).is_ok());
                let mut s = [0i32; 2 * 64 + MAX_INPUTS];
                for obs in c.iter() {
                    assert!(forward_fixed(blob, obs, &mut s).is_ok());
                }
            }
        }
    }

    #[test]
    fn multiplier_represents_ratio() {
        for m in [1e-9, 0.001, 0.37, 1.0, 3.5] {
            let (q, k) = multiplier(m);
            let back = q as f64 / (1u64 << k) as f64;
            assert!(((back - m) / m).abs() < 1e-8, "{m}: {q} >> {k}");
        }
        assert_eq!(multiplier(0.0), (0, 0));
    }
}
