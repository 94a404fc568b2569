//! The benchmark's and the two-process tests' second process (the "sim" side).
//! Modes: `iox2-echo RUN`, `iox2-bounce RUN`, `raw-echo ID:LEN`, `uds-echo SOCKET`, `iox2-flood RUN:COUNT`
//! (see `transport::bench`), and for the tests `sim-peer RUN` (echo frames back) and
//! `hold RUN` (open the sim side and wait to be killed).
fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    std::process::exit(transport::bench::child_main(&args));
}
