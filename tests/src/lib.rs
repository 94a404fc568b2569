//! End-to-end tests live in `tests/tests/`; benchmarks in `tests/benches/`. Helpers shared by them
//! live here.
pub mod actor;
