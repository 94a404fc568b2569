//! `cargo run -p transport-bench --release --example bench_transport [-- --text]`:
//! the shared-memory benchmark without host-trainer (same code as
//! `host-trainer bench-transport --json`).
fn main() {
    transport_bench::maybe_run_child();
    let json = !std::env::args().any(|a| a == "--text");
    if let Err(e) = transport_bench::run_bench_transport(json) {
        eprintln!("bench-transport failed: {e:#}");
        std::process::exit(1);
    }
}
