//! The sim side of the two-process tests (`tests/two_process.rs`, `tests/stale_cleanup.rs`): a real
//! second process on the iceoryx2 carrier. `transport-peer sim-peer RUN` echoes every frame back;
//! `transport-peer hold RUN` opens the sim side and waits to be killed.
//! `transport-peer zenoh-peer RUN ENDPOINT` is the echoing sim over Zenoh (`tests/zenoh_two_process.rs`):
//! it connects to the trainer's endpoint as robot host `peer` and echoes each drain as one batch.
use anyhow::bail;
use std::time::Duration;
use transport::iox2::{open_side, Iox2Config, PeerState, Side};
use transport::{FrameRx, FrameTx};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (mode, id) = match args.as_slice() {
        [m, a, ..] => (m.as_str(), a.as_str()),
        _ => {
            eprintln!("usage: transport-peer sim-peer|hold RUN | zenoh-peer RUN ENDPOINT");
            std::process::exit(2);
        }
    };
    let r = match mode {
        "sim-peer" => sim_peer(id),
        "hold" => hold(id),
        "zenoh-peer" => match args.get(2) {
            Some(ep) => zenoh_peer(id, ep),
            None => Err(anyhow::anyhow!(
                "zenoh-peer needs an endpoint after the run id, e.g. tcp/127.0.0.1:7447"
            )),
        },
        other => {
            eprintln!(
                "transport-peer: unknown mode {other:?}; accepted: sim-peer, hold, zenoh-peer"
            );
            std::process::exit(2);
        }
    };
    if let Err(e) = r {
        eprintln!("transport-peer {mode}: {e:#}");
        std::process::exit(1);
    }
}

/// Opens the sim side of `id`, says `ready` on stdout once the trainer is subscribed, then echoes
/// every frame back unchanged; an empty frame ends it.
fn sim_peer(id: &str) -> anyhow::Result<()> {
    let (mut tx, mut rx) = open_side(id, Side::Sim, &Iox2Config::default())?;
    tx.wait_for_peer(Duration::from_secs(20))?;
    println!("ready");
    let mut out: Vec<Vec<u8>> = Vec::new();
    loop {
        let mut quit = false;
        rx.drain(&mut |f| {
            if f.is_empty() {
                quit = true;
            } else {
                out.push(f.to_vec());
            }
        })?;
        for f in out.drain(..) {
            tx.send(&f)?;
        }
        if quit {
            return Ok(());
        }
        if rx.peer_state() == PeerState::Gone {
            bail!("the trainer side is gone");
        }
        std::thread::sleep(Duration::from_micros(200));
    }
}

/// Opens the sim side of `id`, says `ready` on stdout, and waits to be killed.
fn hold(id: &str) -> anyhow::Result<()> {
    let _side = open_side(id, Side::Sim, &Iox2Config::default())?;
    println!("ready");
    loop {
        std::thread::sleep(Duration::from_secs(1));
    }
}

/// Connects to the trainer at `endpoint` as robot host `peer` of run `id`, says `ready` once the
/// trainer is subscribed, then echoes every drain back as one batch (so batching crosses the
/// process boundary both ways); an empty frame ends it.
fn zenoh_peer(id: &str, endpoint: &str) -> anyhow::Result<()> {
    use transport::zenoh::{open_side, Endpoint, ZenohConfig};
    let cfg = ZenohConfig::new(Endpoint::Connect(endpoint.to_string()), "peer");
    let (mut tx, mut rx) = open_side(id, Side::Sim, &cfg)?;
    tx.wait_for_peer(Duration::from_secs(20))?;
    println!("ready");
    let mut out: Vec<Vec<u8>> = Vec::new();
    loop {
        let mut quit = false;
        rx.drain(&mut |f| {
            if f.is_empty() {
                quit = true;
            } else {
                out.push(f.to_vec());
            }
        })?;
        let refs: Vec<&[u8]> = out.iter().map(|f| f.as_slice()).collect();
        tx.send_batch(&refs)?;
        out.clear();
        if quit {
            return Ok(());
        }
        if rx.peer_state() == PeerState::Gone {
            bail!("the trainer side is gone");
        }
        std::thread::sleep(Duration::from_micros(200));
    }
}
