//! transport: moves whole envelope frames (bytes produced by `shared::encode`)
//! between the robots' side (sim-host) and the cloud (host-trainer).
//!
//! The traits are deliberately tiny so the sim and the trainer do not know
//! whether they talk in-process ([`mem_pair`]) or across processes (iceoryx2).

pub mod batch;
pub mod iox2;
pub mod mem;
pub mod process;
pub mod run_id;
pub mod seq;
pub mod zenoh;
pub mod zenoh_tls;

pub use iox2::{open_sim_side, open_trainer_side, Iox2Rx, Iox2Tx};
pub use mem::{mem_pair, MemRx, MemTx};

/// State of the peer process as far as the carrier can tell (iceoryx2: its node; Zenoh: its
/// liveliness token).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerState {
    /// No peer has been seen yet.
    NotSeen,
    /// The peer is there and its process is alive.
    Alive,
    /// The peer was seen and is now gone (exited, killed, or its connection dropped).
    Gone,
}

/// Transport failures. Receivers never fail on bad bytes: frames are passed on
/// as they arrived and the decoder judges them.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("the other side is gone: {0}")]
    Disconnected(String),
    #[error("frame of {len} bytes exceeds the service's maximum of {max}")]
    TooLarge { len: usize, max: usize },
    #[error("transport setup failed: {0}")]
    Setup(String),
    #[error("an in-place write produced no bytes (empty frames go through `send`)")]
    EmptyWrite,
}

/// Sends whole frames.
pub trait FrameTx {
    fn send(&mut self, frame: &[u8]) -> Result<(), TransportError>;

    /// Sends several frames; the receiver's `drain` yields them one by one, in
    /// order. A transport that can pack them into one delivery does (iceoryx2:
    /// one shared-memory sample, so a sim step's transitions cost one loan and one
    /// notification); the default sends each. Returns the deliveries made.
    fn send_batch(&mut self, frames: &[&[u8]]) -> Result<usize, TransportError> {
        for f in frames {
            self.send(f)?;
        }
        Ok(frames.len())
    }
}

/// The first envelope sequence number of a host process (sim heartbeats, the
/// trainer's frames): nanoseconds since the UNIX epoch at the call. Receivers
/// drop frames not newer than the last from the same sender (`docs/wire.md`,
/// "Replays"), so a restarted process must start above everything it sent
/// before; a clock reading does, as long as the clock does not step back and
/// no process sent more than one frame per nanosecond.
pub fn host_seq_start() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX / 2))
        .unwrap_or(0)
}

/// What a receiver lost or refused before any frame reached the decoder
/// (`progress.csv` and `summary.json` report them, `docs/transport.md`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RxCounts {
    /// Samples the bounded queue dropped (gaps in the sample sequence numbers).
    pub lost: u64,
    /// Samples whose sequence number was not above the last from the same
    /// publisher (a foreign or restarted publisher; nothing is undone).
    pub reordered: u64,
    /// Batched samples whose length prefixes did not add up.
    pub malformed: u64,
    /// Samples longer than the configured maximum frame, refused unread.
    pub oversize: u64,
}

/// Receives whole frames.
pub trait FrameRx {
    /// Calls `f` for every frame received since the last call; returns how many.
    fn drain(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<usize, TransportError>;

    /// Totals so far of what this receiver lost or refused (zero for in-process
    /// channels, which lose nothing).
    fn counts(&self) -> RxCounts {
        RxCounts::default()
    }
}
