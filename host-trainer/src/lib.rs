//! host-trainer: the cloud of the paper (Algorithm 2): receives the robots' transitions, trains
//! the shared policy, builds the Phase 1 global map, broadcasts the quantised policy and the map,
//! and writes metrics, plots and checkpoints. See `docs/trainer.md`.

pub mod global_map;
pub mod metrics;
pub mod run_dir;
pub mod plots;
