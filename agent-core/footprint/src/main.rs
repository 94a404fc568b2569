//! Footprint probe (not a firmware image): a bare `no_main` binary for thumbv7em-none-eabihf that
//! runs `Agent::step` on inputs read with volatile loads, so nothing is folded away. Built only with
//! the `footprint` feature; `footprint-small` selects the Cortex-M4 profile. See docs/agent-core.md,
//! "Footprint", for the commands.
#![no_std]
#![no_main]

use agent_core::{Agent, AgentConfig, Outbox, PolicyStorage, SensorFrame};
use core::ptr::{addr_of, addr_of_mut, read_volatile, write_volatile};
use shared::{Pose2, MAX_FRAME, N_BEAMS};

#[cfg(feature = "small")]
mod profile {
    pub const B: usize = agent_core::POLICY_BLOB_SMALL;
    pub const S: usize = agent_core::PATCH_SIDE_SMALL;
}
#[cfg(not(feature = "small"))]
mod profile {
    pub const B: usize = agent_core::POLICY_BLOB_MAX;
    pub const S: usize = agent_core::PATCH_SIDE;
}
use profile::{B, S};

static mut OUTBOX: Outbox = Outbox::new();
static mut RX: [u8; MAX_FRAME] = [0; MAX_FRAME];
static mut RX_LEN: usize = 0;
static mut INPUT: [f32; N_BEAMS + 5] = [0.0; N_BEAMS + 5];
static mut ACTION: u8 = 0;
/// The whole robot in one static: built at compile time, no stack copy at start-up.
static mut AGENT: Probe = Agent::new(AgentConfig::DEFAULT, PolicyStorage::new());

type Probe = Agent<PolicyStorage<B>, B, S>;

/// One step, kept out of line so its stack (frame + callees) can be measured on its own.
#[inline(never)]
#[no_mangle]
pub extern "C" fn probe_step(agent: &mut Probe, step: u32) -> u8 {
    // SAFETY: single-threaded probe.
    unsafe {
        let inp = read_volatile(addr_of!(INPUT));
        let mut ranges = [0f32; N_BEAMS];
        ranges.copy_from_slice(&inp[..N_BEAMS]);
        let frame = SensorFrame {
            step,
            pose: Pose2 {
                x: inp[24],
                y: inp[25],
                yaw: inp[26],
            },
            ranges,
            goal: (inp[27], inp[28]),
            collided: false,
            goal_reached: false,
            episode_start: step == 0,
        };
        let n = read_volatile(addr_of!(RX_LEN)).min(MAX_FRAME);
        let rx_all: &[u8; MAX_FRAME] = &*addr_of!(RX);
        let rx: &[u8] = &rx_all[..n];
        agent.step(&frame, &[rx], &mut *addr_of_mut!(OUTBOX)).action
    }
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {}
}

#[no_mangle]
pub extern "C" fn _start() -> ! {
    // SAFETY: single-threaded bare-metal probe; the statics are touched only here.
    unsafe {
        let agent: &mut Probe = &mut *addr_of_mut!(AGENT);
        let mut step = 0u32;
        loop {
            let a = probe_step(agent, step);
            write_volatile(addr_of_mut!(ACTION), a);
            step = step.wrapping_add(1);
        }
    }
}
