//! PC-sampling profiler (feature `pc-sample`; Cortex-M only): SysTick
//! interrupts every [`PERIOD_TICKS`] ticks (4,000 instructions under
//! `-icount shift=0`) and counts the interrupted program counter in 4-byte
//! buckets; the counts go to the stats file as `pc <address> <count>` lines,
//! which `firmware-bench --profile` maps to functions with llvm-symbolizer.
//! The interrupt perturbs the instruction counts, so a profiling build reports
//! no figures.

/// Ticks between samples.
pub const PERIOD_TICKS: u32 = 100;
/// Bytes of code covered (from address 0).
const TEXT_BYTES: usize = 512 * 1024;

static mut HIST: [u32; TEXT_BYTES / 4] = [0; TEXT_BYTES / 4];
static mut OUTSIDE: u32 = 0;

// The exception entry pushes r0-r3, r12, lr, pc, xpsr on the active stack (MSP
// here): the interrupted PC is at offset 24. Tail-call into Rust with it.
core::arch::global_asm!(
    ".section .text.SysTick,\"ax\",%progbits",
    ".global SysTick",
    ".type SysTick,%function",
    ".thumb_func",
    "SysTick:",
    "mrs r0, msp",
    "ldr r0, [r0, #24]",
    "b {record}",
    record = sym record,
);

extern "C" fn record(pc: u32) {
    let i = (pc as usize) / 4;
    // SAFETY: only this handler writes HIST/OUTSIDE while sampling runs; `dump`
    // reads them after `stop`.
    unsafe {
        let h = &mut *core::ptr::addr_of_mut!(HIST);
        match h.get_mut(i) {
            Some(c) => *c = c.saturating_add(1),
            None => *core::ptr::addr_of_mut!(OUTSIDE) += 1,
        }
    }
}

const CSR: *mut u32 = 0xE000_E010 as *mut u32;
const RVR: *mut u32 = 0xE000_E014 as *mut u32;
const CVR: *mut u32 = 0xE000_E018 as *mut u32;

/// Starts sampling (takes over SysTick from `icount`).
pub fn start() {
    // SAFETY: core peripheral registers; this image is SysTick's only user.
    unsafe {
        core::ptr::write_volatile(CSR, 0);
        core::ptr::write_volatile(RVR, PERIOD_TICKS - 1);
        core::ptr::write_volatile(CVR, 0);
        // ENABLE | TICKINT | CLKSOURCE
        core::ptr::write_volatile(CSR, 0b111);
    }
}

/// Stops sampling and writes the histogram.
pub fn dump(stats: &mut crate::out::StatsFile) {
    // SAFETY: as in `start`; after this write no more samples are taken.
    unsafe { core::ptr::write_volatile(CSR, 0) };
    // SAFETY: sampling stopped; nothing else accesses HIST.
    let h = unsafe { &*core::ptr::addr_of!(HIST) };
    for (i, c) in h.iter().enumerate() {
        if *c > 0 {
            stats.put("pc", (i * 4) as u64);
            stats.put("pc_count", *c as u64);
        }
    }
    // SAFETY: as above.
    stats.put("pc_outside", unsafe { *core::ptr::addr_of!(OUTSIDE) }
        as u64);
}
