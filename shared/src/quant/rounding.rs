//! Error-compensating rounding (GPTQ, Frantar et al. 2022, with act-order and a target
//! correction for the error of the layers before): see docs/quantisation.md. Used by
//! [`super::quantize_with_scratch`]; it changes only which int8 values are stored, never the
//! blob format or the robot's arithmetic.
use super::{
    float_layer, layer_forward, quantize_input, quantize_row, FloatLayer, InputStats, LayerView,
    GPTQ_DAMP, MAX_WIDTH, ROW_BYTES,
};
use crate::consts::OBS_DIM;

/// Float inputs of layer `l` for one observation (the float forward of the layers before it).
fn layer_input<'s>(
    layers: &[FloatLayer<'_>],
    l: usize,
    obs: &[f32; OBS_DIM],
    a: &'s mut [f32; MAX_WIDTH],
    b: &'s mut [f32; MAX_WIDTH],
) -> &'s [f32] {
    let n_in = layers[0].inputs;
    for (i, v) in b.iter_mut().enumerate().take(n_in) {
        let x = obs.get(i).copied().unwrap_or(0.0);
        *v = if x.is_finite() { x } else { 0.0 };
    }
    for layer in &layers[..l] {
        float_layer(layer, &b[..layer.inputs], &mut a[..layer.outputs], true);
        b[..layer.outputs].copy_from_slice(&a[..layer.outputs]);
    }
    &b[..layers[l].inputs]
}

/// In-place lower Cholesky factor of the `n x n` row-major matrix `m` (upper part left as is).
/// Returns false if it is not positive definite.
fn cholesky(m: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let mut d = m[j * n + j];
        for k in 0..j {
            d -= m[j * n + k] * m[j * n + k];
        }
        if d.is_nan() || d <= 0.0 {
            return false;
        }
        let d = libm::sqrt(d);
        m[j * n + j] = d;
        for i in j + 1..n {
            let mut v = m[i * n + j];
            for k in 0..j {
                v -= m[i * n + k] * m[j * n + k];
            }
            m[i * n + j] = v / d;
        }
    }
    true
}

/// What the already quantised layers before `l` are: their blob offsets and output scales.
pub(super) struct Done<'o> {
    pub(super) blob: &'o [u8],
    pub(super) offsets: &'o [usize],
    pub(super) scales: &'o [f64],
    pub(super) input_shift: u8,
}

/// Float input `xf` of layer `l` for `obs`, and (dequantised) the input `xq` the robot's integer
/// path sees there, through the layers `< l` already written to `done.blob`.
fn paired_inputs(
    layers: &[FloatLayer<'_>],
    l: usize,
    obs: &[f32; OBS_DIM],
    done: &Done<'_>,
    xf: &mut [f64; MAX_WIDTH],
    xq: &mut [f64; MAX_WIDTH],
) {
    let (mut a, mut b) = ([0f32; MAX_WIDTH], [0f32; MAX_WIDTH]);
    let f = layer_input(layers, l, obs, &mut a, &mut b);
    for (d, v) in xf.iter_mut().zip(f) {
        *d = *v as f64;
    }
    let (mut qa, mut qb) = ([0i32; MAX_WIDTH], [0i32; MAX_WIDTH]);
    let n_in = layers[0].inputs;
    for (i, v) in qb.iter_mut().enumerate().take(n_in) {
        *v = quantize_input(obs.get(i).copied().unwrap_or(0.0), done.input_shift) as i32;
    }
    let mut scale = 1.0 / (1u32 << done.input_shift) as f64;
    for (k, layer) in layers[..l].iter().enumerate() {
        let (ni, no) = (layer.inputs, layer.outputs);
        let at = done.offsets[k];
        let view = LayerView {
            inputs: ni,
            outputs: no,
            weights: &done.blob[at..at + ni * no],
            rows: &done.blob[at + ni * no..at + ni * no + no * ROW_BYTES],
            last: false,
        };
        layer_forward::<i32, i32>(&view, &qb[..ni], &mut qa[..no]);
        qb[..no].copy_from_slice(&qa[..no]);
        scale = done.scales[k];
    }
    for (d, v) in xq.iter_mut().zip(&qb[..layers[l].inputs]) {
        *d = *v as f64 * scale;
    }
}

/// The error-compensating rounding's matrices for layer `l` (n inputs), in `scratch` (3 n^2 with
/// the target correction, else 2 n^2; the caller checks the length):
/// - first n^2: the upper factor `U` (row-major) with `U^T U = P (H + d I)^-1 P^T`,
///   `H = E[xq xq^T]`, `P` the act-order permutation (descending diagonal of H) written to `perm`;
/// - second n^2 (target correction only): `A = (E[xf xq^T] + d I)(H + d I)^-1`, so that the row
///   `w' = A^T w` minimises `E[(w^T xf - w'^T xq)^2] + d |w' - w|^2`.
///
/// Also writes `mean_q = E[xq]`. Returns false (the caller falls back to nearest rounding) if a
/// factorisation fails.
#[allow(clippy::too_many_arguments)]
pub(super) fn factors(
    layers: &[FloatLayer<'_>],
    l: usize,
    calib: &[[f32; OBS_DIM]],
    done: &Done<'_>,
    scratch: &mut [f64],
    target: bool,
    mean_q: &mut [f64; MAX_WIDTH],
    perm: &mut [usize; MAX_WIDTH],
) -> bool {
    let n = layers[l].inputs;
    let nn = n * n;
    let (b0, rest) = scratch.split_at_mut(nn);
    let (b1, rest) = rest.split_at_mut(nn);
    let b2: &mut [f64] = if target { &mut rest[..nn] } else { &mut [] };
    b0.fill(0.0);
    if target {
        b2.fill(0.0);
    }
    mean_q.fill(0.0);
    let (mut xf, mut xq) = ([0f64; MAX_WIDTH], [0f64; MAX_WIDTH]);
    for obs in calib {
        paired_inputs(layers, l, obs, done, &mut xf, &mut xq);
        let x = &xq;
        for i in 0..n {
            mean_q[i] += xq[i];
            let xi = x[i];
            if xi != 0.0 {
                for (hv, xj) in b0[i * n..i * n + i + 1].iter_mut().zip(x.iter()) {
                    *hv += xi * xj;
                }
            }
            if target && xf[i] != 0.0 {
                // C[i][j] = E[xf_i xq_j]
                for (cv, xj) in b2[i * n..i * n + n].iter_mut().zip(xq.iter()) {
                    *cv += xf[i] * xj;
                }
            }
        }
    }
    let inv_n = 1.0 / calib.len().max(1) as f64;
    for v in mean_q.iter_mut() {
        *v *= inv_n;
    }
    let mut mean_diag = 0.0;
    for i in 0..n {
        for j in 0..=i {
            b0[i * n + j] *= inv_n;
        }
        mean_diag += b0[i * n + i] / n as f64;
    }
    let damp = GPTQ_DAMP * mean_diag + 1e-12;
    for (k, p) in perm.iter_mut().enumerate() {
        *p = k;
    }
    {
        // act-order: the columns with the largest input energy first
        let d: [f64; MAX_WIDTH] = core::array::from_fn(|i| if i < n { b0[i * n + i] } else { 0.0 });
        perm[..n].sort_unstable_by(|x, y| {
            d[*y]
                .partial_cmp(&d[*x])
                .unwrap_or(core::cmp::Ordering::Equal)
        });
    }
    for i in 0..n {
        b0[i * n + i] += damp;
    }
    if !cholesky(b0, n) {
        return false;
    }
    // M = L^-1 (lower), into b1.
    b1.fill(0.0);
    for j in 0..n {
        b1[j * n + j] = 1.0 / b0[j * n + j];
        for i in j + 1..n {
            let mut v = 0.0;
            for k in j..i {
                v -= b0[i * n + k] * b1[k * n + j];
            }
            b1[i * n + j] = v / b0[i * n + i];
        }
    }
    // H^-1 = M^T M (full, symmetric), into b0.
    for i in 0..n {
        for j in 0..=i {
            let mut v = 0.0;
            for k in i..n {
                v += b1[k * n + i] * b1[k * n + j];
            }
            b0[i * n + j] = v;
            b0[j * n + i] = v;
        }
    }
    if target {
        // A = (C + d I) H^-1 into b1 (C, as sums, in b2).
        for v in b2.iter_mut() {
            *v *= inv_n;
        }
        for i in 0..n {
            b2[i * n + i] += damp;
        }
        b1.fill(0.0);
        for i in 0..n {
            let (ci, ai) = (&b2[i * n..i * n + n], &mut b1[i * n..i * n + n]);
            for (k, cik) in ci.iter().enumerate() {
                if *cik != 0.0 {
                    for (av, hv) in ai.iter_mut().zip(&b0[k * n..k * n + n]) {
                        *av += cik * hv;
                    }
                }
            }
        }
        // permuted H^-1 into b2, its lower Cholesky factor in place.
        for i in 0..n {
            for j in 0..n {
                b2[i * n + j] = b0[perm[i] * n + perm[j]];
            }
        }
        if !cholesky(b2, n) {
            return false;
        }
        for i in 0..n {
            for j in 0..n {
                b0[i * n + j] = if j >= i { b2[j * n + i] } else { 0.0 };
            }
        }
    } else {
        for i in 0..n {
            for j in 0..n {
                b1[i * n + j] = b0[perm[i] * n + perm[j]];
            }
        }
        if !cholesky(b1, n) {
            return false;
        }
        for i in 0..n {
            for j in 0..n {
                b0[i * n + j] = if j >= i { b1[j * n + i] } else { 0.0 };
            }
        }
    }
    true
}

/// Rounds one weight row with error feedback (GPTQ): the row `w` (or, with the target correction
/// `a`, `w^T A`) in the column order `perm`; each column's rounding error, divided by `U_cc`, is taken
/// times `U_c,j` from the later columns j. Writes int8 weights to `q` and returns the scale and the
/// bias offset `sum_c q_c s_w E[xq_c] - w_c E[xf_c]` (the mean output error, for bias correction).
pub(super) fn round_row(
    row: &[f32],
    stats: &InputStats<'_>,
    u: &[f64],
    a: Option<&[f64]>,
    perm: &[usize; MAX_WIDTH],
    mean_q: &[f64; MAX_WIDTH],
    q: &mut [u8],
) -> (f64, f64) {
    let ni = row.len();
    let mut w = [0f64; MAX_WIDTH];
    let s_w = match a {
        Some(a) => {
            for (i, wi) in row.iter().enumerate() {
                let wi = *wi as f64;
                for (d, av) in w[..ni].iter_mut().zip(&a[i * ni..i * ni + ni]) {
                    *d += wi * av;
                }
            }
            let mut w32 = [0f32; MAX_WIDTH];
            for (d, v) in w32.iter_mut().zip(w.iter()) {
                *d = *v as f32;
            }
            let mut scratch_q = [0u8; MAX_WIDTH];
            quantize_row(&w32[..ni], stats, &mut scratch_q[..ni]).0
        }
        None => {
            for (d, v) in w.iter_mut().zip(row) {
                *d = *v as f64;
            }
            quantize_row(row, stats, q).0
        }
    };
    let mut wp = [0f64; MAX_WIDTH];
    for (d, p) in wp[..ni].iter_mut().zip(perm.iter()) {
        *d = w[*p];
    }
    let mut bias_shift = 0.0;
    for c in 0..ni {
        let v = libm::round(wp[c] / s_w).clamp(-127.0, 127.0);
        let pc = perm[c];
        q[pc] = v as i8 as u8;
        let e = (wp[c] - v * s_w) / u[c * ni + c];
        for (wj, uj) in wp[c + 1..ni]
            .iter_mut()
            .zip(&u[c * ni + c + 1..c * ni + ni])
        {
            *wj -= e * uj;
        }
        bias_shift += v * s_w * mean_q[pc] - row[pc] as f64 * stats.mean[pc] * stats.scale;
    }
    (s_w, bias_shift)
}
