//! host-trainer: the cloud of the paper (Algorithm 2): receives the robots' transitions, trains
//! the shared policy, builds the Phase 1 global map, broadcasts the quantised policy and the map,
//! and writes metrics, plots and checkpoints. See `docs/trainer.md` and `docs/learners.md`.

pub mod adam;
pub mod bench;
pub mod broadcast;
pub mod calibration;
pub mod config;
pub mod eval;
pub mod global_map;
pub mod hosts;
pub mod launch;
pub mod learner;
pub mod learners;
pub mod metrics;
pub mod nets;
pub mod plots;
pub mod prior_map;
pub mod replay;
pub mod rng;
pub mod run_dir;
pub mod trainer;
pub mod up_seqs;
