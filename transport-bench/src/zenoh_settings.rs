//! Zenoh's latency under each setting of [`transport::zenoh::ZenohConfig`] that bears on it,
//! measured in one run against the plain TCP floor (`cargo run -p transport-bench --release
//! --example zenoh_settings`): the settings and the TCP bounce take turns in blocks of round trips,
//! so the load of the machine hits them alike and their ratios can be read within the run. Each
//! round trip is the Zenoh one of `host-trainer bench-transport` (a transition encoded, one
//! sample, decoded on the other side and answered).

use crate::over_tcp::TcpLink;
use crate::over_zenoh::{Settings, ZenohLink};
use crate::{encode_message, halve_sorted, loadavg, percentile, sample_transition};
use serde_json::{json, Map, Value};
use shared::Message;

/// The settings compared: Zenoh's ordinary (universal) transport and its low-latency one, each
/// with a receiver that blocks at once and one that polls 50 µs first.
pub(crate) fn compared() -> Vec<Settings> {
    [(false, 0), (true, 0), (false, 50), (true, 50)]
        .into_iter()
        .map(|(lowlatency, poll_us)| Settings {
            lowlatency,
            poll_us,
        })
        .collect()
}

/// Round trips per block of one variant, and the warm-up ones (discarded) at its start.
const BLOCK: usize = 500;
const BLOCK_WARMUP: usize = 50;

/// Measures `round_trips` round trips of every setting of [`compared`] and of the TCP bounce,
/// interleaved; returns (and prints, as one JSON line with `json`, else as text) each one's
/// one-way p50 and p99 in ns, `/proc/loadavg` at the start and the end, and which setting is
/// `ZenohConfig`'s default.
pub fn run_zenoh_settings(round_trips: usize, json: bool) -> anyhow::Result<Value> {
    let load_start = loadavg();
    let settings = compared();
    let mut buf = [0u8; shared::MAX_FRAME];
    let frame_len = encode_message(&Message::Transition(sample_transition(0)), 0, &mut buf)?;
    let mut links = settings
        .iter()
        .map(|s| ZenohLink::open_with(*s))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut tcp = TcpLink::open(frame_len)?;
    let mut times: Vec<Vec<u64>> = vec![Vec::new(); links.len() + 1];
    let blocks = round_trips.div_ceil(BLOCK).max(1);
    let per_block = round_trips.div_ceil(blocks);
    let mut i = 1u32;
    for _ in 0..blocks {
        for (v, t) in times.iter_mut().enumerate() {
            for k in 0..BLOCK_WARMUP + per_block {
                let rtt = match links.get_mut(v) {
                    Some(link) => link.round_trip(i)?,
                    None => tcp.round_trip()?,
                };
                i = i.wrapping_add(1);
                if k >= BLOCK_WARMUP {
                    t.push(rtt);
                }
            }
        }
    }
    for link in links {
        link.close()?;
    }
    tcp.close()?;
    let load_end = loadavg();
    let mut v = Map::new();
    let mut lines = Vec::new();
    let tcp_times = halve_sorted(times.pop().unwrap_or_default());
    let p50_tcp = percentile(&tcp_times, 0.5);
    for (s, t) in settings.iter().zip(times) {
        let t = halve_sorted(t);
        let (p50, p99) = (percentile(&t, 0.5), percentile(&t, 0.99));
        v.insert(format!("p50_ns_zenoh_{}", s.name()), json!(p50));
        v.insert(format!("p99_ns_zenoh_{}", s.name()), json!(p99));
        lines.push(format!("zenoh {:<24} p50 {p50} ns, p99 {p99} ns", s.name()));
    }
    v.insert("p50_ns_tcp".into(), json!(p50_tcp));
    v.insert("p99_ns_tcp".into(), json!(percentile(&tcp_times, 0.99)));
    lines.push(format!("plain tcp                      p50 {p50_tcp} ns"));
    v.insert("zenoh_default".into(), json!(Settings::defaults().name()));
    v.insert("frame_bytes".into(), json!(frame_len));
    v.insert("round_trips".into(), json!(per_block * blocks));
    v.insert("loadavg_start".into(), json!(load_start));
    v.insert("loadavg_end".into(), json!(load_end));
    v.insert(
        "cpus".into(),
        json!(std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(0)),
    );
    let v = Value::Object(v);
    if json {
        println!("{v}");
    } else {
        println!("{}", lines.join("\n"));
    }
    Ok(v)
}
