//! sim-host: the 2D multi-robot world.
