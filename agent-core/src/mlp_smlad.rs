//! The Cortex-M4 dual-MAC (SMLAD) forward pass of the actor, bit-identical to
//! `shared::quant::forward_q::<i16>` (the kernel [`crate::mlp::Mlp::act`] runs elsewhere).
//! Compiled for `target_arch = "arm"` with the `dsp` feature (thumbv7em: the firmware enables
//! it), and in host tests with the portable form of the row loop. Adopted from the firmware
//! work's `firmware/src/smlad.rs` (docs/firmware.md, "SMLAD inner loop"). One of the
//! two modules with `unsafe` (with `mlp::avx2`): three `asm!` blocks, each with its SAFETY argument.
//!
//! Why it is exact: the reference sums `w[c] * x[c]` (int8 x int16 -> int32)
//! with wrapping adds; SMLAD adds two such products to a 32-bit accumulator
//! with the same wrapping (it only sets the Q flag), and addition mod 2^32 is
//! associative and commutative, so any order gives the same bits. The bias,
//! requantisation, ReLU and saturation are the reference's own functions.
//!
//! Layout trick: `SXTB16 t, w` sign-extends bytes 0 and 2 of a weight word into
//! two halfwords, `SXTB16 t, w, ROR #8` bytes 1 and 3. The layer's input vector
//! is therefore copied once per layer in the order (x0, x2, x1, x3, x4, x6, ...)
//! into a word buffer ([`Permuted::load`]); each 4-weight word then pairs with
//! two activation words with no repacking, and the weights stay int8 in the
//! blob's row-major layout (no blob change).
//!
//! Inner loop, 16 MACs: 2 x `LDM` of 2 weight words (unaligned rows: 4 x `LDR`),
//! 2 x `LDM` of 4 activation words, 8 x `SXTB16`, 8 x `SMLAD`, `CMP` + `BNE`:
//! 22 instructions (24 for unaligned rows), 1.375 (1.5) per MAC. The row loop is
//! in the same assembly block (8 instructions per row); requantisation follows
//! for the whole layer. A row length that is not a multiple of 16 (the first
//! layer's 29 inputs) is read as the next multiple of 16: the input is
//! zero-padded, so the extra weights (the next row's first bytes) add 0; the
//! last row, which has no next row, is copied into a padded buffer first.
//!
//! Hidden layers of exactly 64 inputs (the small profile's 64 x 64 layer) take a fused kernel
//! instead ([`hidden64_arm`]): two rows per pass sharing each activation load, fully unrolled,
//! requantised in the same pass: 1.39 instructions per MAC by count, 1.42 measured for the
//! layer in QEMU (docs/quantisation.md, "Speed on the Cortex-M4").
use shared::quant::{
    requantize, BlobView, LayerView, QuantError, ACT_MAX, MAX_SHIFT, MAX_WIDTH, ROW_BYTES,
};
use shared::N_ACTIONS;

/// Activations of one layer input in SMLAD pair order, zero-padded to a
/// multiple of 16, as 32-bit words.
pub struct Permuted {
    words: [u32; MAX_WIDTH / 2],
    len: usize,
}

impl Permuted {
    pub const fn new() -> Self {
        Permuted {
            words: [0; MAX_WIDTH / 2],
            len: 0,
        }
    }

    /// Loads natural-order activations `x` (at most `MAX_WIDTH`): each group of
    /// four becomes the words (x0, x2) (x1, x3); positions past `x.len()` up to
    /// the next multiple of 16 are 0.
    pub fn load(&mut self, x: &[i16]) {
        let n = x.len().min(MAX_WIDTH);
        let padded = n.next_multiple_of(16).min(MAX_WIDTH);
        let at = |i: usize| if i < n { x[i] as u16 as u32 } else { 0 };
        for g in 0..padded / 4 {
            let c = 4 * g;
            self.words[2 * g] = at(c) | (at(c + 2) << 16);
            self.words[2 * g + 1] = at(c + 1) | (at(c + 3) << 16);
        }
        self.len = n;
    }

    /// The padded words (n rounded up to 16, two values per word).
    fn padded_words(&self) -> &[u32] {
        &self.words[..self.len.next_multiple_of(16).min(MAX_WIDTH) / 2]
    }
}

impl Default for Permuted {
    fn default() -> Self {
        Self::new()
    }
}

#[inline(always)]
fn rd_u32(b: &[u8], at: usize) -> u32 {
    match b.get(at..at + 4) {
        Some(s) => u32::from_le_bytes([s[0], s[1], s[2], s[3]]),
        None => 0,
    }
}

/// The row loop in assembly: `rows` rows starting at `w` (`stride` bytes apart),
/// each read as `n_pad` (a multiple of 16) int8 weights, dotted with the permuted
/// words at `x`; one raw i32 per row to `acc`. `$wload` is the weight load for 8
/// bytes (LDM for word-aligned rows, two LDR otherwise).
#[cfg(target_arch = "arm")]
macro_rules! rows_asm {
    ($w:expr, $stride:expr, $n_pad:expr, $rows:expr, $x:expr, $acc:expr, $($wload:literal),+) => {
        core::arch::asm!(
            "sub sp, sp, #16",
            "str {xp}, [sp]",
            "str {wend}, [sp, #4]",
            "str {t}, [sp, #8]",
            "str {acc}, [sp, #12]",
            "3:",
            "ldr {xp}, [sp]",
            "ldr {wend}, [sp, #4]",
            "add {wend}, {wend}, {wp}",
            "movs {acc}, #0",
            "2:",
            $($wload,)+
            "ldm {xp}!, {{r4, r5, r8, r9}}",
            "sxtb16 {t}, r2",
            "smlad {acc}, {t}, r4, {acc}",
            "sxtb16 {t}, r2, ror #8",
            "smlad {acc}, {t}, r5, {acc}",
            "sxtb16 {t}, r3",
            "smlad {acc}, {t}, r8, {acc}",
            "sxtb16 {t}, r3, ror #8",
            "smlad {acc}, {t}, r9, {acc}",
            $($wload,)+
            "ldm {xp}!, {{r4, r5, r8, r9}}",
            "sxtb16 {t}, r2",
            "smlad {acc}, {t}, r4, {acc}",
            "sxtb16 {t}, r2, ror #8",
            "smlad {acc}, {t}, r5, {acc}",
            "sxtb16 {t}, r3",
            "smlad {acc}, {t}, r8, {acc}",
            "sxtb16 {t}, r3, ror #8",
            "smlad {acc}, {t}, r9, {acc}",
            "cmp {wp}, {wend}",
            "bne 2b",
            "str {acc}, [{accp}], #4",
            // Next row: back from n_pad to the stride.
            "ldr {t}, [sp, #12]",
            "sub {wp}, {wp}, {t}",
            "ldr {t}, [sp, #8]",
            "subs {t}, {t}, #1",
            "str {t}, [sp, #8]",
            "bne 3b",
            "add sp, sp, #16",
            wp = inout(reg) $w => _,
            xp = inout(reg) $x => _,
            wend = inout(reg) $n_pad => _,
            t = inout(reg) $rows => _,
            acc = inout(reg) ($n_pad - $stride) => _,
            accp = inout(reg) $acc => _,
            out("r2") _, out("r3") _, out("r4") _, out("r5") _, out("r8") _, out("r9") _,
        )
    };
}

/// Raw dot products (no bias) of the layer's `acc.len()` rows of `n_in` int8
/// weights with the permuted, zero-padded input `xw`.
#[cfg(target_arch = "arm")]
fn rows_dot(w: &[u8], n_in: usize, xw: &[u32], acc: &mut [i32]) {
    let rows = acc.len();
    let n_pad = n_in.next_multiple_of(16);
    if rows == 0 || n_in == 0 || w.len() < rows * n_in || xw.len() * 2 < n_pad {
        return;
    }
    // Rows whose padded read stays inside `w`.
    let direct = if n_pad == n_in {
        rows
    } else if w.len() < n_pad {
        0
    } else {
        ((w.len() - n_pad) / n_in + 1).min(rows)
    };
    let aligned = n_pad == n_in && (w.as_ptr() as usize) & 3 == 0;
    if direct > 0 {
        // SAFETY: each of the `direct` rows reads n_pad bytes at w + r * n_in,
        // inside `w` (by the choice of `direct`), and n_pad / 2 words of `xw`
        // (checked); the LDM variant only runs on word-aligned rows (the
        // Cortex-M4 allows unaligned LDR, not LDM); `acc` has `direct` words.
        // The 16 bytes of stack are released before the block ends.
        unsafe {
            if aligned {
                rows_asm!(
                    w.as_ptr(),
                    n_in,
                    n_pad,
                    direct,
                    xw.as_ptr(),
                    acc.as_mut_ptr(),
                    "ldm {wp}!, {{r2, r3}}"
                );
            } else {
                rows_asm!(
                    w.as_ptr(),
                    n_in,
                    n_pad,
                    direct,
                    xw.as_ptr(),
                    acc.as_mut_ptr(),
                    "ldr r2, [{wp}], #4",
                    "ldr r3, [{wp}], #4"
                );
            }
        }
    }
    // The last rows (at most one for n_in >= 16): copy into a padded buffer.
    for r in direct..rows {
        let mut row = [0u8; MAX_WIDTH];
        row[..n_in].copy_from_slice(&w[r * n_in..(r + 1) * n_in]);
        rows_dot(&row[..n_pad], n_pad, xw, &mut acc[r..r + 1]);
    }
}

/// Portable form of [`rows_dot`] (same pairing and wrapping arithmetic).
#[cfg(not(target_arch = "arm"))]
fn rows_dot(w: &[u8], n_in: usize, xw: &[u32], acc: &mut [i32]) {
    fn sxtb16(w: u32) -> u32 {
        (w as u8 as i8 as i16 as u16 as u32) | (((w >> 16) as u8 as i8 as i16 as u16 as u32) << 16)
    }
    fn smlad(a: u32, b: u32, acc: i32) -> i32 {
        let lo = (a as u16 as i16 as i32).wrapping_mul(b as u16 as i16 as i32);
        let hi = ((a >> 16) as u16 as i16 as i32).wrapping_mul((b >> 16) as u16 as i16 as i32);
        acc.wrapping_add(lo).wrapping_add(hi)
    }
    if n_in == 0 {
        return;
    }
    for (row, a) in w.chunks_exact(n_in).zip(acc.iter_mut()) {
        let mut s = 0i32;
        for (g, xp) in xw.chunks_exact(2).enumerate() {
            let b = |k: usize| row.get(4 * g + k).copied().unwrap_or(0) as u32;
            let ww = b(0) | (b(1) << 8) | (b(2) << 16) | (b(3) << 24);
            s = smlad(sxtb16(ww), xp[0], s);
            s = smlad(sxtb16(ww.rotate_right(8)), xp[1], s);
        }
        *a = s;
    }
}

/// `shared::quant::requantize`, with a short exact path for the usual shifts.
///
/// For `shift >= 33` the rounding constant `2^(shift-1)` only touches the high
/// word of the 64-bit product and the low word is shifted out entirely, so
/// `(p + 2^(shift-1)) >> shift == (hi + 2^(shift-33)) >> (shift-32)` with `hi`
/// the high word of `acc * mult` (`SMULL`). `|acc|, mult < 2^31` bound `|hi|` by
/// 2^30 and the constant by 2^29, so the 32-bit add cannot overflow.
#[inline(always)]
fn requant32(acc: i32, mult: i32, shift: u32) -> Option<i32> {
    if (33..=MAX_SHIFT).contains(&shift) {
        let hi = ((acc as i64 * mult as i64) >> 32) as i32;
        Some(hi.wrapping_add(1 << (shift - 33)) >> (shift - 32))
    } else {
        None
    }
}

/// A row record: bias, multiplier, shift (clamped to 0..=MAX_SHIFT as the reference does).
#[inline(always)]
fn record(rec: &[u8]) -> (i32, i32, u32) {
    let bias = rd_u32(rec, 0) as i32;
    let mult = rd_u32(rec, 4) as i32;
    let shift = (rd_u32(rec, 8) as i32).clamp(0, MAX_SHIFT as i32) as u32;
    (bias, mult, shift)
}

/// Requantises raw row sums `acc` (bias not yet added: addition mod 2^32 commutes)
/// into the layer's outputs, as the reference's `layer_forward`.
/// `acc` holds the sums of rows `from..`; earlier rows are already done.
#[inline(always)]
fn finish_rows(
    layer: &LayerView<'_>,
    from: usize,
    acc: &[i32],
    out: &mut [i16],
    logits: &mut [i32; N_ACTIONS],
) {
    let rows = layer.rows.get(from * ROW_BYTES..).unwrap_or(&[]);
    let recs = rows.chunks_exact(ROW_BYTES);
    if layer.last {
        let logits = logits.get_mut(from..).unwrap_or(&mut []);
        for ((a, rec), o) in acc.iter().zip(recs).zip(logits.iter_mut()) {
            let (bias, mult, shift) = record(rec);
            let v = bias.wrapping_add(*a);
            *o = match requant32(v, mult, shift) {
                Some(y) => y,
                None => requantize(v, mult, shift).clamp(i32::MIN as i64, i32::MAX as i64) as i32,
            };
        }
    } else {
        let out = out.get_mut(from..).unwrap_or(&mut []);
        let n = acc.len().min(out.len()).min(rows.len() / ROW_BYTES);
        let mut r = 0;
        while r < n {
            #[cfg(target_arch = "arm")]
            {
                r += requant_hidden_arm(
                    &acc[r..n],
                    &rows[r * ROW_BYTES..n * ROW_BYTES],
                    &mut out[r..n],
                );
                if r == n {
                    break;
                }
            }
            // A row the fast path does not take (shift outside 33..=62).
            let (bias, mult, shift) = record(&rows[r * ROW_BYTES..(r + 1) * ROW_BYTES]);
            let v = bias.wrapping_add(acc[r]);
            out[r] = match requant32(v, mult, shift) {
                Some(y) => y.clamp(0, ACT_MAX) as i16,
                None => requantize(v, mult, shift).clamp(0, ACT_MAX as i64) as i16,
            };
            r += 1;
        }
    }
}

/// `USAT #14` saturates to [0, 2^14 - 1], which must be [0, ACT_MAX].
const _: () = assert!(ACT_MAX == (1 << 14) - 1);

/// The hidden-layer requantisation of [`finish_rows`] in assembly (17
/// instructions a row): bias add, `SMULL`, the exact 32-bit rounding shift of
/// [`requant32`], `USAT #14` for ReLU + saturation to ACT_MAX. Stops before the
/// first row whose shift is outside 33..=62 and returns the rows done.
#[cfg(target_arch = "arm")]
fn requant_hidden_arm(acc: &[i32], recs: &[u8], out: &mut [i16]) -> usize {
    let n = acc.len().min(out.len()).min(recs.len() / ROW_BYTES);
    if n == 0 {
        return 0;
    }
    let left: usize;
    // SAFETY: reads n words of acc and n 12-byte records of recs (unaligned LDR is
    // allowed on the Cortex-M4), writes n halfwords of out: all in bounds (n is the
    // minimum of the three lengths). Only registers and flags change otherwise.
    unsafe {
        core::arch::asm!(
            "2:",
            "ldr {a}, [{accp}], #4",
            "ldr {b}, [{recp}]",
            "ldr {m}, [{recp}, #4]",
            "ldr {s}, [{recp}, #8]",
            "sub {s}, {s}, #33",
            "cmp {s}, #29",
            "bhi 3f",
            "add {a}, {a}, {b}",
            "smull {lo}, {a}, {a}, {m}",
            "movs {m}, #1",
            "lsl {m}, {m}, {s}",
            "add {a}, {a}, {m}",
            "add {s}, {s}, #1",
            "asr {a}, {a}, {s}",
            "usat {a}, #14, {a}",
            "strh {a}, [{outp}], #2",
            "add {recp}, {recp}, #12",
            "subs {n}, {n}, #1",
            "bne 2b",
            "3:",
            accp = inout(reg) acc.as_ptr() => _,
            recp = inout(reg) recs.as_ptr() => _,
            outp = inout(reg) out.as_mut_ptr() => _,
            n = inout(reg) n => left,
            a = out(reg) _,
            b = out(reg) _,
            m = out(reg) _,
            s = out(reg) _,
            lo = out(reg) _,
            options(nostack)
        );
    }
    n - left
}

/// Width of the rows [`hidden64_arm`] takes: the small profile's hidden layers.
#[cfg(target_arch = "arm")]
const FUSED_WIDTH: usize = 64;

/// A hidden layer of exactly [`FUSED_WIDTH`] inputs, two rows per pass, requantised in the
/// same pass; returns the rows done (even; fewer than `out.len()` when a row's shift is
/// outside 33..=62 or a precondition fails: [`layer`] finishes the rest the general way).
///
/// Per row pair (128 MACs): 8 groups of 19 instructions, each sharing one `LDM` of four
/// activation words between the rows (row A's two weight words by `LDM`, row B's by `LDRD`
/// 56 bytes further), 8 `SXTB16`, 8 `SMLAD`; the accumulators start at the biases (addition
/// mod 2^32 commutes). Fully unrolled for 64 inputs (no inner loop compare). Then per row
/// `SMMUL` (the high word of `acc * mult`), the shift check, and the exact rounding shift of
/// [`requant32`] as `((hi >> (s - 33)) + 1) >> 1` (`floor((hi + 2^(j-1)) / 2^j) ==
/// floor((floor(hi / 2^(j-1)) + 1) / 2)` for `j = s - 32 >= 1`), the last halving folded into
/// `USAT #14, ASR #1` (ReLU + saturation to ACT_MAX); 26 instructions a pair. 178 / 128 =
/// 1.39 instructions per MAC (the general path: 116 / 64 = 1.81 a row).
#[cfg(target_arch = "arm")]
fn hidden64_arm(w: &[u8], recs: &[u8], xw: &[u32], out: &mut [i16]) -> usize {
    let pairs = out
        .len()
        .min(w.len() / FUSED_WIDTH)
        .min(recs.len() / ROW_BYTES)
        / 2;
    if pairs == 0
        || xw.len() < FUSED_WIDTH / 2
        || (w.as_ptr() as usize) & 3 != 0
        || (recs.as_ptr() as usize) & 3 != 0
    {
        return 0;
    }
    let out_end: *mut i16;
    // SAFETY: reads 2 * pairs rows of 64 bytes from `w` (the row-B `LDRD` at
    // wp + 56 after row A's 8-byte `LDM` stays inside row B), 32 words of `xw`,
    // 2 * pairs records of `recs` (all checked above), writes 2 * pairs halfwords of
    // `out`; `LDM`/`LDRD` only on word-aligned addresses (weights and records
    // checked, `xw` is a u32 slice, sp is word aligned). The 8 bytes pushed are
    // popped before the block ends; only registers and flags change otherwise.
    unsafe {
        core::arch::asm!(
            // [sp] = outp, [sp + 4] = end of the weights of the pairs.
            "push {{r2, r3}}",
            "3:",
            "ldr r10, [lr], #24",
            "ldr r11, [lr, #-12]",
            "ldm r1!, {{r4, r5, r8, r9}}",
            "ldm r0!, {{r2, r3}}",
            "sxtb16 r12, r2",
            "smlad r10, r12, r4, r10",
            "sxtb16 r2, r2, ror #8",
            "smlad r10, r2, r5, r10",
            "sxtb16 r12, r3",
            "smlad r10, r12, r8, r10",
            "sxtb16 r3, r3, ror #8",
            "smlad r10, r3, r9, r10",
            "ldrd r2, r3, [r0, #56]",
            "sxtb16 r12, r2",
            "smlad r11, r12, r4, r11",
            "sxtb16 r2, r2, ror #8",
            "smlad r11, r2, r5, r11",
            "sxtb16 r12, r3",
            "smlad r11, r12, r8, r11",
            "sxtb16 r3, r3, ror #8",
            "smlad r11, r3, r9, r11",
            "ldm r1!, {{r4, r5, r8, r9}}",
            "ldm r0!, {{r2, r3}}",
            "sxtb16 r12, r2",
            "smlad r10, r12, r4, r10",
            "sxtb16 r2, r2, ror #8",
            "smlad r10, r2, r5, r10",
            "sxtb16 r12, r3",
            "smlad r10, r12, r8, r10",
            "sxtb16 r3, r3, ror #8",
            "smlad r10, r3, r9, r10",
            "ldrd r2, r3, [r0, #56]",
            "sxtb16 r12, r2",
            "smlad r11, r12, r4, r11",
            "sxtb16 r2, r2, ror #8",
            "smlad r11, r2, r5, r11",
            "sxtb16 r12, r3",
            "smlad r11, r12, r8, r11",
            "sxtb16 r3, r3, ror #8",
            "smlad r11, r3, r9, r11",
            "ldm r1!, {{r4, r5, r8, r9}}",
            "ldm r0!, {{r2, r3}}",
            "sxtb16 r12, r2",
            "smlad r10, r12, r4, r10",
            "sxtb16 r2, r2, ror #8",
            "smlad r10, r2, r5, r10",
            "sxtb16 r12, r3",
            "smlad r10, r12, r8, r10",
            "sxtb16 r3, r3, ror #8",
            "smlad r10, r3, r9, r10",
            "ldrd r2, r3, [r0, #56]",
            "sxtb16 r12, r2",
            "smlad r11, r12, r4, r11",
            "sxtb16 r2, r2, ror #8",
            "smlad r11, r2, r5, r11",
            "sxtb16 r12, r3",
            "smlad r11, r12, r8, r11",
            "sxtb16 r3, r3, ror #8",
            "smlad r11, r3, r9, r11",
            "ldm r1!, {{r4, r5, r8, r9}}",
            "ldm r0!, {{r2, r3}}",
            "sxtb16 r12, r2",
            "smlad r10, r12, r4, r10",
            "sxtb16 r2, r2, ror #8",
            "smlad r10, r2, r5, r10",
            "sxtb16 r12, r3",
            "smlad r10, r12, r8, r10",
            "sxtb16 r3, r3, ror #8",
            "smlad r10, r3, r9, r10",
            "ldrd r2, r3, [r0, #56]",
            "sxtb16 r12, r2",
            "smlad r11, r12, r4, r11",
            "sxtb16 r2, r2, ror #8",
            "smlad r11, r2, r5, r11",
            "sxtb16 r12, r3",
            "smlad r11, r12, r8, r11",
            "sxtb16 r3, r3, ror #8",
            "smlad r11, r3, r9, r11",
            "ldm r1!, {{r4, r5, r8, r9}}",
            "ldm r0!, {{r2, r3}}",
            "sxtb16 r12, r2",
            "smlad r10, r12, r4, r10",
            "sxtb16 r2, r2, ror #8",
            "smlad r10, r2, r5, r10",
            "sxtb16 r12, r3",
            "smlad r10, r12, r8, r10",
            "sxtb16 r3, r3, ror #8",
            "smlad r10, r3, r9, r10",
            "ldrd r2, r3, [r0, #56]",
            "sxtb16 r12, r2",
            "smlad r11, r12, r4, r11",
            "sxtb16 r2, r2, ror #8",
            "smlad r11, r2, r5, r11",
            "sxtb16 r12, r3",
            "smlad r11, r12, r8, r11",
            "sxtb16 r3, r3, ror #8",
            "smlad r11, r3, r9, r11",
            "ldm r1!, {{r4, r5, r8, r9}}",
            "ldm r0!, {{r2, r3}}",
            "sxtb16 r12, r2",
            "smlad r10, r12, r4, r10",
            "sxtb16 r2, r2, ror #8",
            "smlad r10, r2, r5, r10",
            "sxtb16 r12, r3",
            "smlad r10, r12, r8, r10",
            "sxtb16 r3, r3, ror #8",
            "smlad r10, r3, r9, r10",
            "ldrd r2, r3, [r0, #56]",
            "sxtb16 r12, r2",
            "smlad r11, r12, r4, r11",
            "sxtb16 r2, r2, ror #8",
            "smlad r11, r2, r5, r11",
            "sxtb16 r12, r3",
            "smlad r11, r12, r8, r11",
            "sxtb16 r3, r3, ror #8",
            "smlad r11, r3, r9, r11",
            "ldm r1!, {{r4, r5, r8, r9}}",
            "ldm r0!, {{r2, r3}}",
            "sxtb16 r12, r2",
            "smlad r10, r12, r4, r10",
            "sxtb16 r2, r2, ror #8",
            "smlad r10, r2, r5, r10",
            "sxtb16 r12, r3",
            "smlad r10, r12, r8, r10",
            "sxtb16 r3, r3, ror #8",
            "smlad r10, r3, r9, r10",
            "ldrd r2, r3, [r0, #56]",
            "sxtb16 r12, r2",
            "smlad r11, r12, r4, r11",
            "sxtb16 r2, r2, ror #8",
            "smlad r11, r2, r5, r11",
            "sxtb16 r12, r3",
            "smlad r11, r12, r8, r11",
            "sxtb16 r3, r3, ror #8",
            "smlad r11, r3, r9, r11",
            "ldm r1!, {{r4, r5, r8, r9}}",
            "ldm r0!, {{r2, r3}}",
            "sxtb16 r12, r2",
            "smlad r10, r12, r4, r10",
            "sxtb16 r2, r2, ror #8",
            "smlad r10, r2, r5, r10",
            "sxtb16 r12, r3",
            "smlad r10, r12, r8, r10",
            "sxtb16 r3, r3, ror #8",
            "smlad r10, r3, r9, r10",
            "ldrd r2, r3, [r0, #56]",
            "sxtb16 r12, r2",
            "smlad r11, r12, r4, r11",
            "sxtb16 r2, r2, ror #8",
            "smlad r11, r2, r5, r11",
            "sxtb16 r12, r3",
            "smlad r11, r12, r8, r11",
            "sxtb16 r3, r3, ror #8",
            "smlad r11, r3, r9, r11",
            "ldrd r4, r5, [lr, #-20]",
            "ldrd r8, r9, [lr, #-8]",
            "smmul r10, r10, r4",
            "smmul r11, r11, r8",
            "sub r5, r5, #33",
            "sub r9, r9, #33",
            "cmp r5, #29",
            "bhi 4f",
            "cmp r9, #29",
            "bhi 4f",
            "asr r10, r10, r5",
            "asr r11, r11, r9",
            "add r10, r10, #1",
            "add r11, r11, #1",
            "usat r10, #14, r10, asr #1",
            "usat r11, #14, r11, asr #1",
            "ldm sp, {{r2, r3}}",
            "strh r10, [r2], #2",
            "strh r11, [r2], #2",
            "str r2, [sp]",
            "add r0, r0, #64",
            "sub r1, r1, #128",
            "cmp r0, r3",
            "bne 3b",
            "4:",
            "ldr r2, [sp]",
            "add sp, sp, #8",
            inout("r0") w.as_ptr() => _,
            inout("r1") xw.as_ptr() => _,
            inout("r2") out.as_mut_ptr() => out_end,
            inout("r3") w.as_ptr().add(pairs * 2 * FUSED_WIDTH) => _,
            inout("lr") recs.as_ptr() => _,
            out("r4") _, out("r5") _, out("r8") _, out("r9") _,
            out("r10") _, out("r11") _, out("r12") _,
        );
        out_end.offset_from(out.as_ptr()) as usize
    }
}

/// One layer: the reference's `layer_forward` with the SMLAD row loop.
#[inline(never)]
fn layer(
    layer: &LayerView<'_>,
    x: &Permuted,
    out: &mut [i16],
    acc: &mut [i32],
    logits: &mut [i32; N_ACTIONS],
) {
    let rows = layer.outputs.min(acc.len());
    if layer.inputs == 0 || x.len < layer.inputs || layer.rows.len() < rows * ROW_BYTES {
        return;
    }
    let xw = x.padded_words();
    let n_out = rows.min(out.len());
    let done = fused_rows(layer, xw, &mut out[..n_out]);
    rows_dot(
        layer.weights.get(done * layer.inputs..).unwrap_or(&[]),
        layer.inputs,
        xw,
        &mut acc[done..rows],
    );
    finish_rows(layer, done, &acc[done..rows], out, logits);
}

/// Rows of `layer` the fused kernel has finished into `out` (0 where it does not apply).
#[inline(always)]
fn fused_rows(layer: &LayerView<'_>, xw: &[u32], out: &mut [i16]) -> usize {
    #[cfg(target_arch = "arm")]
    if !layer.last && layer.inputs == FUSED_WIDTH {
        return hidden64_arm(layer.weights, layer.rows, xw, out);
    }
    let _ = (layer, xw, out);
    0
}

/// Scratch of [`forward`]: the permuted input, one output buffer, the row sums.
pub struct Scratch {
    x: Permuted,
    y: [i16; MAX_WIDTH],
    acc: [i32; MAX_WIDTH],
}

impl Scratch {
    pub const fn new() -> Self {
        Scratch {
            x: Permuted::new(),
            y: [0; MAX_WIDTH],
            acc: [0; MAX_WIDTH],
        }
    }
}

impl Default for Scratch {
    fn default() -> Self {
        Self::new()
    }
}

/// The integer network on `x_q` (input fixed point): the same logits as
/// `shared::quant::forward_q::<i16>`.
#[inline(never)]
pub fn forward(
    view: &BlobView<'_>,
    x_q: &[i16],
    s: &mut Scratch,
) -> Result<[i32; N_ACTIONS], QuantError> {
    let mut logits = [0i32; N_ACTIONS];
    s.x.load(&x_q[..view.inputs().min(x_q.len())]);
    for l in 0..view.shapes().len() {
        let lv = view.layer(l).ok_or(QuantError::BadMagic)?;
        layer(&lv, &s.x, &mut s.y, &mut s.acc, &mut logits);
        if !lv.last {
            s.x.load(&s.y[..lv.outputs]);
        }
    }
    Ok(logits)
}

/// Runs layer `l` alone on the scratch's current input (the bench's inner-loop figure).
pub fn layer_only(l: &LayerView<'_>, s: &mut Scratch) {
    let mut logits = [0i32; N_ACTIONS];
    layer(l, &s.x, &mut s.y, &mut s.acc, &mut logits);
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::quant::{forward_q, quantize_into, FloatLayer};

    /// The fused 64-wide kernel's requantisation (`SMMUL`, `ASR` by s - 33, add 1,
    /// `USAT #14, ASR #1`; the assembly itself runs only in QEMU) is the reference's
    /// `requantize` + ReLU + saturation for every shift it accepts, edge values included.
    #[test]
    fn fused_rounding_equals_requantize() {
        let mut seed = 0x9e37_79b9u32;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            seed
        };
        let edges = [i32::MIN, i32::MIN + 1, -1, 0, 1, i32::MAX - 1, i32::MAX];
        for i in 0..200_000u32 {
            let (acc, mult) = if i < 49 {
                (edges[(i % 7) as usize], edges[(i / 7) as usize])
            } else {
                (next() as i32, next() as i32 >> (next() % 8))
            };
            let shift = 33 + next() % 30;
            let hi = ((acc as i64 * mult as i64) >> 32) as i32;
            let fused = (((hi >> (shift - 33)) + 1) >> 1).clamp(0, ACT_MAX);
            let want = requantize(acc, mult, shift).clamp(0, ACT_MAX as i64);
            assert_eq!(fused as i64, want, "acc {acc} mult {mult} shift {shift}");
        }
    }

    /// The pairing, padding, last-row copy and requantisation agree with the reference (the
    /// portable row loop on the host; the QEMU test checks the assembly).
    #[test]
    fn matches_forward_q_bit_for_bit() {
        let mut seed = 0x1234_5678u32;
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            (seed % 2001) as f32 / 1000.0 - 1.0
        };
        for (inputs, h) in [(29usize, 64usize), (29, 33), (20, 16), (64, 40)] {
            let w0: [f32; 64 * 64] = core::array::from_fn(|_| rnd() * 0.3);
            let w1: [f32; 64 * 64] = core::array::from_fn(|_| rnd() * 0.2);
            let w2: [f32; 64 * N_ACTIONS] = core::array::from_fn(|_| rnd() * 0.2);
            let b: [f32; 64] = core::array::from_fn(|_| rnd() * 0.1);
            let layers = [
                FloatLayer {
                    inputs,
                    outputs: h,
                    weights: &w0[..inputs * h],
                    bias: &b[..h],
                },
                FloatLayer {
                    inputs: h,
                    outputs: h,
                    weights: &w1[..h * h],
                    bias: &b[..h],
                },
                FloatLayer {
                    inputs: h,
                    outputs: N_ACTIONS,
                    weights: &w2[..h * N_ACTIONS],
                    bias: &b[..N_ACTIONS],
                },
            ];
            let mut blob = [0u8; 16384];
            let info = quantize_into(&layers, &[], &mut blob).unwrap();
            let view = BlobView::parse(&blob[..info.blob_len]).unwrap();
            let mut s = Scratch::new();
            let (mut a, mut bb) = ([0i16; MAX_WIDTH], [0i16; MAX_WIDTH]);
            for _ in 0..20 {
                let x: [i16; 64] = core::array::from_fn(|_| (rnd() * 8000.0) as i16);
                let want = forward_q(&view, &x[..inputs], &mut a, &mut bb).unwrap();
                assert_eq!(forward(&view, &x[..inputs], &mut s).unwrap(), want);
            }
        }
    }
}
