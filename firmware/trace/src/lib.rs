//! The trace format shared by the host recorder, the host replay and the
//! firmware image, and the replay loop that both the host and the Cortex-M4
//! image run (so "same bytes" compares agent-core, not two replay loops).
//!
//! `#![no_std]`, no allocation: the image reads the trace record by record over
//! semihosting into fixed buffers. Layout: see `docs/firmware.md`, "Trace format".
#![no_std]

pub mod format;
#[cfg(feature = "std")]
pub mod host;
pub mod replay;
pub mod stats;
#[cfg(feature = "std")]
pub mod world;

pub use format::*;
