//! sim-host: the 2D multi-robot world. See `docs/sim.md`.
pub mod body;
pub mod geometry;
pub mod map;
pub mod rng;
