//! A Cortex-M4 dual-MAC (SMLAD) forward pass, bit-identical to
//! `shared::quant::forward_q::<i16>`: the measured proposal for `agent_core::mlp`
//! (docs/firmware.md, "SMLAD inner loop"; /work/notes/requests.md).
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
//! 22 instructions (24 for unaligned rows), 1.375 (1.5) per MAC.
use shared::quant::{requantize, BlobView, LayerView, QuantError, ACT_MAX, MAX_SHIFT, MAX_WIDTH, ROW_BYTES};
use shared::N_ACTIONS;

/// Activations of one layer input in SMLAD pair order, as 32-bit words.
pub struct Permuted {
    words: [u32; MAX_WIDTH / 2],
    len: usize,
}

impl Permuted {
    pub const fn new() -> Self {
        Permuted { words: [0; MAX_WIDTH / 2], len: 0 }
    }

    /// Loads natural-order activations `x` (at most `MAX_WIDTH`): groups of four
    /// become (x0, x2) (x1, x3); a tail of fewer than four stays in order.
    pub fn load(&mut self, x: &[i16]) {
        let n = x.len().min(MAX_WIDTH);
        let pair = |a: i16, b: i16| (a as u16 as u32) | ((b as u16 as u32) << 16);
        let full = n / 4;
        for (g, q) in x[..full * 4].chunks_exact(4).enumerate() {
            self.words[2 * g] = pair(q[0], q[2]);
            self.words[2 * g + 1] = pair(q[1], q[3]);
        }
        let tail = &x[full * 4..n];
        let t = |i: usize| tail.get(i).copied().unwrap_or(0);
        if !tail.is_empty() {
            self.words[2 * full] = pair(t(0), t(1));
            self.words[2 * full + 1] = pair(t(2), 0);
        }
        self.len = n;
    }
}

impl Default for Permuted {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(target_arch = "arm")]
#[inline(always)]
fn sxtb16(w: u32) -> u32 {
    let r: u32;
    // SAFETY: register-only instruction.
    unsafe { core::arch::asm!("sxtb16 {r}, {w}", r = lateout(reg) r, w = in(reg) w, options(pure, nomem, nostack)) };
    r
}

#[cfg(target_arch = "arm")]
#[inline(always)]
fn sxtb16_ror8(w: u32) -> u32 {
    let r: u32;
    // SAFETY: register-only instruction.
    unsafe { core::arch::asm!("sxtb16 {r}, {w}, ror #8", r = lateout(reg) r, w = in(reg) w, options(pure, nomem, nostack)) };
    r
}

#[cfg(target_arch = "arm")]
#[inline(always)]
fn smlad(a: u32, b: u32, acc: i32) -> i32 {
    let r: i32;
    // SAFETY: register-only instruction (sets only the Q flag, which nothing reads).
    unsafe {
        core::arch::asm!("smlad {r}, {a}, {b}, {acc}", r = lateout(reg) r, a = in(reg) a, b = in(reg) b, acc = in(reg) acc, options(pure, nomem, nostack))
    };
    r
}

/// Portable equivalents (same arithmetic) so the module also builds and is
/// tested off-target.
#[cfg(not(target_arch = "arm"))]
fn sxtb16(w: u32) -> u32 {
    ((w as u8 as i8 as i16 as u16) as u32) | (((w >> 16) as u8 as i8 as i16 as u16 as u32) << 16)
}
#[cfg(not(target_arch = "arm"))]
fn sxtb16_ror8(w: u32) -> u32 {
    sxtb16(w.rotate_right(8))
}
#[cfg(not(target_arch = "arm"))]
fn smlad(a: u32, b: u32, acc: i32) -> i32 {
    let lo = (a as u16 as i16 as i32).wrapping_mul(b as u16 as i16 as i32);
    let hi = ((a >> 16) as u16 as i16 as i32).wrapping_mul((b >> 16) as u16 as i16 as i32);
    acc.wrapping_add(lo).wrapping_add(hi)
}

#[inline(always)]
fn rd_u32(b: &[u8], at: usize) -> u32 {
    match b.get(at..at + 4) {
        Some(s) => u32::from_le_bytes([s[0], s[1], s[2], s[3]]),
        None => 0,
    }
}

/// `acc + sum_c w[c] * x[c]` over the part of `w` after the whole 16-blocks:
/// whole groups of four (same pairing as the loop), then up to three in order.
/// `xw` are the permuted words from the same position.
#[inline(always)]
fn dot_tail(w: &[u8], xw: &[u32], mut acc: i32) -> i32 {
    let mut groups = w.chunks_exact(4);
    let mut xs = xw.chunks_exact(2);
    for (q, xp) in (&mut groups).zip(&mut xs) {
        let ww = u32::from_le_bytes([q[0], q[1], q[2], q[3]]);
        acc = smlad(sxtb16(ww), xp[0], acc);
        acc = smlad(sxtb16_ror8(ww), xp[1], acc);
    }
    let rest = groups.remainder();
    if let Some(xp) = xs.next() {
        // Tail words hold (t0, t1) (t2, 0) in order; missing weights count as 0.
        let b = |k: usize| rest.get(k).map(|v| *v as i8 as i16 as u16 as u32).unwrap_or(0);
        acc = smlad(b(0) | (b(1) << 16), xp[0], acc);
        acc = smlad(b(2), xp[1], acc);
    }
    acc
}

/// Portable form of the 16-MAC loop (same pairing and arithmetic).
#[cfg(not(target_arch = "arm"))]
fn dot16(w: &[u8], xw: &[u32], mut acc: i32) -> i32 {
    for (q, xp) in w.chunks_exact(4).zip(xw.chunks_exact(2)) {
        let ww = u32::from_le_bytes([q[0], q[1], q[2], q[3]]);
        acc = smlad(sxtb16(ww), xp[0], acc);
        acc = smlad(sxtb16_ror8(ww), xp[1], acc);
    }
    acc
}

/// The SMLAD loop over `blocks` blocks of 16 MACs starting at `wp` (int8
/// weights) and `xp` (permuted int16 pairs, word aligned).
#[cfg(target_arch = "arm")]
#[inline(always)]
fn dot16_arm(wp: *const u8, xp: *const u32, blocks: usize, mut acc: i32) -> i32 {
    // SAFETY (for both asm blocks): the caller checked that `wp` has
    // 16 * blocks readable bytes and `xp` 8 * blocks words; `xp` is aligned
    // ([u32]); an unaligned `wp` takes the LDR loop (the Cortex-M4 allows
    // unaligned LDR, not LDM). Only registers and the flags change.
    unsafe {
        let wend = wp.add(blocks * 16);
        if (wp as usize) & 3 == 0 {
            core::arch::asm!(
                "2:",
                "ldm {wp}!, {{r2, r3}}",
                "ldm {xp}!, {{r4, r5, r8, r9}}",
                "sxtb16 {t}, r2",
                "smlad {acc}, {t}, r4, {acc}",
                "sxtb16 {t}, r2, ror #8",
                "smlad {acc}, {t}, r5, {acc}",
                "sxtb16 {t}, r3",
                "smlad {acc}, {t}, r8, {acc}",
                "sxtb16 {t}, r3, ror #8",
                "smlad {acc}, {t}, r9, {acc}",
                "ldm {wp}!, {{r2, r3}}",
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
                wp = inout(reg) wp => _,
                xp = inout(reg) xp => _,
                wend = in(reg) wend,
                acc = inout(reg) acc,
                t = out(reg) _,
                out("r2") _, out("r3") _, out("r4") _, out("r5") _, out("r8") _, out("r9") _,
                options(nostack, readonly)
            );
        } else {
            core::arch::asm!(
                "2:",
                "ldr r2, [{wp}], #4",
                "ldr r3, [{wp}], #4",
                "ldm {xp}!, {{r4, r5, r8, r9}}",
                "sxtb16 {t}, r2",
                "smlad {acc}, {t}, r4, {acc}",
                "sxtb16 {t}, r2, ror #8",
                "smlad {acc}, {t}, r5, {acc}",
                "sxtb16 {t}, r3",
                "smlad {acc}, {t}, r8, {acc}",
                "sxtb16 {t}, r3, ror #8",
                "smlad {acc}, {t}, r9, {acc}",
                "ldr r2, [{wp}], #4",
                "ldr r3, [{wp}], #4",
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
                wp = inout(reg) wp => _,
                xp = inout(reg) xp => _,
                wend = in(reg) wend,
                acc = inout(reg) acc,
                t = out(reg) _,
                out("r2") _, out("r3") _, out("r4") _, out("r5") _, out("r8") _, out("r9") _,
                options(nostack, readonly)
            );
        }
    }
    acc
}

/// `shared::quant::requantize`, with a short exact path for the usual shifts.
///
/// For `shift >= 33` the rounding constant `2^(shift-1)` only touches the high
/// word of the 64-bit product and the low word is shifted out entirely, so
/// `(p + 2^(shift-1)) >> shift == (hi + 2^(shift-33)) >> (shift-32)` with `hi`
/// the high word of `acc * mult` (`SMULL`). `|acc|, mult < 2^31` bound `|hi|` by
/// 2^30 and the constant by 2^29, so the 32-bit add cannot overflow.
#[inline(always)]
fn requant(acc: i32, mult: i32, shift: u32) -> i64 {
    if shift >= 33 && shift <= MAX_SHIFT {
        let hi = ((acc as i64 * mult as i64) >> 32) as i32;
        (hi.wrapping_add(1 << (shift - 33)) >> (shift - 32)) as i64
    } else {
        requantize(acc, mult, shift)
    }
}

/// Raw dot products of `rows` consecutive weight rows of `n_in` int8 (a multiple
/// of 16, rows word aligned) with the permuted input `xp`, into `acc` (one i32 per
/// row, bias not added). The whole row loop is in assembly so the per-row cost is
/// 8 instructions besides the 22-per-16-MACs inner loop.
#[cfg(target_arch = "arm")]
#[inline(never)]
fn rows16_arm(w: &[u8], xp: &[u32], n_in: usize, acc: &mut [i32]) {
    let rows = acc.len();
    if rows == 0 || n_in == 0 || n_in % 16 != 0 || w.len() < rows * n_in || xp.len() * 2 < n_in {
        return;
    }
    if (w.as_ptr() as usize) & 3 != 0 {
        return;
    }
    // SAFETY: reads rows*n_in bytes from w and n_in/2 words from xp per row, and
    // writes `rows` words to acc: all in bounds (checked above); w and xp are
    // word aligned (LDM). The 16 bytes of stack it uses are released before it
    // ends. Only the named registers and the flags change.
    unsafe {
        core::arch::asm!(
            "sub sp, sp, #16",
            "str {xp}, [sp]",
            "str {wend}, [sp, #4]",
            "str {t}, [sp, #8]",
            "3:",
            "ldr {xp}, [sp]",
            "ldr {wend}, [sp, #4]",
            "add {wend}, {wend}, {wp}",
            "movs {acc}, #0",
            "2:",
            "ldm {wp}!, {{r2, r3}}",
            "ldm {xp}!, {{r4, r5, r8, r9}}",
            "sxtb16 {t}, r2",
            "smlad {acc}, {t}, r4, {acc}",
            "sxtb16 {t}, r2, ror #8",
            "smlad {acc}, {t}, r5, {acc}",
            "sxtb16 {t}, r3",
            "smlad {acc}, {t}, r8, {acc}",
            "sxtb16 {t}, r3, ror #8",
            "smlad {acc}, {t}, r9, {acc}",
            "ldm {wp}!, {{r2, r3}}",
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
            "ldr {t}, [sp, #8]",
            "subs {t}, {t}, #1",
            "str {t}, [sp, #8]",
            "bne 3b",
            "add sp, sp, #16",
            wp = inout(reg) w.as_ptr() => _,
            xp = inout(reg) xp.as_ptr() => _,
            wend = inout(reg) n_in => _,
            t = inout(reg) rows => _,
            accp = inout(reg) acc.as_mut_ptr() => _,
            acc = out(reg) _,
            out("r2") _, out("r3") _, out("r4") _, out("r5") _, out("r8") _, out("r9") _,
        );
    }
}

/// Requantises raw row sums `acc` (bias not yet added) into the layer's outputs.
#[inline(always)]
fn finish_rows(layer: &LayerView<'_>, acc: &[i32], out: &mut [i16], logits: &mut [i32; N_ACTIONS]) {
    let recs = layer.rows.chunks_exact(ROW_BYTES);
    if layer.last {
        for ((a, rec), o) in acc.iter().zip(recs).zip(logits.iter_mut()) {
            let (bias, mult, shift) = record(rec);
            *o = requant(bias.wrapping_add(*a), mult, shift).clamp(i32::MIN as i64, i32::MAX as i64) as i32;
        }
    } else {
        for ((a, rec), o) in acc.iter().zip(recs).zip(out.iter_mut()) {
            let (bias, mult, shift) = record(rec);
            *o = requant_hidden(bias.wrapping_add(*a), mult, shift);
        }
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

/// [`requant`] then ReLU and saturation to [0, ACT_MAX], in 32 bits where exact.
#[inline(always)]
fn requant_hidden(acc: i32, mult: i32, shift: u32) -> i16 {
    if shift >= 33 {
        // See `requant`: exact, and the result fits in 32 bits.
        let hi = ((acc as i64 * mult as i64) >> 32) as i32;
        (hi.wrapping_add(1 << (shift - 33)) >> (shift - 32)).clamp(0, ACT_MAX) as i16
    } else {
        requantize(acc, mult, shift).clamp(0, ACT_MAX as i64) as i16
    }
}

/// One layer: the reference's `layer_forward` with the SMLAD dot product.
#[inline(never)]
fn layer(layer: &LayerView<'_>, x: &Permuted, out: &mut [i16], acc: &mut [i32], logits: &mut [i32; N_ACTIONS]) {
    let n_in = layer.inputs;
    if n_in == 0 || x.len < n_in {
        return;
    }
    let blocks = n_in / 16;
    let split = blocks * 16;
    let xw = &x.words[..n_in.div_ceil(4) * 2];
    let (x16, xt) = xw.split_at(blocks * 8);
    #[cfg(target_arch = "arm")]
    if n_in % 16 == 0 && (layer.weights.as_ptr() as usize) & 3 == 0 && layer.outputs <= MAX_WIDTH {
        let acc = &mut acc[..layer.outputs];
        rows16_arm(layer.weights, xw, n_in, acc);
        finish_rows(layer, acc, out, logits);
        return;
    }
    let rows = layer.weights.chunks_exact(n_in).zip(layer.rows.chunks_exact(ROW_BYTES));
    for (r, (w, rec)) in rows.enumerate().take(layer.outputs) {
        let bias = rd_u32(rec, 0) as i32;
        let mult = rd_u32(rec, 4) as i32;
        let shift = (rd_u32(rec, 8) as i32).clamp(0, MAX_SHIFT as i32) as u32;
        let (w16, wt) = w.split_at(split);
        #[cfg(target_arch = "arm")]
        let mut acc = if blocks > 0 { dot16_arm(w16.as_ptr(), x16.as_ptr(), blocks, bias) } else { bias };
        #[cfg(not(target_arch = "arm"))]
        let mut acc = dot16(w16, x16, bias);
        if !wt.is_empty() {
            acc = dot_tail(wt, xt, acc);
        }
        let y = requant(acc, mult, shift);
        if layer.last {
            if let Some(o) = logits.get_mut(r) {
                *o = y.clamp(i32::MIN as i64, i32::MAX as i64) as i32;
            }
        } else if let Some(o) = out.get_mut(r) {
            *o = y.clamp(0, ACT_MAX as i64) as i16;
        }
    }
}

/// Scratch of [`forward`]: the permuted input and one natural-order output buffer.
pub struct Scratch {
    x: Permuted,
    y: [i16; MAX_WIDTH],
    acc: [i32; MAX_WIDTH],
}

impl Scratch {
    pub const fn new() -> Self {
        Scratch { x: Permuted::new(), y: [0; MAX_WIDTH], acc: [0; MAX_WIDTH] }
    }
}

impl Default for Scratch {
    fn default() -> Self {
        Self::new()
    }
}

/// The integer network on `x_q` (input fixed point), same result as
/// `shared::quant::forward_q::<i16>`.
#[inline(never)]
pub fn forward(view: &BlobView<'_>, x_q: &[i16], s: &mut Scratch) -> Result<[i32; N_ACTIONS], QuantError> {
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
