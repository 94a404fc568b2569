//! Instruction counting.
//!
//! Cortex-M4 under QEMU `-icount shift=0`: QEMU's virtual clock advances
//! exactly 1 ns per executed guest instruction, and the mps2-an386's SysTick,
//! clocked from the 25 MHz system clock (`CLKSOURCE = 1`), ticks once per 40 ns
//! of virtual time, i.e. once per 40 instructions. Reading the counter is an I/O
//! access, which QEMU makes exact under icount. So `ticks * 40` counts
//! instructions with a resolution of 40 per reading; sums over many steps are
//! far finer. [`calibrate`] measures the factor on a loop of known length at boot,
//! so a QEMU that clocks SysTick differently is caught instead of silently
//! scaling the figures (on real hardware the same counter gives cycles).
//!
//! RISC-V: the `minstret` CSR counts retired instructions exactly.

/// Instructions in the calibration loop ([`time_known_loop`] of this many / 2 iterations).
pub const CAL_INSTR: u32 = 2_000_000;

#[cfg(target_arch = "arm")]
mod systick {
    //! SysTick registers (Armv7-M ARM, B3.3).
    pub const CSR: *mut u32 = 0xE000_E010 as *mut u32;
    pub const RVR: *mut u32 = 0xE000_E014 as *mut u32;
    pub const CVR: *mut u32 = 0xE000_E018 as *mut u32;
    /// SysTick is a 24-bit down counter.
    pub const MASK: u32 = 0x00FF_FFFF;
}

/// Starts the counter (SysTick free running from the processor clock, no interrupt).
#[cfg(target_arch = "arm")]
pub fn start() {
    // SAFETY: SysTick is a core peripheral of every Cortex-M4; this image is its only user.
    unsafe {
        core::ptr::write_volatile(systick::CSR, 0);
        core::ptr::write_volatile(systick::RVR, systick::MASK);
        core::ptr::write_volatile(systick::CVR, 0);
        // ENABLE | CLKSOURCE (processor clock)
        core::ptr::write_volatile(systick::CSR, 0b101);
    }
}

/// Raw counter value.
#[cfg(target_arch = "arm")]
#[inline(always)]
pub fn now() -> u32 {
    // SAFETY: read of a core peripheral register.
    unsafe { core::ptr::read_volatile(systick::CVR) }
}

/// Ticks from `earlier` to `later` (values of [`now`]); valid below 2^24 ticks
/// (~671 M instructions).
#[cfg(target_arch = "arm")]
#[inline(always)]
pub fn ticks_between(earlier: u32, later: u32) -> u32 {
    earlier.wrapping_sub(later) & systick::MASK
}

/// A loop of exactly `2 * n` instructions (`subs`; `bne`), timed in ticks.
#[cfg(target_arch = "arm")]
#[inline(never)]
pub fn time_known_loop(n: u32) -> u32 {
    let t0 = now();
    // SAFETY: register-only loop.
    unsafe {
        core::arch::asm!("2:", "subs {n}, {n}, #1", "bne 2b", n = inout(reg) n => _, options(nomem, nostack));
    }
    ticks_between(t0, now())
}

#[cfg(target_arch = "riscv32")]
pub fn start() {}

#[cfg(target_arch = "riscv32")]
#[inline(always)]
pub fn now() -> u32 {
    let v: u32;
    // SAFETY: reads the retired-instruction counter CSR.
    unsafe { core::arch::asm!("csrr {}, minstret", out(reg) v, options(nomem, nostack)) };
    v
}

#[cfg(target_arch = "riscv32")]
#[inline(always)]
pub fn ticks_between(earlier: u32, later: u32) -> u32 {
    later.wrapping_sub(earlier)
}

/// A loop of exactly `2 * n` instructions (`addi`; `bnez`), timed in ticks.
#[cfg(target_arch = "riscv32")]
#[inline(never)]
pub fn time_known_loop(n: u32) -> u32 {
    let t0 = now();
    // SAFETY: register-only loop.
    unsafe {
        core::arch::asm!("2:", "addi {n}, {n}, -1", "bnez {n}, 2b", n = inout(reg) n => _, options(nomem, nostack));
    }
    ticks_between(t0, now())
}

/// Ticks-to-instructions factor measured at boot.
#[derive(Debug, Clone, Copy)]
pub struct Scale {
    /// Ticks the calibration loop of [`CAL_INSTR`] instructions took.
    pub cal_ticks: u32,
}

impl Scale {
    pub fn calibrate() -> Scale {
        Scale {
            cal_ticks: time_known_loop(CAL_INSTR / 2).max(1),
        }
    }
    /// Instructions for `ticks` (rounded to nearest).
    pub fn instr(&self, ticks: u64) -> u64 {
        (ticks * CAL_INSTR as u64 + self.cal_ticks as u64 / 2) / self.cal_ticks as u64
    }
}
