//! The integer kernel: one layer's `requant(bias + sum w x)`, the layer loop, the input's fixed
//! point. The robot and the trainer's reference run this same code (bit for bit).

use super::*;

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
pub(super) fn dot<A: Act>(w: &[u8], x: &[A]) -> i32 {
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
