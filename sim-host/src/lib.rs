//! sim-host: the 2D multi-robot world. See `docs/sim.md`.
pub mod atomic;
pub mod bench;
pub mod body;
pub mod collision;
pub mod config;
pub mod episode;
pub mod frames;
pub mod free_space;
pub mod generate;
pub mod geometry;
pub mod goal_field;
pub mod lidar;
pub mod map;
pub mod orca;
pub mod radio;
pub mod ray_candidates;
pub mod render;
pub mod rng;
pub mod scenario;
pub mod serve;
pub mod sim;
pub mod spatial_index;
pub mod wall_index;
pub mod world;

pub use config::SimConfig;
pub use sim::{standalone_key, Sim, StepOutput, StepRecord};
pub use world::{Event, EventKind, World};
