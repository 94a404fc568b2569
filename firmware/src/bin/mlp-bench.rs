//! The MLP bench image: `mlp-bench <blob> <unused> <stats>` (semihosting command
//! line): instructions per MAC of agent-core's forward pass and of the SMLAD
//! proposal. See docs/firmware.md.
#![no_std]
#![no_main]

#[cfg_attr(target_arch = "arm", cortex_m_rt::entry)]
#[cfg_attr(target_arch = "riscv32", riscv_rt::entry)]
fn main() -> ! {
    firmware::main_with(|input, _out, stats, scale| firmware::mlp_bench::run(input, stats, scale))
}
