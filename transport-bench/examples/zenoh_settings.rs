//! `cargo run -p transport-bench --release --example zenoh_settings [-- [--text] [--round-trips N]]`:
//! Zenoh's loopback latency under each latency setting and the plain TCP floor, in one run
//! (`transport_bench::run_zenoh_settings`).
fn main() {
    transport_bench::maybe_run_child();
    let args: Vec<String> = std::env::args().collect();
    let json = !args.iter().any(|a| a == "--text");
    let round_trips = match args.iter().position(|a| a == "--round-trips") {
        None => 10_000,
        Some(i) => match args.get(i + 1).and_then(|n| n.parse::<usize>().ok()) {
            Some(n) if n > 0 => n,
            _ => {
                eprintln!("--round-trips wants a whole number above 0");
                std::process::exit(2);
            }
        },
    };
    if let Err(e) = transport_bench::run_zenoh_settings(round_trips, json) {
        eprintln!("zenoh_settings failed: {e:#}");
        std::process::exit(1);
    }
}
