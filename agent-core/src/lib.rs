//! agent-core: the robot's brain. `#![no_std]`, no heap, no panics on any input.
#![no_std]
