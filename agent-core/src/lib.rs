//! agent-core: the robot's brain. `#![no_std]`, no heap, no panics on any input.
//!
//! One concept per file, named after the paper:
//! - [`agent`]: the step of Algorithm 1 ([`Agent::step`]);
//! - [`mlp`]: the fixed-point actor pi(s) (integer only); [`policy_update`]: the policy swap;
//! - [`observation`], [`reward`], [`exploration`]: what is learned from;
//! - [`self_advice`] (Phase 2) with [`map_patch`] and [`astar`]; with a known map also
//!   [`global_plan`] over the [`coarse_grid`];
//! - [`collision_controller`] (Phase 3) with [`pose_prediction`] (Eq. 11-23) and [`neighbours`];
//! - [`shield`]: the last check of every executed action (a deviation, off by default);
//! - [`standoff`]: stand-off detection and breaking in crowds (a deviation, off by default);
//! - [`config`]: every constant with its source.
//! - [`config`]: every constant with its source; [`inbox_seqs`]: the inbox's replay check.
//! - [`fmath`]: `f32` min, max, square root, floor and rounding with the library calls' results, in
//!   fewer Cortex-M4F instructions.
#![no_std]
// `deny`, not `forbid`: the exceptions are `mlp_smlad` (Cortex-M4 `asm!`) and `fmath::sqrt`
// (one `VSQRT.F32`), allowed there only.
#![deny(unsafe_code)]

pub mod agent;
pub mod astar;
pub mod coarse_grid;
pub mod collision_controller;
pub mod config;
pub mod exploration;
pub mod fmath;
pub mod global_plan;
pub mod inbox_seqs;
pub mod map_patch;
pub mod mlp;
// Built with `dsp` on any target (the portable fallback keeps the riscv32 firmware building);
// `Mlp::act` uses it only on ARM.
#[cfg(any(test, feature = "dsp"))]
#[allow(unsafe_code)]
pub mod mlp_smlad;
pub mod neighbours;
pub mod observation;
pub mod policy_update;
pub mod pose_prediction;
pub mod reward;
pub mod self_advice;
pub mod shield;
pub mod standoff;
pub mod stuck;

pub use agent::{
    go_to_goal, ActionSource, Agent, DropCounters, Frame, Outbox, SensorFrame, StepResult,
    PATCH_SIDE, PATCH_SIDE_SMALL,
};
pub use config::{
    AdviceConfig, AgentConfig, CollisionConfig, Driver, ExploreConfig, ExploreWith, MapConfig,
    RewardConfig, ShieldConfig, WorldConfig, YieldFrom, ACTIONS,
};
pub use policy_update::{PolicyEvent, PolicyStorage, POLICY_BLOB_MAX, POLICY_BLOB_SMALL};
