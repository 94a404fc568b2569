//! The transport benchmark (`host-trainer bench-transport`): transition envelopes between a
//! sim process and a trainer process over iceoryx2, against a Unix domain socket
//! and against raw iceoryx2 without encoding.
//!
//! Method. Latency is a round-trip echo halved, timed with one monotonic clock
//! (`Instant`) in the measuring (trainer) process, so no clock is shared across
//! processes. Per hop, the envelope variants include everything a real frame
//! costs: `shared::encode` of a real `Transition` (its SipHash-2-4-128 tag included) straight into
//! the loaned shared-memory sample ([`transport::iox2::Iox2Tx::send_with`]), the
//! transfer, and `shared::decode_transition` (tag check, payload, range checks) in place in
//! shared memory on the other side; the echo side decodes and re-encodes from
//! inside its `drain` callback. A frame counts as received when the callback that
//! decoded it returns. iceoryx2 sides busy-poll, as a latency-critical loop would;
//! the socket uses blocking reads (one `write` and usually one `read` per frame).
//! `p50_ns_raw` is the same round trip of the same number of bytes through plain
//! iceoryx2 publish-subscribe, no encoding, no transport-crate header; the
//! `*_transport_only` figures bounce the same envelope bytes without encoding
//! through this crate and through the socket. All six variants (and raw with the
//! measuring side copying the bytes out, `p50_ns_raw_copy_out`, the same bytes bounced over plain
//! loopback TCP, `p50_ns_tcp`, and Zenoh, `p50_ns_zenoh`) run interleaved in
//! blocks, so the machine's load hits them alike. `p50_floor_ns` is raw iceoryx2
//! plus the in-process median cost of one encode and one decode: the least any
//! transport can reach with this codec on this machine.
//!
//! Throughput (`samples_per_s`) is the sim process encoding transitions and the
//! trainer process draining and decoding them, packed [`BATCH`] per loan with
//! [`FrameTx::send_batch`] (as `sim_host::serve` sends a step), with credit-based
//! flow control so no sample is dropped; only decoded-valid samples count. Both
//! processes report samples per CPU second of their thread, which does not depend
//! on how much of the two shared cores other load leaves them.
//!
//! The second process is the `transport-bench-child` binary when it sits next to
//! the running executable (or at `$TRANSPORT_BENCH_CHILD`); otherwise the running
//! executable itself with the hidden first argument [`CHILD_ARG`], which its `main`
//! must hand to [`maybe_run_child`] first thing.

mod over_tcp;
mod over_zenoh;
mod zenoh_settings;

pub use zenoh_settings::run_zenoh_settings;

use anyhow::{anyhow, bail, Context};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use serde_json::json;
use shared::{Message, Pose2, Transition, N_BEAMS, OBS_DIM};
use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};
use transport::iox2::{open_side, Iox2Config, Iox2Rx, Side};
use transport::process::ChildGuard;
use transport::{FrameRx, FrameTx};

/// First argument that turns an executable into the benchmark's second process.
pub const CHILD_ARG: &str = "__transport-bench-child";
/// Envelope run id used by the benchmark.
const RUN: u64 = 0xBE7C_4000_0000_0001;
/// Round trips measured per variant (after [`WARMUP`]).
pub const ROUND_TRIPS: usize = 20_000;
const WARMUP: usize = 2_000;

/// Warm-up round trips before `frames` measured ones.
fn warmup(frames: usize) -> usize {
    WARMUP.min(frames)
}

/// How much the benchmark measures.
#[derive(Debug, Clone, Copy)]
pub struct BenchSizes {
    /// Round trips per latency variant (after 2000 warm-up ones).
    pub round_trips: usize,
    /// Transitions in the throughput run.
    pub throughput_samples: u64,
}

impl Default for BenchSizes {
    fn default() -> Self {
        BenchSizes {
            round_trips: ROUND_TRIPS,
            throughput_samples: THROUGHPUT_SAMPLES,
        }
    }
}
/// Transitions per loan in the throughput run.
pub const BATCH: usize = 100;
/// Transitions in the throughput run.
pub const THROUGHPUT_SAMPLES: u64 = 2_000_000;
/// Most transitions in flight (sent, not yet acknowledged) in the throughput run.
const WINDOW: u64 = WINDOW_LOANS * BATCH as u64;
/// Loans in flight: enough (about 35 ms of work) that a consumer descheduled for a
/// time slice by other load finds the data waiting rather than a stalled producer
/// (64 gave 1.65 M samples per CPU second, 512 gives 2.7 M, same load).
const WINDOW_LOANS: u64 = 512;

/// A realistic transition: every field populated, lidar near the middle of its range.
pub fn sample_transition(i: u32) -> Transition {
    let mut obs = [0f32; OBS_DIM];
    let mut next_obs = [0f32; OBS_DIM];
    for k in 0..OBS_DIM {
        obs[k] = ((i as usize + k) % 97) as f32 / 97.0;
        next_obs[k] = ((i as usize + k + 1) % 97) as f32 / 97.0;
    }
    let mut ranges_mm = [0u16; N_BEAMS];
    for (k, r) in ranges_mm.iter_mut().enumerate() {
        *r = 500 + ((i as usize * 7 + k * 131) % 3000) as u16;
    }
    Transition {
        robot: (i % 8) as u16,
        step: i,
        episode: i / 500,
        obs,
        next_obs,
        action: (i % 5) as u8,
        policy_action: ((i + 1) % 5) as u8,
        advised_action: ((i + 2) % 5) as u8,
        reward: -0.01 * (i % 13) as f32,
        flags: 0,
        pose: Pose2 {
            x: 1.5,
            y: -0.25,
            yaw: 0.75,
        },
        ranges_mm,
        policy_version: 3,
    }
}

/// The benchmark's run key (every frame is authenticated, `docs/wire.md`).
fn key() -> &'static shared::AuthKey {
    static KEY: std::sync::OnceLock<shared::AuthKey> = std::sync::OnceLock::new();
    KEY.get_or_init(|| shared::AuthKey::new([0xB7; 32]))
}

fn encode_message(m: &Message, seq: u32, buf: &mut [u8]) -> anyhow::Result<usize> {
    shared::encode(m, RUN, u64::from(seq), key(), buf).map_err(|e| anyhow!("encode failed: {e:?}"))
}

/// Decodes and checks a transition frame (`shared::decode_transition`: every check
/// of `shared::decode`, range checks included); returns its step.
fn decode_transition(frame: &[u8]) -> Option<u32> {
    shared::decode_transition(frame, RUN, key())
        .ok()
        .map(|(_, t)| t.step)
}

/// Median ns per call of `f` over `blocks` blocks of 64 calls: time the process
/// spent preempted (by other load on shared cores) drops out, as it does from a p50.
pub fn median_ns(blocks: usize, mut f: impl FnMut(usize)) -> f64 {
    const PER: usize = 64;
    let mut v: Vec<f64> = (0..blocks.max(1))
        .map(|b| {
            let t = Instant::now();
            for k in 0..PER {
                f(b * PER + k);
            }
            t.elapsed().as_nanos() as f64 / PER as f64
        })
        .collect();
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// In-process cost of the codec alone (medians, ns per call): `shared::encode` and
/// `shared::decode` of the benchmark's transitions, hot caches, no transfer.
pub struct CodecCost {
    pub encode_ns: f64,
    pub decode_ns: f64,
}

/// Measures [`CodecCost`] (about 0.1 s).
pub fn codec_cost() -> anyhow::Result<CodecCost> {
    let msgs: Vec<Message> = (0..256)
        .map(|i| Message::Transition(sample_transition(i)))
        .collect();
    let mut buf = [0u8; shared::MAX_FRAME];
    let mut failed = false;
    let encode_ns = median_ns(2000, |i| {
        let m = std::hint::black_box(&msgs[i % msgs.len()]);
        failed |= encode_message(m, i as u32, &mut buf).is_err();
    });
    let n = encode_message(&msgs[0], 0, &mut buf)?;
    let frame = buf[..n].to_vec();
    let decode_ns = median_ns(2000, |_| {
        failed |= decode_transition(std::hint::black_box(&frame)).is_none();
    });
    if failed {
        bail!("the codec rejected the benchmark's own transitions");
    }
    Ok(CodecCost {
        encode_ns,
        decode_ns,
    })
}

fn percentile(sorted: &[u64], p: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let idx = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[idx.min(sorted.len() - 1)]
}

/// One-way latencies (round trip / 2) in ns, sorted.
fn halve_sorted(mut rtts: Vec<u64>) -> Vec<u64> {
    for r in rtts.iter_mut() {
        *r /= 2;
    }
    rtts.sort_unstable();
    rtts
}

fn child_command(mode: &str, arg: &str) -> anyhow::Result<Command> {
    let exe = std::env::current_exe().context("locating the running executable")?;
    let mut candidates: Vec<PathBuf> = Vec::new();
    if let Ok(p) = std::env::var("TRANSPORT_BENCH_CHILD") {
        candidates.push(p.into());
    }
    if let Some(dir) = exe.parent() {
        candidates.push(dir.join("transport-bench-child"));
        // Test executables live in target/<profile>/deps.
        if let Some(up) = dir.parent() {
            candidates.push(up.join("transport-bench-child"));
        }
    }
    let mut cmd = match candidates.into_iter().find(|p| p.is_file()) {
        Some(bin) => Command::new(bin),
        None => {
            let mut c = Command::new(exe);
            c.arg(CHILD_ARG);
            c
        }
    };
    cmd.arg(mode).arg(arg);
    Ok(cmd)
}

fn spawn_child(mode: &str, arg: &str) -> anyhow::Result<ChildGuard> {
    let child = child_command(mode, arg)?
        .spawn()
        .context("starting the benchmark's second process")?;
    Ok(ChildGuard::new(child).with_grace(Duration::from_secs(2)))
}

fn unique(tag: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("bench{}-{nanos:x}-{tag}", std::process::id())
}

/// Spins on `rx` until one frame arrives; returns when `on` had finished with it
/// (the time the frame was in the receiver's hands, before `drain` looks for more).
fn spin_one(
    rx: &mut dyn FrameRx,
    deadline: Instant,
    mut on: impl FnMut(&[u8]),
) -> anyhow::Result<Instant> {
    let mut spins = 0u32;
    loop {
        let mut done = None;
        let n = rx.drain(&mut |f| {
            on(f);
            done.get_or_insert_with(Instant::now);
        })?;
        if let (true, Some(t)) = (n > 0, done) {
            return Ok(t);
        }
        spins = spins.wrapping_add(1);
        if spins & 4095 == 0 && Instant::now() > deadline {
            bail!("the benchmark's second process stopped answering");
        }
        std::hint::spin_loop();
    }
}

/// A child's poll loop: busy while messages come, sleeping between polls after
/// [`IDLE_AFTER`] without one, so idle echo processes leave the CPU to the one
/// being measured (each block of round trips starts with warm-up ones, which absorb
/// the first poll's wake-up).
struct Idle {
    last: Instant,
    spins: u32,
    /// Set once idle for [`IDLE_AFTER`]: every poll then sleeps [`IDLE_SLEEP`] until
    /// `busy`. (Sleeping once per 1024 polls only kept an idle process polling most of
    /// the time, and on 2 cores the idle processes of the other variants took the cores
    /// Zenoh's threads needed: `docs/transport.md`, "Zenoh (loopback TCP)".)
    asleep: bool,
}
const IDLE_AFTER: Duration = Duration::from_millis(2);
const IDLE_SLEEP: Duration = Duration::from_micros(200);

impl Idle {
    fn new() -> Self {
        Idle {
            last: Instant::now(),
            spins: 0,
            asleep: false,
        }
    }
    fn busy(&mut self) {
        self.last = Instant::now();
        self.spins = 0;
        self.asleep = false;
    }
    fn wait(&mut self) {
        self.spins = self.spins.wrapping_add(1);
        if !self.asleep && self.spins & 1023 == 0 && self.last.elapsed() > IDLE_AFTER {
            self.asleep = true;
        }
        if self.asleep {
            std::thread::sleep(IDLE_SLEEP);
        } else {
            std::hint::spin_loop();
        }
    }
}

/// Envelope frames over the transport's iceoryx2 sides.
struct EnvLink {
    tx: transport::iox2::Iox2Tx,
    rx: Iox2Rx,
    child: ChildGuard,
    buf: [u8; shared::MAX_FRAME],
    frame_len: usize,
    /// false: the frame is encoded once up front and bounced back unchanged,
    /// which isolates the transport's own cost (no encode, no decode).
    codec: bool,
}

impl EnvLink {
    fn open(codec: bool) -> anyhow::Result<Self> {
        let id = unique(if codec { "env" } else { "bounce" });
        let (tx, rx) = open_side(&id, Side::Trainer, &Iox2Config::default())?;
        let child = spawn_child(if codec { "iox2-echo" } else { "iox2-bounce" }, &id)?;
        tx.wait_for_peer(Duration::from_secs(20))?;
        Ok(EnvLink {
            tx,
            rx,
            child,
            buf: [0; shared::MAX_FRAME],
            frame_len: 0,
            codec,
        })
    }
    fn round_trip(&mut self, i: u32) -> anyhow::Result<u64> {
        if !self.codec {
            return self.bounce(i);
        }
        let m = Message::Transition(sample_transition(i));
        let start = Instant::now();
        // Encoded straight into the loaned shared-memory sample (no intermediate buffer).
        let n = self.tx.send_with(|buf| encode_message(&m, i, buf))?;
        let mut ok = false;
        let end = spin_one(&mut self.rx, start + Duration::from_secs(5), |f| {
            ok = decode_transition(f) == Some(i)
        })?;
        let rtt = end.duration_since(start).as_nanos() as u64;
        if !ok {
            bail!("echoed transition {i} did not decode");
        }
        self.frame_len = n;
        Ok(rtt)
    }
    fn bounce(&mut self, i: u32) -> anyhow::Result<u64> {
        if self.frame_len == 0 {
            let m = Message::Transition(sample_transition(i));
            self.frame_len = encode_message(&m, i, &mut self.buf)?;
        }
        let n = self.frame_len;
        let start = Instant::now();
        self.tx.send(&self.buf[..n])?;
        let mut len = 0;
        let end = spin_one(&mut self.rx, start + Duration::from_secs(5), |f| {
            len = f.len()
        })?;
        let rtt = end.duration_since(start).as_nanos() as u64;
        if len != n {
            bail!("bounced frame came back with {len} bytes instead of {n}");
        }
        Ok(rtt)
    }
    fn close(mut self) -> anyhow::Result<()> {
        self.tx.send(&[])?;
        let _ = self.child.wait();
        Ok(())
    }
}

type RawPub = Publisher<ipc::Service, [u8], ()>;
type RawSub = Subscriber<ipc::Service, [u8], ()>;

/// Plain iceoryx2 ports on `bench/<id>/ping` and `bench/<id>/pong`: no user header,
/// no encoding.
fn raw_ports(
    node: &Node<ipc::Service>,
    id: &str,
    child: bool,
    len: usize,
) -> anyhow::Result<(RawPub, RawSub, impl Fn() -> usize)> {
    let open = |n: &str| {
        let name = ServiceName::new(&format!("bench/{id}/{n}"))
            .map_err(|e| anyhow!("service name: {e:?}"))?;
        node.service_builder(&name)
            .publish_subscribe::<[u8]>()
            .subscriber_max_buffer_size(16)
            .history_size(0)
            .open_or_create()
            .map_err(|e| anyhow!("opening raw service {n}: {e:?}"))
    };
    let ping = open("ping")?;
    let pong = open("pong")?;
    let (out_s, in_s) = if child { (pong, ping) } else { (ping, pong) };
    let sub = in_s
        .subscriber_builder()
        .buffer_size(16)
        .create()
        .map_err(|e| anyhow!("raw subscriber: {e:?}"))?;
    let publisher = out_s
        .publisher_builder()
        .initial_max_slice_len(len.max(1))
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .create()
        .map_err(|e| anyhow!("raw publisher: {e:?}"))?;
    let subscribers = move || out_s.dynamic_config().number_of_subscribers();
    Ok((publisher, sub, subscribers))
}

fn raw_node() -> anyhow::Result<Node<ipc::Service>> {
    transport::iox2::quiet_logs();
    NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("creating iceoryx2 node: {e:?}"))
}

fn raw_send(p: &RawPub, bytes: &[u8]) -> anyhow::Result<()> {
    let s = p
        .loan_slice_uninit(bytes.len())
        .map_err(|e| anyhow!("raw loan: {e:?}"))?;
    s.write_from_slice(bytes)
        .send()
        .map_err(|e| anyhow!("raw send: {e:?}"))?;
    Ok(())
}

/// The same number of bytes through plain iceoryx2.
struct RawLink {
    publisher: RawPub,
    sub: RawSub,
    child: ChildGuard,
    payload: Vec<u8>,
    /// true: the measuring side also copies the echoed bytes out of shared memory
    /// (reads every cache line, as any receiver that uses the data must); a
    /// diagnostic next to `p50_ns_raw`, which only checks the length.
    copy_out: bool,
    inbuf: Vec<u8>,
    _node: Node<ipc::Service>,
}

impl RawLink {
    fn open(len: usize, copy_out: bool) -> anyhow::Result<Self> {
        let id = unique("raw");
        let node = raw_node()?;
        let (publisher, sub, subscribers) = raw_ports(&node, &id, false, len)?;
        let child = spawn_child("raw-echo", &format!("{id}:{len}"))?;
        let deadline = Instant::now() + Duration::from_secs(20);
        while subscribers() == 0 {
            if Instant::now() > deadline {
                bail!("raw echo process did not subscribe");
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok(RawLink {
            publisher,
            sub,
            child,
            payload: (0..len).map(|i| i as u8).collect(),
            copy_out,
            inbuf: vec![0; len],
            _node: node,
        })
    }
    fn round_trip(&mut self) -> anyhow::Result<u64> {
        let start = Instant::now();
        raw_send(&self.publisher, &self.payload)?;
        let limit = start + Duration::from_secs(5);
        let mut spins = 0u32;
        loop {
            match self.sub.receive() {
                Ok(Some(s)) => {
                    if s.payload().len() != self.payload.len() {
                        bail!("raw echo returned {} bytes", s.payload().len());
                    }
                    if self.copy_out {
                        self.inbuf.copy_from_slice(s.payload());
                        std::hint::black_box(&mut self.inbuf);
                    }
                    let end = Instant::now();
                    return Ok(end.duration_since(start).as_nanos() as u64);
                }
                Ok(None) => {}
                Err(e) => bail!("raw receive: {e:?}"),
            }
            spins = spins.wrapping_add(1);
            if spins & 4095 == 0 && Instant::now() > limit {
                bail!("raw echo process stopped answering");
            }
            std::hint::spin_loop();
        }
    }
    fn close(mut self) -> anyhow::Result<()> {
        raw_send(&self.publisher, &[])?;
        let _ = self.child.wait();
        Ok(())
    }
}

/// Socket frame: u16 LE length, then the envelope. The length prefix of a Unix-socket or TCP
/// message.
const LEN_PREFIX: usize = 2;
/// Buffer of one message: the prefix and at most `shared::MAX_FRAME` bytes.
type PrefixedBuf = [u8; LEN_PREFIX + shared::MAX_FRAME];

/// Encodes `m` right behind the length prefix in `out` and writes it with one syscall.
fn uds_send(
    s: &mut UnixStream,
    out: &mut PrefixedBuf,
    m: &Message,
    seq: u32,
) -> anyhow::Result<()> {
    let n = encode_message(m, seq, &mut out[LEN_PREFIX..])?;
    out[..LEN_PREFIX].copy_from_slice(&(n as u16).to_le_bytes());
    s.write_all(&out[..LEN_PREFIX + n])?;
    Ok(())
}

fn uds_send_raw(s: &mut UnixStream, frame: &[u8]) -> std::io::Result<()> {
    let mut out = (frame.len() as u16).to_le_bytes().to_vec();
    out.extend_from_slice(frame);
    s.write_all(&out)
}

/// Reads one length-prefixed frame into `buf` (usually one `read` syscall: the peer wrote it
/// with one) and returns its length; the envelope is `buf[LEN_PREFIX..][..len]`. For the Unix
/// socket and the TCP bounce. Ping-pong only: a second frame behind the first would be lost.
pub(crate) fn recv_prefixed(s: &mut impl Read, buf: &mut PrefixedBuf) -> std::io::Result<usize> {
    let mut have = 0;
    loop {
        let k = s.read(&mut buf[have..])?;
        if k == 0 {
            return Err(std::io::ErrorKind::UnexpectedEof.into());
        }
        have += k;
        if have >= LEN_PREFIX {
            let n = u16::from_le_bytes([buf[0], buf[1]]) as usize;
            if n > shared::MAX_FRAME {
                return Err(std::io::Error::other(format!(
                    "message of {n} bytes: at most {} are accepted",
                    shared::MAX_FRAME
                )));
            }
            if have >= LEN_PREFIX + n {
                return Ok(n);
            }
        }
    }
}

/// Envelope frames over a Unix domain stream socket (u16 length prefix, blocking
/// reads, one syscall per write and usually per read).
struct UdsLink {
    s: UnixStream,
    child: ChildGuard,
    out: PrefixedBuf,
    inbuf: PrefixedBuf,
    /// false: fixed envelope bytes bounced back unchanged (no encode, no decode):
    /// the socket's own cost, to set against `p50_ns_raw`.
    codec: bool,
    frame_len: usize,
}

impl UdsLink {
    fn open(codec: bool, frame_len: usize) -> anyhow::Result<Self> {
        let path = std::env::temp_dir().join(format!("{}.sock", unique("uds")));
        let _ = std::fs::remove_file(&path);
        let listener = UnixListener::bind(&path).context("binding the benchmark socket")?;
        let mode = if codec { "uds-echo" } else { "uds-bounce" };
        let child = spawn_child(mode, &path.to_string_lossy())?;
        let (s, _) = listener.accept().context("accepting the echo process")?;
        let _ = std::fs::remove_file(&path);
        s.set_read_timeout(Some(Duration::from_secs(5)))?;
        Ok(UdsLink {
            s,
            child,
            out: [0; LEN_PREFIX + shared::MAX_FRAME],
            inbuf: [0; LEN_PREFIX + shared::MAX_FRAME],
            codec,
            frame_len,
        })
    }
    fn round_trip(&mut self, i: u32) -> anyhow::Result<u64> {
        if !self.codec {
            return self.bounce();
        }
        let m = Message::Transition(sample_transition(i));
        let start = Instant::now();
        uds_send(&mut self.s, &mut self.out, &m, i)?;
        let k = recv_prefixed(&mut self.s, &mut self.inbuf)?;
        let ok = decode_transition(&self.inbuf[LEN_PREFIX..LEN_PREFIX + k]) == Some(i);
        let end = Instant::now();
        if !ok {
            bail!("echoed transition {i} did not decode (uds)");
        }
        Ok(end.duration_since(start).as_nanos() as u64)
    }
    fn bounce(&mut self) -> anyhow::Result<u64> {
        let n = self.frame_len;
        let start = Instant::now();
        self.out[..LEN_PREFIX].copy_from_slice(&(n as u16).to_le_bytes());
        self.s.write_all(&self.out[..LEN_PREFIX + n])?;
        let k = recv_prefixed(&mut self.s, &mut self.inbuf)?;
        let end = Instant::now();
        if k != n {
            bail!("bounced socket frame came back with {k} bytes instead of {n}");
        }
        Ok(end.duration_since(start).as_nanos() as u64)
    }
    fn close(mut self) -> anyhow::Result<()> {
        uds_send_raw(&mut self.s, &[])?;
        let _ = self.child.wait();
        Ok(())
    }
}

/// Sorted one-way latencies in ns of every variant, and the envelope's length.
struct Latencies {
    /// Envelope over the transport (encode + iceoryx2 + decode per hop).
    env: Vec<u64>,
    /// The same envelope bytes over the transport, no encode or decode.
    bounce: Vec<u64>,
    /// The same number of bytes over plain iceoryx2.
    raw: Vec<u64>,
    /// The same, the measuring side copying the bytes out of shared memory.
    raw_copy_out: Vec<u64>,
    /// Envelope over a Unix domain socket (encode + socket + decode per hop).
    uds: Vec<u64>,
    /// The same envelope bytes over the socket, no encode or decode.
    uds_raw: Vec<u64>,
    /// Envelope over Zenoh on loopback TCP (encode + Zenoh + decode per hop).
    zenoh: Vec<u64>,
    /// The same number of bytes over plain loopback TCP, no encode or decode: the floor under
    /// Zenoh.
    tcp: Vec<u64>,
    frame_len: usize,
}

/// Round trips of all eight variants, interleaved in blocks so that the load of
/// the machine (other processes) hits them alike. Returns sorted one-way
/// latencies (env, raw, uds) and the envelope length.
fn latencies(frames: usize) -> anyhow::Result<Latencies> {
    // Zenoh first: its session set-up has once taken over 30 s on this loaded machine, and the
    // socket echo processes give up after 30 s without a frame.
    let mut zenoh = over_zenoh::ZenohLink::open()?;
    let mut env = EnvLink::open(true)?;
    env.round_trip(0)?;
    let frame_len = env.frame_len;
    let mut bounce = EnvLink::open(false)?;
    let mut raw = RawLink::open(frame_len, false)?;
    let mut raw_copy = RawLink::open(frame_len, true)?;
    let mut uds = UdsLink::open(true, frame_len)?;
    let mut uds_raw = UdsLink::open(false, frame_len)?;
    let mut tcp = over_tcp::TcpLink::open(frame_len)?;
    let mut out: [Vec<u64>; 8] = Default::default();
    let blocks = frames.div_ceil(BLOCK).max(1);
    let per_block = frames.div_ceil(blocks);
    let warm = warmup(per_block).min(BLOCK_WARMUP);
    let mut i = 1u32;
    for _ in 0..blocks {
        for (v, times) in out.iter_mut().enumerate() {
            for k in 0..warm + per_block {
                let rtt = match v {
                    0 => env.round_trip(i)?,
                    1 => bounce.round_trip(i)?,
                    2 => raw.round_trip()?,
                    3 => uds.round_trip(i)?,
                    4 => uds_raw.round_trip(i)?,
                    5 => raw_copy.round_trip()?,
                    6 => tcp.round_trip()?,
                    _ => zenoh.round_trip(i)?,
                };
                i = i.wrapping_add(1);
                if k >= warm {
                    times.push(rtt);
                }
            }
        }
    }
    env.close()?;
    bounce.close()?;
    raw.close()?;
    raw_copy.close()?;
    uds.close()?;
    uds_raw.close()?;
    tcp.close()?;
    zenoh.close()?;
    let [e, b, r, u, ur, rc, t, z] = out;
    Ok(Latencies {
        env: halve_sorted(e),
        bounce: halve_sorted(b),
        raw: halve_sorted(r),
        raw_copy_out: halve_sorted(rc),
        uds: halve_sorted(u),
        uds_raw: halve_sorted(ur),
        zenoh: halve_sorted(z),
        tcp: halve_sorted(t),
        frame_len,
    })
}

/// Round trips per block of one variant in [`latencies`].
const BLOCK: usize = 1_000;
/// Warm-up round trips (discarded) at the start of every block.
const BLOCK_WARMUP: usize = 100;

/// Config of the throughput run: samples large enough for [`BATCH`] transitions.
/// The queue holds the whole window (plus the acknowledgements' slack) and only the
/// peer subscribes, which keeps the shared memory at ~35 MB (it fits a container's
/// default 64 MB /dev/shm).
fn throughput_config() -> Iox2Config {
    Iox2Config {
        max_frame: BATCH * (shared::MAX_FRAME / 2),
        buffer_size: WINDOW_LOANS as usize + 64,
        max_subscribers: 1,
        ..Iox2Config::default()
    }
}

/// CPU time this thread has used.
fn thread_cpu() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

/// `/proc/loadavg` as it reads (1, 5, 15-minute load, runnable/total tasks, last pid),
/// to read the figures against.
fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

/// The 1-minute load average of a `/proc/loadavg` line (-1 if unreadable).
fn load_1m(line: &str) -> f64 {
    line.split_whitespace()
        .next()
        .and_then(|v| v.parse().ok())
        .unwrap_or(-1.0)
}

pub(crate) struct Throughput {
    /// Decoded-valid samples per wall-clock second.
    rate: f64,
    /// Decoded-valid samples per CPU second of the receiving thread.
    rate_cpu: f64,
    /// Samples per CPU second of the sending (sim) thread, as it reported.
    rate_cpu_sim: f64,
    /// CPU seconds the receiving thread got per wall-clock second (1.0 = a whole core).
    cpu_share: f64,
    /// The same for the sending (sim) thread (its CPU over the receiver's wall time).
    cpu_share_sim: f64,
    lost: u64,
    bad: u64,
}

/// Tag of the sim's last frame in the flood: its thread CPU time in ns follows.
const CPU_TAG: &[u8; 4] = b"cpu:";

fn cpu_report(f: &[u8]) -> Option<u64> {
    let rest = f.strip_prefix(CPU_TAG.as_slice())?;
    Some(u64::from_le_bytes(<[u8; 8]>::try_from(rest).ok()?))
}

/// The flood: the sim process encodes and sends, this process drains and decodes.
fn throughput(total: u64) -> anyhow::Result<Throughput> {
    let id = unique("tput");
    let (mut tx, mut rx) = open_side(&id, Side::Trainer, &throughput_config())?;
    let child = spawn_child("iox2-flood", &format!("{id}:{total}"))?;
    tx.wait_for_peer(Duration::from_secs(20))?;
    throughput_over(&mut tx, &mut rx, child, total)
}

/// The measuring side of a throughput run over any carrier, once the flooding child is
/// subscribed: the same credits, counting and CPU figures for every carrier.
pub(crate) fn throughput_over(
    tx: &mut dyn FrameTx,
    rx: &mut dyn FrameRx,
    mut child: ChildGuard,
    total: u64,
) -> anyhow::Result<Throughput> {
    // Start signal: the flood begins when the sim sees our subscriber and this frame.
    tx.send(&0u64.to_le_bytes())?;
    let mut got = 0u64;
    let mut bad = 0u64;
    let mut acked = 0u64;
    let mut first: Option<(Instant, Duration)> = None;
    let mut last_rx = Instant::now();
    let mut sim_cpu_ns: Option<u64> = None;
    while got + bad < total {
        let n = rx.drain(&mut |f| match decode_transition(f) {
            Some(_) => got += 1,
            None => match cpu_report(f) {
                Some(c) => sim_cpu_ns = Some(c),
                None => bad += 1,
            },
        })?;
        if n > 0 {
            first.get_or_insert_with(|| (Instant::now(), thread_cpu()));
            last_rx = Instant::now();
        } else if last_rx.elapsed() > Duration::from_secs(5) {
            bail!("flood stalled after {got} samples");
        }
        if got + bad >= acked + WINDOW / 4 {
            acked = got + bad;
            tx.send(&acked.to_le_bytes())?;
        }
    }
    let (elapsed, cpu) = first
        .map(|(t, c)| (t.elapsed(), thread_cpu().saturating_sub(c)))
        .unwrap_or_default();
    let limit = Instant::now() + Duration::from_secs(5);
    while sim_cpu_ns.is_none() && Instant::now() < limit {
        rx.drain(&mut |f| {
            if let Some(c) = cpu_report(f) {
                sim_cpu_ns = Some(c);
            }
        })?;
        std::thread::sleep(Duration::from_micros(100));
    }
    tx.send(&[])?; // quit
    let _ = child.wait();
    let share = |c: Duration| {
        if elapsed.is_zero() {
            0.0
        } else {
            c.as_secs_f64() / elapsed.as_secs_f64()
        }
    };
    let per = |d: Duration| {
        if d.is_zero() {
            0.0
        } else {
            got as f64 / d.as_secs_f64()
        }
    };
    Ok(Throughput {
        rate: per(elapsed),
        rate_cpu: per(cpu),
        rate_cpu_sim: sim_cpu_ns.map_or(0.0, |c| per(Duration::from_nanos(c))),
        cpu_share: share(cpu),
        cpu_share_sim: share(Duration::from_nanos(sim_cpu_ns.unwrap_or(0))),
        lost: rx.counts().lost,
        bad,
    })
}

/// Runs all variants and returns (and, with `json`, prints as one JSON line; else as text)
/// `p50_ns`, `p99_ns`, `samples_per_s`, `p50_ns_uds`, `p50_ns_raw` and details.
pub fn run_bench_transport(json: bool) -> anyhow::Result<serde_json::Value> {
    run_bench_with(BenchSizes::default(), json)
}

/// [`run_bench_transport`] with explicit sizes (tests use small ones).
pub fn run_bench_with(sizes: BenchSizes, json: bool) -> anyhow::Result<serde_json::Value> {
    let load_start = loadavg();
    let lat = latencies(sizes.round_trips)?;
    let (env, raw, uds, frame_len) = (&lat.env, &lat.raw, &lat.uds, lat.frame_len);
    let load_mid = loadavg();
    let tp = throughput(sizes.throughput_samples)?;
    let tp_zenoh = over_zenoh::throughput(sizes.throughput_samples)?;
    let load_end = loadavg();
    let (rate, lost, bad) = (tp.rate, tp.lost, tp.bad);
    let p50 = percentile(env, 0.5);
    let p50_raw = percentile(raw, 0.5);
    let p50_uds = percentile(uds, 0.5);
    let p50_uds_raw = percentile(&lat.uds_raw, 0.5);
    let codec = codec_cost()?;
    let codec_ns = codec.encode_ns + codec.decode_ns;
    let floor = p50_raw as f64 + codec_ns;
    let ratio = |a: f64, b: f64| {
        if b > 0.0 {
            (a / b * 100.0).round() / 100.0
        } else {
            0.0
        }
    };
    let v = json!({
        "p50_ns": p50,
        "p99_ns": percentile(env, 0.99),
        "samples_per_s": rate.round() as u64,
        "p50_ns_uds": p50_uds,
        "p99_ns_uds": percentile(uds, 0.99),
        "p50_ns_raw": p50_raw,
        "p99_ns_raw": percentile(raw, 0.99),
        "p50_ns_transport_only": percentile(&lat.bounce, 0.5),
        "p99_ns_transport_only": percentile(&lat.bounce, 0.99),
        "p50_ns_uds_transport_only": p50_uds_raw,
        "p50_ns_raw_copy_out": percentile(&lat.raw_copy_out, 0.5),
        "encode_ns_in_process": codec.encode_ns.round(),
        "decode_ns_in_process": codec.decode_ns.round(),
        "p50_floor_ns": floor.round(),
        "ratio_p50_vs_raw": ratio(p50 as f64, p50_raw as f64),
        "ratio_floor_vs_raw": ratio(floor, p50_raw as f64),
        "ratio_uds_vs_p50": ratio(p50_uds as f64, p50 as f64),
        "ratio_uds_vs_raw_no_codec": ratio(p50_uds_raw as f64, p50_raw as f64),
        "frame_bytes": frame_len,
        "round_trips": sizes.round_trips,
        "latency_method": "round-trip echo halved, one monotonic clock; iceoryx2 sides busy-poll, UDS blocking reads; an envelope hop is encode (into the loan) + transfer + decode (in place); p50_floor_ns = p50_ns_raw + in-process encode + decode medians",
        "throughput_batch_per_loan": BATCH,
        "throughput_samples": sizes.throughput_samples,
        "throughput_lost": lost,
        "throughput_bad_frames": bad,
        "samples_per_cpu_s_trainer": tp.rate_cpu.round() as u64,
        "samples_per_cpu_s_sim": tp.rate_cpu_sim.round() as u64,
        "throughput_trainer_cpu_share": (tp.cpu_share * 1000.0).round() / 1000.0,
        "throughput_sim_cpu_share": (tp.cpu_share_sim * 1000.0).round() / 1000.0,
        "load_average_1m": load_1m(&load_mid),
        "loadavg_start": load_start,
        "loadavg_after_latency": load_mid,
        "loadavg_end": load_end,
        "cpus": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0),
        "goal_p50_vs_raw": p50 as f64 <= 1.5 * p50_raw as f64,
        "goal_5x_below_uds": 5 * p50 <= p50_uds,
        "goal_1m_samples_per_s": rate >= 1_000_000.0,
    });
    // The Zenoh figures (one object of their own: one `json!` of every field passes the macro's
    // recursion limit).
    let p50_zenoh = percentile(&lat.zenoh, 0.5);
    let zenoh = json!({
        "p50_ns_zenoh": p50_zenoh,
        "p99_ns_zenoh": percentile(&lat.zenoh, 0.99),
        "zenoh_settings": over_zenoh::Settings::defaults().name(),
        "p50_ns_tcp": percentile(&lat.tcp, 0.5),
        "p99_ns_tcp": percentile(&lat.tcp, 0.99),
        "samples_per_s_zenoh": tp_zenoh.rate.round() as u64,
        "samples_per_cpu_s_trainer_zenoh": tp_zenoh.rate_cpu.round() as u64,
        "samples_per_cpu_s_sim_zenoh": tp_zenoh.rate_cpu_sim.round() as u64,
        "throughput_trainer_cpu_share_zenoh": (tp_zenoh.cpu_share * 1000.0).round() / 1000.0,
        "throughput_sim_cpu_share_zenoh": (tp_zenoh.cpu_share_sim * 1000.0).round() / 1000.0,
        "throughput_lost_zenoh": tp_zenoh.lost,
        "throughput_bad_frames_zenoh": tp_zenoh.bad,
        "ratio_zenoh_vs_p50": ratio(p50_zenoh as f64, p50 as f64),
        "goal_zenoh_p50_50us": p50_zenoh <= 50_000,
        "goal_zenoh_200k_samples_per_s": tp_zenoh.rate >= 200_000.0,
    });
    let mut v = v;
    if let (Some(all), Some(z)) = (v.as_object_mut(), zenoh.as_object()) {
        all.extend(z.clone());
    }
    if json {
        println!("{v}");
    } else {
        println!(
            "iceoryx2 envelope: p50 {} ns, p99 {} ns ({} B frames)\nraw iceoryx2:      p50 {} ns\nunix socket:       p50 {} ns\nzenoh (tcp):       p50 {} ns, {:.0} samples/s\nthroughput:        {:.0} samples/s ({} per loan, {} lost)",
            p50,
            percentile(env, 0.99),
            frame_len,
            p50_raw,
            p50_uds,
            p50_zenoh,
            tp_zenoh.rate,
            rate,
            BATCH,
            lost
        );
    }
    Ok(v)
}

/// If this process was started as the benchmark's second process (first argument
/// [`CHILD_ARG`]), runs it and exits; otherwise returns at once. Call it first in `main`.
pub fn maybe_run_child() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some(CHILD_ARG) {
        std::process::exit(child_main(&args[2..]));
    }
}

/// Entry of the second process: `MODE ARG` (see the `transport-bench-child` binary).
/// Returns the exit status.
pub fn child_main(args: &[String]) -> i32 {
    let (mode, arg) = match args {
        [m, a, ..] => (m.as_str(), a.as_str()),
        _ => {
            eprintln!(
                "usage: transport-bench-child iox2-echo|iox2-bounce|raw-echo|uds-echo|uds-bounce|iox2-flood|zenoh-echo|zenoh-flood|tcp-bounce ARG"
            );
            return 2;
        }
    };
    let r = match mode {
        "iox2-echo" => child_iox2_echo(arg),
        "iox2-bounce" => child_iox2_bounce(arg),
        "raw-echo" => child_raw_echo(arg),
        "uds-echo" => child_uds_echo(arg),
        "uds-bounce" => child_uds_bounce(arg),
        "iox2-flood" => child_flood(arg),
        "zenoh-echo" => over_zenoh::child_echo(arg),
        "zenoh-flood" => over_zenoh::child_flood(arg),
        "tcp-bounce" => over_tcp::child_bounce(arg),
        other => Err(anyhow!(
            "unknown mode {other:?}; accepted: iox2-echo, iox2-bounce, raw-echo, uds-echo, uds-bounce, iox2-flood, zenoh-echo, zenoh-flood, tcp-bounce"
        )),
    };
    match r {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("transport-bench-child {mode}: {e:#}");
            1
        }
    }
}

/// The echo side's loop: opens the sim side of `id` and hands every frame to `answer` from inside
/// the drain callback (so a frame is answered where the transport holds it, in shared memory) until
/// an empty frame ends it. `answer` says whether it replied.
fn echo_loop(
    id: &str,
    mut answer: impl FnMut(&mut transport::iox2::Iox2Tx, &[u8]) -> anyhow::Result<bool>,
) -> anyhow::Result<()> {
    let (mut tx, mut rx) = open_side(id, Side::Sim, &Iox2Config::default())?;
    tx.wait_for_peer(Duration::from_secs(20))?;
    let mut idle = Idle::new();
    let mut spins = 0u32;
    loop {
        let mut quit = false;
        let mut answered = false;
        let mut failed = None;
        rx.drain(&mut |f| {
            if f.is_empty() {
                quit = true;
            } else {
                match answer(&mut tx, f) {
                    Ok(a) => answered |= a,
                    Err(e) => {
                        failed.get_or_insert(e);
                    }
                }
            }
        })?;
        if let Some(e) = failed {
            return Err(e);
        }
        if quit {
            return Ok(());
        }
        if answered {
            idle.busy();
        }
        spins = spins.wrapping_add(1);
        if spins & 0xFFFF == 0 && rx.peer_state() == transport::iox2::PeerState::Gone {
            bail!("the measuring process is gone");
        }
        idle.wait();
    }
}

/// Decodes each transition in place and answers it with a new envelope encoded straight into the
/// reply's loan.
fn child_iox2_echo(id: &str) -> anyhow::Result<()> {
    let mut seq = 0u32;
    echo_loop(id, |tx, f| {
        let Ok((_, t)) = shared::decode_transition(f, RUN, key()) else {
            return Ok(false);
        };
        seq += 1;
        let m = Message::Transition(t);
        tx.send_with(|buf| encode_message(&m, seq, buf))?;
        Ok(true)
    })
}

/// Echoes every frame back unchanged (no decode, no encode): straight from the received sample
/// into the reply's loan (one copy).
fn child_iox2_bounce(id: &str) -> anyhow::Result<()> {
    echo_loop(id, |tx, f| {
        tx.send(f)?;
        Ok(true)
    })
}

fn child_flood(arg: &str) -> anyhow::Result<()> {
    let (id, total) = arg
        .rsplit_once(':')
        .ok_or_else(|| anyhow!("iox2-flood wants ID:COUNT, got {arg:?}"))?;
    let total: u64 = total.parse().context("iox2-flood COUNT")?;
    let (mut tx, mut rx) = open_side(id, Side::Sim, &throughput_config())?;
    tx.wait_for_peer(Duration::from_secs(20))?;
    flood_over(&mut tx, &mut rx, &|rx: &Iox2Rx| rx.peer_state(), total)
}

/// The flooding side of a throughput run over any carrier (`state` tells whether the measuring
/// process is still there).
pub(crate) fn flood_over<R: FrameRx>(
    tx: &mut dyn FrameTx,
    rx: &mut R,
    state: &dyn Fn(&R) -> transport::PeerState,
    total: u64,
) -> anyhow::Result<()> {
    let mut acked: Option<u64> = None;
    let mut sent = 0u64;
    let mut frames = vec![[0u8; shared::MAX_FRAME]; BATCH];
    let mut lens = [0usize; BATCH];
    // Transitions made up front: the sim's cost here is the codec and the transport,
    // not this benchmark's synthetic data.
    let pool: Vec<Message> = (0..1000)
        .map(|i| Message::Transition(sample_transition(i)))
        .collect();
    let deadline = Instant::now() + Duration::from_secs(120);
    let mut cpu0: Option<Duration> = None;
    while sent < total {
        rx.drain(&mut |f| {
            if let Ok(b) = <[u8; 8]>::try_from(f) {
                let a = u64::from_le_bytes(b);
                acked = Some(acked.map_or(a, |x| x.max(a)));
            }
        })?;
        let Some(a) = acked else {
            std::hint::spin_loop();
            continue;
        };
        if sent - a.min(sent) + BATCH as u64 > WINDOW {
            if Instant::now() > deadline || state(rx) == transport::PeerState::Gone {
                bail!("the measuring process stopped acknowledging");
            }
            std::hint::spin_loop();
            continue;
        }
        cpu0.get_or_insert_with(thread_cpu);
        let k = (total - sent).min(BATCH as u64) as usize;
        for j in 0..k {
            let i = sent + j as u64;
            lens[j] = encode_message(&pool[i as usize % pool.len()], i as u32, &mut frames[j])?;
        }
        let refs: Vec<&[u8]> = (0..k).map(|j| &frames[j][..lens[j]]).collect();
        tx.send_batch(&refs)?;
        sent += k as u64;
    }
    let cpu = thread_cpu().saturating_sub(cpu0.unwrap_or_default());
    let mut report = CPU_TAG.to_vec();
    report.extend_from_slice(&(cpu.as_nanos() as u64).to_le_bytes());
    tx.send(&report)?;
    // Stay until the parent has drained everything and says quit (or is gone).
    let limit = Instant::now() + Duration::from_secs(30);
    let mut quit = false;
    while !quit && state(rx) == transport::PeerState::Alive && Instant::now() < limit {
        rx.drain(&mut |f| quit |= f.is_empty())?;
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}

fn child_raw_echo(arg: &str) -> anyhow::Result<()> {
    let (id, len) = arg
        .rsplit_once(':')
        .ok_or_else(|| anyhow!("raw-echo wants ID:LEN, got {arg:?}"))?;
    let len: usize = len.parse().context("raw-echo LEN")?;
    let node = raw_node()?;
    let (publisher, sub, subscribers) = raw_ports(&node, id, true, len)?;
    let deadline = Instant::now() + Duration::from_secs(20);
    while subscribers() == 0 {
        if Instant::now() > deadline {
            bail!("the measuring process did not subscribe");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let mut idle = Idle::new();
    let started = Instant::now();
    loop {
        match sub.receive() {
            Ok(Some(s)) => {
                idle.busy();
                let p = s.payload();
                if p.is_empty() {
                    return Ok(());
                }
                // Straight from the received sample into the loan: one copy, as the
                // transport's bounce does.
                raw_send(&publisher, &p[..p.len().min(len)])?;
            }
            Ok(None) => {
                if idle.last.elapsed() > Duration::from_secs(60) && started.elapsed().as_secs() > 60
                {
                    bail!("no ping for a minute");
                }
                idle.wait();
            }
            Err(e) => bail!("raw receive: {e:?}"),
        }
    }
}

fn child_uds_echo(path: &str) -> anyhow::Result<()> {
    let mut s = UnixStream::connect(path).with_context(|| format!("connecting to {path}"))?;
    s.set_read_timeout(Some(Duration::from_secs(30)))?;
    let mut buf: PrefixedBuf = [0; LEN_PREFIX + shared::MAX_FRAME];
    let mut out: PrefixedBuf = [0; LEN_PREFIX + shared::MAX_FRAME];
    let mut seq = 0u32;
    loop {
        let n = recv_prefixed(&mut s, &mut buf)?;
        if n == 0 {
            return Ok(());
        }
        let frame = &buf[LEN_PREFIX..LEN_PREFIX + n];
        if let Ok((_, t)) = shared::decode_transition(frame, RUN, key()) {
            seq += 1;
            uds_send(&mut s, &mut out, &Message::Transition(t), seq)?;
        }
    }
}

/// Echoes every socket frame back unchanged (no decode, no encode).
fn child_uds_bounce(path: &str) -> anyhow::Result<()> {
    let mut s = UnixStream::connect(path).with_context(|| format!("connecting to {path}"))?;
    s.set_read_timeout(Some(Duration::from_secs(30)))?;
    let mut buf: PrefixedBuf = [0; LEN_PREFIX + shared::MAX_FRAME];
    loop {
        let n = recv_prefixed(&mut s, &mut buf)?;
        if n == 0 {
            return Ok(());
        }
        s.write_all(&buf[..LEN_PREFIX + n])?;
    }
}
