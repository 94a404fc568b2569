//! `f32` minimum, maximum, square root, floor and rounding with the results of the library calls
//! they replace, in fewer instructions on the Cortex-M4F.
//!
//! - [`min`] / [`max`]: `f32::min` / `f32::max` are IEEE 754-2008 minNum / maxNum; without a
//!   VMINNM (ARMv8) the thumbv7em build calls compiler_builtins' `fminf` / `fmaxf` for each. These
//!   are that function's body (libm's `generic::fmin` / `fmax`: `if y.is_nan() || x < y { x }
//!   else { y }`, and `if x.is_nan() || x < y { y } else { x }`), inlined: the same result for
//!   every pair of inputs, NaN, infinities and signed zeros included, on every target. (The host's
//!   own `f32::min` may pick either zero of a `-0.0` / `+0.0` tie; on a tie these pick `y` (`min`)
//!   and `x` (`max`), as the image does.)
//! - [`sqrt`]: `libm::sqrtf` is correctly rounded (IEEE 754), in software; the FPU's `VSQRT.F32`
//!   is the same correctly rounded operation in one instruction, used where the build has the
//!   hard-float ABI (and with it the FPU) on ARM. A negative input gives the default NaN either way
//!   (libm computes `(x - x) / (x - x)` on the same FPU).
//! - [`floor`] / [`round`]: `libm::floorf` / `libm::roundf` work on the bit pattern in software.
//!   For `|x| < 2^23` (below that every `f32` with a fraction lies) the truncation `x as i32` is
//!   exact (VCVT, toward zero), and so is the fraction `x - trunc(x)`; from those the floor and the
//!   round-half-away-from-zero follow with one comparison. Zero, NaN, infinities and `|x| >= 2^23`
//!   (already integers) are returned as they are, as libm does, and the result carries the sign of
//!   `x` (`floor(-0.0)` and `round(-0.3)` are `-0.0`): bit-identical to libm for every input.

/// `x.min(y)`, inlined (see the module doc): `x` if `x < y` or `y` is NaN, else `y`.
#[inline(always)]
pub fn min(x: f32, y: f32) -> f32 {
    if y.is_nan() || x < y {
        x
    } else {
        y
    }
}

/// `x.max(y)`, inlined (see the module doc): `y` if `x < y` or `x` is NaN, else `x`.
#[inline(always)]
pub fn max(x: f32, y: f32) -> f32 {
    if x.is_nan() || x < y {
        y
    } else {
        x
    }
}

/// `libm::sqrtf(x)`: `VSQRT.F32` on the Cortex-M4F (and any ARM hard-float build).
#[cfg(all(target_arch = "arm", target_abi = "eabihf"))]
#[inline(always)]
#[allow(unsafe_code)]
pub fn sqrt(x: f32) -> f32 {
    let r: u32;
    // SAFETY: FPU instructions on registers and a 4-byte push: `s15` is saved and restored
    // around its use (Rust's `sreg` operands need the `vfp2` feature, which includes double
    // precision the Cortex-M4F lacks, so the value travels in a core register). No memory
    // besides that stack word is touched, and VSQRT writes only FPSCR's cumulative exception
    // bits, which the compiler does not rely on. The hard-float ABI guarantees the FPU exists
    // and is enabled before Rust code runs.
    unsafe {
        core::arch::asm!(
            "vpush {{s15}}",
            "vmov s15, {x}",
            "vsqrt.f32 s15, s15",
            "vmov {r}, s15",
            "vpop {{s15}}",
            x = in(reg) x.to_bits(),
            r = lateout(reg) r,
            options(pure, nomem, preserves_flags)
        );
    }
    f32::from_bits(r)
}

/// `libm::sqrtf(x)`.
#[cfg(not(all(target_arch = "arm", target_abi = "eabihf")))]
#[inline(always)]
pub fn sqrt(x: f32) -> f32 {
    libm::sqrtf(x)
}

/// Smallest `f32` with no fraction bits: 2^23.
const NO_FRACTION: f32 = 8_388_608.0;

/// `r` with the sign bit of `x`.
#[inline(always)]
fn with_sign_of(r: f32, x: f32) -> f32 {
    f32::from_bits((r.to_bits() & 0x7fff_ffff) | (x.to_bits() & 0x8000_0000))
}

/// `libm::floorf(x)`, bit for bit (see the module doc).
#[inline(always)]
pub fn floor(x: f32) -> f32 {
    // False for NaN too.
    if x.abs() < NO_FRACTION && x != 0.0 {
        let t = (x as i32) as f32;
        with_sign_of(if t > x { t - 1.0 } else { t }, x)
    } else {
        x
    }
}

/// `libm::roundf(x)` (half away from zero), bit for bit (see the module doc).
#[inline(always)]
pub fn round(x: f32) -> f32 {
    // False for NaN too.
    if x.abs() < NO_FRACTION && x != 0.0 {
        let t = (x as i32) as f32;
        let d = x - t;
        let r = if d >= 0.5 {
            t + 1.0
        } else if d <= -0.5 {
            t - 1.0
        } else {
            t
        };
        with_sign_of(r, x)
    } else {
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn same(a: f32, b: f32) -> bool {
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    #[test]
    fn agree_with_std_and_libm() {
        let v = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.3,
            1e-40,
            -1e-40,
            3.5,
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            f32::MIN_POSITIVE,
        ];
        for &x in &v {
            for &y in &v {
                // Ties of the two zeros are the only choice std leaves open.
                if x == 0.0 && y == 0.0 {
                    assert!(same(min(x, y), y) && same(max(x, y), x));
                    continue;
                }
                assert!(same(min(x, y), x.min(y)), "min({x}, {y})");
                assert!(same(max(x, y), x.max(y)), "max({x}, {y})");
            }
            assert!(same(sqrt(x), libm::sqrtf(x)), "sqrt({x})");
            assert!(same(floor(x), libm::floorf(x)), "floor({x})");
            assert!(same(round(x), libm::roundf(x)), "round({x})");
        }
        for i in -40_000..40_000 {
            // Quarters, halves and their neighbours around every integer up to 10,000.
            let base = i as f32 * 0.25;
            for x in [
                base,
                f32::from_bits(base.to_bits() + 1),
                f32::from_bits(base.to_bits().wrapping_sub(1)),
            ] {
                assert!(same(floor(x), libm::floorf(x)), "floor({x})");
                assert!(same(round(x), libm::roundf(x)), "round({x})");
            }
        }
        for x in [
            0.49999997f32,
            -0.49999997,
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            8_388_607.5,
            -8_388_607.5,
            8_388_608.0,
        ] {
            assert!(same(floor(x), libm::floorf(x)), "floor({x})");
            assert!(same(round(x), libm::roundf(x)), "round({x})");
        }
        let mut s = 0x1234_5678u32;
        for _ in 0..10_000 {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            let x = f32::from_bits(s & 0x7fff_ffff);
            assert!(same(sqrt(x), libm::sqrtf(x)), "sqrt({x})");
            let y = f32::from_bits(s);
            assert!(same(floor(y), libm::floorf(y)), "floor({y})");
            assert!(same(round(y), libm::roundf(y)), "round({y})");
        }
    }
}
