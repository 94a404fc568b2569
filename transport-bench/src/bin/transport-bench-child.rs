//! The benchmark's second process (the "sim" side). Modes: `iox2-echo RUN`, `iox2-bounce RUN`,
//! `raw-echo ID:LEN`, `uds-echo SOCKET`, `uds-bounce SOCKET`, `iox2-flood RUN:COUNT`,
//! `zenoh-echo RUN,ENDPOINT[,SETTINGS]`, `zenoh-flood RUN,ENDPOINT,COUNT`, `tcp-bounce ADDRESS`
//! (see the crate doc).
fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    std::process::exit(transport_bench::child_main(&args));
}
