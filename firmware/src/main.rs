//! The replay image: `firmware <trace> <out> <stats>` (semihosting command
//! line) runs every step of the trace through `agent_core::Agent::step`.
//! See docs/firmware.md.
#![no_std]
#![no_main]

#[cfg_attr(target_arch = "arm", cortex_m_rt::entry)]
#[cfg_attr(target_arch = "riscv32", riscv_rt::entry)]
fn main() -> ! {
    firmware::main_with(|input, out_path, stats, scale| {
        let output = firmware::open(out_path, firmware::semihosting::Mode::WriteBinary, "output")?;
        firmware::replay::run(input, output, stats, scale)
    })
}
