//! Worst-case stack by painting: at boot every word between the end of the
//! static data and the current stack pointer (less a margin for this function's
//! own frame) is set to [`PAINT`]; after the run the lowest word that no longer
//! holds it marks the deepest the stack reached. Exact for this run's inputs
//! (the trace), which is what the figure claims.

/// The paint word.
const PAINT: u32 = 0xC0DE_5AFE;
/// Words below the current stack pointer left unpainted (this function's frame).
const MARGIN_WORDS: usize = 64;

extern "C" {
    /// Top of the stack (initial SP), from the runtime's linker script.
    static _stack_start: u32;
}

#[cfg(target_arch = "arm")]
extern "C" {
    /// Lowest address the stack may grow to (cortex-m-rt: end of .bss/.uninit).
    static _stack_end: u32;
}
#[cfg(target_arch = "riscv32")]
extern "C" {
    /// End of .bss/heap (riscv-rt).
    static _eheap: u32;
}

fn bottom() -> usize {
    #[cfg(target_arch = "arm")]
    let b = core::ptr::addr_of!(_stack_end) as usize;
    #[cfg(target_arch = "riscv32")]
    let b = core::ptr::addr_of!(_eheap) as usize;
    b
}

fn top() -> usize {
    core::ptr::addr_of!(_stack_start) as usize
}

#[inline(always)]
fn sp() -> usize {
    let sp: usize;
    // SAFETY: reads the stack pointer register.
    #[cfg(target_arch = "arm")]
    unsafe {
        core::arch::asm!("mov {}, sp", out(reg) sp, options(nomem, nostack));
    }
    #[cfg(target_arch = "riscv32")]
    unsafe {
        core::arch::asm!("mv {}, sp", out(reg) sp, options(nomem, nostack));
    }
    sp
}

/// Paints the unused stack. Call first thing in `main`.
#[inline(never)]
pub fn paint() {
    let lo = (bottom() + 3) & !3;
    let hi = sp().saturating_sub(MARGIN_WORDS * 4) & !3;
    let mut p = lo;
    while p < hi {
        // SAFETY: [lo, hi) lies between the end of statics and below the live
        // stack frame: memory nothing else uses.
        unsafe { core::ptr::write_volatile(p as *mut u32, PAINT) };
        p += 4;
    }
}

/// Deepest mark seen by [`high_water_bytes`] before the last repaint.
static mut WORST: usize = 0;

/// The worst case over the whole run: the deepest of every [`high_water_bytes`]
/// reading and the current mark.
pub fn worst_bytes() -> usize {
    let now = high_water_bytes();
    // SAFETY: single-threaded image; no interrupt handler touches WORST.
    unsafe { *core::ptr::addr_of!(WORST) }.max(now)
}

/// Bytes of stack used at the deepest point since [`paint`].
pub fn high_water_bytes() -> usize {
    let used = high_water_scan();
    // SAFETY: as in `worst_bytes`.
    unsafe {
        let w = &mut *core::ptr::addr_of_mut!(WORST);
        *w = (*w).max(used);
    }
    used
}

fn high_water_scan() -> usize {
    let lo = (bottom() + 3) & !3;
    let mut p = lo;
    let t = top();
    while p < t {
        // SAFETY: reading the stack region word by word.
        if unsafe { core::ptr::read_volatile(p as *const u32) } != PAINT {
            break;
        }
        p += 4;
    }
    t - p
}

/// Bytes of the whole stack region (top of RAM down to the end of statics).
pub fn region_bytes() -> usize {
    top() - bottom()
}
