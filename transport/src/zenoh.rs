//! Frames between hosts over Zenoh (TCP, or mutual TLS: [`crate::zenoh_tls`]), for robots on
//! other machines than the trainer.
//!
//! iceoryx2 ([`crate::iox2`]) needs both sides on one host's shared memory; this carrier moves
//! the same envelope frames over a TCP connection instead. Nothing above the carrier changes:
//! every frame is still authenticated and replay-checked by the envelope (`docs/wire.md`), and the
//! lockstep protocol is the same. iceoryx2 stays the default on one machine.
//!
//! Key expressions per run (`docs/transport.md`, "Zenoh"):
//! `cma/<run_id>/up/<host>` (one per robot host; the trainer subscribes to `cma/<run_id>/up/*`)
//! and `cma/<run_id>/down` (the trainer publishes, every robot host subscribes). Liveliness
//! tokens `cma/<run_id>/alive/<side>/<host>` tell each side which peers are connected.
//!
//! Every sample carries a [`SampleMeta`] attachment: the publisher's random id, a per-publisher
//! sequence number and the number of frames packed in the sample (the layout of
//! [`crate::batch`], shared with iceoryx2). So the receiver counts what its ring dropped
//! (`lost`), what came out of order (`reordered`), batches that do not add up (`malformed`), and
//! refuses samples above its maximum before any byte reaches the decoder (`oversize`), exactly as
//! over iceoryx2 ([`crate::RxCounts`]).
//!
//! Zenoh is async inside (its own tokio runtime); this module uses only its sync API
//! ([`Wait`]) and ring-channel handlers, so [`FrameRx::drain`] never blocks and the sim and the
//! trainer keep their single-threaded loops.

use crate::iox2::Side;
use crate::seq::SeqTracker;
pub use crate::zenoh_tls::TlsFiles;
use crate::{FrameRx, FrameTx, PeerState, RxCounts, TransportError};
use ::zenoh::handlers::{RingChannel, RingChannelHandler};
use ::zenoh::liveliness::LivelinessToken;
use ::zenoh::pubsub::{Publisher, Subscriber};
use ::zenoh::qos::CongestionControl;
use ::zenoh::sample::{Sample, SampleKind};
use ::zenoh::{Config, Session, Wait};
use std::cell::RefCell;
use std::collections::BTreeMap;
use std::hash::{BuildHasher, Hasher};
use std::rc::Rc;
use std::time::{Duration, Instant};

/// Attachment of every sample: `[publisher id, sequence number, frames in this sample]`, each
/// u64 LE (24 bytes). The id is random per publisher (Zenoh's own source ids are an unstable API),
/// the sequence number starts at 1 and grows by one per sample, and a frame count of 1 means the
/// payload is one raw envelope, n > 1 means n length-prefixed envelopes ([`crate::batch`]).
pub type SampleMeta = [u64; 3];

const META_BYTES: usize = 24;

fn meta_bytes(m: &SampleMeta) -> [u8; META_BYTES] {
    let mut b = [0u8; META_BYTES];
    for (dst, v) in b.chunks_exact_mut(8).zip(m) {
        dst.copy_from_slice(&v.to_le_bytes());
    }
    b
}

/// The attachment's fields, or `None` when it is missing or not 24 bytes (a foreign publisher).
fn parse_meta(sample: &Sample) -> Option<SampleMeta> {
    let raw = sample.attachment()?.to_bytes();
    if raw.len() != META_BYTES {
        return None;
    }
    let mut m = [0u64; 3];
    for (v, src) in m.iter_mut().zip(raw.chunks_exact(8)) {
        let mut b = [0u8; 8];
        b.copy_from_slice(src);
        *v = u64::from_le_bytes(b);
    }
    Some(m)
}

/// Whether this process listens for the other side or connects to it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Endpoint {
    /// Accept connections on this endpoint (`tcp/0.0.0.0:7447`): the trainer, which the robot
    /// hosts reach. A Zenoh peer.
    Listen(String),
    /// Connect to this endpoint (`tcp/10.0.0.5:7447`): a robot host. A Zenoh client (it routes
    /// through the trainer, never to the other robot hosts), retrying until the trainer is up.
    Connect(String),
}

impl Endpoint {
    /// The endpoint string (`tcp/<addr>:<port>`).
    pub fn locator(&self) -> &str {
        match self {
            Endpoint::Listen(s) | Endpoint::Connect(s) => s,
        }
    }
}

/// Settings of one side. Both sides of a run use the same `max_frame`.
#[derive(Debug, Clone)]
pub struct ZenohConfig {
    /// Where to listen or what to connect to.
    pub endpoint: Endpoint,
    /// This side's host name: names the robot host's `up` key expression and its liveliness
    /// token (the trainer's token is always `trainer`). Letters, digits, `-`, `_` and `.`.
    pub host: String,
    /// Samples the receiver's ring holds before it drops the oldest (counted in `lost`). 4096, as
    /// iceoryx2's queue: a lockstep policy burst many times over.
    pub buffer_size: usize,
    /// Largest sample payload in bytes: larger sends fail with `TooLarge`, larger received samples
    /// are refused unread (`oversize`); `send_batch` packs up to this. Default `shared::MAX_FRAME`.
    pub max_frame: usize,
    /// Publish with Zenoh's express flag (each sample leaves at once instead of waiting to be
    /// batched with others by Zenoh): lower latency; `send_batch` already packs a step's frames.
    /// Matters on Zenoh's ordinary transport only (`lowlatency` off): the low-latency one has no
    /// queue to wait in.
    pub express: bool,
    /// Use Zenoh's low-latency unicast transport (on by default): a put is written to the socket
    /// on the calling thread instead of being queued for Zenoh's send task, one thread wake-up
    /// fewer per hop (loopback p50 about 20% lower, measured in `docs/transport.md`).
    /// It needs Zenoh's QoS off (all our samples have one priority anyway) and does not
    /// fragment, so `max_frame` must be at most [`LOWLATENCY_MAX_FRAME`]. Both sides of a link
    /// must ask for it; a peer that does not (another Zenoh program) gets Zenoh's ordinary
    /// transport on its link, negotiated at connection time.
    pub lowlatency: bool,
    /// How long [`ZenohRx::wait`] polls the ring before it blocks. Zero (the default) blocks at
    /// once: a polling receiver takes the core Zenoh's delivery threads need (on 2 cores a 50 µs
    /// poll made the loopback round trip slower, not faster); a short poll can save the wake-up
    /// of a blocked receiver where cores are free.
    pub poll_before_wait: Duration,
    /// The TLS files for a `tls/` endpoint (required there, refused with `tcp/`).
    pub tls: Option<TlsFiles>,
}

/// The largest `max_frame` with [`ZenohConfig::lowlatency`]: Zenoh's low-latency transport sends
/// each sample in one message of at most 65,535 bytes (its batch size), and this leaves room for
/// the attachment and Zenoh's headers.
pub const LOWLATENCY_MAX_FRAME: usize = 64_000;

impl ZenohConfig {
    /// Defaults for `endpoint` and `host`.
    pub fn new(endpoint: Endpoint, host: &str) -> Self {
        ZenohConfig {
            endpoint,
            host: host.to_string(),
            buffer_size: 4096,
            max_frame: shared::MAX_FRAME,
            express: true,
            lowlatency: true,
            poll_before_wait: Duration::ZERO,
            tls: None,
        }
    }

    /// The same with TLS files (for a `tls/` endpoint).
    pub fn with_tls(mut self, files: TlsFiles) -> Self {
        self.tls = Some(files);
        self
    }
}

fn setup(what: &str, e: impl std::fmt::Display) -> TransportError {
    TransportError::Setup(format!("{what}: {e}"))
}

/// Checks an endpoint given on a command line or in a config: `tcp/<addr>:<port>`, or
/// `tls/<addr>:<port>` (mutual TLS, [`crate::zenoh_tls`]). The error says what was wrong and what
/// is accepted.
pub fn check_endpoint(s: &str) -> Result<(), String> {
    let accepted = "expected tcp/<address>:<port> or tls/<address>:<port>, e.g. \
                    tcp/127.0.0.1:7447 or tls/0.0.0.0:7447";
    let Some(rest) = s.strip_prefix("tcp/").or_else(|| s.strip_prefix("tls/")) else {
        return Err(format!(
            "{s:?} is not a Zenoh endpoint this build accepts: {accepted}"
        ));
    };
    let Some((addr, port)) = rest.rsplit_once(':') else {
        return Err(format!("{s:?} has no port: {accepted}"));
    };
    if addr.is_empty() || port.parse::<u16>().is_err() {
        return Err(format!("{s:?}: address or port is not valid: {accepted}"));
    }
    Ok(())
}

/// Checks a host name: one key-expression chunk of letters, digits, `-`, `_` and `.`.
pub fn check_host(host: &str) -> Result<(), String> {
    if host.is_empty()
        || host.len() > 64
        || !host
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_' || b == b'.')
    {
        return Err(format!(
            "host name {host:?} is not accepted: 1 to 64 letters, digits, '-', '_' or '.'"
        ));
    }
    Ok(())
}

/// The `up` key expression of robot host `host` in run `run_id`.
pub fn up_key(run_id: &str, host: &str) -> String {
    format!("cma/{run_id}/up/{host}")
}

/// The robot host of an `up` key expression (`cma/<run_id>/up/<host>`: the last chunk), or `None`
/// for any other key.
pub fn host_of(key: &str) -> Option<&str> {
    let (head, host) = key.rsplit_once('/')?;
    head.ends_with("/up").then_some(host)
}

/// The `down` key expression of run `run_id`.
pub fn down_key(run_id: &str) -> String {
    format!("cma/{run_id}/down")
}

/// The liveliness token of `side` on `host` in run `run_id`.
pub fn alive_key(run_id: &str, side: Side, host: &str) -> String {
    let s = match side {
        Side::Sim => "sim",
        Side::Trainer => "trainer",
    };
    format!("cma/{run_id}/alive/{s}/{host}")
}

/// The Zenoh configuration of one side: no multicast scouting or gossip (the endpoint is the
/// only way in or out), listening only where asked.
fn session_config(cfg: &ZenohConfig) -> Result<Config, TransportError> {
    let loc = cfg.endpoint.locator();
    check_endpoint(loc).map_err(TransportError::Setup)?;
    let json_loc = json_string(loc);
    let mut c = Config::default();
    let set = |c: &mut Config, k: &str, v: &str| {
        c.insert_json5(k, v)
            .map_err(|e| setup(&format!("zenoh config {k} = {v}"), e))
    };
    match (crate::zenoh_tls::is_tls(loc), &cfg.tls) {
        (true, Some(f)) => {
            crate::zenoh_tls::apply(&mut c, f, matches!(cfg.endpoint, Endpoint::Listen(_)))?
        }
        (true, None) => {
            return Err(TransportError::Setup(format!(
                "{loc}: a tls/ endpoint needs the TLS files (the CA certificate, this side's \
                 certificate and its private key)"
            )))
        }
        (false, Some(_)) => {
            return Err(TransportError::Setup(format!(
                "{loc}: TLS files were given for a tcp/ endpoint; use tls/<address>:<port>"
            )))
        }
        (false, None) => {}
    }
    if cfg.lowlatency {
        // Zenoh refuses low latency with QoS on.
        set(&mut c, "transport/unicast/qos/enabled", "false")?;
        set(&mut c, "transport/unicast/lowlatency", "true")?;
    }
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(&mut c, "scouting/gossip/enabled", "false")?;
    match &cfg.endpoint {
        Endpoint::Listen(_) => {
            set(&mut c, "mode", "\"peer\"")?;
            set(&mut c, "listen/endpoints", &format!("[{json_loc}]"))?;
            set(&mut c, "connect/endpoints", "[]")?;
        }
        Endpoint::Connect(_) => {
            set(&mut c, "mode", "\"client\"")?;
            set(&mut c, "listen/endpoints", "[]")?;
            set(&mut c, "connect/endpoints", &format!("[{json_loc}]"))?;
            // Keep trying while the trainer is not up yet instead of failing the open.
            set(&mut c, "connect/exit_on_failure", "false")?;
            set(&mut c, "connect/timeout_ms", "-1")?;
        }
    }
    Ok(c)
}

/// `s` as a JSON string literal (endpoints hold only printable ASCII after [`check_endpoint`];
/// TLS file paths no control characters).
pub(crate) fn json_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        if c == '"' || c == '\\' {
            out.push('\\');
        }
        out.push(c);
    }
    out.push('"');
    out
}

/// A random 64-bit publisher id (std's randomly keyed SipHash of nothing): two publishers of one
/// key (a restarted host, a tool) keep separate sequence counts at the receiver.
fn random_id() -> u64 {
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u64(crate::host_seq_start());
    h.finish()
}

/// The session of this process plus what it knows of its peers' liveliness tokens.
struct Link {
    session: Session,
    _token: LivelinessToken,
    peers: Subscriber<RingChannelHandler<Sample>>,
    /// Last known state per peer host (true: its token is there).
    seen: RefCell<BTreeMap<String, bool>>,
}

impl Link {
    /// Takes in the liveliness changes that arrived since the last call.
    fn refresh(&self) {
        let mut seen = self.seen.borrow_mut();
        while let Ok(Some(s)) = self.peers.try_recv() {
            let host = s
                .key_expr()
                .as_str()
                .rsplit('/')
                .next()
                .unwrap_or_default()
                .to_string();
            seen.insert(host, s.kind() == SampleKind::Put);
        }
    }

    fn state(&self) -> PeerState {
        self.refresh();
        let seen = self.seen.borrow();
        if seen.values().any(|&alive| alive) {
            PeerState::Alive
        } else if seen.is_empty() {
            PeerState::NotSeen
        } else {
            PeerState::Gone
        }
    }

    fn host_state(&self, host: &str) -> PeerState {
        self.refresh();
        match self.seen.borrow().get(host) {
            None => PeerState::NotSeen,
            Some(true) => PeerState::Alive,
            Some(false) => PeerState::Gone,
        }
    }
}

/// Sending half: publishes on this side's key expression.
pub struct ZenohTx {
    link: Rc<Link>,
    publisher: Publisher<'static>,
    id: u64,
    seq: u64,
    max_frame: usize,
}

/// Receiving half: a ring-channel subscriber on the other side's key expression(s).
pub struct ZenohRx {
    link: Rc<Link>,
    subscriber: Subscriber<RingChannelHandler<Sample>>,
    /// A sample [`ZenohRx::wait`] took off the ring; `drain` hands it out first.
    pending: Option<Sample>,
    /// How long `wait` polls before it blocks ([`ZenohConfig::poll_before_wait`]).
    poll_before_wait: Duration,
    /// `drain` fails with `Disconnected` once the peer is gone ([`ZenohRx::end_when_peer_gone`]).
    end_when_gone: bool,
    seqs: SeqTracker<u64>,
    max_frame: usize,
    counts: RxCounts,
}

/// Opens `side` of run `run_id`. A robot host (`Side::Sim`) publishes `cma/<run_id>/up/<host>`
/// and subscribes to `cma/<run_id>/down`; the trainer publishes `down` and subscribes to
/// `cma/<run_id>/up/*` (every robot host). Returns once the session is open; the peer may come
/// later (see [`ZenohTx::wait_for_peer`]).
pub fn open_side(
    run_id: &str,
    side: Side,
    cfg: &ZenohConfig,
) -> Result<(ZenohTx, ZenohRx), TransportError> {
    if cfg.max_frame < 4 || cfg.max_frame > u16::MAX as usize || cfg.buffer_size == 0 {
        return Err(TransportError::Setup(format!(
            "max_frame must be 4..=65535 bytes and buffer_size >= 1 (got {} and {})",
            cfg.max_frame, cfg.buffer_size
        )));
    }
    if cfg.lowlatency && cfg.max_frame > LOWLATENCY_MAX_FRAME {
        return Err(TransportError::Setup(format!(
            "max_frame {} is too large for Zenoh's low-latency transport, which does not \
             fragment: at most {LOWLATENCY_MAX_FRAME} bytes with lowlatency on, up to 65535 \
             with it off",
            cfg.max_frame
        )));
    }
    check_host(&cfg.host).map_err(TransportError::Setup)?;
    let session = ::zenoh::open(session_config(cfg)?).wait().map_err(|e| {
        setup(
            &format!("opening a Zenoh session on {}", cfg.endpoint.locator()),
            e,
        )
    })?;
    let (tx_key, rx_key, token_host, peer_side) = match side {
        Side::Sim => (
            up_key(run_id, &cfg.host),
            down_key(run_id),
            cfg.host.as_str(),
            Side::Trainer,
        ),
        Side::Trainer => (
            down_key(run_id),
            format!("cma/{run_id}/up/*"),
            "trainer",
            Side::Sim,
        ),
    };
    // The data subscriber first: a peer that sees our token then already routes to it
    // (declarations go out in order), so nothing it sends after seeing us is lost.
    let subscriber = session
        .declare_subscriber(rx_key.clone())
        .with(RingChannel::new(cfg.buffer_size))
        .wait()
        .map_err(|e| setup(&format!("subscriber on {rx_key}"), e))?;
    let token = session
        .liveliness()
        .declare_token(alive_key(run_id, side, token_host))
        .wait()
        .map_err(|e| setup("declaring the liveliness token", e))?;
    let peers = session
        .liveliness()
        .declare_subscriber(alive_key(run_id, peer_side, "*"))
        .history(true)
        .with(RingChannel::new(256))
        .wait()
        .map_err(|e| setup("subscribing to the peers' liveliness", e))?;
    let publisher = declare_publisher(&session, &tx_key, cfg)?;
    let link = Rc::new(Link {
        session,
        _token: token,
        peers,
        seen: RefCell::new(BTreeMap::new()),
    });
    Ok((
        ZenohTx {
            link: link.clone(),
            publisher,
            id: random_id(),
            seq: 0,
            max_frame: cfg.max_frame,
        },
        ZenohRx {
            link,
            subscriber,
            pending: None,
            poll_before_wait: cfg.poll_before_wait,
            end_when_gone: false,
            seqs: SeqTracker::default(),
            max_frame: cfg.max_frame,
            counts: RxCounts::default(),
        },
    ))
}

fn declare_publisher(
    session: &Session,
    key: &str,
    cfg: &ZenohConfig,
) -> Result<Publisher<'static>, TransportError> {
    session
        .declare_publisher(key.to_string())
        // Lossless while the link is up: lockstep must not lose a frame to a momentarily full
        // queue (a full receiver ring still drops the oldest, and that is counted).
        .congestion_control(CongestionControl::Block)
        .express(cfg.express)
        .wait()
        .map_err(|e| setup(&format!("publisher on {key}"), e))
}

impl ZenohTx {
    /// Whether a subscriber matches this side's key expression right now.
    pub fn matched(&self) -> bool {
        self.publisher
            .matching_status()
            .wait()
            .map(|s| s.matching())
            .unwrap_or(false)
    }

    /// Waits until a peer's liveliness token is seen and a subscriber matches our key
    /// expression, so nothing sent afterwards is lost to an absent subscriber (no history).
    pub fn wait_for_peer(&self, timeout: Duration) -> Result<(), TransportError> {
        let start = Instant::now();
        loop {
            if self.link.state() == PeerState::Alive && self.matched() {
                return Ok(());
            }
            if start.elapsed() > timeout {
                return Err(TransportError::Disconnected(format!(
                    "no peer subscribed to {} within {timeout:?}",
                    self.publisher.key_expr()
                )));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Whether a peer is connected (see [`ZenohRx::peer_state`]).
    pub fn peer_alive(&self) -> bool {
        self.link.state() == PeerState::Alive
    }

    fn put(&mut self, payload: Vec<u8>, frames: usize) -> Result<(), TransportError> {
        let seq = self.seq.wrapping_add(1);
        let meta = meta_bytes(&[self.id, seq, frames as u64]);
        self.publisher
            .put(payload)
            .attachment(meta.to_vec())
            .wait()
            .map_err(|e| TransportError::Disconnected(format!("zenoh put failed: {e}")))?;
        self.seq = seq;
        Ok(())
    }

    fn check_len(&self, len: usize) -> Result<(), TransportError> {
        if len > self.max_frame {
            return Err(TransportError::TooLarge {
                len,
                max: self.max_frame,
            });
        }
        Ok(())
    }
}

impl FrameTx for ZenohTx {
    fn send(&mut self, frame: &[u8]) -> Result<(), TransportError> {
        self.check_len(frame.len())?;
        self.put(frame.to_vec(), 1)
    }

    /// Several frames per sample, length-prefixed, packed up to `max_frame` bytes
    /// ([`crate::batch`], as over iceoryx2). Returns the samples sent.
    fn send_batch(&mut self, frames: &[&[u8]]) -> Result<usize, TransportError> {
        let max = self.max_frame;
        crate::batch::for_each_delivery(frames, max, |fs, _| match fs {
            [f] => self.send(f),
            _ => self.put(crate::batch::pack_to_vec(fs), fs.len()),
        })
    }
}

impl ZenohRx {
    /// `NotSeen` until a peer's liveliness token appears; `Alive` while at least one is there;
    /// `Gone` once every peer seen has gone (its process ended or its connection dropped: Zenoh
    /// removes a closed session's tokens at once, a silent network after its lease).
    pub fn peer_state(&self) -> PeerState {
        self.link.state()
    }

    /// Whether a peer is connected.
    pub fn peer_alive(&self) -> bool {
        self.peer_state() == PeerState::Alive
    }

    /// The state of one peer host (the trainer: a robot host's name; a robot host: `trainer`).
    pub fn host_state(&self, host: &str) -> PeerState {
        self.link.host_state(host)
    }

    /// The peer hosts whose tokens are there now, sorted.
    pub fn hosts_alive(&self) -> Vec<String> {
        self.link.refresh();
        self.link
            .seen
            .borrow()
            .iter()
            .filter(|(_, &a)| a)
            .map(|(h, _)| h.clone())
            .collect()
    }

    /// Makes an empty `drain` fail with `Disconnected` once the peer is `Gone`, as a closed
    /// iceoryx2 service or in-process channel does: a robot host's loop then ends with its
    /// trainer instead of waiting out its heartbeat timeout (a TCP peer leaves no closed channel).
    pub fn end_when_peer_gone(mut self) -> Self {
        self.end_when_gone = true;
        self
    }

    /// Blocks until a sample is there or `timeout` has passed; true if one is (the next `drain`
    /// hands it out). Zenoh delivers on its own threads, so a receiver that busy-polls `drain`
    /// competes with them for the cores; one that waits here lets them run (on a loaded 2-core
    /// machine busy-polling made the loopback round trip milliseconds instead of tens of µs).
    /// With [`ZenohConfig::poll_before_wait`] it polls the ring that long first.
    pub fn wait(&mut self, timeout: Duration) -> bool {
        if self.pending.is_some() {
            return true;
        }
        let mut timeout = timeout;
        if !self.poll_before_wait.is_zero() {
            let start = Instant::now();
            let poll = self.poll_before_wait.min(timeout);
            loop {
                if let Ok(Some(s)) = self.subscriber.try_recv() {
                    self.pending = Some(s);
                    return true;
                }
                if start.elapsed() >= poll {
                    break;
                }
                std::hint::spin_loop();
            }
            timeout = timeout.saturating_sub(start.elapsed());
        }
        match self.subscriber.recv_timeout(timeout) {
            Ok(Some(s)) => {
                self.pending = Some(s);
                true
            }
            _ => false,
        }
    }

    /// Takes one sample's frames to `f` with the sample's key expression: counts, size check,
    /// unpacking. Returns the frames handed out.
    fn take(&mut self, sample: Sample, f: &mut dyn FnMut(&str, &[u8])) -> usize {
        let meta = parse_meta(&sample);
        if let Some([publisher, seq, _]) = meta {
            self.seqs.note(publisher, seq, &mut self.counts);
        }
        let payload = sample.payload();
        if payload.len() > self.max_frame {
            // Longer than any sample our sender makes: refused unread.
            self.counts.oversize = self.counts.oversize.saturating_add(1);
            return 0;
        }
        let bytes = payload.to_bytes();
        let count = match meta {
            Some([_, _, count]) => count,
            None => {
                // No header of ours: a foreign publisher. Its bytes go on as one frame,
                // for the decoder to reject.
                self.counts.malformed = self.counts.malformed.saturating_add(1);
                1
            }
        };
        let key = sample.key_expr().as_str();
        let (got, malformed) = crate::batch::unpack(&bytes, count, &mut |fr| f(key, fr));
        if malformed {
            self.counts.malformed = self.counts.malformed.saturating_add(1);
        }
        got
    }

    /// [`FrameRx::drain`] that also says which key expression each frame came on: the trainer
    /// tells the robot hosts apart by it (`cma/<run_id>/up/<host>`, see [`host_of`]). The key is
    /// the publisher's claim, like everything unauthenticated; frames are still judged by the
    /// envelope.
    pub fn drain_keyed(&mut self, f: &mut dyn FnMut(&str, &[u8])) -> Result<usize, TransportError> {
        let mut n = 0;
        if let Some(s) = self.pending.take() {
            n += self.take(s, f);
        }
        loop {
            let sample = match self.subscriber.try_recv() {
                Ok(Some(s)) => s,
                Ok(None)
                    if n == 0 && self.end_when_gone && self.peer_state() == PeerState::Gone =>
                {
                    return Err(TransportError::Disconnected(
                        "the peer's Zenoh session is gone".into(),
                    ))
                }
                Ok(None) => return Ok(n),
                // Frames already handed out count; the error shows again next call.
                Err(_) if n > 0 => return Ok(n),
                Err(e) => {
                    return Err(TransportError::Disconnected(format!(
                        "zenoh receive failed: {e}"
                    )))
                }
            };
            n += self.take(sample, f);
        }
    }

    /// This process's Zenoh session id (diagnostics).
    pub fn session_id(&self) -> String {
        self.link.session.zid().to_string()
    }
}

impl FrameRx for ZenohRx {
    fn counts(&self) -> RxCounts {
        self.counts
    }

    fn drain(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<usize, TransportError> {
        self.drain_keyed(&mut |_, fr| f(fr))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A port nobody listens on right now (the OS picks it; released before Zenoh binds it).
    fn free_port() -> u16 {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    }

    fn run_id(tag: &str) -> String {
        format!("z{}-{tag}", std::process::id())
    }

    /// A trainer listening on a free port and one robot host `h0` connected to it, both
    /// subscribed and matched.
    fn pair(tag: &str) -> (String, String, (ZenohTx, ZenohRx), (ZenohTx, ZenohRx)) {
        let id = run_id(tag);
        let ep = format!("tcp/127.0.0.1:{}", free_port());
        let trainer = open_side(
            &id,
            Side::Trainer,
            &ZenohConfig::new(Endpoint::Listen(ep.clone()), "trainer"),
        )
        .unwrap();
        let sim = open_side(
            &id,
            Side::Sim,
            &ZenohConfig::new(Endpoint::Connect(ep.clone()), "h0"),
        )
        .unwrap();
        trainer.0.wait_for_peer(Duration::from_secs(20)).unwrap();
        sim.0.wait_for_peer(Duration::from_secs(20)).unwrap();
        (id, ep, trainer, sim)
    }

    /// Frames of every size up to `shared::MAX_FRAME` cross both ways between a trainer and a
    /// robot host with these low-latency settings, in order, and `wait` sees them.
    fn exchange(tag: &str, trainer_ll: bool, host_ll: bool) {
        let id = run_id(tag);
        let ep = format!("tcp/127.0.0.1:{}", free_port());
        let with = |e: Endpoint, host: &str, ll: bool| ZenohConfig {
            lowlatency: ll,
            poll_before_wait: Duration::from_micros(20),
            ..ZenohConfig::new(e, host)
        };
        let (mut ttx, mut trx) = open_side(
            &id,
            Side::Trainer,
            &with(Endpoint::Listen(ep.clone()), "trainer", trainer_ll),
        )
        .unwrap();
        let (mut stx, mut srx) =
            open_side(&id, Side::Sim, &with(Endpoint::Connect(ep), "h0", host_ll)).unwrap();
        ttx.wait_for_peer(Duration::from_secs(20)).unwrap();
        stx.wait_for_peer(Duration::from_secs(20)).unwrap();
        let frames: Vec<Vec<u8>> = (0..300usize)
            .map(|i| vec![(i % 251) as u8; 1 + i * (shared::MAX_FRAME - 1) / 299])
            .collect();
        for f in &frames {
            ttx.send(f).unwrap();
        }
        assert!(srx.wait(Duration::from_secs(20)));
        assert_eq!(drain_until(&mut srx, 300), frames);
        let refs: Vec<&[u8]> = frames.iter().map(|v| v.as_slice()).collect();
        stx.send_batch(&refs).unwrap();
        assert!(trx.wait(Duration::from_secs(20)));
        assert_eq!(drain_until(&mut trx, 300), frames);
        assert_eq!(trx.counts(), RxCounts::default());
        assert_eq!(srx.counts(), RxCounts::default());
    }

    #[test]
    fn lowlatency_links_carry_frames_and_fall_back_when_one_side_does_not_ask() {
        exchange("ll", true, true);
        exchange("llmix", true, false);
    }

    #[test]
    fn lowlatency_refuses_frames_zenoh_would_have_to_fragment() {
        let cfg = ZenohConfig {
            lowlatency: true,
            max_frame: LOWLATENCY_MAX_FRAME + 1,
            ..ZenohConfig::new(Endpoint::Connect("tcp/127.0.0.1:1".into()), "h0")
        };
        match open_side("r", Side::Sim, &cfg) {
            Err(TransportError::Setup(e)) => {
                assert!(e.contains("at most 64000 bytes"), "{e}")
            }
            other => panic!("expected a setup error, got {:?}", other.map(|_| ())),
        }
    }

    fn drain_until(rx: &mut ZenohRx, want: usize) -> Vec<Vec<u8>> {
        let start = Instant::now();
        let mut got = Vec::new();
        while got.len() < want && start.elapsed() < Duration::from_secs(20) {
            rx.drain(&mut |f| got.push(f.to_vec())).unwrap();
            std::thread::sleep(Duration::from_micros(200));
        }
        got
    }

    /// A bare Zenoh client on `ep` publishing on `key`: a foreign process that knows the run.
    fn foreign(ep: &str, key: &str) -> (Session, Publisher<'static>) {
        let mut c = Config::default();
        c.insert_json5("mode", "\"client\"").unwrap();
        c.insert_json5("scouting/multicast/enabled", "false")
            .unwrap();
        c.insert_json5("connect/endpoints", &format!("[\"{ep}\"]"))
            .unwrap();
        let s = ::zenoh::open(c).wait().unwrap();
        let p = s.declare_publisher(key.to_string()).wait().unwrap();
        let start = Instant::now();
        while !p.matching_status().wait().unwrap().matching() {
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "no subscriber on {key}"
            );
            std::thread::sleep(Duration::from_millis(2));
        }
        (s, p)
    }

    #[test]
    fn frames_cross_both_ways_whole_in_order_and_batched() {
        let (id, _ep, (mut ttx, mut trx), (mut stx, mut srx)) = pair("order");
        for i in 0..500u32 {
            stx.send(&i.to_le_bytes()).unwrap();
        }
        let batch: Vec<Vec<u8>> = (0..50u8).map(|i| vec![i; 1 + i as usize]).collect();
        let refs: Vec<&[u8]> = batch.iter().map(|v| v.as_slice()).collect();
        let samples = stx.send_batch(&refs).unwrap();
        assert!(samples > 1 && samples < 50, "packed into {samples} samples");
        let got = drain_until(&mut trx, 550);
        assert_eq!(got.len(), 550);
        for (i, f) in got[..500].iter().enumerate() {
            assert_eq!(f.as_slice(), &(i as u32).to_le_bytes());
        }
        assert_eq!(&got[500..], batch.as_slice());
        // A lockstep policy burst the other way: 300 chunks of the largest frame.
        let chunk: Vec<Vec<u8>> = (0..300u32)
            .map(|i| {
                let mut c = vec![(i % 251) as u8; shared::MAX_FRAME];
                c[..4].copy_from_slice(&i.to_le_bytes());
                c
            })
            .collect();
        for c in &chunk {
            ttx.send(c).unwrap();
        }
        assert_eq!(drain_until(&mut srx, 300), chunk);
        assert_eq!(trx.counts(), RxCounts::default());
        assert_eq!(srx.counts(), RxCounts::default());
        assert_eq!(trx.hosts_alive(), vec!["h0".to_string()]);
        stx.send(&[7]).unwrap();
        let start = Instant::now();
        let mut keyed = Vec::new();
        while keyed.is_empty() && start.elapsed() < Duration::from_secs(20) {
            trx.drain_keyed(&mut |k, f| keyed.push((k.to_string(), f.to_vec())))
                .unwrap();
        }
        assert_eq!(keyed, vec![(up_key(&id, "h0"), vec![7])]);
        assert_eq!(host_of(&keyed[0].0), Some("h0"));
        assert_eq!(host_of(&down_key(&id)), None);
        assert_eq!(srx.host_state("trainer"), PeerState::Alive);
        // Too large a frame is refused, not truncated, and uses no sequence number.
        assert!(matches!(
            stx.send(&vec![0; shared::MAX_FRAME + 1]),
            Err(TransportError::TooLarge { .. })
        ));
        stx.send(&[1]).unwrap();
        assert_eq!(drain_until(&mut trx, 1), vec![vec![1]]);
        assert_eq!(trx.counts().lost, 0);
    }

    #[test]
    fn a_foreign_publishers_oversize_garbage_and_replays_are_counted() {
        let (id, ep, (_ttx, _trx), (_stx, mut srx)) = pair("foreign");
        let (_s, p) = foreign(&ep, &down_key(&id));
        let put = |payload: Vec<u8>, meta: Option<SampleMeta>| match meta {
            Some(m) => p
                .put(payload)
                .attachment(meta_bytes(&m).to_vec())
                .wait()
                .unwrap(),
            None => p.put(payload).wait().unwrap(),
        };
        // Oversize with a valid header: refused before decoding.
        put(vec![1; shared::MAX_FRAME + 1], Some([9, 1, 1]));
        // No header at all: passed on whole, counted malformed.
        put(vec![2; 5], None);
        // A batch whose prefixes do not add up.
        put(vec![3, 0, 1, 2, 3, 200, 9], Some([9, 5, 5]));
        // The same sample again (a replay), then a gap of 10.
        put(vec![4], Some([9, 6, 1]));
        put(vec![4], Some([9, 6, 1]));
        put(vec![5], Some([9, 17, 1]));
        let got = drain_until(&mut srx, 6);
        assert_eq!(
            got,
            vec![
                vec![2; 5],
                vec![1, 2, 3],
                vec![200, 9],
                vec![4],
                vec![4],
                vec![5]
            ],
            "everything but the oversize sample reaches the decoder"
        );
        let c = srx.counts();
        assert_eq!(c.oversize, 1);
        assert_eq!(c.malformed, 2);
        assert_eq!(c.reordered, 1);
        assert_eq!(
            c.lost,
            3 + 10,
            "1 -> 5 and 6 -> 17 (hostile numbers only add)"
        );
    }

    #[test]
    fn peer_state_follows_the_peer_session() {
        let id = run_id("peer");
        let ep = format!("tcp/127.0.0.1:{}", free_port());
        let (ttx, trx) = open_side(
            &id,
            Side::Trainer,
            &ZenohConfig::new(Endpoint::Listen(ep.clone()), "trainer"),
        )
        .unwrap();
        assert_eq!(trx.peer_state(), PeerState::NotSeen);
        let a = open_side(
            &id,
            Side::Sim,
            &ZenohConfig::new(Endpoint::Connect(ep.clone()), "a"),
        )
        .unwrap();
        let b = open_side(
            &id,
            Side::Sim,
            &ZenohConfig::new(Endpoint::Connect(ep.clone()), "b"),
        )
        .unwrap();
        let start = Instant::now();
        while trx.hosts_alive().len() < 2 && start.elapsed() < Duration::from_secs(20) {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(trx.hosts_alive(), vec!["a".to_string(), "b".to_string()]);
        assert!(ttx.peer_alive());
        drop(a);
        let start = Instant::now();
        while trx.host_state("a") != PeerState::Gone && start.elapsed() < Duration::from_secs(20) {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(trx.host_state("a"), PeerState::Gone);
        assert_eq!(trx.peer_state(), PeerState::Alive, "b is still there");
        // a restarts: Alive again.
        let a = open_side(
            &id,
            Side::Sim,
            &ZenohConfig::new(Endpoint::Connect(ep.clone()), "a"),
        )
        .unwrap();
        let start = Instant::now();
        while trx.host_state("a") != PeerState::Alive && start.elapsed() < Duration::from_secs(20) {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(trx.host_state("a"), PeerState::Alive);
        assert_eq!(trx.host_state("b"), PeerState::Alive);
        assert_eq!(trx.host_state("c"), PeerState::NotSeen, "never seen");
        drop(a);
        drop(b);
        let start = Instant::now();
        while trx.peer_state() != PeerState::Gone && start.elapsed() < Duration::from_secs(20) {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(trx.peer_state(), PeerState::Gone);
    }

    #[test]
    fn bad_endpoints_and_host_names_say_what_is_accepted() {
        for bad in [
            "127.0.0.1:7447",
            "tcp/127.0.0.1",
            "tcp/:7447",
            "tcp/h:99999",
            "udp/h:1",
        ] {
            let e = check_endpoint(bad).unwrap_err();
            assert!(e.contains(bad) && e.contains("tcp/<address>:<port>"), "{e}");
        }
        check_endpoint("tcp/127.0.0.1:7447").unwrap();
        check_endpoint("tcp/[::1]:7447").unwrap();
        for bad in ["", "a/b", "a*", "$x", &"x".repeat(65)] {
            assert!(check_host(bad).is_err(), "{bad:?}");
        }
        check_host("robot-host_2.lab").unwrap();
        let cfg = ZenohConfig::new(Endpoint::Connect("tcp/127.0.0.1:1".into()), "no/slash");
        assert!(matches!(
            open_side("r", Side::Sim, &cfg),
            Err(TransportError::Setup(_))
        ));
    }
}
