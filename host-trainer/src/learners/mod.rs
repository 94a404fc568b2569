//! The three learners, one algorithm per file, over the shared DDPG core.
pub mod adam;
pub mod cma_sa_cc;
pub mod ddpg_core;
pub mod madpg_tdec;
pub mod rng;
pub mod stapp;
