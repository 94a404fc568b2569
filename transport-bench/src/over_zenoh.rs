//! The Zenoh figures of the benchmark: the same transition envelopes as the iceoryx2 ones
//! (`p50_ns`, `samples_per_s`), between the same two kinds of process, over Zenoh on loopback TCP
//! (`tcp/127.0.0.1:<free port>`; the measuring process listens, the echo or flood process
//! connects as a robot host would). Latency: each hop is `shared::encode` into a buffer,
//! `FrameTx::send` (one Zenoh sample), and `shared::decode_transition` inside the receiver's
//! `drain` callback; both sides block on their ring channels (`ZenohRx::wait`) instead of
//! busy-polling, which would starve Zenoh's own delivery threads. Throughput: [`crate::BATCH`]
//! transitions per sample with `send_batch`, the same credit window as over iceoryx2.

use crate::{
    decode_transition, encode_message, flood_over, key, sample_transition, spawn_child, spin_one,
    throughput_over, unique, Throughput, BATCH, RUN, WINDOW_LOANS,
};
use anyhow::{anyhow, bail, Context};
use shared::Message;
use std::time::{Duration, Instant};
use transport::iox2::Side;
use transport::process::ChildGuard;
use transport::zenoh::{open_side, Endpoint, ZenohConfig, ZenohRx, ZenohTx};
use transport::{FrameRx, FrameTx, PeerState};

/// A loopback endpoint on a port the OS just handed out (released again before Zenoh binds it).
fn free_endpoint() -> anyhow::Result<String> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").context("finding a free loopback port")?;
    Ok(format!("tcp/127.0.0.1:{}", l.local_addr()?.port()))
}

/// The Zenoh settings a latency link runs with: `ZenohConfig`'s defaults or the alternatives
/// `zenoh_settings` compares them with. Both processes of a link use the same.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Settings {
    /// [`ZenohConfig::lowlatency`].
    pub(crate) lowlatency: bool,
    /// [`ZenohConfig::poll_before_wait`], in µs.
    pub(crate) poll_us: u64,
}

impl Settings {
    /// `ZenohConfig`'s defaults.
    pub(crate) fn defaults() -> Self {
        let c = ZenohConfig::new(Endpoint::Listen(String::new()), "bench");
        Settings {
            lowlatency: c.lowlatency,
            poll_us: c.poll_before_wait.as_micros() as u64,
        }
    }

    /// A name for reports: `universal` (Zenoh's ordinary transport) or `lowlatency`, with
    /// `_poll<N>us` when the receiver polls before it blocks.
    pub(crate) fn name(&self) -> String {
        let t = if self.lowlatency {
            "lowlatency"
        } else {
            "universal"
        };
        match self.poll_us {
            0 => t.to_string(),
            us => format!("{t}_poll{us}us"),
        }
    }

    /// The child's form: `<0|1>:<poll µs>`.
    fn arg(&self) -> String {
        format!("{}:{}", u8::from(self.lowlatency), self.poll_us)
    }

    fn parse(s: &str) -> anyhow::Result<Self> {
        let accepted = "expected <0|1>:<poll µs>, e.g. 1:0";
        let (ll, poll) = s
            .split_once(':')
            .ok_or_else(|| anyhow!("Zenoh settings {s:?}: {accepted}"))?;
        let lowlatency = match ll {
            "0" => false,
            "1" => true,
            _ => bail!("Zenoh settings {s:?}: lowlatency is not 0 or 1; {accepted}"),
        };
        let poll_us = poll
            .parse()
            .map_err(|_| anyhow!("Zenoh settings {s:?}: poll is not a number; {accepted}"))?;
        Ok(Settings {
            lowlatency,
            poll_us,
        })
    }

    fn apply(&self, c: ZenohConfig) -> ZenohConfig {
        ZenohConfig {
            lowlatency: self.lowlatency,
            poll_before_wait: Duration::from_micros(self.poll_us),
            ..c
        }
    }
}

fn latency_config(endpoint: Endpoint, settings: Settings) -> ZenohConfig {
    settings.apply(ZenohConfig::new(endpoint, "bench"))
}

/// Samples large enough for [`BATCH`] transitions, a ring that holds the whole credit window.
fn throughput_config(endpoint: Endpoint) -> ZenohConfig {
    ZenohConfig {
        max_frame: BATCH * (shared::MAX_FRAME / 2),
        buffer_size: WINDOW_LOANS as usize + 64,
        ..ZenohConfig::new(endpoint, "bench")
    }
}

/// Splits a child argument `ID,ENDPOINT[,COUNT or SETTINGS]`.
fn split_arg(arg: &str) -> anyhow::Result<(&str, &str, Option<&str>)> {
    let mut it = arg.splitn(3, ',');
    match (it.next(), it.next(), it.next()) {
        (Some(id), Some(ep), count) if !id.is_empty() && !ep.is_empty() => Ok((id, ep, count)),
        _ => bail!("wants ID,ENDPOINT[,COUNT], got {arg:?}"),
    }
}

/// Envelope round trips over Zenoh to a `zenoh-echo` process.
pub(crate) struct ZenohLink {
    tx: ZenohTx,
    rx: ZenohRx,
    child: ChildGuard,
    buf: [u8; shared::MAX_FRAME],
}

impl ZenohLink {
    /// A link with `ZenohConfig`'s defaults.
    pub(crate) fn open() -> anyhow::Result<Self> {
        Self::open_with(Settings::defaults())
    }

    /// A link whose two processes both use `settings`.
    pub(crate) fn open_with(settings: Settings) -> anyhow::Result<Self> {
        let id = unique("zenoh");
        let ep = free_endpoint()?;
        let (tx, rx) = open_side(
            &id,
            Side::Trainer,
            &latency_config(Endpoint::Listen(ep.clone()), settings),
        )?;
        let child = spawn_child("zenoh-echo", &format!("{id},{ep},{}", settings.arg()))?;
        tx.wait_for_peer(Duration::from_secs(20))?;
        Ok(ZenohLink {
            tx,
            rx,
            child,
            buf: [0; shared::MAX_FRAME],
        })
    }

    pub(crate) fn round_trip(&mut self, i: u32) -> anyhow::Result<u64> {
        let m = Message::Transition(sample_transition(i));
        let start = Instant::now();
        let n = encode_message(&m, i, &mut self.buf)?;
        self.tx.send(&self.buf[..n])?;
        let mut ok = false;
        // Wait on the ring rather than spin: Zenoh's own threads deliver the sample and must
        // get a core (see `ZenohRx::wait`).
        if !self.rx.wait(Duration::from_secs(5)) {
            bail!("the zenoh echo process stopped answering");
        }
        let end = spin_one(&mut self.rx, start + Duration::from_secs(5), |f| {
            ok = decode_transition(f) == Some(i)
        })?;
        if !ok {
            bail!("echoed transition {i} did not decode (zenoh)");
        }
        Ok(end.duration_since(start).as_nanos() as u64)
    }

    pub(crate) fn close(mut self) -> anyhow::Result<()> {
        self.tx.send(&[])?;
        let _ = self.child.wait();
        Ok(())
    }
}

/// The throughput run over Zenoh: a `zenoh-flood` process sends `total` transitions.
pub(crate) fn throughput(total: u64) -> anyhow::Result<Throughput> {
    let id = unique("ztput");
    let ep = free_endpoint()?;
    let (mut tx, mut rx) = open_side(
        &id,
        Side::Trainer,
        &throughput_config(Endpoint::Listen(ep.clone())),
    )?;
    let child = spawn_child("zenoh-flood", &format!("{id},{ep},{total}"))?;
    tx.wait_for_peer(Duration::from_secs(20))?;
    throughput_over(&mut tx, &mut rx, child, total)
}

/// Child mode `zenoh-echo ID,ENDPOINT[,SETTINGS]`: decodes each transition inside the drain
/// callback and answers with a freshly encoded one, until an empty frame. SETTINGS as
/// `Settings::arg` writes them (`ZenohConfig`'s defaults without).
pub(crate) fn child_echo(arg: &str) -> anyhow::Result<()> {
    let (id, ep, settings) = split_arg(arg)?;
    let settings = match settings {
        Some(s) => Settings::parse(s)?,
        None => Settings::defaults(),
    };
    let (mut tx, mut rx) = open_side(
        id,
        Side::Sim,
        &latency_config(Endpoint::Connect(ep.to_string()), settings),
    )?;
    tx.wait_for_peer(Duration::from_secs(20))?;
    let mut seq = 0u32;
    let mut buf = [0u8; shared::MAX_FRAME];
    let mut spins = 0u32;
    loop {
        let mut quit = false;
        let mut failed = None;
        rx.drain(&mut |f| {
            if f.is_empty() {
                quit = true;
                return;
            }
            let Ok((_, t)) = shared::decode_transition(f, RUN, key()) else {
                return;
            };
            seq += 1;
            let r = encode_message(&Message::Transition(t), seq, &mut buf)
                .and_then(|n| tx.send(&buf[..n]).map_err(anyhow::Error::from));
            match r {
                Ok(()) => {}
                Err(e) => {
                    failed.get_or_insert(e);
                }
            }
        })?;
        if let Some(e) = failed {
            return Err(e);
        }
        if quit {
            return Ok(());
        }
        spins = spins.wrapping_add(1);
        if spins & 0xFF == 0 && rx.peer_state() == PeerState::Gone {
            bail!("the measuring process is gone");
        }
        rx.wait(Duration::from_millis(10));
    }
}

/// Child mode `zenoh-flood ID,ENDPOINT,COUNT`.
pub(crate) fn child_flood(arg: &str) -> anyhow::Result<()> {
    let (id, ep, count) = split_arg(arg)?;
    let total: u64 = count
        .ok_or_else(|| anyhow!("zenoh-flood wants ID,ENDPOINT,COUNT, got {arg:?}"))?
        .parse()
        .context("zenoh-flood COUNT")?;
    let (mut tx, mut rx) = open_side(
        id,
        Side::Sim,
        &throughput_config(Endpoint::Connect(ep.to_string())),
    )?;
    tx.wait_for_peer(Duration::from_secs(20))?;
    flood_over(&mut tx, &mut rx, &|rx: &ZenohRx| rx.peer_state(), total)
}
