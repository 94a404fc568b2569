//! Frames between processes over iceoryx2 publish-subscribe (shared memory, no daemon).
//!
//! Two services per run (architecture.md, "Services"):
//! `cma/<run_id>/up` (sim -> trainer) and `cma/<run_id>/down` (trainer -> sim).
//! Each payload is a `[u8]` slice holding one whole `shared` envelope (or, from
//! [`Iox2Tx::send_batch`], several length-prefixed envelopes; the receiver unpacks
//! them so [`FrameRx::drain`] always yields single envelopes). The receiver reads
//! the frame in place in shared memory; the sender writes it once into its loan.
//!
//! Every sample carries a [`FrameMeta`] user header: a per-publisher sequence
//! number, so the receiver can count samples the bounded queue dropped
//! ([`Iox2Rx::lost`]), and the number of frames packed in the sample.
//!
//! Liveness: each side runs an iceoryx2 node named `cma/<run_id>/sim` or
//! `cma/<run_id>/trainer`. iceoryx2 monitors every node with an OS-held lock, so a
//! SIGKILLed process shows up as a dead node at once; [`Iox2Rx::peer_alive`] asks
//! at most every [`Iox2Config::liveness_poll`] and removes the dead peer's stale
//! resources when it sees them. Opening a side first removes the stale resources
//! of every dead node ([`cleanup_stale`]), so shared memory left by killed
//! processes never blocks a new run.

use crate::seq::SeqTracker;
pub use crate::PeerState;
use crate::{FrameRx, FrameTx, RxCounts, TransportError};
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::node::NodeView;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::cell::Cell;
use std::rc::Rc;
use std::sync::Once;
use std::time::{Duration, Instant};

/// User header of every sample: `[sequence number, frames in this sample, bytes used]`.
///
/// The sequence number starts at 1 for each publisher and grows by one per
/// sample, so a gap at the receiver is exactly the number of samples the
/// subscriber queue dropped. A frame count of 1 means the payload is one raw
/// envelope; n > 1 means n envelopes, each preceded by its length (u16 LE).
/// Bytes used is how much of the payload holds frames: [`Iox2Tx::send_with`]
/// loans `max_frame` bytes before it knows the encoded length (iceoryx2 cannot
/// shrink a loan). A value of 0 or above the payload length means the whole payload.
pub type FrameMeta = [u64; 3];

/// The part of `payload` that `meta` says holds frames.
fn used<'a>(payload: &'a [u8], meta: &FrameMeta) -> &'a [u8] {
    match usize::try_from(meta[2]) {
        Ok(n) if n > 0 && n <= payload.len() => &payload[..n],
        _ => payload,
    }
}

/// Which process this is. The node names and the direction of the services follow from it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The robots' side (sim-host): publishes `up`, subscribes `down`.
    Sim,
    /// The cloud (host-trainer): publishes `down`, subscribes `up`.
    Trainer,
}

impl Side {
    fn name(self) -> &'static str {
        match self {
            Side::Sim => "sim",
            Side::Trainer => "trainer",
        }
    }
    fn peer(self) -> Side {
        match self {
            Side::Sim => Side::Trainer,
            Side::Trainer => Side::Sim,
        }
    }
}

/// Sizes of the two services. Both sides of a run must use the same values
/// (the service is created by whichever side comes first and the other opens it).
#[derive(Debug, Clone)]
pub struct Iox2Config {
    /// Samples each subscriber can hold before the oldest is dropped (and counted
    /// in [`Iox2Rx::lost`]). 4096 holds a lockstep burst of a full policy
    /// (about 300 chunks of 1 KB) plus map tiles many times over.
    pub buffer_size: usize,
    /// Largest sample payload in bytes; larger sends fail with `TooLarge`.
    /// Default `shared::MAX_FRAME`; [`Iox2Tx::send_batch`] packs up to this size.
    pub max_frame: usize,
    /// Publishers per service: the real one, plus room for a restarted process
    /// whose dead predecessor is not cleaned yet, and for tools and tests.
    pub max_publishers: usize,
    /// Subscribers per service (the peer, plus tools and tests).
    pub max_subscribers: usize,
    /// How often [`Iox2Rx::peer_alive`] really asks iceoryx2 (it caches in between).
    pub liveness_poll: Duration,
}

impl Default for Iox2Config {
    fn default() -> Self {
        Iox2Config {
            buffer_size: 4096,
            max_frame: shared::MAX_FRAME,
            max_publishers: 4,
            max_subscribers: 3,
            liveness_poll: Duration::from_millis(100),
        }
    }
}

fn setup(what: &str, e: impl std::fmt::Debug) -> TransportError {
    TransportError::Setup(format!("{what}: {e:?}"))
}

/// Sets iceoryx2's log level from `IOX2_LOG_LEVEL`, or to errors only (silences the
/// "no config file found, using defaults" warning on every start).
pub fn quiet_logs() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| set_log_level_from_env_or(LogLevel::Error));
}

/// The iceoryx2 node name of `side` in run `run_id`.
pub fn node_name(run_id: &str, side: Side) -> String {
    format!("cma/{run_id}/{}", side.name())
}

/// The service names `(up, down)` of run `run_id`.
pub fn service_names(run_id: &str) -> (String, String) {
    (format!("cma/{run_id}/up"), format!("cma/{run_id}/down"))
}

/// What [`cleanup_stale`] found.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes whose shared memory, ports and service registrations were removed.
    pub removed: usize,
    /// Dead nodes that could not be removed (no permission, or another process is at it).
    pub failed: usize,
}

/// Removes the stale resources (shared memory in /dev/shm, files in /tmp/iceoryx2,
/// port registrations in services) of every dead iceoryx2 node on this machine.
/// Called by [`open_sim_side`] and [`open_trainer_side`] before they open the services.
pub fn cleanup_stale() -> Result<CleanupReport, TransportError> {
    quiet_logs();
    let mut report = CleanupReport::default();
    Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            match view.try_remove_stale_resources() {
                Ok(()) => report.removed += 1,
                Err(_) => report.failed += 1,
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| setup("listing iceoryx2 nodes", e))?;
    Ok(report)
}

/// Whether a live process has `side` of run `run_id` open (its node is alive).
/// A restarted trainer uses it to attach to a sim that survived the old trainer.
pub fn side_running(run_id: &str, side: Side) -> bool {
    quiet_logs();
    let name = node_name(run_id, side);
    let mut alive = false;
    let _ = Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Alive(view) = state {
            if is_named(view.details(), &name) {
                alive = true;
                return CallbackProgression::Stop;
            }
        }
        CallbackProgression::Continue
    });
    alive
}

/// The node of this process plus the cached view of the peer.
struct Link {
    node: Node<ipc::Service>,
    peer_name: String,
    poll: Duration,
    last_poll: Cell<Option<Instant>>,
    state: Cell<PeerState>,
}

impl Link {
    fn peer_state(&self) -> PeerState {
        let now = Instant::now();
        if let Some(t) = self.last_poll.get() {
            if now.duration_since(t) < self.poll {
                return self.state.get();
            }
        }
        self.last_poll.set(Some(now));
        let mut alive = false;
        let listed = Node::<ipc::Service>::list(self.node.config(), |state| {
            match state {
                NodeState::Alive(view) if is_named(view.details(), &self.peer_name) => {
                    alive = true;
                    return CallbackProgression::Stop;
                }
                NodeState::Dead(view) if is_named(view.details(), &self.peer_name) => {
                    // Free the dead peer's ports so a restarted peer connects cleanly.
                    let _ = view.try_remove_stale_resources();
                }
                _ => {}
            }
            CallbackProgression::Continue
        });
        let next = match (listed.is_ok(), alive, self.state.get()) {
            (_, true, _) => PeerState::Alive,
            // Listing failed: keep the last answer rather than guess.
            (false, false, s) => s,
            (true, false, PeerState::NotSeen) => PeerState::NotSeen,
            (true, false, _) => PeerState::Gone,
        };
        self.state.set(next);
        next
    }
}

fn is_named(details: &Option<iceoryx2::node::NodeDetails>, name: &str) -> bool {
    details.as_ref().map(|d| d.name().as_str() == name) == Some(true)
}

/// Sending half: publishes frames on one service.
pub struct Iox2Tx {
    link: Rc<Link>,
    service: PubSubFactory<ipc::Service, [u8], FrameMeta>,
    publisher: Publisher<ipc::Service, [u8], FrameMeta>,
    max_frame: usize,
    seq: u64,
}

/// Receiving half: subscribes to one service.
pub struct Iox2Rx {
    link: Rc<Link>,
    subscriber: Subscriber<ipc::Service, [u8], FrameMeta>,
    /// Last sequence number seen per publisher.
    seqs: SeqTracker<UniquePublisherId>,
    /// Samples longer than this are refused before anyone reads them.
    max_frame: usize,
    counts: RxCounts,
}

/// Opens the sim's side of run `run_id`: publishes on `cma/<run_id>/up`,
/// subscribes to `cma/<run_id>/down`. Removes stale resources of dead nodes first.
pub fn open_sim_side(run_id: &str) -> Result<(Iox2Tx, Iox2Rx), TransportError> {
    open_side(run_id, Side::Sim, &Iox2Config::default())
}

/// Opens the trainer's side of run `run_id`: publishes on `cma/<run_id>/down`,
/// subscribes to `cma/<run_id>/up`. Removes stale resources of dead nodes first.
pub fn open_trainer_side(run_id: &str) -> Result<(Iox2Tx, Iox2Rx), TransportError> {
    open_side(run_id, Side::Trainer, &Iox2Config::default())
}

/// Opens either side with explicit sizes.
pub fn open_side(
    run_id: &str,
    side: Side,
    cfg: &Iox2Config,
) -> Result<(Iox2Tx, Iox2Rx), TransportError> {
    quiet_logs();
    if cfg.max_frame < 4 || cfg.buffer_size == 0 {
        return Err(TransportError::Setup(format!(
            "max_frame must be >= 4 bytes and buffer_size >= 1 (got {} and {})",
            cfg.max_frame, cfg.buffer_size
        )));
    }
    cleanup_stale()?;
    let name = NodeName::new(&node_name(run_id, side))
        .map_err(|e| setup(&format!("node name for run id {run_id:?}"), e))?;
    let node = NodeBuilder::new()
        .name(&name)
        // Signals are the process's business (see `process::stop_flag`), not the transport's.
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| setup("creating the iceoryx2 node", e))?;
    let (up, down) = service_names(run_id);
    let (tx_name, rx_name) = match side {
        Side::Sim => (up, down),
        Side::Trainer => (down, up),
    };
    let rx_service = pubsub(&node, &rx_name, cfg)?;
    let tx_service = pubsub(&node, &tx_name, cfg)?;
    let subscriber = rx_service
        .subscriber_builder()
        .buffer_size(cfg.buffer_size)
        .create()
        .map_err(|e| setup(&format!("subscriber on {rx_name}"), e))?;
    let publisher = tx_service
        .publisher_builder()
        .initial_max_slice_len(cfg.max_frame)
        .allocation_strategy(AllocationStrategy::Static)
        // A full subscriber queue drops its oldest sample rather than block the
        // sender: a robot never waits for the cloud (the receiver counts the loss).
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(|e| setup(&format!("publisher on {tx_name}"), e))?;
    let link = Rc::new(Link {
        node,
        peer_name: node_name(run_id, side.peer()),
        poll: cfg.liveness_poll,
        last_poll: Cell::new(None),
        state: Cell::new(PeerState::NotSeen),
    });
    Ok((
        Iox2Tx {
            link: link.clone(),
            service: tx_service,
            publisher,
            max_frame: cfg.max_frame,
            seq: 0,
        },
        Iox2Rx {
            link,
            subscriber,
            seqs: SeqTracker::default(),
            max_frame: cfg.max_frame,
            counts: RxCounts::default(),
        },
    ))
}

/// One of the two services of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// `cma/<run_id>/up`, sim -> trainer.
    Up,
    /// `cma/<run_id>/down`, trainer -> sim.
    Down,
}

/// A publisher on one service of run `run_id` from a node named `node_label`
/// (not a side's name): tools, and tests that play a foreign process
/// publishing on a run's services. Its `peer_alive` watches the side that
/// subscribes to `dir`.
pub fn open_tx(
    run_id: &str,
    dir: Direction,
    node_label: &str,
    cfg: &Iox2Config,
) -> Result<Iox2Tx, TransportError> {
    quiet_logs();
    cleanup_stale()?;
    let name =
        NodeName::new(node_label).map_err(|e| setup(&format!("node name {node_label:?}"), e))?;
    let node = NodeBuilder::new()
        .name(&name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| setup("creating the iceoryx2 node", e))?;
    let (up, down) = service_names(run_id);
    let (svc, reader) = match dir {
        Direction::Up => (up, Side::Trainer),
        Direction::Down => (down, Side::Sim),
    };
    let service = pubsub(&node, &svc, cfg)?;
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(cfg.max_frame)
        .allocation_strategy(AllocationStrategy::Static)
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(|e| setup(&format!("publisher on {svc}"), e))?;
    Ok(Iox2Tx {
        link: Rc::new(Link {
            node,
            peer_name: node_name(run_id, reader),
            poll: cfg.liveness_poll,
            last_poll: Cell::new(None),
            state: Cell::new(PeerState::NotSeen),
        }),
        service,
        publisher,
        max_frame: cfg.max_frame,
        seq: 0,
    })
}

fn pubsub(
    node: &Node<ipc::Service>,
    name: &str,
    cfg: &Iox2Config,
) -> Result<PubSubFactory<ipc::Service, [u8], FrameMeta>, TransportError> {
    let service_name =
        ServiceName::new(name).map_err(|e| setup(&format!("service name {name:?}"), e))?;
    node.service_builder(&service_name)
        .publish_subscribe::<[u8]>()
        .user_header::<FrameMeta>()
        .subscriber_max_buffer_size(cfg.buffer_size)
        .max_publishers(cfg.max_publishers)
        .max_subscribers(cfg.max_subscribers)
        .enable_safe_overflow(true)
        .history_size(0)
        .open_or_create()
        .map_err(|e| setup(&format!("opening service {name}"), e))
}

impl Iox2Tx {
    /// Subscribers currently registered on this side's outgoing service.
    pub fn subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Waits until the peer process is alive and subscribed to our outgoing
    /// service, so nothing sent afterwards is lost to an absent subscriber
    /// (the services keep no history).
    pub fn wait_for_peer(&self, timeout: Duration) -> Result<(), TransportError> {
        let start = Instant::now();
        loop {
            if self.link.peer_state() == PeerState::Alive && self.subscribers() > 0 {
                return Ok(());
            }
            if start.elapsed() > timeout {
                return Err(TransportError::Disconnected(format!(
                    "no {} subscribed within {timeout:?}",
                    self.link.peer_name
                )));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Whether the peer process is alive (see [`Iox2Rx::peer_alive`]).
    pub fn peer_alive(&self) -> bool {
        self.link.peer_state() == PeerState::Alive
    }

    /// Encodes straight into shared memory: loans a `max_frame`-byte sample, lets
    /// `write` fill its first bytes (e.g. `shared::encode(.., buf)`) and return how
    /// many, and sends them (the header records the length). Saves the copy
    /// [`FrameTx::send`] makes from the caller's buffer. An error from `write` sends
    /// nothing and is returned as is.
    pub fn send_with<E, F>(&mut self, write: F) -> Result<usize, E>
    where
        F: FnOnce(&mut [u8]) -> Result<usize, E>,
        E: From<TransportError>,
    {
        let mut sample = self
            .publisher
            .loan_slice_uninit(self.max_frame)
            .map_err(|e| TransportError::Disconnected(format!("loan failed: {e:?}")))?;
        let uninit = sample.payload_mut();
        let cap = uninit.len();
        // SAFETY: the payload lies in a shared-memory mapping the OS created zero-filled
        // and that only ever holds bytes written since, so every byte is an initialised
        // u8 (iceoryx2 types it `MaybeUninit` because a typed payload may not be). `u8`
        // and `MaybeUninit<u8>` have the same layout; `buf` borrows the sample mutably
        // and ends before the sample is used again.
        let buf: &mut [u8] =
            unsafe { std::slice::from_raw_parts_mut(uninit.as_mut_ptr().cast::<u8>(), cap) };
        let n = write(buf)?;
        if n == 0 {
            return Err(TransportError::EmptyWrite.into());
        }
        if n > cap || n > u16::MAX as usize {
            return Err(TransportError::TooLarge { len: n, max: cap }.into());
        }
        self.seq = self.seq.wrapping_add(1);
        *sample.user_header_mut() = [self.seq, 1, n as u64];
        // SAFETY: all `cap` bytes are initialised (see above); `write` set the first `n`,
        // the receiver reads only those (header field 2).
        let sample = unsafe { sample.assume_init() };
        sample
            .send()
            .map_err(|e| TransportError::Disconnected(format!("send failed: {e:?}")))?;
        Ok(n)
    }
}

impl FrameTx for Iox2Tx {
    /// Sends several frames in one sample (one loan, one delivery), each preceded by
    /// its length as u16 LE. The receiver's `drain` hands them out one by one.
    /// Packs greedily up to `max_frame` bytes per sample; returns the samples sent.
    fn send_batch(&mut self, frames: &[&[u8]]) -> Result<usize, TransportError> {
        let max = self.max_frame.min(u16::MAX as usize);
        let publisher = &self.publisher;
        let seq = &mut self.seq;
        let max_frame = self.max_frame;
        crate::batch::for_each_delivery(frames, max, |fs, len| {
            if let [f] = fs {
                return send_one(publisher, seq, max_frame, f);
            }
            let mut sample = publisher
                .loan_slice_uninit(len)
                .map_err(|e| TransportError::Disconnected(format!("loan failed: {e:?}")))?;
            if crate::batch::pack_into(fs, sample.payload_mut()) != len {
                // Unreachable with a loan of `len` bytes; refuse rather than send uninitialised bytes.
                return Err(TransportError::TooLarge {
                    len,
                    max: max_frame,
                });
            }
            *seq = seq.wrapping_add(1);
            *sample.user_header_mut() = [*seq, fs.len() as u64, len as u64];
            // SAFETY: `pack_into` wrote all `len` bytes of the loan (checked above).
            let sample = unsafe { sample.assume_init() };
            sample
                .send()
                .map(|_| ())
                .map_err(|e| TransportError::Disconnected(format!("send failed: {e:?}")))
        })
    }

    fn send(&mut self, frame: &[u8]) -> Result<(), TransportError> {
        send_one(&self.publisher, &mut self.seq, self.max_frame, frame)
    }
}

/// One raw frame in one sample (`FrameTx::send`, and the single frames of a batch).
fn send_one(
    publisher: &Publisher<ipc::Service, [u8], FrameMeta>,
    seq: &mut u64,
    max_frame: usize,
    frame: &[u8],
) -> Result<(), TransportError> {
    if frame.len() > max_frame || frame.len() > u16::MAX as usize {
        return Err(TransportError::TooLarge {
            len: frame.len(),
            max: max_frame,
        });
    }
    let mut sample = publisher
        .loan_slice_uninit(frame.len())
        .map_err(|e| TransportError::Disconnected(format!("loan failed: {e:?}")))?;
    *seq = seq.wrapping_add(1);
    *sample.user_header_mut() = [*seq, 1, frame.len() as u64];
    sample
        .write_from_slice(frame)
        .send()
        .map_err(|e| TransportError::Disconnected(format!("send failed: {e:?}")))?;
    Ok(())
}

impl Iox2Rx {
    /// Whether the peer process is alive: its iceoryx2 node exists and its process
    /// holds the node's lock. A SIGKILLed peer reads false within
    /// [`Iox2Config::liveness_poll`] (100 ms by default). False before the peer first appears.
    pub fn peer_alive(&self) -> bool {
        self.link.peer_state() == PeerState::Alive
    }

    /// Like [`Iox2Rx::peer_alive`] but tells "not started yet" from "gone".
    pub fn peer_state(&self) -> PeerState {
        self.link.peer_state()
    }

    /// Samples dropped by the bounded subscriber queue so far (sequence gaps).
    pub fn lost(&self) -> u64 {
        self.counts.lost
    }

    /// Batched samples whose length prefixes did not add up (passed on as one frame each).
    pub fn malformed(&self) -> u64 {
        self.counts.malformed
    }
}

impl FrameRx for Iox2Rx {
    fn counts(&self) -> RxCounts {
        self.counts
    }

    fn drain(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<usize, TransportError> {
        let mut n = 0;
        loop {
            let sample = match self.subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => return Ok(n),
                // Frames already handed out count; the error shows again next call.
                Err(_) if n > 0 => return Ok(n),
                Err(e) => {
                    return Err(TransportError::Disconnected(format!(
                        "receive failed: {e:?}"
                    )))
                }
            };
            let meta = *sample.user_header();
            let [seq, count, _] = meta;
            self.seqs
                .note(sample.header().publisher_id(), seq, &mut self.counts);
            let payload = used(sample.payload(), &meta);
            if payload.len() > self.max_frame {
                // Longer than any sample our sender makes: refused unread.
                self.counts.oversize = self.counts.oversize.saturating_add(1);
                continue;
            }
            let (got, malformed) = crate::batch::unpack(payload, count, f);
            n += got;
            if malformed {
                // A foreign or broken publisher: the remainder went on whole, the decoder rejects it.
                self.counts.malformed = self.counts.malformed.saturating_add(1);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;
    use std::thread;

    fn run_id(tag: &str) -> String {
        format!("t{}-{tag}-{}", std::process::id(), line!())
    }

    fn drain_until(rx: &mut Iox2Rx, want: usize, timeout: Duration) -> Vec<Vec<u8>> {
        let start = Instant::now();
        let mut got = Vec::new();
        while got.len() < want && start.elapsed() < timeout {
            rx.drain(&mut |f| got.push(f.to_vec())).unwrap();
            thread::yield_now();
        }
        got
    }

    #[test]
    fn frames_cross_threads_whole_in_order_and_batched() {
        let id = run_id("order");
        let (ready_tx, ready_rx) = mpsc::channel();
        let id2 = id.clone();
        let sim = thread::spawn(move || {
            let (mut tx, mut rx) = open_sim_side(&id2).unwrap();
            tx.wait_for_peer(Duration::from_secs(10)).unwrap();
            ready_tx.send(()).unwrap();
            for i in 0..500u32 {
                tx.send(&i.to_le_bytes()).unwrap();
            }
            let batch: Vec<Vec<u8>> = (0..50u8).map(|i| vec![i; 1 + i as usize]).collect();
            let refs: Vec<&[u8]> = batch.iter().map(|v| v.as_slice()).collect();
            let samples = tx.send_batch(&refs).unwrap();
            assert!(
                samples < 50,
                "batch packed into fewer samples, got {samples}"
            );
            // Wait for the trainer's "done" so our node outlives its drain.
            let got = drain_until(&mut rx, 1, Duration::from_secs(10));
            assert_eq!(got, vec![b"done".to_vec()]);
        });
        let (mut tx, mut rx) = open_trainer_side(&id).unwrap();
        tx.wait_for_peer(Duration::from_secs(10)).unwrap();
        ready_rx.recv().unwrap();
        let got = drain_until(&mut rx, 550, Duration::from_secs(10));
        assert_eq!(got.len(), 550);
        for (i, f) in got[..500].iter().enumerate() {
            assert_eq!(f.as_slice(), &(i as u32).to_le_bytes());
        }
        for (i, f) in got[500..].iter().enumerate() {
            assert_eq!(f, &vec![i as u8; 1 + i]);
        }
        assert_eq!(rx.lost(), 0);
        assert_eq!(rx.malformed(), 0);
        assert!(rx.peer_alive());
        tx.send(b"done").unwrap();
        sim.join().unwrap();
    }

    #[test]
    fn a_policy_burst_is_not_dropped_and_overflow_is_counted() {
        let id = run_id("burst");
        let (mut stx, mut srx) = open_sim_side(&id).unwrap();
        let (mut ttx, _trx) = open_trainer_side(&id).unwrap();
        ttx.wait_for_peer(Duration::from_secs(10)).unwrap();
        // A lockstep burst: a policy of 300 chunks of ~1 KB, sent before the sim drains.
        let chunk = vec![7u8; shared::MAX_FRAME];
        for _ in 0..300 {
            ttx.send(&chunk).unwrap();
        }
        let mut n = 0;
        srx.drain(&mut |f| {
            assert_eq!(f.len(), shared::MAX_FRAME);
            n += 1
        })
        .unwrap();
        assert_eq!(n, 300);
        assert_eq!(srx.lost(), 0);
        // Overrunning the queue drops the oldest samples and says how many.
        let cfg = Iox2Config::default();
        for i in 0..(cfg.buffer_size + 10) as u32 {
            ttx.send(&i.to_le_bytes()).unwrap();
        }
        let mut first = None;
        let mut m = 0;
        srx.drain(&mut |f| {
            first.get_or_insert(f.to_vec());
            m += 1
        })
        .unwrap();
        assert_eq!(m, cfg.buffer_size);
        assert_eq!(srx.lost(), 10);
        assert_eq!(first, Some(10u32.to_le_bytes().to_vec()));
        // Too large a frame is refused, not truncated.
        assert!(matches!(
            stx.send(&vec![0; shared::MAX_FRAME + 1]),
            Err(TransportError::TooLarge { .. })
        ));
    }

    #[test]
    fn peer_state_follows_the_peer_node() {
        let id = run_id("peer");
        let (ttx, trx) = open_trainer_side(&id).unwrap();
        assert_eq!(trx.peer_state(), PeerState::NotSeen);
        assert!(!ttx.peer_alive());
        let sim = open_sim_side(&id).unwrap();
        thread::sleep(Duration::from_millis(120));
        assert_eq!(trx.peer_state(), PeerState::Alive);
        assert!(side_running(&id, Side::Sim));
        assert!(!side_running(&format!("{id}-other"), Side::Sim));
        drop(sim);
        thread::sleep(Duration::from_millis(120));
        assert_eq!(trx.peer_state(), PeerState::Gone);
        assert!(!side_running(&id, Side::Sim));
        assert!(ttx.wait_for_peer(Duration::from_millis(50)).is_err());
    }

    #[test]
    fn send_with_encodes_in_place_and_delivers_only_the_written_bytes() {
        let id = run_id("inplace");
        let (_stx, mut srx) = open_sim_side(&id).unwrap();
        let (mut ttx, _trx) = open_trainer_side(&id).unwrap();
        // Leave junk in the pool's chunks first, so a receiver reading past the
        // written length would see it.
        for _ in 0..8 {
            ttx.send(&[0xEE; shared::MAX_FRAME]).unwrap();
        }
        srx.drain(&mut |_| {}).unwrap();
        let n = ttx
            .send_with(|buf| {
                assert_eq!(buf.len(), shared::MAX_FRAME);
                buf[..3].copy_from_slice(&[1, 2, 3]);
                Ok::<_, TransportError>(3)
            })
            .unwrap();
        assert_eq!(n, 3);
        // A failing writer sends nothing and its error comes back unchanged.
        let e = ttx.send_with(|_| Err::<usize, _>(TransportError::Setup("mine".into())));
        assert!(matches!(e, Err(TransportError::Setup(m)) if m == "mine"));
        assert!(matches!(
            ttx.send_with(|_| Ok::<_, TransportError>(0)),
            Err(TransportError::EmptyWrite)
        ));
        assert!(matches!(
            ttx.send_with(|_| Ok::<_, TransportError>(shared::MAX_FRAME + 1)),
            Err(TransportError::TooLarge { .. })
        ));
        ttx.send(&[9]).unwrap();
        let mut got = Vec::new();
        srx.drain(&mut |f| got.push(f.to_vec())).unwrap();
        assert_eq!(got, vec![vec![1, 2, 3], vec![9]]);
        assert_eq!(srx.lost(), 0, "failed writes consumed no sequence numbers");
    }

    #[test]
    fn garbage_in_a_batched_sample_is_passed_on_not_panicked_on() {
        let id = run_id("garbage");
        let (_stx, mut srx) = open_sim_side(&id).unwrap();
        let (ttx, _trx) = open_trainer_side(&id).unwrap();
        // A sample claiming 5 frames whose length prefixes do not add up.
        let mut s = ttx.publisher.loan_slice_uninit(7).unwrap();
        *s.user_header_mut() = [1, 5, 0];
        let s = s.write_from_slice(&[3, 0, 1, 2, 3, 200, 9]);
        s.send().unwrap();
        let mut got = Vec::new();
        srx.drain(&mut |f| got.push(f.to_vec())).unwrap();
        assert_eq!(got, vec![vec![1, 2, 3], vec![200, 9]]);
        assert_eq!(srx.malformed(), 1);
    }

    /// Sample sequence numbers are the sender's: u64::MAX, a wrap to 0 and
    /// decreasing numbers neither overflow nor move the loss count.
    #[test]
    fn hostile_sample_sequence_numbers_use_checked_arithmetic() {
        let id = run_id("seqs");
        let (_stx, mut srx) = open_sim_side(&id).unwrap();
        let (ttx, _trx) = open_trainer_side(&id).unwrap();
        let send = |seq: u64| {
            let s = ttx.publisher.loan_slice_uninit(1).unwrap();
            let mut s = s.write_from_slice(&[seq as u8]);
            *s.user_header_mut() = [seq, 1, 1];
            s.send().unwrap();
        };
        let mut n = 0;
        for seq in [5, 7, u64::MAX, 0, u64::MAX, 9, 8, 3] {
            send(seq);
        }
        srx.drain(&mut |_| n += 1).unwrap();
        assert_eq!(n, 8, "every sample is still handed to the decoder");
        let c = srx.counts();
        // 5 -> 7 lost one; 7 -> MAX lost MAX - 8; the rest go backwards or repeat.
        assert_eq!(c.lost, 1 + (u64::MAX - 8));
        assert_eq!(c.reordered, 5);
        send(u64::MAX);
        srx.drain(&mut |_| {}).unwrap();
        assert_eq!(
            srx.counts().lost,
            1 + (u64::MAX - 8),
            "no wrap past u64::MAX"
        );
        assert_eq!(srx.counts().reordered, 6);
    }

    /// A publisher with a larger loan than the service's frames: its long
    /// samples are counted and never reach the decoder.
    #[test]
    fn oversize_samples_are_refused_before_decoding() {
        let id = run_id("oversize");
        let (_stx, mut srx) = open_sim_side(&id).unwrap();
        let big = Iox2Config {
            max_frame: 4 * shared::MAX_FRAME,
            ..Iox2Config::default()
        };
        let mut foreign = open_tx(&id, Direction::Down, "foreign-oversize", &big).unwrap();
        foreign.send(&vec![1; shared::MAX_FRAME + 1]).unwrap();
        foreign.send(&[2; 10]).unwrap();
        let mut got = Vec::new();
        srx.drain(&mut |f| got.push(f.len())).unwrap();
        assert_eq!(got, vec![10]);
        assert_eq!(srx.counts().oversize, 1);
    }
}
