//! The quantiser: a float actor -> a policy blob (per-row int8 weights, calibrated activation
//! scales, requantisation records).

use super::*;

/// One float layer of the actor, borrowed: what the quantiser reads (no heap, so the robot side can
/// use it too). [`ActorLayer`] is the same layer owned.
#[derive(Debug, Clone, Copy)]
pub struct FloatLayer<'a> {
    pub inputs: usize,
    pub outputs: usize,
    /// Row-major `[out][in]`.
    pub weights: &'a [f32],
    pub bias: &'a [f32],
}

/// One dense layer of a float actor, owned (feature `alloc`): what a learner exports and a test
/// builds; [`ActorLayer::view`] hands it to the quantiser.
#[cfg(feature = "alloc")]
#[derive(Debug, Clone, PartialEq)]
pub struct ActorLayer {
    pub inputs: usize,
    pub outputs: usize,
    /// Row-major `[outputs][inputs]`.
    pub weights: alloc::vec::Vec<f32>,
    pub bias: alloc::vec::Vec<f32>,
}

#[cfg(feature = "alloc")]
impl ActorLayer {
    /// The layer as the quantiser reads it.
    pub fn view(&self) -> FloatLayer<'_> {
        FloatLayer {
            inputs: self.inputs,
            outputs: self.outputs,
            weights: &self.weights,
            bias: &self.bias,
        }
    }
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

pub(super) fn wr(out: &mut [u8], at: usize, bytes: &[u8]) {
    if let Some(d) = out.get_mut(at..at + bytes.len()) {
        d.copy_from_slice(bytes);
    }
}

/// `M, k` with `M / 2^k ~ m`, M in [2^30, 2^31) where possible, 0 <= k <= MAX_SHIFT.
pub(super) fn multiplier(m: f64) -> (i32, u32) {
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
pub(super) fn float_layer(layer: &FloatLayer<'_>, x: &[f32], out: &mut [f32], relu: bool) {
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
pub(super) struct InputStats<'a> {
    pub(super) mean: &'a [f64],
    pub(super) mean_sq: &'a [f64],
    pub(super) scale: f64,
    pub(super) calibrated: bool,
}

/// Scratch values for the full error-compensating rounding of a network whose widest layer input
/// is `max_inputs` (see [`quantize_with_scratch`]).
pub const fn scratch_len(max_inputs: usize) -> usize {
    3 * max_inputs * max_inputs
}

/// Damping of the input second-moment matrix for error-compensating rounding, relative to its mean
/// diagonal (keeps the factorisation well conditioned when inputs are dead or collinear).
pub(super) const GPTQ_DAMP: f64 = 0.001;

/// Candidate weight scales, as fractions of `max|w_row| / 127` (1.0 = no clipping).
pub(super) const SCALE_STEPS: usize = 32;
pub(super) const SCALE_MIN: f64 = 0.70;

/// Quantises one weight row into `q` (int8 as bytes) and returns its scale `s_w` and the float
/// offset to take from the bias.
///
/// The scale is the one among [`SCALE_STEPS`] candidates in `[SCALE_MIN, 1] * max|w| / 127` that
/// minimises the expected squared output error of the row, `sum_c (w_q[c] s_w - w[c])^2 E[x_c^2]`
/// over the calibration inputs (plain weight MSE without calibration): clipping the few largest
/// weights can buy a finer step for all others. The bias offset is `sum_c (w_q[c] s_w - w[c]) E[x_c]`,
/// the mean error the rounding adds to this output ("bias correction"), 0 without calibration.
pub(super) fn quantize_row(row: &[f32], st: &InputStats<'_>, q: &mut [u8]) -> (f64, f64) {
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
