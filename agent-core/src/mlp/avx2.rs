//! The actor's integer forward pass with x86-64 AVX2, chosen at run time (host builds for
//! baseline x86-64 have only SSE2; the CPU is asked once, with `cpuid` and `xgetbv`, since this
//! crate is `no_std`). Same arithmetic as `shared::quant::forward_q`: int8 weights sign-extended to
//! i16 (`vpmovsxbw`), multiplied with the i16 activations and summed in pairs into i32 lanes
//! (`vpmaddwd`, exact: |w| <= 128, |x| <= 2^15), lane sums in wrapping i32 (`vpaddd`), the row's
//! requantisation by `shared::quant::row_output`. Integer addition is associative also when it
//! wraps, so the order of the lanes gives the same bits as the portable kernel (a proptest below
//! checks it on arbitrary valid blobs and inputs). Four rows are done per pass so that every load
//! of 16 activations feeds 64 MACs.
//!
//! `unsafe` is needed for the intrinsics' raw loads and for calling the `target_feature`
//! functions; every call is behind the run-time check, every load within a slice's bounds.

use core::arch::x86_64::{
    __cpuid_count, __m128i, __m256i, _mm256_add_epi32, _mm256_castsi256_si128,
    _mm256_cvtepi8_epi16, _mm256_extracti128_si256, _mm256_loadu_si256, _mm256_madd_epi16,
    _mm256_setzero_si256, _mm_add_epi32, _mm_cvtsi128_si32, _mm_loadu_si128, _mm_shuffle_epi32,
    _xgetbv, CpuidResult,
};
use core::sync::atomic::{AtomicU8, Ordering};
use shared::quant::{
    forward_with, row_output, Act, BlobView, LayerKernel, LayerView, QuantError, ROW_BYTES,
};
use shared::N_ACTIONS;

/// Rows per pass.
const ROWS: usize = 4;
/// Activations per load (one 256-bit register of i16).
const LANES: usize = 16;

/// 0: not asked yet, 1: no AVX2, 2: AVX2 usable.
static STATE: AtomicU8 = AtomicU8::new(0);

/// Whether the CPU and the OS support AVX2 (asked once, then cached).
pub fn available() -> bool {
    match STATE.load(Ordering::Relaxed) {
        1 => false,
        2 => true,
        _ => {
            let yes = detect();
            STATE.store(if yes { 2 } else { 1 }, Ordering::Relaxed);
            yes
        }
    }
}

/// `cpuid` with sub-leaf 0.
fn cpuid(leaf: u32) -> CpuidResult {
    // SAFETY: cpuid exists on every x86-64 CPU.
    #[allow(unused_unsafe)]
    unsafe {
        __cpuid_count(leaf, 0)
    }
}

fn detect() -> bool {
    if cpuid(0).eax < 7 {
        return false;
    }
    let l1 = cpuid(1);
    let (osxsave, avx) = (l1.ecx & (1 << 27) != 0, l1.ecx & (1 << 28) != 0);
    if !(osxsave && avx) {
        return false;
    }
    // SAFETY: OSXSAVE is set, so xgetbv is available.
    let xcr0 = unsafe { xcr0() };
    if xcr0 & 0b110 != 0b110 {
        return false; // the OS does not save the YMM state
    }
    let l7 = cpuid(7);
    l7.ebx & (1 << 5) != 0
}

#[target_feature(enable = "xsave")]
unsafe fn xcr0() -> u64 {
    _xgetbv(0)
}

/// `forward_q` with the AVX2 kernel; `None` when the CPU has no AVX2 (use the portable kernel).
pub fn forward(
    view: &BlobView<'_>,
    x_q: &[i16],
    buf_a: &mut [i16],
    buf_b: &mut [i16],
) -> Option<Result<[i32; N_ACTIONS], QuantError>> {
    if !available() {
        return None;
    }
    Some(forward_with(view, x_q, buf_a, buf_b, &mut Avx2(())))
}

/// The AVX2 layer kernel. Its only value is made in [`forward`] after [`available`] said yes
/// (the private field keeps it so), which is what makes the calls below sound.
struct Avx2(());

impl LayerKernel<i16> for Avx2 {
    fn hidden(&mut self, layer: &LayerView<'_>, x: &[i16], out: &mut [i16]) {
        // SAFETY: an `Avx2` exists only when AVX2 is available.
        unsafe { layer_avx2(layer, x, out) }
    }
    fn last(&mut self, layer: &LayerView<'_>, x: &[i16], logits: &mut [i32]) {
        // SAFETY: as above.
        unsafe { layer_avx2(layer, x, logits) }
    }
}

/// `shared::quant::layer_forward` for i16 inputs: same row slicing (a shorter `x` reads as
/// zero-extended, rows without weights stop the layer), four rows per pass.
#[target_feature(enable = "avx2")]
fn layer_avx2<B: Act>(layer: &LayerView<'_>, x: &[i16], out: &mut [B]) {
    let n_in = layer.inputs.min(x.len());
    let x = &x[..n_in];
    let row_w = |r: usize| layer.weights.get(r * layer.inputs..r * layer.inputs + n_in);
    let n_rows = out.len().min(layer.rows.len() / ROW_BYTES);
    let rec = |r: usize| &layer.rows[r * ROW_BYTES..(r + 1) * ROW_BYTES];
    let mut r = 0;
    while r + ROWS <= n_rows {
        let (Some(w0), Some(w1), Some(w2), Some(w3)) =
            (row_w(r), row_w(r + 1), row_w(r + 2), row_w(r + 3))
        else {
            break;
        };
        let d = dot4([w0, w1, w2, w3], x);
        for (k, dk) in d.iter().enumerate() {
            out[r + k] = row_output(rec(r + k), *dk, layer.last);
        }
        r += ROWS;
    }
    while r < n_rows {
        let Some(w) = row_w(r) else {
            break;
        };
        out[r] = row_output(rec(r), dot1(w, x), layer.last);
        r += 1;
    }
}

/// Sum of the 8 i32 lanes of `v`, wrapping.
#[target_feature(enable = "avx2")]
fn hsum(v: __m256i) -> i32 {
    let s = _mm_add_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
    let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b01_00_11_10>(s));
    let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b10_11_00_01>(s));
    _mm_cvtsi128_si32(s)
}

/// 16 int8 weights at `w[c..c + 16]`, sign-extended to i16. The caller guarantees `c + 16 <= w.len()`.
#[target_feature(enable = "avx2")]
fn load_w(w: &[u8], c: usize) -> __m256i {
    // SAFETY: c + 16 <= w.len() (caller); unaligned load.
    _mm256_cvtepi8_epi16(unsafe { _mm_loadu_si128(w.as_ptr().add(c) as *const __m128i) })
}

/// 16 activations at `x[c..c + 16]`. The caller guarantees `c + 16 <= x.len()`.
#[target_feature(enable = "avx2")]
fn load_x(x: &[i16], c: usize) -> __m256i {
    // SAFETY: c + 16 <= x.len() (caller); unaligned load.
    unsafe { _mm256_loadu_si256(x.as_ptr().add(c) as *const __m256i) }
}

/// `sum_c w_k[c] x[c]` for four rows of `x.len()` weights each (wrapping int32).
#[target_feature(enable = "avx2")]
fn dot4(w: [&[u8]; ROWS], x: &[i16]) -> [i32; ROWS] {
    let n = w.iter().fold(x.len(), |m, r| m.min(r.len()));
    let full = n - n % LANES;
    let mut acc = [_mm256_setzero_si256(); ROWS];
    let mut c = 0;
    while c < full {
        let xv = load_x(x, c);
        for (a, wk) in acc.iter_mut().zip(w.iter()) {
            *a = _mm256_add_epi32(*a, _mm256_madd_epi16(load_w(wk, c), xv));
        }
        c += LANES;
    }
    let mut s = [0i32; ROWS];
    for ((sk, a), wk) in s.iter_mut().zip(acc).zip(w.iter()) {
        *sk = hsum(a);
        for (wv, xv) in wk[full..n].iter().zip(&x[full..n]) {
            *sk = sk.wrapping_add((*wv as i8 as i32).wrapping_mul(*xv as i32));
        }
    }
    s
}

/// `sum_c w[c] x[c]` for one row (wrapping int32).
#[target_feature(enable = "avx2")]
fn dot1(w: &[u8], x: &[i16]) -> i32 {
    let n = w.len().min(x.len());
    let full = n - n % LANES;
    let mut acc = _mm256_setzero_si256();
    let mut c = 0;
    while c < full {
        acc = _mm256_add_epi32(acc, _mm256_madd_epi16(load_w(w, c), load_x(x, c)));
        c += LANES;
    }
    let mut s = hsum(acc);
    for (wv, xv) in w[full..n].iter().zip(&x[full..n]) {
        s = s.wrapping_add((*wv as i8 as i32).wrapping_mul(*xv as i32));
    }
    s
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use proptest::prelude::*;
    use shared::quant::{blob_len, forward_q, HEADER_BYTES, MAGIC};
    use shared::LayerShape;
    use std::vec::Vec;

    /// A valid blob with the given widths (last = N_ACTIONS), arbitrary weight bytes and records
    /// drawn from `bytes` (bias within +-2^30, multiplier >= 0, shift 0..=62).
    fn blob(widths: &[usize], bytes: &[u8], input_shift: u8) -> Vec<u8> {
        let shapes: Vec<LayerShape> = widths
            .windows(2)
            .map(|d| LayerShape {
                inputs: d[0] as u16,
                outputs: d[1] as u16,
            })
            .collect();
        let mut b = std::vec![0u8; blob_len(&shapes)];
        b[..4].copy_from_slice(&MAGIC);
        b[4] = shapes.len() as u8;
        b[5] = input_shift;
        let mut at = HEADER_BYTES;
        for s in &shapes {
            b[at..at + 2].copy_from_slice(&s.inputs.to_le_bytes());
            b[at + 2..at + 4].copy_from_slice(&s.outputs.to_le_bytes());
            at += 4;
        }
        let mut k = 0usize;
        let mut next = || {
            k += 1;
            bytes[k % bytes.len()] ^ (k as u8).wrapping_mul(151)
        };
        for s in &shapes {
            let (i, o) = (s.inputs as usize, s.outputs as usize);
            for v in &mut b[at..at + i * o] {
                *v = next();
            }
            at += i * o;
            for _ in 0..o {
                let r = |n: &mut dyn FnMut() -> u8| u32::from_le_bytes([n(), n(), n(), n()]);
                let bias = (r(&mut next) as i32) >> 1; // within +-2^30
                let mult = (r(&mut next) >> 1) as i32; // >= 0
                                                       // half the rows with shifts that keep outputs in range, half anywhere in 0..=62
                let sel = next();
                let shift = if sel & 1 == 0 {
                    30 + sel as u32 % 21
                } else {
                    sel as u32 % 63
                };
                b[at..at + 4].copy_from_slice(&bias.to_le_bytes());
                b[at + 4..at + 8].copy_from_slice(&mult.to_le_bytes());
                b[at + 8..at + 12].copy_from_slice(&shift.to_le_bytes());
                at += ROW_BYTES;
            }
        }
        b
    }

    fn both(view: &BlobView<'_>, x: &[i16]) -> ([i32; N_ACTIONS], [i32; N_ACTIONS]) {
        let (mut a, mut b) = ([0i16; 512], [0i16; 512]);
        let portable = forward_q(view, x, &mut a, &mut b).unwrap();
        let (mut a, mut b) = ([0i16; 512], [0i16; 512]);
        let simd = forward(view, x, &mut a, &mut b).unwrap().unwrap();
        (portable, simd)
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]
        /// Bit-identical to the portable kernel on arbitrary valid blobs (1-3 layers, widths that
        /// exercise the 4-row passes, the single-row rest and the 16-lane tail) and arbitrary i16
        /// inputs, including extreme weights and activations.
        #[test]
        fn avx2_equals_the_portable_kernel(
            inputs in 20usize..=64,
            hidden in proptest::collection::vec(1usize..=96, 0..=2),
            bytes in proptest::collection::vec(any::<u8>(), 1..512),
            x in proptest::collection::vec(any::<i16>(), 64),
            extreme in any::<bool>(),
        ) {
            prop_assume!(available());
            let mut widths = std::vec![inputs];
            widths.extend(&hidden);
            widths.push(N_ACTIONS);
            let mut bl = blob(&widths, &bytes, 13);
            let mut x = x;
            if extreme {
                let w_end = HEADER_BYTES + 4 * (widths.len() - 1) + inputs * widths[1];
                bl[HEADER_BYTES + 4 * (widths.len() - 1)..w_end].fill(0x80);
                x.fill(i16::MIN);
            }
            let view = BlobView::parse(&bl).unwrap();
            let (p, s) = both(&view, &x[..inputs]);
            prop_assert_eq!(p, s);
            // a shorter input reads as zero-extended in both
            let (p, s) = both(&view, &x[..inputs - 3]);
            prop_assert_eq!(p, s);
        }
    }

    #[test]
    fn paper_profile_matches_bit_for_bit() {
        if !available() {
            return;
        }
        let widths = [29, 512, 512, N_ACTIONS];
        let bytes: Vec<u8> = (0..997u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        let bl = blob(&widths, &bytes, 13);
        let view = BlobView::parse(&bl).unwrap();
        for k in 0..8i32 {
            let x: Vec<i16> = (0..29)
                .map(|i| ((i * 977 + k * 4001) % 32768 - 16384) as i16)
                .collect();
            let (p, s) = both(&view, &x);
            assert_eq!(p, s, "input {k}");
        }
    }
}
